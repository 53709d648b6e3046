"""The validation report: a self-contained HTML page (figures embedded as base64 PNG), ``results.json`` and a
short ``summary.md``, rendered from a :class:`validation.pipeline.Results` and nothing else.

The report computes nothing: every number, curve and verdict comes from the results (the pipeline's stages,
its studies and :mod:`validation.checks`), so ``emtcal report --from results.json`` renders the same page
again without running anything. Rendering the pack picture goes through
:func:`validation.render.guarded_render`.

Sections
--------
1. EMT models side by side (table + curves vs p)
2. Pack states: phi and Z vs p per protocol, every case, a rendered pack
3. Moduli from packs vs every theory; fixed-network exponent; FCC wave test
4. Calibrated law: parameters, fit residuals, held-out error
5. Columns: V_S(z), arrivals vs travel-time integral, modal frequencies
6. Accuracy costs time: error vs wall time per knob, against stated references
7. Hard cases
8. Hydrate-bearing sediments: dissociation table (S_h, p', phi, Z, K, G from packs and EMT, before/after)
9. Unsaturated sediments: V_S(z) above a water table on the drying and wetting branches (S4 eqs. 39, 40)
10. Grid blocks: a demo block grid through the ``emtcal grid`` machinery (flags, ranges, throughput)
11. Laboratory data: pack-calibrated wave speeds against published measurements
12. Strain dependence: G/G_max and D from cyclic shear next to Darendeli's, incremental response, site response
13. Summary of every check: measured value, tolerance, verdict

A section whose inputs are missing (a stage that failed, a study not run) says so and the report goes on.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import math
import json
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["Report", "make_report", "write_report", "write_results", "summary_markdown", "checks_table",
           "load_results"]

def _labels(results) -> dict:
    """Display names of the EMT models (from the EMT stage; the model keys when it did not run)."""
    return dict(results.emt.labels) if results.emt is not None else {}


@dataclass(frozen=True)
class Report:
    """Paths of the written report and its summary text."""

    html: Path
    results_json: Path
    summary_md: Path
    summary: str
    checks: tuple
    wall_time: float


# ---- primitives -----------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _img(fig, alt: str = "figure") -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    _plt().close(fig)
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}"/>'


def _img_file(path: Path, alt: str = "render") -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(Path(path).read_bytes()).decode()}"/>'


def _fmt(x) -> str:
    if isinstance(x, bool) or x is None:
        return "—" if x is None else str(x)
    if isinstance(x, (float, np.floating)):
        if not np.isfinite(x):
            return "—"
        return f"{x:.4g}"
    return str(x)


def _table(headers, rows) -> str:
    h = "".join(f"<th>{html.escape(str(x))}</th>" for x in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(_fmt(x))}</td>" for x in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _note(text: str) -> str:
    return f'<p class="note">{html.escape(text)}</p>'


def _p(text: str) -> str:
    return f"<p>{html.escape(text)}</p>"


def _checks_of(results, section: str) -> str:
    mine = [c for c in results.checks if c.section == section]
    if not mine:
        return ""
    return "<p>Checks of this section:</p>" + _table(["check", "value", "tolerance", "verdict", "detail"],
                                                      [[c.name, c.value, _tol(c), c.verdict, c.detail] for c in mine])


def _tol(c) -> str:
    return f"{c.relation} {_fmt(c.tolerance)}" if c.tolerance is not None else ""


def _why(results, stage: str, what: str) -> str:
    st = results.stage(stage)
    return f"{what}: not available ({st.message[:300] if st and st.message else ('stage ' + stage + ' not run')})."


def _study(results, name: str, what: str):
    """(the study's result, "") or (None, the reason it is missing)."""
    st = results.studies
    if st is None or name not in st.requested:
        return None, f"{what}: not run (emtcal report runs every study; --skip-studies runs none)."
    r = getattr(st, name)
    if r is None:
        return None, f"{what}: failed ({st.errors.get(name, 'no reason recorded')})."
    return r, ""


# ---- 1 EMT ---------------------------------------------------------------------------------------------------
def section_emt(results, out: Path | None = None) -> str:
    r = results.emt
    if r is None:
        return _note(_why(results, "emt", "EMT models"))
    plt = _plt()
    labels = _labels(results)
    parts = [_p(f"Grain: {r.grain} (G = {r.grain_shear_modulus:.3g} Pa, nu = {r.grain_poisson_ratio:.3g}, density = "
                f"{r.grain_density:.4g} kg/m^3); phi = {r.solid_fraction}, Z = {r.coordination} (random close packing, "
                "isostatic). Section 3 uses each pack's own phi and Z.")]
    rows = [[labels.get(k, k)] + [f"{b / 1e6:.4g} / {s / 1e6:.4g}" for b, s in zip(r.table_bulk[k], r.table_shear[k])]
            for k in r.table_bulk]
    parts.append(_table(["model (K / G in MPa)"] + [f"p = {x:.3g} Pa" for x in r.table_pressures], rows))
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for k in r.bulk:
        ax[0].loglog(r.pressures, r.bulk[k], label=labels.get(k, k))
        ax[1].loglog(r.pressures, r.shear[k], label=labels.get(k, k))
    for a, t in zip(ax, ("bulk K [Pa]", "shear G [Pa]")):
        a.set_xlabel("pressure p [Pa]")
        a.set_ylabel(t)
        a.grid(True, which="both", alpha=0.3)
    ax[0].set_title(f"EMT bulk modulus (phi = {r.solid_fraction:g}, Z = {r.coordination:g})")
    ax[1].set_title(f"EMT shear modulus (phi = {r.solid_fraction:g}, Z = {r.coordination:g})")
    ax[1].legend(fontsize=7)
    parts.append(_img(fig, "EMT moduli against pressure"))
    return "\n".join(parts) + _checks_of(results, "1 EMT")


# ---- 2 pack states -------------------------------------------------------------------------------------------
def section_packs(results, out: Path | None = None) -> str:
    if not results.packs:
        return _note(_why(results, "packs", "Pack states"))
    sw = results.sweep
    n_bad = sum(1 for c in results.packs if not c.ok)
    parts = [_p(f"{len(results.packs)} pack cases ({sw.computed} computed, {sw.cached} from the cache, scheduler "
                f"{sw.scheduler}); {n_bad} not ok (listed, not dropped).")]
    th = results.theory
    if th is not None and th.rows:
        plt = _plt()
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        for proto in dict.fromkeys(r.protocol for r in th.rows):
            rows = [r for r in th.rows if r.protocol == proto]
            ps = [r.pressure for r in rows]
            ax[0].errorbar(ps, [r.solid_fraction for r in rows], yerr=[r.solid_fraction_std for r in rows], marker="o",
                           capsize=3, label=proto)
            ax[1].errorbar(ps, [r.coordination for r in rows], yerr=[r.coordination_std for r in rows], marker="o",
                           capsize=3, label=proto)
        for a, t in zip(ax, ("solid fraction phi [-]", "coordination Z (rattlers removed) [-]")):
            a.set_xscale("log")
            a.set_xlabel("pressure p [Pa]")
            a.set_ylabel(t)
            a.grid(True, alpha=0.3)
            a.legend()
        ax[0].set_title("Pack solid fraction (mean and std over seeds)")
        ax[1].set_title("Mechanical coordination (mean and std over seeds)")
        parts.append(_img(fig, "solid fraction and coordination against pressure"))
    hydrate = any(c.hydrate_saturation is not None for c in results.packs)  # effect 'hydrate': measured S_h
    rows = [[c.protocol, c.pressure, c.seed, "held out" if c.held_out else "fit", c.status, c.achieved_pressure,
             c.solid_fraction, c.coordination, c.rattler_fraction]
            + ([c.hydrate_saturation if c.hydrate_saturation is not None else "not measured"] if hydrate else [])
            + [c.residual, c.iterations, sum(c.times.values()) if c.times else None, c.message[:80]]
            for c in results.packs]
    parts.append("<details><summary>every case</summary>" + _table(
        ["protocol", "p target [Pa]", "seed", "role", "status", "p reached [Pa]", "phi", "Z", "rattlers"]
        + (["S_h"] if hydrate else []) + ["residual", "iterations", "time [s]", "message"], rows) + "</details>")
    parts.append(_render_pack(results, out))
    return "\n".join(parts) + _checks_of(results, "2 packs")


def _render_pack(results, out: Path | None) -> str:
    from validation.render import guarded_render, render_pack

    cases = [c for c in results.packs if c.ok and c.snapshot.get("positions")]
    if not cases or out is None:
        return _note("Rendered pack: not available (no converged case with a snapshot).")
    c = cases[len(cases) // 2]
    r = guarded_render(render_pack, Path(out) / "figures" / "pack.png", c.snapshot)
    if not r.ok:
        return _note(f"Rendered pack: rendering is unavailable on this machine ({r.reason}); "
                     "install libegl1 / libgl1-mesa-dri for off-screen rendering.")
    return (_p(f"Pack {c.protocol}, p = {c.pressure:.3g} Pa, seed {c.seed}: grains coloured by contact number, the "
               "strongest 10 % of contact forces as tubes.") + _img_file(r.path, "rendered pack"))


# ---- 3 moduli vs theory --------------------------------------------------------------------------------------
def section_moduli(results, out: Path | None = None) -> str:
    th = results.theory
    if th is None or not th.rows:
        return _note(_why(results, "theory", "Moduli against theory")) + _checks_of(results, "3 moduli")
    plt = _plt()
    labels = _labels(results) | th.labels
    parts = []
    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    ax = ax.ravel()
    markers = {"frictionless": "o", "frictional": "s"}
    table = []
    for proto in dict.fromkeys(r.protocol for r in th.rows):
        rows = [r for r in th.rows if r.protocol == proto]
        pa = np.array([r.achieved_pressure for r in rows])
        K, G = np.array([r.bulk for r in rows]), np.array([r.shear for r in rows])
        Z = np.array([r.coordination for r in rows])
        mk = markers.get(proto, "^")
        ax[0].loglog(pa, K, mk, label=f"pack {proto} K", color="k", mfc="none")
        ax[1].loglog(pa, G, mk, label=f"pack {proto} G", color="k", mfc="none")
        ax[2].plot(Z, K / pa ** (1 / 3), mk + "k", mfc="none", label=f"{proto} K/p^(1/3)")
        ax[2].plot(Z, G / pa ** (1 / 3), mk + "r", mfc="none", label=f"{proto} G/p^(1/3)")
        ax[3].plot(Z, G / K, mk + "k", mfc="none", label=f"pack {proto}")
        ls = "-" if proto == "frictionless" else "--"
        for idx, k in enumerate(rows[0].model_bulk):
            lab = f"{labels.get(k, k)} ({proto} state)"
            ax[0].loglog(pa, [r.model_bulk[k] for r in rows], ls, color=f"C{idx}", lw=1, label=lab)
            ax[1].loglog(pa, [r.model_shear[k] for r in rows], ls, color=f"C{idx}", lw=1, label=lab)
        for r in rows:
            for k in sorted(r.model_bulk, key=lambda m: m != r.reference_model):  # the model set against first
                note = r.model_notes.get(k)
                table.append([proto, r.pressure, labels.get(k, k), note or r.model_bulk[k] / r.bulk,
                              note or r.model_shear[k] / r.shear])
    for idx, (k, ratio) in enumerate(th.ratio.items()):
        ax[3].plot(th.ratio_coordination, ratio, "-", color=f"C{idx}", lw=1, label=labels.get(k, k))
    titles = ("Bulk modulus: packs and EMT at their states", "Shear modulus: packs and EMT at their states",
              "Moduli scaled by p^(1/3) against Z", f"G/K against Z (EMT at phi = {th.ratio_solid_fraction:g})")
    for a, (x, y), t in zip(ax, (("p [Pa]", "K [Pa]"), ("p [Pa]", "G [Pa]"), ("Z [-]", "modulus / p^(1/3) [Pa^(2/3)]"),
                                 ("Z [-]", "G/K [-]")), titles):
        a.set_xlabel(x)
        a.set_ylabel(y)
        a.set_title(t, fontsize=10)
        a.grid(True, alpha=0.3)
        a.legend(fontsize=5)
    parts.append(_img(fig, "pack moduli against EMT"))
    habit = (" The hydrate model is the one the packs are set against, at their hydrate-free frame's phi and Z (the "
             "cement habits at the bonds' Z) and their measured S_h; the other models are of the sediment grains alone."
             if any(r.reference_model == "hydrate" for r in th.rows) else "")
    parts.append(_p("Theory / pack ratio at each pack's own mean (p, phi, Z):" + habit)
                 + _table(["protocol", "p [Pa]", "model", "K theory/pack", "G theory/pack"], table))
    parts.append(_fixed_network(results))
    parts.append(_fcc_wave(results))
    return "\n".join(parts) + _checks_of(results, "3 moduli")


def _fixed_network(results) -> str:
    r, why = _study(results, "fixed_network", "Fixed-network exponent")
    if r is None:
        return _note(why)
    return _p(f"Fixed network ({r.pack}, {r.n} grains, compressed without contact changes over p = "
              f"{min(r.pressures):.3g} to {max(r.pressures):.3g} Pa): d ln K / d ln p = {r.bulk_exponent:.4f}, "
              f"d ln G / d ln p = {r.shear_exponent:.4f} (Hertz: 1/3); converged {r.converged}, {r.wall_time:.1f} s.")


def _fcc_wave(results) -> str:
    r, why = _study(results, "fcc", "FCC wave test")
    if r is None:
        return _note(why)
    rows = [[m, s, t, abs(s / t - 1)] for m, s, t in zip(r.modes, r.dem_speed, r.theory_speed)]
    return (_p(f"FCC lattice wave test along [001] ({' x '.join(map(str, r.cells))} cells, {r.n} grains, overlap/d = "
               f"{r.overlap_ratio:g}; theory: Christoffel speed of emt.lattice_stiffness):")
            + _table(["mode", "DEM speed [m/s]", "theory [m/s]", "rel. difference"], rows))


# ---- 4 law -----------------------------------------------------------------------------------------------------
def _flatten(d, prefix=""):
    rows = []
    if isinstance(d, dict):
        for k, v in d.items():
            rows += _flatten(v, f"{prefix}{k}.")
    elif isinstance(d, list) and len(d) > 8:
        rows.append([prefix[:-1], f"[{len(d)} values]"])
    else:
        rows.append([prefix[:-1], d if not isinstance(d, list) else ", ".join(_fmt(x) for x in d)])
    return rows


def section_law(results, out: Path | None = None) -> str:
    if not results.laws:
        return _note(_why(results, "law", "Calibrated law")) + _checks_of(results, "4 law")
    plt = _plt()
    parts = []
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for lr in results.laws:
        parts.append(f"<h3>{html.escape(lr.protocol)} packs ({lr.fit_points} fit points, Z evolution "
                     f"{'on' if lr.z_evolution else 'off'})</h3>" + _table(["parameter", "value"], _flatten(json.loads(lr.law_json))))
        parts.append(_table(["quantity", "value"], [["fit residual K (rel. rms)", lr.fit_residual_bulk],
                                                    ["fit residual G (rel. rms)", lr.fit_residual_shear]] +
                            [[f"held-out p = {p:.3g} Pa: error K, G", f"{ek:+.3%}, {eg:+.3%}"] for p, ek, eg in
                             zip(lr.held_out_pressures, lr.held_out_error_bulk, lr.held_out_error_shear)]))
        ax[0].loglog(lr.curve_pressures, lr.curve_bulk, "-", label=f"law {lr.protocol}")
        ax[1].loglog(lr.curve_pressures, lr.curve_shear, "-", label=f"law {lr.protocol}")
        for c in results.packs:
            if c.protocol == lr.protocol and c.ok and np.isfinite(c.bulk):
                st = "x" if c.held_out else "o"
                ax[0].loglog(c.achieved_pressure, c.bulk, st, color="k", mfc="none")
                ax[1].loglog(c.achieved_pressure, c.shear, st, color="k", mfc="none")
    for a, t, title in zip(ax, ("K [Pa]", "G [Pa]"), ("Calibrated law: bulk modulus", "Calibrated law: shear modulus")):
        a.set_xlabel("p [Pa] (o fit, x held out)")
        a.set_ylabel(t)
        a.set_title(title)
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    parts.append(_img(fig, "calibrated law and its packs"))
    return "\n".join(parts) + _checks_of(results, "4 law")


# ---- 5 columns -------------------------------------------------------------------------------------------------
def section_columns(results, out: Path | None = None) -> str:
    if not results.columns:
        return _note(_why(results, "columns", "Columns")) + _checks_of(results, "5 columns")
    plt = _plt()
    parts = []
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    for col in results.columns:
        ax[0].plot(col.shear_speed, col.depth, label=f"V_S {col.protocol}")
        ax[0].plot(col.p_speed, col.depth, "--", label=f"V_P {col.protocol}")
        if col.arrival_times:
            ax[1].plot(col.predicted_times, col.receivers, "-", label=f"travel-time integral {col.protocol}")
            ax[1].plot(col.arrival_times, col.receivers, "o", mfc="none", label=f"simulated {col.protocol}")
        n = np.arange(1, len(col.frequencies) + 1)
        ax[2].plot(n, col.frequencies, "o", mfc="none", label=f"FEM {col.protocol}")
        ax[2].plot(n[: len(col.exact_frequencies)], col.exact_frequencies, "x", label=f"reference {col.protocol}")
        at, pt = np.array(col.arrival_times), np.array(col.predicted_times)
        parts.append(_table(["protocol", "geostatic", "Newton iterations", "modes [Hz]", "reference [Hz]", "time [s]",
                             "message"],
                            [[col.protocol, col.geostatic_method + (" (converged)" if col.converged else " (NOT converged)"),
                              col.newton_iterations, ", ".join(f"{x:.4f}" for x in col.frequencies),
                              ", ".join(f"{x:.4f}" for x in col.exact_frequencies), sum(col.times.values()),
                              col.message]]))
        if len(at):
            iv = col.interval_errors
            parts.append(_table(["receiver depth [m]", "simulated [s]", "travel-time integral [s]", "difference [ms]",
                                 "rel. difference", "interval from the previous receiver: rel. difference"],
                                [[z, a, p, 1e3 * (a - p), a / p - 1, iv[i - 1] if i else "first receiver: no interval"]
                                 for i, (z, a, p) in enumerate(zip(col.receivers, at, pt))]))
    parts.append(_p("The arrival is the time of the particle-velocity peak minus the Ricker peak time. Near the source a "
                    "finite pulse's peak leads or lags the high-frequency travel time by an offset common to every "
                    "receiver, so the check compares the travel time between consecutive receivers with the integral of "
                    "dz / V_S over the same interval."))
    ax[0].invert_yaxis()
    ax[1].invert_yaxis()
    ax[0].set_xlabel("speed [m/s]")
    ax[0].set_ylabel("depth [m]")
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("receiver depth [m]")
    ax[2].set_xlabel("mode number [-]")
    ax[2].set_ylabel("frequency [Hz]")
    ax[0].set_title("Wave speeds of the column")
    ax[1].set_title("S arrivals: simulated and travel-time integral")
    ax[2].set_title("Modal frequencies: mesh and reference")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    parts.insert(0, _img(fig, "column speeds, arrivals and modes"))
    parts.insert(1, _column_picture(results))
    return "\n".join(parts) + _checks_of(results, "5 columns")


def _column_picture(results) -> str:
    """The columns drawn to scale of depth, coloured by V_S(z), with the extrapolated depths marked."""
    plt = _plt()
    cols = results.columns
    fig, ax = plt.subplots(1, len(cols), figsize=(2.6 * len(cols) + 1.2, 6), squeeze=False)
    vmin = min(min(c.shear_speed) for c in cols)
    vmax = max(max(c.shear_speed) for c in cols)
    for a, c in zip(ax[0], cols):
        z = np.asarray(c.depth, float)
        v = np.asarray(c.shear_speed, float)
        width = 0.25 * (z.max() - z.min())
        im = a.imshow(v[:, None], extent=(0, width, z.max(), z.min()), aspect="auto", cmap="viridis", vmin=vmin,
                      vmax=vmax, interpolation="nearest")
        for top, bottom in c.extrapolated_depths:
            a.axhspan(top, bottom, xmin=0, xmax=1, facecolor="none", edgecolor="r", hatch="//", lw=0.8)
        a.plot([width * 1.02] * len(c.receivers), c.receivers, "v", color="k", ms=5, clip_on=False)
        a.set_xlim(0, width * 1.1)
        a.set_xticks([])
        a.set_xlabel(f"width [m] (not to scale; {c.geostatic_method})")
        a.set_ylabel("depth [m]")
        a.set_title(f"{c.protocol} law: V_S(z)", fontsize=10)
    fig.colorbar(im, ax=ax[0].tolist(), label="shear-wave speed V_S [m/s]")
    ext = [f"{c.protocol}: {', '.join(f'{t:.3g}-{b:.3g} m' for t, b in c.extrapolated_depths)}"
           for c in cols if c.extrapolated_depths]
    text = ("Hatched: depths where the law is evaluated outside its calibrated range (or at the confining-stress "
            "floor) — " + "; ".join(ext) + "." if ext else "The law is inside its calibrated range at every depth.")
    return _img(fig, "the columns coloured by shear-wave speed") + _p("Triangles: receivers. " + text)


# ---- 6 accuracy, 7 hard cases ----------------------------------------------------------------------------------
def _value(knob, v) -> str:
    if knob.knob in ("pack size", "mesh elements"):
        return f"{int(v)}"
    return f"{v:.1e}" if knob.knob != "time step" else f"{v * 1e3:.3g} ms"


SCATTER_MULTIPLE = 2.0
"""Errors within this many standard errors of the seed means are indistinguishable from the scatter."""
MIN_VALUE_SLOPE = 0.1
"""|d log error / d log setting| below which the error is taken not to depend on the setting."""
FLAT_TIME_RATIO = 1.5
"""A knob whose settings' wall times differ by less than this factor costs the same at every setting: its
accuracy is free, and the time fit would only measure timing noise."""


def _decade_sentence(k) -> str:
    """What one more decade of accuracy costs with this knob, from the fitted slopes (or why it cannot be said)."""
    name = f"{k.knob.capitalize()} ({k.stage})"
    exact = [p for p in k.points if p.error == 0]
    pts = [p for p in k.points if np.isfinite(p.error) and p.error > 0 and np.isfinite(p.time)]
    text = ""
    if exact:
        text = (f"{name}: at {', '.join(_value(k, p.value) for p in exact)} the result equals the reference to the "
                "last digit (error 0). ")
    if len(pts) < 2:
        return text + (f"{'' if exact else name + ': '}fewer than two settings with a measurable error, so no cost of "
                       "accuracy can be fitted; the preset's setting is already as accurate as this knob allows.")
    best = min(pts, key=lambda p: p.error)
    head = text or f"{name}: "
    scatter = [p.scatter for p in pts if np.isfinite(p.scatter)]
    if scatter and all(p.error <= SCATTER_MULTIPLE * p.scatter for p in pts if np.isfinite(p.scatter)):
        return (head + f"every error ({min(p.error for p in pts):.2e}-{max(p.error for p in pts):.2e}) is within "
                f"{SCATTER_MULTIPLE:g} standard errors of the seed means ({min(scatter):.2e}-{max(scatter):.2e}): at "
                "these settings the sample-to-sample scatter, not this knob, limits the accuracy, so more seeds (error "
                "~ seeds^-1/2: a decade costs 100 x the cases) buy accuracy where this knob cannot be measured to. "
                f"{k.note}").strip()
    if scatter:
        k = dataclasses.replace(k, note=(f"The seed means scatter by {min(scatter):.1e}-{max(scatter):.1e} (standard "
                                         f"error): differences below about {SCATTER_MULTIPLE:g} x that are not resolved. "
                                         + k.note).strip())
    times = [p.time for p in pts]
    if max(times) < FLAT_TIME_RATIO * min(times):
        if not abs(k.value_slope) >= MIN_VALUE_SLOPE:
            return (head + f"neither the time ({min(times):.3g}-{max(times):.3g} s) nor the error (best {best.error:.2e} at "
                    f"{_value(k, best.value)}) depends much on the setting: this knob neither costs nor buys accuracy "
                    f"here. {k.note}").strip()
        move = (f", and a tenth of that error needs the setting moved by a factor {10 ** (1 / abs(k.value_slope)):.3g} "
                "at about the same time")
        return (head + f"the time hardly depends on the setting ({min(times):.3g}-{max(times):.3g} s) while the error "
                f"goes as setting^{k.value_slope:.2f}: the most accurate setting ({_value(k, best.value)}, error "
                f"{best.error:.2e}) costs no more than the others{move}. {k.note}").strip()
    if not np.isfinite(k.next_decade_time):
        return (head + f"the error does not fall as the time grows (error ~ time^{k.slope:+.2f}); its best setting "
                f"({_value(k, best.value)}) gives {best.error:.2e}, so another decade of accuracy is not bought with "
                f"this knob. {k.note}").strip()
    factor = k.next_decade_time / best.time
    return (head + f"error ~ time^{k.slope:.2f} (~ setting^{k.value_slope:.2f}); from {best.error:.2e} at "
            f"{_value(k, best.value)} ({best.time:.3g} s), one more decade of accuracy (error {best.error / 10:.1e}) "
            f"costs about {factor:.3g} x the time ({k.next_decade_time:.3g} s). {k.note}").strip()


def section_accuracy(results, out: Path | None = None) -> str:
    r, why = _study(results, "accuracy", "Accuracy study")
    if r is None:
        return _note(why)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    rows, sentences = [], []
    for i, k in enumerate(r.knobs):
        shown = [p for p in k.points if np.isfinite(p.error) and p.error > 0 and np.isfinite(p.time) and p.time > 0]
        ax.loglog([p.time for p in shown], [p.error for p in shown], "o-", color=f"C{i}", label=f"{k.knob} ({k.stage})")
        for p in shown:
            ax.annotate(_value(k, p.value), (p.time, p.error), textcoords="offset points", xytext=(4, 4), fontsize=8,
                        color=f"C{i}")
        for p in k.points:
            rows.append([k.knob, _value(k, p.value), p.error, p.scatter if np.isfinite(p.scatter) else "single run",
                         p.time, p.status, k.error_of, k.reference])
        sentences.append(_decade_sentence(k))
    ax.set_xlabel("wall time of the setting [s] (compilation excluded)")
    ax.set_ylabel("relative error against the knob's reference [-]")
    ax.set_title("Accuracy costs time: error against wall time per knob")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    compiled = (f"the first runs of the {r.computed} timed cases computed now took {r.compile_time:.3g} s more than their "
                "timed second runs (compiling the kernels), excluded from every timing" if r.computed
                else "every timed case came from the cache of timed runs")
    parts = [_p(f"Each knob is varied with the others at the preset; each setting's error is taken against the stated "
                f"reference, which is not one of the settings. Timed cases run one after the other in this process, "
                f"twice, and the second run is timed: {compiled}."), _img(fig, "Pareto plot of error against time")]
    parts.append(_table(["knob", "setting", "rel. error", "seed scatter (std. error)", "wall time [s]", "status",
                         "error of", "reference"], rows))
    parts.append("<ul>" + "".join(f"<li>{html.escape(s)}</li>" for s in sentences) + "</ul>")
    return "\n".join(parts)


def section_hard(results, out: Path | None = None) -> str:
    r, why = _study(results, "hard", "Hard cases")
    if r is None:
        return _note(why)
    return _table(["case", "converged", "residual", "iterations", "time [s]", "verdict", "detail"],
                  [[h.name, h.converged, h.residual, h.iterations, h.time, h.verdict, h.detail] for h in r])


# ---- 8 hydrate, 9 unsaturated, 10 grid ---------------------------------------------------------------------------
def section_hydrate(results, out: Path | None = None) -> str:
    r, why = _study(results, "hydrate", "Hydrate study")
    if r is None:
        return _note(why) + _checks_of(results, "8 hydrate")
    from validation.hydrate import MALLIK_P_SPEED

    parts = [_p(f"A frictional quartz frame of {r.n} grains (mu = {r.friction:g}, seed {r.seed}) relaxed at p' = "
                f"{r.effective_pressure / 1e6:.3g} MPa holds methane hydrate in three habits (validation.hydrate."
                f"habit_studies): pore-filling (in the pore fluid: the frame is unchanged, the fluid stiffens), "
                f"load-bearing (hydrate spheres in the largest pores, pressing on the grains) and cementing (cement "
                f"bonds at the contacts, pack.form_bonds, which break at the hydrate's strength). On dissociation the "
                f"hydrate goes, the pore pressure rises by {r.pore_pressure_rise / 1e6:.3g} MPa and the frame "
                f"re-relaxes at p' = {(r.effective_pressure - r.pore_pressure_rise) / 1e6:.3g} MPa. K, G: drained "
                f"(linear response); K_sat, V_P: Gassmann with water (pore-filling: the hydrate-water Reuss fill). "
                f"EMT: emt.hydrate_moduli of the habit at the frame's own p', phi, Z (cement: the bonds' Z). "
                f"Study wall time {r.wall_time:.1f} s.")]
    hdr = ["S_h", "S_h meas.", "phi", "phi frame", "Z", "bonds", "K [MPa]", "G [MPa]", "K sat [MPa]", "V_P [m/s]",
           "K EMT [MPa]", "G EMT [MPa]", "phi after", "Z after", "K after [MPa]", "G after [MPa]", "V_P after [m/s]",
           "converged", "note"]
    for h in r.habits:
        parts.append(_p(f"{h.habit}:"))
        parts.append(_table(hdr, [[x.saturation, x.saturation_measured, x.solid_fraction, x.frame_solid_fraction,
                                   x.coordination, x.bonds, x.bulk / 1e6, x.shear / 1e6, x.bulk_saturated / 1e6,
                                   x.p_speed, x.emt_bulk / 1e6, x.emt_shear / 1e6, x.solid_fraction_dissociated,
                                   x.coordination_dissociated, x.bulk_dissociated / 1e6, x.shear_dissociated / 1e6,
                                   x.p_speed_dissociated, x.converged, x.message[:120]] for x in h.rows]))
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for i, h in enumerate(r.habits):
        sh = [x.saturation for x in h.rows]
        col = f"C{i}"
        for a, key, emt_key in ((ax[0], "shear", "emt_shear"), (ax[1], "bulk", "emt_bulk")):
            a.semilogy(sh, [getattr(x, key) / 1e6 for x in h.rows], "o-", color=col, label=f"{h.habit} pack")
            a.semilogy(sh, [getattr(x, key + "_dissociated") / 1e6 for x in h.rows], "s--", color=col,
                       label=f"{h.habit} after dissociation")
            a.semilogy(sh, [getattr(x, emt_key) / 1e6 for x in h.rows], ":", color=col, label=f"{h.habit} EMT")
        ax[2].plot(sh, [x.p_speed / 1e3 for x in h.rows], "o-", color=col, label=f"{h.habit} pack (Gassmann)")
        ax[2].plot(sh, [x.p_speed_dissociated / 1e3 for x in h.rows], "s--", color=col,
                   label=f"{h.habit} after dissociation")
    ax[2].plot([s for s, _v in MALLIK_P_SPEED], [v / 1e3 for _s, v in MALLIK_P_SPEED], "k*", ms=10,
               label="Mallik 2L-38 well log (field trend, higher effective stress)")
    for a, what in zip(ax, ("Drained shear modulus G [MPa]", "Drained bulk modulus K [MPa]",
                            "P-wave speed, water-saturated [km/s]")):
        a.set_xlabel("hydrate saturation S_h [-]")
        a.set_ylabel(what)
        a.set_title(what.split(",")[0].split(" [")[0] + " against S_h")
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=6)
    parts.insert(1, _img(fig, "hydrate habits: moduli and P-wave speed against hydrate saturation"))
    parts.append(_p("Laboratory and field trends to read the figure against: hydrate that cements contacts stiffens a "
                    "sand strongly at small S_h (Priest, Rees & Clayton 2009, J. Geophys. Res. 114, B11205, "
                    "'excess-gas' specimens); pore-filling hydrate barely changes the frame below S_h ~ 0.4 (same "
                    "source); the Mallik 2L-38 log (Waite et al. 2009, Rev. Geophys. 47, RG4003) rises from V_P ~ "
                    "2.2 km/s without hydrate to 2.7 at S_h 0.3 and 3.3 at 0.6, at an effective stress about ten "
                    "times the study's."))
    return "\n".join(parts) + _checks_of(results, "8 hydrate")


def section_unsaturated(results, out: Path | None = None) -> str:
    r, why = _study(results, "unsaturated", "Unsaturated study")
    if r is None:
        return _note(why) + _checks_of(results, "9 unsaturated")
    H = {k: i for i, k in enumerate(r.header)}
    rows = np.array(r.rows, float)
    z = rows[:, H["depth_m"]]
    zw = r.water_table_depth
    vd, vw = rows[:, H["s_speed_drying_m_s"]], rows[:, H["s_speed_wetting_m_s"]]
    stiffer = np.array(r.wetting_stiffer, bool) & (z < zw)
    gain = vw - vd
    k = int(np.argmax(gain))
    parts = [_p(f"Sand column (grain {r.grain}, D50 = {r.diameter * 1e3:.3g} mm, phi = {r.solid_fraction}, K_0 = "
                f"{r.earth_pressure_coefficient}, height {r.height} m) with a water table at z_w = {zw} m; suction "
                f"s = rho_w g (z_w - z) above it; S_r from the drying or wetting van Genuchten branch; intergranular "
                f"stress p* of S4 eq. 39 (p*_m = {r.meniscus_stress / 1e3:.3g} kPa), G of S4 eq. 40 ({r.model}), "
                f"V_S = sqrt(G / rho) (S4 eq. 11). The wetting branch is stiffer at {int(stiffer.sum())} of "
                f"{int((z < zw).sum())} depth samples above the table; largest gain {gain[k]:.3g} m/s "
                f"({100 * gain[k] / vd[k]:.3g} %) at z = {z[k]:.3g} m (s = {rows[k, H['suction_pa']] / 1e3:.3g} kPa).")]
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    ax[0].plot(vd, z, "-", label="drying")
    ax[0].plot(vw, z, "--", label="wetting")
    if stiffer.any():
        ax[0].plot(vw[stiffer], z[stiffer], ".", color="C2", ms=3, label="wetting stiffer")
    ax[1].plot(rows[:, H["saturation_drying"]], z, "-", label="drying")
    ax[1].plot(rows[:, H["saturation_wetting"]], z, "--", label="wetting")
    for a in ax[:2]:
        a.axhline(zw, color="b", lw=0.8, label="water table")
        a.invert_yaxis()
        a.set_ylabel("depth z [m]")
    ax[0].set_xlabel("V_S [m/s]")
    ax[1].set_xlabel("degree of saturation S_r [-]")
    s_k = np.array(r.suction) / 1e3
    ax[2].plot(s_k, np.array(r.shear_drying) / 1e6, "-", color="C0", label="drying, eq. 39")
    ax[2].plot(s_k, np.array(r.shear_wetting) / 1e6, "--", color="C0", label="wetting, eq. 39")
    ax[2].plot(s_k, np.array(r.bishop_drying) / 1e6, "-", color="C1", label="drying, Bishop eq. 38")
    ax[2].plot(s_k, np.array(r.bishop_wetting) / 1e6, "--", color="C1", label="wetting, Bishop eq. 38")
    ax[2].set_xlabel(f"suction s [kPa] (net stress {r.net_stress / 1e3:.3g} kPa)")
    ax[2].set_ylabel("G [MPa]")
    ax[0].set_title("Shear-wave speed above the water table")
    ax[1].set_title("Degree of saturation")
    ax[2].set_title("G on a drying-wetting loop")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    parts.append(_img(fig, "unsaturated column"))
    step = max(1, len(rows) // 15)
    sel = list(range(0, len(rows), step))
    if len(rows) - 1 not in sel:
        sel.append(len(rows) - 1)
    parts.append(_table(["z [m]", "s [kPa]", "S_r drying", "S_r wetting", "p* drying [kPa]", "p* wetting [kPa]",
                         "V_S drying [m/s]", "V_S wetting [m/s]", "wetting stiffer"],
                        [[rows[i, 0], rows[i, 1] / 1e3, rows[i, 2], rows[i, 3], rows[i, 4] / 1e3, rows[i, 5] / 1e3,
                          rows[i, 6], rows[i, 7], bool(r.wetting_stiffer[i])] for i in sel]))
    return "\n".join(parts) + _checks_of(results, "9 unsaturated")


def section_grid(results, out: Path | None = None) -> str:
    r, why = _study(results, "grid", "Grid study")
    if r is None:
        return _note(why) + _checks_of(results, "10 grid")
    fc = r.flag_counts
    lo, hi = r.pressure_range
    parts = [_p(f"A layered block grid ({' x '.join(map(str, r.shape))} = {r.n_cells} hexahedra, written with "
                f"validation.grid.create_grid and evaluated by run_grid, the emtcal grid driver) with hydrostatic pore "
                f"pressure and mean total stress p = u + (1 + 2 K_0)/3 (rho_b - rho_w) g z; its depth span makes "
                f"p' = p - u run from {r.effective_stress[0]:.3g} to {r.effective_stress[1]:.3g} Pa, across the "
                f"{r.law}'s calibrated range [{lo:.3g}, {hi:.3g}] Pa. Files: "
                f"{', '.join(Path(f).name for f in r.files)} (in {Path(r.files[0]).parent}).")]
    parts.append(_table(["quantity", "value"], [
        ["cells", r.n_cells], *[[f"flag {k}", v] for k, v in fc.items()],
        ["expected outside [p_min, p_max] (computed independently)", r.expected_flagged],
        ["K range, unflagged [MPa]", f"{r.bulk_modulus[0] / 1e6:.4g} - {r.bulk_modulus[1] / 1e6:.4g}"],
        ["G range, unflagged [MPa]", f"{r.shear_modulus[0] / 1e6:.4g} - {r.shear_modulus[1] / 1e6:.4g}"],
        ["V_S range, unflagged [m/s]", f"{r.s_speed[0]:.4g} - {r.s_speed[1]:.4g}"],
        ["wall time, read to write [s]", r.wall_time],
        [f"throughput of the file run [cells/s] ({r.n_cells} cells: I/O and set-up dominate)", r.cells_per_second],
        [f"throughput in memory, {r.throughput_cells} cells (evaluate_cells, threaded Dask) [cells/s]",
         r.throughput_cells_per_second],
        ["wall time of the in-memory run [s]", r.throughput_wall_time]]))
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    depth, peff, vs = np.array(r.depth), np.array(r.cell_effective_stress), np.array(r.cell_s_speed)
    flag = np.array(r.cell_flag) != 0
    ax[0].semilogx(peff[~flag], depth[~flag], "o", ms=3, mfc="none", label="evaluated")
    ax[0].semilogx(peff[flag], depth[flag], "x", color="C3", ms=4, label="flagged (NaN moduli)")
    for x in (lo, hi):
        ax[0].axvline(x, color="k", lw=0.8)
    ax[0].set_xlabel("effective stress p' [Pa] (lines: calibrated range)")
    ax[1].plot(vs[~flag], depth[~flag], "o", ms=3, mfc="none", label="V_S of evaluated cells")
    ax[1].set_xlabel("V_S [m/s]")
    ax[0].set_title("Grid cells: effective stress and flags")
    ax[1].set_title("Grid cells: shear-wave speed")
    for a in ax:
        a.invert_yaxis()
        a.set_ylabel("cell centre depth [m]")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    parts.insert(1, _img(fig, "grid blocks"))
    return "\n".join(parts) + _checks_of(results, "10 grid")


def section_laboratory(results, out: Path | None = None) -> str:
    r, why = _study(results, "laboratory", "Laboratory comparison")
    if r is None:
        return _note(why)
    sp = r.spec
    parts = [_p(f"Pack-calibrated wave speeds of dry glass beads (emt.GLASS) and of a sand (emt.QUARTZ, ASTM C778 "
                f"graded-sand curve) against published laboratory data (validation/data/, provenance per row). "
                f"{'; '.join(r.notes)}. One emt.ElasticLaw per material is fitted to its packs; predicted speeds are "
                f"emt.wave_speeds(law(p), phi(p) x grain density), evaluated at the packs' pressures (inside the law's "
                f"domain). Sand Vs 'measured': Hardin & Richart (1963) Gmax of round-grained Ottawa sand at the packs' "
                f"void ratio, inside its measured range (23.9–287 kPa); exponents of V ~ p^n: Zimmer et al. (2007) "
                f"abstract. Domenico (1977) tables were not reachable, so no absolute glass-bead or Vp measurement is "
                f"compared (— in the table). Ratios are measured/predicted; nothing is tuned. Study wall time "
                f"{r.wall_time:.1f} s.")]
    parts.append(_table(["material", "p [kPa]", "Vp measured [m/s]", "Vp predicted [m/s]", "Vs measured [m/s]",
                         "Vs predicted [m/s]", "Vs measured / predicted", "phi", "e", "extrapolated", "measured from"],
                        [[x.material, x.pressure / 1e3, x.measured_vp, x.predicted_vp, x.measured_vs, x.predicted_vs,
                          x.ratio_vs, x.solid_fraction, x.void_ratio, x.extrapolated, x.source] for x in r.rows]))
    parts.append(_table(["material", "wave", "exponent n measured", "n predicted", "over p [kPa]", "source"],
                        [[e.material, e.wave, e.measured, e.predicted,
                          f"{_fmt((e.pressure_range[0] or math.nan) / 1e3)}–{_fmt((e.pressure_range[1] or math.nan) / 1e3)}",
                          e.source] for e in r.exponents]))
    for m in r.materials:
        if m.grading:
            names = {"d10": "D10 [mm]", "d30": "D30 [mm]", "d50": "D50 [mm]", "d60": "D60 [mm]",
                     "uniformity": "Cu [-]", "curvature": "Cc [-]"}
            scale = {"uniformity": 1.0, "curvature": 1.0}
            parts.append(_p(f"Grading of the {m.name} packs (pack.random_pack(grading=...), {sp.n} grains per pack, "
                            f"seeds {list(sp.seeds)} pooled): largest difference in percent passing from the target "
                            f"{_fmt(m.grading_max_passing_error)} points."))
            parts.append(_table(["index", "target", "pack"],
                                [[names[k], t * scale.get(k, 1e3), p * scale.get(k, 1e3)] for k, t, p in m.grading]))
        bad = [p for p in m.packs if p.status != "ok"]
        if bad:
            parts.append(_note(f"{m.name}: {len(bad)} of {len(m.packs)} packs not used: "
                               + "; ".join(f"p = {p.pressure:g} Pa: {p.status}" for p in bad)))
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for i, name in enumerate(dict.fromkeys(x.material for x in r.rows)):
        rows = [x for x in r.rows if x.material == name]
        p = np.array([x.pressure for x in rows]) / 1e6
        ax[0].loglog(p, [x.predicted_vp for x in rows], "o-", color=f"C{2 * i}", label=f"{name}: Vp predicted")
        ax[0].loglog(p, [x.predicted_vs for x in rows], "s-", color=f"C{2 * i + 1}", label=f"{name}: Vs predicted")
        meas = [(q, x.measured_vs, x.ratio_vs) for q, x in zip(p, rows) if np.isfinite(x.measured_vs)]
        if meas:
            ax[0].loglog([m[0] for m in meas], [m[1] for m in meas], "k^--", label=f"{name}: Vs Hardin & Richart 1963")
            ax[1].semilogx([m[0] for m in meas], [m[2] for m in meas], "k^-", label=f"{name}: Vs")
    ax[0].set_xlabel("mean stress p [MPa]")
    ax[0].set_ylabel("wave speed [m/s]")
    ax[0].set_title("Dry wave speeds: pack-calibrated law and laboratory")
    ax[1].axhline(1.0, color="0.5", lw=0.8)
    ax[1].set_xlabel("mean stress p [MPa]")
    ax[1].set_ylabel("measured / predicted [-]")
    ax[1].set_title("Ratio measured / predicted")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)
    parts.insert(1, _img(fig, "laboratory comparison of wave speeds"))
    return "\n".join(parts)


def _label(axes, labels) -> None:
    """Axis labels and titles, (x label, y label, title) per axis; a grid and a legend on each."""
    for a, (x, y, title) in zip(axes, labels):
        a.set_xlabel(x)
        a.set_ylabel(y)
        a.set_title(title)
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=7)


