"""Hydrate-bearing sediments by habit: a frictional quartz frame, hydrate in it, and its dissociation.

The frame (seed 000: "the skeleton can be either unconsolidated or cemented"): ``n`` quartz grains compressed
to the effective pressure p' with friction (``pack.compress(protocol="frictional")``): friction keeps it loose
(phi ~ 0.58 at mu = 0.3), as the skeleton of a real sand. Hydrate takes a share S_h of its pore volume, in one
of the habits of Waite et al. (2009), Rev. Geophys. 47, RG4003, Sec. 3.1:

* ``pore-filling``: hydrate floats in the pore fluid. The frame is unchanged (its drained K, G are the frame's);
  the pore fill is the Reuss average of hydrate and water (Helgerud et al. 1999), which enters Gassmann's
  saturated bulk modulus.
* ``load-bearing``: hydrate grains fill the pores of the frame that was prepared first (the frame is kept:
  the total solid fraction rises with S_h). Pores are filled largest first (hydrate forms in large pores
  first: Clennell, Hovland, Booth, Henry & Winters 1999, J. Geophys. Res. 104, 22985, capillary inhibition in
  small pores): each hydrate sphere is the largest empty sphere left in the pore space (touching its
  neighbours), down to ``min_hydrate_radius``; the spheres then grow by ``growth_strain`` (they press on the
  grains) and the pack is re-relaxed at p' with friction.
* ``cementing`` / ``coating``: the hydrate volume becomes cement bonds at the frame's contacts (Dvorkin & Nur's
  schemes, :func:`pack.form_bonds`, :mod:`pack.interactions.bonds`), formed stress-free; bonds break at the
  hydrate's strength (Jung & Santamarina 2011, Geochem. Geophys. Geosyst. 12, Q08003: nominal pull-out
  strength 0.15 +- 0.03 MPa for hydrate on mineral surfaces; the same value is used in shear, an assumption).

:func:`apply_habit` puts a habit in a relaxed frame; the habit study below and the scene effect ``hydrate``
(:func:`validation.pipeline.run_pack_case`, in each of a scene's frictional packs) share it.

Dissociation: the hydrate goes (grains removed, bonds dissolved, the pore fill becomes water), the pore
pressure rises by Delta u (p' -> p' - Delta u), optionally the sediment grains take a thermal strain
(dissociation is endothermic; seed 000), and the frame is re-relaxed with friction at the new effective
stress. After dissociation the pore fluid is water (released gas is not modelled).

Moduli: drained K, G by linear response (``pack.moduli``: prestressed tangent, bond springs included);
saturated K by Gassmann (``emt.gassmann_bulk_modulus``) with the frame's mineral (quartz, or the Hill average
of quartz and hydrate when hydrate is part of the frame) and its pore fluid; V_P, V_S from the bulk density
rho = phi_f rho_q + (1 - phi_f) [S_h rho_h + (1 - S_h) rho_w] (S4 eq. 11). Each habit is set next to its
effective-medium model, ``emt.hydrate_moduli`` at the frame's own p', phi and Z (cementing: the bonds' own Z).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

import emt
from emt import Grain

__all__ = ["HABITS", "HabitSpec", "FrameResult", "HabitResult", "HabitRow", "HabitStudyResult", "prepare_frame",
           "fill_pores", "cement", "apply_habit", "dissociate", "remove_hydrate", "habit_study", "habit_studies",
           "format_rows", "hydrate_saturation", "habit_emt_moduli", "HABIT_EMT_MODELS", "habit_tables",
           "HabitTablesResult", "WATER_BULK_MODULUS", "WATER_DENSITY", "HYDRATE_STRENGTH", "MALLIK_P_SPEED",
           "SEDIMENT", "HYDRATE"]

#: Hydrate habits of the study (module docstring).
HABITS = ("pore-filling", "load-bearing", "cementing", "coating")
#: Material index of sediment grains and of hydrate grains.
SEDIMENT, HYDRATE = 0, 1
#: Bulk modulus of the pore water [Pa] (Helgerud et al. 1999, Table 1, as ``emt.hydrate_moduli``'s default use).
WATER_BULK_MODULUS = 2.5e9
#: Water density at about 20 C [kg/m^3] (CRC Handbook, 0.9982 g/cm^3).
WATER_DENSITY = 998.2
#: Tensile (and shear) strength of a hydrate bond [Pa]: Jung & Santamarina (2011), nominal pull-out strength.
HYDRATE_STRENGTH = 0.15e6
#: Field trend to compare with: (S_h [-], V_P [m/s]) of the Mallik 2L-38 well log, approximate values as shown by
#: Waite et al. (2009), Rev. Geophys. 47, RG4003 (an effective stress about ten times the study's 1 MPa).
MALLIK_P_SPEED = ((0.0, 2200.0), (0.3, 2700.0), (0.6, 3300.0))


@dataclass(frozen=True)
class HabitSpec:
    """Inputs of a habit study (SI units).

    Attributes
    ----------
    n : int
        Quartz grains of the frame [-], >= 10.
    effective_pressure : float
        p' before dissociation [Pa], > 0.
    pore_pressure_rise : float
        Delta u on dissociation [Pa], in [0, p').
    diameters : (float, float)
        Frame diameter range (uniform) [m].
    friction : float
        Coulomb coefficient of every contact [-], >= 0.
    seed : int
        Seed of the frame's random start.
    force_tol : float or None
        Relaxation tolerance [-]; None: the frictional protocol's default.
    max_iterations : int or None
        Iteration cap of each relaxation [-], >= 1; None: the engine's budget (``pack.compress``).
    fluid_bulk, fluid_density : float
        Pore water K [Pa] and density [kg/m^3].
    tensile_strength, shear_strength : float
        Cement bond strengths [Pa], > 0.
    min_hydrate_radius : float
        Smallest load-bearing hydrate sphere over the mean frame radius [-], in (0, 1].
    growth_strain : float
        Radius growth of the inserted hydrate spheres before re-relaxation [-], >= 0 (of the order of the
        frame's contact strain delta / d ~ 1e-3 at 1 MPa).
    thermal_strain : float
        Linear strain of the sediment grains on dissociation [-] (negative: contraction on cooling), in (-0.01, 0.01).
    grid_spacing : float
        Spacing of the pore-space grid that seeds the largest empty spheres, over the mean radius [-], in (0, 1].
    sediment, hydrate : emt.Grain
        Materials (quartz and methane hydrate, Helgerud et al. 1999).
    """

    n: int = 300
    effective_pressure: float = 1e6
    pore_pressure_rise: float = 5e5
    diameters: tuple = (0.9e-3, 1.1e-3)
    friction: float = 0.3
    seed: int = 1
    force_tol: float | None = None
    max_iterations: int | None = None
    fluid_bulk: float = WATER_BULK_MODULUS
    fluid_density: float = WATER_DENSITY
    tensile_strength: float = HYDRATE_STRENGTH
    shear_strength: float = HYDRATE_STRENGTH
    min_hydrate_radius: float = 0.3
    growth_strain: float = 1e-3
    thermal_strain: float = 0.0
    grid_spacing: float = 0.25
    sediment: Grain = emt.QUARTZ
    hydrate: Grain = emt.HYDRATE

    def __post_init__(self):
        def check(name, ok, allowed):
            if not ok:
                raise ValueError(f"{name} = {getattr(self, name)!r} is outside the allowed range {allowed}")

        check("n", int(self.n) >= 10, "[10, inf)")
        check("effective_pressure", np.isfinite(self.effective_pressure) and self.effective_pressure > 0, "(0, inf) [Pa]")
        check("pore_pressure_rise", 0.0 <= self.pore_pressure_rise < self.effective_pressure,
              "[0, effective_pressure) [Pa]")
        check("friction", np.isfinite(self.friction) and self.friction >= 0, "[0, inf)")
        check("max_iterations", self.max_iterations is None or int(self.max_iterations) >= 1, "[1, inf) or None")
        check("min_hydrate_radius", 0 < self.min_hydrate_radius <= 1, "(0, 1]")
        check("growth_strain", 0 <= self.growth_strain < 0.1, "[0, 0.1)")
        check("thermal_strain", -0.01 < self.thermal_strain < 0.01, "(-0.01, 0.01)")
        check("grid_spacing", 0 < self.grid_spacing <= 1, "(0, 1]")
        check("tensile_strength", self.tensile_strength > 0, "(0, inf] [Pa]")
        check("shear_strength", self.shear_strength > 0, "(0, inf] [Pa]")

    @property
    def effective_pressure_after(self) -> float:
        """p' - Delta u [Pa]."""
        return float(self.effective_pressure - self.pore_pressure_rise)


def hydrate_saturation(state, cement_fraction: float = 0.0) -> float:
    """S_h = (V_h + f_c V) / (V - V_q) [-]: hydrate grains and cement over the frame's pore volume."""
    vol = 4.0 / 3.0 * np.pi * np.asarray(state.radii) ** 3
    v_q = float(np.sum(vol[np.asarray(state.material) == SEDIMENT]))
    v_h = float(np.sum(vol[np.asarray(state.material) == HYDRATE]))
    return (v_h + cement_fraction * state.volume) / (state.volume - v_q)


@dataclass(frozen=True)
class FrameResult:
    """The relaxed frictional frame of a habit study (and its state) [Pa, -, s]."""

    state: object = dataclasses.field(repr=False, compare=False)
    pressure: float = float("nan")
    converged: bool = False
    iterations: int = 0
    wall_time: float = 0.0


def _relax(state, pressure: float, spec: HabitSpec):
    import pack

    return pack.compress(state, grains=state.grains, pressure=float(pressure), protocol="frictional",
                         friction=spec.friction, force_tol=spec.force_tol, max_iterations=spec.max_iterations)


def prepare_frame(spec: HabitSpec) -> FrameResult:
    """A loose random quartz pack compressed with friction to p' (module docstring)."""
    import pack

    t0 = time.perf_counter()
    start = pack.random_pack(n=int(spec.n), diameters=tuple(spec.diameters), distribution="uniform", seed=spec.seed,
                             grains=spec.sediment)
    r = _relax(start, spec.effective_pressure, spec)
    return FrameResult(r.state, float(r.pressure), bool(r.converged), int(r.iterations), time.perf_counter() - t0)


# ---- load-bearing: the largest empty spheres of the pore space ---------------------------------------------------
def _images(cell):
    return np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], float) @ cell


