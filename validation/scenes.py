"""Scenes: the TOML description of one study, its validation on load, and the resolution of its effects.

A scene names the grains, the pack (size, size distribution, protocols, pressures, seeds), the soil
column, an explicit list of effects and the preset (the accuracy knobs). Every quantity is SI. The schema
is documented in ``validation/scenes/README.md``; :data:`SCHEMA` below is the single source of truth
that both the loader and that README follow.

Loading validates everything: an unknown key (with the nearest allowed key suggested), a wrong type or
an unphysical value raises :class:`SceneError` (a ``ValueError``) naming the key path, the value and what
is allowed; every error of a scene is reported in one message (``SceneError.errors``). Nothing is
silently clipped or defaulted beyond the documented defaults.

Effects are resolved ONCE, here, into :class:`Options` (frozen dataclasses) that the kernels receive as
plain arguments; no kernel ever sees a scene.

Examples
--------
>>> scene = load_scene("quick")
>>> scene.name
'quick'
>>> opts = resolve_effects(scene)
>>> opts.pack.dof_per_grain
6
>>> parse_scene({"name": "x", "pack": {"pressures": [1e5], "seed": [1]}})
Traceback (most recent call last):
...
validation.scenes.SceneError: pack.seed: unknown key (did you mean 'seeds'?); allowed keys are diameters, distribution, grading, held_out_pressures, kind, lattice, lattice_cells, moduli_method, moduli_model, pressures, protocols, seeds
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = [
    "SceneError",
    "Scene",
    "GrainsSpec",
    "PackSpec",
    "ColumnSpec",
    "EffectsSpec",
    "PresetSpec",
    "Options",
    "PackOptions",
    "ModuliOptions",
    "LawOptions",
    "ColumnOptions",
    "StrainOptions",
    "EFFECTS",
    "HYDRATE_HABITS",
    "load_scene",
    "parse_scene",
    "resolve_effects",
    "scene_names",
    "scene_hash",
]

EFFECTS = (
    "tangential",
    "friction",
    "gravity",
    "pore_pressure",
    "suction",
    "hydrate",
    "z_evolution",
    "geometric_stiffness",
    "strain_dependence",
)
"""Every effect a scene may switch on (``effects.enabled``)."""

MATERIALS = ("glass", "quartz", "hydrate", "custom")
PROTOCOLS = ("frictionless", "frictional")
DISTRIBUTIONS = ("uniform", "lognormal", "binary")
PACK_KINDS = ("random", "lattice")
LATTICES = ("fcc", "sc")
MODULI_METHODS = ("linear-response", "strain-probe")
MODULI_MODELS = ("prestressed", "spring-network")
STRAIN_STARTS = ("prepared", "demobilised")
"""Start states of the cyclic shear of effect 'strain_dependence' (validation.strain)."""
HYDRATE_HABITS = ("pore-filling", "load-bearing", "cementing", "coating")
"""Hydrate habits of effect 'hydrate' (the same tuple as ``emt.HYDRATE_HABITS`` and ``validation.hydrate.HABITS``;
Waite et al. 2009, Rev. Geophys. 47, RG4003, Sec. 3.1)."""
MAX_HYDRATE_SATURATION = 0.6
"""Largest hydrate saturation S_h [-] a scene may ask for: the top of the field range the report reads the
habits against (Mallik 2L-38, ``validation.hydrate.MALLIK_P_SPEED``) and of ``preset.hydrate_saturations``."""
STANDARD_GRAVITY = 9.80665
"""Standard acceleration of gravity [m/s^2] (CGPM 1901)."""
WATER_DENSITY = 1000.0
"""Density of pore water [kg/m^3] used for hydrostatic pore pressure."""


class SceneError(ValueError):
    """A scene is invalid: the message names the key path, the value and what is allowed, for every error
    found (``errors``: one line each; ``source``: the file, if any)."""

    def __init__(self, errors, source: str | None = None) -> None:
        self.errors = (errors,) if isinstance(errors, str) else tuple(errors)
        self.source = source
        prefix = f"{source}: " if source else ""
        if len(self.errors) == 1:
            text = prefix + self.errors[0]
        else:
            text = f"{prefix}{len(self.errors)} errors:\n" + "\n".join(f"  {e}" for e in self.errors)
        super().__init__(text)


NEAREST_KEY_CUTOFF = 0.7
"""Similarity (difflib ratio) above which an allowed key is suggested for an unknown one: 'pressure' ->
'pressures' (0.94), 'hieght' -> 'height' (0.83), but not 'sizee' -> 'seeds' (0.6)."""
_BAD = object()
"""Marks a value that failed validation (its error is recorded); checks that need it are skipped."""


def _nearest(key: str, allowed) -> str:
    """`` (did you mean 'x'?)`` for the closest allowed key, or ""."""
    close = difflib.get_close_matches(str(key), [str(a) for a in allowed], n=1, cutoff=NEAREST_KEY_CUTOFF)
    return f" (did you mean {close[0]!r}?)" if close else ""


# --------------------------------------------------------------------------------------------------
# Schema: key -> (kind, default, constraint, description).  kind in {"str","int","float","bool",
# "floats","ints","strs","table"}. default REQUIRED marks a mandatory key.
# --------------------------------------------------------------------------------------------------
REQUIRED = object()


@dataclass(frozen=True)
class _Key:
    kind: str
    default: Any
    check: tuple  # ("range", low, high, low_inclusive, high_inclusive) | ("choice", values) | ()
    doc: str
    unit: str = "-"


def _rng(lo, hi, lo_inc=False, hi_inc=False):
    return ("range", lo, hi, lo_inc, hi_inc)


def _choice(*values):
    return ("choice", values)


INF = math.inf

SCHEMA: dict[str, dict[str, _Key]] = {
    "": {
        "name": _Key("str", REQUIRED, (), "Scene name (used in reports and file names)"),
        "description": _Key("str", "", (), "Free text"),
    },
    "grains": {
        "material": _Key("str", "glass", _choice(*MATERIALS), "Grain material; 'custom' needs the three moduli keys"),
        "shear_modulus": _Key("float", None, _rng(0, INF), "Grain shear modulus (custom material only)", "Pa"),
        "poisson_ratio": _Key("float", None, _rng(-1, 0.5), "Grain Poisson ratio (custom material only)"),
        "density": _Key("float", None, _rng(0, INF), "Grain density (custom material only)", "kg/m^3"),
    },
    "pack": {
        "kind": _Key("str", "random", _choice(*PACK_KINDS), "Random polydisperse pack or a crystal lattice"),
        "diameters": _Key("floats", [0.9e-3, 1.1e-3], _rng(0, INF), "[min, max] grain diameter", "m"),
        "distribution": _Key("str", "uniform", _choice(*DISTRIBUTIONS), "Size distribution between min and max (min = max: monodisperse)"),
        "grading": _Key("pairs", [], _rng(0, INF, True), "Sieve curve [[size, percent passing by mass], ...]: sizes increasing, passing from 0 at the finest to 100 at the coarsest, coarsest/finest <= 10; replaces diameters and distribution (pack.random_pack(grading=...))", "m, %"),
        "lattice": _Key("str", "fcc", _choice(*LATTICES), "Lattice type (kind = 'lattice' only)"),
        "lattice_cells": _Key("int", 4, _rng(1, 64, True, True), "Unit cells per side (kind = 'lattice' only)"),
        "protocols": _Key("strs", ["frictionless"], _choice(*PROTOCOLS), "Preparation protocols"),
        "pressures": _Key("floats", REQUIRED, _rng(0, 1e9), "Confining pressures used in the law fit", "Pa"),
        "held_out_pressures": _Key("floats", [], _rng(0, 1e9), "Pressures NOT used in the fit (held-out check)", "Pa"),
        "seeds": _Key("ints", [1], _rng(0, 2**31 - 1, True, True), "Random seeds, one pack per seed"),
        "moduli_method": _Key("str", "linear-response", _choice(*MODULI_METHODS), "How pack moduli are computed"),
        "moduli_model": _Key("str", "prestressed", _choice(*MODULI_MODELS), "Tangent of the prestressed pack (what a probe or a wave measures) or the spring network's stiffness without the prestress term (an idealisation)"),
    },
    "column": {
        "height": _Key("float", 20.0, _rng(0, 1e4), "Column height", "m"),
        "density": _Key("float", 2000.0, _rng(0, 1e5), "Bulk density of the soil", "kg/m^3"),
        "dim": _Key("int", 1, _choice(1, 2, 3), "Spatial dimension of the column mesh"),
        "order": _Key("int", 1, _choice(1, 2), "Finite-element order"),
        "surcharge": _Key("float", 0.0, _rng(0, 1e9, True), "Vertical surcharge on the top surface", "Pa"),
        "source_frequency": _Key("float", 20.0, _rng(0, 1e5), "Ricker source central frequency", "Hz"),
        "duration": _Key("float", 1.0, _rng(0, 1e4), "Simulated time of the wave run", "s"),
        "receivers": _Key("floats", [], _rng(0, INF), "Receiver depths below the surface source (default: 5 evenly spaced)", "m"),
        "modes": _Key("int", 4, _rng(1, 100, True, True), "Number of modal frequencies compared"),
    },
    "effects": {
        "enabled": _Key("strs", [], _choice(*EFFECTS), "Explicit list of effects to simulate"),
        "friction": _Key("float", None, _rng(0, 10, True, True), "Coulomb friction coefficient (effect 'friction')"),
        "water_table": _Key("float", None, _rng(-INF, INF), "Depth of the water table below the top (effect 'pore_pressure'); > height means dry", "m"),
        "suction": _Key("float", None, _rng(0, 1e9, True), "Matric suction s (effect 'suction')", "Pa"),
        "saturation": _Key("float", None, _rng(0, 1, True, True), "Degree of saturation S_r weighting suction (effect 'suction')"),
        "hydrate_habit": _Key("str", None, _choice(*HYDRATE_HABITS), "Habit of the hydrate put in the scene's relaxed frictional packs (effect 'hydrate'; validation.hydrate.apply_habit)"),
        "hydrate_saturation": _Key("float", None, _rng(0, MAX_HYDRATE_SATURATION, True, True), "Hydrate saturation S_h: hydrate volume over the frame's pore volume (effect 'hydrate')"),
        "strain_start": _Key("str", None, _choice(*STRAIN_STARTS), "Start of the cyclic shear (effect 'strain_dependence'): 'prepared' = the scene's frictional packs as compressed (friction mobilised); 'demobilised' = its frictionless packs with the scene's friction switched on and no spring loaded (Combe & Roux 2000)"),
        "bedrock_shear_speed": _Key("float", None, _rng(0, 1e5), "Shear-wave speed of the elastic half-space under the site (effect 'strain_dependence'; default 760)", "m/s"),
        "bedrock_density": _Key("float", None, _rng(0, 1e5), "Density of the half-space (effect 'strain_dependence'; default 2243.4 = 22 kN/m^3 / g)", "kg/m^3"),
        "bedrock_damping": _Key("float", None, _rng(0, 0.5, True), "Damping ratio of the half-space (effect 'strain_dependence'; default 0.01)"),
        "motion_pga": _Key("float", None, _rng(0, 100), "Peak acceleration of the synthetic outcrop motion (effect 'strain_dependence'; default 1.96133 = 0.2 g)", "m/s^2"),
        "motion_seed": _Key("int", None, _rng(0, 2**31 - 1, True, True), "Seed of the synthetic outcrop motion, fem.stochastic_motion (effect 'strain_dependence'; default 23)"),
    },
    "preset": {
        "name": _Key("str", "custom", (), "Preset label (quick, standard, reference or custom)"),
        "pack_size": _Key("int", 200, _rng(8, 10**6, True, True), "Number of grains of a random pack"),
        "force_tol": _Key("float", 1e-8, _rng(0, 1), "Relaxation tolerance: max unbalanced force / mean contact force"),
        "max_iterations": _Key("int", None, _rng(1, 10**9, True, True), "Relaxation iteration cap; absent: the engine's measured budget (pack.compress: max(300 000, 30 N))"),
        "probe_strain": _Key("float", 1e-7, _rng(0, 1e-2), "Strain amplitude of the strain probe"),
        "mesh_elements": _Key("int", 100, _rng(2, 10**6, True, True), "Elements along the column height"),
        "time_step": _Key("float", 0.0, _rng(0, 1, True), "Time step of the wave run; 0 = solver's stable default", "s"),
        "hydrate_pack_size": _Key("int", 200, _rng(10, 10**6, True, True), "Quartz grains of the frame of the report's hydrate habit study"),
        "hydrate_saturations": _Key("floats", [0.0, 0.1, 0.3], _rng(0, 0.6, True, True), "Hydrate saturations S_h of the report's habit study"),
        "strain_amplitudes": _Key("floats", [1e-6, 3.16e-6, 1e-5, 3.16e-5, 1e-4, 3.16e-4, 1e-3], _rng(0, 0.05, False, True), "Shear strain amplitudes of the cyclic shear, increasing (effect 'strain_dependence')"),
        "strain_cycles": _Key("int", 2, _rng(1, 100, True, True), "Cycles per amplitude; the last gives G/G_max and D (effect 'strain_dependence')"),
        "strain_steps": _Key("int", 5, _rng(1, 1000, True, True), "Strain steps per quarter cycle (effect 'strain_dependence')"),
        "site_layers": _Key("int", 4, _rng(1, 1000, True, True), "Equal layers the column is divided into for the site response (effect 'strain_dependence')"),
    },
}

_EFFECT_PARAMS = {
    "friction": ("friction",),
    "pore_pressure": ("water_table",),
    "suction": ("suction", "saturation"),
    "hydrate": ("hydrate_habit", "hydrate_saturation"),
    "strain_dependence": ("strain_start",),
}
_EFFECT_DEFAULTS = {
    "strain_dependence": {"bedrock_shear_speed": 760.0, "bedrock_density": 22e3 / STANDARD_GRAVITY,
                          "bedrock_damping": 0.01, "motion_pga": 0.2 * STANDARD_GRAVITY, "motion_seed": 23},
}
"""Effect parameters with a default when the effect is on (the site of the pystrata comparison of
docs/measurements.md: rock V_S 760 m/s, 22 kN/m^3, 1 % damping, a 0.2 g outcrop motion); like every effect
parameter they are refused when the effect is off."""


def _fail(errors: list, path: str, value: Any, allowed: str):
    """Record one error (value and what is allowed) and return the :data:`_BAD` marker."""
    errors.append(f"{path} = {value!r} is invalid; allowed: {allowed}")
    return _BAD


def _check_scalar(path: str, kind: str, value: Any, check: tuple, errors: list) -> Any:
    if kind == "str":
        if not isinstance(value, str):
            return _fail(errors, path, value, "a string")
    elif kind == "bool":
        if not isinstance(value, bool):
            return _fail(errors, path, value, "true or false")
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            return _fail(errors, path, value, "an integer")
    elif kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return _fail(errors, path, value, "a number")
        value = float(value)
        if not math.isfinite(value):
            return _fail(errors, path, value, "a finite number")
    if check and check[0] == "range":
        _, lo, hi, lo_inc, hi_inc = check
        ok = (value >= lo if lo_inc else value > lo) and (value <= hi if hi_inc else value < hi)
        if not ok:
            return _fail(errors, path, value, f"{'[' if lo_inc else '('}{lo:g}, {hi:g}{']' if hi_inc else ')'}")
    elif check and check[0] == "choice":
        if value not in check[1]:
            hint = _nearest(value, check[1]) if isinstance(value, str) else ""
            return _fail(errors, path, value, "one of " + ", ".join(repr(v) for v in check[1]) + hint)
    return value


def _check_value(path: str, key: _Key, value: Any, errors: list) -> Any:
    if key.kind == "pairs":
        if not isinstance(value, list) or not all(isinstance(v, list) and len(v) == 2 for v in value):
            return _fail(errors, path, value, "a list of [size, passing] pairs of numbers")
        out = [[_check_scalar(f"{path}[{i}][{j}]", "float", x, key.check, errors) for j, x in enumerate(v)]
               for i, v in enumerate(value)]
        return _BAD if any(x is _BAD for v in out for x in v) else out
    if key.kind in ("floats", "ints", "strs"):
        if not isinstance(value, list):
            return _fail(errors, path, value, f"a list of {'numbers' if key.kind == 'floats' else key.kind[:-1] + 's'}")
        scalar = {"floats": "float", "ints": "int", "strs": "str"}[key.kind]
        out = [_check_scalar(f"{path}[{i}]", scalar, v, key.check, errors) for i, v in enumerate(value)]
        if any(v is _BAD for v in out):
            return _BAD
        if len(set(out)) != len(out) and not path.endswith("diameters"):
            return _fail(errors, path, value, "a list without repeated entries")
        return out
    return _check_scalar(path, key.kind, value, key.check, errors)


def _read_table(data: Any, section: str, errors: list) -> dict[str, Any]:
    """The keys of one section, validated and with defaults filled; a bad value is :data:`_BAD`."""
    schema = SCHEMA[section]
    prefix = f"{section}." if section else ""
    out: dict[str, Any] = {}
    if not isinstance(data, dict):
        _fail(errors, section, data, "a table")
        return {k: _BAD for k in schema}
    for k, v in data.items():
        if k not in schema:
            if section == "" and k in SCHEMA:
                continue
            allowed = sorted(schema) + (sorted(s for s in SCHEMA if s) if section == "" else [])
            errors.append(f"{prefix}{k}: unknown key{_nearest(k, allowed)}; allowed keys are {', '.join(allowed)}")
            continue
        out[k] = _check_value(prefix + k, schema[k], v, errors)
    for k, key in schema.items():
        if k not in out:
            if key.default is REQUIRED:
                errors.append(f"{prefix}{k}: missing required key ({key.doc})")
                out[k] = _BAD
            else:
                out[k] = list(key.default) if isinstance(key.default, list) else key.default
    return out


# --------------------------------------------------------------------------------------------------
# Specs
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GrainsSpec:
    """Grain material. ``shear_modulus`` [Pa], ``poisson_ratio`` [-], ``density`` [kg/m^3] (custom only)."""

    material: str
    shear_modulus: float | None
    poisson_ratio: float | None
    density: float | None

    def grain(self):
        """The :class:`emt.Grain` this spec names."""
        import emt

        if self.material == "custom":
            return emt.Grain(self.shear_modulus, self.poisson_ratio, self.density, name="custom")
        return {"glass": emt.GLASS, "quartz": emt.QUARTZ, "hydrate": emt.HYDRATE}[self.material]


@dataclass(frozen=True)
class PackSpec:
    """The packs of a scene: sizes [m], protocols, pressures [Pa] and seeds."""

    kind: str
    diameters: tuple[float, float]
    distribution: str
    lattice: str
    lattice_cells: int
    protocols: tuple[str, ...]
    pressures: tuple[float, ...]
    held_out_pressures: tuple[float, ...]
    seeds: tuple[int, ...]
    moduli_method: str
    moduli_model: str = "prestressed"
    grading: tuple = ()

    @property
    def all_pressures(self) -> tuple[float, ...]:
        """Fit and held-out pressures, ascending [Pa]."""
        return tuple(sorted(set(self.pressures) | set(self.held_out_pressures)))


@dataclass(frozen=True)
class ColumnSpec:
    """The soil column: height [m], density [kg/m^3], surcharge [Pa], source frequency [Hz], duration [s]."""

    height: float
    density: float
    dim: int
    order: int
    surcharge: float
    source_frequency: float
    duration: float
    receivers: tuple[float, ...]
    modes: int


@dataclass(frozen=True)
class EffectsSpec:
    """The explicit list of effects and their strengths (None when the effect is off)."""

    enabled: tuple[str, ...]
    friction: float | None
    water_table: float | None
    suction: float | None
    saturation: float | None
    hydrate_habit: str | None
    hydrate_saturation: float | None
    strain_start: str | None = None
    bedrock_shear_speed: float | None = None
    bedrock_density: float | None = None
    bedrock_damping: float | None = None
    motion_pga: float | None = None
    motion_seed: int | None = None

    def __contains__(self, effect: str) -> bool:
        return effect in self.enabled


@dataclass(frozen=True)
class PresetSpec:
    """Accuracy knobs: pack size [-], force tolerance [-], probe strain [-], mesh elements [-], time step [s];
    hydrate study pack size [-] and hydrate saturations S_h [-] of the report's dissociation study."""

    name: str
    pack_size: int
    force_tol: float
    max_iterations: int | None
    probe_strain: float
    mesh_elements: int
    time_step: float
    hydrate_pack_size: int = 200
    hydrate_saturations: tuple = (0.0, 0.1, 0.3)
    strain_amplitudes: tuple = (1e-6, 3.16e-6, 1e-5, 3.16e-5, 1e-4, 3.16e-4, 1e-3)
    strain_cycles: int = 2
    strain_steps: int = 5
    site_layers: int = 4


