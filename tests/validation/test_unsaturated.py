"""Tests of validation.unsaturated: S4 eqs. 38-40 and the V_S(z) column above a water table."""

from __future__ import annotations

import numpy as np
import pytest

import emt
from validation import unsaturated as u

#: Identities evaluated with the same floating-point operations: round-off only.
ROUND_OFF = 1e-12
#: Trapezoidal integration of a piecewise-smooth unit weight on 301 points; the saturated part below the
#: table has constant unit weight, where the trapezoid rule is exact up to round-off.
INTEGRATION = 1e-10


def test_van_genuchten_saturated_at_zero_suction():
    assert u.van_genuchten_saturation(0.0, 2e-4, 4.0, 0.1) == pytest.approx(1.0, abs=ROUND_OFF)


def test_van_genuchten_tends_to_residual():
    s_large = 1e9   # (alpha s)^n = (2e5)^4: the curve is within round-off of S_rm
    assert u.van_genuchten_saturation(s_large, 2e-4, 4.0, 0.1) == pytest.approx(0.1, abs=1e-6)


def test_van_genuchten_rejects_negative_suction():
    with pytest.raises(ValueError, match="suction must be finite and >= 0"):
        u.van_genuchten_saturation(-1.0, 2e-4, 4.0, 0.1)


def test_wetting_branch_holds_less_water():
    curve = u.UnsaturatedSpec().retention
    s = np.linspace(100.0, 2e4, 50)
    assert np.all(curve.wetting.saturation(s) < curve.drying.saturation(s))


def test_intergranular_stress_saturated_limit_is_p_plus_s():
    assert u.intergranular_stress(1e4, 3e3, 1.0, 0.1, 5e3) == pytest.approx(1.3e4, rel=ROUND_OFF)


def test_intergranular_stress_meniscus_limit_is_p_plus_pm():
    assert u.intergranular_stress(1e4, 3e3, 0.1, 0.1, 5e3) == pytest.approx(1.5e4, rel=ROUND_OFF)


def test_intergranular_stress_rejects_saturation_below_residual():
    with pytest.raises(ValueError, match=r"saturation = 0.05 is outside the allowed range \[0.1, 1.0\]"):
        u.intergranular_stress(1e4, 3e3, 0.05, 0.1, 5e3)


def test_bishop_equals_eq39_without_menisci_and_residual():
    # S_rm = 0 and p*_m = 0 turn S4 eq. 39 into Bishop's eq. 38 with chi = S_r
    sr = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(u.intergranular_stress(1e4, 5e3, sr, 0.0, 0.0), u.bishop_stress(1e4, 5e3, sr),
                               rtol=ROUND_OFF)


def test_lattice_shear_scales_with_cube_root():
    g = u.lattice_shear_modulus(np.array([1e4, 8e4]), 2e-4, 3e8)
    assert g[1] / g[0] == pytest.approx(2.0, rel=ROUND_OFF)


def test_lattice_shear_matches_hertz_sc_contact_stiffness():
    # S4 eq. 40 with V = d^3 is (2/7) k_n / d, k_n = dF/d delta at F = p* d^2 / 2 (Hertz, S4 eq. 20)
    grain, d, p = emt.QUARTZ, 2e-4, 3e4
    k0 = u.hertz_normal_coefficient(grain, d)
    delta = (p * d**2 / 2 / k0) ** (2 / 3)
    k_n = grain.shear_modulus * np.sqrt(d) / (1 - grain.poisson_ratio) * np.sqrt(delta)   # S4 eq. 20
    assert u.lattice_shear_modulus(p, d, k0) == pytest.approx(2 / 7 * k_n / d, rel=ROUND_OFF)


def test_profile_saturated_below_water_table():
    r = u.unsaturated_profile()
    below = r.depth >= u.UnsaturatedSpec().water_table_depth
    assert np.all(r.saturation["drying"][below] == 1.0) and np.all(r.suction[below] == 0.0)


def test_profile_suction_is_hydrostatic_above_table():
    spec = u.UnsaturatedSpec()
    r = u.unsaturated_profile(spec)
    above = r.depth < spec.water_table_depth
    np.testing.assert_allclose(r.suction[above], u.WATER_DENSITY * u.GRAVITY * (spec.water_table_depth - r.depth[above]),
                               rtol=ROUND_OFF)


def test_fully_saturated_column_effective_stress_is_buoyant_weight():
    # water table at the surface: p' = (1 + 2 K0)/3 * (rho - rho_w) g z exactly (constant unit weight)
    spec = u.UnsaturatedSpec(water_table_depth=0.0)
    r = u.unsaturated_profile(spec)
    rho = spec.solid_fraction * spec.grain.density + (1 - spec.solid_fraction) * u.WATER_DENSITY
    expected = (1 + 2 * spec.earth_pressure_coefficient) / 3 * (rho - u.WATER_DENSITY) * u.GRAVITY * r.depth
    np.testing.assert_allclose(r.intergranular_stress["wetting"], expected, rtol=INTEGRATION, atol=1e-9)


def test_wetting_stiffer_where_suction_below_meniscus_stress():
    # S4 Sec. 7: p*_wet - p*_dry = (Theta_dry - Theta_wet)(p*_m - s) > 0 for s < p*_m at equal net stress
    spec = u.UnsaturatedSpec()
    h = u.hysteresis_loop(spec, points=81)
    differs = np.abs(h.saturation["drying"] - h.saturation["wetting"]) > 1e-3
    sel = differs & (h.suction < spec.meniscus_stress)
    assert sel.any() and np.all(h.shear_modulus["wetting"][sel] > h.shear_modulus["drying"][sel])


def test_bishop_stress_predicts_drying_stiffer():
    # the stress variable S_r s (S4 eq. 38) cannot give a stiffer wetting branch: S_r,dry > S_r,wet
    h = u.hysteresis_loop(points=81)
    sel = h.suction > 0
    assert np.all(h.shear_modulus_bishop["drying"][sel] > h.shear_modulus_bishop["wetting"][sel])


def test_calibrated_law_outside_range_raises():
    class Law:
        pressure_range = (1e5, 1e7)

        def __call__(self, p, solid_fraction=None, coordination=None):
            return emt.Moduli(p, p)

    with pytest.raises(ValueError, match="leaves the law's calibrated range"):
        u.unsaturated_profile(law=Law())


def test_profile_rows_match_arrays():
    r = u.unsaturated_profile(u.UnsaturatedSpec(points=11))
    assert len(r.rows) == 11 and r.rows[3][6] == r.s_speed["drying"][3]
