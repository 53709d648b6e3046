"""Empirical stiffness laws and state relations: Hardin-type G(e, p), Z(p) and Z(phi).

Void ratio and solid fraction: e = (1 - phi)/phi, phi = 1/(1 + e). (S4 prints phi = (1 + 2e)/(1 + e) in
Sec. 4.2, which exceeds 1 for every e > 0; the relation used here is the definition of e.)
"""

from __future__ import annotations

import numpy as np

from emt._checks import check_interval, check_pressure, check_solid_fraction, scalar_or_array

__all__ = [
    "PSI",
    "HARDIN_RICHART_ROUND",
    "HARDIN_RICHART_ANGULAR",
    "void_ratio",
    "solid_fraction_from_void_ratio",
    "hardin_void_ratio_function",
    "hardin_shear_modulus",
    "coordination_from_pressure",
    "coordination_from_solid_fraction",
]

#: One pound-force per square inch [Pa] — the reference pressure of Hardin & Richart's coefficients.
PSI = 6894.757293168361

#: Hardin & Richart (1963), J. Soil Mech. Found. Div. ASCE 89(SM1), 33–65: round-grained Ottawa sand,
#: G [psi] = 2630 (2.17 - e)^2 / (1 + e) (sigma_0 [psi])^0.5 -> (coefficient A [-], exponent n [-],
#: reference pressure [Pa]) for :func:`hardin_shear_modulus` with grain_shape="round".
HARDIN_RICHART_ROUND = (2630.0, 0.5, PSI)

#: Hardin & Richart (1963): angular-grained crushed quartz, G [psi] = 1230 (2.97 - e)^2/(1 + e) sigma_0^0.5
#: (the f(e) of S4 eq. 13; also used for clays by Hardin & Black 1968) -> grain_shape="angular".
HARDIN_RICHART_ANGULAR = (1230.0, 0.5, PSI)


def void_ratio(solid_fraction):
    """Void ratio e = (1 - phi)/phi [-] of a solid fraction phi [-] in (0, 1).

    >>> print(f"{void_ratio(0.64):.6e}")
    5.625000e-01
    """
    phi = check_solid_fraction(solid_fraction)
    return scalar_or_array((1.0 - phi) / phi)


def solid_fraction_from_void_ratio(void_ratio_):
    """Solid fraction phi = 1/(1 + e) [-] of a void ratio e [-] > 0.

    >>> print(f"{solid_fraction_from_void_ratio(0.5625):.6e}")
    6.400000e-01
    """
    e = check_interval("void_ratio", void_ratio_, 0.0, np.inf)
    return scalar_or_array(1.0 / (1.0 + e))


def hardin_void_ratio_function(void_ratio_, grain_shape: str = "round"):
    """Void-ratio function f(e) of Hardin-type laws [-].

    .. math:: f(e) = \\frac{(2.17 - e)^2}{1 + e} \\;\\text{(round)}, \\qquad
              f(e) = \\frac{(2.97 - e)^2}{1 + e} \\;\\text{(angular; S4 eq. 13)}

    Attribution follows Hardin & Richart (1963): 2.17 for round-grained Ottawa sand, 2.97 for angular
    crushed quartz (S4 eq. 13 prints the 2.97 form as the generic f(e), citing Hardin & Black 1966).

    Parameters
    ----------
    void_ratio_ : float or ndarray
        Void ratio e [-], in (0, 2.17) for "round" and (0, 2.97) for "angular" (where f decreases with e).
    grain_shape : {"round", "angular"}
        Which fit.

    Returns
    -------
    float or ndarray
        f(e) [-].

    >>> print(f"{hardin_void_ratio_function(0.6, 'round'):.6e} {hardin_void_ratio_function(0.6, 'angular'):.6e}")
    1.540562e+00 3.510562e+00
    """
    if grain_shape == "round":
        c = 2.17
    elif grain_shape == "angular":
        c = 2.97
    else:
        raise ValueError(f"grain_shape = {grain_shape!r} must be 'round' or 'angular'")
    e = check_interval("void_ratio", void_ratio_, 0.0, c)
    return scalar_or_array((c - e) ** 2 / (1.0 + e))