@dataclass(frozen=True)
class Scene:
    """A validated scene. Build with :func:`load_scene` or :func:`parse_scene`."""

    name: str
    description: str
    grains: GrainsSpec
    pack: PackSpec
    column: ColumnSpec
    effects: EffectsSpec
    preset: PresetSpec
    source: str = field(default="<dict>", compare=False)

    def to_dict(self) -> dict:
        """Plain-data form (JSON/TOML friendly) that :func:`parse_scene` accepts back."""
        d = asdict(self)
        d.pop("source")
        for sec in ("grains", "effects", "column", "pack", "preset"):
            d[sec] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in d[sec].items() if v is not None}
        if d["pack"]["grading"]:  # the curve sets the sizes: diameters and distribution follow from it
            d["pack"]["grading"] = [list(v) for v in d["pack"]["grading"]]
            del d["pack"]["diameters"], d["pack"]["distribution"]
        else:
            del d["pack"]["grading"]
        return d

    @property
    def hash(self) -> str:
        """Content hash of the scene (sha256 of its canonical JSON), first 16 hex digits."""
        return scene_hash(self)

    def with_preset(self, **knobs) -> "Scene":
        """A copy with some preset knobs replaced (validated like a loaded scene)."""
        d = self.to_dict()
        d["preset"].update(knobs)
        return parse_scene(d, source=self.source)

    def replace(self, section: str, **values) -> "Scene":
        """A copy with keys of one section replaced (validated like a loaded scene)."""
        d = self.to_dict()
        if section:
            d[section].update(values)
        else:
            d.update(values)
        return parse_scene(d, source=self.source)


