"""The summary of benchmarks/pack_relax.py: medians, the growth exponent of the issue and its two factors
(iterations, cost per iteration), and the pooling of earlier outputs. Synthetic rows stand in for runs, so
the exponents are known exactly; nothing here runs a relaxation or asserts a timing."""

import json
import runpy
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "pack_relax.py"
#: exponents of exact power laws come back to the round-off of a log-log fit
EXACT = 1e-12


@pytest.fixture(scope="module")
def bench():
    return runpy.run_path(str(SCRIPT))


def _rows(sizes, seeds, it_exp=0.5, cost_exp=1.0, converged=True):
    """Runs whose iterations are k N^it_exp and wall time iterations * c N^cost_exp; seed k scales both."""
    rows = []
    for n in sizes:
        for k in seeds:
            its = 100.0 * k * n**it_exp
            wall = its * 1e-6 * n**cost_exp
            rows.append({"n": n, "seed": k, "iterations": its, "wall_time_s": wall, "cpu_time_s": 2 * wall,
                         "converged": converged})
    return rows


def test_power_laws_give_their_exponents_and_the_time_exponent_is_their_sum(bench):
    s = bench["summarise"](_rows([1000, 4000, 16000], [1, 2, 3], 0.5, 1.0), [1000, 4000, 16000])
    assert s["iteration_growth_exponent"] == pytest.approx(0.5, abs=EXACT)
    assert s["cost_per_iteration_growth_exponent"] == pytest.approx(1.0, abs=EXACT)
    assert s["time_growth_exponent"] == pytest.approx(1.5, abs=EXACT)
    assert s["cpu_time_growth_exponent"] == pytest.approx(1.5, abs=EXACT)
    assert [(st["from_n"], st["to_n"]) for st in s["step_exponents"]] == [(1000, 4000), (4000, 16000)]
    for st in s["step_exponents"]:
        assert (st["time"], st["iterations"], st["ms_per_iteration"]) == pytest.approx((1.5, 0.5, 1.0), abs=EXACT)


def test_medians_are_over_the_starts_of_each_size(bench):
    (m,) = bench["summarise"](_rows([1000], [1, 2, 7]), [1000])["medians"]
    assert m["seeds"] == 3
    assert m["median_iterations"] == pytest.approx(100.0 * 2 * 1000**0.5)
    assert m["wall_time_range_s"][0] < m["median_wall_time_s"] < m["wall_time_range_s"][1]
    # pooled cost: total time over total iterations (every run here costs 1e-6 N s per iteration)
    assert m["ms_per_iteration"] == pytest.approx(1e3 * 1e-6 * 1000)


def test_a_single_size_has_no_exponent(bench):
    s = bench["summarise"](_rows([1000], [1]), [1000])
    assert s["time_growth_exponent"] is None and s["iteration_growth_exponent"] is None
    assert s["step_exponents"] == []


def test_a_size_with_a_stopped_run_is_left_out_of_every_fit(bench):
    rows = _rows([1000, 4000], [1, 2], 0.5, 1.0)
    stopped = _rows([16000], [1], 3.0, 3.0) + _rows([16000], [2], 3.0, 3.0, converged=False)
    s = bench["summarise"](rows + stopped, [1000, 4000, 16000])
    assert [m["n"] for m in s["medians"]] == [1000, 4000]
    assert s["time_growth_exponent"] == pytest.approx(1.5, abs=EXACT)


def _write(tmp_path, name, rows):
    path = tmp_path / name
    path.write_text(json.dumps({"benchmark": "pack_relax", "runs": rows}))
    return str(path)


def test_pooling_two_outputs_gives_the_summary_of_all_their_runs(bench, tmp_path):
    a = _write(tmp_path, "a.json", _rows([4000, 1000], [1, 2]))
    b = _write(tmp_path, "b.json", _rows([1000, 4000], [3, 4]))
    pooled = bench["pooled_summary"]([a, b])
    direct = bench["summarise"](_rows([1000, 4000], [1, 2, 3, 4]), [1000, 4000])
    assert pooled["seeds"] == {"1000": [1, 2, 3, 4], "4000": [1, 2, 3, 4]}
    assert [m["n"] for m in pooled["medians"]] == [1000, 4000]
    assert pooled["medians"] == direct["medians"]
    assert pooled["time_growth_exponent"] == pytest.approx(direct["time_growth_exponent"], abs=EXACT)


def test_pooling_refuses_a_start_counted_twice_and_a_foreign_file(bench, tmp_path):
    a = _write(tmp_path, "a.json", _rows([1000], [1, 2]))
    with pytest.raises(ValueError, match=r"N = 1000 holds seed\(s\) \[1, 2\] more than once"):
        bench["pooled_summary"]([a, a])
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"rows": []}))
    with pytest.raises(ValueError, match="other.json is not an output of this script"):
        bench["pooled_summary"]([str(other)])


def test_from_json_prints_the_pooled_summary_and_names_a_bad_file(bench, tmp_path, capsys):
    a = _write(tmp_path, "a.json", _rows([1000, 4000], [1, 2]))
    bench["main"](["--from-json", a])
    out = json.loads(capsys.readouterr().out)
    assert out["benchmark"] == "pack_relax (pooled)" and out["sources"] == [a]
    assert np.isfinite(out["time_growth_exponent"])
    missing = str(tmp_path / "missing.json")
    with pytest.raises(SystemExit):
        bench["main"](["--from-json", missing])
    assert "missing.json" in capsys.readouterr().err
