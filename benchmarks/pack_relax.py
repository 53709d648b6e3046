"""Benchmark: frictionless relaxation of glass beads (d = 0.9-1.1 mm uniform) to 100 kPa, random start.

Prints JSON: for each N the iterations, Newton steps, rebuilds, wall time [s], final residual and
whether it converged, the compression schedule (stage pressures), the fitted growth exponent of wall
time with N (over converged runs) split into its iteration and cost-per-iteration factors, the same
exponents between consecutive sizes (:func:`summarise`), and a method comparison at ``--compare-n``
(which method, and which schedule, reaches force_tol first). Never passes/fails on time.

With ``--seeds 1 2 3`` every N runs from each seed's random start, and the exponent is fitted to the
median time per N: the iteration count of one run scatters by up to ~8x with the start (the order of
the final rearrangements is chaotic), so one seed says little about the growth. ``--from-json A.json
B.json`` runs nothing: it pools the runs of earlier outputs (e.g. seeds 1-6 and 7-12 run apart) and
prints their summary. The machine it runs on may be shared: ``wall_time_s`` is wall-clock,
``cpu_time_s`` the process CPU time summed over its threads (the force loop runs on ``threads`` numba
threads, whose waits count too, so it exceeds the wall time). One JSON line per finished run goes to stderr as progress.

    python benchmarks/pack_relax.py [--sizes 1000 4000 16000] [--seeds 1 2 3] [--compare-n 1000] [--no-compare]
    python benchmarks/pack_relax.py --from-json first.json second.json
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


def _slope(ns, values):
    """Least-squares slope of log(values) against log(ns) (the exponent a of values ~ N^a); None below 2 sizes."""
    if len(ns) < 2:
        return None
    return float(np.polyfit(np.log(np.asarray(ns, float)), np.log(np.asarray(values, float)), 1)[0])


def summarise(rows: list[dict], sizes: list[int]) -> dict:
    """Medians per N and the growth exponents of the size runs.

    ``time_growth_exponent`` is the issue's figure: the slope of log(median wall time) against log N over
    every size whose runs all converged (a stopped run's time is a lower bound, not a point, so such a size
    is left out of every fit). Its two factors are fitted alongside, because they have different causes:
    ``iteration_growth_exponent`` (median iterations: the algorithm and the physics of the relaxation) and
    ``cost_per_iteration_growth_exponent`` (the pooled ms per iteration: the kernels and the memory
    hierarchy). ``step_exponents`` gives the same three between consecutive sizes, log(x2/x1)/log(N2/N1), so
    a fit that is dominated by one step shows as such."""
    medians = []
    for n in sizes:
        mine = [r for r in rows if r["n"] == n]
        if mine and all(r["converged"] for r in mine):
            wall = [r["wall_time_s"] for r in mine]
            medians.append({"n": n, "seeds": len(mine),
                            "median_wall_time_s": float(np.median(wall)),
                            "median_cpu_time_s": float(np.median([r["cpu_time_s"] for r in mine])),
                            "median_iterations": float(np.median([r["iterations"] for r in mine])),
                            # the iteration count of one start scatters ~8x (chaotic rearrangements), so
                            # a median of a few starts is itself uncertain: the spread and the mean go along
                            "wall_time_range_s": [float(np.min(wall)), float(np.max(wall))],
                            "mean_wall_time_s": float(np.mean(wall)),
                            "ms_per_iteration": float(1e3 * np.sum(wall) / np.sum([r["iterations"] for r in mine]))})
    ns = [m["n"] for m in medians]
    keys = {"time": "median_wall_time_s", "iterations": "median_iterations", "ms_per_iteration": "ms_per_iteration"}
    steps = [{"from_n": a["n"], "to_n": b["n"],
              **{name: float(np.log(b[k] / a[k]) / np.log(b["n"] / a["n"])) for name, k in keys.items()}}
             for a, b in zip(medians, medians[1:])]
    return {
        "medians": medians,
        "time_growth_exponent": _slope(ns, [m["median_wall_time_s"] for m in medians]),
        "cpu_time_growth_exponent": _slope(ns, [m["median_cpu_time_s"] for m in medians]),
        "iteration_growth_exponent": _slope(ns, [m["median_iterations"] for m in medians]),
        "cost_per_iteration_growth_exponent": _slope(ns, [m["ms_per_iteration"] for m in medians]),
        "step_exponents": steps,
    }


def pooled_summary(paths: list[str]) -> dict:
    """:func:`summarise` over the runs of earlier outputs of this script, sizes in increasing order.

    Iteration counts do not depend on the sitting (same code, same seed: same count); wall times do (the
    machine's speed moves by ~20 % between sittings), so pool timings only from runs made together."""
    rows = []
    for path in paths:
        with open(path) as fh:
            data = json.load(fh)
        if not isinstance(data, dict) or "runs" not in data:
            raise ValueError(f"{path} is not an output of this script (it has no 'runs')")
        rows.extend(data["runs"])
    if not rows:
        raise ValueError(f"{' '.join(paths)}: the files hold no runs")
    sizes = list(dict.fromkeys(r["n"] for r in rows))
    seeds = {n: sorted(r["seed"] for r in rows if r["n"] == n) for n in sizes}
    for n, sd in seeds.items():
        if len(set(sd)) != len(sd):
            raise ValueError(f"N = {n} holds seed(s) {sorted({x for x in sd if sd.count(x) > 1})} more "
                             "than once; pool outputs of different starts only")
    return {"benchmark": "pack_relax (pooled)", "sources": list(paths), "seeds": {str(n): s for n, s in seeds.items()},
            **summarise(rows, sorted(sizes))}


def main(argv: list[str] | None = None) -> None:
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
    ap.add_argument("--from-json", nargs="+", metavar="FILE", help="pool the runs of earlier outputs; run nothing")
    args = ap.parse_args(argv)
    if args.from_json:
        try:
            print(json.dumps(pooled_summary(args.from_json), indent=1))
        except (OSError, ValueError) as exc:
            ap.error(f"--from-json: {exc}")
        return
    # compile the numba kernels outside the timings
    pack.compress(pack.random_pack(n=32, seed=SEED), grains=emt.GLASS, pressure=PRESSURE, max_iterations=200)
    t0 = time.perf_counter()
    rows = [run(n, args.method, args.max_iterations, args.time_limit, args.schedule, seed)
            for n in args.sizes for seed in args.seeds]
    summary = summarise(rows, args.sizes)
    out = {
        "benchmark": "pack_relax", "grains": "glass (G = 29 GPa, nu = 0.2)", "diameters_m": [0.9e-3, 1.1e-3],
        "pressure_pa": PRESSURE, "force_tol": FORCE_TOL, "seeds": args.seeds, "runs": rows, **summary,
        "threads": numba.get_num_threads(), "machine": f"{platform.machine()} {platform.processor()} (may be shared)",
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