def scene_hash(scene: Scene) -> str:
    """Content hash of a scene's canonical JSON (sorted keys), sha256, first 16 hex digits."""
    text = json.dumps(scene.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _ok(*values) -> bool:
    """True when none of the values failed validation (cross-key checks need valid inputs)."""
    return all(v is not _BAD for v in values)


def parse_scene(data: dict, source: str = "<dict>") -> Scene:
    """Validate a scene given as plain data (a parsed TOML document) and build a :class:`Scene`.

    Raises
    ------
    SceneError
        Unknown keys, wrong types, unphysical values or inconsistent combinations, all of them in one
        error; each line names the key path, the offending value and what is allowed.
    """
    errors: list[str] = []
    top = _read_table(data, "", errors)
    sections = {}
    for sec in SCHEMA:
        if sec:
            sections[sec] = _read_table(data.get(sec, {}) if isinstance(data, dict) else {}, sec, errors)

    g = sections["grains"]
    custom_keys = ("shear_modulus", "poisson_ratio", "density")
    if g["material"] == "custom":
        for k in custom_keys:
            if g[k] is None:
                errors.append(f"grains.{k}: missing; required when grains.material = 'custom'")
    elif _ok(g["material"]):
        for k in custom_keys:
            if g[k] is not None and _ok(g[k]):
                errors.append(f"grains.{k} = {g[k]!r} is invalid; allowed only with grains.material = 'custom' "
                              f"(material {g['material']!r} fixes its moduli)")

    p = sections["pack"]
    raw_pack = data.get("pack", {}) if isinstance(data, dict) and isinstance(data.get("pack", {}), dict) else {}
    if _ok(p["grading"]) and p["grading"]:
        try:
            from pack.grading import GradingSpec

            curve = GradingSpec.from_pairs(p["grading"])
        except ValueError as exc:
            p["grading"] = _fail(errors, "pack.grading", p["grading"], f"a valid sieve curve ({exc})")
        else:
            for k in ("diameters", "distribution"):
                if k in raw_pack:
                    _fail(errors, f"pack.{k}", raw_pack[k], "absent when pack.grading is given (the curve sets the sizes)")
            if _ok(p["kind"]) and p["kind"] != "random":
                _fail(errors, "pack.grading", p["grading"], "only with pack.kind = 'random'")
            p["diameters"], p["distribution"] = [curve.sizes[0], curve.sizes[-1]], "grading"
            p["grading"] = [tuple(v) for v in curve.pairs]
    d = p["diameters"]
    if _ok(d) and (len(d) != 2 or d[0] > d[1]):
        _fail(errors, "pack.diameters", d, "two diameters [min, max] [m] with min <= max")
    elif _ok(d) and d[1] > 10 * d[0]:
        _fail(errors, "pack.diameters", d, "a size ratio max/min <= 10")
    for k in ("protocols", "pressures", "seeds"):
        if _ok(p[k]) and not p[k]:
            p[k] = _fail(errors, f"pack.{k}", p[k], "a non-empty list")
    if _ok(p["pressures"], p["held_out_pressures"]):
        clash = sorted(set(p["pressures"]) & set(p["held_out_pressures"]))
        if clash:
            _fail(errors, "pack.held_out_pressures", p["held_out_pressures"],
                  f"pressures not already in pack.pressures (repeated: {clash})")

    e = sections["effects"]
    enabled = e["enabled"]
    if _ok(enabled):
        for effect, params in _EFFECT_PARAMS.items():
            for k in params:
                if effect in enabled and e[k] is None:
                    errors.append(f"effects.{k}: missing; required because effect {effect!r} is in effects.enabled")
                if effect not in enabled and e[k] is not None and _ok(e[k]):
                    errors.append(f"effects.{k} = {e[k]!r} is invalid; allowed only when {effect!r} is in "
                                  "effects.enabled (an effect that is off takes no parameters)")
        for effect, params in _EFFECT_DEFAULTS.items():
            for k in params:
                if effect not in enabled and e[k] is not None and _ok(e[k]):
                    errors.append(f"effects.{k} = {e[k]!r} is invalid; allowed only when {effect!r} is in "
                                  "effects.enabled (an effect that is off takes no parameters)")
        if "hydrate" in enabled and _ok(p["protocols"]) and list(p["protocols"]) != ["frictional"]:
            _fail(errors, "pack.protocols", p["protocols"], "['frictional'] with effect 'hydrate' (the habits are put "
                  "in a relaxed frictional frame, validation.hydrate.apply_habit)")
        if "hydrate" in enabled and "strain_dependence" in enabled:
            _fail(errors, "effects.enabled", enabled, "'hydrate' or 'strain_dependence', not both (the cyclic shear "
                  "runs on hydrate-free packs)")
        if "strain_dependence" in enabled and "friction" not in enabled:
            _fail(errors, "effects.enabled", enabled, "'strain_dependence' needs 'friction' (Coulomb sliding in "
                  "the cyclic shear)")
        if ("strain_dependence" in enabled and e["strain_start"] == "demobilised" and _ok(p["protocols"])
                and "frictionless" not in p["protocols"]):
            _fail(errors, "effects.strain_start", e["strain_start"], "'prepared' unless 'frictionless' is in "
                  "pack.protocols (a demobilised start is a frictionless pack with friction switched on)")
        if _ok(p["protocols"]):
            if "frictional" in p["protocols"] and "friction" not in enabled:
                _fail(errors, "pack.protocols", p["protocols"], "'frictional' only when 'friction' is in effects.enabled")
            if "friction" in enabled and "frictional" not in p["protocols"]:
                _fail(errors, "effects.enabled", enabled, "'friction' only with 'frictional' in pack.protocols")
        if "geometric_stiffness" in enabled and _ok(p.get("moduli_model")) and p.get("moduli_model") == "spring-network":
            _fail(errors, "effects.enabled", enabled,
                  "'geometric_stiffness' contradicts pack.moduli_model = 'spring-network' (the prestress term is "
                  "on for 'prestressed', the default)")
        if "friction" in enabled and "tangential" not in enabled:
            _fail(errors, "effects.enabled", enabled,
                  "'friction' needs 'tangential' (Coulomb sliding acts on the Mindlin springs)")
        if "pore_pressure" in enabled and "gravity" not in enabled:
            _fail(errors, "effects.enabled", enabled, "'pore_pressure' needs 'gravity' (hydrostatic pore water)")
    if _ok(p["kind"], p["seeds"]) and p["kind"] == "lattice" and len(p["seeds"]) > 1:
        _fail(errors, "pack.seeds", p["seeds"], "a single seed for a lattice pack (it is deterministic)")

    sat = sections["preset"]["hydrate_saturations"]
    if _ok(sat) and not sat:
        _fail(errors, "preset.hydrate_saturations", sat, "a non-empty list of S_h in [0, 0.6]")
    amps = sections["preset"]["strain_amplitudes"]
    if _ok(amps) and (not amps or any(b <= a for a, b in zip(amps, amps[1:]))):
        _fail(errors, "preset.strain_amplitudes", amps, "a non-empty increasing list of amplitudes in (0, 0.05]")

    c = sections["column"]
    if _ok(c["receivers"], c["height"]):
        for i, z in enumerate(c["receivers"]):
            if z > c["height"]:
                _fail(errors, f"column.receivers[{i}]", z, f"a depth in (0, column.height = {c['height']:g}] [m]")

    if errors:
        raise SceneError(errors)
    return Scene(
        name=top["name"],
        description=top["description"],
        grains=GrainsSpec(**g),
        pack=PackSpec(
            **{k: (tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v)
               for k, v in p.items()},
        ),
        column=ColumnSpec(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in c.items()}),
        effects=EffectsSpec(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in e.items()}),
        preset=PresetSpec(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in sections["preset"].items()}),
        source=source,
    )