def hardin_shear_modulus(void_ratio_, pressure, coefficient, exponent=0.5, grain_shape: str = "round",
                         reference_pressure=PSI):
    """Hardin-type small-strain shear modulus G = A f(e) p_ref^(1-n) p^n [Pa] (S4 eqs. 12–13).

    .. math:: G = A\\, f(e)\\, p_{ref} \\left(\\frac{p}{p_{ref}}\\right)^{n}

    Units: because p^n carries units, the published coefficients belong to a unit system. Here A is
    dimensionless and the unit system is carried by ``reference_pressure``: Hardin & Richart's
    "G [psi] = 2630 f(e) sigma_0[psi]^0.5" is A = 2630, n = 0.5, p_ref = 1 psi (:data:`HARDIN_RICHART_ROUND`).

    Parameters
    ----------
    void_ratio_ : float or ndarray
        Void ratio e [-].
    pressure : float or ndarray
        Mean effective stress p [Pa], >= 0.
    coefficient : float
        A [-], > 0.
    exponent : float
        n [-], in (0, 1]; Hardin reports about 0.5 (S4 Sec. 3.1 quotes alpha/2-type values near 0.25 for V_s).
    grain_shape : {"round", "angular"}
        f(e) of :func:`hardin_void_ratio_function`.
    reference_pressure : float
        p_ref [Pa], > 0: the pressure unit of the coefficient.

    Returns
    -------
    float or ndarray
        G [Pa].

    References
    ----------
    Hardin, B. O. & Richart, F. E. (1963), Elastic wave velocities in granular soils, J. Soil Mech. Found.
    Div. ASCE 89(SM1), 33–65. Hardin, B. O. & Black, W. L. (1966), Sand stiffness under various triaxial
    stresses, J. Soil Mech. Found. Div. ASCE 92(SM2), 27–42.

    >>> a, n, pref = HARDIN_RICHART_ROUND
    >>> print(f"{hardin_shear_modulus(0.6, 1e5, a, n, 'round', pref):.6e}")   # ~106 MPa for a medium sand
    1.063885e+08
    """
    f = hardin_void_ratio_function(void_ratio_, grain_shape)
    p = check_pressure(pressure)
    a = float(check_interval("coefficient", coefficient, 0.0, np.inf))
    n = float(check_interval("exponent", exponent, 0.0, 1.0, closed_high=True))
    pref = float(check_interval("reference_pressure", reference_pressure, 0.0, np.inf))
    return scalar_or_array(a * f * pref * (p / pref) ** n)


def coordination_from_pressure(pressure, offset=6.0, reference_pressure=6e4, exponent=1.0 / 3.0):
    """Mean coordination Z(p) = Z_0 + (p/p*)^b [-] (S4 eq. 34; Makse et al. 2004).

    .. math:: Z(p) = Z_0 + (p / p^*)^{b}

    Defaults are S4 eq. 34's fit to frictional glass-bead simulations: Z_0 = 6, p* = 0.06 MPa, b = 1/3
    (Makse, Gland, Johnson & Schwartz 2004, Phys. Rev. E 70, 061302).

    Parameters
    ----------
    pressure : float or ndarray
        Mean stress [Pa], >= 0.
    offset : float
        Z_0 [-], > 0.
    reference_pressure : float
        p* [Pa], > 0.
    exponent : float
        b [-], > 0.

    Returns
    -------
    float or ndarray
        Z [-].

    >>> print(f"{coordination_from_pressure(1e6):.6e}")
    8.554365e+00
    """
    p = check_pressure(pressure)
    z0 = float(check_interval("offset", offset, 0.0, np.inf))
    ps = float(check_interval("reference_pressure", reference_pressure, 0.0, np.inf))
    b = float(check_interval("exponent", exponent, 0.0, np.inf))
    return scalar_or_array(z0 + (p / ps) ** b)


def coordination_from_solid_fraction(solid_fraction, coefficient, critical_solid_fraction=0.639,
                                     critical_coordination=6.0, exponent=0.5):
    """Mean coordination above jamming, Z = Z_c + z_1 (phi - phi_c)^beta [-].

    .. math:: Z(\\phi) = Z_c + z_1 (\\phi - \\phi_c)^{\\beta}

    The square-root law (beta = 1/2, Z_c = 6 = 2 x dimension for frictionless spheres, phi_c ~ 0.639) is
    from O'Hern, Silbert, Liu & Nagel (2003), Phys. Rev. E 68, 011306 (Sec. IV), and Makse, Johnson &
    Schwartz (2000), Phys. Rev. Lett. 84, 4160. The prefactor z_1 depends on the preparation and is
    required (fit it to the packs).

    Parameters
    ----------
    solid_fraction : float or ndarray
        phi [-], in [phi_c, 1).
    coefficient : float
        z_1 [-], > 0.
    critical_solid_fraction : float
        phi_c [-], in (0, 1).
    critical_coordination : float
        Z_c [-], > 0 (6 frictionless, down to 4 for infinitely rough spheres).
    exponent : float
        beta [-], > 0.

    Returns
    -------
    float or ndarray
        Z [-].

    >>> print(f"{coordination_from_solid_fraction(0.649, 8.0):.6e}")
    6.800000e+00
    """
    phic = float(check_solid_fraction(critical_solid_fraction))
    phi = check_interval("solid_fraction", solid_fraction, phic, 1.0, closed_low=True)
    z1 = float(check_interval("coefficient", coefficient, 0.0, np.inf))
    zc = float(check_interval("critical_coordination", critical_coordination, 0.0, np.inf))
    beta = float(check_interval("exponent", exponent, 0.0, np.inf))
    return scalar_or_array(zc + z1 * (phi - phic) ** beta)
