"""Effective medium theories of isotropically compressed random packs of identical Hertz–Mindlin spheres.

All functions broadcast over ``pressure`` [Pa], ``solid_fraction`` [-] and ``coordination`` [-] and return
:class:`emt.Moduli` (bulk K and shear G, [Pa]).

Derivation (affine / average-strain EMT, S4 Sec. 4.2)
-----------------------------------------------------
For N identical spheres of diameter d with mean coordination Z in volume V there are N_c = Z N / 2
contacts (each pair once), so N_c / V = 3 Z phi / (pi d^3) with phi = pi d^3 N / (6 V). The mean stress of
S4 eq. 22, p = (1/3V) sum_c F d = Z phi F / (pi d^2), with the Hertz force of identical grains
F = (2/3) G_g sqrt(d) delta^(3/2) / (1 - nu) gives the overlap of S4 eq. 29,

.. math:: \\delta / d = \\left[ \\frac{3 \\pi (1-\\nu) p}{2 G_g Z \\phi} \\right]^{2/3}.

With the contact stiffnesses of S4 eqs. 20–21 (k_n = G_g sqrt(d delta)/(1-nu),
k_t = 2 G_g sqrt(d delta)/(2-nu)) the isotropic averages of S4 eq. 28,
<n_i n_j n_k n_l> = (delta_ij delta_kl + delta_ik delta_jl + delta_il delta_jk)/15, give

.. math::

    K = \\frac{N_c d^2}{9 V} k_n = \\frac{Z \\phi\\, k_n}{3 \\pi d}, \\qquad
    G = \\frac{N_c d^2}{30 V} (2 k_n + 3 f k_t) = \\frac{Z \\phi\\, (2 k_n + 3 f k_t)}{10 \\pi d},

where f in [0, 1] scales the tangential stiffness (f = 1 no slip, f = 0 frictionless). Substituting
delta/d: K = [Z^2 phi^2 G_g^2 p / (18 pi^2 (1-nu)^2)]^(1/3) and
G/K = (3/5) (2 + 3f - nu (1 + 3f)) / (2 - nu), i.e. Mavko's Hertz–Mindlin form. For f = 1,
G/K = (3/5)(5 - 4 nu)/(2 - nu) (Walton rough); for f = 0, G/K = 3/5 (Walton smooth).
The moduli do not depend on the grain diameter.

S4 eq. 31 (K) agrees with this; S4 eq. 30's prefactor (5 - 3 nu)/20 gives G/K = 3 (5 - 3 nu)/10, which
equals the consistent value only at nu = 0. :func:`s4_printed_moduli` keeps the printed form for that
comparison only; nothing downstream uses it.
"""

from __future__ import annotations

import numpy as np

from emt._checks import (
    check_coordination,
    check_grain,
    check_interval,
    check_pressure,
    check_solid_fraction,
    scalar_or_array,
)
from emt.grains import Grain, Moduli

__all__ = [
    "contact_overlap_ratio",
    "random_pack_contact_stiffness",
    "hertz_mindlin_moduli",
    "walton_moduli",
    "digby_moduli",
    "digby_contact_radius_ratio",
    "digby_approach_ratio",
    "pair_fluctuation_factors",
    "pair_fluctuation_moduli",
    "PAIR_FLUCTUATION_MIN_COORDINATION",
    "s4_printed_moduli",
    "s4_pair_fluctuation_moduli",
]

#: Lowest mean coordination for which the Jenkins et al. (2005) closed form is used: its shear modulus
#: changes sign at Z = 5.0877 (root of the Appendix C expansion, see :func:`pair_fluctuation_factors`),
#: so below Z = 5.1 it predicts a negative or vanishing G and is not a valid model (SRB toolbox
#: ``jenkins.m`` states the same limit, "not valid for k < 5.1").
PAIR_FLUCTUATION_MIN_COORDINATION = 5.1


def _state(grain, pressure, solid_fraction, coordination):
    check_grain(grain)
    p = check_pressure(pressure)
    phi = check_solid_fraction(solid_fraction)
    z = check_coordination(coordination)
    return p, phi, z


