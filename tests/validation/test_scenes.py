"""Scene schema: loading, validation errors that name key path / value / allowed range, effects resolution."""

import re
import tomllib
from pathlib import Path

import pytest

from validation.scenes import (EFFECTS, HYDRATE_HABITS, SCHEMA, SceneError, load_scene, parse_scene, resolve_effects,
                               scene_names)

README = Path(__file__).resolve().parents[2] / "validation" / "scenes" / "README.md"


def _quick_data():
    return load_scene("quick").to_dict()


@pytest.mark.parametrize("name", ["quick", "standard", "reference"])
def test_presets_ship_and_load(name):
    assert name in scene_names()
    assert load_scene(name).preset.name == name


def test_every_shipped_scene_loads():
    for name in scene_names():
        assert load_scene(name).name


def test_presets_are_the_same_study():
    quick, ref = load_scene("quick"), load_scene("reference")
    assert quick.effects == ref.effects
    assert quick.pack.protocols == ref.pack.protocols
    assert ref.preset.pack_size > quick.preset.pack_size


def test_round_trip_through_plain_data():
    s = load_scene("quick")
    assert parse_scene(s.to_dict()) == s


def test_hash_changes_with_content_only():
    s = load_scene("quick")
    assert parse_scene(s.to_dict()).hash == s.hash
    assert s.with_preset(pack_size=151).hash != s.hash


def test_unknown_key_names_path_and_allowed_keys():
    d = _quick_data()
    d["pack"]["sizee"] = 3
    with pytest.raises(SceneError, match=r"pack\.sizee: unknown key; allowed keys are .*pressures"):
        parse_scene(d)


def test_unknown_section_is_rejected():
    d = _quick_data()
    d["colum"] = {}
    with pytest.raises(SceneError, match="colum: unknown key"):
        parse_scene(d)


def test_wrong_type_names_path_and_value():
    d = _quick_data()
    d["preset"]["pack_size"] = "big"
    with pytest.raises(SceneError, match=r"preset\.pack_size = 'big' is invalid; allowed: an integer"):
        parse_scene(d)


def test_unphysical_value_names_element_and_range():
    d = _quick_data()
    d["pack"]["pressures"] = [1e5, -5.0]
    with pytest.raises(SceneError, match=re.escape("pack.pressures[1] = -5.0 is invalid; allowed: (0, 1e+09)")):
        parse_scene(d)


def test_bool_is_not_a_number():
    d = _quick_data()
    d["column"]["height"] = True
    with pytest.raises(SceneError, match=r"column\.height = True"):
        parse_scene(d)


def test_missing_required_key():
    d = _quick_data()
    del d["pack"]["pressures"]
    with pytest.raises(SceneError, match=r"pack\.pressures: missing required key"):
        parse_scene(d)


def test_unknown_effect_lists_allowed():
    d = _quick_data()
    d["effects"]["enabled"] = ["gravity", "magic"]
    with pytest.raises(SceneError, match=r"effects\.enabled\[1\] = 'magic' is invalid; allowed: one of 'tangential'"):
        parse_scene(d)


def test_parameter_of_an_effect_that_is_off_is_an_error():
    d = _quick_data()
    d["effects"]["suction"] = 1e4
    with pytest.raises(SceneError, match=r"effects\.suction = 10000.0 is invalid; allowed only when 'suction'"):
        parse_scene(d)


def test_effect_on_needs_its_parameter():
    d = _hydrate_data()
    del d["effects"]["hydrate_habit"], d["effects"]["hydrate_saturation"]
    with pytest.raises(SceneError) as exc:
        parse_scene(d)
    assert exc.value.errors == (
        "effects.hydrate_habit: missing; required because effect 'hydrate' is in effects.enabled",
        "effects.hydrate_saturation: missing; required because effect 'hydrate' is in effects.enabled")


def _hydrate_data(**effects):
    """The quick scene with frictional packs only and the hydrate effect on (``effects`` replace its keys)."""
    d = _quick_data()
    d["pack"]["protocols"] = ["frictional"]
    d["effects"]["enabled"] = [e for e in d["effects"]["enabled"] if e != "strain_dependence"] + ["hydrate"]
    del d["effects"]["strain_start"]
    d["effects"].update(hydrate_habit="cementing", hydrate_saturation=0.1)
    d["effects"].update(effects)
    return d


@pytest.mark.parametrize("habit", HYDRATE_HABITS)
def test_hydrate_effect_resolves_habit_and_saturation(habit):
    o = resolve_effects(parse_scene(_hydrate_data(hydrate_habit=habit, hydrate_saturation=0.25)))
    assert (o.pack.hydrate_habit, o.pack.hydrate_saturation) == (habit, 0.25)
    assert "hydrate" in o.effects


def test_hydrate_habits_are_the_habits_of_the_physics():
    import emt
    import validation.hydrate

    assert HYDRATE_HABITS == emt.HYDRATE_HABITS == validation.hydrate.HABITS


