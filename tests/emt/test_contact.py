"""Hertz normal and Mindlin tangential contact laws of emt.contact."""

import numpy as np
import pytest

from emt import GLASS, QUARTZ
from emt import contact as c

#: Hand-worked values below carry 6-7 significant digits of hand arithmetic.
HAND_RTOL = 1e-5
#: Pure round-off between algebraically identical expressions.
ROUNDOFF_RTOL = 1e-12
#: Central differences with step h = 1e-4 delta: truncation error ~ (h/delta)^2 / 6 ~ 2e-9, round-off
#: ~ eps / 1e-4 ~ 2e-12; 1e-7 leaves a wide margin.
FD_RTOL = 1e-7
FD_STEP = 1e-4

R_GLASS = 0.5e-3   # [m]
R_QUARTZ = 0.8e-3  # [m]


def _pair():
    e = c.effective_young_modulus(GLASS.shear_modulus, GLASS.poisson_ratio, QUARTZ.shear_modulus, QUARTZ.poisson_ratio)
    g = c.effective_shear_modulus(GLASS.shear_modulus, GLASS.poisson_ratio, QUARTZ.shear_modulus, QUARTZ.poisson_ratio)
    r = c.effective_radius(R_GLASS, R_QUARTZ)
    return e, g, r


def test_different_grains_effective_young_by_hand():
    # glass: (1 - 0.2^2) / 69.6e9 = 1.379310e-11; quartz: nu = 19.8/309.6 = 0.0639535,
    # E = 90e9 * 1.0639535 = 95.75581e9, (1 - nu^2)/E = 1.040051e-11; E* = 1/2.419361e-11 = 4.133324e10 Pa.
    e, _, _ = _pair()
    assert e == pytest.approx(4.133324e10, rel=HAND_RTOL)


def test_different_grains_effective_shear_by_hand():
    # (2 - 0.2)/29e9 = 6.206897e-11; (2 - 0.0639535)/45e9 = 4.302326e-11; G* = 1/1.0509223e-10 = 9.515448e9 Pa.
    _, g, _ = _pair()
    assert g == pytest.approx(9.515448e9, rel=HAND_RTOL)


def test_different_grains_effective_radius_by_hand():
    # R* = 0.5 * 0.8 / 1.3 mm = 0.3076923 mm.
    assert c.effective_radius(R_GLASS, R_QUARTZ) == pytest.approx(0.3076923e-3, rel=HAND_RTOL)


def test_pair_constants_are_symmetric_in_the_two_grains():
    e1 = c.effective_young_modulus(GLASS.shear_modulus, GLASS.poisson_ratio, QUARTZ.shear_modulus, QUARTZ.poisson_ratio)
    e2 = c.effective_young_modulus(QUARTZ.shear_modulus, QUARTZ.poisson_ratio, GLASS.shear_modulus, GLASS.poisson_ratio)
    g1 = c.effective_shear_modulus(GLASS.shear_modulus, GLASS.poisson_ratio, QUARTZ.shear_modulus, QUARTZ.poisson_ratio)
    g2 = c.effective_shear_modulus(QUARTZ.shear_modulus, QUARTZ.poisson_ratio, GLASS.shear_modulus, GLASS.poisson_ratio)
    assert (e1, g1) == pytest.approx((e2, g2), rel=ROUNDOFF_RTOL)


@pytest.mark.parametrize("overlap", [1e-9, 3e-7, 2e-6])
def test_identical_grains_reduce_to_s4_eqs_20_21(overlap):
    d = 1e-3
    g, nu = GLASS.shear_modulus, GLASS.poisson_ratio
    e = c.effective_young_modulus(g, nu, g, nu)
    gs = c.effective_shear_modulus(g, nu, g, nu)
    r = c.effective_radius(d / 2, d / 2)
    kn_s4 = g * np.sqrt(d) * np.sqrt(overlap) / (1.0 - nu)          # S4 eq. 20
    kt_s4 = 2.0 * g * np.sqrt(d) * np.sqrt(overlap) / (2.0 - nu)    # S4 eq. 21
    assert c.hertz_stiffness(overlap, e, r) == pytest.approx(kn_s4, rel=ROUNDOFF_RTOL)
    assert c.mindlin_stiffness(overlap, gs, r) == pytest.approx(kt_s4, rel=ROUNDOFF_RTOL)


@pytest.mark.parametrize("overlap", [1e-8, 1e-6, 5e-6])
def test_force_is_energy_derivative(overlap):
    e, _, r = _pair()
    h = FD_STEP * overlap
    fd = (c.hertz_energy(overlap + h, e, r) - c.hertz_energy(overlap - h, e, r)) / (2 * h)
    assert fd == pytest.approx(c.hertz_force(overlap, e, r), rel=FD_RTOL)


@pytest.mark.parametrize("overlap", [1e-8, 1e-6, 5e-6])
def test_normal_stiffness_is_force_derivative(overlap):
    e, _, r = _pair()
    h = FD_STEP * overlap
    fd = (c.hertz_force(overlap + h, e, r) - c.hertz_force(overlap - h, e, r)) / (2 * h)
    assert fd == pytest.approx(c.hertz_stiffness(overlap, e, r), rel=FD_RTOL)


def test_no_contact_gives_exact_zeros():
    e, g, r = _pair()
    delta = np.array([-1e-6, 0.0])
    for f in (c.hertz_force(delta, e, r), c.hertz_energy(delta, e, r), c.hertz_stiffness(delta, e, r),
              c.mindlin_stiffness(delta, g, r)):
        assert np.all(f == 0.0)


def test_contact_laws_broadcast_over_pairs():
    e, g, r = _pair()
    delta = np.linspace(0.0, 1e-6, 7)
    assert c.hertz_force(delta, e, r).shape == (7,)
    assert c.mindlin_stiffness(delta, np.full(7, g), r).shape == (7,)


@pytest.mark.parametrize("overlap", [1e-8, 1e-6, 5e-6])
def test_hertz_laws_are_their_prefactors_times_the_overlap_powers(overlap):
    """F = (4/3 E* sqrt R*) delta^(3/2) and U = (8/15 E* sqrt R*) delta^(5/2), evaluated in the order the
    pack's per-pair prefactors use, so the two agree to the last bit."""
    e, _, r = _pair()
    assert c.hertz_force(overlap, e, r) == c.hertz_force_prefactor(e, r) * overlap * np.sqrt(overlap)
    assert c.hertz_energy(overlap, e, r) == c.hertz_energy_prefactor(e, r) * overlap * overlap * np.sqrt(overlap)
    assert c.hertz_force_prefactor(e, r) == pytest.approx(4.0 / 3.0 * e * np.sqrt(r), rel=ROUNDOFF_RTOL)
    assert c.hertz_energy_prefactor(e, r) == pytest.approx(0.4 * c.hertz_force_prefactor(e, r), rel=ROUNDOFF_RTOL)