def fill_pores(state, saturation: float, spec: HabitSpec):
    """The frame with hydrate spheres in its largest pores up to S_h = ``saturation`` [-] (module docstring).

    Sequential largest empty spheres: the pore-space point farthest from every surface (a grid of spacing
    ``grid_spacing`` R, refined by a Nelder-Mead search of the max-min distance) takes a sphere touching its
    nearest surfaces; stops at S_h or when no sphere of ``min_hydrate_radius`` R fits (ValueError: the target
    is then out of reach of the habit at this radius). Hydrate grains are appended (material 1), so frame
    indices, springs and rotations are kept; their radii grow by ``growth_strain``.
    """
    from scipy.optimize import minimize
    from scipy.spatial import cKDTree

    cell, x, r = np.asarray(state.cell), np.asarray(state.positions), np.asarray(state.radii)
    r_mean = float(np.mean(r))
    target = saturation * (state.volume - float(np.sum(4.0 / 3.0 * np.pi * r ** 3)))
    shifts = _images(cell)
    frame_x = (x[None] + shifts[:, None]).reshape(-1, 3)
    frame_r = np.tile(r, shifts.shape[0])
    frame_tree = cKDTree(frame_x)
    m = int(np.ceil(float(np.max(np.linalg.norm(cell, axis=1))) / (spec.grid_spacing * r_mean)))
    grid = (np.stack(np.meshgrid(*(np.arange(m) + 0.5,) * 3, indexing="ij"), -1).reshape(-1, 3) / m) @ cell
    d, idx = frame_tree.query(grid, k=12)
    clear = np.min(d - frame_r[idx], axis=1)
    grid_tree = cKDTree(grid)
    hx, hr = np.zeros((0, 3)), np.zeros(0)
    centres, radii = [], []
    volume, r_min, reach = 0.0, spec.min_hydrate_radius * r_mean, 3.0 * float(np.max(r))
    while volume < target:
        k = int(np.argmax(clear))
        if clear[k] < 0.5 * r_min:
            raise ValueError(f"saturation = {saturation!r} is out of reach of load-bearing spheres of at least "
                             f"min_hydrate_radius = {spec.min_hydrate_radius!r} R in this frame (reached S_h = "
                             f"{volume / target * saturation:.3f}); allowed: a smaller S_h or min_hydrate_radius")
        p0 = grid[k]
        near = frame_tree.query_ball_point(p0, reach)
        cx, cr = frame_x[near], frame_r[near]
        sel = np.linalg.norm(hx - p0, axis=1) < reach
        cx, cr = np.vstack([cx, hx[sel]]), np.concatenate([cr, hr[sel]])
        h = spec.grid_spacing * r_mean
        res = minimize(lambda p: -np.min(np.linalg.norm(cx - p, axis=1) - cr), p0, method="Nelder-Mead",
                       options=dict(xatol=1e-6 * r_mean, fatol=1e-8 * r_mean, maxiter=800,
                                    initial_simplex=p0 + np.vstack([np.zeros(3), 0.3 * h * np.eye(3)])))
        rad = -float(res.fun)
        if rad < r_min:
            clear[k] = -np.inf  # this pore holds no sphere of the smallest size
            continue
        centres.append(res.x)
        radii.append(rad)
        volume += 4.0 / 3.0 * np.pi * rad ** 3
        ims = res.x[None] + shifts
        hx, hr = np.vstack([hx, ims]), np.concatenate([hr, np.full(shifts.shape[0], rad)])
        for im in ims:
            pts = grid_tree.query_ball_point(im, rad + float(clear[k]))
            if pts:
                pts = np.asarray(pts)
                np.minimum.at(clear, pts, np.linalg.norm(grid[pts] - im, axis=1) - rad)
    n_h = len(radii)
    if n_h == 0:
        return state
    rot = np.zeros((state.n, 3)) if state.rotations is None else np.asarray(state.rotations)
    return dataclasses.replace(
        state, positions=np.vstack([x, np.array(centres)]),
        radii=np.concatenate([r, np.array(radii) * (1.0 + spec.growth_strain)]),
        material=np.concatenate([np.asarray(state.material), np.full(n_h, HYDRATE, np.int64)]),
        grains=(state.grains[SEDIMENT], spec.hydrate), rotations=np.vstack([rot, np.zeros((n_h, 3))]))


