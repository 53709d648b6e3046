"""Laboratory comparison: wave speeds of pack-calibrated laws against published dry glass-bead and sand data.

What runs (:func:`laboratory_study`): random packs of each material (glass beads: ``emt.GLASS``, diameters
uniform in [0.9, 1.1] mm; the sand: ``emt.QUARTZ`` sampled from the ASTM C778 graded-sand curve with
``pack.random_pack(grading=...)``) are compressed to each pressure of :class:`LaboratorySpec` with the
frictional protocol (real grains are frictional; friction ``LaboratorySpec.friction`` is a chosen DEM
value, not a measured one, and nothing is tuned), their moduli are the prestressed tangent
(``pack.moduli`` default), and one ``emt.ElasticLaw`` is fitted per material. Predicted wave speeds are
``emt.wave_speeds(law(p), phi(p) rho_grain)`` (dry: density = solid fraction x grain density), inside the
law's calibrated domain (``extrapolate=True`` only to flag; every flagged point is marked).

What it is compared with (``validation/data/``, provenance per row in README.md there):

- sand, Vs: Hardin & Richart (1963) Gmax of round-grained Ottawa sand, G = 2630 (2.17 - e)^2/(1 + e)
  sigma_0^0.5 [psi] (:func:`emt.hardin_shear_modulus`), at the packs' own void ratio e and mean stress,
  inside the law's measured range (23.9-287 kPa, e in [0.3, 1.3]); Vs = sqrt(G (1 + e)/rho_grain);
- exponents n of V ~ p^n of dry sands and glass beads (P and S): Zimmer et al. (2007) abstract, over
  0.1-20 MPa; Hardin & Richart's 1/4 for the sand's Vs.

Reported: per pressure the measured and predicted speeds and their ratio measured/predicted, and the
exponents (measured against the predicted log-log slope over the same span). Domenico (1977) tables were
not reachable: no absolute glass-bead speed is compared (README.md in validation/data says so).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

__all__ = ["LaboratorySpec", "LaboratoryPack", "LaboratoryRow", "LaboratoryExponent", "LaboratoryMaterial",
           "LaboratoryResult", "laboratory_study", "read_data", "GLASS_DIAMETERS", "EXPONENT_POINTS"]

#: diameters of the glass-bead packs [m]: uniform +-10 % (a narrow spread keeps the random pack from ordering;
#: the Hertzian moduli do not depend on the absolute size)
GLASS_DIAMETERS = (0.9e-3, 1.1e-3)
#: pressures at which the law's wave speeds are sampled for a predicted exponent [-]
EXPONENT_POINTS = 16


def read_data(name: str) -> list[dict]:
    """Rows of ``validation/data/<name>`` (CSV; ``#`` lines are comments) as dicts of strings."""
    text = (resources.files("validation") / "data" / name).read_text()
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    return list(csv.DictReader(lines))


def _hardin() -> dict[str, float]:
    return {r["quantity"]: float(r["value"]) for r in read_data("hardin_richart_1963.csv")}


def c778_grading() -> tuple:
    """((size [m], passing [%]), ...) of the ASTM C778 graded sand as used (``passing_used_percent``)."""
    return tuple((float(r["size_m"]), float(r["passing_used_percent"])) for r in read_data("astm_c778_graded_sand.csv"))


@dataclass(frozen=True)
class LaboratorySpec:
    """Knobs of the laboratory study: grains per pack ``n`` [-], ``seeds``, Coulomb ``friction`` [-] of the
    frictional protocol, and the confining pressures [Pa] of the sand and glass packs."""

    n: int = 200
    seeds: tuple = (1,)
    friction: float = 0.5
    sand_pressures: tuple = (40e3, 100e3, 250e3, 1e6, 4e6, 16e6)
    glass_pressures: tuple = (1e5, 1e6, 4e6, 16e6)


@dataclass(frozen=True)
class LaboratoryPack:
    """One relaxed pack: nominal and achieved pressure [Pa], solid fraction [-], coordination [-],
    moduli [Pa], status ("ok" or why not)."""

    pressure: float
    achieved_pressure: float
    solid_fraction: float
    coordination: float
    bulk: float
    shear: float
    seed: int
    status: str


@dataclass(frozen=True)
class LaboratoryRow:
    """One pressure of the comparison: measured and predicted Vp, Vs [m/s] (NaN where a source gives none),
    ratios measured/predicted [-], the law's solid fraction and void ratio [-], and whether the law was
    evaluated outside its calibrated domain (``extrapolated``)."""

    material: str
    pressure: float
    measured_vp: float
    measured_vs: float
    predicted_vp: float
    predicted_vs: float
    ratio_vp: float
    ratio_vs: float
    solid_fraction: float
    void_ratio: float
    extrapolated: bool
    source: str


@dataclass(frozen=True)
class LaboratoryExponent:
    """Exponent n of V ~ p^n [-]: measured (from ``source``) and predicted (log-log slope of the law's speeds
    over ``pressure_range`` [Pa], the source's span within the law's domain; NaN when they do not overlap)."""

    material: str
    wave: str
    measured: float
    predicted: float
    pressure_range: tuple
    source: str


@dataclass(frozen=True)
class LaboratoryMaterial:
    """One material: its grain, the packs, the law's calibrated pressure range [Pa], and for a graded sand
    the target and pack D10, D30, D50, D60 [m], Cu [-] (``grading``, a ``pack.GradingResult`` as plain
    numbers: (name, target, pack) rows)."""

    name: str
    grain: str
    packs: tuple[LaboratoryPack, ...]
    law_pressure_range: tuple
    grading: tuple = ()
    grading_max_passing_error: float = math.nan
    law_json: str = ""


@dataclass(frozen=True)
class LaboratoryResult:
    """The laboratory comparison: spec, materials, rows (per pressure), exponents, notes, wall time [s]."""

    spec: LaboratorySpec
    materials: tuple[LaboratoryMaterial, ...]
    rows: tuple[LaboratoryRow, ...]
    exponents: tuple[LaboratoryExponent, ...]
    notes: tuple[str, ...] = ()
    wall_time: float = field(default=0.0, compare=False)


def _cases(base, spec: LaboratorySpec, grain, pressures, grading, force_tol):
    """Pack cases of one material: ``base`` (any pipeline PackCase) with every input that matters replaced."""
    from validation.scenes import ModuliOptions, PackOptions

    po = PackOptions(tangential=True, friction=float(spec.friction), hydrate_habit=None, hydrate_saturation=None,
                     pressure_shift=0.0, force_tol=force_tol, max_iterations=None)
    mo = ModuliOptions(method="linear-response", tangential=True, geometric_stiffness=True, strain=1e-7)
    diameters = (grading[0][0], grading[-1][0]) if grading else GLASS_DIAMETERS
    return [dataclasses.replace(base, grain=(grain.shear_modulus, grain.poisson_ratio, grain.density, grain.name),
                                kind="random", n=int(spec.n), diameters=tuple(diameters),
                                distribution="grading" if grading else "uniform", protocol="frictional",
                                pressure=float(p), seed=int(s), held_out=False, pack=po, moduli=mo,
                                grading=tuple(grading))
            for p in pressures for s in spec.seeds]


def _slope(p, v) -> float:
    return float(np.polyfit(np.log(p), np.log(v), 1)[0])


def _speeds(law, grain, p):
    import emt

    m = law(p, extrapolate=True)
    phi = law.solid_fraction(p)
    v = emt.wave_speeds(emt.Moduli(np.asarray(m.bulk), np.asarray(m.shear)), np.asarray(phi) * grain.density)
    return np.atleast_1d(v.p), np.atleast_1d(v.s), np.atleast_1d(phi), np.atleast_1d(m.extrapolated)


def laboratory_study(base, run_cases: Callable, spec: LaboratorySpec = LaboratorySpec(),
                     force_tol=None) -> LaboratoryResult:
    """Run the laboratory comparison (module docstring).

    ``base`` is any pipeline ``PackCase`` (its code version is kept; grains, sizes, protocol, pressures,
    seeds and options are replaced); ``run_cases(cases, stage) -> PackCaseResult list`` is the pipeline's
    sweep (cached); ``force_tol`` None: the frictional protocol's measured default [-]."""
    import emt
    import pack

    t0 = time.perf_counter()
    hr = _hardin()
    exps = read_data("velocity_exponents.csv")
    grading = c778_grading()
    notes = [f"frictional protocol, friction {spec.friction:g} (chosen, not measured), prestressed tangent moduli, "
             f"{spec.n} grains, seeds {list(spec.seeds)}"]
    materials, rows, exponents = [], [], []
    for name, grain, pressures, curve, exp_material in (
            ("glass beads", emt.GLASS, spec.glass_pressures, (), "glass beads"),
            ("sand (ASTM C778 graded, quartz)", emt.QUARTZ, spec.sand_pressures, grading, "dry sands")):
        cases = _cases(base, spec, grain, pressures, curve, force_tol)
        results = run_cases(cases, "laboratory")
        packs = tuple(LaboratoryPack(c.pressure, r.achieved_pressure, r.solid_fraction, r.coordination, r.bulk,
                                     r.shear, c.seed, r.status)
                      for c, r in zip(cases, results))
        ok = [(c, r) for c, r in zip(cases, results) if r.ok]
        if len({r.pressure for _, r in ok}) < 2:
            notes.append(f"{name}: fewer than 2 pressures converged: no law fitted")
            materials.append(LaboratoryMaterial(name, grain.name, packs, (math.nan, math.nan)))
            continue
        law = emt.ElasticLaw.fit([r.achieved_pressure for _, r in ok], [r.solid_fraction for _, r in ok],
                                 [r.coordination for _, r in ok], [r.bulk for _, r in ok],
                                 [r.shear for _, r in ok], grain=grain)
        lo, hi = law.domain.pressure
        gr, gerr = (), math.nan
        if curve:
            sizes = [2 * np.asarray(pack.random_pack(n=spec.n, grading=curve, seed=s).radii) for s in spec.seeds]
            cmp = pack.compare_grading(np.concatenate(sizes), curve)
            gr = tuple((k, float(getattr(cmp.target, k)), float(getattr(cmp.pack, k)))
                       for k in ("d10", "d30", "d50", "d60", "uniformity", "curvature"))
            gerr = cmp.max_passing_error
        materials.append(LaboratoryMaterial(name, grain.name, packs, (lo, hi), gr, gerr, law.to_json()))
        # per-pressure rows: the packs' achieved pressures (inside the law's domain by construction)
        p_rows = np.array(sorted({r.achieved_pressure for _, r in ok}))
        vp, vs, phi, flag = _speeds(law, grain, p_rows)
        for k, p in enumerate(p_rows):
            e = (1.0 - phi[k]) / phi[k]
            m_vs, src = math.nan, "no absolute laboratory speed for this material (validation/data/README.md)"
            if curve:
                inside = (hr["confining_pressure_min"] <= p <= hr["confining_pressure_max"]
                          and hr["void_ratio_min"] <= e <= hr["void_ratio_max"])
                if inside:
                    g = emt.hardin_shear_modulus(e, p, hr["coefficient"], hr["modulus_exponent"], "round",
                                                 hr["reference_pressure"])
                    m_vs = float(np.sqrt(g * (1.0 + e) / grain.density))
                    src = "Hardin & Richart 1963 Gmax (round-grained Ottawa sand) at the packs' e"
                else:
                    src = "outside Hardin & Richart's measured range (23.9-287 kPa, e 0.3-1.3)"
            rows.append(LaboratoryRow(name, float(p), math.nan, m_vs, float(vp[k]), float(vs[k]), math.nan,
                                      m_vs / float(vs[k]), float(phi[k]), float(e), bool(flag[k]), src))
        for r in exps:
            if r["material"] not in (exp_material, "Ottawa sand" if curve else ""):
                continue
            a, b = max(float(r["pressure_min_pa"]), lo), min(float(r["pressure_max_pa"]), hi)
            pred = math.nan
            if b > a:
                pp = np.geomspace(a, b, EXPONENT_POINTS)
                vpp, vss, _, _ = _speeds(law, grain, pp)
                pred = _slope(pp, vpp if r["wave"] == "P" else vss)
            exponents.append(LaboratoryExponent(name, r["wave"], float(r["exponent"]), pred,
                                                (a, b) if b > a else (math.nan, math.nan), r["citation"]))
    return LaboratoryResult(spec, tuple(materials), tuple(rows), tuple(exponents), tuple(notes),
                            time.perf_counter() - t0)
