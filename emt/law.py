"""The calibrated elastic law K(p, phi, Z), G(p, phi, Z) with state relations Z(p), phi(p).

Functional form (what is fitted, and why)
-----------------------------------------
Moduli: the affine Hertz–Mindlin EMT form times a correction in the coordination number,

.. math::

    K = A_K\\, (\\phi Z)^{2/3} p^{1/3}\\, c_K(Z), \\qquad G = A_G\\, (\\phi Z)^{2/3} p^{1/3}\\, c_G(Z),

    A_K = \\left[\\frac{G_g^2}{18\\pi^2(1-\\nu)^2}\\right]^{1/3}, \\qquad
    A_G = \\frac{3(5-4\\nu)}{5(2-\\nu)} A_K, \\qquad c(Z) = \\sum_{i=0}^{m} c_i\\, (3/Z)^i .

A_K, A_G are the no-slip Hertz–Mindlin prefactors of the law's grain (see :mod:`emt.models`), so
c_K = c_G = 1 is exactly the EMT and the fitted c(Z) reads directly as "fraction of the affine modulus".
The p^(1/3) exponent is kept fixed: at fixed structure (Z, phi) both moduli follow p^(1/3) (Hertz; S4 Sec.
5.2, Magnanimo et al.), and the stronger apparent pressure dependence of real packs enters through Z(p)
and phi(p). The correction is a polynomial in 3/Z of degree m (default 2) because the pair-fluctuation
theory of Jenkins et al. (2005) corrects the affine moduli by exactly such a series
(:func:`emt.pair_fluctuation_factors`), which tends to a constant as Z grows. Being linear in c_i it is
fitted by weighted linear least squares on relative errors: unique and exact for data of this form.

State relations:

.. math:: Z(p) = Z_0 + (p/p^*)^b \\quad \\text{(S4 eq. 34; Makse et al. 2004)}, \\qquad
          \\phi(p) = \\phi_0 + c_\\phi\\, p^{2/3}

The phi(p) form is the Hertz scaling of the volumetric strain of a pack of fixed structure
(delta/d ~ p^(2/3), S4 eq. 29); it is linear in (phi_0, c_phi). Z(p) is fitted by nonlinear least squares
on relative errors (Z_0 scanned, then all three polished).

Domain: the law holds on its calibrated box :class:`LawDomain` of (p, phi, Z) (the calibration span,
widened to the state relations' span over the calibrated pressures). Outside it the law refuses
(``ValueError`` naming the variable, its value and the range) unless called with ``extrapolate=True``,
which flags every such point in ``Moduli.extrapolated``. Constraints, checked for every law: phi(p) and
Z(p) non-decreasing (c_phi >= 0, b >= 0), 0 < phi < 1 and c_K, c_G > 0 on the domain (so K, G > 0 for
every accepted state with p > 0); even when extrapolating, a state with phi(p) >= 1 or c(Z) <= 0 is
refused. c(Z) is a polynomial fitted over the calibrated coordinations only and can turn negative
outside them (the fit lowers its degree until it is positive on the domain; with ``positive_above`` a factor
may instead vanish at that coordination, the jamming limit of the shear modulus: :meth:`ElasticLaw.fit`).

The law is an explicit hypoelastic (tangent) law: it gives tangent moduli at a state and their pressure
derivatives; it is not derived from an energy (cf. Houlsby, Amorosi & Rojas 2005 for a hyperelastic one).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize

from emt._checks import as_float_array, check_coordination, check_pressure, check_solid_fraction, scalar_or_array
from emt.grains import GLASS, Grain, Moduli

__all__ = ["LawDomain", "LawResiduals", "ElasticLaw", "emt_prefactors"]

_JSON_FORMAT = "emtcal.ElasticLaw/2"
#: earlier format without the solid-fraction and coordination ranges (derived on reading)
_JSON_FORMAT_V1 = "emtcal.ElasticLaw/1"
#: smallest coordination of a mechanically stable sphere network, d + 1 = 4 in 3D (infinitely rough
#: grains; frictionless packs jam at 2d = 6): Song, Wang & Makse 2008, Nature 453, 629. The
#: value of ``ElasticLaw.fit(positive_above=...)`` that the validation pipeline uses [-].
Z_MIN_STABLE = 4.0
#: Points per evaluation block: small enough for the ~10 temporaries to stay in cache (8192 x 8 B = 64 kB
#: each); measured 2-3x faster than 65536-point blocks on 10^7 points.
_CHUNK = 8192


def emt_prefactors(grain: Grain) -> tuple[float, float]:
    """No-slip Hertz–Mindlin prefactors (A_K, A_G) [Pa^(2/3)] with K = A_K (phi Z)^(2/3) p^(1/3).

    .. math:: A_K = [G_g^2 / (18 \\pi^2 (1-\\nu)^2)]^{1/3}, \\quad A_G = 3 (5-4\\nu) A_K / (5 (2-\\nu))

    >>> from emt import GLASS
    >>> ak, ag = emt_prefactors(GLASS)
    >>> print(f"{ak:.6e} {ag:.6e}")
    1.948414e+06 2.727780e+06
    """
    nu, g = grain.poisson_ratio, grain.shear_modulus
    ak = float(np.cbrt(g * g / (18.0 * np.pi**2 * (1.0 - nu) ** 2)))
    return ak, 3.0 * (5.0 - 4.0 * nu) / (5.0 * (2.0 - nu)) * ak


def _poly_inplace(coefficients, x: np.ndarray, factor: float) -> np.ndarray:
    """factor * sum_i c_i x^i as a new array (Horner's scheme, in place)."""
    c = [factor * ci for ci in coefficients]
    if len(c) == 1:
        return np.full(np.shape(x), c[0])
    out = np.multiply(x, c[-1])
    out += c[-2]
    for ci in c[-3::-1]:
        out *= x
        out += ci
    return out


_DOMAIN_LIMITS = {  # variable: (lower limit, lower limit allowed?, upper limit, unit)
    "pressure": (0.0, True, np.inf, "Pa"),
    "solid_fraction": (0.0, False, 1.0, "-"),
    "coordination": (0.0, False, np.inf, "-"),
}


@dataclass(frozen=True)
class LawDomain:
    """The calibrated domain of an :class:`ElasticLaw`: a box of closed intervals (lo, hi).

    Parameters
    ----------
    pressure : tuple of float
        (lo, hi) mean stress, compression positive [Pa], 0 <= lo <= hi < inf.
    solid_fraction : tuple of float
        (lo, hi) solid fraction [-], 0 < lo <= hi < 1.
    coordination : tuple of float
        (lo, hi) mean coordination [-], 0 < lo <= hi < inf.

    Examples
    --------
    >>> d = LawDomain(pressure=(1e4, 1e6), solid_fraction=(0.6, 0.64), coordination=(6.0, 7.0))
    >>> d.contains([1e3, 1e5], coordination=6.5).tolist()
    [False, True]
    """

    pressure: tuple
    solid_fraction: tuple
    coordination: tuple

    def __post_init__(self) -> None:
        for name, (low, low_ok, high, unit) in _DOMAIN_LIMITS.items():
            rng = tuple(float(v) for v in getattr(self, name))
            ok = len(rng) == 2 and all(np.isfinite(rng)) and rng[0] <= rng[1] and rng[1] < high
            ok = ok and (rng[0] >= low if low_ok else rng[0] > low)
            if not ok:
                bound = "<=" if low_ok else "<"
                raise ValueError(f"{name} range = {rng!r} must satisfy {low} {bound} lo <= hi < {high} [{unit}]")
            object.__setattr__(self, name, rng)

    def contains(self, pressure, solid_fraction=None, coordination=None):
        """True where (pressure [Pa], solid_fraction [-], coordination [-]) lies in the domain; arguments
        left None are not tested. Bool array of the broadcast shape (a numpy bool for scalars)."""
        inside = np.asarray(True)
        for name, value in (("pressure", pressure), ("solid_fraction", solid_fraction),
                            ("coordination", coordination)):
            if value is not None:
                lo, hi = getattr(self, name)
                a = np.asarray(value, dtype=float)
                inside = inside & (a >= lo) & (a <= hi)
        return scalar_or_array(inside)


@dataclass(frozen=True)
class LawResiduals:
    """Fit quality of an :class:`ElasticLaw` on its calibration data (relative errors, model/data - 1).

    Attributes
    ----------
    bulk_rms, shear_rms, coordination_rms, solid_fraction_rms : float
        Root-mean-square relative residual [-] of K, G, Z(p) and phi(p).
    bulk_max, shear_max : float
        Largest absolute relative residual of K and G [-].
    points : int
        Number of calibration points.
    notes : str
        What the fit had to simplify (reduced c(Z) degree, fixed or zero Z(p) exponent); "" if nothing.
    """

    bulk_rms: float
    shear_rms: float
    coordination_rms: float
    solid_fraction_rms: float
    bulk_max: float
    shear_max: float
    points: int
    notes: str = ""


@dataclass(frozen=True)
class ElasticLaw:
    """Calibrated tangent elastic law of a granular soil (see the module docstring for the form).

    Parameters
    ----------
    grain : Grain
        Grain material; sets the EMT prefactors A_K, A_G [Pa^(2/3)].
    bulk_coefficients : tuple of float
        c_i of c_K(Z) = sum c_i (3/Z)^i [-].
    shear_coefficients : tuple of float
        c_i of c_G(Z) [-].
    coordination_offset : float
        Z_0 of Z(p) [-].
    coordination_pressure : float
        p* of Z(p) [Pa], > 0.
    coordination_exponent : float
        b of Z(p) [-].
    solid_fraction_offset : float
        phi_0 of phi(p) [-].
    solid_fraction_coefficient : float
        c_phi of phi(p) [Pa^(-2/3)].
    pressure_range : tuple of float
        (min, max) calibrated pressure [Pa], 0 <= min <= max; the pressure interval of :attr:`domain`.
    residuals : LawResiduals or None
        Fit residuals (None for a law built by hand).
    solid_fraction_range : tuple of float or None
        (min, max) calibrated solid fraction [-] inside (0, 1); must contain phi(p) over
        ``pressure_range``. None: exactly that span.
    coordination_range : tuple of float or None
        (min, max) calibrated coordination [-], > 0; must contain Z(p) over ``pressure_range``.
        None: exactly that span.

    Raises
    ------
    ValueError
        If phi(p) or Z(p) decreases with p (c_phi < 0 or b < 0), if phi(p) leaves (0, 1) on the pressure
        range, or if c_K or c_G is not positive over the coordination range.

    Examples
    --------
    >>> from emt import GLASS
    >>> law = ElasticLaw.hertz_mindlin(GLASS, coordination_range=(6.0, 18.0))   # EMT, Makse et al. Z(p)
    >>> m = law(1e6, solid_fraction=0.64, coordination=6.0)
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    4.777882e+08 6.689035e+08
    >>> law(1e6, coordination=4.0)
    Traceback (most recent call last):
    ...
    ValueError: coordination = 4.0 [-] is outside the law's calibrated domain [6.0, 18.0]; pass extrapolate=True to evaluate there (every such point is flagged in Moduli.extrapolated)
    >>> law(1e9, extrapolate=True).extrapolated
    np.True_
    """

    grain: Grain
    bulk_coefficients: tuple
    shear_coefficients: tuple
    coordination_offset: float
    coordination_pressure: float
    coordination_exponent: float
    solid_fraction_offset: float
    solid_fraction_coefficient: float
    pressure_range: tuple
    residuals: LawResiduals | None = None
    solid_fraction_range: tuple | None = None
    coordination_range: tuple | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "bulk_coefficients", tuple(float(c) for c in self.bulk_coefficients))
        object.__setattr__(self, "shear_coefficients", tuple(float(c) for c in self.shear_coefficients))
        object.__setattr__(self, "pressure_range", tuple(float(c) for c in self.pressure_range))
        if not self.bulk_coefficients or not self.shear_coefficients:
            raise ValueError("bulk_coefficients and shear_coefficients must not be empty")
        if not all(np.isfinite(self.bulk_coefficients + self.shear_coefficients)):
            raise ValueError("bulk_coefficients and shear_coefficients must be finite")
        if not self.coordination_pressure > 0.0:
            raise ValueError(f"coordination_pressure = {self.coordination_pressure!r} must be > 0 [Pa]")
        lo, hi = self.pressure_range
        if not (0.0 <= lo <= hi < np.inf):
            raise ValueError(f"pressure_range = {self.pressure_range!r} must satisfy 0 <= min <= max < inf [Pa]")
        # monotone state relations (issue: a frictional fit had phi falling with p)
        for name, value in (("coordination_exponent", self.coordination_exponent),
                            ("solid_fraction_coefficient", self.solid_fraction_coefficient)):
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} = {value!r} is outside the allowed range [0, inf): Z(p) and phi(p) "
                                 "must not decrease with pressure")
        p_ends = np.array([lo, hi])
        phi_ends, z_ends = self._solid_fraction(p_ends), self._coordination(p_ends)
        if not (0.0 < phi_ends[0] and phi_ends[1] < 1.0):
            raise ValueError(f"phi(p) = {phi_ends[0]!r} ... {phi_ends[1]!r} over pressure_range = "
                             f"{self.pressure_range!r} [Pa] leaves the allowed range (0, 1)")
        for name, ends in (("solid_fraction_range", phi_ends), ("coordination_range", z_ends)):
            rng = getattr(self, name)
            if rng is None:
                rng = (float(ends[0]), float(ends[1]))
            rng = tuple(float(v) for v in rng)
            if len(rng) != 2 or not (rng[0] <= ends[0] and ends[1] <= rng[1]):
                state = "phi(p)" if name.startswith("solid") else "Z(p)"
                raise ValueError(f"{name} = {rng!r} must contain {state} = {ends[0]!r} ... {ends[1]!r} over "
                                 f"pressure_range = {self.pressure_range!r} [Pa]")
            object.__setattr__(self, name, rng)
        domain = LawDomain(self.pressure_range, self.solid_fraction_range, self.coordination_range)
        x_lo, x_hi = 3.0 / domain.coordination[1], 3.0 / domain.coordination[0]
        for name, coefs in (("bulk", self.bulk_coefficients), ("shear", self.shear_coefficients)):
            if not _positive_on(coefs, x_hi, x_lo):
                raise ValueError(f"{name}_coefficients = {coefs!r}: c(Z) is not positive over the coordination "
                                 f"range {domain.coordination!r} [-], so the law's {name} modulus would not be")
        object.__setattr__(self, "_domain", domain)

    @property
    def domain(self) -> LawDomain:
        """The calibrated (pressure [Pa], solid_fraction [-], coordination [-]) box where the law holds."""
        return self._domain

    # ------------------------------------------------------------------ construction
    @classmethod
    def hertz_mindlin(cls, grain: Grain, coordination_offset: float = 6.0, coordination_pressure: float = 6e4,
                      coordination_exponent: float = 1.0 / 3.0, solid_fraction_offset: float = 0.64,
                      solid_fraction_coefficient: float = 0.0,
                      pressure_range: tuple = (1e3, 1e8), solid_fraction_range: tuple | None = None,
                      coordination_range: tuple | None = None) -> "ElasticLaw":
        """Uncalibrated law: no-slip Hertz–Mindlin EMT (c_K = c_G = 1) with the Z(p) of S4 eq. 34.

        Defaults: Z = 6 + (p / 0.06 MPa)^(1/3) (Makse et al. 2004, Phys. Rev. E 70, 061302; S4 eq. 34),
        phi = 0.64 [-] constant, pressure range 1 kPa–100 MPa [Pa] (nominal, not calibrated); the
        solid-fraction [-] and coordination [-] ranges default to the state relations' span over it
        (give wider ones to evaluate the EMT at other phi, Z).
        """
        return cls(grain, (1.0,), (1.0,), coordination_offset, coordination_pressure, coordination_exponent,
                   solid_fraction_offset, solid_fraction_coefficient, pressure_range, None,
                   solid_fraction_range, coordination_range)

    @classmethod
    def fit(cls, pressure, solid_fraction, coordination, bulk, shear, grain: Grain = GLASS,
            degree: int = 2, positive_above: float | None = None) -> "ElasticLaw":
        """Fit the law to pack results (arrays of equal length, one entry per relaxed pack).

        What is fitted, in order (each step documented in ``residuals.notes`` when it falls back):

        1. Z(p) = Z_0 + (p/p*)^b: relative nonlinear least squares with b >= 0. With only 2 distinct
           pressures b is fixed at 1/3 (S4 eq. 34) and (Z_0, p*) follow by linear least squares. When the
           coordination does not grow with pressure (or takes one value, e.g. the ``z_evolution`` effect
           off), the constrained optimum is b = 0: Z is the constant Z_0 + 1 (p* = 1 Pa, immaterial).
        2. phi(p) = phi_0 + c_phi p^(2/3): linear least squares with c_phi >= 0 (phi non-decreasing);
           c_phi = 0 with a single pressure or when the unconstrained fit falls with p.
        3. The domain (:class:`LawDomain`): the calibration pressures' span, and the span of the data's
           phi and Z widened to phi(p), Z(p) over those pressures.
        4. c_K, c_G: weighted linear least squares on relative errors; the degree is reduced to
           (number of distinct coordinations - 1) when the data cannot determine more, and further until
           c_K, c_G > 0 over the domain's coordinations (degree 0, a weighted mean ratio, always is), or
           with ``positive_above`` over every coordination above it (see there).

        Parameters
        ----------
        pressure : array_like
            Mean stress of each pack, compression positive [Pa], > 0.
        solid_fraction : array_like
            Solid fraction [-], in (0, 1).
        coordination : array_like
            Mean (mechanical) coordination [-], > 0.
        bulk, shear : array_like
            Measured moduli [Pa], > 0.
        grain : Grain
            Grain material of the packs (default :data:`emt.GLASS`); sets the EMT prefactors.
        degree : int
            Highest degree m of the polynomial c(Z) in 3/Z (0 = constant factor), >= 0.
        positive_above : float or None
            If given (a coordination [-], > 0; :data:`Z_MIN_STABLE` = 4 is the physical choice), c_K and c_G
            must be positive for every Z > z_low = max(Z_0, positive_above), i.e. along the whole state
            relation Z(p) down to that coordination. Where the unconstrained fit is not, the factor is fitted
            again in the form c = (1 - z_low / Z) q(Z), positive above z_low if q is: a modulus that vanishes
            at the isostatic coordination, as the shear modulus of a pack does at jamming (Z_iso = d + 1 = 4
            with friction: Somfai et al. 2007, Phys. Rev. E 75, 020301; 2d = 6 without: O'Hern et al. 2003,
            Phys. Rev. E 68, 011306). Only if neither is positive is the degree lowered. Both steps are noted
            in ``residuals.notes``. None (default): no such check.

        Returns
        -------
        ElasticLaw
            With ``residuals`` filled and :attr:`domain` as in step 3.

        Raises
        ------
        ValueError
            On bad input (non-finite, out of range, mismatched lengths) or fewer than 2 points.
        """
        p = as_float_array("pressure", pressure).ravel()
        arrays = [p]
        for name, value in (("solid_fraction", solid_fraction), ("coordination", coordination),
                            ("bulk", bulk), ("shear", shear)):
            a = as_float_array(name, value).ravel()
            if a.shape != p.shape:
                raise ValueError(f"{name} has {a.size} entries but pressure has {p.size}")
            arrays.append(a)
        p, phi, z, k, g = arrays
        if not (isinstance(degree, (int, np.integer)) and degree >= 0):
            raise ValueError(f"degree = {degree!r} must be an integer >= 0")
        if positive_above is not None and not (np.isfinite(positive_above) and positive_above > 0):
            raise ValueError(f"positive_above = {positive_above!r} is outside the allowed range (0, inf) or None")
        if p.size < 2:
            raise ValueError(f"need at least 2 calibration points, got {p.size}")
        if np.any(p <= 0):
            raise ValueError(f"pressure = {float(p[p <= 0][0])!r} must be > 0 [Pa] for calibration")
        check_solid_fraction(phi)
        check_coordination(z)
        for name, a in (("bulk", k), ("shear", g)):
            if np.any(a <= 0):
                raise ValueError(f"{name} = {float(a[a <= 0][0])!r} must be > 0 [Pa]")
        notes = []
        n_z = np.unique(z).size
        used = min(int(degree), n_z - 1, p.size - 1)
        if used < degree:
            notes.append(f"c(Z) degree reduced from {degree} to {used}: {n_z} distinct coordinations")

        ak, ag = emt_prefactors(grain)
        base = np.cbrt((phi * z) ** 2 * p)

        def fit_factor(ratio, deg):
            # minimise sum ((V c - r) / r)^2: rows scaled by 1/r.
            vander = np.vander(3.0 / z, deg + 1, increasing=True)
            coef, *_ = np.linalg.lstsq(vander / ratio[:, None], np.ones_like(ratio), rcond=None)
            return tuple(float(c) for c in coef)

        z0, pstar, b, znote = _fit_coordination(p, z)
        if znote:
            notes.append(znote)
        if np.unique(p).size == 1:
            phi0, cphi = float(np.mean(phi)), 0.0
            notes.append("phi(p) constant: a single pressure")
        else:
            design = np.column_stack([np.ones_like(p), np.cbrt(p) ** 2])
            (phi0, cphi), *_ = np.linalg.lstsq(design, phi, rcond=None)
            if cphi < 0.0:
                # the objective is a convex quadratic, so with its unconstrained minimum at c_phi < 0 the
                # minimum over c_phi >= 0 lies on c_phi = 0, where phi_0 is the mean
                notes.append(f"phi(p) constant: the unconstrained fit fell with pressure (c_phi = {cphi:.4g} "
                             "Pa^(-2/3)); phi(p) is constrained non-decreasing")
                phi0, cphi = float(np.mean(phi)), 0.0

        prange = (float(p.min()), float(p.max()))
        ends = np.array(prange)
        state = cls(grain, (1.0,), (1.0,), z0, pstar, b, float(phi0), float(cphi), prange)
        phi_ends, z_ends = state.solid_fraction(ends), state.coordination(ends)
        phi_range = (float(min(phi.min(), phi_ends[0])), float(max(phi.max(), phi_ends[1])))
        z_range = (float(min(z.min(), z_ends[0])), float(max(z.max(), z_ends[1])))
        # c(Z) is a fraction of the affine modulus, so it must stay positive wherever the law accepts a
        # state: over the domain's coordinations, and with positive_above over every Z >= max(Z_0,
        # positive_above) too, i.e. along the whole state relation Z(p) down to that coordination. A
        # polynomial fitted over a narrow range of Z can turn negative just below it (measured: degree 2 on
        # Z = 6.34-6.82 of 100-grain packs gave c_G < 0 at Z = 4.7, a negative shear modulus at 100 Pa
        # in a column), so the degree is lowered until both factors are positive there (degree 0 is a
        # positive constant).
        if positive_above is None:
            x_bottom, x_top = 3.0 / z_range[1], 3.0 / z_range[0]
            where = f"Z in [{z_range[0]:.4g}, {z_range[1]:.4g}]"
        else:
            z_low = min(z_range[0], max(z0, float(positive_above)))
            x_bottom, x_top = 0.0, 3.0 / z_low
            where = f"Z >= {z_low:.4g}"
        def fit_vanishing(ratio, deg):
            # c(x) = (1 - x / x_top) q(x), q of degree deg - 1: c = 0 at Z = z_low, positive above it iff q > 0;
            # never when z_low is the domain's own lowest Z (the law would accept a state of zero modulus)
            if not x_top > 3.0 / z_range[0]:
                return None
            w = np.vander(3.0 / z, deg, increasing=True) * (1.0 - (3.0 / z) / x_top)[:, None]
            q, *_ = np.linalg.lstsq(w / ratio[:, None], np.ones_like(ratio), rcond=None)
            if not _positive_on(q, x_top, x_bottom):
                return None
            return tuple(float(c) for c in np.convolve(q, [1.0, -1.0 / x_top]))

        deg = used
        vanishing = []
        while True:
            ck = fit_factor(k / (ak * base), deg)
            cg = fit_factor(g / (ag * base), deg)
            if deg == 0:
                break
            ok_k, ok_g = _positive_on(ck, x_top, x_bottom), _positive_on(cg, x_top, x_bottom)
            if positive_above is not None:  # the jamming limit: a modulus may vanish at z_low, not below
                alt_k = None if ok_k else fit_vanishing(k / (ak * base), deg)
                alt_g = None if ok_g else fit_vanishing(g / (ag * base), deg)
                if (ok_k or alt_k) and (ok_g or alt_g):
                    vanishing = [name for name, alt in (("c_K", alt_k), ("c_G", alt_g)) if alt]
                    ck, cg = alt_k or ck, alt_g or cg
                    break
            elif ok_k and ok_g:
                break
            deg -= 1
        if deg < used:
            notes.append(f"c(Z) degree reduced from {used} to {deg}: the degree-{used} fit is not positive "
                         f"for {where}")
        if vanishing:
            notes.append(f"{' and '.join(vanishing)} fitted to vanish at Z = {3.0 / x_top:.4g}: the unconstrained "
                         f"degree-{deg} fit is not positive for {where}")

        law = cls(grain, ck, cg, z0, pstar, b, float(phi0), float(cphi), prange, None, phi_range, z_range)
        m = law(p, solid_fraction=phi, coordination=z)
        rk = m.bulk / k - 1.0
        rg = m.shear / g - 1.0
        rz = law.coordination(p) / z - 1.0
        rphi = law.solid_fraction(p) / phi - 1.0
        rms = lambda r: float(np.sqrt(np.mean(r * r)))  # noqa: E731
        residuals = LawResiduals(rms(rk), rms(rg), rms(rz), rms(rphi), float(np.max(np.abs(rk))),
                                 float(np.max(np.abs(rg))), int(p.size), "; ".join(notes))
        return cls(grain, ck, cg, z0, pstar, b, float(phi0), float(cphi), prange, residuals, phi_range, z_range)

    # ------------------------------------------------------------------ state relations
    def _coordination(self, p: np.ndarray) -> np.ndarray:
        if np.ndim(p) == 0:
            return self._coordination(np.atleast_1d(p))[0]
        out = np.multiply(p, 1.0 / self.coordination_pressure)
        np.power(out, self.coordination_exponent, out=out)
        out += self.coordination_offset
        return out

    def _solid_fraction(self, p: np.ndarray) -> np.ndarray:
        if np.ndim(p) == 0:
            return self._solid_fraction(np.atleast_1d(p))[0]
        out = np.cbrt(p)
        out *= out
        out *= self.solid_fraction_coefficient
        out += self.solid_fraction_offset
        return out

    def coordination(self, pressure):
        """Z(p) = Z_0 + (p/p*)^b [-] for pressure [Pa] >= 0 (S4 eq. 34 form)."""
        return scalar_or_array(self._coordination(check_pressure(pressure)))

    def solid_fraction(self, pressure):
        """phi(p) = phi_0 + c_phi p^(2/3) [-] for pressure [Pa] >= 0."""
        return scalar_or_array(self._solid_fraction(check_pressure(pressure)))

    def in_domain(self, pressure, solid_fraction=None, coordination=None):
        """True where the state lies in :attr:`domain` (bool, the broadcast shape; a numpy bool for scalars).

        ``pressure`` [Pa]; ``solid_fraction`` [-] and ``coordination`` [-] are tested when given (left None,
        the state relations supply them, and they lie in the domain exactly when the pressure does).
        """
        return self.domain.contains(pressure, solid_fraction, coordination)

    def in_range(self, pressure, solid_fraction=None, coordination=None):
        """The same as :meth:`in_domain` (kept under its earlier name)."""
        return self.in_domain(pressure, solid_fraction, coordination)

    # ------------------------------------------------------------------ evaluation
    def __call__(self, pressure, solid_fraction=None, coordination=None, extrapolate: bool = False) -> Moduli:
        """Tangent moduli K, G [Pa] at ``pressure`` (mean stress, compression positive [Pa], >= 0).

        ``solid_fraction`` [-] and ``coordination`` [-] (arrays broadcasting against pressure) default to
        the state relations phi(p), Z(p). Vectorised and evaluated in cache-sized chunks.

        Outside :attr:`domain` the law raises ``ValueError`` (naming the variable, its first offending
        value and the range) unless ``extrapolate`` is True. The returned :class:`Moduli` carries
        ``extrapolated``, a bool array of the moduli's shape: True at every point outside the domain (all
        False when ``extrapolate`` is False). Even when extrapolating, a state where phi(p) >= 1 or
        c_K(Z), c_G(Z) <= 0 at p > 0 (a non-positive modulus) is refused; at p = 0, K = G = 0.
        """
        p = check_pressure(pressure)
        phi = None if solid_fraction is None else check_solid_fraction(solid_fraction)
        z = None if coordination is None else check_coordination(coordination)
        given = [a for a in (phi, z) if a is not None]
        shape = np.broadcast_shapes(p.shape, *(a.shape for a in given))
        outside = self._outside(p, phi, z, shape, extrapolate)
        if outside is not None:
            self._refuse_unphysical(p, phi, z, shape, outside)
        # scalars stay scalars inside the blocks; arrays are broadcast to the common shape and flattened
        pf, phif, zf = (None if a is None else (a if (a.ndim == 0 and a is not p) else
                                                  np.broadcast_to(a, shape).ravel())
                        for a in (p, phi, z))
        n = pf.size
        bulk = np.empty(n)
        shear = np.empty(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            for lo in range(0, n, _CHUNK):
                sl = slice(lo, lo + _CHUNK)
                bulk[sl], shear[sl] = self._moduli_block(
                    pf[sl], phif if phif is None or phif.ndim == 0 else phif[sl],
                    zf if zf is None or zf.ndim == 0 else zf[sl])
        if outside is not None:
            # Hertz: no contact area at p = 0 (c(3/Z) is infinite there when Z(0) = Z_0 = 0)
            zero = pf == 0.0
            bulk[zero] = 0.0
            shear[zero] = 0.0
            flags = outside.reshape(shape)
        else:
            flags = np.zeros(shape, dtype=bool)
        return Moduli(scalar_or_array(bulk.reshape(shape)), scalar_or_array(shear.reshape(shape)),
                      scalar_or_array(flags))

    def _outside(self, p, phi, z, shape, extrapolate):
        """None if every point lies in the domain; else the flattened bool mask of the points outside it
        (raises ``ValueError`` instead when ``extrapolate`` is False)."""
        d = self.domain
        checks = [(name, a, getattr(d, name)) for name, a in
                  (("pressure", p), ("solid_fraction", phi), ("coordination", z)) if a is not None]
        # fast path: two reductions per variable
        if all(a.size == 0 or (a.min() >= rng[0] and a.max() <= rng[1]) for _, a, rng in checks):
            return None
        outside = np.zeros(shape, dtype=bool)
        for name, a, (lo, hi) in checks:
            bad = (a < lo) | (a > hi)
            if not np.any(bad):
                continue
            if not extrapolate:
                unit = _DOMAIN_LIMITS[name][3]
                raise ValueError(f"{name} = {float(a[bad].ravel()[0])!r} [{unit}] is outside the law's "
                                 f"calibrated domain [{lo!r}, {hi!r}]; pass extrapolate=True to evaluate there "
                                 "(every such point is flagged in Moduli.extrapolated)")
            outside |= np.broadcast_to(bad, shape)
        return outside.ravel()

    def _refuse_unphysical(self, p, phi, z, shape, outside):
        """Raise ``ValueError`` at an extrapolated state where phi is not in (0, 1) or c_K, c_G are not > 0."""
        pf = np.broadcast_to(p, shape).ravel()[outside]
        phif = self._solid_fraction(pf) if phi is None else np.broadcast_to(phi, shape).ravel()[outside]
        bad = (phif >= 1.0) | (phif <= 0.0)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"solid_fraction = {float(phif[i])!r} [-] (phi(p) at pressure = {float(pf[i])!r} "
                             "[Pa]) is outside the allowed range (0, 1): refused even with extrapolate=True")
        loaded = pf > 0.0
        zf = self._coordination(pf) if z is None else np.broadcast_to(z, shape).ravel()[outside]
        pf, zf = pf[loaded], zf[loaded]
        x = np.divide(3.0, zf)
        for name, coefs in (("bulk", self.bulk_coefficients), ("shear", self.shear_coefficients)):
            c = _poly_inplace(coefs, x, 1.0)
            if np.any(c <= 0.0):
                i = int(np.flatnonzero(c <= 0.0)[0])
                raise ValueError(f"coordination = {float(zf[i])!r} [-] at pressure = {float(pf[i])!r} [Pa]: the "
                                 f"fitted correction c(Z) = {float(c[i]):.4g} <= 0 would make the {name} modulus "
                                 "non-positive; refused even with extrapolate=True (c > 0 on the calibrated "
                                 f"coordination range {self.domain.coordination!r})")

    def _moduli_block(self, p, phi, z):
        if z is None:
            z = self._coordination(p)
        if phi is None:
            phi = self._solid_fraction(p)
        ak, ag = emt_prefactors(self.grain)
        pz = np.multiply(phi, z)
        base = np.cbrt(np.multiply(np.multiply(pz, pz), p))
        x = np.divide(3.0, z)
        return (np.multiply(_poly_inplace(self.bulk_coefficients, x, ak), base),
                np.multiply(_poly_inplace(self.shear_coefficients, x, ag), base))

    def derivative(self, pressure, extrapolate: bool = False) -> Moduli:
        """dK/dp and dG/dp [Pa/Pa] along the state relations phi(p), Z(p).

        .. math::

            \\frac{dK}{dp} = \\frac{A_K (\\phi Z)^{2/3} p^{1/3}}{p} \\Big[ c_K(Z)\\big(\\tfrac13
                + \\tfrac23 (\\tfrac{p\\phi'}{\\phi} + \\tfrac{p Z'}{Z})\\big) + \\frac{dc_K}{dZ}\\, p Z' \\Big],
            \\quad p Z' = b (Z - Z_0), \\quad p \\phi' = \\tfrac23 (\\phi - \\phi_0)

        and likewise for G. Diverges like p^(-2/3) as p -> 0 (returns inf at p = 0).

        Parameters
        ----------
        pressure : float or ndarray
            Mean stress, compression positive [Pa], >= 0.
        extrapolate : bool
            As for :meth:`__call__`: False (default) refuses a pressure outside :attr:`domain`; True
            evaluates there and flags it (states the law refuses even then are refused here too).

        Returns
        -------
        Moduli
            bulk = dK/dp, shear = dG/dp [-] (Pa per Pa), with ``extrapolated`` as for :meth:`__call__`.
        """
        p0 = check_pressure(pressure)
        shape = np.shape(p0)
        outside = self._outside(p0, None, None, shape, extrapolate)
        if outside is not None:
            self._refuse_unphysical(p0, None, None, shape, outside)
        pf = np.atleast_1d(p0).ravel()
        n = pf.size
        bulk = np.empty(n)
        shear = np.empty(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            for lo in range(0, n, _CHUNK):
                sl = slice(lo, lo + _CHUNK)
                bulk[sl], shear[sl] = self._derivative_block(pf[sl])
        if outside is not None:
            zero = pf == 0.0   # the p^(-2/3) divergence (NaN from c(3/Z) when Z(0) = Z_0 = 0)
            bulk[zero] = np.inf
            shear[zero] = np.inf
            flags = outside.reshape(shape)
        else:
            flags = np.zeros(shape, dtype=bool)
        return Moduli(scalar_or_array(bulk.reshape(shape)), scalar_or_array(shear.reshape(shape)),
                      scalar_or_array(flags))

    def _derivative_block(self, p):
        z = self._coordination(p)
        phi = self._solid_fraction(p)
        ak, ag = emt_prefactors(self.grain)
        scale = np.multiply(phi, z)
        scale *= scale
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.divide(scale, p * p)
        np.cbrt(scale, out=scale)                                   # (phi Z)^(2/3) p^(1/3) / p
        pzp = z - self.coordination_offset
        pzp *= self.coordination_exponent                           # p dZ/dp
        log_term = phi - self.solid_fraction_offset
        log_term *= 2.0 / 3.0                                       # p dphi/dp
        log_term /= phi
        tmp = pzp / z
        log_term += tmp
        log_term *= 2.0 / 3.0
        log_term += 1.0 / 3.0                                       # p dlnK/dp at fixed c
        x = np.divide(3.0, z)
        np.divide(x, z, out=tmp)
        tmp *= pzp                                                  # -(dx/dZ) p dZ/dp = (x/Z) p Z'

        def d(coefs, a):
            out = _poly_inplace(coefs, x, a)
            out *= log_term
            deriv = [i * c for i, c in enumerate(coefs)][1:]
            if deriv:
                corr = _poly_inplace(deriv, x, a)
                corr *= tmp
                out -= corr
            out *= scale
            return out

        return d(self.bulk_coefficients, ak), d(self.shear_coefficients, ag)

    # ------------------------------------------------------------------ serialisation
    def to_json(self) -> str:
        """JSON text of the law; floats are written with ``repr`` so :meth:`from_json` is exact."""
        data = {
            "format": _JSON_FORMAT,
            "grain": asdict(self.grain),
            "bulk_coefficients": list(self.bulk_coefficients),
            "shear_coefficients": list(self.shear_coefficients),
            "coordination_offset": self.coordination_offset,
            "coordination_pressure": self.coordination_pressure,
            "coordination_exponent": self.coordination_exponent,
            "solid_fraction_offset": self.solid_fraction_offset,
            "solid_fraction_coefficient": self.solid_fraction_coefficient,
            "domain": {name: list(getattr(self.domain, name)) for name in _DOMAIN_LIMITS},
            "residuals": None if self.residuals is None else asdict(self.residuals),
        }
        return json.dumps(data, indent=2, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "ElasticLaw":
        """Rebuild a law written by :meth:`to_json` (raises ``ValueError`` on another format).

        The earlier format ``emtcal.ElasticLaw/1`` (a pressure range only) is read too; its solid-fraction
        and coordination ranges are then the state relations' span over the pressure range.
        """
        data = json.loads(text)
        if data.get("format") == _JSON_FORMAT_V1:
            domain = {"pressure": data["pressure_range"], "solid_fraction": None, "coordination": None}
        elif data.get("format") == _JSON_FORMAT:
            domain = data["domain"]
        else:
            raise ValueError(f"format = {data.get('format')!r} is not {_JSON_FORMAT!r} (or {_JSON_FORMAT_V1!r})")
        ranges = {name: None if domain[name] is None else tuple(domain[name]) for name in _DOMAIN_LIMITS}
        res = data["residuals"]
        return cls(
            grain=Grain(**data["grain"]),
            bulk_coefficients=tuple(data["bulk_coefficients"]),
            shear_coefficients=tuple(data["shear_coefficients"]),
            coordination_offset=data["coordination_offset"],
            coordination_pressure=data["coordination_pressure"],
            coordination_exponent=data["coordination_exponent"],
            solid_fraction_offset=data["solid_fraction_offset"],
            solid_fraction_coefficient=data["solid_fraction_coefficient"],
            pressure_range=ranges["pressure"],
            residuals=None if res is None else LawResiduals(**res),
            solid_fraction_range=ranges["solid_fraction"],
            coordination_range=ranges["coordination"],
        )


def _positive_on(coefficients, x_top: float, x_bottom: float = 0.0) -> bool:
    """True if c(x) = sum c_i x^i > 0 for every x in [x_bottom, x_top] (x_top may be inf)."""
    c = np.asarray(coefficients, dtype=float)
    if not np.polyval(c[::-1], x_bottom) > 0:
        return False
    if c.size == 1:
        return True
    roots = np.roots(c[::-1])
    real = roots[np.abs(roots.imag) <= 1e-12 * np.maximum(1.0, np.abs(roots.real))].real
    return not np.any((real > x_bottom) & (real <= x_top))


def _fit_coordination(p: np.ndarray, z: np.ndarray) -> tuple[float, float, float, str]:
    """Relative least-squares fit of Z = Z0 + (p/p*)^b with b >= 0; returns (Z0, p*, b, note)."""

    def constant(why):
        # optimum of sum ((c / z) - 1)^2 over a constant c; b = 0 makes (p/p*)^b = 1 exactly
        c = float(np.sum(1.0 / z) / np.sum(1.0 / z**2))
        return c - 1.0, 1.0, 0.0, f"Z(p) constant ({why})"

    if np.unique(z).size == 1:
        return constant("a single coordination value")
    logp = np.log(p)
    if np.unique(p).size == 2:
        b = 1.0 / 3.0
        w = 1.0 / z
        design = np.column_stack([np.ones_like(p), np.exp(b * logp)]) * w[:, None]
        (z0, s), *_ = np.linalg.lstsq(design, np.ones_like(p), rcond=None)
        if not s > 0:
            return constant("coordination does not increase with pressure")
        return float(z0), float(s ** (-1.0 / b)), b, "Z(p) exponent fixed at 1/3 (S4 eq. 34): 2 distinct pressures"
    if np.unique(p).size == 1:
        return constant("a single pressure")
    zmin = float(z.min())

    def inner(z0):
        y = np.log(np.maximum(z - z0, 1e-300))
        slope, intercept = np.polyfit(logp, y, 1)
        return slope, intercept

    def objective(z0):
        slope, intercept = inner(z0)
        model = z0 + np.exp(slope * logp + intercept)
        return float(np.sum((model / z - 1.0) ** 2))

    upper = zmin - 1e-9 * max(zmin, 1.0)
    candidates = np.linspace(0.0, upper, 41)
    z0 = float(candidates[int(np.argmin([objective(c) for c in candidates]))])
    slope, intercept = inner(z0)
    if not slope > 0:
        return constant("coordination does not increase with pressure")

    def resid(theta):
        z0_, logps, b_ = theta
        return (z0_ + np.exp(b_ * (logp - logps))) / z - 1.0

    # polish inside the scanned range: 0 <= Z_0 < min Z and b >= 0 (an unbounded polish drifted to
    # Z_0 = -11.2, b = 0.0125 on noisy 100-grain data, a logarithm in disguise with Z < 4 below 100 Pa)
    sol = optimize.least_squares(resid, [min(z0, upper), -intercept / slope, slope], method="trf",
                                 bounds=([0.0, -np.inf, 0.0], [upper, np.inf, np.inf]),
                                 xtol=1e-15, ftol=1e-15, gtol=1e-15)
    z0_, logps, b_ = (float(v) for v in sol.x)
    if not (b_ > 0 and np.isfinite(logps)):
        return constant("coordination does not increase with pressure")
    return z0_, float(np.exp(logps)), b_, ""
