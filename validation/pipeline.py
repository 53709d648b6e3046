"""The pipeline ``run(scene) -> Results``: a scene's options are resolved once, the stages run on them,
and every check is computed on what they produced.

Stages (each one timed; a stage that fails is a reported item in ``Results.stages``, never a crash):

1. ``emt``      closed-form EMT moduli of the scene's grains over its pressures (random close packing).
2. ``packs``    one case per (protocol, pressure, seed): generate -> compress -> contact network ->
                moduli; a sweep (serial, local pool or Dask) with every finished case cached.
3. ``theory``   every EMT model at each pack state's own (p, phi, Z), beside the pack's moduli; with the
                effect ``hydrate`` the habit's model too, which the packs are set against
                (:func:`validation.hydrate.habit_emt_moduli`).
4. ``law``      ``emt.ElasticLaw.fit`` per protocol on the fit pressures; fit residuals and a held-out
                check on the pressures not used in the fit.
5. ``columns``  a ``fem.Column`` with that law: geostatic state, V_S(z), modes against a finer reference
                and a wave run; simulated arrivals and the travel-time integral.
5b. ``strain``  (effect ``strain_dependence``) :mod:`validation.strain`: cyclic shear of the packs, fitted
                G/G_max and D curves per pressure, the column's site response with them and with Darendeli's.
6. ``studies``  (optional) :mod:`validation.studies`: lattice waves, fixed network, accuracy against time,
                hard cases, hydrate, unsaturated column, grid blocks.
7. ``checks``   :func:`validation.checks.compute_checks`: every verdict with its value and tolerance.

The :class:`Results` travel as strict JSON (``Results.to_json`` / ``Results.from_json``); the report renders
a ``Results`` and computes nothing (:mod:`validation.report`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import inspect
import json
import platform
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from validation.cache import Cache, content_hash, strict_jsonable, to_jsonable
from validation.checks import compute_checks
from validation.results import RESULTS_SCHEMA, Check, StageRecord, decode, load_json
from validation.scenes import ModuliOptions, Options, PackOptions, Scene, parse_scene, resolve_effects
from validation.strain import StrainResult, progress_steps, run_strain
from validation.studies import STUDIES, StudiesResult, run_studies
from validation.sweep import Progress, sweep

__all__ = [
    "PackCase",
    "PackCaseResult",
    "StageRecord",
    "EmtResult",
    "TheoryRow",
    "TheoryResult",
    "LawResult",
    "ColumnResult",
    "SweepInfo",
    "Results",
    "run",
    "run_packs",
    "pack_cases",
    "run_pack_case",
    "code_version",
    "package_versions",
    "PIPELINE_STAGES",
]

PIPELINE_STAGES = ("emt", "packs", "theory", "law", "columns", "strain")
"""The stages of a scene's pipeline, in order (the studies and checks follow)."""
RANDOM_CLOSE_PACKING_FRACTION = 0.64
"""Solid fraction of random close packing of equal spheres [-] (Scott & Kilgour 1969): the state of the
EMT-only curves of stage 1."""
ISOSTATIC_COORDINATION = 6.0
"""Mechanical coordination of an isostatic frictionless sphere pack, Z = 2d [-] (Alexander 1998)."""
DIGBY_BOND_RATIO = 0.01
"""Initial bonded radius per grain radius a/R [-] used to illustrate Digby's model: comparable with the
Hertzian contact radius b/R ~ 0.01-0.03 of glass at 1e4-1e6 Pa, so the curve sits between Digby's smooth
(a = 0, Walton smooth) and fully bonded limits."""
EMT_CURVE_POINTS = 25
"""Pressures of the EMT curves (log-spaced over the scene's pressures)."""
SCALING_PRESSURE = 1e5
"""p of the identity K(8p) = 2 K(p) of Hertz–Mindlin EMT (any p > 0 would do) [Pa]."""
THEORY_RATIO_PRESSURE = 1e5
"""Pressure of the theoretical G/K(Z) curves (G/K of these models does not depend on p, except Digby's) [Pa]."""
THEORY_RATIO_POINTS = 40
"""Coordinations of the G/K(Z) curves."""
LAW_REFERENCE_PRESSURE = 1e5
"""Pressure of the law's one-line summary when it lies in the calibrated range (else the range's geometric
middle) [Pa]."""
LAW_CURVE_POINTS = 40
"""Pressures of the calibrated law's curves (log-spaced over the scene's pressures)."""
MIN_FIT_POINTS = 4
"""Fewest converged fit cases a law is fitted to: ElasticLaw has three coefficients per modulus, so three
points are interpolated exactly (zero residual, no check) and extrapolate wildly; four leave one degree of
freedom for the fit residual to mean something."""
REFERENCE_REFINEMENT = 4
"""Mesh refinement (with quadratic elements) of the reference column whose modal frequencies the scene's
column is compared with."""
REFERENCE_NEWTON_TOL = 1e-8
"""Geostatic Newton tolerance of the reference column when the default stalls at round-off: modal
frequencies depend on the stress only through the moduli, so 1e-8 is far below the compared error."""
TIMED_CACHE = "timed"
"""Subdirectory of the cache for the accuracy study's timed cases (run serially in a warm process, so their
recorded times never include compilation; the sweep's entries may)."""


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages the results depend on."""
    out = {"python": platform.python_version()}
    for name in ("emtcal", "numpy", "scipy", "numba", "scikit-fem", "meshio", "pyvista", "matplotlib", "dask", "distributed"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def code_version(packages=("emt", "pack", "fem")) -> str:
    """sha256 (16 hex) of the source of the kernel packages and of the code that runs a pack case: cache
    entries made by other code never match."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    for pkg in packages:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    from validation import hydrate

    for obj in (PackCase, PackCaseResult, run_pack_case, _snapshot, _with_hydrate, hydrate.HabitSpec,
                hydrate.apply_habit, hydrate.fill_pores, hydrate.cement, hydrate._relax, hydrate.hydrate_saturation):
        h.update(inspect.getsource(obj).encode())
    return h.hexdigest()[:16]


