"""Example 1 — uniform elastic layer on a rigid base: shear-beam natural frequencies.

Problem: a 20 m layer of linear elastic soil (K = 100 MPa, G = 50 MPa, rho = 2000 kg/m^3), free surface,
fixed base, laterally infinite (1D column), under self-weight. Small vibrations about the geostatic state
obey rho u_tt = (G u_z)_z (shear) and rho w_tt = (M w_z)_z (compression, M = K + 4G/3).

Checks: the shear-mode frequencies equal f_n = (2n - 1) V_S / (4 H) (Kramer 1996, Sec. 7.2.1), and the
modal analysis tells shear modes from compression modes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import fem


@dataclass(frozen=True)
class Example1Result:
    frequencies: np.ndarray       # FE shear-mode frequencies [Hz]
    exact: np.ndarray             # (2n-1) V_S / (4H) [Hz]
    relative_errors: np.ndarray   # [-]
    kinds: tuple                  # kinds of all computed modes


def main(elements: int = 100, order: int = 2, n_shear: int = 3) -> Example1Result:
    law = fem.ConstantLaw(bulk=100e6, shear=50e6)
    col = fem.Column(height=20.0, law=law, density=2000.0, dim=1, elements=elements, order=order)
    s = fem.geostatic(col)
    md = fem.modes(s, k=2 * n_shear)
    shear = md.frequencies[np.array(md.kinds) == "shear"][:n_shear]
    exact = fem.exact.uniform_column_frequencies(np.sqrt(law.shear / col.density), col.height, n_shear)
    return Example1Result(frequencies=shear, exact=exact, relative_errors=shear / exact - 1.0, kinds=md.kinds)


if __name__ == "__main__":
    r = main()
    for f, e in zip(r.frequencies, r.exact):
        print(f"f = {f:.6f} Hz, exact {e:.6f} Hz, error {f / e - 1:+.2e}")