def section_strain(results, out: Path | None = None) -> str:
    """12: G/G_max and D from cyclic shear of the packs next to Darendeli's, the incremental response and the
    site response with each curve set (validation.strain)."""
    if "strain_dependence" not in results.effects:
        return _note("Strain dependence: not run (the scene does not list effect 'strain_dependence').")
    r = results.strain
    if r is None:
        return _note(_why(results, "strain", "Strain dependence")) + _checks_of(results, "12 strain")
    start = ("the frictional packs as compressed (friction mobilised)" if r.start == "prepared" else
             "the frictionless packs with friction switched on and no spring loaded (Combe & Roux 2000's device)")
    parts = [_p(f"Strain-controlled quasi-static simple shear (pack.cyclic_shear, {r.control}, {r.cycles} cycles, "
                f"{r.steps} steps per quarter; mu = {r.friction:g}) of {r.pack_size}-grain packs (seed {r.seed}) at "
                f"each fit pressure. Start: {start}. G/G_max = secant of the last cycle over the pack's "
                f"linear-response C_55; D = W_D / (4 pi W_S) from the loop area (Kramer 1996, eqs. 5.6-5.7). "
                f"Darendeli (2001): PI 0, OCR 1, 1 Hz, 10 cycles at the pack's mean stress. Stage wall time "
                f"{r.wall_time:.1f} s.")]
    rows = []
    for c in r.curves:
        for k, g in enumerate(c.amplitudes):
            rows.append([c.pressure / 1e3, g, c.modulus_reduction[k], c.darendeli_modulus_reduction[k], c.damping[k],
                         c.darendeli_damping[k], c.sliding_fraction[k], c.contacts_lost[k]])
    parts.append(_table(["p [kPa]", "gamma_a [-]", "G/G_max DEM", "G/G_max Darendeli", "D DEM", "D Darendeli",
                         "sliding fraction", "contacts lost"], rows))
    parts.append(_table(["p [kPa]", "mean stress [kPa]", "phi", "Z", "G_max [MPa]", "start sliding fraction",
                         "fitted gamma_ref [-]", "fitted curvature", "Darendeli gamma_ref [-]", "fit rms G/G_max",
                         "fit rms D", "converged", "FIRE steps", "time [s]", "message"],
                        [[c.pressure / 1e3, c.mean_stress / 1e3, c.solid_fraction, c.coordination, c.linear_shear / 1e6,
                          c.start_sliding_fraction, c.fit_reference_strain, c.fit_curvature,
                          c.darendeli_reference_strain, c.fit_modulus_reduction_rms, c.fit_damping_rms, c.converged,
                          c.iterations, c.wall_time, c.message] for c in r.curves]))
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(12, 4))
    for i, c in enumerate(r.curves):
        lab = f"{c.pressure / 1e3:g} kPa"
        ax[0].semilogx(c.amplitudes, c.modulus_reduction, "o-", color=f"C{i}", label=f"DEM {lab}")
        ax[0].semilogx(c.amplitudes, c.darendeli_modulus_reduction, "--", color=f"C{i}", label=f"Darendeli {lab}")
        ax[1].semilogx(c.amplitudes, c.damping, "o-", color=f"C{i}", label=f"DEM {lab}")
        ax[1].semilogx(c.amplitudes, c.darendeli_damping, "--", color=f"C{i}", label=f"Darendeli {lab}")
    _label(ax, [("shear strain amplitude gamma_a [-]", "G/G_max [-]",
                 "Modulus reduction: cyclic shear of packs vs Darendeli"),
                ("shear strain amplitude gamma_a [-]", "damping ratio D [-]",
                 "Hysteretic damping: cyclic shear of packs vs Darendeli")])
    parts.insert(1, _img(fig, "modulus reduction and damping curves"))
    inc = r.incremental
    if inc is not None:
        limit = (f"the elastic domain ends at Delta/p = {_fmt(inc.elastic_limit_amplitude)}, strain "
                 f"{_fmt(inc.elastic_limit_strain)}" if inc.elastic_limit_status == "found" else
                 "the elastic domain ends below the smallest probe" if inc.elastic_limit_status == "below-range" else
                 "the elastic domain extends beyond the largest probe")
        parts.append(_p(f"Incremental response (pack.incremental_response; seeds 001, 002) of the {inc.pressure / 1e3:g} "
                        f"kPa pack: load-unload stress probes Delta (cos theta, sin theta) in (dp, dq), "
                        f"{len(inc.directions)} directions; the strain left after unloading is the irreversible part. "
                        f"Where the irreversible share reaches {inc.threshold:g} of the total, {limit}. Start sliding "
                        f"fraction {_fmt(inc.start_sliding_fraction)}; converged {inc.converged}; "
                        f"{inc.wall_time:.1f} s."))
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
        tot, irr = np.asarray(inc.strain, float), np.asarray(inc.irreversible, float)
        close = lambda a: np.vstack([a, a[:1]])  # noqa: E731  (a closed envelope)
        for k in range(max(0, len(inc.amplitudes) - 3), len(inc.amplitudes)):
            ax[0].plot(*close(tot[k]).T, "-", color=f"C{k}", label=f"strain envelope, Delta/p = {inc.amplitudes[k]:g}")
            ax[0].plot(*close(irr[k]).T, ":", color=f"C{k}", label=f"irreversible envelope, Delta/p = {inc.amplitudes[k]:g}")
        ax[1].loglog(inc.max_strain, np.maximum(inc.irreversible_share, 1e-12), "o-", label="pack")
        ax[1].axhline(inc.threshold, color="0.5", ls="--", label=f"threshold {inc.threshold:g}")
        _label(ax, [("volumetric strain d eps_v [-] (compression positive)", "deviatoric strain d eps_q [-]",
                     "Response envelopes of stress probes in the (p, q) plane"),
                    ("largest total strain of the probes |d eps| [-]",
                     "irreversible share max |d eps_p| / |d eps| [-]", "Where the elastic domain ends")])
        parts.append(_img(fig, "incremental response envelopes"))
    if r.site_message:
        parts.append(_note(f"Site response: not run ({r.site_message})."))
    if r.sites:
        parts.append(_p(f"Site response (fem.site_response, equivalent-linear, strain ratio 0.65): the {r.protocol} law's "
                        f"column in {len(r.layers)} layers over a half-space (V_S {r.bedrock_shear_speed:g} m/s, "
                        f"{r.bedrock_density:.4g} kg/m^3, D {r.bedrock_damping:g}); outcrop motion "
                        f"fem.stochastic_motion(PGA {r.motion_pga:.4g} m/s^2, seed {r.motion_seed}). Each layer takes "
                        f"V_S and the mean stress of the column at its mid-depth (G_max from the calibrated law), the "
                        f"DEM curve at its mean stress (fitted parameters interpolated in log p between the bracketing "
                        f"pressures; outside them the nearest curve, marked), or Darendeli's at its mean stress."))
        by = {x.label: x for x in r.sites}
        dem, dar = by.get("DEM"), by.get("Darendeli")
        parts.append(_table(["layer [m]", "mean stress [kPa]", "V_S [m/s]", "DEM gamma_ref [-]", "DEM curvature",
                             "outside the fitted pressures", "strain DEM", "strain Darendeli", "G/G_max DEM",
                             "G/G_max Darendeli", "D DEM", "D Darendeli", "DEM curve extrapolated in strain"],
                            [[f"{x.top:g}-{x.bottom:g}", x.mean_stress / 1e3, x.shear_speed, x.reference_strain,
                              x.curvature, x.curve_outside, dem.max_strain[k], dar.max_strain[k],
                              dem.modulus_reduction[k], dar.modulus_reduction[k], dem.damping[k], dar.damping[k],
                              dem.curve_extrapolated[k]] for k, x in enumerate(r.layers)]))
        parts.append(_table(["curves", "surface PGA [m/s^2]", "first peak of |H| [Hz]", "converged", "iterations",
                             "time [s]", "message"],
                            [[x.label, x.surface_pga, x.peak_frequency, x.converged, x.iterations, x.wall_time,
                              x.message] for x in r.sites]))
        fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
        mid = [0.5 * (x.top + x.bottom) for x in r.layers]
        for i, x in enumerate(r.sites):
            ax[0].semilogx(x.max_strain, mid, "o-", color=f"C{i}", label=f"{x.label}: peak strain")
            ax[1].plot(x.frequencies, x.transfer, color=f"C{i}", label=x.label)
            ax[2].loglog(x.periods, x.spectrum, color=f"C{i}", label=f"surface, {x.label} curves")
        ax[2].loglog(r.sites[0].periods, r.input_spectrum, "k--", label="outcrop input")
        ax[0].invert_yaxis()
        _label(ax, [("peak shear strain [-]", "depth of the layer's middle [m]", "Peak strain per layer"),
                    ("frequency [Hz]", "|H(f)| surface / outcrop [-]", "Transfer function (strain-compatible)"),
                    ("period [s]", "pseudo-acceleration, 5 % damping [m/s^2]", "Response spectra of the surface motion")])
        parts.append(_img(fig, "site response with DEM and Darendeli curves"))
    return "\n".join(parts) + _checks_of(results, "12 strain")


