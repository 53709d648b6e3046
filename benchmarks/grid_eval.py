"""Throughput of ``emtcal grid`` cell evaluation (validation.grid), printed as JSON.

Evaluates 10^7 cells (default) with a calibrated law: in memory (dask threads, chunked) and streamed
HDF5 -> HDF5 from disk. Prints one JSON object with wall and CPU (process, all threads) times; never
passes or fails on time. On a shared machine the CPU time is the steadier figure.

    python benchmarks/grid_eval.py [--cells 10000000] [--chunk 1000000] [--no-hdf5]

The law is ``emt.ElasticLaw.hertz_mindlin(emt.QUARTZ)`` (same evaluation cost as a fitted law).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
import numpy as np

import emt
from validation import grid


def _law():
    """Uncalibrated no-slip Hertz-Mindlin EMT law of quartz (emt.ElasticLaw.hertz_mindlin), 10 kPa-100 MPa."""
    law = emt.ElasticLaw.hertz_mindlin(emt.QUARTZ, solid_fraction_offset=0.6, solid_fraction_coefficient=1e-6,
                                       pressure_range=(1e4, 1e8))
    return law, "emt.ElasticLaw.hertz_mindlin(QUARTZ), Z(p) of S4 eq. 34"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=10_000_000)
    ap.add_argument("--chunk", type=int, default=1_000_000)
    ap.add_argument("--no-hdf5", action="store_true")
    args = ap.parse_args()
    law, law_name = _law()
    rng = np.random.default_rng(1)
    n = args.cells
    lo, hi = law.pressure_range
    p_eff = np.exp(rng.uniform(np.log(lo) - 0.1, np.log(hi) + 0.1, n))   # a few cells outside the range
    pore = rng.uniform(0.0, 2e7, n)
    total = p_eff + pore
    out = {"benchmark": "grid_eval", "cells": n, "chunk": args.chunk, "law": law_name,
           "cpu_count": os.cpu_count(), "python": platform.python_version(),
           "note": "machine shared with other jobs; timings are indicative"}
    t0, c0 = time.perf_counter(), time.process_time()
    res = grid.evaluate_cells(law, total, pore, chunk=args.chunk)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out["in_memory"] = {"wall_time_s": round(wall, 3), "cells_per_s": round(n / wall, 1),
                        "cpu_time_s": round(cpu, 3), "cells_per_cpu_s": round(n / cpu, 1),
                        "flagged": res.flag_counts["flagged"]}
    if not args.no_hdf5:
        import h5py

        with tempfile.TemporaryDirectory() as tmp:
            src = os.path.join(tmp, "grid.h5")
            with h5py.File(src, "w") as fh:
                fh["total_stress"], fh["pore_pressure"] = total, pore
            del res
            law_path = os.path.join(tmp, "law.json")
            with open(law_path, "w") as fh:
                fh.write(law.to_json())
            c0 = time.process_time()
            r = grid.run_grid(law_path, src, os.path.join(tmp, "out.h5"), chunk=args.chunk)
            cpu = time.process_time() - c0
            out["hdf5_stream"] = {"wall_time_s": round(r.wall_time, 3), "cells_per_s": round(r.cells_per_second, 1),
                                  "cpu_time_s": round(cpu, 3), "cells_per_cpu_s": round(n / cpu, 1),
                                  "flagged": r.flag_counts["flagged"]}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