def scene_names() -> list[str]:
    """Names of the scenes shipped in ``validation/scenes/``."""
    root = resources.files("validation") / "scenes"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scene(path_or_name: str | Path) -> Scene:
    """Load and validate a scene from a TOML file path, or by the name of a shipped scene ("quick").

    Parameters
    ----------
    path_or_name : str or Path
        A path to a ``.toml`` file, or the name of a scene in ``validation/scenes/`` (a file of that path
        wins; a directory of that name does not hide the shipped scene).

    Raises
    ------
    SceneError
        The file is missing, is not valid TOML, or fails validation.
    """
    text_path = Path(path_or_name)
    shipped = resources.files("validation") / "scenes" / f"{path_or_name}.toml"
    if text_path.is_file():
        text, source = text_path.read_text(), str(text_path)
    elif not text_path.suffix and shipped.is_file():  # a directory of the same name does not hide it
        text, source = shipped.read_text(), f"validation/scenes/{path_or_name}.toml"
    elif text_path.is_dir():
        raise SceneError(f"scene {str(path_or_name)!r} is a directory, not a scene file; shipped scenes: "
                         f"{', '.join(scene_names())}")
    elif not text_path.suffix:
        raise SceneError(f"scene {str(path_or_name)!r} is neither a file nor a shipped scene; shipped: {', '.join(scene_names())}")
    else:
        raise SceneError(f"scene file {str(text_path)!r} does not exist")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{source}: not valid TOML ({exc})") from None
    try:
        return parse_scene(data, source=source)
    except SceneError as exc:
        raise SceneError(exc.errors, source=source) from None


