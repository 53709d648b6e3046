"""Linear-response moduli timing: N = 1000, 4000, 16000 grains, with and without rotations (prints JSON).

Packs: frictionless glass at 100 kPa from pack.compress (N = 1000 directly; N = 4000 and 16000 are
2 x 2 x 2 periodic replicas of compressed 500- and 2000-grain packs — a replica of a relaxed periodic
pack is itself relaxed, with the same p, phi, Z). Timing is wall time on a shared machine; nothing is
asserted. Each row names the solver pack.stiffness chose ("direct": nested-dissection sparse LU, with
its factor non-zeros; "cg": block-Jacobi PCG, with its iterations). OpenBLAS is held to one thread
(threaded BLAS spin-waits on a loaded 2-core machine). Run: ``python benchmarks/pack_moduli.py``.
"""

from __future__ import annotations

import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

import pack
from emt import GLASS
from pack.state import PackState

PRESSURE = 1e5
SEED = 1


def _replicate(state: PackState, k: int = 2) -> PackState:
    shifts = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = np.concatenate([state.positions + s @ state.cell for s in shifts])
    m = len(shifts)
    return PackState(cell=state.cell * k, positions=pos, radii=np.tile(state.radii, m),
                     material=np.tile(state.material, m), grains=state.grains)


def _compressed(n: int) -> tuple[PackState, float]:
    t0 = time.perf_counter()
    r = pack.compress(pack.random_pack(n=n, seed=SEED), grains=GLASS, pressure=PRESSURE)
    if not r.converged:
        raise RuntimeError(f"compress of {n} grains did not converge")
    return r.state, time.perf_counter() - t0


def main() -> None:
    moduli_fn = sys.modules["pack.moduli"].moduli
    s500, t500 = _compressed(500)
    s1000, t1000 = _compressed(1000)
    s2000, t2000 = _compressed(2000)
    packs = {1000: (s1000, "pack.compress"), 4000: (_replicate(s500), "2x2x2 replica of a 500-grain pack.compress"),
             16000: (_replicate(s2000), "2x2x2 replica of a 2000-grain pack.compress")}
    rows = []
    for n, (state, origin) in packs.items():
        for rot in (False, True):
            m = moduli_fn(state, tangential=rot)
            rows.append(dict(grains=n, rotations=rot, dofs_per_grain=6 if rot else 3, origin=origin,
                             dofs=int((n - m.removed.rattler_count) * (6 if rot else 3) - 3),
                             wall_time_s=round(m.wall_time, 3), solver=m.solver, solver_iterations=m.iterations,
                             factor_nonzeros=m.factor_nonzeros,
                             residual=m.residual, converged=m.converged, contacts=m.contacts,
                             rattlers=m.removed.rattler_count, bulk_pa=m.bulk, shear_pa=m.shear))
    print(json.dumps(dict(benchmark="pack_moduli linear response", pressure_pa=PRESSURE,
                          compress_wall_time_s={500: round(t500, 2), 1000: round(t1000, 2), 2000: round(t2000, 2)},
                          cpu_count=os.cpu_count(), openblas_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
                          note="shared machine (2 engineers on 2 cores)", rows=rows),
                     indent=1))


if __name__ == "__main__":
    main()
