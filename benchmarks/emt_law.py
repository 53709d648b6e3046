"""Time to evaluate a calibrated ``emt.ElasticLaw`` and its pressure derivative on 10^7 points (JSON).

The law is fitted (``ElasticLaw.fit``) to synthetic pack-like data so that it has the full functional form
(quadratic c(Z) in 3/Z, fitted Z(p), phi(p)). Each timing is the best of ``--repeats`` runs on the same
pressure array; the first ("cold") run is reported separately because it pays for first-touch page faults
of the output arrays. Never passes or fails on time. Run:

    python benchmarks/emt_law.py [--points 10000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

import emt


def _fitted_law() -> emt.ElasticLaw:
    truth = emt.ElasticLaw(emt.GLASS, (0.9, -0.5, 0.2), (0.2, 0.8, -0.6), 5.5, 3e4, 0.4, 0.62, 2e-6, (1e3, 1e7))
    p = np.logspace(3, 7, 30)
    m = truth(p)
    return emt.ElasticLaw.fit(p, truth.solid_fraction(p), truth.coordination(p), m.bulk, m.shear, grain=emt.GLASS)


def _time(fn, repeats):
    """Wall and CPU (process) seconds of each run; CPU time is less sensitive to other jobs on the machine."""
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return wall, cpu


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--points", type=int, default=10_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    law = _fitted_law()
    p = np.logspace(3, 7, args.points)
    call, call_cpu = _time(lambda: law(p), args.repeats)
    deriv, deriv_cpu = _time(lambda: law.derivative(p), args.repeats)
    partial, partial_cpu = _time(lambda: law(p, solid_fraction=0.63, coordination=7.0), args.repeats)
    out = {
        "benchmark": "emt_law",
        "points": args.points,
        "law_call_s": {"cold": call[0], "best": min(call), "cpu_best": min(call_cpu)},
        "law_derivative_s": {"cold": deriv[0], "best": min(deriv), "cpu_best": min(deriv_cpu)},
        "law_call_given_state_s": {"best": min(partial), "cpu_best": min(partial_cpu)},
        "points_per_s_call": args.points / min(call),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "note": "shared machine: other jobs ran concurrently; see load_average_1min",
    }
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
