"""Cyclic simple shear and incremental stress probes of frictional packs (pack.response.cyclic)."""

from __future__ import annotations

import numpy as np
import pytest

import emt
import pack
from pack.response.cyclic import (cyclic_shear, demobilised, elastic_limit, incremental_response,
                                  loop_secant_damping, shear_path)

SEED = 3                # fixed: same input + seed -> same numbers
N_GRAINS = 150          # small enough for CI; a cell wide enough for the springs of pack.advance
PRESSURE = 1e5          # [Pa]
FRICTION = 0.5
#: The issue's acceptance: at the smallest amplitude the secant equals the linear-response G within 5 %.
SMALL_AMPLITUDE_RTOL = 0.05
#: Relaxation noise of the loop measures: the unbalanced forces (force_tol 1e-8) and the mean-stress tolerance
#: (1e-8 p) bias tau by ~1e-8 p = 1e-3 Pa, i.e. D and G/Gmax by ~1e-3 Pa / (G gamma_a) ~ 5e-6 at gamma_a = 1e-6
#: (G ~ 2e8 Pa); 1e-5 leaves a factor 2 of margin.
NOISE = 1e-5
#: Mean-stress tolerance of the constant-mean-stress relaxations (pack.response.cyclic.PRESSURE_TOL), with
#: margin for the contact stress being evaluated after the last FIRE step.
PRESSURE_RTOL = 1e-7
TINY_BUDGET = 5         # FIRE steps: far too few to relax a strain step


@pytest.fixture(scope="module")
def dense_pack():
    """A frictionless-prepared pack with friction switched on and no spring loaded (Combe & Roux 2000)."""
    state = pack.random_pack(n=N_GRAINS, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=SEED)
    comp = pack.compress(state, grains=emt.GLASS, pressure=PRESSURE)
    assert comp.converged
    return demobilised(comp.state, FRICTION)


@pytest.fixture(scope="module")
def mobilised_pack():
    """The same grains compressed with friction: contacts sit on the Coulomb cone."""
    state = pack.random_pack(n=N_GRAINS, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=SEED)
    comp = pack.compress(state, grains=emt.GLASS, pressure=PRESSURE, protocol="frictional", friction=FRICTION)
    assert comp.converged
    return comp.state


@pytest.fixture(scope="module")
def sweep(dense_pack):
    return cyclic_shear(dense_pack, [1e-6, 1e-4, 1e-3], FRICTION, cycles=1, steps_per_quarter=3)


def test_cyclic_shear_converges_and_records_every_step(sweep):
    assert sweep.converged
    for lp in sweep.loops:
        assert lp.converged.all() and lp.strain.size == 1 + 3 + 4 * 3
        assert lp.strain[0] == 0.0 and np.isclose(lp.strain.max(), lp.amplitude)


def test_secant_at_smallest_amplitude_is_the_linear_response(sweep, dense_pack):
    # the start sticks everywhere: a 1e-6 cycle is elastic, its secant the prestressed tangent C_55
    tangent = pack.moduli(dense_pack).stiffness[4, 4]
    assert abs(sweep.secant_shear[0] / tangent - 1) < SMALL_AMPLITUDE_RTOL
    assert abs(sweep.modulus_reduction[0] - 1) < SMALL_AMPLITUDE_RTOL


def test_modulus_falls_and_damping_rises_with_amplitude(sweep):
    g, d = sweep.modulus_reduction, sweep.damping
    assert np.all(np.diff(g) <= NOISE) and g[-1] < 0.9
    assert np.all(d >= -NOISE) and np.all(np.diff(d) >= -NOISE) and d[-1] > d[0]
    assert sweep.sliding_fraction[-1] > sweep.sliding_fraction[0]


def test_constant_mean_stress_is_held(sweep):
    for lp in sweep.loops:
        assert np.all(np.abs(lp.pressure / sweep.pressure - 1) < PRESSURE_RTOL)


def test_constant_volume_keeps_the_cell_volume(dense_pack):
    r = cyclic_shear(dense_pack, [1e-5], FRICTION, cycles=1, steps_per_quarter=2, control="constant-volume",
                     linear_shear=1.0)
    assert r.converged and np.all(r.loops[0].volumetric_strain == 0.0)


def test_mobilised_friction_slides_at_the_smallest_amplitude(mobilised_pack, sweep):
    """Friction mobilised while compressing: contacts on the cone slide at once (seed 002), where the
    demobilised start sticks everywhere at 1e-6.

    How much the sliding lowers the secant at 1e-6 depends on the pack and on the round-off of the machine that
    prepared it, so it is not asserted here: G/G_max 0.905, D 0.031 for the 500-grain pack of
    docs/measurements.md; below 0.95 for this 150-grain pack on one machine, 1.002 (a one-cycle loop that
    ratchets: loop_closure -0.016, D -0.004) on another."""
    r = cyclic_shear(mobilised_pack, [1e-6], FRICTION, cycles=1, steps_per_quarter=3)
    assert r.converged and r.start_sliding_fraction > 0
    assert r.sliding_fraction[0] > 0 and sweep.sliding_fraction[0] == 0