def remove_hydrate(state):
    """The sediment grains of a state (hydrate grains, material 1, removed; bonds dissolved). Hydrate grains are
    appended after the frame (:func:`fill_pores`), so the frame's springs are kept; a state without hydrate
    grains or bonds is returned unchanged."""
    import pack
    from pack.state import TangentialSprings

    state = pack.remove_bonds(state)
    keep = np.asarray(state.material) != HYDRATE
    if keep.all():
        return state
    n = int(keep.sum())
    sp = state.springs
    if sp is not None:
        ok = (np.asarray(sp.i) < n) & (np.asarray(sp.j) < n)
        sp = TangentialSprings(np.asarray(sp.i)[ok], np.asarray(sp.j)[ok], np.asarray(sp.displacement)[ok])
    return dataclasses.replace(state, positions=state.positions[keep], radii=state.radii[keep],
                               material=np.zeros(n, np.int64), grains=(state.grains[SEDIMENT],),
                               rotations=None if state.rotations is None else state.rotations[keep], springs=sp)


def cement(state, saturation: float, scheme: str, spec: HabitSpec):
    """The frame cemented by hydrate of S_h = ``saturation`` [-] (cement fraction (1 - phi) S_h; module
    docstring)."""
    import pack

    bond = pack.BondSpec(spec.hydrate, spec.tensile_strength, spec.shear_strength)
    return pack.form_bonds(state, bond, (1.0 - state.solid_fraction) * saturation, scheme=scheme,
                           friction=spec.friction)


