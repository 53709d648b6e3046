"""Fixtures of the validation tests: the reduced CI scene and one end-to-end run of it."""

from pathlib import Path

import pytest

TINY = Path(__file__).with_name("tiny.toml")


@pytest.fixture(scope="session")
def tiny_scene():
    from validation.scenes import load_scene

    return load_scene(TINY)


@pytest.fixture(scope="session")
def tiny_results(tiny_scene, tmp_path_factory):
    """One serial end-to-end run of the tiny scene (cached in a session temp dir)."""
    from validation.pipeline import run

    cache = tmp_path_factory.mktemp("cache")
    return run(tiny_scene, cache=cache, workers=1, progress=False), cache


def _variant(pack=None, preset=None, effects=None):
    from validation.scenes import load_scene, parse_scene

    d = load_scene(TINY).to_dict()
    d["pack"].update(pack or {})
    d["preset"].update(preset or {})
    if effects is not None:
        d["effects"] = effects
    return parse_scene(d)


@pytest.fixture(scope="session")
def lattice_scene():
    """FCC lattice packs (32 grains): cheap deterministic cases for sweep-engine tests."""
    return _variant(pack=dict(kind="lattice", lattice="fcc", lattice_cells=2, diameters=[1e-3, 1e-3],
                              pressures=[1e5, 3e5, 1e6, 3e6, 1e7, 3e7], held_out_pressures=[]))


@pytest.fixture(scope="session")
def small_random_scene():
    """Four random packs of 50 grains at high pressures: a few seconds each (for the interrupted sweep)."""
    return _variant(pack=dict(pressures=[1e6, 2e6, 4e6, 8e6], held_out_pressures=[]), preset=dict(pack_size=50))
