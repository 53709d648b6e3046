"""Tests of validation.hydrate: quartz + hydrate grain packs and the dissociation protocol."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import emt
from validation import hydrate as h

#: Small packs keep CI short (the machine is shared; a 300-grain run takes ~1.5 min under load): one
#: hydrate run and one hydrate-free frame are shared by the tests below; the slow test uses N = 1000.
N_GRAINS = 120
#: Fixed seed: same inputs -> same numbers.
SEED = 1
#: Looser relaxation tolerance than the study default (1e-8): K, G of a 300-grain pack change by far less
#: than the sample-to-sample scatter (several %) between 1e-6 and 1e-8, and the runs take half the time.
FORCE_TOL = 1e-6
#: The measured S_h of a 300-grain pack differs from the target because the relaxed phi differs from the
#: nominal 0.64 by about +-0.01 and n_h is rounded: |dS_h| <= (1 - S_h) dphi / (1 - phi)^2 ~ 0.06 at S_h = 0.3.
SATURATION_TOLERANCE = 0.06
#: Relaxation pressure tolerance is 1e-6 relative; 1e-5 leaves room for the final stress evaluation.
PRESSURE_TOLERANCE = 1e-5
#: Re-relaxing an already relaxed pack at its own pressure moves grains by at most the force tolerance:
#: the moduli agree to about that relative size.
IDENTITY = 1e-5
#: Round-off of the contact-averaged grain's algebra (power means and the nu inversion).
ROUND_OFF = 1e-12


@pytest.fixture(scope="module")
def run():
    spec = h.HydrateSpec(n=N_GRAINS, hydrate_saturation=0.3, seed=SEED, force_tol=FORCE_TOL)
    return h.dissociate_pack(spec)


@pytest.fixture(scope="module")
def frame_spec():
    return h.HydrateSpec(n=N_GRAINS, hydrate_saturation=0.0, seed=SEED, force_tol=FORCE_TOL)


@pytest.fixture(scope="module")
def frame(frame_spec):
    """The hydrate-free pack of the same seed, relaxed at the same p' (before stage only)."""
    return h.relax_stage(h.hydrate_pack(frame_spec), frame_spec.effective_pressure, "before", frame_spec)


def test_grain_count_volume_balance():
    n_h = h.hydrate_grain_count(1000, 0.25, 0.64)
    x = n_h / (1000 + n_h)          # equal mean grain volume: number share = volume share
    s_h = 0.64 * x / (1 - 0.64 * (1 - x))
    assert s_h == pytest.approx(0.25, abs=1e-3)   # rounding of n_h to an integer: <= 1/1000 relative


def test_grain_count_zero_without_hydrate():
    assert h.hydrate_grain_count(300, 0.0, 0.64) == 0


def test_grain_count_scales_with_size_ratio_cubed():
    assert h.hydrate_grain_count(8000, 0.2, 0.64, 2.0) == round(h.hydrate_grain_count(8000, 0.2, 0.64) / 8)


def test_spec_rejects_saturation_above_range():
    with pytest.raises(ValueError, match=r"hydrate_saturation = 0.7 is outside the allowed range \[0, 0.6\]"):
        h.HydrateSpec(hydrate_saturation=0.7)


def test_spec_rejects_pore_pressure_rise_beyond_effective_pressure():
    with pytest.raises(ValueError, match="pore_pressure_rise"):
        h.HydrateSpec(effective_pressure=1e6, pore_pressure_rise=1e6)


def test_hydrate_pack_is_seeded():
    spec = h.HydrateSpec(n=50, hydrate_saturation=0.3, seed=SEED)
    a, b = h.hydrate_pack(spec), h.hydrate_pack(spec)
    np.testing.assert_array_equal(a.material, b.material)
    np.testing.assert_array_equal(a.positions, b.positions)


def test_hydrate_pack_counts():
    spec = h.HydrateSpec(n=50, hydrate_saturation=0.3)
    p = h.hydrate_pack(spec)
    assert int(np.sum(p.material == h.HYDRATE)) == h.hydrate_grain_count(50, 0.3, spec.solid_fraction)
    assert p.grains == (emt.QUARTZ, emt.HYDRATE)


def test_remove_hydrate_keeps_only_sediment():
    p = h.hydrate_pack(h.HydrateSpec(n=50, hydrate_saturation=0.3))
    q = h.remove_hydrate(p)
    assert q.n == 50 and np.all(q.material == 0) and q.grains == (emt.QUARTZ,)


def test_contact_averaged_grain_of_one_material_is_that_material():
    p = h.hydrate_pack(h.HydrateSpec(n=50, hydrate_saturation=0.0))
    g = h.contact_averaged_grain(p, np.array([0, 1]), np.array([2, 3]))
    assert g.shear_modulus == pytest.approx(emt.QUARTZ.shear_modulus, rel=ROUND_OFF)
    assert g.poisson_ratio == pytest.approx(emt.QUARTZ.poisson_ratio, rel=ROUND_OFF)