def contact_overlap_ratio(grain: Grain, pressure, solid_fraction, coordination):
    """Hertz overlap per diameter delta/d [-] of a random pack under isotropic pressure (S4 eq. 29).

    .. math:: \\delta / d = \\left[ \\frac{3\\pi (1-\\nu) p}{2 G_g Z \\phi} \\right]^{2/3}

    Parameters
    ----------
    grain : Grain
        Grain material (shear modulus G_g [Pa], Poisson ratio nu [-]).
    pressure : float or ndarray
        Mean stress, compression positive [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid (volume) fraction phi [-], in (0, 1).
    coordination : float or ndarray
        Mean number of contacts per grain Z [-], > 0.

    Returns
    -------
    float or ndarray
        delta / d [-], where delta is the total normal approach of the two grains.

    >>> from emt import GLASS
    >>> print(f"{contact_overlap_ratio(GLASS, 1e6, 0.64, 6.0):.6e}")
    1.046489e-03
    """
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    nu = grain.poisson_ratio
    x = 3.0 * np.pi * (1.0 - nu) * p / (2.0 * grain.shear_modulus * z * phi)
    return scalar_or_array(np.cbrt(x) ** 2)


def random_pack_contact_stiffness(grain: Grain, pressure, solid_fraction, coordination, diameter):
    """Normal and tangential Hertz–Mindlin contact stiffnesses [N/m] in a random pack (S4 eqs. 20, 21, 29).

    .. math:: k_n = \\frac{G_g \\sqrt{d\\,\\delta}}{1-\\nu}, \\quad k_t = \\frac{2 G_g \\sqrt{d\\,\\delta}}{2-\\nu}

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress, compression positive [Pa].
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].
    diameter : float
        Grain diameter d [m], > 0.

    Returns
    -------
    (k_n, k_t) : tuple of float or ndarray
        Normal and no-slip tangential stiffness [N/m].

    >>> from emt import GLASS
    >>> kn, kt = random_pack_contact_stiffness(GLASS, 1e6, 0.64, 6.0, 1e-3)
    >>> print(f"{kn:.6e} {kt:.6e}")
    1.172669e+06 1.042372e+06
    """
    d = float(check_interval("diameter", diameter, 0.0, np.inf))
    ratio = np.asarray(contact_overlap_ratio(grain, pressure, solid_fraction, coordination))
    root = grain.shear_modulus * d * np.sqrt(ratio)
    nu = grain.poisson_ratio
    return scalar_or_array(root / (1.0 - nu)), scalar_or_array(2.0 * root / (2.0 - nu))


def _hertz_mindlin_bulk(grain: Grain, p, phi, z):
    nu = grain.poisson_ratio
    g = grain.shear_modulus
    return np.cbrt((z * phi * g) ** 2 * p / (18.0 * np.pi**2 * (1.0 - nu) ** 2))


def hertz_mindlin_moduli(grain: Grain, pressure, solid_fraction, coordination, no_slip_fraction=1.0) -> Moduli:
    """Hertz–Mindlin moduli of a random pack of identical spheres (Mavko et al., Rock Physics Handbook).

    .. math::

        K = \\left[ \\frac{Z^2 \\phi^2 G_g^2\\, p}{18 \\pi^2 (1-\\nu)^2} \\right]^{1/3}, \\qquad
        G = \\frac{2 + 3f - \\nu(1 + 3f)}{5 (2-\\nu)}
            \\left[ \\frac{3 Z^2 \\phi^2 G_g^2\\, p}{2 \\pi^2 (1-\\nu)^2} \\right]^{1/3}

    derived in the module docstring from S4 eqs. 20, 21, 28 and 29. The slip factor f scales the Mindlin
    tangential stiffness: f = 1 is no slip (all contacts stick; equals Walton's rough model), f = 0 is
    frictionless (equals Walton's smooth model, G/K = 3/5).

    Parameters
    ----------
    grain : Grain
        Grain material (G_g [Pa], nu [-]).
    pressure : float or ndarray
        Mean stress, compression positive [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid fraction phi [-], in (0, 1).
    coordination : float or ndarray
        Mean coordination number Z [-], > 0.
    no_slip_fraction : float or ndarray
        Slip factor f [-] in [0, 1]: fraction of the no-slip tangential stiffness that acts.

    Returns
    -------
    Moduli
        Bulk and shear modulus [Pa].

    References
    ----------
    Mavko, Mukerji & Dvorkin (2009), The Rock Physics Handbook, 2nd ed., Sec. 5.4 (Hertz–Mindlin model,
    with the reduced-shear slip factor). Mindlin (1949), J. Appl. Mech. 16, 259.

    >>> from emt import GLASS
    >>> m = hertz_mindlin_moduli(GLASS, 1e6, 0.64, 6.0)
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    4.777882e+08 6.689035e+08
    """
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    f = check_interval("no_slip_fraction", no_slip_fraction, 0.0, 1.0, closed_low=True, closed_high=True)
    nu = grain.poisson_ratio
    bulk = _hertz_mindlin_bulk(grain, p, phi, z)
    # [3 Z^2 phi^2 G^2 p / (2 pi^2 (1-nu)^2)]^(1/3) = 3 K exactly (27/18 = 3/2).
    shear = (2.0 + 3.0 * f - nu * (1.0 + 3.0 * f)) / (5.0 * (2.0 - nu)) * 3.0 * bulk
    return Moduli(bulk, shear)


