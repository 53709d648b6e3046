"""Example 2 — the Hertzian column: G ∝ p^(1/3) under self-weight, so G ∝ depth^(1/3).

Problem: a 20 m dry sand layer with the Hertz–Mindlin power law G = 50 MPa (p / 100 kPa)^(1/3),
nu = 0.25, rho = 2000 kg/m^3, on a rigid base. The geostatic Newton solve gives p ∝ depth (K0 = nu/(1-nu)),
hence V_S ∝ depth^(1/6).

Checks: (1) the fundamental frequency equals f_1 = j_1 (2 - m) V_H / (4 pi H) with j_1 the first zero of
J_{-nu}, nu = (1-m)/(2-m), m = 1/3 (Gazetas 1982); (2) the S-wave travel times of a surface Ricker pulse
(80 Hz) to receivers at depth agree with the integral of dz / V_S(z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import fem


@dataclass(frozen=True)
class Example2Result:
    frequency: float              # FE f_1 [Hz]
    exact_frequency: float        # closed form [Hz]
    frequency_error: float        # [-]
    travel_time_errors: np.ndarray  # (picked - integral) / integral per receiver [-]
    newton_residuals: tuple


def main(elements: int = 200, order: int = 2) -> Example2Result:
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1.0 / 3.0)
    col = fem.Column(height=20.0, law=law, density=2000.0, dim=1, elements=elements, order=order,
                     min_confining_stress=10.0)
    s = fem.geostatic(col)
    md = fem.modes(s, k=2)
    f1 = float(md.frequencies[np.array(md.kinds) == "shear"][0])
    p_base = fem.exact.constant_poisson_mean_stress(col, col.height, law.poisson_ratio)
    v_base = float(np.sqrt(law(p_base).shear / col.density))
    exact = fem.exact.power_law_column_frequency(v_base, col.height, law.exponent)
    w = fem.propagate(s, fem.Ricker(frequency=80.0), receivers=[10.0, 15.0, 19.0], duration=0.25, kind="S")
    return Example2Result(frequency=f1, exact_frequency=exact, frequency_error=f1 / exact - 1.0,
                          travel_time_errors=w.relative_errors, newton_residuals=s.newton_residuals)


if __name__ == "__main__":
    r = main()
    print(f"f1 = {r.frequency:.6f} Hz, exact {r.exact_frequency:.6f} Hz, error {r.frequency_error:+.2e}")
    print("travel-time errors:", np.array2string(r.travel_time_errors, precision=4))
