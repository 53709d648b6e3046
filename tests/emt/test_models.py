"""EMT models of random packs: identities, limits, scaling, hand-worked values, bad input."""

import numpy as np
import pytest
from scipy.optimize import brentq

import emt
from emt import GLASS, QUARTZ, Grain

#: Algebraically identical closed forms evaluated along different paths: only round-off differs.
ROUNDOFF_RTOL = 1e-12
#: Hand-worked values below were computed with 5-6 significant digits.
HAND_RTOL = 1e-4

STATE = dict(pressure=1e6, solid_fraction=0.64, coordination=6.0)   # glass state used in the report
PRESSURES = np.array([1e3, 3e4, 1e6, 2e7])
SOLID_FRACTIONS = np.array([0.58, 0.62, 0.64, 0.66])
COORDINATIONS = np.array([5.2, 6.0, 7.5, 10.0])


def _grid():
    return np.meshgrid(PRESSURES, SOLID_FRACTIONS, COORDINATIONS, indexing="ij")


# ----------------------------------------------------------------------------- identities
def test_walton_rough_equals_hertz_mindlin_no_slip():
    p, phi, z = _grid()
    w = emt.walton_moduli(GLASS, p, phi, z, variant="rough")
    h = emt.hertz_mindlin_moduli(GLASS, p, phi, z, no_slip_fraction=1.0)
    np.testing.assert_allclose(w.bulk, h.bulk, rtol=ROUNDOFF_RTOL)
    np.testing.assert_allclose(w.shear, h.shear, rtol=ROUNDOFF_RTOL)


def test_walton_smooth_equals_hertz_mindlin_frictionless():
    p, phi, z = _grid()
    w = emt.walton_moduli(QUARTZ, p, phi, z, variant="smooth")
    h = emt.hertz_mindlin_moduli(QUARTZ, p, phi, z, no_slip_fraction=0.0)
    np.testing.assert_allclose(w.bulk, h.bulk, rtol=ROUNDOFF_RTOL)
    np.testing.assert_allclose(w.shear, h.shear, rtol=ROUNDOFF_RTOL)


def test_walton_smooth_shear_to_bulk_ratio_is_three_fifths():
    m = emt.walton_moduli(GLASS, *_grid(), variant="smooth")
    np.testing.assert_allclose(m.shear / m.bulk, 0.6, rtol=ROUNDOFF_RTOL)


@pytest.mark.parametrize("nu", [-0.3, 0.0, 0.2, 0.45])
def test_hertz_mindlin_ratio_is_consistent_derivation(nu):
    # From S4 eqs. 20, 21, 28: G/K = (3/5)(5 - 4 nu)/(2 - nu) with no slip.
    g = Grain(shear_modulus=10e9, poisson_ratio=nu, density=2000.0)
    m = emt.hertz_mindlin_moduli(g, **STATE)
    assert m.shear / m.bulk == pytest.approx(0.6 * (5 - 4 * nu) / (2 - nu), rel=ROUNDOFF_RTOL)


def test_s4_printed_equals_consistent_form_at_zero_poisson_ratio():
    g = Grain(shear_modulus=10e9, poisson_ratio=0.0, density=2000.0)
    a, b = emt.s4_printed_moduli(g, **STATE), emt.hertz_mindlin_moduli(g, **STATE)
    assert (a.bulk, a.shear) == pytest.approx((b.bulk, b.shear), rel=ROUNDOFF_RTOL)


def test_s4_printed_shear_departs_from_consistent_form_at_nonzero_poisson_ratio():
    a, b = emt.s4_printed_moduli(GLASS, **STATE), emt.hertz_mindlin_moduli(GLASS, **STATE)
    nu = GLASS.poisson_ratio
    # printed G/K = 3 (5 - 3 nu)/10 = 1.32 vs consistent 1.4 at nu = 0.2
    assert a.shear / a.bulk == pytest.approx(0.3 * (5 - 3 * nu), rel=ROUNDOFF_RTOL)
    assert a.shear / b.shear == pytest.approx(0.3 * (5 - 3 * nu) / (0.6 * (5 - 4 * nu) / (2 - nu)), rel=ROUNDOFF_RTOL)
    assert abs(a.shear / b.shear - 1.0) > 0.05


def test_s4_eq31_bulk_equals_hertz_mindlin_bulk():
    p, phi, z = _grid()
    np.testing.assert_allclose(emt.s4_printed_moduli(GLASS, p, phi, z).bulk,
                               emt.hertz_mindlin_moduli(GLASS, p, phi, z).bulk, rtol=ROUNDOFF_RTOL)


