"""Example 3 — a column driven by a calibrated law with coordination Z(p) and solid fraction phi(p).

Problem: a 30 m glass-bead column whose moduli follow ``emt.ElasticLaw`` (the Hertz–Mindlin form with
the state relations Z(p) = Z_0 + (p/p*)^b and phi(p); here ``ElasticLaw.hertz_mindlin(emt.GLASS)``, the
uncalibrated EMT, so the example is self-contained — a law fitted from packs plugs in the same way),
a 10 kPa surcharge, rho = 1600 kg/m^3. The law's moduli are tangent moduli, integrated incrementally in
the geostatic solve (see :mod:`fem.geostatic`); Z(p) makes G(p) stiffen faster than p^(1/3).

Checks: the Newton solve converges quadratically (residual history returned); the predicted V_S(z) is the
law at the geostatic stress; P- and S-wave travel times agree with the integral of dz/V within 1 %.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import emt
import fem


@dataclass(frozen=True)
class Example3Result:
    converged: bool
    newton_residuals: tuple
    depth: np.ndarray              # [m]
    coordination: np.ndarray       # Z(p) along depth [-]
    shear_speed: np.ndarray        # [m/s]
    s_travel_time_errors: np.ndarray   # [-]
    p_travel_time_errors: np.ndarray   # [-]


def main(elements: int = 300) -> Example3Result:
    law = emt.ElasticLaw.hertz_mindlin(emt.GLASS)
    col = fem.Column(height=30.0, law=law, density=1600.0, dim=1, elements=elements, order=1, surcharge=1e4)
    s = fem.geostatic(col)
    rec = [10.0, 20.0, 29.0]
    ws = fem.propagate(s, fem.Ricker(frequency=60.0), receivers=rec, duration=0.2, kind="S")
    wp = fem.propagate(s, fem.Ricker(frequency=120.0), receivers=rec, duration=0.1, kind="P")
    return Example3Result(converged=s.converged, newton_residuals=s.newton_residuals, depth=s.depth,
                          coordination=np.asarray(law.coordination(s.mean_stress)), shear_speed=s.shear_speed,
                          s_travel_time_errors=ws.relative_errors, p_travel_time_errors=wp.relative_errors)


if __name__ == "__main__":
    r = main()
    print("converged", r.converged, "Z from", r.coordination[0], "to", r.coordination[-1])
    print("S errors", r.s_travel_time_errors, "P errors", r.p_travel_time_errors)