def walton_moduli(grain: Grain, pressure, solid_fraction, coordination, variant: str = "rough") -> Moduli:
    """Walton (1987) moduli of a random pack of identical spheres, infinitely rough or smooth contacts.

    .. math::

        A = \\frac{1}{4\\pi}\\left(\\frac{1}{G_g} - \\frac{1}{G_g + \\lambda_g}\\right), \\quad
        B = \\frac{1}{4\\pi}\\left(\\frac{1}{G_g} + \\frac{1}{G_g + \\lambda_g}\\right), \\quad
        K = \\frac{1}{6} \\left[ \\frac{3 \\phi^2 Z^2 p}{\\pi^4 B^2} \\right]^{1/3}

        G_{rough} = \\frac{3}{5} K \\frac{5B + A}{2B + A}, \\qquad G_{smooth} = \\frac{3}{5} K

    with the grain's Lamé constant lambda_g. Since B = (1-nu)/(2 pi G_g) and A = nu/(2 pi G_g), the rough
    form equals :func:`hertz_mindlin_moduli` with f = 1 and the smooth form equals it with f = 0.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress, compression positive [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid fraction phi [-], in (0, 1).
    coordination : float or ndarray
        Mean coordination Z [-], > 0.
    variant : {"rough", "smooth"}
        "rough": no slip (infinite friction); "smooth": no tangential traction.

    Returns
    -------
    Moduli
        [Pa].

    References
    ----------
    Walton, K. (1987), The effective elastic moduli of a random packing of spheres, J. Mech. Phys. Solids
    35(2), 213–226 (isotropic compression of infinitely rough and of smooth spheres); summarised in
    Mavko et al. (2009), Sec. 5.4.

    >>> from emt import GLASS
    >>> m = walton_moduli(GLASS, 1e6, 0.64, 6.0, variant="smooth")
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    4.777882e+08 2.866729e+08
    """
    if variant not in ("rough", "smooth"):
        raise ValueError(f"variant = {variant!r} must be 'rough' or 'smooth'")
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    g = grain.shear_modulus
    lame = grain.bulk_modulus - 2.0 * g / 3.0
    a = (1.0 / g - 1.0 / (g + lame)) / (4.0 * np.pi)
    b = (1.0 / g + 1.0 / (g + lame)) / (4.0 * np.pi)
    bulk = np.cbrt(3.0 * phi**2 * z**2 * p / (np.pi**4 * b**2)) / 6.0
    if variant == "rough":
        shear = 0.6 * bulk * (5.0 * b + a) / (2.0 * b + a)
    else:
        shear = 0.6 * bulk
    return Moduli(bulk, shear)


