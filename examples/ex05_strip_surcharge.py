"""Example 5 — a 2D plane-strain layer under a strip surcharge: a genuinely 2D nonlinear geostatic state.

Problem: a 10 m deep, 40 m wide layer (power law G = 50 MPa (p/100 kPa)^(1/3), nu = 0.25,
rho = 1800 kg/m^3) on a rigid base, side rollers, loaded by self-weight and a 100 kPa strip load 4 m wide
at the centre of the surface. Under the strip the stresses are no longer 1D: the moduli vary laterally and
the Newton solve (consistent tangent, line search) has real work to do.

Checks: Newton converges and the last iterations are quadratic (r_{k+1} / r_k^2 bounded); vertical
equilibrium holds exactly: the base reaction equals the weight plus the strip load; under the strip
centre the vertical stress exceeds the free-field (1D) value and the excess decays with depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import fem


@dataclass(frozen=True)
class Example5Result:
    converged: bool
    newton_residuals: tuple
    base_reaction: float           # total vertical base reaction per metre [N/m]
    applied_load: float            # weight + strip load per metre [N/m]
    depth: np.ndarray              # element mid-depths under the strip centre [m]
    excess_vertical_stress: np.ndarray   # element-mean sigma_v' under the centre minus free field [Pa]


def main(elements: int = 20, lateral_elements: int = 40, load_steps: int = 2) -> Example5Result:
    law = fem.PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1.0 / 3.0)
    col = fem.Column(height=10.0, law=law, density=1800.0, dim=2, elements=elements, order=1, width=40.0,
                     lateral_elements=lateral_elements, surcharge=1e5, surcharge_width=4.0, sides="rollers")
    s = fem.geostatic(col, load_steps=load_steps)
    applied = col.density * fem.STANDARD_GRAVITY * col.height * col.column_width + col.surcharge * col.surcharge_width
    # element means over the stack(s) under the centre line (Gauss-point stresses of bilinear elements
    # oscillate within an element; their means do not)
    f = s.fields
    stack = col.discretization.centre_stack()
    w = f.weights[stack]
    mean = lambda a: np.sum(a[stack] * w, axis=1) / np.sum(w, axis=1)  # noqa: E731
    z = mean(f.depth)
    levels, inverse = np.unique(np.round(z, 9), return_inverse=True)
    layer = lambda a: np.bincount(inverse.ravel(), weights=a) / np.bincount(inverse.ravel())  # noqa: E731
    vc = col.vertical_component
    sv = layer(mean(-f.stress[vc, vc]))
    free_field = layer(mean(fem.exact.vertical_effective_stress(col, f.depth) - col.surcharge))   # self-weight only
    return Example5Result(converged=s.converged, newton_residuals=s.newton_residuals, base_reaction=s.base_reaction,
                          applied_load=applied, depth=layer(z), excess_vertical_stress=sv - free_field)


if __name__ == "__main__":
    r = main()
    print("converged", r.converged, [len(h) for h in r.newton_residuals])
    print("base reaction / applied load - 1 =", r.base_reaction / r.applied_load - 1.0)
    print("excess sigma_v' under the centre [kPa]:", np.round(r.excess_vertical_stress / 1e3, 2))