@dataclass(frozen=True)
class HabitResult:
    """A relaxed frictional frame with hydrate of one habit (:func:`apply_habit`).

    Attributes
    ----------
    state : pack.PackState
        The hydrate-bearing pack (pore-filling hydrate or S_h = 0: the frame itself, not re-relaxed).
    habit : str
        :data:`HABITS`.
    saturation : float
        Requested S_h [-].
    saturation_measured : float
        S_h of ``state`` [-] (:func:`hydrate_saturation` with the cement; pore-filling: the requested S_h, which
        is in the pore fluid, not in the pack).
    cement_fraction : float
        Cement volume over the cell volume [-] (cementing, coating; else 0).
    hydrate_grains, bonds : int
        Load-bearing hydrate spheres; intact cement bonds after the re-relaxation.
    relaxation : pack.CompressResult or None
        The re-relaxation at p' with friction; None when nothing was relaxed.
    """

    state: object = dataclasses.field(repr=False, compare=False)
    habit: str = "pore-filling"
    saturation: float = 0.0
    saturation_measured: float = 0.0
    cement_fraction: float = 0.0
    hydrate_grains: int = 0
    bonds: int = 0
    relaxation: object = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def converged(self) -> bool:
        """The re-relaxation converged (True when nothing was relaxed)."""
        return self.relaxation is None or bool(self.relaxation.converged)

    @property
    def bond_coordination(self) -> float:
        """2 x intact bonds / grains of ``state`` [-] (0 without cement): the Z of the contact-cement model."""
        return 2.0 * self.bonds / self.state.n if self.bonds else 0.0


def apply_habit(frame_state, habit: str, saturation: float, spec: HabitSpec) -> HabitResult:
    """Hydrate of ``habit`` at S_h = ``saturation`` [-] in a relaxed frictional frame, re-relaxed at p' (module
    docstring).

    * pore-filling, or S_h = 0: the frame is returned as it is (the hydrate is in the pore fluid; its drained
      K, G are the frame's);
    * load-bearing: :func:`fill_pores`, then relaxed at ``spec.effective_pressure`` with ``spec.friction``;
    * cementing / coating: :func:`cement` with cement fraction f_c = (1 - phi) S_h (contact / coating scheme),
      then relaxed likewise.

    Parameters
    ----------
    frame_state : pack.PackState
        A frame relaxed with friction at ``spec.effective_pressure`` (sediment grains, material 0).
    habit : {"pore-filling", "load-bearing", "cementing", "coating"}
        :data:`HABITS`.
    saturation : float
        S_h, hydrate volume over the frame's pore volume [-], in [0, 1) (load-bearing: up to what the pores
        hold, :func:`fill_pores`; cementing and coating: up to the contact-cement fits, :func:`cement`).
    spec : HabitSpec
        p' [Pa], friction [-], relaxation knobs, hydrate material and bond strengths [Pa].

    Returns
    -------
    HabitResult

    Examples
    --------
    >>> apply_habit(None, "veins", 0.1, HabitSpec())
    Traceback (most recent call last):
    ...
    ValueError: habit = 'veins' is outside the allowed set ('pore-filling', 'load-bearing', 'cementing', 'coating')
    >>> apply_habit(None, "cementing", 1.2, HabitSpec())
    Traceback (most recent call last):
    ...
    ValueError: saturation = 1.2 is outside the allowed range [0, 1) [-]
    """
    if habit not in HABITS:
        raise ValueError(f"habit = {habit!r} is outside the allowed set {HABITS}")
    sh = float(saturation)
    if not 0.0 <= sh < 1.0:
        raise ValueError(f"saturation = {saturation!r} is outside the allowed range [0, 1) [-]")
    if sh == 0 or habit == "pore-filling":
        return HabitResult(frame_state, habit, sh, sh)
    if habit == "load-bearing":
        r = _relax(fill_pores(frame_state, sh, spec), spec.effective_pressure, spec)
        n_h = int(np.count_nonzero(np.asarray(r.state.material) == HYDRATE))
        return HabitResult(r.state, habit, sh, hydrate_saturation(r.state), 0.0, n_h, 0, r)
    fc = (1.0 - frame_state.solid_fraction) * sh
    r = _relax(cement(frame_state, sh, "contact" if habit == "cementing" else "coating", spec),
               spec.effective_pressure, spec)
    return HabitResult(r.state, habit, sh, hydrate_saturation(r.state, fc), fc, 0, int(r.state.bonds.intact_count), r)


