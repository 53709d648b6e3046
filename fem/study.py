"""Accuracy costs time: error of the Hertzian column's f_1 and S-wave travel times versus wall time.

The column is the Hertz–Mindlin power law (G ∝ p^(1/3), constant nu) under self-weight only, so
G ∝ depth^(1/3) and f_1 has the closed form of :func:`fem.exact.power_law_column_frequency`; the travel
times are compared with the integral of dz / V_S(z) along the *analytic* geostatic stress
(:func:`fem.exact.constant_poisson_mean_stress`, law evaluated at max(p, p_min)), independent of the mesh.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fem.column import Column
from fem.exact import constant_poisson_mean_stress, power_law_column_frequency
from fem.geostatic import evaluate_law, geostatic
from fem.laws import PowerLaw
from fem.modes import modes
from fem.waves import CFL_SAFETY, Ricker, propagate, stable_time_step, travel_time_integral

__all__ = ["accuracy_study", "AccuracyRow", "AccuracyStudyResult", "hertzian_column"]


#: Confining-stress floor of the study column [Pa]: 1e-4 of the base pressure, so its effect on f_1
#: (about 1e-9) stays below the finest mesh's discretisation error.
STUDY_MIN_CONFINING_STRESS = 10.0


def hertzian_column(elements: int, order: int, height: float = 20.0, density: float = 2000.0) -> Column:
    """The study column: PowerLaw(50 MPa at 100 kPa, nu 0.25, n = 1/3), 20 m, 2000 kg/m^3, self-weight only,
    p_min = ``STUDY_MIN_CONFINING_STRESS``."""
    law = PowerLaw(shear_ref=50e6, poisson_ratio=0.25, pressure_ref=1e5, exponent=1.0 / 3.0)
    return Column(height=height, law=law, density=density, dim=1, elements=elements, order=order,
                  min_confining_stress=STUDY_MIN_CONFINING_STRESS)


@dataclass(frozen=True)
class AccuracyRow:
    """One setting of the accuracy knobs and what it cost.

    Attributes
    ----------
    elements, order : int
    scheme : str  time integrator
    dt : float  time step [s]
    dt_fraction : float  dt / explicit stability limit [-] (central) or dt f_peak (newmark)
    elements_per_wavelength : float  min V_S / (f h) [-]
    frequency_error : float  |f_1 / f_1,exact - 1| [-]
    travel_time_error : float  max over receivers of |t / t_exact - 1| [-], t_exact the integral of dz/V
        (includes the pick rule's finite-frequency bias, which no mesh removes)
    travel_time_discretization_error : float  max over receivers of |t / t_ref - 1| [-], t_ref picked on
        the reference run (order 2, twice the finest mesh, dt 0.45 of the stability limit)
    travel_time_errors : tuple of float  signed (t / t_exact - 1) per receiver [-]
    geostatic_time, modes_time, wave_time : float  wall times [s]
    """

    elements: int
    order: int
    scheme: str
    dt: float
    dt_fraction: float
    elements_per_wavelength: float
    frequency_error: float
    travel_time_error: float
    travel_time_discretization_error: float
    travel_time_errors: tuple
    geostatic_time: float
    modes_time: float
    wave_time: float


@dataclass(frozen=True)
class AccuracyStudyResult:
    """Rows of the study plus fitted convergence rates (slope of log err vs log h, per element order) of the
    f_1 error and of the travel-time discretisation error (against the reference run)."""

    rows: tuple
    frequency_rates: dict
    travel_time_rates: dict
    source_frequency: float
    receivers: tuple
    wall_time: float

    def table(self) -> str:
        """Plain-text table of the rows."""
        head = (f"{'elem':>5} {'ord':>3} {'scheme':>8} {'dt [s]':>10} {'dt frac':>7} {'el/wl':>6} "
                f"{'err f1':>9} {'err t':>9} {'err t_d':>9} {'t_geo':>6} {'t_mod':>6} {'t_wave':>6}")
        lines = [head]
        for r in self.rows:
            lines.append(f"{r.elements:5d} {r.order:3d} {r.scheme:>8} {r.dt:10.3e} {r.dt_fraction:7.3f} "
                         f"{r.elements_per_wavelength:6.1f} {r.frequency_error:9.2e} {r.travel_time_error:9.2e} "
                         f"{r.travel_time_discretization_error:9.2e} "
                         f"{r.geostatic_time:6.2f} {r.modes_time:6.2f} {r.wave_time:6.2f}")
        return "\n".join(lines)


def _exact_times(col: Column, depths: np.ndarray) -> np.ndarray:
    z = np.linspace(0.0, col.height, 20001)
    p = constant_poisson_mean_stress(col, z, col.law.poisson_ratio)
    _, g = evaluate_law(col.law, np.maximum(p, col.min_confining_stress))
    return travel_time_integral(z, np.sqrt(g / col.density), depths)


def accuracy_study(elements=(50, 100, 200, 400), orders=(1, 2), dt_fractions=(0.9, 0.45, 0.225),
                   newmark_steps_per_period=(10, 20, 40, 80), dt_study_elements: int = 400,
                   source_frequency: float = 80.0, receivers=(10.0, 15.0, 19.0),
                   duration: float = 0.25) -> AccuracyStudyResult:
    """Error in f_1 and in S travel times versus wall time over mesh size, element order and time step.

    Parameters
    ----------
    elements : sequence of int  mesh sizes (elements over the 20 m height)
    orders : sequence of int  element orders
    dt_fractions : sequence of float  central-difference dt as fractions of the stability limit, (0, 1)
    newmark_steps_per_period : sequence of int  Newmark dt = 1 / (n f_peak)
    dt_study_elements : int  mesh of the time-step rows (order 1)
    source_frequency : float  Ricker peak frequency [Hz]
    receivers : sequence of float  depths [m]
    duration : float  simulated time [s]

    Returns
    -------
    AccuracyStudyResult
    """
    t0 = time.perf_counter()
    rec = np.asarray(receivers, dtype=float)
    src = Ricker(frequency=source_frequency)
    rows = []
    reference = {}

    def run(el, order, scheme, dt_fraction=None, per_period=None, keep=True):
        col = hertzian_column(el, order)
        s = geostatic(col)
        md = modes(s, k=2)
        f_shear = md.frequencies[np.array(md.kinds) == "shear"][0]
        vh = float(np.sqrt(evaluate_law(col.law, constant_poisson_mean_stress(col, col.height, 0.25))[1] / col.density))
        f_exact = power_law_column_frequency(vh, col.height, col.law.exponent)
        if scheme == "central":
            dt = dt_fraction * stable_time_step(s)
            frac = dt_fraction
        else:
            dt = 1.0 / (per_period * source_frequency)
            frac = dt * source_frequency
        w = propagate(s, src, rec, duration, dt=dt, kind="S", scheme=scheme)
        exact_t = _exact_times(col, w.receiver_depths)
        if not keep:
            reference["t"] = w.arrival_times
            return
        rel = w.arrival_times / exact_t - 1.0
        rows.append(AccuracyRow(elements=el, order=order, scheme=scheme, dt=float(dt), dt_fraction=float(frac),
                                elements_per_wavelength=w.elements_per_wavelength,
                                frequency_error=float(abs(f_shear / f_exact - 1.0)),
                                travel_time_error=float(np.max(np.abs(rel))),
                                travel_time_discretization_error=float(np.max(np.abs(w.arrival_times / reference["t"] - 1.0))),
                                travel_time_errors=tuple(float(x) for x in rel),
                                geostatic_time=s.wall_time, modes_time=md.wall_time, wave_time=w.wall_time))

    run(2 * max(elements), 2, "central", dt_fraction=0.45, keep=False)
    for order in orders:
        for el in elements:
            run(el, order, "central", dt_fraction=CFL_SAFETY)
    for frac in dt_fractions:
        run(dt_study_elements, 1, "central", dt_fraction=frac)
    for n in newmark_steps_per_period:
        run(dt_study_elements, 1, "newmark", per_period=n)

    def rate(order, attr):
        sel = [r for r in rows if r.order == order and r.scheme == "central" and r.dt_fraction == CFL_SAFETY]
        sel = {r.elements: r for r in sel}
        h = np.array([20.0 / e for e in sorted(sel)])
        err = np.array([getattr(sel[e], attr) for e in sorted(sel)])
        if len(h) < 2 or np.any(err <= 0):
            return float("nan")
        return float(np.polyfit(np.log(h), np.log(err), 1)[0])

    return AccuracyStudyResult(rows=tuple(rows), frequency_rates={o: rate(o, "frequency_error") for o in orders},
                               travel_time_rates={o: rate(o, "travel_time_discretization_error") for o in orders},
                               source_frequency=source_frequency, receivers=tuple(rec),
                               wall_time=time.perf_counter() - t0)