def test_contact_averaged_grain_lies_between_materials():
    p = h.hydrate_pack(h.HydrateSpec(n=50, hydrate_saturation=0.3))
    i, j = np.arange(0, 40, 2), np.arange(1, 41, 2)
    g = h.contact_averaged_grain(p, i, j)
    assert emt.HYDRATE.shear_modulus < g.shear_modulus < emt.QUARTZ.shear_modulus


def test_both_stages_converge(run):
    assert run.before.converged and run.after.converged and run.converged


def test_stages_reach_their_pressures(run):
    assert run.before.pressure == pytest.approx(run.spec.effective_pressure, rel=PRESSURE_TOLERANCE)
    assert run.after.pressure == pytest.approx(run.spec.effective_pressure_after, rel=PRESSURE_TOLERANCE)


def test_measured_saturation_near_target(run):
    assert run.before.hydrate_saturation == pytest.approx(0.3, abs=SATURATION_TOLERANCE)


def test_after_stage_has_no_hydrate(run):
    assert run.after.n_hydrate == 0 and run.after.hydrate_saturation == 0.0
    assert run.after.n_sediment == N_GRAINS


def test_pressure_drop_alone_softens_the_frame(frame, frame_spec):
    # S_h = 0: dissociation reduces to the effective-pressure drop p' -> p' - Delta u
    res = h.dissociate_pack(frame_spec, relaxed=frame)
    assert res.after.bulk < res.before.bulk and res.after.shear < res.before.shear


def test_soft_hydrate_grains_lower_moduli_at_same_pressure(run, frame):
    # load-bearing hydrate grains (G = 3.3 GPa) replace quartz contacts (G = 45 GPa) in the skeleton:
    # at the same p' the hydrate-bearing pack is softer (the sphere model's result; docs/hydrate.md)
    assert run.before.bulk < frame.bulk and run.before.shear < frame.shear


def test_pack_moduli_below_affine_hertz_mindlin(run):
    # relaxed (non-affine) moduli cannot exceed the affine EMT estimate on the same p, phi, Z (DESIGN)
    for st in (run.before, run.after):
        assert st.bulk < st.emt_hertz_mindlin.bulk and st.shear < st.emt_hertz_mindlin.shear


def test_frame_compacts_when_hydrate_disappears(run):
    # the quartz frame loses 30 % of the pore volume's load-bearing grains: it must compact on re-relaxation
    assert run.volumetric_strain > 0 and run.after.frame_solid_fraction > run.before.frame_solid_fraction


def test_frictional_stage_has_load_bearing_contacts():
    # frictional packs hold with fewer than 4 contacts per grain; Z uses the 2-contact rattler rule
    spec = h.HydrateSpec(n=60, hydrate_saturation=0.2, seed=SEED, force_tol=FORCE_TOL, protocol="frictional",
                         solid_fraction=0.57)
    st = h.relax_stage(h.hydrate_pack(spec), spec.effective_pressure, "before", spec)
    assert st.converged and st.coordination > h.FRICTIONAL_MIN_CONTACTS and st.rattler_fraction < 1


def test_study_rows_have_before_and_after(run):
    rows = h._rows(run)
    assert [r[2] for r in rows] == ["before", "after"] and len(rows[0]) == len(h.ROW_HEADER)


def test_zero_hydrate_zero_pressure_rise_reproduces_pack(frame, frame_spec):
    # the hydrate effect at zero strength: S_h = 0 and Delta u = 0 leave the relaxed pack unchanged
    res = h.dissociate_pack(dataclasses.replace(frame_spec, pore_pressure_rise=0.0), relaxed=frame)
    assert res.after.coordination == res.before.coordination
    assert res.after.bulk == pytest.approx(res.before.bulk, rel=IDENTITY)


@pytest.mark.slow
def test_study_sweep_large():
    """Opt-in study: S_h from 0 to 0.4 at N = 1000 (slow; 318 s measured on the shared 2-core machine)."""
    res = h.dissociation_study(h.STUDY_SATURATIONS, h.HydrateSpec(n=1000, seed=SEED))
    assert res.converged and len(res.rows) == 2 * len(h.STUDY_SATURATIONS)
    for run in res.runs:
        assert run.before.hydrate_saturation == pytest.approx(run.spec.hydrate_saturation, abs=SATURATION_TOLERANCE)
        for st in (run.before, run.after):
            assert st.bulk < st.emt_hertz_mindlin.bulk and st.shear < st.emt_hertz_mindlin.shear
    # softer hydrate grains: at the same p' the before-stage shear modulus falls with S_h
    shear_before = [run.before.shear for run in res.runs]
    assert all(a > b for a, b in zip(shear_before, shear_before[1:]))