def dissociate(state, spec: HabitSpec):
    """Hydrate gone, thermal strain of the grains applied, relaxed at p' - Delta u (module docstring)."""
    frame = remove_hydrate(state)
    if spec.thermal_strain:
        frame = dataclasses.replace(frame, radii=frame.radii * (1.0 + spec.thermal_strain))
    return _relax(frame, spec.effective_pressure_after, spec)


# ---- measurement ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Measured:
    solid_fraction: float
    frame_solid_fraction: float
    coordination: float
    bulk: float
    shear: float
    converged: bool


def _measure(state) -> _Measured:
    import pack

    net = pack.contact_network(state)
    m = pack.moduli(state)
    vol = 4.0 / 3.0 * np.pi * np.asarray(state.radii) ** 3
    phi_f = float(np.sum(vol[np.asarray(state.material) == SEDIMENT]) / state.volume)
    return _Measured(float(np.sum(vol) / state.volume), phi_f, float(net.coordination), float(m.bulk),
                     float(m.shear), bool(m.converged))


def _saturated(dry_bulk: float, shear: float, habit: str, phi_f: float, sh: float, spec: HabitSpec):
    """(K_sat [Pa], V_P, V_S [m/s]) by Gassmann with the habit's mineral and pore fill (module docstring)."""
    water = emt.Moduli(spec.fluid_bulk, 0.0)
    hyd = (1.0 - phi_f) * sh
    if habit == "pore-filling" or sh == 0:
        mineral = spec.sediment.bulk_modulus
        fluid = float(emt.mixture_moduli([sh, 1.0 - sh], [spec.hydrate.moduli, water]).reuss.bulk)
        solid = phi_f
    else:
        x = hyd / (phi_f + hyd)
        mineral = float(emt.mixture_moduli([1.0 - x, x], [spec.sediment.moduli, spec.hydrate.moduli]).hill.bulk)
        fluid, solid = spec.fluid_bulk, phi_f + hyd
    k_sat = float(emt.gassmann_bulk_modulus(dry_bulk, mineral, fluid, solid))
    rho = phi_f * spec.sediment.density + (1.0 - phi_f) * (sh * spec.hydrate.density + (1.0 - sh) * spec.fluid_density)
    v = emt.wave_speeds(emt.Moduli(k_sat, shear), rho)
    return k_sat, float(v.p), float(v.s)


@dataclass(frozen=True)
class HabitRow:
    """One S_h of a habit study, before and after dissociation (module docstring for the models).

    Attributes
    ----------
    saturation, saturation_measured : float
        Target and measured S_h [-] (hydrate grains or cement over the frame's pore volume).
    solid_fraction, frame_solid_fraction : float
        Solids (quartz + hydrate grains; cementing: + cement) and quartz only over the cell volume [-].
    coordination : float
        Mechanical Z of the contacts (rattlers removed by the state's rule) [-].
    bond_coordination : float
        2 x intact bonds / grains [-] (0 without cement).
    hydrate_grains, bonds : int
        Load-bearing hydrate spheres; intact cement bonds.
    bulk, shear : float
        Drained K, G of the pack (linear response) [Pa].
    bulk_saturated, p_speed, s_speed : float
        Gassmann K [Pa], V_P, V_S [m/s].
    emt_bulk, emt_shear, emt_bulk_saturated : float
        ``emt.hydrate_moduli`` of the habit at the frame's own p', phi and Z (cementing: the bonds' Z) [Pa].
    solid_fraction_dissociated, coordination_dissociated : float
        The frame after dissociation [-].
    bulk_dissociated, shear_dissociated, bulk_saturated_dissociated : float
        Its drained K, G and water-saturated K [Pa].
    p_speed_dissociated, s_speed_dissociated : float
        [m/s].
    converged : bool
        Every relaxation and linear response of the row converged.
    wall_time : float
        [s].
    message : str
        Why the row was not computed (a model refused the S_h: NaN values, ``converged`` False), else "".
    """

    saturation: float
    saturation_measured: float
    solid_fraction: float
    frame_solid_fraction: float
    coordination: float
    bond_coordination: float
    hydrate_grains: int
    bonds: int
    bulk: float
    shear: float
    bulk_saturated: float
    p_speed: float
    s_speed: float
    emt_bulk: float
    emt_shear: float
    emt_bulk_saturated: float
    solid_fraction_dissociated: float
    coordination_dissociated: float
    bulk_dissociated: float
    shear_dissociated: float
    bulk_saturated_dissociated: float
    p_speed_dissociated: float
    s_speed_dissociated: float
    converged: bool
    wall_time: float
    message: str = ""

    @classmethod
    def refused(cls, saturation: float, message: str) -> "HabitRow":
        """A row a model refused: NaN values and the reason."""
        nan = float("nan")
        values = {f.name: (0 if f.type in ("int", int) else nan) for f in dataclasses.fields(cls)}
        values.update(saturation=float(saturation), converged=False, wall_time=0.0, message=message)
        return cls(**values)