def test_hydrate_needs_frictional_packs_only():
    d = _hydrate_data()
    d["pack"]["protocols"] = ["frictionless", "frictional"]
    with pytest.raises(SceneError, match=re.escape("pack.protocols = ['frictionless', 'frictional'] is invalid; "
                                                   "allowed: ['frictional'] with effect 'hydrate'")):
        parse_scene(d)


def test_hydrate_refuses_frictionless_packs():
    d = _hydrate_data()
    d["pack"]["protocols"] = ["frictionless"]
    d["effects"]["enabled"].remove("friction")
    del d["effects"]["friction"]
    with pytest.raises(SceneError) as exc:
        parse_scene(d)
    assert exc.value.errors == (("pack.protocols = ['frictionless'] is invalid; allowed: ['frictional'] with effect "
                                 "'hydrate' (the habits are put in a relaxed frictional frame, "
                                 "validation.hydrate.apply_habit)"),)


def test_unknown_hydrate_habit_lists_the_habits():
    with pytest.raises(SceneError, match=re.escape("effects.hydrate_habit = 'veins' is invalid; allowed: one of "
                                                   "'pore-filling', 'load-bearing', 'cementing', 'coating'")):
        parse_scene(_hydrate_data(hydrate_habit="veins"))


@pytest.mark.parametrize("saturation", [0.7, -0.1])
def test_hydrate_saturation_outside_its_range_is_refused(saturation):
    with pytest.raises(SceneError, match=re.escape(f"effects.hydrate_saturation = {saturation!r} is invalid; "
                                                   "allowed: [0, 0.6]")):
        parse_scene(_hydrate_data(hydrate_saturation=saturation))


def test_hydrate_and_strain_dependence_are_exclusive():
    d = _hydrate_data(strain_start="prepared")
    d["effects"]["enabled"].append("strain_dependence")
    with pytest.raises(SceneError, match=re.escape("allowed: 'hydrate' or 'strain_dependence', not both")):
        parse_scene(d)


def test_hydrate_fraction_is_an_unknown_key():
    d = _hydrate_data(hydrate_fraction=0.2)
    with pytest.raises(SceneError, match=re.escape("effects.hydrate_fraction: unknown key (did you mean "
                                                   "'hydrate_saturation'?)")):
        parse_scene(d)


def test_frictional_protocol_needs_friction_effect():
    d = _quick_data()
    d["effects"]["enabled"] = ["tangential", "gravity"]
    del d["effects"]["friction"]
    with pytest.raises(SceneError, match=r"pack\.protocols .*'frictional' only when 'friction'"):
        parse_scene(d)


def test_custom_material_needs_its_moduli():
    d = _quick_data()
    d["grains"] = {"material": "custom", "shear_modulus": 30e9, "density": 2600.0}
    with pytest.raises(SceneError, match=r"grains\.poisson_ratio: missing"):
        parse_scene(d)


def test_held_out_pressures_are_not_fit_pressures():
    d = _quick_data()
    d["pack"]["held_out_pressures"] = [d["pack"]["pressures"][0]]
    with pytest.raises(SceneError, match=r"pack\.held_out_pressures"):
        parse_scene(d)


def test_load_error_names_the_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('name = "bad"\n[pack]\npressures = [1e5]\nseeds = [1.5]\n')
    with pytest.raises(SceneError, match=r"bad\.toml: pack\.seeds\[0\] = 1\.5 is invalid; allowed: an integer"):
        load_scene(f)


