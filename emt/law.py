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

Extrapolation: c(Z) is a polynomial fitted over the calibrated coordinations only; far outside them (in
particular for a user-supplied ``coordination``) it can turn negative. Along the state relations Z(p) is
monotone in p, so :meth:`ElasticLaw.in_range` on the pressure is the extrapolation flag.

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

__all__ = ["LawResiduals", "ElasticLaw", "emt_prefactors"]

_JSON_FORMAT = "emtcal.ElasticLaw/1"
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
        (min, max) calibrated pressure [Pa]; see :meth:`in_range`.
    residuals : LawResiduals or None
        Fit residuals (None for a law built by hand).

    Examples
    --------
    >>> from emt import GLASS
    >>> law = ElasticLaw.hertz_mindlin(GLASS)            # EMT with Makse et al. (2004) Z(p)
    >>> m = law(1e6, solid_fraction=0.64, coordination=6.0)
    >>> print(f"{m.bulk:.6e} {m.shear:.6e}")
    4.777882e+08 6.689035e+08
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

    def __post_init__(self) -> None:
        object.__setattr__(self, "bulk_coefficients", tuple(float(c) for c in self.bulk_coefficients))
        object.__setattr__(self, "shear_coefficients", tuple(float(c) for c in self.shear_coefficients))
        object.__setattr__(self, "pressure_range", tuple(float(c) for c in self.pressure_range))
        if not self.bulk_coefficients or not self.shear_coefficients:
            raise ValueError("bulk_coefficients and shear_coefficients must not be empty")
        if not self.coordination_pressure > 0.0:
            raise ValueError(f"coordination_pressure = {self.coordination_pressure!r} must be > 0 [Pa]")
        lo, hi = self.pressure_range
        if not (0.0 <= lo <= hi):
            raise ValueError(f"pressure_range = {self.pressure_range!r} must satisfy 0 <= min <= max [Pa]")

    # ------------------------------------------------------------------ construction
    @classmethod
    def hertz_mindlin(cls, grain: Grain, coordination_offset: float = 6.0, coordination_pressure: float = 6e4,
                      coordination_exponent: float = 1.0 / 3.0, solid_fraction_offset: float = 0.64,
                      solid_fraction_coefficient: float = 0.0,
                      pressure_range: tuple = (1e3, 1e8)) -> "ElasticLaw":
        """Uncalibrated law: no-slip Hertz–Mindlin EMT (c_K = c_G = 1) with the Z(p) of S4 eq. 34.

        Defaults: Z = 6 + (p / 0.06 MPa)^(1/3) (Makse et al. 2004, Phys. Rev. E 70, 061302; S4 eq. 34),
        phi = 0.64 [-] constant, pressure range 1 kPa–100 MPa [Pa] (nominal, not calibrated).
        """
        return cls(grain, (1.0,), (1.0,), coordination_offset, coordination_pressure, coordination_exponent,
                   solid_fraction_offset, solid_fraction_coefficient, pressure_range, None)

    @classmethod
    def fit(cls, pressure, solid_fraction, coordination, bulk, shear, grain: Grain = GLASS,
            degree: int = 2, positive_above: float | None = None) -> "ElasticLaw":
        """Fit the law to pack results (arrays of equal length, one entry per relaxed pack).

        What is fitted, in order (each step documented in ``residuals.notes`` when it falls back):

        1. c_K, c_G: weighted linear least squares on relative errors; the degree is reduced to
           (number of distinct coordinations - 1) when the data cannot determine more.
        2. Z(p) = Z_0 + (p/p*)^b: relative nonlinear least squares with b >= 0. With only 2 distinct
           pressures b is fixed at 1/3 (S4 eq. 34) and (Z_0, p*) follow by linear least squares. When the
           coordination does not grow with pressure (or takes one value, e.g. the ``z_evolution`` effect
           off), the constrained optimum is b = 0: Z is the constant Z_0 + 1 (p* = 1 Pa, immaterial).
        3. phi(p) = phi_0 + c_phi p^(2/3): linear least squares (c_phi = 0 with a single pressure).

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
            If given (a coordination [-], > 0; :data:`Z_MIN_STABLE` = 4 is the physical choice), the degree
            is lowered further until c_K and c_G are positive for every Z >= max(Z_0, positive_above),
            i.e. along the whole state relation Z(p) down to that coordination; noted in
            ``residuals.notes``. None (default): no such check.

        Returns
        -------
        ElasticLaw
            With ``residuals`` filled and ``pressure_range`` the min/max of ``pressure``.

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
        # positive_above: c(Z) is a fraction of the affine modulus, so it must stay positive wherever the
        # state relation takes a mechanically meaningful Z, Z >= max(Z_0, positive_above) (Z(p) is
        # monotone: 3/Z in [0, 3 / max(Z_0, positive_above)] covers every such p >= 0). A polynomial
        # fitted over a narrow range of Z can turn negative just below it (measured: degree 2 on
        # Z = 6.34-6.82 of 100-grain packs gave c_G < 0 at Z = 4.7, a negative shear modulus at 100 Pa
        # in a column), so the degree is lowered until both factors are positive there (degree 0 is a
        # positive constant).
        deg = used
        while True:
            ck = fit_factor(k / (ak * base), deg)
            cg = fit_factor(g / (ag * base), deg)
            if positive_above is None or deg == 0:
                break
            x_top = 3.0 / max(z0, float(positive_above))
            if _positive_on(ck, x_top) and _positive_on(cg, x_top):
                break
            deg -= 1
        if deg < used:
            notes.append(f"c(Z) degree reduced from {used} to {deg}: the degree-{used} fit is not positive "
                         f"for Z >= {max(z0, float(positive_above)):.4g}")
        if np.unique(p).size == 1:
            phi0, cphi = float(np.mean(phi)), 0.0
            notes.append("phi(p) constant: a single pressure")
        else:
            design = np.column_stack([np.ones_like(p), np.cbrt(p) ** 2])
            (phi0, cphi), *_ = np.linalg.lstsq(design, phi, rcond=None)

        prange = (float(p.min()), float(p.max()))
        law = cls(grain, ck, cg, z0, pstar, b, float(phi0), float(cphi), prange)
        m = law(p, solid_fraction=phi, coordination=z)
        rk = m.bulk / k - 1.0
        rg = m.shear / g - 1.0
        rz = law.coordination(p) / z - 1.0
        rphi = law.solid_fraction(p) / phi - 1.0
        rms = lambda r: float(np.sqrt(np.mean(r * r)))  # noqa: E731
        residuals = LawResiduals(rms(rk), rms(rg), rms(rz), rms(rphi), float(np.max(np.abs(rk))),
                                 float(np.max(np.abs(rg))), int(p.size), "; ".join(notes))
        return cls(grain, ck, cg, z0, pstar, b, float(phi0), float(cphi), prange, residuals)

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

    def in_range(self, pressure):
        """True where pressure [Pa] lies inside the calibrated ``pressure_range`` (bool, same shape)."""
        p = np.asarray(pressure, dtype=float)
        lo, hi = self.pressure_range
        return scalar_or_array((p >= lo) & (p <= hi))

    # ------------------------------------------------------------------ evaluation
    def __call__(self, pressure, solid_fraction=None, coordination=None) -> Moduli:
        """Tangent moduli K, G [Pa] at ``pressure`` (mean stress, compression positive [Pa], >= 0).

        ``solid_fraction`` [-] and ``coordination`` [-] (arrays broadcasting against pressure) default to
        the state relations phi(p), Z(p). Vectorised and evaluated in cache-sized chunks; outside
        ``pressure_range`` the law extrapolates without complaint — use :meth:`in_range` to flag such points.
        """
        p = check_pressure(pressure)
        phi = None if solid_fraction is None else check_solid_fraction(solid_fraction)
        z = None if coordination is None else check_coordination(coordination)
        given = [a for a in (phi, z) if a is not None]
        shape = np.broadcast_shapes(p.shape, *(a.shape for a in given))
        # scalars stay scalars inside the blocks; arrays are broadcast to the common shape and flattened
        pf, phif, zf = (None if a is None else (a if (a.ndim == 0 and a is not p) else
                                                  np.broadcast_to(a, shape).ravel())
                        for a in (p, phi, z))
        n = pf.size
        bulk = np.empty(n)
        shear = np.empty(n)
        for lo in range(0, n, _CHUNK):
            sl = slice(lo, lo + _CHUNK)
            bulk[sl], shear[sl] = self._moduli_block(
                pf[sl], phif if phif is None or phif.ndim == 0 else phif[sl], zf if zf is None or zf.ndim == 0 else zf[sl])
        return Moduli(scalar_or_array(bulk.reshape(shape)), scalar_or_array(shear.reshape(shape)))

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

    def derivative(self, pressure) -> Moduli:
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

        Returns
        -------
        Moduli
            bulk = dK/dp, shear = dG/dp [-] (Pa per Pa).
        """
        p0 = check_pressure(pressure)
        pf = np.atleast_1d(p0).ravel()
        n = pf.size
        bulk = np.empty(n)
        shear = np.empty(n)
        for lo in range(0, n, _CHUNK):
            sl = slice(lo, lo + _CHUNK)
            bulk[sl], shear[sl] = self._derivative_block(pf[sl])
        shape = np.shape(p0)
        return Moduli(scalar_or_array(bulk.reshape(shape)), scalar_or_array(shear.reshape(shape)))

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
            "pressure_range": list(self.pressure_range),
            "residuals": None if self.residuals is None else asdict(self.residuals),
        }
        return json.dumps(data, indent=2, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "ElasticLaw":
        """Rebuild a law written by :meth:`to_json` (raises ``ValueError`` on another format)."""
        data = json.loads(text)
        if data.get("format") != _JSON_FORMAT:
            raise ValueError(f"format = {data.get('format')!r} is not {_JSON_FORMAT!r}")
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
            pressure_range=tuple(data["pressure_range"]),
            residuals=None if res is None else LawResiduals(**res),
        )


def _positive_on(coefficients, x_top: float) -> bool:
    """True if c(x) = sum c_i x^i > 0 for every x in [0, x_top] (x_top may be inf)."""
    c = np.asarray(coefficients, dtype=float)
    if not c[0] > 0:
        return False
    if c.size == 1:
        return True
    roots = np.roots(c[::-1])
    real = roots[np.abs(roots.imag) <= 1e-12 * np.maximum(1.0, np.abs(roots.real))].real
    return not np.any((real > 0) & (real <= x_top))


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
