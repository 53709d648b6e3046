"""Unsaturated sediments: intergranular stress from suction and saturation (S4 Sec. 7) and V_S(z).

Chain of relations (every step is a function here; :func:`unsaturated_profile` runs them for a column):

1. Water retention, drying and wetting branches: van Genuchten (1980, Soil Sci. Soc. Am. J. 44, 892-898,
   eq. 3 with m = 1 - 1/n), residual degree of saturation S_rm,

   .. math:: S_r(s) = S_{rm} + (1 - S_{rm})\\,[1 + (\\alpha s)^n]^{-(1 - 1/n)}.

   The wetting branch takes alpha_w = 2 alpha_d (Kool & Parker 1987, Water Resour. Res. 23(1), 105-114:
   the wetting curve approximated by the drying curve with alpha doubled); at the same suction the
   drying branch holds more water.
2. Intergranular stress, S4 eq. 39 (Boso et al.), mean (isotropic) part, with sigma^{*b} = s and a
   suction-independent meniscus stress p*_m:

   .. math:: p^* = p + s\\,\\frac{S_r - S_{rm}}{1 - S_{rm}} + p^*_m\\left(1 - \\frac{S_r - S_{rm}}{1 - S_{rm}}\\right)

   with p the mean net stress (total minus pore-air pressure, u_a = 0). Bishop's stress, S4 eq. 38,
   p'' = p + S_r s, is computed alongside for comparison.
3. Shear modulus at p*: S4 eq. 40 (simple-cubic lattice, normal contacts only) or any calibrated law
   ``law(pressure) -> emt.Moduli`` (e.g. ``emt.ElasticLaw``),

   .. math:: G = \\frac{2}{7}\\,\\frac{d^2}{V}\\,\\frac{3}{2}\\,k_{n0}^{2/3}\\left(\\frac{p^* V}{2 d}\\right)^{1/3}.

4. Column above a water table in hydrostatic equilibrium: suction s(z) = rho_w g (z_w - z) above the
   table, pore pressure rho_w g (z - z_w) below it (there p* reduces to Terzaghi's p - u), vertical total
   stress from the saturation-dependent unit weight, mean stress p = sigma_v' (1 + 2 K_0) / 3 (sigma_v' the
   net vertical stress above the table, Terzaghi's sigma_v - u_w below), and
   V_S = sqrt(G / rho) (S4 eq. 11).

Why the wetting branch can be stiffer (S4 Sec. 7): at equal suction S_r,wet < S_r,dry, and eq. 39 gives
p*_wet - p*_dry = (Theta_dry - Theta_wet)(p*_m - s): the wetting branch carries the larger intergranular
stress wherever s < p*_m, while Bishop's p'' is always larger on the drying branch.

Equations 38-40 are evaluated by ``emt`` (``emt.bishop_effective_stress``, ``emt.intergranular_stress``,
``emt.cubic_lattice_shear_modulus``); this module adds the retention curve, the column and the studies.

Parameters in :class:`UnsaturatedSpec` defaults are illustrative for a uniform fine quartz sand; the
retention and meniscus values of S4's reference [42] are not reproduced here (they are not in S4).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

import emt

__all__ = [
    "GRAVITY", "WATER_DENSITY", "VanGenuchten", "RetentionCurve", "UnsaturatedSpec", "UnsaturatedProfileResult",
    "HysteresisResult", "van_genuchten_saturation", "intergranular_stress", "bishop_stress",
    "hertz_normal_coefficient", "lattice_shear_modulus", "unsaturated_profile", "hysteresis_loop",
]

#: Standard gravity [m/s^2] (CGPM 1901).
GRAVITY = 9.80665
#: Water density at about 20 C [kg/m^3] (CRC Handbook, 0.9982 g/cm^3).
WATER_DENSITY = 998.2


def _positive(name, value):
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {value!r} is outside the allowed range (0, inf)")
    return v


def _unit_interval(name, value, *, closed_high=False):
    v = float(value)
    ok = 0 <= v <= 1 if closed_high else 0 <= v < 1
    if not (np.isfinite(v) and ok):
        raise ValueError(f"{name} = {value!r} is outside the allowed range [0, 1{']' if closed_high else ')'}")
    return v


def van_genuchten_saturation(suction, air_entry_parameter, shape_exponent, residual_saturation):
    """Degree of saturation on one branch of a van Genuchten retention curve.

    .. math:: S_r = S_{rm} + (1 - S_{rm})\\,[1 + (\\alpha s)^n]^{-(1 - 1/n)}

    Parameters
    ----------
    suction : float or ndarray
        Matric suction s = u_a - u_w, >= 0 [Pa].
    air_entry_parameter : float
        alpha, the inverse of the characteristic suction [1/Pa], > 0.
    shape_exponent : float
        n [-], > 1.
    residual_saturation : float
        S_rm, the degree of saturation of the meniscus-only region [-], in [0, 1).

    Returns
    -------
    float or ndarray
        S_r [-], in (S_rm, 1].

    References
    ----------
    van Genuchten (1980), Soil Sci. Soc. Am. J. 44, 892-898, eq. 3 with m = 1 - 1/n.

    Examples
    --------
    >>> print(f"{van_genuchten_saturation(0.0, 1e-3, 3.0, 0.1):.6e}")
    1.000000e+00
    >>> print(f"{van_genuchten_saturation(1000.0, 1e-3, 2.0, 0.0):.6e}")   # (1 + 1)^(-1/2)
    7.071068e-01
    """
    alpha = _positive("air_entry_parameter", air_entry_parameter)
    n = float(shape_exponent)
    if not (np.isfinite(n) and n > 1):
        raise ValueError(f"shape_exponent = {shape_exponent!r} is outside the allowed range (1, inf)")
    s_rm = _unit_interval("residual_saturation", residual_saturation)
    s = np.asarray(suction, dtype=float)
    if np.any(~np.isfinite(s)) or np.any(s < 0):
        raise ValueError(f"suction must be finite and >= 0 [Pa]; got min {np.min(s)!r}")
    out = s_rm + (1.0 - s_rm) * (1.0 + (alpha * s) ** n) ** (-(1.0 - 1.0 / n))
    return out[()] if out.ndim == 0 else out


@dataclass(frozen=True)
class VanGenuchten:
    """One retention branch (van Genuchten 1980, eq. 3).

    Parameters
    ----------
    air_entry_parameter : float
        alpha [1/Pa].
    shape_exponent : float
        n [-], > 1.
    residual_saturation : float
        S_rm [-], in [0, 1).
    """

    air_entry_parameter: float
    shape_exponent: float
    residual_saturation: float

    def __post_init__(self) -> None:
        van_genuchten_saturation(0.0, self.air_entry_parameter, self.shape_exponent, self.residual_saturation)

    def saturation(self, suction):
        """S_r(s) [-] for suction [Pa]."""
        return van_genuchten_saturation(suction, self.air_entry_parameter, self.shape_exponent,
                                        self.residual_saturation)


@dataclass(frozen=True)
class RetentionCurve:
    """Hysteretic water retention: a drying (main drainage) and a wetting (main imbibition) branch.

    Both branches must share S_rm (the meniscus region of S4 eq. 39 is one region).
    """

    drying: VanGenuchten
    wetting: VanGenuchten

    def __post_init__(self) -> None:
        if self.drying.residual_saturation != self.wetting.residual_saturation:
            raise ValueError("drying and wetting branches must share residual_saturation (S_rm of S4 eq. 39)")

    @classmethod
    def kool_parker(cls, drying: VanGenuchten) -> "RetentionCurve":
        """Wetting branch with alpha_w = 2 alpha_d, same n and S_rm (Kool & Parker 1987)."""
        wet = VanGenuchten(2.0 * drying.air_entry_parameter, drying.shape_exponent, drying.residual_saturation)
        return cls(drying, wet)

    def branch(self, name: str) -> VanGenuchten:
        if name not in ("drying", "wetting"):
            raise ValueError(f"branch = {name!r}; allowed: 'drying', 'wetting'")
        return getattr(self, name)


def intergranular_stress(net_stress, suction, saturation, residual_saturation, meniscus_stress):
    """Mean intergranular stress of an unsaturated packing, S4 eq. 39 (Boso et al.) — ``emt.intergranular_stress``.

    .. math:: p^* = p + s\\,\\Theta + p^*_m (1 - \\Theta), \\quad \\Theta = \\frac{S_r - S_{rm}}{1 - S_{rm}}

    The formula lives in emt (one source); this name is kept for the column code. At S_r = 1 it is
    p + s: with p the net stress sigma - u_a that is Terzaghi's sigma - u_w.

    Parameters
    ----------
    net_stress : float or ndarray
        Mean net stress p = sigma - u_a, compression positive [Pa].
    suction : float or ndarray
        Matric suction s >= 0 [Pa].
    saturation : float or ndarray
        Degree of saturation S_r [-], in [S_rm, 1].
    residual_saturation : float
        S_rm [-], in [0, 1).
    meniscus_stress : float
        p*_m, intergranular stress of the meniscus-only region, independent of suction [Pa], >= 0.

    Examples
    --------
    >>> print(f"{intergranular_stress(10e3, 5e3, 1.0, 0.1, 8e3):.6e}")   # saturated: p + s
    1.500000e+04
    >>> print(f"{intergranular_stress(10e3, 5e3, 0.1, 0.1, 8e3):.6e}")   # menisci only: p + p*_m
    1.800000e+04
    """
    return emt.intergranular_stress(net_stress, suction, saturation, residual_saturation, meniscus_stress)


def bishop_stress(net_stress, suction, saturation):
    """Bishop's mean effective stress with chi = S_r, S4 eq. 38 — ``emt.bishop_effective_stress`` with u_a = 0.

    .. math:: p'' = p + S_r\\, s

    Parameters
    ----------
    net_stress : float or ndarray
        Mean net stress p = sigma - u_a [Pa].
    suction : float or ndarray
        Matric suction s [Pa].
    saturation : float or ndarray
        Degree of saturation S_r [-].

    Examples
    --------
    >>> print(f"{bishop_stress(10e3, 5e3, 0.5):.6e}")
    1.250000e+04
    """
    return emt.bishop_effective_stress(net_stress, 0.0, suction, saturation)


def hertz_normal_coefficient(grain: emt.Grain, diameter: float) -> float:
    """k_n0 of the Hertz law F = k_n0 delta^(3/2) for two identical spheres [N/m^(3/2)].

    .. math:: k_{n0} = \\frac{4}{3} E^* \\sqrt{R^*} = \\frac{2}{3}\\,\\frac{G_g\\, d^{1/2}}{1 - \\nu}

    (E* = G_g/(1-nu), R* = d/4; dF/d delta reproduces S4 eq. 20.)

    Parameters
    ----------
    grain : emt.Grain
        Grain material.
    diameter : float
        Grain diameter d [m].

    Examples
    --------
    >>> g = emt.Grain(shear_modulus=30e9, poisson_ratio=0.25, density=2650.0)
    >>> print(f"{hertz_normal_coefficient(g, 1e-4):.6e}")
    2.666667e+08
    """
    d = _positive("diameter", diameter)
    return 2.0 / 3.0 * grain.shear_modulus * np.sqrt(d) / (1.0 - grain.poisson_ratio)


def lattice_shear_modulus(intergranular_stress, diameter, normal_coefficient, volume=None):
    """Shear modulus C_1212 of a simple-cubic packing at intergranular stress p*, S4 eq. 40.

    .. math:: G = \\frac{2}{7}\\,\\frac{d^2}{V}\\,\\frac{3}{2}\\,k_{n0}^{2/3}\\left(\\frac{p^* V}{2 d}\\right)^{1/3}

    Evaluated by ``emt.cubic_lattice_shear_modulus`` (one source); this wrapper supplies V = d^3.

    Parameters
    ----------
    intergranular_stress : float or ndarray
        p* [Pa], >= 0.
    diameter : float
        Mean grain diameter d = D_50 [m].
    normal_coefficient : float
        k_n0 of F = k_n0 delta^(3/2) [N/m^(3/2)] (S4: a calibration constant; Hertz value from
        :func:`hertz_normal_coefficient`).
    volume : float, optional
        V [m^3]; default d^3 (one simple-cubic cell per grain). S4 extends V to the sample.

    Returns
    -------
    float or ndarray
        G [Pa].

    Examples
    --------
    >>> g1 = lattice_shear_modulus(1e4, 1e-4, 2.5e8)
    >>> print(f"{lattice_shear_modulus(8e4, 1e-4, 2.5e8) / g1:.6e}")   # G ~ p*^(1/3)
    2.000000e+00
    """
    d = _positive("diameter", diameter)
    v = d**3 if volume is None else _positive("volume", volume)
    return emt.cubic_lattice_shear_modulus(intergranular_stress, d, v, normal_coefficient)


# ---------------------------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class UnsaturatedSpec:
    """A sand column above a water table (all SI).

    Parameters
    ----------
    retention : RetentionCurve
        Drying and wetting branches.
    meniscus_stress : float
        p*_m of S4 eq. 39 [Pa].
    grain : emt.Grain
        Grain material (density and, for eq. 40, stiffness).
    diameter : float
        D_50 [m].
    solid_fraction : float
        Solid fraction phi [-] (taken constant with depth).
    water_table_depth : float
        z_w [m] below the surface.
    height : float
        Column height [m] (>= z_w gives a saturated part below the table).
    earth_pressure_coefficient : float
        K_0 [-], mean stress p = sigma_v (1 + 2 K_0)/3.
    surcharge : float
        Vertical load at the surface [Pa].
    normal_coefficient : float, optional
        k_n0 [N/m^(3/2)]; default the Hertz value of ``grain`` at ``diameter``.
    points : int
        Depth samples [-].
    """

    retention: RetentionCurve = field(default_factory=lambda: RetentionCurve.kool_parker(
        VanGenuchten(air_entry_parameter=1.0 / 4.0e3, shape_exponent=5.0, residual_saturation=0.08)))
    meniscus_stress: float = 6.0e3
    grain: emt.Grain = emt.QUARTZ
    diameter: float = 2.0e-4
    solid_fraction: float = 0.60
    water_table_depth: float = 2.0
    height: float = 3.0
    earth_pressure_coefficient: float = 0.5
    surcharge: float = 0.0
    normal_coefficient: float | None = None
    points: int = 301

    def __post_init__(self) -> None:
        _positive("diameter", self.diameter)
        _positive("height", self.height)
        _positive("earth_pressure_coefficient", self.earth_pressure_coefficient)
        if not 0 < self.solid_fraction < 1:
            raise ValueError(f"solid_fraction = {self.solid_fraction!r} is outside the allowed range (0, 1)")
        if not (np.isfinite(self.water_table_depth) and 0 <= self.water_table_depth):
            raise ValueError(f"water_table_depth = {self.water_table_depth!r} is outside the allowed range [0, inf) [m]")
        if not (np.isfinite(self.surcharge) and self.surcharge >= 0):
            raise ValueError(f"surcharge = {self.surcharge!r} is outside the allowed range [0, inf) [Pa]")
        if int(self.points) < 2:
            raise ValueError(f"points = {self.points!r} is outside the allowed range [2, inf)")

    @property
    def k_n0(self) -> float:
        """k_n0 [N/m^(3/2)] used by S4 eq. 40."""
        if self.normal_coefficient is not None:
            return _positive("normal_coefficient", self.normal_coefficient)
        return hertz_normal_coefficient(self.grain, self.diameter)


@dataclass(frozen=True)
class UnsaturatedProfileResult:
    """V_S(z) of a column on the drying and wetting branches (arrays of shape (points,), SI).

    Attributes
    ----------
    depth : ndarray
        z below the surface [m].
    suction : ndarray
        s [Pa] (0 below the water table).
    pore_water_pressure : ndarray
        u_w [Pa] (negative above the table: -s).
    saturation : dict
        Branch -> S_r [-].
    net_stress : dict
        Branch -> mean net stress p [Pa] (the unit weight depends on S_r).
    intergranular_stress : dict
        Branch -> p* of S4 eq. 39 [Pa].
    bishop_stress : dict
        Branch -> p'' of S4 eq. 38 [Pa].
    shear_modulus : dict
        Branch -> G at p* [Pa].
    density : dict
        Branch -> bulk density [kg/m^3].
    s_speed : dict
        Branch -> V_S [m/s].
    model : str
        ``"S4 eq. 40"`` or the law's repr.
    converged : bool
        True (closed-form, trapezoidal stress integration).
    wall_time : float
        [s].
    """

    depth: np.ndarray
    suction: np.ndarray
    pore_water_pressure: np.ndarray
    saturation: dict
    net_stress: dict
    intergranular_stress: dict
    bishop_stress: dict
    shear_modulus: dict
    density: dict
    s_speed: dict
    model: str
    converged: bool
    wall_time: float

    @property
    def rows(self) -> list[tuple]:
        """Table rows (z [m], s [Pa], S_r dry, S_r wet, p* dry [Pa], p* wet [Pa], V_S dry, V_S wet [m/s])."""
        return [(float(z), float(s), float(a), float(b), float(c), float(d), float(e), float(f))
                for z, s, a, b, c, d, e, f in zip(
                    self.depth, self.suction, self.saturation["drying"], self.saturation["wetting"],
                    self.intergranular_stress["drying"], self.intergranular_stress["wetting"],
                    self.s_speed["drying"], self.s_speed["wetting"])]

    ROW_HEADER = ("depth_m", "suction_pa", "saturation_drying", "saturation_wetting",
                  "intergranular_stress_drying_pa", "intergranular_stress_wetting_pa", "s_speed_drying_m_s",
                  "s_speed_wetting_m_s")

    def wetting_stiffer(self) -> np.ndarray:
        """Boolean per depth: V_S on the wetting branch exceeds the drying branch."""
        return self.s_speed["wetting"] > self.s_speed["drying"]


def _shear(p_star, spec, law):
    if law is None:
        return lattice_shear_modulus(p_star, spec.diameter, spec.k_n0)
    lo, hi = law.pressure_range
    if np.any(p_star < lo) or np.any(p_star > hi):
        raise ValueError(f"intergranular stress range [{np.min(p_star):.4g}, {np.max(p_star):.4g}] Pa leaves the "
                         f"law's calibrated range [{lo:.4g}, {hi:.4g}] Pa")
    return np.asarray(law(p_star).shear, float)


def unsaturated_profile(spec: UnsaturatedSpec | None = None, law=None) -> UnsaturatedProfileResult:
    """V_S(z) of a column above a water table on both retention branches (S4 eqs. 38-40, 11).

    .. math:: \\sigma_v(z) = q + \\int_0^z \\rho(\\zeta) g\\, d\\zeta, \\quad
              \\rho = \\phi\\rho_g + (1 - \\phi) S_r \\rho_w, \\quad p = \\sigma_v (1 + 2K_0)/3

    Above the table s = rho_w g (z_w - z) and sigma'_v = sigma_v is the net stress; below it S_r = 1,
    s = 0 and sigma'_v = sigma_v - rho_w g (z - z_w) (Terzaghi), so p* = p' there (eq. 39 at S_r = 1).

    Parameters
    ----------
    spec : UnsaturatedSpec, optional
        Column and soil; default the illustrative sand of :class:`UnsaturatedSpec`.
    law : callable, optional
        ``law(pressure) -> emt.Moduli`` with ``pressure_range`` [Pa] (e.g. ``emt.ElasticLaw``); default S4
        eq. 40. A p* outside the law's range raises ValueError (never extrapolated).

    Returns
    -------
    UnsaturatedProfileResult
    """
    t0 = time.perf_counter()
    spec = spec or UnsaturatedSpec()
    z = np.linspace(0.0, spec.height, int(spec.points))
    above = z < spec.water_table_depth
    suction = np.where(above, WATER_DENSITY * GRAVITY * (spec.water_table_depth - z), 0.0)
    u_w = WATER_DENSITY * GRAVITY * (z - spec.water_table_depth)      # hydrostatic; -s above the table
    out = {k: {} for k in ("saturation", "net_stress", "p_star", "bishop", "shear", "density", "vs")}
    for name in ("drying", "wetting"):
        br = spec.retention.branch(name)
        sr = np.where(above, br.saturation(suction), 1.0)
        rho = spec.solid_fraction * spec.grain.density + (1.0 - spec.solid_fraction) * sr * WATER_DENSITY
        unit = rho * GRAVITY
        sigma_v = spec.surcharge + np.concatenate([[0.0], np.cumsum(0.5 * (unit[1:] + unit[:-1]) * np.diff(z))])
        # K_0 acts on the vertical net stress above the table (u_a = 0) and on Terzaghi's effective
        # vertical stress sigma_v - u_w below it (eq. 39 with S_r = 1, s = 0)
        sigma_v_eff = np.where(above, sigma_v, sigma_v - np.maximum(u_w, 0.0))
        p_net = sigma_v_eff * (1.0 + 2.0 * spec.earth_pressure_coefficient) / 3.0
        p_star = intergranular_stress(p_net, suction, sr, br.residual_saturation, spec.meniscus_stress)
        p_star = np.where(above, p_star, p_net)
        # at the surface p = 0: S4 eq. 40 needs p* > 0; p*_m or s keep it positive above the table
        g = _shear(p_star, spec, law)
        out["saturation"][name] = sr
        out["net_stress"][name] = p_net
        out["p_star"][name] = p_star
        out["bishop"][name] = bishop_stress(p_net, suction, sr)
        out["shear"][name] = g
        out["density"][name] = rho
        out["vs"][name] = emt.wave_speeds(emt.Moduli(np.zeros_like(g), g), rho).s     # S4 eq. 11
    return UnsaturatedProfileResult(
        depth=z, suction=suction, pore_water_pressure=u_w, saturation=out["saturation"], net_stress=out["net_stress"],
        intergranular_stress=out["p_star"], bishop_stress=out["bishop"], shear_modulus=out["shear"],
        density=out["density"], s_speed=out["vs"], model="S4 eq. 40" if law is None else repr(law),
        converged=True, wall_time=time.perf_counter() - t0)


@dataclass(frozen=True)
class HysteresisResult:
    """G along a drying-wetting loop at fixed net stress (the S4 Fig. 10 set-up).

    Attributes
    ----------
    suction : ndarray
        s [Pa].
    saturation, intergranular_stress, bishop_stress, shear_modulus : dict
        Branch -> S_r [-], p* [Pa], p'' [Pa], G(p*) [Pa].
    shear_modulus_bishop : dict
        Branch -> G evaluated at Bishop's p'' [Pa] (the stress variable S4 says fails).
    wall_time : float
        [s].
    """

    suction: np.ndarray
    saturation: dict
    intergranular_stress: dict
    bishop_stress: dict
    shear_modulus: dict
    shear_modulus_bishop: dict
    wall_time: float


def hysteresis_loop(spec: UnsaturatedSpec | None = None, net_stress: float = 20e3, max_suction: float = 20e3,
                    points: int = 41, law=None) -> HysteresisResult:
    """G(s) on the drying and wetting branches at a fixed mean net stress (S4 eqs. 38-40).

    Parameters
    ----------
    spec : UnsaturatedSpec, optional
        Soil (retention curve, p*_m, grain, d, k_n0).
    net_stress : float
        Mean net stress p [Pa], >= 0.
    max_suction : float
        Largest suction [Pa], > 0.
    points : int
        Suction samples [-].
    law : callable, optional
        Calibrated law instead of S4 eq. 40.
    """
    t0 = time.perf_counter()
    spec = spec or UnsaturatedSpec()
    if not (np.isfinite(net_stress) and net_stress >= 0):
        raise ValueError(f"net_stress = {net_stress!r} is outside the allowed range [0, inf) [Pa]")
    s = np.linspace(0.0, _positive("max_suction", max_suction), int(points))
    res = {k: {} for k in ("sr", "ps", "pb", "g", "gb")}
    for name in ("drying", "wetting"):
        br = spec.retention.branch(name)
        sr = br.saturation(s)
        ps = intergranular_stress(net_stress, s, sr, br.residual_saturation, spec.meniscus_stress)
        pb = bishop_stress(net_stress, s, sr)
        res["sr"][name], res["ps"][name], res["pb"][name] = sr, ps, pb
        res["g"][name] = _shear(ps, spec, law)
        res["gb"][name] = _shear(np.maximum(pb, np.finfo(float).tiny), spec, law)
    return HysteresisResult(s, res["sr"], res["ps"], res["pb"], res["g"], res["gb"], time.perf_counter() - t0)