def _pct(x) -> str:
    return f"{100 * x:.2g} %" if x is not None and np.isfinite(x) else "not computed"


def section_summary_top(results, out: Path | None = None) -> str:
    """What was calibrated, the law in one line, the headline comparisons, the checks, what was extrapolated."""
    sc = results.scene
    sp = sc.pack
    items = []
    n = sc.preset.pack_size if sp.kind == "random" else "lattice"
    items.append(f"Calibrated: a continuum elastic law of {sc.grains.material} grains from "
                 f"{' and '.join(sp.protocols)} packs of {n} grains at {len(sp.pressures)} pressures "
                 f"({min(sp.pressures):.3g}-{max(sp.pressures):.3g} Pa; {len(sp.held_out_pressures)} more held out), "
                 f"seeds {list(sp.seeds)}, effects {', '.join(results.effects) or 'none'} (preset {sc.preset.name}).")
    for lr in results.laws:
        items.append(f"Law ({lr.protocol} packs): K = {lr.reference_bulk / 1e6:.4g} MPa (p / {lr.reference_pressure / 1e3:.3g} "
                     f"kPa)^{lr.bulk_exponent:.3f}, G = {lr.reference_shear / 1e6:.4g} MPa (p / "
                     f"{lr.reference_pressure / 1e3:.3g} kPa)^{lr.shear_exponent:.3f} over its calibrated range "
                     f"{lr.pressure_range[0]:.3g}-{lr.pressure_range[1]:.3g} Pa (power-law view of emt.ElasticLaw with "
                     f"Z(p), phi(p); fit residual {_pct(max(lr.fit_residual_bulk, lr.fit_residual_shear))}, held-out error "
                     f"{_pct(max([abs(x) for x in lr.held_out_error_bulk + lr.held_out_error_shear], default=None))}).")
    th = results.theory
    if th is not None and th.rows:
        for proto in dict.fromkeys(r.protocol for r in th.rows):
            rows = [r for r in th.rows if r.protocol == proto]
            ref = rows[0].reference_model
            gk = [r.model_shear[ref] / r.shear for r in rows]
            kk = [r.model_bulk[ref] / r.bulk for r in rows]
            ratios = f"EMT / pack K = {min(kk):.3g}-{max(kk):.3g}, G = {min(gk):.3g}-{max(gk):.3g}"
            if ref == "hertz_mindlin":
                items.append(f"{proto.capitalize()} packs against affine Hertz–Mindlin EMT at their own (p, phi, Z): "
                             + ratios + (" (relaxation softens the packs below the affine bound)."
                                         if min(kk + gk) > 1 else "."))
            else:
                items.append(f"{proto.capitalize()} packs against the EMT of {th.labels.get(ref, ref)}, at their own "
                             f"state: {ratios}.")
    for c in results.columns:
        arrival = next((x for x in results.checks if x.section == "5 columns" and x.name.startswith(c.protocol + ": arrivals")), None)
        modal = next((x for x in results.checks if x.section == "5 columns" and x.name.startswith(c.protocol + ": modal")), None)
        items.append(f"Column ({c.protocol} law, {sc.column.height:g} m): V_S {min(c.shear_speed):.3g}-{max(c.shear_speed):.3g} "
                     f"m/s; simulated S travel times between receivers within {_pct(arrival.value if arrival else None)} of "
                     f"the travel-time integral; modal frequencies within {_pct(modal.value if modal else None)} of a 4x finer "
                     "quadratic mesh.")
    n_pass = sum(c.passed is True for c in results.checks)
    failed = [c for c in results.checks if c.passed is False]
    na = [c for c in results.checks if c.passed is None]
    items.append(f"Checks: {n_pass} of {len(results.checks)} pass" + (
        "; FAIL: " + "; ".join(f"{c.section} {c.name} = {_fmt(c.value)} ({_tol(c)})" for c in failed) if failed else "")
        + (f"; {len(na)} not evaluated: " + "; ".join(f"{c.name} ({c.detail[:80]})" for c in na) if na else "") + ".")
    ext = [f"the {c.protocol} column at {', '.join(f'{t:.3g}-{b:.3g} m' for t, b in c.extrapolated_depths)}"
           for c in results.columns if c.extrapolated_depths]
    grid = results.studies.grid if results.studies is not None else None
    if grid is not None:
        ext.append(f"{grid.flag_counts.get('flagged', 0)} of {grid.n_cells} demo grid cells outside the calibrated range "
                   "(flagged, no moduli given)")
    items.append("Outside the calibrated range: " + ("; ".join(ext) if ext else "nothing") + ".")
    return "<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in items) + "</ul>"