class _Stage:
    """Times a stage and records it; an exception becomes a "failed" record (the run goes on)."""

    def __init__(self, name: str, records: list):
        self.name, self.records = name, records
        self.status, self.message = "ok", ""

    def __enter__(self):
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is not None and isinstance(exc, Exception):
            self.status = "failed"
            self.message = (f"{type(exc).__name__}: {exc} | "
                            + traceback.format_exception(exc)[-2].strip().replace("\n", " ")[:300])
        if exc is None or isinstance(exc, Exception):
            self.records.append(StageRecord(self.name, self.status, time.perf_counter() - self.t0, self.message))
        return exc is None or isinstance(exc, Exception)


# --------------------------------------------------------------------------------------------------
# Stage 1: EMT
# --------------------------------------------------------------------------------------------------
EMT_MODELS = (
    ("hertz_mindlin", "Hertz–Mindlin (no slip)"),
    ("walton_rough", "Walton rough"),
    ("walton_smooth", "Walton smooth"),
    ("digby", f"Digby (a/R = {DIGBY_BOND_RATIO:g})"),
    ("pair_fluctuation", "Pair fluctuation (Jenkins et al. 2005)"),
)


def emt_moduli(grain, pressure, solid_fraction, coordination) -> dict[str, Any]:
    """Every EMT model of :data:`EMT_MODELS` at the given state: ``{model: emt.Moduli}`` [Pa]. The pair
    fluctuation is NaN where Z is below its validity range (Jenkins et al. 2005)."""
    import emt

    return {
        "hertz_mindlin": emt.hertz_mindlin_moduli(grain, pressure, solid_fraction, coordination, no_slip_fraction=1.0),
        "walton_rough": emt.walton_moduli(grain, pressure, solid_fraction, coordination, variant="rough"),
        "walton_smooth": emt.walton_moduli(grain, pressure, solid_fraction, coordination, variant="smooth"),
        "digby": emt.digby_moduli(grain, pressure, solid_fraction, coordination, DIGBY_BOND_RATIO),
        "pair_fluctuation": emt.pair_fluctuation_moduli(grain, pressure, solid_fraction, coordination, on_invalid="nan"),
    }


def _curve(values, shape) -> tuple[float, ...]:
    return tuple(float(v) for v in np.broadcast_to(np.asarray(values, float), shape))


@dataclass(frozen=True)
class EmtResult:
    """EMT moduli [Pa] of every model of :data:`EMT_MODELS` at ``solid_fraction`` [-] and ``coordination``
    [-]: curves over ``pressures`` [Pa], a table at the scene's ``table_pressures`` [Pa], and K at
    ``scaling_pressures`` (p, 8p) of Hertz–Mindlin (the identity K(8p) = 2 K(p))."""

    grain: str
    grain_shear_modulus: float
    grain_poisson_ratio: float
    grain_density: float
    solid_fraction: float
    coordination: float
    pressures: tuple[float, ...]
    bulk: dict[str, tuple[float, ...]]
    shear: dict[str, tuple[float, ...]]
    table_pressures: tuple[float, ...]
    table_bulk: dict[str, tuple[float, ...]]
    table_shear: dict[str, tuple[float, ...]]
    scaling_pressures: tuple[float, float]
    scaling_bulk: tuple[float, float]
    labels: dict[str, str] = field(default_factory=lambda: dict(EMT_MODELS))


def run_emt(scene: Scene) -> EmtResult:
    """Stage 1: the EMT models at random close packing and isostatic Z over the scene's pressures."""
    import emt

    grain = scene.grains.grain()
    lo, hi = min(scene.pack.all_pressures), max(scene.pack.all_pressures)
    p = np.geomspace(lo, hi, EMT_CURVE_POINTS)
    phi, z = RANDOM_CLOSE_PACKING_FRACTION, ISOSTATIC_COORDINATION
    curves = emt_moduli(grain, p, phi, z)
    tp = np.array(sorted(scene.pack.all_pressures))
    table = emt_moduli(grain, tp, phi, z)
    a = emt.hertz_mindlin_moduli(grain, SCALING_PRESSURE, phi, z)
    b = emt.hertz_mindlin_moduli(grain, 8 * SCALING_PRESSURE, phi, z)
    return EmtResult(grain.name, grain.shear_modulus, grain.poisson_ratio, grain.density, phi, z,
                     tuple(p.tolist()), {k: _curve(v.bulk, p.shape) for k, v in curves.items()},
                     {k: _curve(v.shear, p.shape) for k, v in curves.items()}, tuple(tp.tolist()),
                     {k: _curve(v.bulk, tp.shape) for k, v in table.items()},
                     {k: _curve(v.shear, tp.shape) for k, v in table.items()},
                     (SCALING_PRESSURE, 8 * SCALING_PRESSURE), (float(a.bulk), float(b.bulk)))


# --------------------------------------------------------------------------------------------------
# Stage 2: packs (the sweep)
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PackCase:
    """Inputs of one pack case (everything that determines its result; hashed into the cache key).

    ``pressure`` is the confining pressure [Pa]; the pack is compressed to ``pressure + pack.pressure_shift``.
    ``pack`` and ``moduli`` are the scene's options, resolved once (:func:`validation.scenes.resolve_effects`).
    """

    grain: tuple  # (shear_modulus [Pa], poisson_ratio [-], density [kg/m^3], name)
    kind: str
    n: int
    diameters: tuple[float, float]
    distribution: str
    lattice: str
    lattice_cells: int
    protocol: str
    pressure: float
    seed: int
    held_out: bool
    pack: PackOptions
    moduli: ModuliOptions
    code: str
    grading: tuple = ()  # ((size [m], passing [%]), ...): a sieve curve replacing diameters/distribution

    @property
    def options(self) -> dict:
        """``{"pack": ..., "moduli": ...}`` as plain data (what :func:`run_pack_case` reads)."""
        return {"pack": dataclasses.asdict(self.pack), "moduli": dataclasses.asdict(self.moduli)}

    def key(self) -> str:
        """Content hash of the inputs."""
        return content_hash(self)


