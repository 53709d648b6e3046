"""Closed-form results the column is checked against.

- Uniform shear beam on a rigid base: f_n = (2n - 1) V_S / (4 H) (Kramer 1996, Geotechnical Earthquake
  Engineering, Sec. 7.2.1, undamped uniform soil on rigid rock).
- Shear beam with G proportional to depth^m (V_S ∝ depth^(m/2)): the fundamental frequency
  f_1 = j_1 (2 - m) V_H / (4 pi H), j_1 the first zero of the Bessel function J_{-nu},
  nu = (1 - m)/(2 - m), V_H the speed at the base (Gazetas 1982, Int. J. Numer. Anal. Meth. Geomech. 6,
  1–20, the power-law "case" of his inhomogeneous deposits; Dobry, Oweis & Urzua 1976). m = 0 gives V/(4H).
- Laterally constrained column with constant Poisson ratio: sigma_h' = K0 sigma_v', K0 = nu/(1 - nu)
  (linear elasticity, zero lateral strain), sigma_v' = q + integral of the effective unit weight.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq
from scipy.special import jv

from fem.column import STANDARD_GRAVITY, Column

__all__ = ["uniform_column_frequencies", "power_law_column_frequency", "lateral_stress_ratio",
           "vertical_effective_stress", "constant_poisson_mean_stress"]


def uniform_column_frequencies(shear_speed: float, height: float, n: int):
    """First ``n`` shear-beam frequencies of a uniform layer on a rigid base [Hz].

    .. math:: f_n = \\frac{(2n - 1) V_S}{4 H}

    Parameters
    ----------
    shear_speed : float  V_S [m/s]
    height : float  H [m]
    n : int  number of modes

    >>> print(uniform_column_frequencies(100.0, 25.0, 2))
    [1. 3.]
    """
    return (2.0 * np.arange(1, n + 1) - 1.0) * shear_speed / (4.0 * height)


def power_law_column_frequency(base_speed: float, height: float, exponent: float) -> float:
    """Fundamental shear-beam frequency of a layer with G ∝ depth^m on a rigid base [Hz].

    .. math::

        f_1 = \\frac{j_1 (2 - m) V_H}{4 \\pi H}, \\qquad J_{-\\nu}(j_1) = 0, \\quad \\nu = \\frac{1 - m}{2 - m}

    Parameters
    ----------
    base_speed : float  shear speed at the base V_H [m/s]
    height : float  H [m]
    exponent : float  m [-], in [0, 1)

    >>> print(f"{power_law_column_frequency(100.0, 25.0, 0.0):.6e}")   # uniform: V/(4H)
    1.000000e+00
    """
    if not (0.0 <= exponent < 1.0):
        raise ValueError(f"exponent = {exponent!r} is outside the allowed range [0, 1)")
    nu = (1.0 - exponent) / (2.0 - exponent)
    # J_{-nu} has its first zero in (0, pi): J_{-1/2} at pi/2, J_0 at 2.405
    j1 = brentq(lambda x: jv(-nu, x), 1e-6, np.pi)
    return j1 * (2.0 - exponent) * base_speed / (4.0 * np.pi * height)


def lateral_stress_ratio(poisson_ratio: float) -> float:
    """K0 = nu / (1 - nu) of a laterally constrained linear elastic column [-].

    >>> print(f"{lateral_stress_ratio(0.25):.6f}")
    0.333333
    """
    return poisson_ratio / (1.0 - poisson_ratio)


def vertical_effective_stress(col: Column, depth) -> np.ndarray:
    """sigma_v'(z) = q + integral from 0 to z of the effective unit weight [Pa] (compression positive).

    .. math:: \\sigma_v'(z) = q + \\int_0^z \\gamma'(\\zeta)\\,d\\zeta, \\quad
              \\gamma' = \\rho g \\ (\\zeta < z_w), \\ (\\rho - \\rho_f) g \\ (\\zeta > z_w)
    """
    z = np.asarray(depth, dtype=float)
    g = STANDARD_GRAVITY
    if col.water_table is None:
        return col.surcharge + col.density * g * z
    zw = col.water_table
    return (col.surcharge + col.density * g * np.minimum(z, zw)
            + (col.density - col.pore_fluid_density) * g * np.maximum(z - zw, 0.0))


def constant_poisson_mean_stress(col: Column, depth, poisson_ratio: float) -> np.ndarray:
    """Mean effective stress p = sigma_v' (1 + 2 K0) / 3 of a constrained column with constant nu [Pa]."""
    k0 = lateral_stress_ratio(poisson_ratio)
    return vertical_effective_stress(col, depth) * (1.0 + 2.0 * k0) / 3.0