def checks_table(checks) -> list[list]:
    """Rows (section, check, value, tolerance, verdict, detail) of the summary table."""
    return [[c.section, c.name, c.value, _tol(c), c.verdict, c.detail] for c in checks]


def _provenance(results, out: Path | None = None) -> str:
    """Scene, hashes, seeds, versions and the stages with their wall times."""
    scene = results.scene
    prov = _table(["item", "value"], [["scene", f"{scene.name} ({scene.source})"], ["scene hash", results.scene_hash],
                                      ["code hash", results.code], ["effects", ", ".join(results.effects)],
                                      ["seeds", str(list(results.seeds))], ["run wall time [s]", results.wall_time]] +
                  [[k, v] for k, v in results.versions.items()])
    stages = _table(["stage", "status", "time [s]", "message"],
                    [[s.name, s.status, s.wall_time, s.message[:300]] for s in results.stages])
    return prov + "<h3>Stages</h3>" + stages


def section_summary(results, out: Path | None = None) -> str:
    return _table(["section", "check", "value", "tolerance", "verdict", "detail"], checks_table(results.checks))


SECTIONS: tuple[tuple[str, Callable], ...] = (
    ("1 EMT models side by side", section_emt),
    ("2 Pack states", section_packs),
    ("3 Moduli from packs vs theory", section_moduli),
    ("4 Calibrated law", section_law),
    ("5 Columns", section_columns),
    ("6 Accuracy costs time", section_accuracy),
    ("7 Hard cases", section_hard),
    ("8 Hydrate-bearing sediments", section_hydrate),
    ("9 Unsaturated sediments", section_unsaturated),
    ("10 Grid blocks", section_grid),
    ("11 Laboratory data", section_laboratory),
    ("12 Strain dependence", section_strain),
)