# --------------------------------------------------------------------------------------------------
# Effects -> explicit kernel options
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PackOptions:
    """What the pack kernels run.

    Attributes
    ----------
    tangential : bool
        Mindlin tangential springs and grain rotations (6 dof per grain) or central forces only (3).
    friction : float or None
        Coulomb friction coefficient for the 'frictional' protocol [-]; None: no sliding law at all.
    hydrate_habit : str or None
        Habit of the hydrate put in the relaxed frictional pack (:data:`HYDRATE_HABITS`,
        :func:`validation.hydrate.apply_habit`); None: no hydrate.
    hydrate_saturation : float or None
        Hydrate saturation S_h of that pack, hydrate volume over its pore volume [-], in [0, 0.6]; None: no hydrate.
    pressure_shift : float
        Added to every confining pressure to get the effective (intergranular) pressure the pack is
        compressed to [Pa]: S_r s from Bishop's effective stress (S4 eq. 38); 0 without suction.
    force_tol, max_iterations : float, int or None
        Relaxation accuracy knobs (None: the engine's measured iteration budget).
    """

    tangential: bool
    friction: float | None
    hydrate_habit: str | None
    hydrate_saturation: float | None
    pressure_shift: float
    force_tol: float
    max_iterations: int | None

    @property
    def dof_per_grain(self) -> int:
        """Degrees of freedom per grain: 6 with rotations (tangential springs), else 3."""
        return 6 if self.tangential else 3