def test_same_inputs_give_the_same_numbers(dense_pack):
    a = cyclic_shear(dense_pack, [1e-4], FRICTION, cycles=1, steps_per_quarter=2, linear_shear=1.0)
    b = cyclic_shear(dense_pack, [1e-4], FRICTION, cycles=1, steps_per_quarter=2, linear_shear=1.0)
    assert np.array_equal(a.loops[0].stress, b.loops[0].stress)


def test_staged_history_continues_on_one_pack(dense_pack):
    r = cyclic_shear(dense_pack, [1e-5, 1e-4], FRICTION, cycles=1, steps_per_quarter=2, history="staged",
                     linear_shear=1.0)
    assert r.converged and r.loops[1].stress[0] == r.loops[0].stress[-1]
    with pytest.raises(ValueError, match="increase strictly"):
        cyclic_shear(dense_pack, [1e-4, 1e-5], FRICTION, history="staged")


def test_a_budget_too_small_is_reported(dense_pack):
    r = cyclic_shear(dense_pack, [1e-4], FRICTION, cycles=1, steps_per_quarter=1, max_iterations=TINY_BUDGET,
                     linear_shear=1.0)
    assert not r.converged and not r.loops[0].converged[1:].any()


@pytest.mark.parametrize("kwargs, match", [
    (dict(amplitudes=[0.0]), r"amplitudes\[0\] = 0.0 is outside"),
    (dict(amplitudes=[0.2]), r"amplitudes\[0\] = 0.2 is outside the allowed range \(0, 0.05\]"),
    (dict(friction=-1.0), "friction = -1.0"),
    (dict(cycles=0), "cycles = 0"),
    (dict(steps_per_quarter=1.5), "steps_per_quarter = 1.5"),
    (dict(control="undrained"), "control = 'undrained'"),
    (dict(plane="xx"), "plane = 'xx'"),
    (dict(history="lab"), "history = 'lab'"),
    (dict(force_tol=0.0), "force_tol = 0.0"),
])
def test_bad_input_names_the_value(dense_pack, kwargs, match):
    args = dict(amplitudes=[1e-5], friction=FRICTION) | kwargs
    with pytest.raises(ValueError, match=match):
        cyclic_shear(dense_pack, **args)


# ---- loop measures: identities ------------------------------------------------------------------------
def test_shear_path_closes_every_cycle():
    g, c = shear_path(2e-4, 3, 4)
    assert g.size == 4 + 3 * 16 and np.isclose(g[3], 2e-4) and np.isclose(g[-1], 2e-4)
    for k in (1, 2, 3):
        cyc = g[c == k]
        assert np.isclose(cyc.min(), -2e-4) and np.isclose(cyc[-1], 2e-4)


def test_damping_of_an_elastic_perfectly_plastic_loop():
    # Masing loop of an elastic-perfectly-plastic element: a parallelogram, W_D = 4 tau_y (g_a - g_y), so
    # D = (2 / pi) (1 - g_y / g_a) exactly (the trapezoidal rule is exact on its straight edges)
    G, gy, ga = 1e8, 2e-5, 1e-4
    ty = G * gy
    g = np.array([ga, ga - 2 * gy, -ga, -ga + 2 * gy, ga])
    tau = np.array([ty, -ty, -ty, ty, ty])
    secant, damping = loop_secant_damping(g, tau)
    assert np.isclose(secant, ty / ga, rtol=1e-14)
    assert np.isclose(damping, 2 / np.pi * (1 - gy / ga), rtol=1e-14)


def test_an_elastic_loop_dissipates_nothing():
    g = np.concatenate([np.linspace(1e-4, -1e-4, 9), np.linspace(-1e-4, 1e-4, 9)[1:]])
    secant, damping = loop_secant_damping(g, 5e7 * g)
    assert np.isclose(secant, 5e7, rtol=1e-14) and abs(damping) < 1e-14


def test_a_loop_run_backwards_gives_negative_damping():
    g = np.array([1e-4, 0.0, -1e-4, 0.0, 1e-4])
    tau = 1e8 * g + np.array([0.0, 1e3, 0.0, -1e3, 0.0])   # descending branch above: energy gained
    assert loop_secant_damping(g, tau)[1] < 0


# ---- incremental response ------------------------------------------------------------------------------
INCREMENTAL_AMPLITUDES = (1e-3, 0.1, 0.4)
#: A demobilised pack's 1e-3 p probe is elastic: the irreversible strain is the relaxation noise, ~1e-8 p / K
#: over ~1e-3 p / K, i.e. ~1e-5 of the total; 1e-3 leaves a wide margin below the 10 % threshold.
ELASTIC_SHARE = 1e-3