@dataclass(frozen=True)
class HabitStudyResult:
    """A habit study: one :class:`HabitRow` per S_h, the settings, and whether everything converged.

    Attributes
    ----------
    habit : str
    rows : tuple of HabitRow
    n : int
        Frame grains [-].
    effective_pressure, pore_pressure_rise : float
        p' and Delta u [Pa].
    friction, thermal_strain : float
        [-].
    seed : int
    converged : bool
        Every computed row converged (refused rows carry their reason instead).
    wall_time : float
        The habit's own work [s] (the shared frame and dissociated frame: ``frame_wall_time``).
    frame_wall_time : float
        [s].
    """

    habit: str
    rows: tuple[HabitRow, ...]
    n: int
    effective_pressure: float
    pore_pressure_rise: float
    friction: float
    thermal_strain: float
    seed: int
    converged: bool
    wall_time: float
    frame_wall_time: float = 0.0

    def column(self, name: str) -> np.ndarray:
        """One field of every row, as an array."""
        return np.array([getattr(r, name) for r in self.rows])


#: The effective-medium model of each habit in :func:`habit_emt_moduli` (``emt.hydrate_moduli``'s docstring).
HABIT_EMT_MODELS = {
    "pore-filling": "Helgerud et al. (1999) model 1: Hertz–Mindlin frame, hydrate in the pore fluid",
    "load-bearing": "Helgerud et al. (1999) model 2: Hertz–Mindlin frame, hydrate in the frame",
    "cementing": "contact cement at the contacts (Dvorkin & Nur 1996, scheme 1), at the bonds' Z",
    "coating": "contact cement coating the grains (Dvorkin & Nur 1996, scheme 2), at the bonds' Z",
}


def habit_emt_moduli(habit: str, saturation: float, pressure: float, frame_solid_fraction: float,
                     frame_coordination: float, bond_coordination: float, spec: HabitSpec):
    """``emt.hydrate_moduli`` of a habit at a frame's own state: the model each hydrate-bearing pack is set
    against (:data:`HABIT_EMT_MODELS`; the habit study and the scene effect ``hydrate`` share it).

    The Hertz–Mindlin end member is the hydrate-free frame itself (critical solid fraction s_c = the frame's
    solid fraction, its Z); the cement habits take the bonds' Z. At S_h = 0 every habit is the pore-filling
    model, whose dry frame is Hertz–Mindlin at (p', s, Z) (no cement, no hydrate in the frame).

    Parameters
    ----------
    habit : {"pore-filling", "load-bearing", "cementing", "coating"}
        :data:`HABITS`.
    saturation : float
        Hydrate saturation S_h [-] (the cement habits: in (0, 1), or 0).
    pressure : float
        Effective mean stress p' [Pa] (Hertz–Mindlin habits; the cement habits do not depend on it).
    frame_solid_fraction : float
        Sediment-grain volume over the cell volume of the hydrate-free frame [-].
    frame_coordination : float
        Mechanical Z of the hydrate-free frame [-].
    bond_coordination : float
        2 x intact bonds / grains [-] (cementing, coating; :attr:`HabitResult.bond_coordination`).
    spec : HabitSpec
        The materials (``sediment``, ``hydrate`` [Pa, -]) and the pore water's ``fluid_bulk`` [Pa].

    Returns
    -------
    emt.HydrateModuliResult
        ``dry``: drained K, G [Pa] (set against the pack's); ``saturated``: Gassmann with the habit's pore fill.

    Examples
    --------
    >>> s, z = 0.6, 5.5
    >>> r = habit_emt_moduli("cementing", 0.1, 1e6, s, z, 5.0, HabitSpec())
    >>> print(f"{r.dry.shear:.4e}")  # contact cement: GPa
    6.2719e+09
    >>> hm = emt.hertz_mindlin_moduli(emt.QUARTZ, 1e6, s, z)
    >>> r0 = habit_emt_moduli("cementing", 0.0, 1e6, s, z, 0.0, HabitSpec())
    >>> bool(np.isclose(r0.dry.shear, hm.shear, rtol=1e-12))  # S_h = 0: the frame's Hertz–Mindlin
    True
    """
    h = "pore-filling" if saturation == 0 else habit
    z = bond_coordination if h in ("cementing", "coating") else frame_coordination
    return emt.hydrate_moduli(spec.sediment, spec.hydrate, pressure, frame_solid_fraction, saturation, coordination=z,
                              critical_solid_fraction=frame_solid_fraction, fluid_bulk=spec.fluid_bulk, habit=h)


class _Shared:
    """The frame and the dissociated frame of a study (shared by habits: computed once)."""

    def __init__(self, spec: HabitSpec, frame: FrameResult | None):
        t0 = time.perf_counter()
        self.frame = frame or prepare_frame(spec)
        self.measured = _measure(self.frame.state)
        after = dissociate(self.frame.state, spec)
        self.after_converged = bool(after.converged)
        self.after = _measure(after.state)
        self.wall_time = time.perf_counter() - t0 + (0.0 if frame else 0.0)


@dataclass(frozen=True)
class _Before:
    measured: _Measured
    state: object
    cement_fraction: float
    hydrate_grains: int
    bonds: int
    bond_coordination: float
    converged: bool
    saturation_measured: float


def _before(habit: str, sh: float, spec: HabitSpec, frame, frame_measured: _Measured) -> _Before:
    """The frame with hydrate of ``habit`` at S_h (:func:`apply_habit`), measured (the frame's own measurement
    when it is unchanged; cement volume counted in the solid fraction)."""
    h = apply_habit(frame, habit, sh, spec)
    if h.relaxation is None:
        meas = frame_measured
    else:
        meas = _measure(h.state)
        meas = dataclasses.replace(meas, solid_fraction=meas.solid_fraction + h.cement_fraction)
    return _Before(meas, h.state, h.cement_fraction, h.hydrate_grains, h.bonds, h.bond_coordination, h.converged,
                   h.saturation_measured)