@dataclass(frozen=True)
class ModuliOptions:
    """What the moduli kernel runs: method, tangential stiffness, geometric (stress) stiffness, probe strain [-]."""

    method: str
    tangential: bool
    geometric_stiffness: bool
    strain: float


@dataclass(frozen=True)
class LawOptions:
    """How the elastic law is fitted: Z follows p (z_evolution) or is held at its mean."""

    z_evolution: bool


@dataclass(frozen=True)
class ColumnOptions:
    """What the column kernels run.

    Attributes
    ----------
    gravity : bool
        Self-weight: geostatic Newton solve. Off: uniform stress from the surcharge / reference, no Newton.
    water_table : float or None
        Depth of the water table [m]; None: dry column (no pore-pressure term at all).
    suction_stress : float
        S_r s added to the mean effective stress [Pa] (Bishop, S4 eq. 38); 0 without suction.
    elements, order, dim, time_step : int, int, int, float
        Discretisation knobs (time step [s]; 0 = solver default).
    """

    gravity: bool
    water_table: float | None
    suction_stress: float
    elements: int
    order: int
    dim: int
    time_step: float


@dataclass(frozen=True)
class StrainOptions:
    """What the strain-dependence stage runs (effect 'strain_dependence'; :mod:`validation.strain`).

    Attributes
    ----------
    start : str
        "prepared" (the frictional packs as compressed) or "demobilised" (the frictionless packs with friction
        switched on, no spring loaded).
    friction : float
        Coulomb coefficient of the cycles [-].
    amplitudes : tuple of float
        Shear strain amplitudes [-].
    cycles, steps : int
        Cycles per amplitude and strain steps per quarter cycle.
    layers : int
        Equal layers of the site.
    bedrock_shear_speed, bedrock_density, bedrock_damping : float
        Half-space [m/s], [kg/m^3], [-].
    motion_pga : float
        Outcrop peak acceleration [m/s^2].
    motion_seed : int
        Seed of the synthetic motion.
    """

    start: str
    friction: float
    amplitudes: tuple[float, ...]
    cycles: int
    steps: int
    layers: int
    bedrock_shear_speed: float
    bedrock_density: float
    bedrock_damping: float
    motion_pga: float
    motion_seed: int

    @property
    def protocol(self) -> str:
        """The pack protocol the start comes from ("frictional" or "frictionless")."""
        return "frictional" if self.start == "prepared" else "frictionless"