def test_digby_zero_bond_equals_walton_smooth():
    p, phi, z = _grid()
    d = emt.digby_moduli(GLASS, p, phi, z, bond_ratio=0.0)
    w = emt.walton_moduli(GLASS, p, phi, z, variant="smooth")
    np.testing.assert_allclose(d.bulk, w.bulk, rtol=ROUNDOFF_RTOL)
    np.testing.assert_allclose(d.shear, w.shear, rtol=ROUNDOFF_RTOL)


@pytest.mark.parametrize("bond_ratio", [1e-6, 1e-3, 0.01, 0.1, 0.5])
def test_digby_contact_radius_solves_its_cubic(bond_ratio):
    p = PRESSURES
    d = emt.digby_approach_ratio(GLASS, p, 0.64, 6.0, bond_ratio)
    q = 3 * np.pi * (1 - GLASS.poisson_ratio) * p / (2 * 6.0 * 0.64 * GLASS.shear_modulus)
    residual = (d**3 + 1.5 * bond_ratio**2 * d - q) / q
    # relative residual of the root: each term is computed to a few ulps, so 1e-12 of Q is round-off
    np.testing.assert_allclose(residual, 0.0, atol=ROUNDOFF_RTOL)


def test_pair_fluctuation_is_walton_smooth_times_its_factors():
    p, phi, z = _grid()
    pf = emt.pair_fluctuation_moduli(GLASS, p, phi, z)
    w = emt.walton_moduli(GLASS, p, phi, z, variant="smooth")
    fg, fl = emt.pair_fluctuation_factors(z)
    np.testing.assert_allclose(pf.shear / w.shear, fg, rtol=ROUNDOFF_RTOL)
    # affine frictionless: lambda_aff = G_aff, K_aff = (5/3) G_aff
    np.testing.assert_allclose(pf.bulk / w.bulk, (fl + 2 * fg / 3) / (5 / 3), rtol=ROUNDOFF_RTOL)


def test_pair_fluctuation_shear_vanishes_near_z_5_1():
    root = brentq(lambda z: emt.pair_fluctuation_factors(z)[0], 4.5, 6.0)
    assert 5.0 < root < emt.PAIR_FLUCTUATION_MIN_COORDINATION


def test_pair_fluctuation_shear_positive_over_validity_range():
    z = np.linspace(emt.PAIR_FLUCTUATION_MIN_COORDINATION, 12.0, 200)
    assert np.all(emt.pair_fluctuation_moduli(GLASS, 1e6, 0.64, z).shear > 0)


def test_pair_fluctuation_shear_well_below_affine_at_z6():
    # Jenkins et al. (2005) / S4 Sec. 6: fluctuations reduce G strongly at low Z.
    fg, _ = emt.pair_fluctuation_factors(6.0)
    assert 0.2 < fg < 0.5


def test_s4_pair_fluctuation_with_zero_coefficients_is_affine():
    p, phi, z = _grid()
    a = emt.s4_pair_fluctuation_moduli(GLASS, p, phi, z, 0.0, 0.0, 0.0)
    b = emt.hertz_mindlin_moduli(GLASS, p, phi, z)
    np.testing.assert_allclose(a.bulk, b.bulk, rtol=ROUNDOFF_RTOL)
    np.testing.assert_allclose(a.shear, b.shear, rtol=ROUNDOFF_RTOL)


# ----------------------------------------------------------------------------- scaling
MODELS = {
    "hertz_mindlin": lambda g, p, phi, z: emt.hertz_mindlin_moduli(g, p, phi, z, 0.5),
    "walton_rough": lambda g, p, phi, z: emt.walton_moduli(g, p, phi, z, "rough"),
    "digby": lambda g, p, phi, z: emt.digby_moduli(g, p, phi, z, 0.02),
    "pair_fluctuation": emt.pair_fluctuation_moduli,
    "s4_printed": emt.s4_printed_moduli,
}


@pytest.mark.parametrize("name", [n for n in MODELS if n != "digby"])
def test_eightfold_pressure_doubles_moduli(name):
    a = MODELS[name](GLASS, 1e5, 0.63, 6.5)
    b = MODELS[name](GLASS, 8e5, 0.63, 6.5)
    assert (b.bulk, b.shear) == pytest.approx((2 * a.bulk, 2 * a.shear), rel=ROUNDOFF_RTOL)


def test_digby_zero_bond_eightfold_pressure_doubles_moduli():
    a = emt.digby_moduli(GLASS, 1e5, 0.63, 6.5, 0.0)
    b = emt.digby_moduli(GLASS, 8e5, 0.63, 6.5, 0.0)
    assert (b.bulk, b.shear) == pytest.approx((2 * a.bulk, 2 * a.shear), rel=ROUNDOFF_RTOL)


