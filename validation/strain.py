"""Stage ``strain`` of a scene with effect ``strain_dependence``: G/G_max(gamma) and D(gamma) from the grains,
fitted curves per pressure, and the scene's column shaken with them next to Darendeli's curves.

1. Packs: at every fit pressure (``pack.pressures``) the scene's first seed, pack size and grain sizes,
   compressed as its pack cases are (:func:`pack.compress`, the scene's force tolerance and budget). Start
   (``effects.strain_start``): "prepared" — the frictional protocol's pack, friction mobilised while
   compressing; "demobilised" — the frictionless protocol's pack with the scene's friction switched on and no
   spring loaded (:func:`pack.response.cyclic.demobilised`; Combe & Roux 2000).
2. :func:`pack.cyclic_shear` at the preset's amplitudes, cycles and steps, constant mean stress; G/G_max
   against each pack's linear-response C_55. :class:`emt.ModulusReduction` fitted per pressure;
   :class:`fem.Darendeli` at the pack's mean stress (PI 0, OCR 1, 1 Hz, 10 cycles: a clean sand) beside it.
3. :func:`pack.incremental_response` (seeds 001, 002) of the pack at the fit pressure nearest
   ``INCREMENTAL_PRESSURE``: response envelopes and the end of the elastic domain.
4. Site: the column of the start's protocol (stage ``columns``: V_S(z) from the calibrated law at the geostatic
   state) in ``preset.site_layers`` equal layers over an elastic half-space; each layer takes V_S and the mean
   stress at its mid-depth, the DEM curve at that mean stress (:func:`layer_curve`: the fitted parameters
   interpolated in log p between the bracketing pressures), and Darendeli's curve at its mean stress. :func:`fem.site_response` (equivalent-linear, strain ratio 0.65) is
   driven by :func:`fem.stochastic_motion` for both curve sets: per-layer strain, G/G_max, D, the transfer
   function and the 5 %-damped pseudo-acceleration spectrum of the surface motion.

The stage returns a :class:`StrainResult` (strict JSON through :class:`validation.pipeline.Results`); the report
draws it and computes nothing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

__all__ = ["StrainCurve", "IncrementalSummary", "SiteLayerRow", "SiteRun", "StrainResult", "run_strain",
           "start_state", "fit_curve", "layer_curve", "pseudo_acceleration", "progress_steps", "INCREMENTAL_PRESSURE", "SITE_TIME_STEP"]

INCREMENTAL_PRESSURE = 1e5
"""The incremental response runs on the pack whose fit pressure is nearest this (in log p) [Pa]."""
INCREMENTAL_DIRECTIONS = 8
"""Stress-probe directions of the incremental response (every 45 degrees of the (p, q) plane)."""
SITE_TIME_STEP = 0.005
"""Time step of the outcrop motion [s]: Nyquist 100 Hz, four times the 25 Hz fem.site_response resolves."""
MOTION_DURATION = 10.0
"""Strong-motion window of the synthetic record [s] (plus as long a quiet tail, fem.stochastic_motion)."""
STRAIN_RATIO = 0.65
"""Effective / peak strain of the equivalent-linear iteration (fem.site_response's usual value)."""
SITE_MAX_ITERATIONS = 200
"""Equivalent-linear iterations allowed: the DEM curves are steeper than Darendeli's (fitted curvature ~1.5 against
0.92), so the fixed-point iteration contracts slowly (examples/ex24: 55 iterations to 1e-4, past fem's default 50)."""
TRANSFER_FREQUENCIES = np.linspace(0.2, 20.0, 397)
"""Frequencies of the stored transfer functions [Hz]."""
SPECTRUM_PERIODS = np.geomspace(0.02, 5.0, 60)
"""Oscillator periods of the stored response spectra [s]."""
SPECTRUM_DAMPING = 0.05
"""Damping ratio of the response-spectrum oscillator (the engineering convention)."""
RELAXATION_NOISE = 1e-5
"""Noise of G/G_max and D from the relaxations: their force and mean-stress tolerances (1e-8) bias tau by
~1e-8 p, i.e. G/G_max and D by ~5e-6 at gamma_a = 1e-6 (tests/pack/response/test_cyclic.py). A D in
[-RELAXATION_NOISE, 0) is this noise around an elastic loop and enters the fit as 0 (``StrainCurve.fit_zeroed``
counts them); a D below -RELAXATION_NOISE is not noise: the fit then takes G/G_max alone and says why."""


@dataclass(frozen=True)
class StrainCurve:
    """Cyclic shear of one pack: amplitudes [-], G/G_max [-], D [-], secant G [Pa], sliding fraction [-] and
    contacts lost per amplitude; the pack's mean stress and G_max (linear-response C_55) [Pa]; the fitted
    ``emt.ModulusReduction`` (JSON, its reference strain [-], curvature [-] and rms residuals [-]; "" with the
    reason in ``message`` when the fit failed; ``fit_zeroed``: damping values within the relaxation noise below
    0 that entered it as 0, :data:`RELAXATION_NOISE`); Darendeli's G/G_max and D at the same mean stress and
    strains."""

    pressure: float
    mean_stress: float
    solid_fraction: float
    coordination: float
    start_sliding_fraction: float
    amplitudes: tuple[float, ...]
    modulus_reduction: tuple[float, ...]
    damping: tuple[float, ...]
    secant_shear: tuple[float, ...]
    linear_shear: float
    sliding_fraction: tuple[float, ...]
    contacts_lost: tuple[int, ...]
    converged: bool
    iterations: int
    wall_time: float
    fit: str
    fit_reference_strain: float
    fit_curvature: float
    fit_modulus_reduction_rms: float
    fit_damping_rms: float
    darendeli_modulus_reduction: tuple[float, ...]
    darendeli_damping: tuple[float, ...]
    darendeli_reference_strain: float
    fit_zeroed: int = 0
    message: str = ""


@dataclass(frozen=True)
class IncrementalSummary:
    """Incremental response of one pack (:func:`pack.incremental_response`): probe sizes Delta/p [-],
    directions [rad], total and irreversible (d eps_v, d eps_q) per amplitude and direction [-] (nested
    tuples, shape (A, D, 2)), the irreversible share per amplitude [-] and where the elastic domain ends."""

    pressure: float
    amplitudes: tuple[float, ...]
    directions: tuple[float, ...]
    strain: tuple
    irreversible: tuple
    irreversible_share: tuple[float, ...]
    max_strain: tuple[float, ...]
    elastic_limit_amplitude: float
    elastic_limit_strain: float
    elastic_limit_status: str
    threshold: float
    start_sliding_fraction: float
    converged: bool
    wall_time: float


@dataclass(frozen=True)
class SiteLayerRow:
    """One site layer: top and bottom depth [m], mid-depth mean stress [Pa] and V_S [m/s] from the column; its
    DEM curve's reference strain [-] and curvature [-] (:func:`layer_curve`) and ``curve_outside``: the mean
    stress lies outside the fitted pressures, so the nearest fitted curve is used."""

    top: float
    bottom: float
    mean_stress: float
    shear_speed: float
    reference_strain: float
    curvature: float
    curve_outside: bool


@dataclass(frozen=True)
class SiteRun:
    """One site response: ``label`` ("DEM" or "Darendeli"); per layer peak strain [-], G/G_max [-], D [-] and
    whether its curve was extrapolated; surface peak acceleration [m/s^2]; |H(f)| at
    :data:`TRANSFER_FREQUENCIES` [-] and its first peak [Hz]; the surface motion's pseudo-acceleration
    spectrum at :data:`SPECTRUM_PERIODS` [m/s^2]."""

    label: str
    converged: bool
    iterations: int
    message: str
    max_strain: tuple[float, ...]
    modulus_reduction: tuple[float, ...]
    damping: tuple[float, ...]
    curve_extrapolated: tuple[bool, ...]
    surface_pga: float
    frequencies: tuple[float, ...]
    transfer: tuple[float, ...]
    peak_frequency: float
    periods: tuple[float, ...]
    spectrum: tuple[float, ...]
    wall_time: float


@dataclass(frozen=True)
class StrainResult:
    """Stage ``strain`` (module docstring). ``protocol``: the pack protocol of the start and of the law whose
    column the site uses; the half-space [m/s, kg/m^3, -]; the outcrop PGA [m/s^2] and its input spectrum;
    ``site_message``: why the site was not run ("" when it was); wall time [s]."""

    start: str
    protocol: str
    friction: float
    control: str
    cycles: int
    steps: int
    pack_size: int
    seed: int
    curves: tuple[StrainCurve, ...]
    incremental: IncrementalSummary | None
    layers: tuple[SiteLayerRow, ...]
    sites: tuple[SiteRun, ...]
    bedrock_shear_speed: float
    bedrock_density: float
    bedrock_damping: float
    motion_pga: float
    motion_seed: int
    input_spectrum: tuple[float, ...]
    site_message: str
    wall_time: float


def start_state(scene, options, protocol: str, pressure: float):
    """The scene's pack of ``protocol`` at ``pressure`` [Pa] (first seed), compressed as its pack cases are
    (a scene with this stage has no hydrate: :mod:`validation.scenes` refuses 'hydrate' with it).

    Returns the :class:`pack.CompressResult`."""
    import pack

    sp, po = scene.pack, options.pack
    mats = (scene.grains.grain(),)
    if sp.kind == "lattice":
        c = sp.lattice_cells
        state = pack.lattice(sp.lattice, cells=(c, c, c), diameter=sp.diameters[0])
    else:
        sizes = dict(grading=sp.grading) if sp.grading else dict(diameters=tuple(sp.diameters),
                                                                 distribution=sp.distribution)
        state = pack.random_pack(n=scene.preset.pack_size, **sizes, seed=sp.seeds[0])
    return pack.compress(state, grains=mats, pressure=pressure + po.pressure_shift, protocol=protocol,
                         friction=po.friction if protocol == "frictional" else None, force_tol=po.force_tol,
                         max_iterations=po.max_iterations)


def pseudo_acceleration(acceleration, time_step: float, periods, damping: float = SPECTRUM_DAMPING) -> np.ndarray:
    """Pseudo-acceleration response spectrum PSA(T) = omega_n^2 max_t |u(t)| [m/s^2] of a ground motion.

    u is the relative displacement of a linear oscillator of period T and damping ratio zeta,
    u'' + 2 zeta omega_n u' + omega_n^2 u = -a(t), solved in the frequency domain (zero-padded FFT):
    U(omega) = -A(omega) / (omega_n^2 - omega^2 + 2 i zeta omega_n omega) (Chopra 2012, Dynamics of
    Structures, eqs. 6.2.1 and 6.6.1; Kramer 1996, Sec. 3.3.2).

    Parameters
    ----------
    acceleration : array_like
        Ground acceleration a(t) [m/s^2].
    time_step : float
        [s], > 0.
    periods : array_like
        Oscillator periods T [s], > 0.
    damping : float
        zeta [-], in (0, 1).

    >>> t = np.arange(4096) * 0.01
    >>> a = np.sin(2 * np.pi * 1.0 * t) * (t < 20)                 # 1 Hz, 1 m/s^2, 20 s then at rest
    >>> print(f"{pseudo_acceleration(a, 0.01, [1.0], 0.05)[0]:.1f}")   # resonance: 1 / (2 zeta) (1 - e^-6.3)
    10.0
    """
    a = np.asarray(acceleration, float)
    t = np.asarray(periods, float)
    if not (time_step > 0) or np.any(~np.isfinite(t)) or np.any(t <= 0) or not (0 < damping < 1):
        raise ValueError(f"time_step = {time_step!r} [s] and periods [s] must be > 0, damping = {damping!r} in (0, 1)")
    n = 1 << int(np.ceil(np.log2(2 * a.size)))
    spec = np.fft.rfft(a, n)
    omega = 2 * np.pi * np.fft.rfftfreq(n, time_step)
    wn = 2 * np.pi / t
    u = np.fft.irfft(-spec[None, :] / (wn[:, None] ** 2 - omega[None, :] ** 2
                                       + 2j * damping * wn[:, None] * omega[None, :]), n, axis=1)
    return wn**2 * np.max(np.abs(u), axis=1)


def fit_curve(result) -> tuple[object, int, str]:
    """``emt.ModulusReduction`` fitted to a :class:`pack.CyclicShearResult`, with the noise rule of
    :data:`RELAXATION_NOISE`.

    Returns (the curve or None, the number of damping values that entered as 0, "" or why the fit took
    G/G_max alone or failed)."""
    import emt

    d = np.asarray(result.damping, float)
    noise = (d < 0) & (d >= -RELAXATION_NOISE)
    damping, note = np.where(noise, 0.0, d), ""
    if np.any(damping < 0):
        note = (f"damping {float(damping.min()):.3g} < -{RELAXATION_NOISE:g} (not relaxation noise): "
                f"ModulusReduction fitted to G/G_max alone")
        damping = None
    try:
        fit = emt.ModulusReduction.fit(result.amplitudes, result.modulus_reduction, damping)
    except ValueError as exc:
        return None, int(noise.sum()), "; ".join(x for x in (note, f"ModulusReduction.fit: {exc}") if x)
    return fit, int(noise.sum()), note


def _curve(scene, options, so, pressure: float) -> tuple[StrainCurve, object, object]:
    """Cyclic shear, fit and Darendeli of one pressure; also returns the fitted curve (or None) and the state."""
    import emt
    import fem
    import pack
    from pack.response.cyclic import demobilised

    comp = start_state(scene, options, so.protocol, pressure)
    state = comp.state if so.start == "prepared" else demobilised(comp.state, so.friction)
    r = pack.cyclic_shear(state, so.amplitudes, so.friction, cycles=so.cycles, steps_per_quarter=so.steps)
    msg = [] if comp.converged else [f"preparation did not converge: {comp.message}"]
    if not r.converged:
        msg.append("a cyclic-shear relaxation did not converge")
    fit, zeroed, note = fit_curve(r)
    fit_json, ref, curv, rms_g, rms_d = "", np.nan, np.nan, np.nan, np.nan
    if note:
        msg.append(note)
    if fit is not None:
        fit_json, ref, curv = fit.to_json(), fit.reference_strain, fit.curvature
        rms_g, rms_d = fit.residuals.modulus_reduction_rms, fit.residuals.damping_rms
    dar = fem.Darendeli(mean_stress=r.pressure)
    f = lambda a: tuple(float(x) for x in np.asarray(a, float))  # noqa: E731
    curve = StrainCurve(
        pressure=float(pressure), mean_stress=r.pressure, solid_fraction=float(comp.solid_fraction),
        coordination=float(pack.contact_network(comp.state).coordination),
        start_sliding_fraction=r.start_sliding_fraction, amplitudes=f(r.amplitudes),
        modulus_reduction=f(r.modulus_reduction), damping=f(r.damping), secant_shear=f(r.secant_shear),
        linear_shear=r.linear_shear, sliding_fraction=f(r.sliding_fraction),
        contacts_lost=tuple(int(x) for x in r.contacts_lost), converged=bool(r.converged and comp.converged),
        iterations=r.iterations, wall_time=r.wall_time, fit=fit_json, fit_reference_strain=float(ref),
        fit_curvature=float(curv), fit_modulus_reduction_rms=float(rms_g), fit_damping_rms=float(rms_d),
        darendeli_modulus_reduction=f(dar.modulus_reduction(r.amplitudes)), darendeli_damping=f(dar.damping(r.amplitudes)),
        darendeli_reference_strain=float(dar.reference_strain), fit_zeroed=zeroed, message="; ".join(msg))
    return curve, fit, state


def _incremental(state, so, pressure: float) -> IncrementalSummary:
    import pack

    r = pack.incremental_response(state, so.friction, directions=INCREMENTAL_DIRECTIONS)
    nest = lambda a: tuple(tuple(tuple(float(v) for v in d) for d in row) for row in a)  # noqa: E731
    return IncrementalSummary(
        pressure=float(pressure), amplitudes=tuple(r.amplitudes.tolist()), directions=tuple(r.directions.tolist()),
        strain=nest(r.strain), irreversible=nest(r.irreversible), irreversible_share=tuple(r.irreversible_share.tolist()),
        max_strain=tuple(np.linalg.norm(r.strain_tensor, axis=(2, 3)).max(axis=1).tolist()),
        elastic_limit_amplitude=r.elastic_limit_amplitude, elastic_limit_strain=r.elastic_limit_strain,
        elastic_limit_status=r.elastic_limit_status, threshold=r.threshold,
        start_sliding_fraction=r.start_sliding_fraction, converged=r.converged, wall_time=r.wall_time)


def layer_curve(fitted, pressure: float) -> tuple[object, bool]:
    """The DEM curve at mean stress ``pressure`` [Pa] from ``fitted`` = [(fit pressure [Pa], emt.ModulusReduction)].

    Between two fitted pressures p_k < p < p_k+1 the parameters are interpolated linearly in ln p — ln of the
    reference strain, the curvature, the small-strain damping and the damping scale — the form of Darendeli's
    (2001, eq. 7.1a) pressure dependence, gamma_r ~ p^phi; the strain range is the two curves' common range.
    Outside the fitted pressures the nearest curve is used and the second value (outside) is True.
    """
    import emt

    fitted = sorted(fitted, key=lambda pf: pf[0])
    ps = np.array([q for q, _ in fitted])
    if pressure <= ps[0] or pressure >= ps[-1]:
        k = 0 if pressure <= ps[0] else len(ps) - 1
        return fitted[k][1], bool(pressure < ps[0] or pressure > ps[-1])
    k = int(np.searchsorted(ps, pressure)) - 1
    (p0, a), (p1, b) = fitted[k], fitted[k + 1]
    w = float(np.log(pressure / p0) / np.log(p1 / p0))
    lerp = lambda x, y: None if x is None or y is None else (1 - w) * x + w * y  # noqa: E731
    return emt.ModulusReduction(
        reference_strain=float(np.exp(lerp(np.log(a.reference_strain), np.log(b.reference_strain)))),
        curvature=lerp(a.curvature, b.curvature),
        strain_range=(max(a.strain_range[0], b.strain_range[0]), min(a.strain_range[1], b.strain_range[1])),
        minimum_damping=lerp(a.minimum_damping, b.minimum_damping), damping_scale=lerp(a.damping_scale, b.damping_scale),
        masing=a.masing), False


def _site(scene, so, column, curves, fits, acc) -> tuple[tuple[SiteLayerRow, ...], tuple[SiteRun, ...]]:
    """Both site responses of the scene's column (module docstring, step 4)."""
    import fem

    depth, p, vs = (np.asarray(getattr(column, k), float) for k in ("depth", "mean_stress", "shear_speed"))
    order = np.argsort(depth)
    edges = np.linspace(0.0, scene.column.height, so.layers + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    p_mid = np.interp(mid, depth[order], p[order])
    vs_mid = np.interp(mid, depth[order], vs[order])
    fitted = [(c.mean_stress, fit) for c, fit in zip(curves, fits) if fit is not None]
    if not fitted:
        raise ValueError("no ModulusReduction was fitted (see the curves' messages)")
    pick = [layer_curve(fitted, q) for q in p_mid]
    rows = tuple(SiteLayerRow(float(a), float(b), float(q), float(v), float(c.reference_strain), float(c.curvature),
                              out) for a, b, q, v, (c, out) in zip(edges[:-1], edges[1:], p_mid, vs_mid, pick))
    rock = fem.Layer(0.0, so.bedrock_density, so.bedrock_shear_speed, damping=so.bedrock_damping)
    runs = []
    for label, curve_of in (("DEM", lambda k: pick[k][0]), ("Darendeli", lambda k: fem.Darendeli(mean_stress=p_mid[k]))):
        layers = [fem.Layer(r.bottom - r.top, scene.column.density, r.shear_speed, curve=curve_of(k))
                  for k, r in enumerate(rows)]
        s = fem.site_response(layers, rock, acc, SITE_TIME_STEP, method="equivalent-linear", strain_ratio=STRAIN_RATIO,
                              max_iterations=SITE_MAX_ITERATIONS)
        h = np.abs(s.transfer_function(TRANSFER_FREQUENCIES))
        runs.append(SiteRun(
            label=label, converged=bool(s.converged), iterations=int(s.iterations), message=s.message,
            max_strain=tuple(s.max_strain.tolist()), modulus_reduction=tuple(s.modulus_reduction.tolist()),
            damping=tuple(s.damping.tolist()), curve_extrapolated=tuple(bool(x) for x in s.curve_extrapolated),
            surface_pga=float(np.max(np.abs(s.surface_acceleration))), frequencies=tuple(TRANSFER_FREQUENCIES.tolist()),
            transfer=tuple(h.tolist()), peak_frequency=float(fem.first_peak(TRANSFER_FREQUENCIES, h)),
            periods=tuple(SPECTRUM_PERIODS.tolist()),
            spectrum=tuple(pseudo_acceleration(s.surface_acceleration, SITE_TIME_STEP, SPECTRUM_PERIODS).tolist()),
            wall_time=s.wall_time))
    return rows, tuple(runs)


def run_strain(scene, options, columns=(), progress=None) -> StrainResult:
    """The stage (module docstring). ``columns``: the run's :class:`validation.pipeline.ColumnResult` (the one
    of the start's protocol drives the site); ``progress``: a :class:`validation.sweep.Progress` told of each
    pressure, the incremental response and the site."""
    import fem

    so = options.strain
    if so is None:
        raise ValueError("effect 'strain_dependence' is off: the scene resolves to no strain options")
    t0 = time.perf_counter()
    step = progress.update if progress is not None else (lambda note="": None)
    curves, fits, states = [], [], []
    for p in scene.pack.pressures:
        c, fit, state = _curve(scene, options, so, float(p))
        curves.append(c); fits.append(fit); states.append(state)
        step(note=f"cyclic shear at {p:g} Pa")
    k = int(np.argmin([abs(np.log(p / INCREMENTAL_PRESSURE)) for p in scene.pack.pressures]))
    incremental = _incremental(states[k], so, scene.pack.pressures[k])
    step(note="incremental response")
    acc = fem.stochastic_motion(duration=MOTION_DURATION, time_step=SITE_TIME_STEP, pga=so.motion_pga,
                                seed=so.motion_seed)
    column = next((c for c in columns if c.protocol == so.protocol), None)
    layers, sites, site_message = (), (), ""
    if column is None:
        site_message = f"no column of the {so.protocol} law (stage columns did not produce it)"
    else:
        try:
            layers, sites = _site(scene, so, column, curves, fits, acc)
        except ValueError as exc:
            site_message = f"{type(exc).__name__}: {exc}"
    step(note="site response")
    return StrainResult(
        start=so.start, protocol=so.protocol, friction=so.friction, control="constant-mean-stress", cycles=so.cycles,
        steps=so.steps, pack_size=scene.preset.pack_size, seed=int(scene.pack.seeds[0]), curves=tuple(curves),
        incremental=incremental, layers=layers, sites=sites, bedrock_shear_speed=so.bedrock_shear_speed,
        bedrock_density=so.bedrock_density, bedrock_damping=so.bedrock_damping, motion_pga=so.motion_pga,
        motion_seed=so.motion_seed,
        input_spectrum=tuple(pseudo_acceleration(acc, SITE_TIME_STEP, SPECTRUM_PERIODS).tolist()),
        site_message=site_message, wall_time=time.perf_counter() - t0)


def progress_steps(n_pressures: int) -> int:
    """Progress steps of :func:`run_strain` (one per fit pressure, the incremental response, the site)."""
    return int(n_pressures) + 2
