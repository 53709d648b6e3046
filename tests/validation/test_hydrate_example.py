"""examples/ex20_hydrate_dissociation.py runs and returns a before/after table (tiny pack)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ex20_hydrate_dissociation.py"
#: Tiny pack: the example's physics is tested in test_hydrate.py; here only that it runs end to end.
N_GRAINS = 60


def _load():
    spec = importlib.util.spec_from_file_location("ex20_hydrate_dissociation", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_example_20_table_has_before_and_after_rows():
    res = _load().run(n=N_GRAINS, saturations=(0.2,), force_tol=1e-6)
    assert res.converged and [r[2] for r in res.rows] == ["before", "after"]