@pytest.mark.parametrize("name", list(MODELS))
def test_scaling_grain_modulus_and_pressure_scales_moduli(name):
    lam = 7.3
    g2 = Grain(shear_modulus=lam * GLASS.shear_modulus, poisson_ratio=GLASS.poisson_ratio, density=GLASS.density)
    a = MODELS[name](GLASS, 2e5, 0.62, 7.0)
    b = MODELS[name](g2, lam * 2e5, 0.62, 7.0)
    assert (b.bulk, b.shear) == pytest.approx((lam * a.bulk, lam * a.shear), rel=ROUNDOFF_RTOL)


# ----------------------------------------------------------------------------- hand-worked values
def test_overlap_s4_eq29_by_hand():
    # 3 pi (0.8)(1e6) / (2 * 29e9 * 6 * 0.64) = 7.539822e6 / 2.22720e11 = 3.385337e-5; ^(2/3) = 1.046489e-3
    assert emt.contact_overlap_ratio(GLASS, **STATE) == pytest.approx(1.046489e-3, rel=HAND_RTOL)


def test_hertz_mindlin_glass_by_hand():
    # K: Z^2 phi^2 G^2 p = 36 * 0.4096 * 8.41e20 * 1e6 = 1.240105e28; / (18 pi^2 0.8^2 = 113.6978)
    #    = 1.090702e26; cube root = 4.777881e8 Pa.  G = 3 K (5 - 4 nu)/(5 (2 - nu)) = 1.4 K = 6.689033e8 Pa.
    m = emt.hertz_mindlin_moduli(GLASS, **STATE)
    assert (m.bulk, m.shear) == pytest.approx((4.777881e8, 6.689033e8), rel=HAND_RTOL)


def test_digby_glass_by_hand():
    # a/R = 0.01: d^3 + 1.5e-4 d = 3.385337e-5 -> d = 0.0308050; b/R = sqrt(d^2 + 1e-4) = 0.0323875.
    # S_n/R = 4 * 29e9 * 0.0323875 / 0.8 = 4.69619e9; S_t/R = 8 * 29e9 * 0.01 / 1.8 = 1.288889e9.
    # K = 6 * 0.64 * S_n/R / (12 pi) = 4.78351e8; G = 3.84 (S_n/R + 1.5 S_t/R) / (20 pi) = 4.05166e8 [Pa].
    m = emt.digby_moduli(GLASS, **STATE, bond_ratio=0.01)
    assert (m.bulk, m.shear) == pytest.approx((4.78351e8, 4.05166e8), rel=HAND_RTOL)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("bad, match", [
    (dict(pressure=-1.0), "pressure"),
    (dict(solid_fraction=1.2), "solid_fraction"),
    (dict(solid_fraction=0.0), "solid_fraction"),
    (dict(coordination=-3.0), "coordination"),
    (dict(pressure=np.nan), "pressure"),
])
def test_bad_state_raises(name, bad, match):
    state = {**STATE, **bad}
    with pytest.raises(ValueError, match=match):
        MODELS[name](GLASS, state["pressure"], state["solid_fraction"], state["coordination"])


def test_pair_fluctuation_below_validity_raises():
    with pytest.raises(ValueError, match="validity limit"):
        emt.pair_fluctuation_moduli(GLASS, 1e6, 0.64, np.array([6.0, 5.0]))


def test_pair_fluctuation_below_validity_flagged_as_nan():
    m = emt.pair_fluctuation_moduli(GLASS, 1e6, 0.64, np.array([6.0, 5.0, 4.0]), on_invalid="nan")
    assert np.isfinite(m.shear[0]) and np.all(np.isnan(m.shear[1:])) and np.all(np.isnan(m.bulk[1:]))


@pytest.mark.parametrize("f", [-0.1, 1.5])
def test_slip_factor_outside_unit_interval_raises(f):
    with pytest.raises(ValueError, match="no_slip_fraction"):
        emt.hertz_mindlin_moduli(GLASS, **STATE, no_slip_fraction=f)


def test_unknown_walton_variant_raises():
    with pytest.raises(ValueError, match="variant"):
        emt.walton_moduli(GLASS, **STATE, variant="sticky")


def test_digby_bond_ratio_outside_range_raises():
    with pytest.raises(ValueError, match="bond_ratio"):
        emt.digby_moduli(GLASS, **STATE, bond_ratio=-0.1)


def test_incompressible_grain_is_rejected():
    with pytest.raises(ValueError, match="poisson_ratio"):
        Grain(shear_modulus=29e9, poisson_ratio=0.5, density=2500.0)


def test_models_broadcast_over_state_arrays():
    m = emt.hertz_mindlin_moduli(GLASS, PRESSURES[:, None], 0.64, COORDINATIONS[None, :])
    assert m.bulk.shape == (4, 4) and m.shear.shape == (4, 4)