@dataclass(frozen=True)
class Options:
    """All kernel options of a scene, resolved once from its effects."""

    effects: tuple[str, ...]
    pack: PackOptions
    moduli: ModuliOptions
    law: LawOptions
    column: ColumnOptions
    strain: StrainOptions | None = None

    def to_dict(self) -> dict:
        """Plain data (for hashing and JSON)."""
        return asdict(self)


def resolve_effects(scene: Scene) -> Options:
    """Resolve a scene's effects into explicit kernel options (done once per scene).

    An effect that is off produces no option at all (None / False / 0 with nothing computed for it);
    an effect on at zero strength produces the same kernel call as the effect off wherever the physics
    makes the two identical.

    Examples
    --------
    >>> s = load_scene("quick")
    >>> o = resolve_effects(s)
    >>> o.pack.friction, o.column.gravity, o.column.water_table, o.moduli.geometric_stiffness
    (0.3, True, None, True)
    """
    e = scene.effects
    pr = scene.preset
    suction_stress = (e.saturation * e.suction) if "suction" in e else 0.0  # Bishop: S_r s (S4 eq. 38)
    strain = None
    if "strain_dependence" in e:
        site = {k: (getattr(e, k) if getattr(e, k) is not None else v)
                for k, v in _EFFECT_DEFAULTS["strain_dependence"].items()}
        strain = StrainOptions(start=e.strain_start, friction=e.friction, amplitudes=tuple(pr.strain_amplitudes),
                               cycles=pr.strain_cycles, steps=pr.strain_steps, layers=pr.site_layers,
                               bedrock_shear_speed=float(site["bedrock_shear_speed"]),
                               bedrock_density=float(site["bedrock_density"]),
                               bedrock_damping=float(site["bedrock_damping"]), motion_pga=float(site["motion_pga"]),
                               motion_seed=int(site["motion_seed"]))
    return Options(
        effects=tuple(sorted(e.enabled)),
        pack=PackOptions(
            tangential="tangential" in e,
            friction=e.friction if "friction" in e else None,
            hydrate_habit=e.hydrate_habit if "hydrate" in e else None,
            hydrate_saturation=e.hydrate_saturation if "hydrate" in e else None,
            pressure_shift=suction_stress,
            force_tol=pr.force_tol,
            max_iterations=pr.max_iterations,
        ),
        moduli=ModuliOptions(
            method=scene.pack.moduli_method,
            tangential="tangential" in e,
            geometric_stiffness=scene.pack.moduli_model == "prestressed",
            strain=pr.probe_strain,
        ),
        law=LawOptions(z_evolution="z_evolution" in e),
        column=ColumnOptions(
            gravity="gravity" in e,
            water_table=e.water_table if "pore_pressure" in e else None,
            suction_stress=suction_stress,
            elements=pr.mesh_elements,
            order=scene.column.order,
            dim=scene.column.dim,
            time_step=pr.time_step,
        ),
        strain=strain,
    )
