"""End to end on the reduced CI scene, and effects: off costs nothing, on at zero strength changes nothing."""

import dataclasses
import json

import numpy as np
import pytest

import validation.pipeline as pipeline
from validation.pipeline import PackCaseResult, pack_cases, run, run_column, run_pack_case
from validation.scenes import parse_scene, resolve_effects


def _cases(scene):
    """The scene's pack cases, with its options resolved once."""
    return pack_cases(scene, resolve_effects(scene))


def test_every_stage_ran(tiny_results):
    results, _ = tiny_results
    assert [(s.name, s.status) for s in results.stages] == [
        ("emt", "ok"), ("packs", "ok"), ("theory", "ok"), ("law", "ok"), ("columns", "ok"), ("checks", "ok")]


def test_results_record_effects_timings_and_provenance(tiny_results, tiny_scene):
    results, _ = tiny_results
    assert results.effects == tuple(sorted(tiny_scene.effects.enabled))
    assert results.scene_hash == tiny_scene.hash
    assert results.seeds == tiny_scene.pack.seeds
    assert {"numpy", "scipy", "scikit-fem", "python"} <= set(results.versions)
    assert all(s.wall_time >= 0 for s in results.stages)
    assert all(set(c.times) >= {"compress", "moduli"} for c in results.packs)


def test_results_serialise_to_json(tiny_results):
    results, _ = tiny_results
    data = json.loads(results.to_json())
    assert data["scene_hash"] == results.scene_hash and len(data["packs"]) == len(results.packs)


def test_law_has_fit_residuals_and_held_out_check(tiny_results, tiny_scene):
    results, _ = tiny_results
    (law,) = results.laws
    assert law.fit_points == len(tiny_scene.pack.pressures) * len(tiny_scene.pack.seeds)
    assert law.held_out_pressures == tiny_scene.pack.held_out_pressures
    assert np.all(np.isfinite(law.held_out_error_shear))


def test_column_predicts_and_simulates(tiny_results, tiny_scene):
    results, _ = tiny_results
    (col,) = results.columns
    assert len(col.arrival_times) == len(tiny_scene.column.receivers) == len(col.predicted_times)
    assert len(col.frequencies) == tiny_scene.column.modes == len(col.exact_frequencies)


def test_non_converged_case_is_reported_not_dropped(tiny_scene):
    scene = tiny_scene.with_preset(max_iterations=5)
    case = _cases(scene)[0]
    r = run_pack_case(case)
    assert r.status == "not-converged" and not r.converged and "did not converge" in r.message


