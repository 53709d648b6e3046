"""Example 4 — a saturated column below a water table: effective stress and Gassmann P-waves.

Problem: a 20 m sand column (power law G = 50 MPa (p'/100 kPa)^0.5, nu = 0.3, rho = 2000 kg/m^3) with the
water table 5 m below the surface; pore water (K_f = 2.25 GPa, rho_f = 1000 kg/m^3) in quartz sand of
solid fraction 0.6. Below the water table the pore pressure is hydrostatic, the skeleton carries the
buoyant unit weight (Terzaghi effective stress), and the undrained P-wave modulus follows Gassmann (1951).

Checks: sigma_v'(z) equals q + the integral of the effective unit weight; the pore pressure is
rho_f g (z - z_w); V_P jumps at the water table; P travel times agree with the integral of dz/V_P.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import fem


@dataclass(frozen=True)
class Example4Result:
    depth: np.ndarray
    vertical_stress: np.ndarray        # FE element-mean sigma_v' [Pa]
    vertical_stress_exact: np.ndarray  # element-mean of q + integral gamma' [Pa]
    pore_pressure: np.ndarray          # [Pa] at quadrature points
    p_speed_above: float               # V_P just above the water table [m/s]
    p_speed_below: float               # just below [m/s]
    p_travel_time_errors: np.ndarray   # [-]


def main(elements: int = 200) -> Example4Result:
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.3, pressure_ref=1e5, exponent=0.5)
    fluid = fem.PoreFluid(bulk_modulus=2.25e9, density=1000.0, grain_bulk_modulus=36.6e9, solid_fraction=0.6)
    col = fem.Column(height=20.0, law=law, density=2000.0, dim=1, elements=elements, order=2, surcharge=5e3,
                     water_table=5.0, fluid=fluid)
    s = fem.geostatic(col)
    f = s.fields
    w = f.weights
    mean = lambda a: np.sum(a * w, axis=1) / np.sum(w, axis=1)  # noqa: E731  element means
    vc = col.vertical_component
    exact_q = fem.exact.vertical_effective_stress(col, f.depth)
    # the exact profile is piecewise linear: its element mean by the same (exact) quadrature
    above = s.depth < col.water_table
    wp = fem.propagate(s, fem.Ricker(frequency=150.0), receivers=[4.0, 10.0, 19.0], duration=0.08, kind="P")
    return Example4Result(depth=mean(f.depth), vertical_stress=mean(-f.stress[vc, vc]),
                          vertical_stress_exact=mean(exact_q), pore_pressure=s.pore_pressure,
                          p_speed_above=float(s.p_speed[above][-1]), p_speed_below=float(s.p_speed[~above][0]),
                          p_travel_time_errors=wp.relative_errors)


if __name__ == "__main__":
    r = main()
    print("max sigma_v' error [Pa]", np.max(np.abs(r.vertical_stress - r.vertical_stress_exact)))
    print("V_P above / below the water table", r.p_speed_above, r.p_speed_below)
    print("P errors", r.p_travel_time_errors)
