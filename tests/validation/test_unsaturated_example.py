"""examples/ex21_unsaturated_column.py: the wetting branch is stiffer where S4 Sec. 7 says it can be."""

from __future__ import annotations

import importlib.util
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "ex21_unsaturated_column.py"


def _load():
    spec = importlib.util.spec_from_file_location("ex21_unsaturated_column", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_example_21_wetting_branch_stiffer_above_water_table():
    ex = _load()
    profile, loop = ex.run()
    s = ex.summary(profile, loop)
    assert s["wetting_stiffer_depth_m"] is not None and s["max_vs_gain_m_s"] > 0


def test_example_21_bishop_never_gives_stiffer_wetting():
    ex = _load()
    profile, loop = ex.run()
    assert not ex.summary(profile, loop)["bishop_wetting_ever_stiffer"]


def test_example_21_law_variant_also_stiffer_on_wetting():
    ex = _load()
    lp = ex.law_profile()
    assert (lp.s_speed["wetting"] > lp.s_speed["drying"]).any()
