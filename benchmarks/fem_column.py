"""Benchmark: a 2D plane-strain soil column of about 50 000 dof — geostatic Newton solve, 10 modes and
2000 explicit wave time steps, each timed. Prints JSON; never passes or fails on time.

Run: ``python benchmarks/fem_column.py [--elements 500] [--lateral 50] [--order 1]``.
"""

from __future__ import annotations

import os

# One BLAS thread: the machine's 2 cores are shared by several processes and threaded BLAS inside ARPACK
# and the time loop then thrashes (measured: 2x slower modes and waves). Set before numpy is imported;
# an explicit environment setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import platform
import time

import numpy as np

import fem


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--elements", type=int, default=500, help="elements over the height")
    ap.add_argument("--lateral", type=int, default=50, help="elements across the width")
    ap.add_argument("--order", type=int, default=1)
    ap.add_argument("--steps", type=int, default=2000, help="wave time steps")
    ap.add_argument("--load-steps", type=int, default=1, help="geostatic load increments (laterally uniform column: one suffices)")
    args = ap.parse_args(argv)
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1.0 / 3.0)
    col = fem.Column(height=20.0, law=law, density=2000.0, dim=2, elements=args.elements, order=args.order,
                     width=2.0, lateral_elements=args.lateral, surcharge=2e4)
    t = time.perf_counter()
    disc = col.discretization
    t_mesh = time.perf_counter() - t
    s = fem.geostatic(col, load_steps=args.load_steps)
    md = fem.modes(s, k=10)
    # duration chosen so the explicit scheme takes exactly args.steps steps at its default dt
    dt = fem.CFL_SAFETY * fem.stable_time_step(s)
    w = fem.propagate(s, fem.Ricker(frequency=40.0), receivers=[5.0, 10.0, 15.0, 19.0],
                      duration=args.steps * dt * (1 - 1e-9), dt=dt)
    out = {
        "benchmark": "fem_column",
        "dim": 2, "order": args.order, "elements": args.elements, "lateral_elements": args.lateral,
        "dofs": int(disc.basis.N),
        "mesh_and_basis_s": round(t_mesh, 3),
        "geostatic": {"wall_time_s": round(s.wall_time, 3), "converged": bool(s.converged),
                      "load_steps": args.load_steps, "newton_iterations": int(s.iterations),
                      "lu_factorizations": int(s.factorizations),
                      "final_relative_residual": float(f"{s.residual:.3e}")},
        "modes": {"wall_time_s": round(md.wall_time, 3), "k": 10,
                  "frequencies_hz": [round(float(f), 5) for f in md.frequencies], "kinds": list(md.kinds)},
        "waves": {"wall_time_s": round(w.wall_time, 3), "steps": int(w.steps), "dt_s": float(f"{w.dt:.4e}"),
                  "stable_dt_s": float(f"{w.stable_dt:.4e}"), "scheme": w.scheme,
                  "travel_time_relative_errors": [float(f"{e:.3e}") for e in w.relative_errors]},
        "total_s": round(s.wall_time + md.wall_time + w.wall_time, 3),
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
                    "load_average_1min": round(os.getloadavg()[0], 2),
                    "note": "2 shared cores (several engineers working at once)"},
    }
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