@dataclass(frozen=True)
class PackCaseResult:
    """Outcome of one pack case.

    ``status``: "ok", "not-converged" (kept and reported), "failed" or "unavailable" (kernel missing).
    Pressures and moduli [Pa]; ``stiffness`` 6x6 Voigt [Pa]; ``times`` per sub-stage [s].
    ``hydrate_saturation``: the measured S_h [-] of the hydrate-bearing pack (effect 'hydrate',
    :func:`validation.hydrate.hydrate_saturation`; pore-filling: the requested S_h, which is in the pore fluid);
    None without the effect. With the effect, every number describes the hydrate-bearing pack (its solid
    fraction counts hydrate grains and cement; ``iterations`` adds the re-relaxation's), and three more say
    where its EMT (:func:`validation.hydrate.habit_emt_moduli`) is evaluated: ``frame_solid_fraction`` [-] and
    ``frame_coordination`` [-] of the relaxed hydrate-free frame, ``bond_coordination`` [-] (2 x intact cement
    bonds / grains; 0 without cement); all three None without the effect.
    """

    protocol: str
    pressure: float
    seed: int
    held_out: bool
    status: str
    message: str = ""
    converged: bool = False
    achieved_pressure: float = float("nan")
    solid_fraction: float = float("nan")
    coordination: float = float("nan")
    coordination_std: float = float("nan")
    rattler_fraction: float = float("nan")
    residual: float = float("nan")
    iterations: int = 0
    bulk: float = float("nan")
    shear: float = float("nan")
    affine_bulk: float = float("nan")
    affine_shear: float = float("nan")
    stiffness: tuple = ()
    dof_per_grain: int = 0
    n: int = 0
    hydrate_saturation: float | None = None
    frame_solid_fraction: float | None = None
    frame_coordination: float | None = None
    bond_coordination: float | None = None
    snapshot: dict = field(default_factory=dict, repr=False)
    times: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_dict(cls, d: dict) -> "PackCaseResult":
        d = dict(d)
        d["stiffness"] = tuple(tuple(r) for r in d.get("stiffness", ()))
        return cls(**d)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def pack_cases(scene: Scene, options: Options) -> list[PackCase]:
    """Every (protocol, pressure, seed) case of a scene, with the scene's resolved ``options``."""
    g = scene.grains.grain()
    sp = scene.pack
    code = code_version()
    n = scene.preset.pack_size if sp.kind == "random" else 0
    return [PackCase(grain=(g.shear_modulus, g.poisson_ratio, g.density, g.name), kind=sp.kind, n=n,
                     diameters=tuple(sp.diameters), distribution=sp.distribution, lattice=sp.lattice,
                     lattice_cells=sp.lattice_cells, protocol=protocol, pressure=float(p), seed=int(seed),
                     held_out=p in sp.held_out_pressures, pack=options.pack, moduli=options.moduli, code=code,
                     grading=tuple(sp.grading))
            for protocol in sp.protocols for p in sp.all_pressures for seed in sp.seeds]


def run_cases(cases, *, cache=None, scheduler=None, workers=None, progress=True, stage="packs"):
    """Sweep pack cases (cached). Returns a :class:`validation.sweep.SweepResult`."""
    return sweep(cases, run_pack_case, key=PackCase.key, decode=PackCaseResult.from_dict, cache=cache,
                 scheduler=scheduler, workers=workers, stage=stage, progress=progress, warm_up=_warm_up)


def _warm_up():
    """Compile the pack kernels once before a worker pool starts (:func:`pack.warm_up`)."""
    import pack

    pack.warm_up()


def run_packs(scene: Scene, options: Options, *, cache=None, scheduler=None, workers=None, progress=True):
    """The pack sweep of a scene (cached). Returns a :class:`validation.sweep.SweepResult`."""
    return run_cases(pack_cases(scene, options), cache=cache, scheduler=scheduler, workers=workers, progress=progress)


def run_pack_case(case: PackCase) -> PackCaseResult:
    """Compute one pack case (module-level: runs in pool and Dask workers). Never raises for a physics
    problem: the result's ``status`` says what happened ("ok", "not-converged", "failed")."""
    import emt
    import pack

    times: dict[str, float] = {}
    base = dict(protocol=case.protocol, pressure=case.pressure, seed=case.seed, held_out=case.held_out)
    po, mo = case.options["pack"], case.options["moduli"]
    grain = emt.Grain(*case.grain[:3], name=case.grain[3])
    t = time.perf_counter()
    try:
        if case.kind == "random":
            sizes = (dict(grading=case.grading) if case.grading else
                     dict(diameters=case.diameters, distribution=case.distribution))
            state = pack.random_pack(n=case.n, **sizes, seed=case.seed)
        else:
            c = case.lattice_cells
            state = pack.lattice(case.lattice, cells=(c, c, c), diameter=case.diameters[0])
        times["generate"] = time.perf_counter() - t

        t = time.perf_counter()
        friction = po["friction"] if case.protocol == "frictional" else None
        target = case.pressure + po["pressure_shift"]
        comp = pack.compress(state, grains=grain, pressure=target, protocol=case.protocol, friction=friction,
                             force_tol=po["force_tol"], max_iterations=po["max_iterations"])
        times["compress"] = time.perf_counter() - t
        status = "ok" if comp.converged else "not-converged"
        message = "" if comp.converged else f"compress did not converge: {comp.message}"
        relaxed, iterations, extra, frame_net = comp, int(comp.iterations), {}, None
        if po["hydrate_habit"] is not None:
            t = time.perf_counter()
            frame_net = pack.contact_network(comp.state)
            hyd = _with_hydrate(comp.state, po, grain, target)
            times["hydrate"] = time.perf_counter() - t
            extra = {"hydrate_saturation": float(hyd.saturation_measured),
                     "frame_solid_fraction": float(comp.solid_fraction),
                     "frame_coordination": float(frame_net.coordination),
                     "bond_coordination": float(hyd.bond_coordination)}
            if hyd.relaxation is not None:
                relaxed, iterations = hyd.relaxation, iterations + int(hyd.relaxation.iterations)
                if not hyd.converged:
                    status = "not-converged"
                    message = ((message + "; ") if message else "") + \
                        f"relaxation with {po['hydrate_habit']} hydrate did not converge: {hyd.relaxation.message}"
            extra["solid_fraction"] = float(relaxed.solid_fraction) + float(hyd.cement_fraction)
        out = dict(
            base,
            converged=bool(comp.converged) and bool(relaxed.converged),
            achieved_pressure=float(relaxed.pressure),
            solid_fraction=float(relaxed.solid_fraction),
            residual=float(relaxed.residual),
            iterations=iterations,
            n=int(relaxed.state.n),
            dof_per_grain=6 if case.protocol == "frictional" else 3,
        )
        out.update(extra)
        state = relaxed.state

        t = time.perf_counter()
        # the rattler rule of the pack's contact law (the frame's network when the hydrate left the frame as it was)
        net = frame_net if frame_net is not None and state is comp.state else pack.contact_network(state)
        out.update(coordination=float(net.coordination), coordination_std=float(net.coordination_std),
                   rattler_fraction=float(net.rattler_fraction))
        out["snapshot"] = _snapshot(state, net)
        times["network"] = time.perf_counter() - t

        t = time.perf_counter()
        # a frictional pack's strain probe slides at its own cone (pack.moduli's default for the state)
        m = pack.moduli(state, method=mo["method"], tangential=mo["tangential"], strain=mo["strain"],
                        geometric_stiffness=mo["geometric_stiffness"])
        C = np.asarray(m.stiffness, dtype=float)
        out.update(bulk=float(m.bulk), shear=float(m.shear), stiffness=tuple(map(tuple, C.tolist())),
                   dof_per_grain=6 if mo["tangential"] else 3)
        out["affine_bulk"], out["affine_shear"] = float(m.affine_isotropic.hill.bulk), float(m.affine_isotropic.hill.shear)
        if not m.converged:
            status = "not-converged"
            message = (message + "; " if message else "") + f"moduli did not converge (residual {m.residual:.3e})"
        times["moduli"] = time.perf_counter() - t
        return PackCaseResult(**out, status=status, message=message, times=times)
    except Exception as exc:
        return PackCaseResult(**base, status="failed", message=f"{type(exc).__name__}: {exc}", times=times)



