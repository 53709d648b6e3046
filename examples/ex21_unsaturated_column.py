"""Example 21: shear-wave speed of an unsaturated sand column above a water table (S4 Sec. 7).

Above a water table at depth z_w the pore water is in hydrostatic tension: suction s(z) = rho_w g (z_w - z).
The degree of saturation follows the drying or the wetting branch of a van Genuchten water-retention
curve (validation.unsaturated), the intergranular stress follows S4 eq. 39

    p* = p + s (S_r - S_rm)/(1 - S_rm) + p*_m (1 - (S_r - S_rm)/(1 - S_rm)),

the shear modulus follows S4 eq. 40 (simple-cubic Hertz lattice) at p*, and V_S = sqrt(G/rho).

S4 Sec. 7 reports that sands can be stiffer on the wetting path, which Bishop's stress p + S_r s (S4 eq.
38) cannot give. With eq. 39 the wetting branch is stiffer wherever s < p*_m; this example prints the
profile, the hysteresis loop at fixed net stress, and the depth range where the wetting branch is stiffer.

Run: ``python examples/ex21_unsaturated_column.py``.
"""

from __future__ import annotations

import numpy as np

from validation.unsaturated import UnsaturatedSpec, hysteresis_loop, unsaturated_profile


def run(spec: UnsaturatedSpec | None = None):
    """Profile and hysteresis loop of the example (``UnsaturatedProfileResult``, ``HysteresisResult``)."""
    spec = spec or UnsaturatedSpec()
    return unsaturated_profile(spec), hysteresis_loop(spec)


def summary(profile, loop, spec: UnsaturatedSpec | None = None) -> dict:
    """Headline numbers: depth range where wetting is stiffer [m] and the largest V_S gain [m/s, %]."""
    spec = spec or UnsaturatedSpec()
    wet = profile.wetting_stiffer() & (profile.depth < spec.water_table_depth)
    gain = profile.s_speed["wetting"] - profile.s_speed["drying"]
    k = int(np.argmax(gain))
    loop_gain = loop.shear_modulus["wetting"] / loop.shear_modulus["drying"] - 1.0
    kk = int(np.argmax(loop_gain))
    return {
        "wetting_stiffer_depth_m": (float(profile.depth[wet].min()), float(profile.depth[wet].max())) if wet.any() else None,
        "max_vs_gain_m_s": float(gain[k]), "max_vs_gain_percent": float(100 * gain[k] / profile.s_speed["drying"][k]),
        "at_depth_m": float(profile.depth[k]), "at_suction_pa": float(profile.suction[k]),
        "loop_max_g_gain_percent": float(100 * loop_gain[kk]), "loop_at_suction_pa": float(loop.suction[kk]),
        "bishop_wetting_ever_stiffer": bool(np.any(loop.shear_modulus_bishop["wetting"][1:]
                                                   > loop.shear_modulus_bishop["drying"][1:])),
    }


def law_profile(spec: UnsaturatedSpec | None = None):
    """The same column with G from a calibrated-law object instead of S4 eq. 40: the uncalibrated
    Hertz–Mindlin ``emt.ElasticLaw`` of quartz (Z(p) of S4 eq. 34), nominal range 1 kPa - 100 MPa."""
    import emt

    spec = spec or UnsaturatedSpec()
    law = emt.ElasticLaw.hertz_mindlin(spec.grain, solid_fraction_offset=spec.solid_fraction, pressure_range=(1e3, 1e8))
    return unsaturated_profile(spec, law=law)


def main() -> None:
    spec = UnsaturatedSpec()
    profile, loop = run(spec)
    print(f"water table at {spec.water_table_depth} m, p*_m = {spec.meniscus_stress:.0f} Pa, d50 = {spec.diameter} m")
    print(f"{'z[m]':>5} {'s[kPa]':>7} {'Sr_dry':>6} {'Sr_wet':>6} {'p*dry':>7} {'p*wet':>7} {'Vs_dry':>7} {'Vs_wet':>7}")
    for row in profile.rows[::15]:
        z, s, a, b, c, d, e, f = row
        print(f"{z:5.2f} {s / 1e3:7.2f} {a:6.3f} {b:6.3f} {c / 1e3:7.2f} {d / 1e3:7.2f} {e:7.1f} {f:7.1f}")
    print("hysteresis loop at p = 20 kPa:  s[kPa]  G_dry  G_wet [MPa] (eq. 39)  G_dry  G_wet [MPa] (Bishop eq. 38)")
    for i in range(0, loop.suction.size, 5):
        print(f"{loop.suction[i] / 1e3:33.1f} {loop.shear_modulus['drying'][i] / 1e6:6.2f} "
              f"{loop.shear_modulus['wetting'][i] / 1e6:6.2f} {loop.shear_modulus_bishop['drying'][i] / 1e6:20.2f} "
              f"{loop.shear_modulus_bishop['wetting'][i] / 1e6:6.2f}")
    print(summary(profile, loop, spec))
    lp = law_profile(spec)
    gain = lp.s_speed["wetting"] - lp.s_speed["drying"]
    k = int(gain.argmax())
    print(f"with emt.ElasticLaw.hertz_mindlin: V_S {lp.s_speed['drying'].min():.1f}-{lp.s_speed['drying'].max():.1f} m/s "
          f"(drying); largest wetting gain {gain[k]:.1f} m/s at z = {lp.depth[k]:.2f} m")


if __name__ == "__main__":
    main()
