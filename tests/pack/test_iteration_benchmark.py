"""benchmarks/pack_iteration.py runs end to end on a small pack and prints the figures it promises (its
numbers are timings: nothing about their size is asserted)."""

import json
import runpy
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "pack_iteration.py"


def test_iteration_benchmark_prints_the_block_and_pass_timings(capsys):
    main = runpy.run_path(str(SCRIPT))["main"]
    main(["--sizes", "300", "--prepare", "50", "--its", "20", "--reps", "2", "--calls", "2"])
    out = json.loads(capsys.readouterr().out)
    (row,) = out["rows"]
    assert row["n"] == 300 and row["coordinates"] == 3 * 300 + 6 and 0 < row["contacts"] <= row["pairs"]
    block = row["block_ms_per_iteration"]
    assert 0 < block["min"] <= block["median"] and len(block["iterations_per_repetition"]) == 2
    assert set(row["passes"]) == {"evaluation", "direction", "memory_pass", "trial", "gradient", "neighbour_build"}
    assert all(0 < p["min_ms"] <= p["median_ms"] for p in row["passes"].values())


@pytest.mark.parametrize("args", [["--reps", "0"], ["--sizes", "1"]])
def test_iteration_benchmark_rejects_bad_arguments_by_name(args, capsys):
    main = runpy.run_path(str(SCRIPT))["main"]
    with pytest.raises(SystemExit):
        main(args)
    err = capsys.readouterr().err
    assert args[0] in err