def digby_approach_ratio(grain: Grain, pressure, solid_fraction, coordination, bond_ratio):
    """Root d [-] of Digby's (1981) cubic for initially bonded spheres under isotropic pressure.

    .. math:: d^3 + \\tfrac{3}{2} (a/R)^2 d - Q = 0, \\qquad Q = \\frac{3 \\pi (1-\\nu) p}{2 Z \\phi G_g}

    The cubic is increasing in d, so it has exactly one real root. It is taken in closed form without
    cancellation: with P = (3/2)(a/R)^2, u = [Q/2 + sqrt(Q^2/4 + P^3/27)]^(1/3) and v = P/(3u), Cardano's
    root u - v equals Q / (u^2 + P/3 + v^2) (since u^3 - v^3 = Q and u v = P/3), all terms positive.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].
    bond_ratio : float or ndarray
        Initial bonded radius per grain radius a/R [-], in [0, 1).

    Returns
    -------
    float or ndarray
        d [-] (for a/R = 0 it equals sqrt(delta/d) of S4 eq. 29).

    References
    ----------
    Digby (1981), J. Appl. Mech. 48, 803; Mavko et al. (2009), Sec. 5.4.

    >>> from emt import GLASS
    >>> print(f"{digby_approach_ratio(GLASS, 1e6, 0.64, 6.0, 0.0):.6e}")   # = sqrt(delta/d)
    3.234948e-02
    """
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    ar = check_interval("bond_ratio", bond_ratio, 0.0, 1.0, closed_low=True)
    nu = grain.poisson_ratio
    q = 3.0 * np.pi * (1.0 - nu) * p / (2.0 * z * phi * grain.shear_modulus)
    pc = 1.5 * ar**2
    u = np.cbrt(0.5 * q + np.sqrt(0.25 * q * q + pc**3 / 27.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(u > 0, pc / (3.0 * np.where(u > 0, u, 1.0)), 0.0)
        root = np.where(q > 0, q / (u * u + pc / 3.0 + v * v), 0.0)
    return scalar_or_array(root)


def digby_contact_radius_ratio(grain: Grain, pressure, solid_fraction, coordination, bond_ratio):
    """Digby (1981) contact radius b/R = sqrt(d^2 + (a/R)^2) [-], d from :func:`digby_approach_ratio`.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].
    bond_ratio : float or ndarray
        Initial bonded radius per grain radius a/R [-], in [0, 1).

    Returns
    -------
    float or ndarray
        b/R [-].

    >>> from emt import GLASS
    >>> print(f"{digby_contact_radius_ratio(GLASS, 1e6, 0.64, 6.0, 0.01):.6e}")
    3.238755e-02
    """
    d = np.asarray(digby_approach_ratio(grain, pressure, solid_fraction, coordination, bond_ratio))
    ar = np.asarray(bond_ratio, dtype=float)
    return scalar_or_array(np.sqrt(d * d + ar * ar))


def digby_moduli(grain: Grain, pressure, solid_fraction, coordination, bond_ratio) -> Moduli:
    """Digby (1981) moduli of a random pack of identical, initially bonded spheres.

    .. math::

        K = \\frac{Z \\phi}{12 \\pi R} S_n, \\quad G = \\frac{Z \\phi}{20 \\pi R} (S_n + \\tfrac32 S_t),
        \\quad S_n = \\frac{4 G_g b}{1-\\nu}, \\quad S_t = \\frac{8 G_g a}{2-\\nu}

    with b/R from :func:`digby_contact_radius_ratio`. The normal stiffness acts over the whole contact
    radius b, the tangential one only over the bonded radius a; with ``bond_ratio`` = 0 this is exactly
    Walton's smooth model.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].
    bond_ratio : float or ndarray
        Initial bonded radius per grain radius a/R [-], in [0, 1).

    Returns
    -------
    Moduli
        [Pa].

    References
    ----------
    Digby (1981), J. Appl. Mech. 48, 803; Mavko et al. (2009), Sec. 5.4.

    >>> from emt import GLASS
    >>> m = digby_moduli(GLASS, 1e6, 0.64, 6.0, 0.01)
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    4.783505e+08 4.051670e+08
    """
    b_r = np.asarray(digby_contact_radius_ratio(grain, pressure, solid_fraction, coordination, bond_ratio))
    phi = check_solid_fraction(solid_fraction)
    z = check_coordination(coordination)
    ar = np.asarray(bond_ratio, dtype=float)
    nu = grain.poisson_ratio
    g = grain.shear_modulus
    sn_r = 4.0 * g * b_r / (1.0 - nu)
    st_r = 8.0 * g * ar / (2.0 - nu)
    bulk = z * phi * sn_r / (12.0 * np.pi)
    shear = z * phi * (sn_r + 1.5 * st_r) / (20.0 * np.pi)
    return Moduli(bulk, shear)


def pair_fluctuation_factors(coordination):
    """Pair-fluctuation correction factors (G/G_affine, lambda/lambda_affine) of frictionless spheres.

    Jenkins, Johnson, La Ragione & Makse (2005) expand the fluctuation solution of a contacting pair in
    powers of 3/Z; with their Appendix C coefficients (eqs. C.1–C.4, combined as in their eqs. 26–27):

    .. math::

        \\frac{G}{G_{aff}} = 1 - 2\\left[x(w_1 + 2 w_2) - x^2(\\kappa_1 + 2\\kappa_2) + x^3(e_1 + 2 e_2)\\right]

        \\frac{\\lambda}{\\lambda_{aff}} = 1 - 2x(w_1 + 7 w_2) + 2x^2(\\kappa_1 + 2\\kappa_2 + 5\\kappa_3)
            - 2x^3(e_1 + 2e_2 + 5e_3), \\qquad x = 3/Z

    where G_aff = lambda_aff = Z phi k_n / (5 pi d) are the affine (Walton smooth) values. The shear factor
    vanishes at Z = 5.0877; see :data:`PAIR_FLUCTUATION_MIN_COORDINATION`.

    Parameters
    ----------
    coordination : float or ndarray
        Mean coordination Z [-], > 0 (no validity check here; see :func:`pair_fluctuation_moduli`).

    Returns
    -------
    (shear_factor, lame_factor) : tuple of float or ndarray
        [-].

    References
    ----------
    Jenkins, J., Johnson, D., La Ragione, L. & Makse, H. (2005), Fluctuations and the effective moduli of
    an isotropic, random aggregate of identical, frictionless spheres, J. Mech. Phys. Solids 53, 197–225,
    Appendix C. Coefficients cross-checked against the SRB toolbox ``Code/jenkins.m``.

    >>> sf, lf = pair_fluctuation_factors(6.0)
    >>> print(f"{sf:.6e} {lf:.6e}")
    2.983437e-01 1.564882e+00
    """
    k = np.asarray(check_coordination(coordination), dtype=float)
    c = 16.0 * np.pi
    g1 = -(0.52 * (k - 2) * (k - 4) + 0.10 * k * (k - 2) - 0.13 * k * (k - 4) - 0.01 * k * k) / c
    g2 = (0.44 * (k - 2) * (k - 4) - 0.24 * k * (k - 2) - 0.11 * k * (k - 4) - 0.14 * k * k) / c
    g3 = -(0.44 * (k - 2) * (k - 4) - 0.42 * k * (k - 2) - 0.11 * k * (k - 4) + 0.04 * k * k) / c
    rho1 = (1.96 * (k - 2) * (k - 4) + 3.30 * k * (k - 2) + 0.49 * k * (k - 4) + 0.32 * k * k) / c
    rho2 = -(2.16 * (k - 2) * (k - 4) + 2.30 * k * (k - 2) + 0.54 * k * (k - 4) - 0.06 * k * k) / c
    alpha1 = (19.0 * k - 22.0) / 48.0
    alpha2t = (18.0 - 9.0 * k) / 48.0
    w1 = (166.0 - 11.0 * k) / 128.0
    w2 = -(k + 14.0) / 128.0
    w1t = (38.0 - 11.0 * k) / 128.0
    kappa1 = (w1t + g1) - (alpha1 * w1t + w1t * alpha2t + 2.0 * w2 * alpha2t)
    kappa2 = (w2 + g2) - w2 * alpha1
    kappa3 = (w2 + g3) - (w2 * alpha2t + w2 * alpha1)
    n1 = (rho1 + alpha1) - alpha1 * alpha1
    n2 = (rho2 + alpha2t) - (2.0 * alpha1 * alpha2t + alpha2t * alpha2t)
    e1 = n1 * w1 + n2 * w1 + 2.0 * n2 * w2
    e2 = n1 * w2
    e3 = n2 * w2 + n1 * w2
    x = 3.0 / k
    shear = 1.0 - 2.0 * (x * (w1 + 2 * w2) - x**2 * (kappa1 + 2 * kappa2) + x**3 * (e1 + 2 * e2))
    lame = (1.0 - 2.0 * x * (w1 + 7 * w2) + 2.0 * x**2 * (kappa1 + 2 * kappa2 + 5 * kappa3)
            - 2.0 * x**3 * (e1 + 2 * e2 + 5 * e3))
    return scalar_or_array(shear), scalar_or_array(lame)


def pair_fluctuation_moduli(grain: Grain, pressure, solid_fraction, coordination, on_invalid: str = "raise") -> Moduli:
    """Pair-fluctuation moduli of a random pack of identical frictionless spheres (Jenkins et al. 2005).

    .. math::

        G = \\frac{Z \\phi k_n}{5 \\pi d} F_G(Z), \\quad \\lambda = \\frac{Z \\phi k_n}{5 \\pi d} F_\\lambda(Z),
        \\quad K = \\lambda + \\tfrac23 G

    with k_n from S4 eqs. 20 and 29 (Z phi k_n / d is independent of d) and the factors F_G, F_lambda of
    :func:`pair_fluctuation_factors`. At F = 1 this is Walton's smooth (frictionless affine) model.

    Validity: Z >= :data:`PAIR_FLUCTUATION_MIN_COORDINATION` (5.1); below it the expansion predicts a
    vanishing, then negative shear modulus. The theory is an expansion in 3/Z about a pair in an affinely
    deforming neighbourhood: it is meant for the coordinations of jammed frictionless packs (Z of about 6
    to 8). Note that it is not a bound: F_lambda > 1 for all valid Z, so K exceeds the affine value from
    Z of about 5.7 upward, and F_G exceeds 1 above Z of about 11.2.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress [Pa], >= 0.
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].
    on_invalid : {"raise", "nan"}
        What to do where Z < 5.1: raise ``ValueError`` (default) or return NaN moduli at those points
        (a clearly flagged result; never a negative modulus).

    Returns
    -------
    Moduli
        [Pa].

    References
    ----------
    Jenkins, Johnson, La Ragione & Makse (2005), J. Mech. Phys. Solids 53, 197–225, eqs. 26–27, App. C.

    >>> from emt import GLASS
    >>> m = pair_fluctuation_moduli(GLASS, 1e6, 0.64, 6.0)
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    5.056272e+08 8.552707e+07
    >>> pair_fluctuation_moduli(GLASS, 1e6, 0.64, 5.0)
    Traceback (most recent call last):
    ...
    ValueError: coordination = 5.0 is below the validity limit 5.1 of the Jenkins et al. (2005) pair-fluctuation closed form (its shear modulus vanishes at Z = 5.0877)
    """
    if on_invalid not in ("raise", "nan"):
        raise ValueError(f"on_invalid = {on_invalid!r} must be 'raise' or 'nan'")
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    invalid = z < PAIR_FLUCTUATION_MIN_COORDINATION
    if on_invalid == "raise" and np.any(invalid):
        bad = z[invalid].ravel()[0]
        raise ValueError(
            f"coordination = {float(bad)!r} is below the validity limit {PAIR_FLUCTUATION_MIN_COORDINATION} of the "
            "Jenkins et al. (2005) pair-fluctuation closed form (its shear modulus vanishes at Z = 5.0877)")
    shear_factor, lame_factor = pair_fluctuation_factors(z)
    # Z phi k_n / (5 pi d) = (3/5) K_HM, since K_HM = Z phi k_n / (3 pi d).
    affine = 0.6 * _hertz_mindlin_bulk(grain, p, phi, z)
    shear = affine * shear_factor
    bulk = affine * (lame_factor + 2.0 * shear_factor / 3.0)
    if np.any(invalid):
        shear = np.where(invalid, np.nan, shear)
        bulk = np.where(invalid, np.nan, bulk)
    return Moduli(bulk, shear)


def s4_printed_moduli(grain: Grain, pressure, solid_fraction, coordination) -> Moduli:
    """S4 eqs. 30–31 exactly as printed — kept only to document where eq. 30 departs from theory.

    .. math::

        G = \\frac{5 - 3\\nu}{20} \\phi^{2/3} Z^{2/3} p^{1/3}
            \\left[ 12 \\left(\\frac{G_g}{\\pi (1-\\nu)}\\right)^2 \\right]^{1/3}, \\qquad
        K = \\frac{1}{3} \\phi^{2/3} Z^{2/3} p^{1/3}
            \\left[ \\frac{3}{2} \\left(\\frac{G_g}{\\pi (1-\\nu)}\\right)^2 \\right]^{1/3}

    K equals :func:`hertz_mindlin_moduli`; the printed G/K = 3 (5 - 3 nu)/10 differs from the consistent
    (3/5)(5 - 4 nu)/(2 - nu) of S4's own eqs. 20, 21, 28 except at nu = 0. Not used downstream.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress [Pa].
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].

    Returns
    -------
    Moduli
        [Pa].

    >>> from emt import GLASS
    >>> m = s4_printed_moduli(GLASS, 1e6, 0.64, 6.0)
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    4.777882e+08 6.306804e+08
    """
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    nu = grain.poisson_ratio
    scale = np.cbrt(phi**2 * z**2 * p)
    term = (grain.shear_modulus / (np.pi * (1.0 - nu))) ** 2
    shear = (5.0 - 3.0 * nu) / 20.0 * scale * np.cbrt(12.0 * term)
    bulk = scale * np.cbrt(1.5 * term) / 3.0
    return Moduli(bulk, shear)


def s4_pair_fluctuation_moduli(grain: Grain, pressure, solid_fraction, coordination,
                               xi, xi3, xi5, no_slip_fraction=1.0) -> Moduli:
    """Pair-fluctuation moduli in the fabric-coefficient form of S4 eqs. 36–37.

    .. math::

        G = \\frac{6\\phi}{\\pi d^3} \\frac{Z d^2}{30}\\left[(k_n - k_t)(1 - 2\\xi)
            + k_t\\left(\\tfrac52 - 5\\xi - 3(\\xi_3 - \\xi_5)\\right)\\right], \\qquad
        K = \\frac{6\\phi}{\\pi d^3} \\frac{Z d^2}{18} k_n (1 - 2\\xi)

    The prefactor 6 phi/(pi d^3) is the number of grains per volume N/V; the coefficients xi (S4 "zeta"),
    xi_3, xi_5 are dimensionless averages of the pair-fluctuation solution over the conditional contact
    distribution (La Ragione & Jenkins 2007, Proc. R. Soc. A 463, 735; Jenkins et al. 2005); they vanish
    at high Z, where the affine result is recovered: with xi = xi_3 = xi_5 = 0 both K and G reduce exactly to
    :func:`hertz_mindlin_moduli` (G = Z phi (k_n + 3 k_t / 2) / (5 pi d)). S4 states the form for
    K_N/K_T ~ 1; the coefficients must come from the pack statistics (they are inputs here).
    k_n, k_t are S4 eqs. 20–21 with the overlap of S4 eq. 29, k_t scaled by ``no_slip_fraction``.

    Parameters
    ----------
    grain : Grain
        Grain material.
    pressure : float or ndarray
        Mean stress [Pa].
    solid_fraction : float or ndarray
        Solid fraction phi [-].
    coordination : float or ndarray
        Mean coordination Z [-].
    xi, xi3, xi5 : float or ndarray
        Fabric coefficients [-] (S4's zeta, xi_3, xi_5).
    no_slip_fraction : float
        Slip factor on k_t [-], in [0, 1].

    Returns
    -------
    Moduli
        [Pa]; independent of the grain diameter.
    """
    p, phi, z = _state(grain, pressure, solid_fraction, coordination)
    f = check_interval("no_slip_fraction", no_slip_fraction, 0.0, 1.0, closed_low=True, closed_high=True)
    xi = np.asarray(xi, dtype=float)
    xi3 = np.asarray(xi3, dtype=float)
    xi5 = np.asarray(xi5, dtype=float)
    # k/d per unit diameter: the d's cancel (N/V ~ d^-3, d^2, k ~ d).
    kn, kt = random_pack_contact_stiffness(grain, p, phi, z, 1.0)
    kt = f * np.asarray(kt)
    n_per_v = 6.0 * phi / np.pi
    shear = n_per_v * z / 30.0 * ((kn - kt) * (1.0 - 2.0 * xi) + kt * (2.5 - 5.0 * xi - 3.0 * (xi3 - xi5)))
    bulk = n_per_v * z / 18.0 * kn * (1.0 - 2.0 * xi)
    return Moduli(bulk, shear)