CSS = """body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}table{border-collapse:collapse;margin:.5em 0;font-size:12px}
td,th{border:1px solid #bbb;padding:2px 6px;text-align:left}th{background:#eee}.note{color:#a40;font-style:italic}
img{max-width:100%}"""


# ---- writing ---------------------------------------------------------------------------------------------------
def write_results(results, out: Path) -> Path:
    """Write ``results.json`` (strict JSON, :data:`validation.results.RESULTS_SCHEMA`) atomically into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(results.to_json())
    os.replace(tmp, path)
    return path


def load_results(path):
    """The :class:`validation.pipeline.Results` of a ``results.json``."""
    from validation.pipeline import Results

    return Results.from_json(Path(path).read_text())


def summary_markdown(results, wall_time: float | None = None) -> str:
    """Short markdown summary: stages with times, and every check with its value, tolerance and verdict."""
    checks = results.checks
    lines = [f"# emtcal summary: scene {results.scene.name} (hash {results.scene_hash})", "",
             f"effects: {', '.join(results.effects) or 'none'}; seeds {list(results.seeds)}; "
             f"run wall time {results.wall_time:.1f} s" + (f"; report {wall_time:.1f} s" if wall_time else ""), "",
             "| stage | status | time [s] | message |", "|---|---|---|---|"]
    for s in results.stages:
        lines.append(f"| {s.name} | {s.status} | {s.wall_time:.2f} | {s.message[:120].replace('|', '/')} |")
    if checks:
        lines += ["", "| section | check | value | tolerance | verdict |", "|---|---|---|---|---|"]
        for c in checks:
            lines.append(f"| {c.section} | {c.name} | {_fmt(c.value)} | {_tol(c)} | {c.verdict} |")
        n_pass = sum(1 for c in checks if c.passed)
        n_fail = sum(1 for c in checks if c.passed is False)
        lines += ["", f"{n_pass} PASS, {n_fail} FAIL, {len(checks) - n_pass - n_fail} not available"]
    return "\n".join(lines) + "\n"


def write_report(results, out) -> Report:
    """Render ``results`` into ``out``: report.html (self-contained), results.json, summary.md."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    order = ((("Executive summary", section_summary_top),) + SECTIONS
             + ((f"{len(SECTIONS) + 1} Summary of checks", section_summary), ("Provenance", _provenance)))
    body = []
    for title, fn in order:
        try:
            content = fn(results, out)
        except Exception as exc:  # a section that cannot be drawn says why; the others go on
            content = (_note(f"Section failed: {type(exc).__name__}: {exc}")
                       + f"<pre>{html.escape(traceback.format_exc()[-1500:])}</pre>")
        body.append(f"<h2>{html.escape(title)}</h2>\n{content}")
    scene = results.scene
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>emtcal report: {html.escape(scene.name)}</title>"
            f"<style>{CSS}</style></head><body><h1>emtcal validation report: {html.escape(scene.name)}</h1>"
            f"<p>{html.escape(scene.description)}</p>\n" + "\n".join(body) + "</body></html>")
    html_path = out / "report.html"
    tmp = html_path.with_suffix(".html.tmp")
    tmp.write_text(page)
    os.replace(tmp, html_path)
    rj = write_results(results, out)
    wall = time.perf_counter() - t0
    md = summary_markdown(results, wall_time=wall)
    (out / "summary.md").write_text(md)
    return Report(html_path, rj, out / "summary.md", md, tuple(results.checks), wall)


def make_report(scene, out, *, cache=None, scheduler=None, workers=None, progress=True, studies=True) -> Report:
    """Run the scene's pipeline and studies (:func:`validation.pipeline.run`) and write the report.

    ``studies``: True runs every study of ``validation.studies.STUDIES``, False none (their sections say
    "not run"), a sequence of names only those (e.g. ``("hydrate", "unsaturated", "grid")``)."""
    from validation.pipeline import run

    results = run(scene, cache=cache, scheduler=scheduler, workers=workers, progress=progress,
                  studies=studies if studies is True else tuple(studies or ()), out=out)
    return write_report(results, out)