def _row(habit: str, sh: float, spec: HabitSpec, shared: _Shared) -> HabitRow:
    t0 = time.perf_counter()
    b = _before(habit, sh, spec, shared.frame.state, shared.measured)
    meas, after, after_ok = b.measured, shared.after, shared.after_converged
    if habit == "load-bearing" and sh > 0:
        d = dissociate(b.state, spec)
        after, after_ok = _measure(d.state), bool(d.converged)
    s_meas = b.saturation_measured
    k_sat, vp, vs = _saturated(meas.bulk, meas.shear, habit, meas.frame_solid_fraction, sh, spec)
    k_sat_d, vp_d, vs_d = _saturated(after.bulk, after.shear, habit, after.frame_solid_fraction, 0.0, spec)
    e = habit_emt_moduli(habit, sh, spec.effective_pressure, shared.measured.frame_solid_fraction,
                         shared.measured.coordination, b.bond_coordination, spec)
    ek, eg, eks = float(e.dry.bulk), float(e.dry.shear), float(e.saturated.bulk)
    ok = b.converged and after_ok and meas.converged and after.converged and shared.frame.converged
    return HabitRow(saturation=float(sh), saturation_measured=float(s_meas), solid_fraction=meas.solid_fraction,
                    frame_solid_fraction=meas.frame_solid_fraction, coordination=meas.coordination,
                    bond_coordination=b.bond_coordination, hydrate_grains=b.hydrate_grains, bonds=b.bonds,
                    bulk=meas.bulk, shear=meas.shear, bulk_saturated=k_sat, p_speed=vp, s_speed=vs, emt_bulk=ek,
                    emt_shear=eg, emt_bulk_saturated=eks, solid_fraction_dissociated=after.solid_fraction,
                    coordination_dissociated=after.coordination, bulk_dissociated=after.bulk,
                    shear_dissociated=after.shear, bulk_saturated_dissociated=k_sat_d, p_speed_dissociated=vp_d,
                    s_speed_dissociated=vs_d, converged=bool(ok), wall_time=time.perf_counter() - t0)


def _check_study(habit: str, saturations) -> tuple[float, ...]:
    if habit not in HABITS:
        raise ValueError(f"habit = {habit!r} is outside the allowed set {HABITS}")
    sats = tuple(float(s) for s in saturations)
    if not sats or any(not (0.0 <= s < 1.0) for s in sats):
        raise ValueError(f"saturations = {saturations!r}: allowed a non-empty sequence of S_h in [0, 1)")
    return sats


def habit_studies(habits=("pore-filling", "load-bearing", "cementing"), saturations=(0.0, 0.1, 0.3),
                  spec: HabitSpec | None = None, frame: FrameResult | None = None, progress=None,
                  record_refusals: bool = False) -> tuple[HabitStudyResult, ...]:
    """:func:`habit_study` for several habits on one frame (prepared and dissociated once).

    ``progress``: called with (habit, S_h) after each row. ``record_refusals``: an S_h a model refuses (the
    pores cannot hold load-bearing spheres of that S_h, a cement disc beyond the contact-cement fits) becomes a
    :meth:`HabitRow.refused` row with the reason, instead of raising.
    """
    spec = spec or HabitSpec()
    checked = [(h, _check_study(h, saturations)) for h in habits]
    shared = _Shared(spec, frame)
    out = []
    for habit, sats in checked:
        t0 = time.perf_counter()
        rows = []
        for sh in sats:
            try:
                rows.append(_row(habit, sh, spec, shared))
            except ValueError as exc:
                if not record_refusals:
                    raise
                rows.append(HabitRow.refused(sh, str(exc)))
            if progress is not None:
                progress(habit, sh)
        out.append(HabitStudyResult(habit=habit, rows=tuple(rows), n=int(spec.n),
                                    effective_pressure=float(spec.effective_pressure),
                                    pore_pressure_rise=float(spec.pore_pressure_rise), friction=float(spec.friction),
                                    thermal_strain=float(spec.thermal_strain), seed=int(spec.seed),
                                    converged=all(r.converged for r in rows if not r.message),
                                    wall_time=time.perf_counter() - t0,
                                    frame_wall_time=shared.wall_time))
    return tuple(out)


def habit_study(habit: str, saturations=(0.0, 0.1, 0.3), pressure: float = 1e6, n: int = 300, seed: int = 1,
                spec: HabitSpec | None = None, frame: FrameResult | None = None) -> HabitStudyResult:
    """Moduli of a frictional quartz frame with hydrate of one habit, before and after dissociation.

    Parameters
    ----------
    habit : {"pore-filling", "load-bearing", "cementing", "coating"}
        Hydrate habit (module docstring).
    saturations : sequence of float
        S_h [-], each in [0, 1) (load-bearing: up to what the frame's pores hold, :func:`fill_pores`).
    pressure : float
        Effective pressure p' before dissociation [Pa] (overrides ``spec.effective_pressure``).
    n : int
        Frame grains [-] (overrides ``spec.n``).
    seed : int
        Frame seed (overrides ``spec.seed``).
    spec : HabitSpec or None
        Everything else (default :class:`HabitSpec`).
    frame : FrameResult or None
        A frame prepared for these settings (:func:`prepare_frame`), to share it between studies.

    Returns
    -------
    HabitStudyResult
    """
    spec = dataclasses.replace(spec or HabitSpec(), effective_pressure=float(pressure), n=int(n), seed=int(seed))
    return habit_studies((habit,), saturations, spec, frame)[0]


