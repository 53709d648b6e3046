"""Benchmark: frictionless relaxation of glass beads (d = 0.9-1.1 mm uniform) to 100 kPa, random start.

Prints JSON: for each N the iterations, Newton steps, rebuilds, wall time [s], final residual and
whether it converged, the compression schedule (stage pressures), the fitted growth exponent of wall
time with N (over converged runs), and a method comparison at ``--compare-n`` (which method, and which
schedule, reaches force_tol first). Never passes/fails on time.

With ``--seeds 1 2 3`` every N runs from each seed's random start, and the exponent is fitted to the
median time per N: the iteration count of one run scatters by ~3x with the start (the order of the
final rearrangements is chaotic), so one seed says little about the growth. The machine it runs on
may be shared: ``wall_time_s`` is wall-clock, ``cpu_time_s`` the process CPU time summed over its
threads (the force loop runs on ``threads`` numba threads, whose waits count too, so it exceeds the
wall time). One JSON line per finished run goes to stderr as progress.

    python benchmarks/pack_relax.py [--sizes 1000 4000 16000] [--seeds 1 2 3] [--compare-n 1000] [--no-compare]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import numba
import numpy as np

import emt
import pack

PRESSURE = 1e5  # [Pa]
FORCE_TOL = 1e-8
SEED = 1


def run(n: int, method: str, max_iterations: int, time_limit: float | None = None, schedule: str = "auto",
        seed: int = SEED) -> dict:
    p = pack.random_pack(n=n, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=seed)
    cpu0 = time.process_time()
    r = pack.compress(p, grains=emt.GLASS, pressure=PRESSURE, force_tol=FORCE_TOL, method=method,
                      max_iterations=max_iterations, time_limit=time_limit, schedule=schedule)
    cpu = time.process_time() - cpu0
    net = pack.contact_network(r.state)
    row = {
        "n": n, "seed": seed, "method": r.method, "converged": r.converged, "iterations": r.iterations,
        "newton_iterations": r.newton_iterations, "rebuilds": r.rebuilds, "wall_time_s": round(r.wall_time, 3),
        "residual": r.residual, "pressure_residual": r.pressure_residual, "solid_fraction": r.solid_fraction,
        "coordination": net.coordination, "rattler_fraction": net.rattler_fraction, "message": r.message,
        "cpu_time_s": round(cpu, 3), "schedule_pa": list(r.schedule),
    }
    print(json.dumps(row), file=sys.stderr, flush=True)  # progress: one line per finished run
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000])
    ap.add_argument("--method", default="auto")
    ap.add_argument("--compare-n", type=int, default=1000)
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--max-iterations", type=int, default=400_000)
    ap.add_argument("--time-limit", type=float, default=None, help="wall-time budget per run [s]")
    ap.add_argument("--compare-time-limit", type=float, default=None, help="budget per comparison run [s]")
    ap.add_argument("--schedule", default="auto", help="pack.compress schedule for the size runs")
    ap.add_argument("--seeds", type=int, nargs="+", default=[SEED], help="random starts per N (median fitted)")
    args = ap.parse_args()
    # compile the numba kernels outside the timings
    pack.compress(pack.random_pack(n=32, seed=SEED), grains=emt.GLASS, pressure=PRESSURE, max_iterations=200)
    t0 = time.perf_counter()
    rows = [run(n, args.method, args.max_iterations, args.time_limit, args.schedule, seed)
            for n in args.sizes for seed in args.seeds]
    # a stopped run's time is a lower bound, not a point: only sizes whose runs all converged are fitted
    medians = []
    for n in args.sizes:
        mine = [r for r in rows if r["n"] == n]
        if all(r["converged"] for r in mine):
            wall = [r["wall_time_s"] for r in mine]
            medians.append({"n": n, "seeds": len(mine),
                            "median_wall_time_s": float(np.median(wall)),
                            "median_cpu_time_s": float(np.median([r["cpu_time_s"] for r in mine])),
                            "median_iterations": float(np.median([r["iterations"] for r in mine])),
                            # the iteration count of one start scatters ~3x (chaotic rearrangements), so
                            # a median of a few starts is itself uncertain: the spread and the mean go along
                            "wall_time_range_s": [float(np.min(wall)), float(np.max(wall))],
                            "mean_wall_time_s": float(np.mean(wall)),
                            "ms_per_iteration": float(1e3 * np.sum(wall) / np.sum([r["iterations"] for r in mine]))})
    ns = np.array([m["n"] for m in medians], float)
    ts = np.array([m["median_wall_time_s"] for m in medians], float)
    cs = np.array([m["median_cpu_time_s"] for m in medians], float)
    exponent = float(np.polyfit(np.log(ns), np.log(ts), 1)[0]) if len(medians) > 1 else None
    cpu_exponent = float(np.polyfit(np.log(ns), np.log(cs), 1)[0]) if len(medians) > 1 else None
    out = {
        "benchmark": "pack_relax", "grains": "glass (G = 29 GPa, nu = 0.2)", "diameters_m": [0.9e-3, 1.1e-3],
        "pressure_pa": PRESSURE, "force_tol": FORCE_TOL, "seeds": args.seeds, "runs": rows, "medians": medians,
        "threads": numba.get_num_threads(),
        "time_growth_exponent": exponent, "cpu_time_growth_exponent": cpu_exponent, "machine": f"{platform.machine()} {platform.processor()} (may be shared)",
    }
    if not args.no_compare:
        out["method_comparison"] = [run(args.compare_n, m, args.max_iterations, args.compare_time_limit)
                                    for m in ("lbfgs+newton", "lbfgs", "lbfgs+hessian", "fire+newton", "fire")]
        out["schedule_comparison"] = [run(args.compare_n, "auto", args.max_iterations, args.compare_time_limit, s)
                                      for s in ("overshoot", "direct")]
    out["total_wall_time_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