@pytest.fixture(scope="module")
def incremental(dense_pack):
    return incremental_response(dense_pack, FRICTION, amplitudes=INCREMENTAL_AMPLITUDES, directions=4)


def test_incremental_response_converges(incremental):
    assert incremental.converged and incremental.strain.shape == (3, 4, 2)
    assert np.isclose(incremental.pressure, PRESSURE, rtol=1e-6)


def test_small_probes_of_a_demobilised_pack_are_reversible(incremental):
    assert incremental.irreversible_share[0] < ELASTIC_SHARE
    assert incremental.irreversible_share[-1] > incremental.irreversible_share[0]


def test_response_to_a_pressure_probe_is_compressive(incremental):
    # theta = 0: d sigma = Delta I, the volume shrinks (compression-positive d eps_v > 0) with no deviator
    assert incremental.strain[0, 0, 0] > 0
    assert abs(incremental.strain[0, 0, 1]) < 0.1 * incremental.strain[0, 0, 0]
    np.testing.assert_allclose(incremental.elastic, incremental.strain - incremental.irreversible)


def test_mobilised_pack_is_irreversible_at_small_probes(mobilised_pack):
    # friction mobilised while compressing: a 1e-3 p probe already leaves a plastic strain (seeds 001, 002),
    # orders of magnitude above the demobilised pack's relaxation noise
    r = incremental_response(mobilised_pack, FRICTION, amplitudes=(1e-3,), directions=4)
    assert r.converged and r.start_sliding_fraction > 0
    assert r.irreversible_share[0] > 10 * ELASTIC_SHARE


def test_elastic_limit_statuses():
    amp, eps = [1e-3, 1e-2, 1e-1], [1e-6, 1e-5, 1e-4]
    assert elastic_limit(amp, [0.2, 0.3, 0.5], eps)[2] == "below-range"
    assert elastic_limit(amp, [0.01, 0.02, 0.05], eps)[2] == "above-range"
    a, e, s = elastic_limit(amp, [0.01, 0.1, 0.5], eps)
    assert s == "found" and np.isclose(a, 1e-2) and np.isclose(e, 1e-5)


def test_incremental_bad_input(dense_pack):
    with pytest.raises(ValueError, match="must increase strictly"):
        incremental_response(dense_pack, FRICTION, amplitudes=(0.1, 0.01))
    with pytest.raises(ValueError, match="diagonal"):
        incremental_response(dense_pack, FRICTION, stress=np.ones((3, 3)) * 1e5)
    with pytest.raises(ValueError, match=r"amplitudes\[0\] = 0.9"):
        incremental_response(dense_pack, FRICTION, amplitudes=(0.9,))


# ---- the target (opt in: python -m pytest -m slow) -------------------------------------------
TARGET_GRAINS = 500
TARGET_AMPLITUDES = np.logspace(-6, -3, 7)
#: G/G_max at 1e-3 must fall below this (the issue's target).
TARGET_REDUCTION = 0.9


@pytest.mark.slow
def test_cyclic_shear_target_500_grains():
    state = pack.random_pack(n=TARGET_GRAINS, diameters=(0.9e-3, 1.1e-3), distribution="uniform", seed=1)
    comp = pack.compress(state, grains=emt.GLASS, pressure=PRESSURE)
    r = cyclic_shear(demobilised(comp.state, FRICTION), TARGET_AMPLITUDES, FRICTION)
    assert r.converged
    assert np.all(np.diff(r.modulus_reduction) <= NOISE) and r.modulus_reduction[-1] < TARGET_REDUCTION
    assert abs(r.modulus_reduction[0] - 1) < SMALL_AMPLITUDE_RTOL
    assert np.all(r.damping >= -NOISE) and np.all(np.diff(r.damping) >= -NOISE) and r.damping[-1] > r.damping[0]


def test_an_elastic_loop_closes(sweep):
    """The demobilised 1e-6 loop is elastic: it closes to the relaxation noise, far below OPEN_LOOP."""
    from pack.response.cyclic import OPEN_LOOP
    assert sweep.loop_closure.shape == sweep.amplitudes.shape
    assert abs(sweep.loop_closure[0]) < 100 * NOISE < OPEN_LOOP and not sweep.open_loops[0]


def test_loop_closure_of_a_ratcheting_loop():
    """A loop whose stress drifts by 5 % of its range is open; the measure is signed (identities)."""
    from pack.response.cyclic import OPEN_LOOP, loop_closure
    t = np.linspace(0.0, 2.0 * np.pi, 401)
    assert loop_closure(np.cos(t)) == pytest.approx(0.0, abs=1e-15)
    drift = np.cos(t) + 0.1 * t / (2.0 * np.pi)  # ends 0.1 above its start; range 2 + ~0.05
    assert loop_closure(drift) > OPEN_LOOP and loop_closure(-drift) == pytest.approx(-loop_closure(drift))
    assert loop_closure(np.zeros(5)) == 0.0  # no stress change: nothing to close