def _with_hydrate(frame_state, pack_options: dict, grain, pressure: float):
    """The relaxed frictional frame with hydrate of the scene's habit and S_h, re-relaxed at ``pressure`` [Pa]
    with the frame's friction and relaxation knobs (:func:`validation.hydrate.apply_habit`, the code path of
    the habit study). Returns a :class:`validation.hydrate.HabitResult`."""
    from validation.hydrate import apply_habit

    po = pack_options
    return apply_habit(frame_state, po["hydrate_habit"], po["hydrate_saturation"],
                       _habit_spec(po, grain, pressure, frame_state.n))


def _habit_spec(pack_options: dict, grain, pressure: float, n: int):
    """The :class:`validation.hydrate.HabitSpec` of the effect ``hydrate`` at ``pressure`` [Pa] on a frame of
    ``n`` grains of ``grain``: the frame's friction and relaxation knobs, no pore-pressure change, the study's
    hydrate material and pore water."""
    from validation.hydrate import HabitSpec

    po = pack_options
    return HabitSpec(n=int(n), effective_pressure=float(pressure), pore_pressure_rise=0.0,
                     friction=float(po["friction"]), force_tol=po["force_tol"], max_iterations=po["max_iterations"],
                     sediment=grain)


def _snapshot(state, net) -> dict:
    """Small plain-data picture of a pack for rendering: positions [m], radii [m], contact numbers,
    the strongest tenth of the contacts (pairs and normal forces [N], from ``net``)."""
    if state.n > 5000:
        return {}
    snap = {"cell": np.asarray(state.cell).tolist(), "positions": np.asarray(state.positions).tolist(),
            "radii": np.asarray(state.radii).tolist()}
    i, j = np.asarray(net.i), np.asarray(net.j)
    snap["contact_number"] = np.asarray(net.contacts_per_grain).tolist()
    f = np.abs(np.asarray(net.forces, dtype=float).reshape(-1))
    if f.size:
        top = np.argsort(f)[::-1][: max(1, len(f) // 10)]
        snap["chains"] = [[int(i[k]), int(j[k]), float(f[k])] for k in top]
    return snap



def run_timed(cases, *, cache=None, progress=True, stage="timed"):
    """Run pack cases one after the other in this process, each twice, keeping (and caching) the second run,
    so its sub-stage times exclude compilation. Returns (results, seconds the first runs took beyond the
    second ones, cases computed now)."""
    if cache is not None and not isinstance(cache, Cache):
        cache = Cache(cache)
    todo = [c for c in dict.fromkeys(cases) if cache is None or cache.get(c.key()) is None]
    t = time.perf_counter()
    with Progress(f"{stage} (first runs)", len(todo), enabled=progress and bool(todo)) as bar:
        for c in todo:  # first runs: compile whatever each path needs
            run_pack_case(c)
            bar.update()
    first = time.perf_counter() - t
    t = time.perf_counter()
    sw = run_cases(cases, cache=cache, workers=1, progress=progress, stage=stage)
    return sw.results, max(0.0, first - (time.perf_counter() - t)), len(todo)


@dataclass(frozen=True)
class SweepInfo:
    """How the pack sweep ran: cases computed now and read from the cache, wall time [s], scheduler."""

    computed: int
    cached: int
    wall_time: float
    scheduler: str


# --------------------------------------------------------------------------------------------------
# Stage 3: theory at the packs' own states
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TheoryRow:
    """The converged packs of one (protocol, pressure): seed means (and standard deviations) of p [Pa], phi
    [-], Z [-], K, G [Pa], every EMT model's K, G [Pa] at that mean state, and ``model_notes``: why a model
    gives no number there (outside its validity range).

    ``reference_model``: the key of the model the packs are set against: "hertz_mindlin" (the affine bound),
    or with the effect ``hydrate`` "hydrate", the habit's model (:func:`validation.hydrate.habit_emt_moduli`)
    at the mean p [Pa], hydrate-free frame phi [-] and Z [-] (cement habits: the bonds' Z) and mean measured
    ``hydrate_saturation`` S_h [-] (None without the effect); the models of :data:`EMT_MODELS` then describe
    the sediment grains alone at the hydrate-bearing packs' (p, phi, Z).
    """

    protocol: str
    pressure: float
    cases: int
    achieved_pressure: float
    solid_fraction: float
    solid_fraction_std: float
    coordination: float
    coordination_std: float
    bulk: float
    shear: float
    bulk_std: float
    shear_std: float
    model_bulk: dict[str, float]
    model_shear: dict[str, float]
    model_notes: dict[str, str] = field(default_factory=dict)
    hydrate_saturation: float | None = None
    reference_model: str = "hertz_mindlin"


@dataclass(frozen=True)
class TheoryResult:
    """Stage 3: :class:`TheoryRow` per protocol and pressure, each model's G/K [-] against Z at
    ``ratio_solid_fraction`` and ``ratio_pressure`` [Pa], and ``labels``: every model's display name."""

    rows: tuple[TheoryRow, ...]
    ratio_coordination: tuple[float, ...]
    ratio_solid_fraction: float
    ratio_pressure: float
    ratio: dict[str, tuple[float, ...]]
    labels: dict[str, str] = field(default_factory=lambda: dict(EMT_MODELS))


def _invalid_note(model: str, coordination: float) -> str:
    """Why an EMT model gives no modulus at mean coordination Z [-]."""
    import emt

    if model == "pair_fluctuation":
        return (f"not defined: Z = {coordination:.3g} < {emt.PAIR_FLUCTUATION_MIN_COORDINATION:g}, the lower limit of the "
                "pair-fluctuation expansion (Jenkins et al. 2005)")
    return f"not defined at Z = {coordination:.3g}"


def _hydrate_theory(habit: str, cases, pack_options: dict, grain):
    """The habit's EMT (:func:`validation.hydrate.habit_emt_moduli`) at the cases' mean p [Pa], hydrate-free
    frame phi [-], Z [-], bond Z [-] and measured S_h [-]: (emt.Moduli of the dry pack, "") or (NaN moduli,
    why not)."""
    import emt
    from validation.hydrate import habit_emt_moduli

    def mean(a):
        return float(np.mean([getattr(c, a) for c in cases]))

    p = mean("achieved_pressure")
    try:
        r = habit_emt_moduli(habit, mean("hydrate_saturation"), p, mean("frame_solid_fraction"),
                             mean("frame_coordination"), mean("bond_coordination"),
                             _habit_spec(pack_options, grain, p, cases[0].n))
    except ValueError as exc:  # outside the model's range (no intact bond, a disc beyond the cement fits)
        return emt.Moduli(float("nan"), float("nan")), f"not defined here: {exc}"
    return r.dry, ""


def compare_theory(scene: Scene, packs, options: Options | None = None) -> TheoryResult:
    """Every EMT model at each (protocol, pressure)'s mean pack state; with the effect ``hydrate`` also the
    habit's model, which the packs are set against (:class:`TheoryRow`). ``options``: the scene's resolved
    options (None: resolved here)."""
    from validation.hydrate import HABIT_EMT_MODELS

    grain = scene.grains.grain()
    po = dataclasses.asdict((options or resolve_effects(scene)).pack)
    habit = po["hydrate_habit"]
    labels = dict(EMT_MODELS)
    if habit is not None:
        labels = {k: f"{v}, sediment grains alone" for k, v in labels.items()}
        labels["hydrate"] = f"{habit} hydrate at the measured S_h: {HABIT_EMT_MODELS[habit]}"
    rows = []
    for protocol in scene.pack.protocols:
        for p in scene.pack.all_pressures:
            cs = [c for c in packs if c.protocol == protocol and c.pressure == p and c.ok and np.isfinite(c.bulk)]
            if not cs:
                continue
            v = {a: np.array([getattr(c, a) for c in cs], float)
                 for a in ("achieved_pressure", "solid_fraction", "coordination", "bulk", "shear")}
            z = float(v["coordination"].mean())
            m = emt_moduli(grain, float(v["achieved_pressure"].mean()), float(v["solid_fraction"].mean()), z)
            notes = {k: _invalid_note(k, z) for k, x in m.items() if not np.isfinite(float(x.shear))}
            extra = {}
            if habit is not None:
                m["hydrate"], why = _hydrate_theory(habit, cs, po, grain)
                if why:
                    notes["hydrate"] = why
                extra = {"hydrate_saturation": float(np.mean([c.hydrate_saturation for c in cs])),
                         "reference_model": "hydrate"}
            rows.append(TheoryRow(protocol, float(p), len(cs), float(v["achieved_pressure"].mean()),
                                  float(v["solid_fraction"].mean()), float(v["solid_fraction"].std()),
                                  float(v["coordination"].mean()), float(v["coordination"].std()),
                                  float(v["bulk"].mean()), float(v["shear"].mean()), float(v["bulk"].std()),
                                  float(v["shear"].std()), {k: float(x.bulk) for k, x in m.items()},
                                  {k: float(x.shear) for k, x in m.items()}, notes, **extra))
    zs = [r.coordination for r in rows] or [ISOSTATIC_COORDINATION]
    zz = np.linspace(max(min(zs) - 0.5, 3.5), max(zs) + 0.5, THEORY_RATIO_POINTS)
    th = emt_moduli(grain, THEORY_RATIO_PRESSURE, RANDOM_CLOSE_PACKING_FRACTION, zz)
    return TheoryResult(tuple(rows), tuple(zz.tolist()), RANDOM_CLOSE_PACKING_FRACTION, THEORY_RATIO_PRESSURE,
                        {k: _curve(np.asarray(m.shear) / np.asarray(m.bulk), zz.shape) for k, m in th.items()},
                        labels)


# --------------------------------------------------------------------------------------------------
# Stage 4: law
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LawResult:
    """A calibrated law: its JSON, fit residuals (relative rms of K and G at the fit points [-]), the
    held-out relative errors at pressures not used in the fit [-], K, G [Pa] along ``curve_pressures``
    [Pa] (the law's own phi(p), Z(p)), and the law in one line: its calibrated ``pressure_range`` [Pa], K and
    G [Pa] at ``reference_pressure`` [Pa] and the exponents d ln K / d ln p, d ln G / d ln p [-] over the
    calibrated range (least squares in log-log)."""

    protocol: str
    law_json: str
    fit_points: int
    fit_residual_bulk: float
    fit_residual_shear: float
    held_out_pressures: tuple[float, ...]
    held_out_error_bulk: tuple[float, ...]
    held_out_error_shear: tuple[float, ...]
    z_evolution: bool
    curve_pressures: tuple[float, ...] = ()
    curve_bulk: tuple[float, ...] = ()
    curve_shear: tuple[float, ...] = ()
    pressure_range: tuple[float, float] = (float("nan"), float("nan"))
    reference_pressure: float = float("nan")
    reference_bulk: float = float("nan")
    reference_shear: float = float("nan")
    bulk_exponent: float = float("nan")
    shear_exponent: float = float("nan")


def fit_law(cases: list[PackCaseResult], protocol: str, z_evolution: bool, curve_pressures=()):
    """Fit ``emt.ElasticLaw`` on the converged fit-pressure cases of one protocol; return (law, LawResult)."""
    import emt
    from emt.law import Z_MIN_STABLE

    use = [c for c in cases if c.protocol == protocol and c.ok and not c.held_out and np.isfinite(c.bulk)]
    if len(use) < MIN_FIT_POINTS:
        raise ValueError(f"protocol {protocol!r}: {len(use)} converged fit cases with moduli; need >= {MIN_FIT_POINTS} "
                         "to fit a law with a residual")
    p = np.array([c.achieved_pressure for c in use])
    phi = np.array([c.solid_fraction for c in use])
    z = np.array([c.coordination for c in use])
    if not z_evolution:
        z = np.full_like(z, np.mean(z))  # effect off: Z does not follow p (held at its mean)
    K = np.array([c.bulk for c in use])
    G = np.array([c.shear for c in use])
    # c(Z) positive for every Z >= 4 along Z(p): the columns evaluate the law far below the fit pressures
    law = emt.ElasticLaw.fit(p, phi, z, K, G, positive_above=Z_MIN_STABLE)
    m = law(p, phi, z)
    rk = float(np.sqrt(np.mean((np.asarray(m.bulk) / K - 1) ** 2)))
    rg = float(np.sqrt(np.mean((np.asarray(m.shear) / G - 1) ** 2)))
    held = [c for c in cases if c.protocol == protocol and c.ok and c.held_out and np.isfinite(c.bulk)]
    hp, hk, hg = [], [], []
    for ph in sorted({c.pressure for c in held}):
        group = [c for c in held if c.pressure == ph]
        pa = float(np.mean([c.achieved_pressure for c in group]))
        pred = law(pa)  # state relations fill phi and Z: a genuine prediction
        hp.append(ph)
        hk.append(float(np.asarray(pred.bulk)) / float(np.mean([c.bulk for c in group])) - 1)
        hg.append(float(np.asarray(pred.shear)) / float(np.mean([c.shear for c in group])) - 1)
    cp = np.asarray(curve_pressures, float)
    cm = law(cp, extrapolate=True) if cp.size else None
    lo, hi = (float(x) for x in law.pressure_range)
    pr = np.geomspace(lo, hi, LAW_CURVE_POINTS)
    mr = law(pr)
    ref = LAW_REFERENCE_PRESSURE if lo <= LAW_REFERENCE_PRESSURE <= hi else float(np.sqrt(lo * hi))
    mref = law(ref)
    slope = lambda y: float(np.polyfit(np.log(pr), np.log(np.asarray(y, float)), 1)[0])  # noqa: E731
    return law, LawResult(protocol, law.to_json(), len(use), rk, rg, tuple(hp), tuple(hk), tuple(hg), z_evolution,
                          tuple(cp.tolist()), _curve(cm.bulk, cp.shape) if cm else (),
                          _curve(cm.shear, cp.shape) if cm else (), (lo, hi), ref, float(np.asarray(mref.bulk)),
                          float(np.asarray(mref.shear)), slope(mr.bulk), slope(mr.shear))


# --------------------------------------------------------------------------------------------------
# Stage 5: columns
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ColumnResult:
    """A soil column driven by a law: depth [m], V_S and V_P profiles [m/s], mean stress [Pa], modal
    frequencies [Hz] (simulated and reference), receiver depths [m], arrival and predicted (travel-time
    integral) times [s]; ``geostatic_method`` "newton" (self-weight) or "uniform" (no gravity: no Newton
    solve); ``extrapolated_depths``: (top, bottom) [m] ranges where the law was extrapolated or the
    confining-stress floor applied."""

    protocol: str
    converged: bool
    newton_iterations: int
    geostatic_method: str
    depth: tuple
    shear_speed: tuple
    p_speed: tuple
    mean_stress: tuple
    frequencies: tuple
    kinds: tuple
    exact_frequencies: tuple
    receivers: tuple
    arrival_times: tuple
    predicted_times: tuple
    times: dict = field(compare=False)
    message: str = ""
    extrapolated_depths: tuple = ()
    source_frequency: float = float("nan")

    @property
    def interval_errors(self) -> tuple[float, ...]:
        """Relative errors [-] of the simulated travel times between consecutive receivers (ordered by
        travel time from the surface source) against the travel-time integral over the same intervals."""
        at, pt = np.asarray(self.arrival_times, float), np.asarray(self.predicted_times, float)
        if at.size < 2:
            return ()
        order = np.argsort(pt)
        return tuple((np.diff(at[order]) / np.diff(pt[order]) - 1.0).tolist())


@dataclass(frozen=True)
class SuctionShiftedLaw:
    """A law evaluated at the Bishop intergranular stress: moduli(p) = law(p + S_r s) (S4 eq. 38).

    The column's mean effective stress p [Pa] is raised by the suction stress ``shift`` = S_r s [Pa] before
    the law is evaluated, so the stiffness follows the suction; equilibrium (self-weight) is unchanged.
    With ``shift`` = 0 every number equals the plain law's.
    """

    law: Any
    shift: float

    def __call__(self, pressure, *args, **kwargs):
        return self.law(np.asarray(pressure, dtype=float) + self.shift, *args, **kwargs)

    def derivative(self, pressure, *args, **kwargs):
        return self.law.derivative(np.asarray(pressure, dtype=float) + self.shift, *args, **kwargs)

    def in_domain(self, pressure, *args, **kwargs):
        return self.law.in_domain(np.asarray(pressure, dtype=float) + self.shift, *args, **kwargs)

    def __getattr__(self, name):
        return getattr(self.law, name)


def column_kwargs(scene: Scene, options: Options) -> dict:
    """Keyword arguments of ``fem.Column`` resolved from the scene's effects and knobs."""
    c, co = scene.column, options.column
    water_table = co.water_table
    if water_table is not None and water_table >= c.height:
        # a water table at or below the base puts no pore water in the column: u(z) = rho_w g max(z - z_w, 0)
        # is zero for every z <= H, exactly as with the table at the base (fem.Column's allowed maximum)
        water_table = c.height
    return dict(height=c.height, density=c.density, dim=co.dim, elements=co.elements, order=co.order,
                surcharge=c.surcharge, water_table=water_table, gravity=co.gravity)


COLUMN_STEPS = 4
"""Progress steps of one column: geostatic state, modes, reference modes, wave run."""


def run_column(scene: Scene, options: Options, law, protocol: str, progress=None) -> ColumnResult:
    """Geostatic state, modes and a wave run of the scene's column with ``law``; ``progress``: a
    :class:`validation.sweep.Progress` told of each of the :data:`COLUMN_STEPS` steps."""
    import fem

    step = progress.update if progress is not None else (lambda note="": None)
    c, co = scene.column, options.column
    times = {}
    t = time.perf_counter()
    if "suction" in options.effects:
        law = SuctionShiftedLaw(law, co.suction_stress)
    col = fem.Column(law=law, **column_kwargs(scene, options))
    times["build"] = time.perf_counter() - t
    t = time.perf_counter()
    s = fem.geostatic(col)
    times["geostatic"] = time.perf_counter() - t
    step(note=f"{protocol}: geostatic")
    msg = []
    t = time.perf_counter()
    md = fem.modes(s, k=c.modes)
    step(note=f"{protocol}: modes")
    # reference: the same column on a mesh REFERENCE_REFINEMENT times finer with quadratic elements
    # (no closed form exists for a law-driven, depth-dependent column)
    fine = dataclasses.replace(col, elements=col.elements * REFERENCE_REFINEMENT, order=2)
    sf = fem.geostatic(fine)
    if not sf.converged:  # the fine mesh's Newton stalls at round-off; a looser tolerance is plenty
        sf = fem.geostatic(fine, tolerance=REFERENCE_NEWTON_TOL)
        msg.append(f"reference mesh: geostatic tolerance {REFERENCE_NEWTON_TOL:g}")
    exact = fem.modes(sf, k=c.modes).frequencies
    times["modes"] = time.perf_counter() - t
    step(note=f"{protocol}: reference modes")
    t = time.perf_counter()
    rec = tuple(c.receivers) or tuple(np.linspace(c.height / 5, c.height, 5).tolist())
    w = fem.propagate(s, source=fem.Ricker(frequency=c.source_frequency), receivers=np.asarray(rec),
                      duration=c.duration, dt=co.time_step or None)
    times["propagate"] = time.perf_counter() - t
    step(note=f"{protocol}: waves")
    f = lambda a: tuple(np.asarray(a, float).tolist())  # noqa: E731
    return ColumnResult(protocol=protocol, converged=bool(s.converged), newton_iterations=len(s.newton_residuals),
                        geostatic_method=s.method, depth=f(s.depth), shear_speed=f(s.shear_speed), p_speed=f(s.p_speed),
                        mean_stress=f(s.mean_stress), frequencies=f(md.frequencies),
                        kinds=tuple(str(k) for k in md.kinds), exact_frequencies=f(exact), receivers=rec,
                        arrival_times=f(w.arrival_times), predicted_times=f(w.predicted_times), times=times,
                        message="; ".join(msg),
                        extrapolated_depths=tuple((float(a), float(b)) for a, b in s.extrapolated_depths),
                        source_frequency=float(c.source_frequency))


# --------------------------------------------------------------------------------------------------
# Results and run
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Results:
    """Everything a run produced, with provenance (scene and its hash, options, package versions, code hash,
    timings [s]) and every check. Strict JSON both ways: :meth:`to_json`, :meth:`from_json`."""

    scene: Scene
    scene_hash: str
    versions: dict[str, str]
    code: str
    options: Options
    stages: tuple[StageRecord, ...]
    emt: EmtResult | None
    packs: tuple[PackCaseResult, ...]
    sweep: SweepInfo | None
    theory: TheoryResult | None
    laws: tuple[LawResult, ...]
    columns: tuple[ColumnResult, ...]
    studies: StudiesResult | None = None
    strain: StrainResult | None = None
    checks: tuple[Check, ...] = ()
    wall_time: float = field(default=0.0, compare=False)

    @property
    def effects(self) -> tuple[str, ...]:
        return self.options.effects

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(self.scene.pack.seeds)

    def stage(self, name: str) -> StageRecord | None:
        for s in self.stages:
            if s.name == name:
                return s
        return None

    def to_plain(self) -> dict:
        """Plain JSON data: :data:`validation.results.RESULTS_SCHEMA` first, non-finite numbers as None."""
        data = {"schema": RESULTS_SCHEMA} | to_jsonable(self)
        data["scene"] = self.scene.to_dict()
        data["scene_source"] = self.scene.source
        return strict_jsonable(data)

    def to_json(self) -> str:
        """Strict JSON text (``results.json``)."""
        return json.dumps(self.to_plain(), indent=1, allow_nan=False, default=str)  # insertion order kept

    @classmethod
    def from_json(cls, text: str) -> "Results":
        """Rebuild the results written by :meth:`to_json` (nulls where numbers are typed become NaN)."""
        data = load_json(text)
        fmt = (data.get("schema") or {}).get("format") if isinstance(data, dict) else None
        if fmt != RESULTS_SCHEMA["format"]:
            raise ValueError(f"format = {fmt!r} is not {RESULTS_SCHEMA['format']!r} (results.json of another version "
                             "of emtcal: run the report again)")
        data = dict(data)
        scene = parse_scene(data.pop("scene"), source=data.pop("scene_source", "<results.json>"))
        data.pop("schema")
        fields = {f.name for f in dataclasses.fields(cls)}
        out = decode(cls, {k: v for k, v in data.items() if k in fields and k != "scene"} | {"scene": None})
        return dataclasses.replace(out, scene=scene)


def run(scene: Scene, *, cache: Cache | str | None = None, scheduler=None, workers=None, progress=True,
        stages=PIPELINE_STAGES, studies=(), out=None) -> Results:
    """Run the pipeline of a scene, optionally its studies, and compute every check. Stages that fail
    are recorded in ``Results.stages``, not raised.

    Parameters
    ----------
    scene : Scene
        A validated scene.
    cache : Cache, path or None
        Cache of finished pack cases.
    scheduler : str, distributed.Client or None
        Dask scheduler for the pack sweeps; None: local process pool.
    workers : int or None
        Local workers (1: serial).
    progress : bool
        Progress lines on stderr.
    stages : tuple of str
        Pipeline stages to run (a subset of :data:`PIPELINE_STAGES`; later stages are skipped when an
        earlier one produced nothing).
    studies : bool or sequence of str
        True: every study of :data:`validation.studies.STUDIES`; a sequence: those; () or False: none.
    out : str or Path or None
        Directory for the studies' files (the grid study); None: a temporary directory.
    """
    t0 = time.perf_counter()
    options = resolve_effects(scene)
    records: list[StageRecord] = []
    emt_res, packs, theory, laws, columns, sweep_info = None, (), None, (), (), None
    law_objs = {}
    cases = pack_cases(scene, options)
    if cache is not None and not isinstance(cache, Cache):
        cache = Cache(cache)
    if "emt" in stages:
        with _Stage("emt", records):
            emt_res = run_emt(scene)
    if "packs" in stages:
        with _Stage("packs", records) as st:
            sw = run_cases(cases, cache=cache, scheduler=scheduler, workers=workers, progress=progress)
            packs = sw.results
            sweep_info = SweepInfo(sw.computed, sw.cached, sw.wall_time, sw.scheduler)
            bad = [c for c in packs if not c.ok]
            if bad:
                st.status = "partial"
                st.message = f"{len(bad)}/{len(packs)} cases not ok: " + "; ".join(
                    sorted({f"{c.status}: {c.message}" for c in bad}))[:500]
    if "theory" in stages and any(c.ok for c in packs):
        with _Stage("theory", records):
            theory = compare_theory(scene, packs, options)
    if "law" in stages and any(c.ok for c in packs):
        with _Stage("law", records) as st:
            fitted, failures = [], []
            curve = np.geomspace(min(scene.pack.all_pressures), max(scene.pack.all_pressures), LAW_CURVE_POINTS)
            for protocol in scene.pack.protocols:
                try:
                    law, lr = fit_law(list(packs), protocol, options.law.z_evolution, curve)
                except Exception as exc:  # one protocol's failure is reported, the others go on
                    failures.append(f"{protocol}: {type(exc).__name__}: {exc}")
                    continue
                law_objs[protocol] = law
                fitted.append(lr)
            laws = tuple(fitted)
            if failures and not fitted:
                raise ValueError("; ".join(failures))
            if failures:
                st.status, st.message = "partial", "; ".join(failures)
    if "columns" in stages and law_objs:
        with _Stage("columns", records) as st:
            done, failures = [], []
            with Progress("columns", COLUMN_STEPS * len(law_objs), enabled=progress, unit="steps") as bar:
                for protocol, law in law_objs.items():
                    try:
                        done.append(run_column(scene, options, law, protocol, progress=bar))
                    except Exception as exc:
                        failures.append(f"{protocol}: {type(exc).__name__}: {exc}")
            columns = tuple(done)
            if failures and not done:
                raise ValueError("; ".join(failures))
            if failures:
                st.status, st.message = "partial", "; ".join(failures)
    strain_res = None
    if "strain" in stages and options.strain is not None:
        with _Stage("strain", records) as st:
            n = len(scene.pack.pressures)
            with Progress("strain", progress_steps(n), enabled=progress, unit="steps") as bar:
                strain_res = run_strain(scene, options, columns, progress=bar)
            bad = [c for c in strain_res.curves if c.message]
            if bad or strain_res.site_message:
                st.status = "partial"
                st.message = "; ".join([f"{c.pressure:g} Pa: {c.message}" for c in bad]
                                       + ([strain_res.site_message] if strain_res.site_message else []))[:500]
    studies_res = None
    names = STUDIES if studies is True else tuple(studies or ())
    if names:
        def sweep_cases(cs, stage):
            return run_cases(cs, cache=cache, scheduler=scheduler, workers=workers, progress=progress,
                             stage=stage).results

        timed = Cache(cache.root / TIMED_CACHE) if cache is not None else None

        def timed_cases(cs, stage):
            return run_timed(cs, cache=timed, progress=progress, stage=stage)

        with _Stage("studies", records) as st:
            out_dir = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="emtcal-studies-"))
            studies_res = run_studies(scene, options, cases, laws, sweep_cases, timed_cases, out_dir, names=names,
                                      progress=progress)
            if studies_res.errors:
                st.status = "partial"
                st.message = "; ".join(f"{k}: {v}" for k, v in studies_res.errors.items())[:500]
    res = Results(scene=scene, scene_hash=scene.hash, versions=package_versions(), code=code_version(), options=options,
                  stages=tuple(records), emt=emt_res, packs=tuple(packs), sweep=sweep_info, theory=theory, laws=laws,
                  columns=columns, studies=studies_res, strain=strain_res)
    t = time.perf_counter()
    checks = compute_checks(res)
    records.append(StageRecord("checks", "ok", time.perf_counter() - t,
                               f"{sum(c.passed is True for c in checks)} PASS, {sum(c.passed is False for c in checks)} "
                               f"FAIL, {sum(c.passed is None for c in checks)} N/A"))
    return dataclasses.replace(res, checks=checks, stages=tuple(records), wall_time=time.perf_counter() - t0)
