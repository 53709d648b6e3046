"""Empirical laws, state relations, effective stress and Gassmann substitution."""

import numpy as np
import pytest

import emt
from emt import GLASS, QUARTZ, Moduli

#: Algebraically identical expressions: round-off only.
ROUNDOFF_RTOL = 1e-12
#: Hand-worked values with 5-6 significant digits.
HAND_RTOL = 1e-5


def test_void_ratio_roundtrip():
    phi = np.array([0.55, 0.6, 0.64])
    np.testing.assert_allclose(emt.solid_fraction_from_void_ratio(emt.void_ratio(phi)), phi, rtol=ROUNDOFF_RTOL)


def test_hardin_void_ratio_functions_by_hand():
    # (2.17 - 0.6)^2 / 1.6 = 2.4649 / 1.6 = 1.540563; (2.97 - 0.6)^2 / 1.6 = 5.6169 / 1.6 = 3.510563 (S4 eq. 13)
    assert emt.hardin_void_ratio_function(0.6, "round") == pytest.approx(1.540563, rel=HAND_RTOL)
    assert emt.hardin_void_ratio_function(0.6, "angular") == pytest.approx(3.510563, rel=HAND_RTOL)


def test_hardin_richart_in_si_matches_psi_form():
    # Hardin & Richart (1963): G[psi] = 2630 f(e) sigma[psi]^0.5; at 100 kPa = 14.50377 psi, e = 0.6:
    # G = 2630 * 1.540563 * 3.808382 = 15430.22 psi = 1.063884e8 Pa.
    a, n, pref = emt.HARDIN_RICHART_ROUND
    assert emt.hardin_shear_modulus(0.6, 1e5, a, n, "round", pref) == pytest.approx(1.063884e8, rel=HAND_RTOL)


def test_hardin_rejects_void_ratio_beyond_its_fit():
    with pytest.raises(ValueError, match="void_ratio"):
        emt.hardin_void_ratio_function(2.5, "round")


def test_makse_coordination_at_reference_pressure_is_seven():
    # S4 eq. 34: Z = 6 + (p / 0.06 MPa)^(1/3) -> 7 at p = 0.06 MPa
    assert emt.coordination_from_pressure(6e4) == pytest.approx(7.0, rel=ROUNDOFF_RTOL)


def test_coordination_from_solid_fraction_at_jamming_is_critical():
    assert emt.coordination_from_solid_fraction(0.639, 8.0) == 6.0


def test_coordination_from_solid_fraction_below_jamming_raises():
    with pytest.raises(ValueError, match="solid_fraction"):
        emt.coordination_from_solid_fraction(0.60, 8.0)


def test_bishop_fully_saturated_equals_terzaghi():
    # S_r = 1: sigma - u_a + (u_a - u_w) = sigma - u_w
    sigma, ua, uw = 2e5, 1e5, 4e4
    assert emt.bishop_effective_stress(sigma, ua, ua - uw, 1.0) == pytest.approx(
        emt.terzaghi_effective_stress(sigma, uw), rel=ROUNDOFF_RTOL)


def test_bishop_rejects_saturation_above_one():
    with pytest.raises(ValueError, match="saturation"):
        emt.bishop_effective_stress(1e5, 0.0, 1e4, 1.2)


def test_intergranular_stress_limits_s4_eq39():
    # S_r = 1: bulk-water region only, sigma* = sigma + s; S_r = S_rm: menisci only, sigma* = sigma + sigma_m
    assert emt.intergranular_stress(1e5, 2e4, 1.0, 0.2, 5e3) == pytest.approx(1.2e5, rel=ROUNDOFF_RTOL)
    assert emt.intergranular_stress(1e5, 2e4, 0.2, 0.2, 5e3) == pytest.approx(1.05e5, rel=ROUNDOFF_RTOL)


def test_intergranular_stress_below_residual_saturation_raises():
    with pytest.raises(ValueError, match="saturation"):
        emt.intergranular_stress(1e5, 2e4, 0.1, 0.2, 5e3)


def test_cubic_lattice_shear_s4_eq40_scales_as_cube_root_of_stress():
    a = emt.cubic_lattice_shear_modulus(1e5, 1e-3, 1e-6, 1e9)
    b = emt.cubic_lattice_shear_modulus(8e5, 1e-3, 1e-6, 1e9)
    assert b == pytest.approx(2 * a, rel=ROUNDOFF_RTOL)


def test_gassmann_empty_pores_give_dry_modulus():
    kd = np.array([1e7, 1e8, 1e9])
    np.testing.assert_allclose(emt.gassmann_bulk_modulus(kd, QUARTZ.bulk_modulus, 0.0, 0.6), kd, rtol=ROUNDOFF_RTOL)


def test_gassmann_zero_frame_gives_reuss_suspension():
    kf, k0, phi = 2.25e9, QUARTZ.bulk_modulus, 0.6
    reuss = 1.0 / ((1 - phi) / kf + phi / k0)
    assert emt.gassmann_bulk_modulus(0.0, k0, kf, phi) == pytest.approx(reuss, rel=ROUNDOFF_RTOL)


def test_gassmann_matches_textbook_form_by_hand():
    # K_dry = 1e8, K0 = 36.6e9, K_fl = 2.25e9, porosity 0.4:
    # 1e8 + (1 - 1e8/36.6e9)^2 / (0.4/2.25e9 + 0.6/36.6e9 - 1e8/36.6e9^2) = 5.223960e9 Pa
    assert emt.gassmann_bulk_modulus(1e8, 36.6e9, 2.25e9, 0.6) == pytest.approx(5.223960e9, rel=HAND_RTOL)


def test_gassmann_keeps_shear_modulus():
    dry = Moduli(1e8, 7e7)
    assert emt.gassmann_moduli(dry, QUARTZ.bulk_modulus, 2.25e9, 0.6).shear == dry.shear


def test_saturated_speeds_with_void_fluid_equal_dry_speeds():
    dry, phi = emt.hertz_mindlin_moduli(GLASS, 1e5, 0.62, 6.5), 0.62
    sat = emt.saturated_wave_speeds(dry, GLASS, 0.0, 0.0, phi)
    vp, vs = emt.wave_speeds(dry, phi * GLASS.density)
    assert (sat.p, sat.s) == pytest.approx((vp, vs), rel=ROUNDOFF_RTOL)


def test_saturation_raises_p_speed_of_a_loose_pack():
    dry, phi = emt.hertz_mindlin_moduli(GLASS, 1e5, 0.62, 6.5), 0.62
    sat = emt.saturated_wave_speeds(dry, GLASS, 2.25e9, 1000.0, phi)
    assert sat.p > emt.wave_speeds(dry, phi * GLASS.density).p


def test_gassmann_rejects_fluid_stiffer_than_mineral():
    with pytest.raises(ValueError, match="fluid_bulk"):
        emt.gassmann_bulk_modulus(1e8, 36.6e9, 40e9, 0.6)