def test_stage_failure_is_a_reported_item(tiny_scene, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(pipeline, "run_emt", broken)
    res = run(tiny_scene, stages=("emt",), progress=False)
    assert res.stage("emt").status == "failed" and "boom" in res.stage("emt").message


class _Recorder:
    """Wrap the pack entry points run_pack_case calls, so the options each receives are recorded."""

    def __init__(self, monkeypatch):
        import pack

        self.calls = {}
        for name in ("compress", "moduli", "contact_network"):
            fn = getattr(pack, name)

            def wrapped(*args, _fn=fn, _name=name, **kwargs):
                self.calls[_name] = kwargs
                return _fn(*args, **kwargs)

            monkeypatch.setattr(pack, name, wrapped)


def _scene_with(tiny_scene, enabled):
    d = tiny_scene.to_dict()
    d["effects"] = {"enabled": enabled}
    return parse_scene(d)


def test_tangential_off_runs_three_dof_per_grain(tiny_scene, monkeypatch):
    rec = _Recorder(monkeypatch)
    scene = _scene_with(tiny_scene, ["gravity"])
    r = run_pack_case(_cases(scene)[-1])
    assert rec.calls["moduli"]["tangential"] is False
    assert r.dof_per_grain == 3


def test_tangential_on_runs_six_dof_per_grain(tiny_scene, monkeypatch):
    rec = _Recorder(monkeypatch)
    r = run_pack_case(_cases(tiny_scene)[-1])
    assert rec.calls["moduli"]["tangential"] is True
    assert r.dof_per_grain == 6


def test_moduli_default_to_the_prestressed_tangent(tiny_scene, monkeypatch):
    """What a probe or a wave measures is the default; the spring network is an idealisation a scene names."""
    rec = _Recorder(monkeypatch)
    run_pack_case(_cases(tiny_scene)[-1])
    assert rec.calls["moduli"]["geometric_stiffness"] is True


def test_the_spring_network_idealisation_is_named_by_the_scene(tiny_scene, monkeypatch):
    d = tiny_scene.to_dict()
    d["pack"]["moduli_model"] = "spring-network"
    rec = _Recorder(monkeypatch)
    run_pack_case(_cases(parse_scene(d))[-1])
    assert rec.calls["moduli"]["geometric_stiffness"] is False


def test_frictionless_protocol_gets_no_friction(tiny_scene, monkeypatch):
    rec = _Recorder(monkeypatch)
    run_pack_case(_cases(tiny_scene)[-1])
    assert rec.calls["compress"]["friction"] is None and rec.calls["compress"]["protocol"] == "frictionless"


def test_suction_at_zero_strength_reproduces_the_dry_pack(tiny_scene):
    d = tiny_scene.to_dict()
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["suction"]
    d["effects"].update(suction=0.0, saturation=0.5)
    wet = run_pack_case(_cases(parse_scene(d))[-1])
    dry = run_pack_case(_cases(tiny_scene)[-1])
    assert wet == dry


def _column(results, scene, **column):
    import emt

    law = emt.ElasticLaw.from_json(results.laws[0].law_json)
    s = scene.replace("column", **column) if column else scene
    return run_column(s, resolve_effects(s), law, "frictionless")


REPEAT_TOL = 1e-12
"""Relative difference allowed between two runs of the SAME column: ARPACK's random start vector (modes)
and the wave solve differ at round-off (~1e-15) from run to run; anything physical is far larger."""


def _same_column(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "times":
            continue
        if isinstance(x, tuple) and x and isinstance(x[0], float):
            np.testing.assert_allclose(x, y, rtol=REPEAT_TOL, atol=0, err_msg=f.name)
        else:
            assert x == y, f.name
    return True


def test_zero_surcharge_reproduces_no_surcharge(tiny_results, tiny_scene):
    results, _ = tiny_results
    d = tiny_scene.to_dict()
    d["column"].pop("surcharge", None)
    assert _same_column(_column(results, parse_scene(d)), _column(results, tiny_scene, surcharge=0.0))


def test_water_table_below_the_column_reproduces_the_dry_column(tiny_results, tiny_scene):
    results, _ = tiny_results
    d = tiny_scene.to_dict()
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["pore_pressure"]
    d["effects"]["water_table"] = 2.0 * tiny_scene.column.height
    wet = parse_scene(d)
    assert resolve_effects(wet).column.water_table == 2.0 * tiny_scene.column.height
    assert _same_column(_column(results, wet), _column(results, tiny_scene))


def test_suction_at_zero_strength_reproduces_the_dry_column(tiny_results, tiny_scene):
    results, _ = tiny_results
    d = tiny_scene.to_dict()
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["suction"]
    d["effects"].update(suction=0.0, saturation=1.0)
    assert _same_column(_column(results, parse_scene(d)), _column(results, tiny_scene))


def test_suction_stiffens_the_column(tiny_results, tiny_scene):
    results, _ = tiny_results
    d = tiny_scene.to_dict()
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["suction"]
    d["effects"].update(suction=2e4, saturation=0.5)
    wet, dry = _column(results, parse_scene(d)), _column(results, tiny_scene)
    assert wet.shear_speed[0] > dry.shear_speed[0]


def test_gravity_off_runs_no_newton_solve(tiny_results, tiny_scene):
    results, _ = tiny_results
    s = _scene_with(tiny_scene, ["tangential", "z_evolution"]).replace("column", surcharge=1e5)
    col = _column(results, s)
    assert col.geostatic_method == "uniform" and col.newton_iterations == 0 and col.converged
    assert _column(results, tiny_scene).geostatic_method == "newton"


HYDRATE_PACK_SIZE = 120
"""Quartz grains of the hydrate effect's frame: the frictional protocol needs about 100 grains to jam
reliably; 120 keeps each case near a second."""
HYDRATE_PRESSURE = 1e6
"""Confining pressure of the hydrate cases [Pa]: the habit study's p' (validation.hydrate.HabitSpec)."""
HYDRATE_SATURATION = 0.1
"""S_h of the hydrate cases [-]: the study's first non-zero saturation, within every habit's reach."""
HYDRATE_SATURATION_TOL = 0.02
"""Measured against requested S_h [-]: load-bearing spheres are inserted whole, so the last one overshoots the
target by at most its own volume; the first spheres fill the largest pores (about a grain radius), one grain
volume over the pore volume is phi / ((1 - phi) N) = 0.58 / (0.42 x 120) = 0.012, below 0.02."""


def _hydrate_scene(tiny_scene, habit=None, saturation=None):
    """Frictional quartz packs of the tiny scene, with the hydrate effect when ``habit`` is given."""
    d = tiny_scene.to_dict()
    d["grains"] = {"material": "quartz"}
    d["pack"]["protocols"] = ["frictional"]
    d["effects"] = {"enabled": ["tangential", "friction", "gravity", "z_evolution"], "friction": 0.3}
    d["preset"]["pack_size"] = HYDRATE_PACK_SIZE
    if habit is not None:
        d["effects"]["enabled"].append("hydrate")
        d["effects"].update(hydrate_habit=habit, hydrate_saturation=saturation)
    return parse_scene(d)


def _hydrate_case(tiny_scene, habit=None, saturation=None):
    return next(c for c in _cases(_hydrate_scene(tiny_scene, habit, saturation)) if c.pressure == HYDRATE_PRESSURE)


@pytest.fixture(scope="module")
def hydrate_cases(tiny_scene):
    """The hydrate-free frictional frame, and every habit at S_h 0 and at S_h 0.1 (one case each)."""
    from validation.scenes import HYDRATE_HABITS

    out = {"frame": run_pack_case(_hydrate_case(tiny_scene))}
    for habit in HYDRATE_HABITS:
        out[habit, 0.0] = run_pack_case(_hydrate_case(tiny_scene, habit, 0.0))
    for habit in HYDRATE_HABITS:
        out[habit, HYDRATE_SATURATION] = run_pack_case(_hydrate_case(tiny_scene, habit, HYDRATE_SATURATION))
    return out


def test_hydrate_off_records_no_saturation_as_null(hydrate_cases):
    frame = hydrate_cases["frame"]
    assert frame.ok and frame.hydrate_saturation is None
    from validation.cache import strict_json

    data = json.loads(strict_json(frame))
    assert data["hydrate_saturation"] is None
    assert PackCaseResult.from_dict(data).hydrate_saturation is None
    assert frame.frame_solid_fraction is None and frame.frame_coordination is None and frame.bond_coordination is None


def test_hydrate_at_zero_saturation_reproduces_the_frame(hydrate_cases):
    """Exact: at S_h = 0 validation.hydrate.apply_habit returns the relaxed frame itself (no re-relaxation), and
    the same deterministic kernels run on it, so every number is the same float (tolerance 0); the frame the EMT
    is evaluated on is the pack itself, without bonds."""
    from validation.scenes import HYDRATE_HABITS

    frame = hydrate_cases["frame"]
    for habit in HYDRATE_HABITS:
        r = hydrate_cases[habit, 0.0]
        assert r.hydrate_saturation == 0.0, habit
        assert (r.frame_solid_fraction, r.frame_coordination, r.bond_coordination) == (
            frame.solid_fraction, frame.coordination, 0.0), habit
        assert dataclasses.replace(r, hydrate_saturation=None, frame_solid_fraction=None, frame_coordination=None,
                                   bond_coordination=None) == frame, habit


def test_pore_filling_hydrate_leaves_the_drained_frame(hydrate_cases):
    """Pore-filling hydrate is in the pore fluid: the drained pack is the frame, to the last bit."""
    frame, r = hydrate_cases["frame"], hydrate_cases["pore-filling", HYDRATE_SATURATION]
    assert r.ok and r.hydrate_saturation == HYDRATE_SATURATION
    for attr in ("bulk", "shear", "stiffness", "solid_fraction", "coordination", "n"):
        assert getattr(r, attr) == getattr(frame, attr), attr


@pytest.mark.parametrize("habit", ["load-bearing", "cementing"])
def test_load_bearing_and_cementing_hydrate_stiffen_the_frame(hydrate_cases, habit):
    frame, r = hydrate_cases["frame"], hydrate_cases[habit, HYDRATE_SATURATION]
    assert r.ok, r.message
    assert r.shear > frame.shear and r.bulk > frame.bulk
    assert r.solid_fraction > frame.solid_fraction  # hydrate grains or cement are solids
    assert r.hydrate_saturation == pytest.approx(HYDRATE_SATURATION, abs=HYDRATE_SATURATION_TOL)


def test_load_bearing_hydrate_adds_grains(hydrate_cases):
    assert hydrate_cases["load-bearing", HYDRATE_SATURATION].n > hydrate_cases["frame"].n


def _hydrate_theory_row(tiny_scene, hydrate_cases, habit):
    """Stage 3 on the one S_h 0.1 case of ``habit``."""
    from validation.pipeline import compare_theory

    scene = _hydrate_scene(tiny_scene, habit, HYDRATE_SATURATION)
    theory = compare_theory(scene, [hydrate_cases[habit, HYDRATE_SATURATION]], resolve_effects(scene))
    (row,) = theory.rows
    return theory, row


@pytest.mark.parametrize("habit", ["pore-filling", "load-bearing", "cementing", "coating"])
def test_hydrate_packs_are_set_against_the_habit_model(tiny_scene, hydrate_cases, habit):
    """The theory row of a hydrate-bearing pack is emt.hydrate_moduli of its habit at the pack's own p, its
    hydrate-free frame's phi and Z (cement habits: the bonds' Z) and its measured S_h. One case: its mean is its
    own value, and the same arithmetic runs, so the numbers agree exactly (tolerance 0)."""
    import emt
    from validation.hydrate import WATER_BULK_MODULUS

    c = hydrate_cases[habit, HYDRATE_SATURATION]
    assert c.ok, c.message
    theory, row = _hydrate_theory_row(tiny_scene, hydrate_cases, habit)
    assert row.reference_model == "hydrate" and row.hydrate_saturation == c.hydrate_saturation
    assert theory.labels["hydrate"].startswith(f"{habit} hydrate at the measured S_h")
    assert all(theory.labels[k].endswith("sediment grains alone") for k in row.model_bulk if k != "hydrate")
    z = c.bond_coordination if habit in ("cementing", "coating") else c.frame_coordination
    want = emt.hydrate_moduli(emt.QUARTZ, emt.HYDRATE, c.achieved_pressure, c.frame_solid_fraction,
                              c.hydrate_saturation, coordination=z, critical_solid_fraction=c.frame_solid_fraction,
                              fluid_bulk=WATER_BULK_MODULUS, habit=habit).dry
    assert (row.model_bulk["hydrate"], row.model_shear["hydrate"]) == (float(want.bulk), float(want.shear))
    assert "hydrate" not in row.model_notes


def test_pore_filling_model_is_the_frame_hertz_mindlin(tiny_scene, hydrate_cases):
    """Pore-filling hydrate leaves the drained frame: its model is Hertz–Mindlin (no slip) at the pack's own
    (p, phi, Z), the frame-only column (the modified Hashin–Shtrikman join at s = s_c is the end member itself;
    rel. 1e-12: round-off of that join)."""
    _, row = _hydrate_theory_row(tiny_scene, hydrate_cases, "pore-filling")
    assert row.model_bulk["hydrate"] == pytest.approx(row.model_bulk["hertz_mindlin"], rel=1e-12)
    assert row.model_shear["hydrate"] == pytest.approx(row.model_shear["hertz_mindlin"], rel=1e-12)


CEMENT_SHEAR_SCALE = 1e9
"""Shear modulus [Pa] between the two models of a cemented quartz pack at 1 MPa: Hertz–Mindlin (no slip) of the
sediment alone is ~0.5-0.9 GPa at phi ~0.6, Z 4-7 (G ∝ Z^(2/3) p^(1/3)); contact cement of hydrate at S_h 0.1 is
several GPa (Dvorkin & Nur 1996 at alpha ~0.3, Ecker et al. 1998)."""


def test_cemented_pack_is_set_against_contact_cement_not_the_frame(tiny_scene, hydrate_cases):
    theory, row = _hydrate_theory_row(tiny_scene, hydrate_cases, "cementing")
    assert "contact cement" in theory.labels["hydrate"] and "bonds' Z" in theory.labels["hydrate"]
    assert row.model_shear["hydrate"] > CEMENT_SHEAR_SCALE > row.model_shear["hertz_mindlin"]


def test_a_hydrate_run_sets_its_packs_against_the_habit_model(tiny_scene, hydrate_cases):
    """run() on a cemented scene of one pressure: its theory stage is the one of the case alone (the case is
    deterministic, so the numbers are the same floats), and results.json carries S_h and the model used."""
    d = _hydrate_scene(tiny_scene, "cementing", HYDRATE_SATURATION).to_dict()
    d["pack"].update(pressures=[HYDRATE_PRESSURE], held_out_pressures=[])
    results = run(parse_scene(d), workers=1, progress=False, stages=("emt", "packs", "theory"))
    (case,) = results.packs
    assert case == hydrate_cases["cementing", HYDRATE_SATURATION]
    from validation.cache import strict_json

    _, row = _hydrate_theory_row(tiny_scene, hydrate_cases, "cementing")
    (got,) = results.theory.rows
    assert strict_json(got) == strict_json(row) and got.reference_model == "hydrate"  # JSON: NaN == NaN there
    again = pipeline.Results.from_json(results.to_json())
    assert again.packs[0].hydrate_saturation == case.hydrate_saturation
    assert strict_json(again.theory) == strict_json(results.theory)


def test_hydrate_habit_and_saturation_enter_the_cache_key(tiny_scene):
    keys = {_hydrate_case(tiny_scene).key(), _hydrate_case(tiny_scene, "cementing", 0.1).key(),
            _hydrate_case(tiny_scene, "coating", 0.1).key(), _hydrate_case(tiny_scene, "cementing", 0.2).key()}
    assert len(keys) == 4


ENSEMBLE_TOL = 0.05
"""Relative difference allowed between a frictional pack at mu = 0 and a frictionless pack from the same
start: the two protocols use different minimisers (FIRE with a barostat vs L-BFGS/Newton), so they stop
in different jammed states of the same ensemble; seed-to-seed scatter of K, G at N = 100 is ~1-3 %."""


def test_friction_at_zero_strength_reproduces_the_frictionless_pack(tiny_scene):
    d = tiny_scene.to_dict()
    d["pack"]["protocols"] = ["frictionless", "frictional"]
    d["effects"]["enabled"] = d["effects"]["enabled"] + ["friction"]
    d["effects"]["friction"] = 0.0
    cases = _cases(parse_scene(d))
    smooth = run_pack_case([c for c in cases if c.protocol == "frictionless"][-1])
    mu0 = run_pack_case([c for c in cases if c.protocol == "frictional"][-1])
    assert smooth.ok and mu0.ok
    for attr in ("solid_fraction", "coordination", "bulk", "shear"):
        assert abs(getattr(mu0, attr) / getattr(smooth, attr) - 1) < ENSEMBLE_TOL, attr