def test_invalid_toml_is_a_scene_error(tmp_path):
    f = tmp_path / "broken.toml"
    f.write_text("name = \n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(f)


def test_readme_documents_every_key_and_effect():
    text = README.read_text()
    for section, keys in SCHEMA.items():
        if section:
            assert f"[{section}]" in text
        for key in keys:
            assert f"`{key}`" in text, key
    for effect in EFFECTS:
        assert f"`{effect}`" in text, effect


def test_shipped_scenes_are_valid_toml_files():
    root = README.parent
    for f in root.glob("*.toml"):
        tomllib.loads(f.read_text())


def test_effects_resolve_once_into_frozen_options():
    o = resolve_effects(load_scene("quick"))
    with pytest.raises(AttributeError):
        o.pack.tangential = False  # frozen dataclass


def test_effect_off_resolves_to_no_option():
    d = _quick_data()
    d["pack"]["protocols"] = ["frictionless"]
    d["effects"] = {"enabled": ["gravity"]}
    o = resolve_effects(parse_scene(d))
    assert (o.pack.tangential, o.pack.friction, o.pack.hydrate_habit, o.pack.hydrate_saturation,
            o.column.water_table) == (False, None, None, None, None)
    assert o.pack.dof_per_grain == 3
    assert o.moduli.tangential is False


def test_suction_is_bishop_effective_stress():
    d = _quick_data()
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["suction"]
    d["effects"].update(suction=2e4, saturation=0.25)
    o = resolve_effects(parse_scene(d))
    assert o.pack.pressure_shift == 0.25 * 2e4  # S_r s, S4 eq. 38
    assert o.column.suction_stress == 0.25 * 2e4


def test_empty_scene_reports_every_missing_key_at_once(tmp_path):
    f = tmp_path / "empty.toml"
    f.write_text("")
    with pytest.raises(SceneError) as exc:
        load_scene(f)
    assert exc.value.errors == ("name: missing required key (Scene name (used in reports and file names))",
                                "pack.pressures: missing required key (Confining pressures used in the law fit)")
    assert str(exc.value).startswith(f"{f}: 2 errors:\n")


def test_every_error_of_a_scene_is_reported():
    d = _quick_data()
    d["pack"]["sizee"] = 3
    d["preset"]["pack_size"] = "big"
    d["column"]["height"] = -1.0
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["magic"]
    magic = len(d["effects"]["enabled"]) - 1
    with pytest.raises(SceneError) as exc:
        parse_scene(d)
    text = str(exc.value)
    assert len(exc.value.errors) == 4 and text.startswith("4 errors:")
    for part in ("pack.sizee: unknown key", "preset.pack_size = 'big'", "column.height = -1.0",
                 f"effects.enabled[{magic}] = 'magic'"):
        assert part in text, part


@pytest.mark.parametrize("section, key, suggestion", [
    ("pack", "pressure", "pressures"), ("preset", "packsize", "pack_size"), ("column", "hieght", "height"),
    ("", "colum", "column")])
def test_misspelled_key_suggests_the_nearest(section, key, suggestion):
    d = _quick_data()
    (d[section] if section else d)[key] = {} if key == "colum" else 1.0
    with pytest.raises(SceneError, match=re.escape(f"unknown key (did you mean {suggestion!r}?)")):
        parse_scene(d)


def test_misspelled_effect_suggests_the_nearest():
    d = _quick_data()
    d["effects"]["enabled"] = ["tangential", "gravty"]
    with pytest.raises(SceneError, match=re.escape("(did you mean 'gravity'?)")):
        parse_scene(d)


def test_cli_prints_every_scene_error(tmp_path, capsys):
    from validation.cli import main

    f = tmp_path / "bad.toml"
    f.write_text('name = "bad"\n[pack]\npressure = [1e5]\nseeds = [-1]\n')
    assert main(["sweep", str(f), "--no-cache"]) == 1
    err = capsys.readouterr().err
    assert "3 errors:" in err and "pack.pressure: unknown key (did you mean 'pressures'?)" in err
    assert "pack.seeds[0] = -1 is invalid" in err and "pack.pressures: missing required key" in err


# ---- fuzzing: random mutations of a valid scene raise only SceneError ---------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ_EXAMPLES = 150
"""Mutated scenes per property: each loads in about a millisecond, so the property costs well under a second."""
FUZZ = settings(max_examples=FUZZ_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers(-10**12, 10**12) | st.floats(allow_nan=True)
                           | st.text(max_size=8), lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=6)
"""Any TOML/JSON-like value: what a hand-edited file may put where a number, list or table belongs."""
QUICK_TEXT = (README.parent / "quick.toml").read_text()


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))


@FUZZ
@given(data=st.data())
def test_mutated_scene_data_raises_only_scene_errors(data):
    d = _quick_data()
    for _ in range(data.draw(st.integers(1, 4))):
        paths = list(_paths(d))
        path = data.draw(st.sampled_from(paths))
        parent = d
        for k in path[:-1]:
            parent = parent[k]
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "replace":
            parent[path[-1]] = data.draw(JSON_VALUES)
        elif action == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[data.draw(st.text(min_size=1, max_size=8))] = data.draw(JSON_VALUES)
    try:
        parse_scene(d)
    except SceneError as exc:
        assert exc.errors and all(isinstance(e, str) and e for e in exc.errors)


@FUZZ
@given(cut=st.integers(0, len(QUICK_TEXT)), length=st.integers(0, 40), insert=st.text(max_size=12))
def test_mutated_scene_text_raises_only_scene_errors(tmp_path_factory, cut, length, insert):
    f = tmp_path_factory.mktemp("fuzz") / "scene.toml"
    f.write_text(QUICK_TEXT[:cut] + insert + QUICK_TEXT[cut + length:])
    try:
        load_scene(f)
    except SceneError:
        pass


def test_prestress_effect_and_the_spring_network_model_contradict_each_other():
    d = {"name": "x", "pack": {"pressures": [1e5], "moduli_model": "spring-network"},
         "effects": {"enabled": ["geometric_stiffness"]}}
    with pytest.raises(SceneError, match="moduli_model"):
        parse_scene(d)
