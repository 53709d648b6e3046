"""Hertz normal and Mindlin no-slip tangential contact laws — the single definition the pack uses too.

All functions are plain arithmetic on numpy arrays (or scalars) so that ``pack`` can compile them with
``numba.njit`` unchanged; they broadcast over any number of pairs. Grains i and j may differ in radius
AND material.

Conventions (DESIGN.md "Physics conventions"):

.. math::

    \\frac{1}{E^*} = \\frac{1-\\nu_i^2}{E_i} + \\frac{1-\\nu_j^2}{E_j}, \\qquad
    \\frac{1}{G^*} = \\frac{2-\\nu_i}{G_i} + \\frac{2-\\nu_j}{G_j}, \\qquad
    \\frac{1}{R^*} = \\frac{1}{r_i} + \\frac{1}{r_j}

    a = \\sqrt{R^* \\delta}, \\quad F_n = \\tfrac43 E^* \\sqrt{R^*}\\,\\delta^{3/2}, \\quad
    U_n = \\tfrac{8}{15} E^* \\sqrt{R^*}\\,\\delta^{5/2}, \\quad k_n = 2 E^* a, \\quad k_t = 8 G^* a

Here ``overlap`` delta [m] is the total normal approach r_i + r_j - |x_j - x_i|. A non-positive overlap
means the grains do not touch: force, energy and stiffnesses are exactly zero there (this is the contact
law's definition, not a clipping of bad input). For identical grains of diameter d these reduce to S4
eqs. 20-21: k_n = G_g sqrt(d delta) / (1 - nu), k_t = 2 G_g sqrt(d delta) / (2 - nu).

References
----------
Johnson, K. L. (1985), Contact Mechanics, Cambridge Univ. Press, eqs. 4.22-4.23 (Hertz) and Sec. 7.2
(Mindlin no-slip tangential compliance). Mindlin, R. D. (1949), J. Appl. Mech. 16, 259-268.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "effective_young_modulus",
    "effective_shear_modulus",
    "effective_radius",
    "contact_radius",
    "hertz_force",
    "hertz_energy",
    "hertz_force_prefactor",
    "hertz_energy_prefactor",
    "hertz_stiffness",
    "mindlin_stiffness",
]


def effective_young_modulus(shear_i, poisson_i, shear_j, poisson_j):
    """Contact modulus E* [Pa] of two grains from their shear moduli [Pa] and Poisson ratios [-].

    .. math:: 1/E^* = (1-\\nu_i^2)/E_i + (1-\\nu_j^2)/E_j, \\quad E = 2G(1+\\nu)

    Reference: Johnson (1985), Contact Mechanics, eq. 4.22.

    >>> print(f"{effective_young_modulus(29e9, 0.2, 29e9, 0.2):.6e}")   # E / (2 (1 - nu^2)), E = 69.6 GPa
    3.625000e+10
    """
    young_i = 2.0 * shear_i * (1.0 + poisson_i)
    young_j = 2.0 * shear_j * (1.0 + poisson_j)
    return 1.0 / ((1.0 - poisson_i * poisson_i) / young_i + (1.0 - poisson_j * poisson_j) / young_j)


def effective_shear_modulus(shear_i, poisson_i, shear_j, poisson_j):
    """Tangential contact modulus G* [Pa] of two grains (Mindlin).

    .. math:: 1/G^* = (2-\\nu_i)/G_i + (2-\\nu_j)/G_j

    Reference: Johnson (1985), Contact Mechanics, eq. 7.32 (tangential compliance of two bodies).

    >>> print(f"{effective_shear_modulus(29e9, 0.2, 29e9, 0.2):.6e}")   # G / (2 (2 - nu))
    8.055556e+09
    """
    return 1.0 / ((2.0 - poisson_i) / shear_i + (2.0 - poisson_j) / shear_j)


def effective_radius(radius_i, radius_j):
    """Effective radius R* = r_i r_j / (r_i + r_j) [m] of two spheres of radii [m].

    >>> float(effective_radius(1.0e-3, 1.0e-3))
    0.0005
    """
    return radius_i * radius_j / (radius_i + radius_j)


def contact_radius(overlap, eff_radius):
    """Hertz contact radius a = sqrt(R* delta) [m]; zero where overlap [m] <= 0.

    >>> print(f"{contact_radius(1e-6, 0.25e-3):.6e}")
    1.581139e-05
    """
    return np.sqrt(eff_radius * np.maximum(overlap, 0.0))


def hertz_force(overlap, eff_young, eff_radius):
    """Hertz normal force F = 4/3 E* sqrt(R*) delta^(3/2) [N] (repulsive, >= 0).

    Parameters
    ----------
    overlap : array_like
        Normal approach delta [m]; <= 0 means no contact.
    eff_young : array_like
        Contact modulus E* [Pa].
    eff_radius : array_like
        Effective radius R* [m].

    Reference: Johnson (1985), eq. 4.23.

    >>> print(f"{hertz_force(1e-6, 1.0e10, 0.25e-3):.6e}")   # 4/3 * 1e10 * sqrt(2.5e-4) * 1e-9
    2.108185e-01
    """
    delta = np.maximum(overlap, 0.0)
    return hertz_force_prefactor(eff_young, eff_radius) * delta * np.sqrt(delta)


def hertz_force_prefactor(eff_young, eff_radius):
    """The pair constant of the Hertz force, 4/3 E* sqrt(R*) [N m^-3/2]: F = prefactor * delta^(3/2).

    :func:`hertz_force` is this times delta sqrt(delta), in this order, so a caller that stores the
    prefactor per pair (``pack.neighbours``) gets the same force to the last bit. Johnson (1985), eq. 4.23.

    >>> print(f"{hertz_force_prefactor(1.0e10, 0.25e-3):.6e}")   # 4/3 * 1e10 * sqrt(2.5e-4)
    2.108185e+08
    """
    return (4.0 / 3.0) * eff_young * np.sqrt(eff_radius)


def hertz_energy(overlap, eff_young, eff_radius):
    """Hertz elastic energy U = 8/15 E* sqrt(R*) delta^(5/2) [J]; dU/d(delta) = F.

    >>> print(f"{hertz_energy(1e-6, 1.0e10, 0.25e-3):.6e}")   # 8/15 * 1e10 * sqrt(2.5e-4) * 1e-15
    8.432740e-08
    """
    delta = np.maximum(overlap, 0.0)
    return hertz_energy_prefactor(eff_young, eff_radius) * delta * delta * np.sqrt(delta)


def hertz_energy_prefactor(eff_young, eff_radius):
    """The pair constant of the Hertz energy, 8/15 E* sqrt(R*) [J m^-5/2]: U = prefactor * delta^(5/2)
    (:func:`hertz_energy` multiplies it by delta delta sqrt(delta), in this order).

    >>> print(f"{hertz_energy_prefactor(1.0e10, 0.25e-3):.6e}")   # 8/15 * 1e10 * sqrt(2.5e-4)
    8.432740e+07
    """
    return (8.0 / 15.0) * eff_young * np.sqrt(eff_radius)


def hertz_stiffness(overlap, eff_young, eff_radius):
    """Normal contact stiffness k_n = dF/d(delta) = 2 E* a [N/m].

    >>> print(f"{hertz_stiffness(1e-6, 1.0e10, 0.25e-3):.6e}")   # 2 * 1e10 * sqrt(2.5e-10)
    3.162278e+05
    """
    return 2.0 * eff_young * contact_radius(overlap, eff_radius)


def mindlin_stiffness(overlap, eff_shear, eff_radius):
    """Mindlin no-slip tangential stiffness k_t = 8 G* a [N/m].

    Reference: Mindlin (1949); Johnson (1985), eq. 7.33.

    >>> print(f"{mindlin_stiffness(1e-6, 1.0e10, 0.25e-3):.6e}")   # 8 * 1e10 * sqrt(2.5e-10)
    1.264911e+06
    """
    return 8.0 * eff_shear * contact_radius(overlap, eff_radius)
