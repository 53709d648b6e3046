"""Strain-dependent response of a frictional pack: cyclic simple shear and incremental stress probes.

Every step passes an affine increment of the cell into the tangential springs through THE Coulomb update
(:func:`pack.interactions.mindlin.advance`) and re-relaxes the grains with the one engine (:func:`pack.compress`,
protocol "frictional": springs stick, slide on the cone mu f_n, contacts open and form).

:func:`cyclic_shear` — strain-controlled quasi-static cycles of simple shear in one plane (``"xz"``: F = I +
d gamma e_x e_z^T on the cell rows). ``control``: "constant-mean-stress" (the cell's volume relaxes to hold the
start mean stress, the prescribed shear kept: drained simple shear) or "constant-volume" (fixed cell). One
amplitude gamma_a runs the virgin quarter 0 -> gamma_a, then ``cycles`` cycles gamma_a -> -gamma_a ->
gamma_a in ``steps_per_quarter`` equal steps per quarter. From the last cycle (Kramer 1996, Geotechnical
Earthquake Engineering, Sec. 5.4.2, eqs. 5.6-5.7):

.. math::

    G_\\mathrm{sec} = \\frac{\\tau(\\gamma_a) - \\tau(-\\gamma_a)}{2 \\gamma_a}, \\qquad
    D = \\frac{W_D}{4 \\pi W_S}, \\quad W_D = \\oint \\tau\\, \\mathrm d\\gamma, \\quad
    W_S = \\tfrac12 G_\\mathrm{sec} \\gamma_a^2,

tau = sigma_xz (tension positive, S4 eq. 22), the loop integral by the trapezoidal rule over the steps (error
~ steps_per_quarter^-2). W_D is signed: a loop run the wrong way gives D < 0, reported, not clipped.
``modulus_reduction`` divides by the start state's linear-response tangent in the same plane (the prestressed
C_55 of :func:`pack.moduli`), the G_max of a vanishing amplitude when every contact sticks.

:func:`incremental_response` — the load-unload stress probes of Bardet (1994) as used by Alonso-Marroquin et
al. (seed 001, Sec. 3): from a reference stress sigma_0 (principal axes on the cell axes, the "axes" cell
filter), each clone of the pack is loaded to sigma_0 + d sigma and unloaded to sigma_0; the strain at the load
end is the total response d eps, the strain left after unloading the irreversible part d eps_p, and d eps_e
= d eps - d eps_p the reversible part. Directions span the axisymmetric (p, q) plane, d sigma = Delta (cos
theta, sin theta) in (dp, dq) with sigma_zz = p + 2q/3, sigma_xx = sigma_yy = p - q/3; strains are
compression positive, d eps_v = tr d eps and d eps_q = 2/3 (d eps_zz - (d eps_xx + d eps_yy)/2) (work
conjugates of p and q). The elastic domain ends at the stress amplitude where the irreversible share
max_theta |d eps_p| / |d eps| (Frobenius norms of the strain tensors) reaches ``threshold``, interpolated
in log-log between probed amplitudes; outside the probed range it is reported as such, never extrapolated.

Contacts on the Coulomb cone at the start (friction mobilised while the pack was compressed) slide at any
amplitude: such a pack has no purely elastic range, its secant stays below the tangent and its damping finite
as gamma_a -> 0 (Combe & Roux 2000, seed 002, Sec. 3.1). :func:`demobilised` gives the start state Combe &
Roux use instead (friction switched on after a frictionless preparation, no spring loaded); it is elastic
until contacts reach the cone. Every relaxation reports its convergence; ``converged`` is True only if all did.

References: Bardet (1994), Comput. Geotech. 16, 1-16; Kramer (1996); seeds 001, 002, 004 (Fig. 1).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from pack.state import PackState

__all__ = ["ShearLoop", "CyclicShearResult", "cyclic_shear", "shear_path", "loop_secant_damping", "loop_closure",
           "OPEN_LOOP", "demobilised",
           "IncrementalResponseResult", "incremental_response", "elastic_limit", "SHEAR_PLANES", "CONTROLS"]

#: Shear planes: name -> (row a, column b) of the strain component gamma = 2 eps_ab, and its Voigt index.
SHEAR_PLANES = {"yz": (1, 2, 3), "xz": (0, 2, 4), "xy": (0, 1, 5)}
#: Volumetric condition of the cyclic relaxations -> the cell filter of :func:`pack.compress`.
CONTROLS = {"constant-mean-stress": "isotropic", "constant-volume": "fixed"}
#: Force tolerance of every relaxation [-]: the unbalanced forces then bias the stress by ~1e-8 p, far below
#: the loop width of the smallest amplitude (docs/measurements.md, "Cyclic shear").
FORCE_TOL = 1e-8
#: Stress tolerance of the stress-controlled relaxations [-], relative to p: 1e-4 of the smallest default
#: probe (1e-4 p) of :func:`incremental_response`.
PRESSURE_TOL = 1e-8
#: Largest cyclic amplitude accepted [-]: beyond a few per cent the one-image periodic cell and the
#: small-increment path are no longer the quasi-static simple shear computed here.
MAX_AMPLITUDE = 0.05
#: Largest stress probe accepted, Delta / p [-]: the unloaded reference must stay far from failure.
MAX_PROBE = 0.5
#: Stress probes of :func:`incremental_response`, Delta / p [-].
PROBE_AMPLITUDES = (1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.2, 0.3, 0.4, 0.5)
#: Irreversible share that ends the elastic domain (the issue's "say, 10 % of the total").
ELASTIC_THRESHOLD = 0.1
#: A contact counts as sliding when its friction is mobilised to at least this share of the cone, |f_t| >=
#: MOBILISED mu f_n: after a relaxation the contacts that slid sit up to ~1e-3..1e-2 inside the cone (their
#: overlap, hence k_t and mu f_n, kept changing after they slid; docs/measurements.md, "Cyclic shear").
MOBILISED = 0.99


@dataclass(frozen=True)
class ShearLoop:
    """The recorded path of one amplitude (one row per relaxation; row 0 is the start).

    Attributes
    ----------
    amplitude : float
        gamma_a [-].
    strain : ndarray, shape (S,)
        Engineering shear strain gamma [-].
    stress : ndarray, shape (S,)
        Shear stress tau = sigma_ab, tension positive [Pa].
    pressure : ndarray, shape (S,)
        Mean stress, compression positive [Pa].
    volumetric_strain : ndarray, shape (S,)
        ln(V / V_start), expansion positive [-].
    cycle : ndarray of int, shape (S,)
        0 for the start and the virgin quarter, k = 1..cycles for cycle k.
    contacts : ndarray of int, shape (S,)
        Touching pairs.
    sliding_fraction : ndarray, shape (S,)
        Fraction of contacts sliding, |f_t| >= ``MOBILISED`` mu f_n [-].
    contacts_lost, contacts_made : ndarray of int, shape (S,)
        Pairs touching at the start but not now, and the reverse.
    converged : ndarray of bool, shape (S,)
    residual : ndarray, shape (S,)
        Force residual of each relaxation [-].
    iterations : ndarray of int, shape (S,)
        FIRE steps of each relaxation.
    """

    amplitude: float
    strain: np.ndarray
    stress: np.ndarray
    pressure: np.ndarray
    volumetric_strain: np.ndarray
    cycle: np.ndarray
    contacts: np.ndarray
    sliding_fraction: np.ndarray
    contacts_lost: np.ndarray
    contacts_made: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray

    def cycle_rows(self, k: int) -> np.ndarray:
        """Rows of cycle k (1-based), starting with the row before it (the loop's start at +gamma_a)."""
        rows = np.nonzero(self.cycle == k)[0]
        if k < 1 or rows.size == 0:
            raise ValueError(f"cycle = {k!r} is outside the allowed range [1, {int(self.cycle.max())}]")
        return np.concatenate([[rows[0] - 1], rows])


@dataclass(frozen=True)
class CyclicShearResult:
    """Outcome of :func:`cyclic_shear`, one entry per amplitude (module docstring).

    Attributes
    ----------
    amplitudes : ndarray, shape (A,)
        gamma_a [-].
    secant_shear : ndarray, shape (A,)
        G_sec of the last cycle [Pa].
    damping : ndarray, shape (A,)
        Hysteretic damping ratio D of the last cycle [-] (signed).
    modulus_reduction : ndarray, shape (A,)
        G_sec / ``linear_shear`` [-].
    linear_shear : float
        Linear-response tangent of the start state in the shear plane [Pa].
    secant_by_cycle, damping_by_cycle : ndarray, shape (A, cycles)
        G_sec [Pa] and D [-] of every cycle (their change from cycle to cycle: shakedown, ratcheting).
    loop_closure : ndarray, shape (A,)
        :func:`loop_closure` of the last cycle [-]: 0 for a closed (steady) loop. Above ``OPEN_LOOP`` the
        pack is still shaking down or ratcheting (``open_loops``): its G_sec and D are those of that cycle, not
        of a steady loop, and D can even be negative (a prepared 150-grain pack at 1e-6, one cycle: closure -0.016,
        D -0.004); more ``cycles`` or ``damping_by_cycle`` tell whether it settles.
    sliding_fraction : ndarray, shape (A,)
        Largest fraction of sliding contacts (|f_t| >= ``MOBILISED`` mu f_n) during the last cycle [-].
    contacts_lost, contacts_made : ndarray of int, shape (A,)
        Largest number of start contacts open, and of new contacts, along the amplitude's path.
    start_sliding_fraction : float
        The same for the (re-relaxed) start state [-].
    converged : bool
        Every relaxation and the linear response converged.
    loops : tuple of ShearLoop
    control, plane, history : str
    friction : float
        mu [-].
    pressure : float
        Mean stress of the start [Pa] (held by "constant-mean-stress").
    cycles, steps_per_quarter : int
    force_tol, pressure_tol : float
        Relaxation tolerances [-].
    iterations : int
        FIRE steps in all.
    wall_time : float
        [s].
    """

    amplitudes: np.ndarray
    secant_shear: np.ndarray
    damping: np.ndarray
    modulus_reduction: np.ndarray
    linear_shear: float
    secant_by_cycle: np.ndarray
    damping_by_cycle: np.ndarray
    loop_closure: np.ndarray
    sliding_fraction: np.ndarray
    contacts_lost: np.ndarray
    contacts_made: np.ndarray
    start_sliding_fraction: float
    converged: bool
    loops: tuple
    control: str
    plane: str
    history: str
    friction: float
    pressure: float
    cycles: int
    steps_per_quarter: int
    force_tol: float
    pressure_tol: float
    iterations: int
    wall_time: float

    @property
    def open_loops(self) -> np.ndarray:
        """Amplitudes whose last loop does not close (|loop_closure| > ``OPEN_LOOP``): their secant and damping
        describe a cycle of a pack still shaking down or ratcheting, not a steady hysteresis loop."""
        return np.abs(self.loop_closure) > OPEN_LOOP

    def table(self) -> str:
        """Plain-text table: amplitude, G_sec, G/G_max, D, sliding fraction, contacts lost and made."""
        rows = [f"{'gamma_a':>9} {'G_sec[Pa]':>11} {'G/Gmax':>7} {'D':>8} {'slide':>6} {'lost':>5} {'made':>5}"]
        for k, g in enumerate(self.amplitudes):
            rows.append(f"{g:>9.2e} {self.secant_shear[k]:>11.4e} {self.modulus_reduction[k]:>7.4f} "
                        f"{self.damping[k]:>8.5f} {self.sliding_fraction[k]:>6.3f} {self.contacts_lost[k]:>5d} "
                        f"{self.contacts_made[k]:>5d}")
        return "\n".join(rows)


def shear_path(amplitude: float, cycles: int, steps_per_quarter: int) -> tuple[np.ndarray, np.ndarray]:
    """Strain targets [-] of one amplitude (module docstring) and the cycle index of each step.

    >>> g, c = shear_path(1.0, 1, 2)
    >>> g.tolist(), c.tolist()
    ([0.5, 1.0, 0.5, 0.0, -0.5, -1.0, -0.5, 0.0, 0.5, 1.0], [0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    """
    n = int(steps_per_quarter)
    quarter = np.linspace(0.0, amplitude, n + 1)[1:]
    one = np.concatenate([np.linspace(amplitude, -amplitude, 2 * n + 1)[1:],
                          np.linspace(-amplitude, amplitude, 2 * n + 1)[1:]])
    strain = np.concatenate([quarter] + [one] * int(cycles))
    cycle = np.concatenate([np.zeros(n, int)] + [np.full(4 * n, k + 1) for k in range(int(cycles))])
    return strain, cycle


def loop_secant_damping(strain, stress) -> tuple[float, float]:
    """Secant modulus [Pa] and damping ratio [-] of one closed loop (Kramer 1996, eqs. 5.6-5.7).

    ``strain`` [-] and ``stress`` [Pa] run around the loop back to its start; the turning points are the
    largest and the smallest strain.

    >>> t = np.linspace(0.0, 2.0 * np.pi, 2001)       # an elliptic loop, run clockwise (energy dissipated)
    >>> g = 1e-4 * np.cos(t); tau = 1e8 * g - 1e3 * np.sin(t)   # G = 1e8 Pa, loop area W_D = pi 1e-4 1e3
    >>> gs, d = loop_secant_damping(g, tau)
    >>> print(f"{gs:.4e} {d:.5f}")                    # D = 0.1 pi / (4 pi 0.5e8 1e-8) = 0.05
    1.0000e+08 0.05000
    """
    g = np.asarray(strain, float)
    tau = np.asarray(stress, float)
    hi, lo = int(np.argmax(g)), int(np.argmin(g))
    amp = 0.5 * (g[hi] - g[lo])
    secant = (tau[hi] - tau[lo]) / (g[hi] - g[lo])
    work = float(np.sum(0.5 * (tau[1:] + tau[:-1]) * np.diff(g)))
    return float(secant), float(work / (4.0 * np.pi * 0.5 * secant * amp**2))


#: |loop_closure| above which a loop counts as open [-]: the relaxation noise of a closed loop is ~1e-5 of its
#: stress range (tests/pack/response/test_cyclic.py NOISE); first cycles of 200-grain packs reach ~1e-2 at
#: 1e-4..1e-3 (demobilised) and ~2e-2 at 1e-6 (prepared, ratcheting).
OPEN_LOOP = 1e-2


def loop_closure(stress) -> float:
    """(tau_end - tau_start) / (tau_max - tau_min) of one loop [-]: how far it fails to close (signed).

    >>> t = np.linspace(0.0, 2.0 * np.pi, 201)
    >>> print(f"{loop_closure(np.cos(t)):.1e}")              # a closed loop
    0.0e+00
    >>> print(f"{loop_closure(np.cos(t) - 0.1 * t / (2 * np.pi)):.4f}")   # drifts by 0.1 of a ~2.05 range
    -0.0488
    """
    tau = np.asarray(stress, float)
    span = float(tau.max() - tau.min())
    return float((tau[-1] - tau[0]) / span) if span > 0 else 0.0


def demobilised(state: PackState, friction: float) -> PackState:
    """The pack with the Coulomb law of ``friction`` [-] switched on and every tangential spring unloaded.

    The preparation device of Combe & Roux (2000, seed 002, Sec. 2) for a pack balanced by normal forces alone
    (a frictionless preparation): every contact then sticks with zero tangential force, no friction is
    mobilised. Rotations start at zero. Applied to a frictional state it drops the spring history (and with it
    the force balance: re-relax it).

    >>> from pack.generate import lattice
    >>> s = demobilised(lattice("sc", cells=(2, 2, 2), diameter=1e-3), 0.5)
    >>> s.contact_law.friction, s.springs is None, s.rotations.shape
    (0.5, True, (8, 3))
    """
    if not (np.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction = {friction!r} is outside the allowed range [0, inf)")
    return replace(state, contact_law=replace(state.contact_law, friction=float(friction)), springs=None,
                   rotations=np.zeros((state.n, 3)))


def _check_common(state, friction, force_tol, pressure_tol, amplitudes, upper) -> np.ndarray:
    """Check the arguments both entry points share; returns the amplitudes as an array."""
    if not isinstance(state, PackState):
        raise ValueError(f"state = {type(state).__name__} must be a pack.PackState")
    if friction is None or not (np.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction = {friction!r} is outside the allowed range [0, inf)")
    for name, v in (("force_tol", force_tol), ("pressure_tol", pressure_tol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} = {v!r} is outside the allowed range (0, inf)")
    arr = np.asarray(amplitudes, float).ravel()
    if arr.size == 0:
        raise ValueError("amplitudes = [] must hold at least one value")
    bad = ~np.isfinite(arr) | (arr <= 0) | (arr > upper)
    if bad.any():
        raise ValueError(f"amplitudes[{int(np.argmax(bad))}] = {float(arr[bad][0])!r} is outside the allowed range "
                         f"(0, {upper}]")
    return arr


def _count(name, value):
    if int(value) != value or value < 1:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [1, inf) (an integer)")
    return int(value)


def _sliding(ff, mu: float) -> float:
    """Fraction of contacts with |f_t| >= MOBILISED mu f_n in a :class:`pack.FrictionalForces` [-]."""
    if ff.i.size == 0 or mu <= 0:
        return 0.0
    return float(np.mean(np.linalg.norm(ff.tangential_force, axis=1) >= MOBILISED * mu * ff.normal_force))


def _keys(state: PackState) -> np.ndarray:
    from pack.response.cycles import touching_pairs

    i, j = touching_pairs(state)
    return i.astype(np.int64) * state.n + j.astype(np.int64)


def cyclic_shear(state: PackState, amplitudes, friction: float, cycles: int = 2, steps_per_quarter: int = 5,
                 control: str = "constant-mean-stress", plane: str = "xz", history: str = "independent",
                 pressure: float | None = None, force_tol: float = FORCE_TOL, pressure_tol: float = PRESSURE_TOL,
                 max_iterations: int | None = None, linear_shear: float | None = None,
                 progress=None) -> CyclicShearResult:
    """Strain-controlled quasi-static cycles of simple shear at each amplitude (module docstring).

    Parameters
    ----------
    state : PackState
        A relaxed pack (frictional, or made frictional by :func:`demobilised`).
    amplitudes : sequence of float
        Shear strain amplitudes gamma_a [-], in (0, ``MAX_AMPLITUDE``].
    friction : float
        Coulomb coefficient mu [-], >= 0.
    cycles : int
        Full cycles after the virgin quarter, >= 1; the last one gives G_sec and D.
    steps_per_quarter : int
        Strain steps per quarter cycle, >= 1.
    control : {"constant-mean-stress", "constant-volume"}
        Volumetric condition of every relaxation.
    plane : {"xz", "yz", "xy"}
        Shear plane (strain component gamma = 2 eps_ab).
    history : {"independent", "staged"}
        Every amplitude from the start state (clones), or all on one pack in increasing order.
    pressure : float or None
        Mean stress held by "constant-mean-stress" [Pa], > 0; None: the start state's contact mean stress.
    force_tol, pressure_tol : float
        Relaxation tolerances [-] (:func:`pack.compress`).
    max_iterations : int or None
        FIRE budget per relaxation; None: the engine's default.
    linear_shear : float or None
        G_max for ``modulus_reduction`` [Pa], > 0; None: the linear response (:func:`pack.moduli`, prestressed
        tangent) of the re-relaxed start in ``plane``.
    progress : callable or None
        Called as progress(amplitude_index, step, steps) after every relaxation.

    Returns
    -------
    CyclicShearResult
    """
    from pack.compress import compress
    from pack.interactions.mindlin import advance, frictional_forces
    from pack.response.moduli import moduli

    t0 = time.perf_counter()
    amps = _check_common(state, friction, force_tol, pressure_tol, amplitudes, MAX_AMPLITUDE)
    cycles = _count("cycles", cycles)
    steps_per_quarter = _count("steps_per_quarter", steps_per_quarter)
    if control not in CONTROLS:
        raise ValueError(f"control = {control!r} is not one of {', '.join(repr(c) for c in CONTROLS)}")
    if plane not in SHEAR_PLANES:
        raise ValueError(f"plane = {plane!r} is not one of {', '.join(repr(c) for c in SHEAR_PLANES)}")
    if history not in ("independent", "staged"):
        raise ValueError(f"history = {history!r} is not one of 'independent', 'staged'")
    if history == "staged" and np.any(np.diff(amps) <= 0):
        raise ValueError(f"amplitudes = {amps.tolist()!r} must increase strictly with history='staged'")
    mu = float(friction)
    a, b, voigt = SHEAR_PLANES[plane]
    state = replace(state, contact_law=replace(state.contact_law, friction=mu))
    p_hold = float(frictional_forces(state, mu).pressure if pressure is None else pressure)
    if not (np.isfinite(p_hold) and p_hold > 0):
        raise ValueError(f"pressure = {p_hold!r} is outside the allowed range (0, inf) [Pa]")
    kw = dict(protocol="frictional", friction=mu, cell_dof=CONTROLS[control], force_tol=force_tol,
              pressure_tol=pressure_tol, max_iterations=max_iterations)
    base = compress(state, state.grains, pressure=p_hold, **kw)
    all_ok = bool(base.converged)
    its = int(base.iterations)
    if linear_shear is None:
        lr = moduli(base.state)
        linear_shear = float(lr.stiffness[voigt, voigt])
        all_ok = all_ok and bool(lr.converged)
    if not (np.isfinite(linear_shear) and linear_shear > 0):
        raise ValueError(f"linear_shear = {linear_shear!r} is outside the allowed range (0, inf) [Pa]")

    loops = []
    current, current_run = base.state, base
    for k, amp in enumerate(amps):
        s, first_run = (current, current_run) if history == "staged" else (base.state, base)
        targets, cyc = shear_path(float(amp), cycles, steps_per_quarter)
        keys0, vol0 = _keys(s), s.volume
        rows = []

        def record(st, g, run):
            ff = frictional_forces(st, mu)
            keys = _keys(st)
            rows.append((g, -float(ff.stress[a, b]), ff.pressure, float(np.log(st.volume / vol0)), int(ff.i.size),
                         _sliding(ff, mu), int(np.setdiff1d(keys0, keys).size),
                         int(np.setdiff1d(keys, keys0).size), bool(run.converged), float(run.residual),
                         int(run.iterations)))

        record(s, 0.0, first_run)
        g_now = 0.0
        for step, g in enumerate(targets):
            inc = np.eye(3)
            inc[a, b] = g - g_now
            r = compress(advance(s, cell=s.cell @ inc.T, friction=mu), s.grains, pressure=p_hold, **kw)
            s, g_now = r.state, float(g)
            its += int(r.iterations)
            record(s, g_now, r)
            if progress is not None:
                progress(k, step + 1, targets.size)
            current_run = r
        col = list(zip(*rows))
        loops.append(ShearLoop(
            amplitude=float(amp), strain=np.array(col[0]), stress=np.array(col[1]), pressure=np.array(col[2]),
            volumetric_strain=np.array(col[3]), cycle=np.concatenate([[0], cyc]), contacts=np.array(col[4], int),
            sliding_fraction=np.array(col[5]), contacts_lost=np.array(col[6], int),
            contacts_made=np.array(col[7], int), converged=np.array(col[8], bool),
            residual=np.array(col[9]), iterations=np.array(col[10], int)))
        all_ok = all_ok and bool(np.all(col[8]))
        current = s

    secant = np.zeros((amps.size, cycles))
    damping = np.zeros((amps.size, cycles))
    for k, lp in enumerate(loops):
        for c in range(cycles):
            rows_c = lp.cycle_rows(c + 1)
            secant[k, c], damping[k, c] = loop_secant_damping(lp.strain[rows_c], lp.stress[rows_c])
    return CyclicShearResult(
        amplitudes=amps, secant_shear=secant[:, -1].copy(), damping=damping[:, -1].copy(),
        modulus_reduction=secant[:, -1] / linear_shear, linear_shear=float(linear_shear), secant_by_cycle=secant,
        damping_by_cycle=damping,
        loop_closure=np.array([loop_closure(lp.stress[lp.cycle_rows(cycles)]) for lp in loops]),
        sliding_fraction=np.array([float(lp.sliding_fraction[lp.cycle_rows(cycles)].max()) for lp in loops]),
        contacts_lost=np.array([int(lp.contacts_lost.max()) for lp in loops]),
        contacts_made=np.array([int(lp.contacts_made.max()) for lp in loops]),
        start_sliding_fraction=_sliding(frictional_forces(base.state, mu), mu), converged=bool(all_ok),
        loops=tuple(loops),
        control=control, plane=plane, history=history, friction=mu, pressure=p_hold, cycles=cycles,
        steps_per_quarter=steps_per_quarter, force_tol=float(force_tol), pressure_tol=float(pressure_tol),
        iterations=its, wall_time=time.perf_counter() - t0)


# ----------------------------------------------------------------------------------------------------------
# Incremental response (seeds 001, 002)
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class IncrementalResponseResult:
    """Outcome of :func:`incremental_response` (module docstring).

    Attributes
    ----------
    reference_stress : ndarray, shape (3, 3)
        sigma_0 reached by the reference relaxation, compression positive [Pa].
    pressure, deviator : float
        p = tr(sigma_0)/3 and q = sigma_zz - (sigma_xx + sigma_yy)/2 of the reference [Pa].
    amplitudes : ndarray, shape (A,)
        Probe sizes Delta / p [-].
    directions : ndarray, shape (D,)
        theta of each probe in the (dp, dq) plane [rad].
    strain, irreversible : ndarray, shape (A, D, 2)
        (d eps_v, d eps_q) at the load end and after unloading, compression positive [-].
    strain_tensor, irreversible_tensor : ndarray, shape (A, D, 3, 3)
        The same as small-strain tensors, compression positive [-].
    irreversible_share : ndarray, shape (A,)
        max over directions of |d eps_p| / |d eps| (Frobenius) [-].
    yield_direction : ndarray, shape (A,)
        theta of the largest irreversible response [rad].
    flow_direction : ndarray, shape (A,)
        Direction of that irreversible strain in the (d eps_v, d eps_q) plane, atan2(d eps_q, d eps_v) [rad].
    elastic_limit_amplitude, elastic_limit_strain : float
        Delta / p [-] and max_theta |d eps| [-] where the share reaches ``threshold`` (log-log interpolation);
        nan when outside the probed range (``elastic_limit_status``).
    elastic_limit_status : str
        "found", "below-range" (the smallest probe already exceeds it) or "above-range" (never reached).
    threshold : float
        Irreversible share that ends the elastic domain [-].
    sliding_fraction : ndarray, shape (A, D)
        Sliding contacts (|f_t| >= ``MOBILISED`` mu f_n) at the load end [-].
    start_sliding_fraction : float
        The same for the reference [-].
    converged : bool
        The reference and every load and unload relaxation converged.
    iterations : int
        FIRE steps in all.
    friction : float
        mu [-].
    wall_time : float
        [s].
    """

    reference_stress: np.ndarray
    pressure: float
    deviator: float
    amplitudes: np.ndarray
    directions: np.ndarray
    strain: np.ndarray
    irreversible: np.ndarray
    strain_tensor: np.ndarray
    irreversible_tensor: np.ndarray
    irreversible_share: np.ndarray
    yield_direction: np.ndarray
    flow_direction: np.ndarray
    elastic_limit_amplitude: float
    elastic_limit_strain: float
    elastic_limit_status: str
    threshold: float
    sliding_fraction: np.ndarray
    start_sliding_fraction: float
    converged: bool
    iterations: int
    friction: float
    wall_time: float

    @property
    def elastic(self) -> np.ndarray:
        """Reversible part (d eps_v, d eps_q) = strain - irreversible, shape (A, D, 2) [-]."""
        return self.strain - self.irreversible


def _cell_strain(cell0: np.ndarray, cell: np.ndarray) -> np.ndarray:
    """Small strain of the cell change cell0 -> cell, compression positive: -(sym(F) - I), F^T = cell0^-1 cell."""
    f = (np.linalg.inv(cell0) @ cell).T
    return -(0.5 * (f + f.T) - np.eye(3))


def _invariants(eps: np.ndarray) -> np.ndarray:
    """(eps_v, eps_q) of a compression-positive strain tensor (module docstring)."""
    return np.array([np.trace(eps), 2.0 / 3.0 * (eps[2, 2] - 0.5 * (eps[0, 0] + eps[1, 1]))])


def elastic_limit(amplitudes, share, strain, threshold: float = ELASTIC_THRESHOLD) -> tuple[float, float, str]:
    """Where an increasing irreversible share first reaches ``threshold`` (log-log interpolation).

    Parameters
    ----------
    amplitudes : array_like, shape (A,)
        Increasing probe sizes [-].
    share : array_like, shape (A,)
        Irreversible share at each [-].
    strain : array_like, shape (A,)
        Strain response at each [-].
    threshold : float
        Share that ends the elastic domain [-], in (0, 1).

    Returns
    -------
    amplitude, strain : float
        At the crossing (nan outside the probed range).
    status : str
        "found", "below-range" or "above-range".

    >>> a, e, s = elastic_limit([1e-3, 1e-2, 1e-1], [0.01, 0.05, 0.5], [1e-6, 1e-5, 1e-4])
    >>> print(f"{a:.4e} {e:.4e} {s}")
    2.0000e-02 2.0000e-05 found
    """
    amp = np.asarray(amplitudes, float)
    sh = np.asarray(share, float)
    eps = np.asarray(strain, float)
    if not (0 < threshold < 1):
        raise ValueError(f"threshold = {threshold!r} is outside the allowed range (0, 1)")
    above = np.nonzero(sh >= threshold)[0]
    if above.size == 0:
        return float("nan"), float("nan"), "above-range"
    k = int(above[0])
    if k == 0:
        return float("nan"), float("nan"), "below-range"
    lo = max(sh[k - 1], np.finfo(float).tiny)
    w = (np.log(threshold) - np.log(lo)) / (np.log(sh[k]) - np.log(lo))
    a = float(np.exp(np.log(amp[k - 1]) + w * (np.log(amp[k]) - np.log(amp[k - 1]))))
    e = float(np.exp(np.log(eps[k - 1]) + w * (np.log(eps[k]) - np.log(eps[k - 1]))))
    return a, e, "found"


def incremental_response(state: PackState, friction: float, stress=None, amplitudes=PROBE_AMPLITUDES,
                         directions: int = 8, threshold: float = ELASTIC_THRESHOLD, force_tol: float = FORCE_TOL,
                         pressure_tol: float = PRESSURE_TOL, max_iterations: int | None = None,
                         progress=None) -> IncrementalResponseResult:
    """Load-unload stress probes in every direction of the (p, q) plane (module docstring; seed 001, Fig. 3).

    Parameters
    ----------
    state : PackState
        A relaxed pack (frictional, or made frictional by :func:`demobilised`).
    friction : float
        Coulomb coefficient mu [-], >= 0.
    stress : array_like (3, 3) or None
        Reference stress sigma_0, compression positive, diagonal (principal axes on the cell axes) [Pa]; None:
        isotropic at the state's contact mean stress.
    amplitudes : sequence of float
        Increasing probe sizes Delta / p [-], in (0, ``MAX_PROBE``].
    directions : int
        Probes per amplitude, theta = 2 pi k / directions [-], >= 1.
    threshold : float
        Irreversible share that ends the elastic domain [-], in (0, 1).
    force_tol, pressure_tol : float
        Relaxation tolerances [-] (:func:`pack.compress`, "axes" cell filter).
    max_iterations : int or None
        FIRE budget per relaxation; None: the engine's default.
    progress : callable or None
        Called as progress(done, total) after every probe.

    Returns
    -------
    IncrementalResponseResult
    """
    from pack.compress import compress
    from pack.interactions.mindlin import frictional_forces

    t0 = time.perf_counter()
    amps = _check_common(state, friction, force_tol, pressure_tol, amplitudes, MAX_PROBE)
    if np.any(np.diff(amps) <= 0):
        raise ValueError(f"amplitudes = {amps.tolist()!r} must increase strictly")
    nd = _count("directions", directions)
    if not (0 < threshold < 1):
        raise ValueError(f"threshold = {threshold!r} is outside the allowed range (0, 1)")
    mu = float(friction)
    state = replace(state, contact_law=replace(state.contact_law, friction=mu))
    if stress is None:
        sig0 = frictional_forces(state, mu).pressure * np.eye(3)
    else:
        sig0 = np.asarray(stress, float)
        if sig0.shape != (3, 3) or not np.all(np.isfinite(sig0)) or np.any(np.abs(sig0 - np.diag(np.diag(sig0))) > 0):
            raise ValueError(f"stress = {stress!r} must be a finite diagonal 3x3 array [Pa] (principal axes on the "
                             f"cell axes)")
    p0 = float(np.trace(sig0) / 3.0)
    if not (np.isfinite(p0) and p0 > 0) or np.any(np.diag(sig0) <= 0):
        raise ValueError(f"stress diagonal = {np.diag(sig0).tolist()!r} is outside the allowed range (0, inf) [Pa]")
    kw = dict(protocol="frictional", friction=mu, cell_dof="axes", force_tol=force_tol, pressure_tol=pressure_tol,
              max_iterations=max_iterations)
    ref = compress(state, state.grains, target_stress=sig0, **kw)
    ok, its = bool(ref.converged), int(ref.iterations)
    cell0 = ref.state.cell
    theta = 2.0 * np.pi * np.arange(nd) / nd
    dev = np.diag([-1.0 / 3.0, -1.0 / 3.0, 2.0 / 3.0])
    tot_t = np.zeros((amps.size, nd, 3, 3))
    irr_t = np.zeros((amps.size, nd, 3, 3))
    slide = np.zeros((amps.size, nd))
    done = 0
    for ka, amp in enumerate(amps):
        for kd, th in enumerate(theta):
            d_sigma = amp * p0 * (np.cos(th) * np.eye(3) + np.sin(th) * dev)
            load = compress(ref.state, ref.state.grains, target_stress=sig0 + d_sigma, **kw)
            unload = compress(load.state, ref.state.grains, target_stress=sig0, **kw)
            ok = ok and bool(load.converged and unload.converged)
            its += int(load.iterations + unload.iterations)
            tot_t[ka, kd] = _cell_strain(cell0, load.state.cell)
            irr_t[ka, kd] = _cell_strain(cell0, unload.state.cell)
            slide[ka, kd] = _sliding(frictional_forces(load.state, mu), mu)
            done += 1
            if progress is not None:
                progress(done, amps.size * nd)
    tot = np.array([[_invariants(e) for e in row] for row in tot_t])
    irr = np.array([[_invariants(e) for e in row] for row in irr_t])
    n_tot = np.linalg.norm(tot_t, axis=(2, 3))
    n_irr = np.linalg.norm(irr_t, axis=(2, 3))
    ratio = n_irr / np.where(n_tot > 0, n_tot, np.inf)
    share = ratio.max(axis=1)
    worst = np.argmax(n_irr, axis=1)
    flow = np.array([np.arctan2(irr[k, worst[k], 1], irr[k, worst[k], 0]) for k in range(amps.size)])
    lim_a, lim_e, status = elastic_limit(amps, share, n_tot.max(axis=1), threshold)
    return IncrementalResponseResult(
        reference_stress=frictional_forces(ref.state, mu).stress, pressure=p0,
        deviator=float(sig0[2, 2] - 0.5 * (sig0[0, 0] + sig0[1, 1])), amplitudes=amps, directions=theta,
        strain=tot, irreversible=irr, strain_tensor=tot_t, irreversible_tensor=irr_t, irreversible_share=share,
        yield_direction=theta[worst], flow_direction=flow, elastic_limit_amplitude=lim_a,
        elastic_limit_strain=lim_e, elastic_limit_status=status, threshold=float(threshold),
        sliding_fraction=slide, start_sliding_fraction=_sliding(frictional_forces(ref.state, mu), mu),
        converged=bool(ok),
        iterations=its, friction=mu, wall_time=time.perf_counter() - t0)