def format_rows(result: HabitStudyResult) -> str:
    """A habit study as fixed-width text (moduli in MPa, speeds in m/s)."""
    lines = [f"habit {result.habit}: n = {result.n}, p' = {result.effective_pressure / 1e6:g} MPa, Delta u = "
             f"{result.pore_pressure_rise / 1e6:g} MPa, mu = {result.friction:g}",
             f"{'S_h':>5} {'meas':>5} {'phi':>6} {'phi_f':>6} {'Z':>5} {'bonds':>5} {'K':>8} {'G':>8} {'K_sat':>8} "
             f"{'V_P':>6} {'K_EMT':>8} {'G_EMT':>8} | {'phi_d':>6} {'Z_d':>5} {'K_d':>8} {'G_d':>8} {'V_P,d':>6} conv"]
    for r in result.rows:
        lines.append(f"{r.saturation:5.2f} {r.saturation_measured:5.3f} {r.solid_fraction:6.4f} "
                     f"{r.frame_solid_fraction:6.4f} {r.coordination:5.2f} {r.bonds:5d} {r.bulk / 1e6:8.1f} "
                     f"{r.shear / 1e6:8.1f} {r.bulk_saturated / 1e6:8.1f} {r.p_speed:6.0f} {r.emt_bulk / 1e6:8.1f} "
                     f"{r.emt_shear / 1e6:8.1f} | {r.solid_fraction_dissociated:6.4f} {r.coordination_dissociated:5.2f} "
                     f"{r.bulk_dissociated / 1e6:8.1f} {r.shear_dissociated / 1e6:8.1f} {r.p_speed_dissociated:6.0f} "
                     f"{r.converged}")
    return "\n".join(lines)


# ---- tables for emtcal grid -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class HabitTablesResult:
    """Habit tables (``validation.grid.HabitTable``, one per habit) measured on one frame loaded through the
    pressure nodes, whether every relaxation converged, and the wall time [s]."""

    tables: tuple
    converged: bool
    wall_time: float
    seed: int


def habit_tables(habits=("pore-filling", "load-bearing", "cementing"), saturations=(0.0, 0.1, 0.3),
                 pressures=(1e6, 2e6, 4e6), spec: HabitSpec | None = None) -> HabitTablesResult:
    """Drained K, G of each habit at every (p', S_h) node, for ``emtcal grid`` (``validation.grid.HabitTable``).

    The frame is compressed to the lowest pressure, then on to each next one (a loading path); at every
    pressure node each habit forms in the frame as in :func:`habit_study` (S_h must start at 0: the hydrate-free
    frame the grid's dissociation returns to).

    Parameters
    ----------
    habits : sequence of str
        Habits (:data:`HABITS`).
    saturations : sequence of float
        Strictly increasing S_h nodes [-], the first 0.
    pressures : sequence of float
        Strictly increasing effective-pressure nodes [Pa], at least 2.
    spec : HabitSpec or None
        Everything else (its ``effective_pressure`` is replaced by each node).
    """
    from validation.grid import HabitTable

    t0 = time.perf_counter()
    spec = spec or HabitSpec()
    sats = _check_study(habits[0] if habits else "", saturations)
    for habit in habits:
        _check_study(habit, sats)
    ps = tuple(float(p) for p in pressures)
    if len(ps) < 2 or any(b <= a for a, b in zip(ps, ps[1:])) or ps[0] <= 0:
        raise ValueError(f"pressures = {pressures!r}: allowed at least 2 strictly increasing values > 0 [Pa]")
    if sats[0] != 0.0:
        raise ValueError(f"saturations = {saturations!r}: the first node must be 0 (the hydrate-free frame)")
    frame = prepare_frame(dataclasses.replace(spec, effective_pressure=ps[0]))
    ok = frame.converged
    state = frame.state
    values = {h: ([], []) for h in habits}
    phi = []
    for p in ps:
        sp = dataclasses.replace(spec, effective_pressure=p, pore_pressure_rise=0.0)
        r = _relax(state, p, sp)
        state, ok = r.state, ok and bool(r.converged)
        fm = _measure(state)
        phi.append(fm.frame_solid_fraction)
        for habit in habits:
            rows = [_before(habit, sh, sp, state, fm) for sh in sats]
            ok = ok and all(b.converged and b.measured.converged for b in rows)
            values[habit][0].append(tuple(b.measured.bulk for b in rows))
            values[habit][1].append(tuple(b.measured.shear for b in rows))
    tables = tuple(HabitTable(habit, ps, sats, tuple(values[habit][0]), tuple(values[habit][1]), tuple(phi))
                   for habit in habits)
    return HabitTablesResult(tables, bool(ok), time.perf_counter() - t0, int(spec.seed))
