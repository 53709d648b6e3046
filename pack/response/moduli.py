"""Elastic moduli of a relaxed pack: linear response and strain probe (S4 Sec. 5.2).

Reported tensor: ``stiffness`` is the tangent of the contact (Cauchy) stress of S4 eq. 22 with respect to the
small strain at the prestressed state, d sigma / d epsilon (Voigt 11, 22, 33, 23, 13, 12, engineering shear,
tension positive inside this module) — what a vanishing-amplitude strain probe measures. It differs from the
Wallace/Birch (wave-propagation) coefficients by terms of order the stress (Wallace 1970, Solid State Physics
25, 301; Birch 1938), i.e. ~p / C ~ overlap / diameter; each comparison says which it uses.

``linear-response`` (the default)
    Assemble H and the affine forces F of the six unit strains (:mod:`pack.response.stiffness`), solve H X = F
    and take C = C_affine - F^T H^+ F / V (Makse et al. 2004, Phys. Rev. E 70, 061302; Maloney & Lemaitre 2006,
    Phys. Rev. E 74, 016118, eq. 9). ``geometric_stiffness=True`` (the default) includes the prestress: the
    transverse term -(f_n/|l|) P in H, F and C_affine and the change of volume and branch vectors under strain,
    d sigma = C_E d eps - tr(d eps) sigma + sym(sigma d eps). For normal springs only (frictionless packs,
    Walton "smooth") this halves G against the network's spring stiffness; with Mindlin springs it changes
    the moduli by ~overlap / diameter. ``geometric_stiffness=False`` gives the spring network's stiffness, the
    quantity S4 eq. 27 and ``emt.affine_stiffness`` describe (an idealisation the caller names). Frictional
    packs keep mechanisms — chains of grains rolling on each other without slip, zero modes of the springs that
    the prestress makes unstable; the prestressed tangent holds them (:func:`pack.response.stiffness.solve_held`,
    reported as ``removed.zero_modes``), the spring stiffness solves the consistent singular system by iterated
    Tikhonov refinement (:func:`pack.response.stiffness.solve_nonaffine`).

``strain-probe``
    Apply +-strain to the cell (positions affine), re-relax at fixed cell, C e_k = (sigma(+) - sigma(-)) / (2
    strain). A frictional state (``friction`` from its contact law by default) is re-relaxed by the relaxation
    engine itself (:func:`pack.response.probe.relaxation_probe`: THE Coulomb update, contacts slide, open and
    form), which converges to ``RELAXATION_PROBE_FORCE_TOL``; other states by Newton on the nonlinear contacts
    (:func:`pack.response.probe.relax_fixed_cell`, mechanisms held). ``network="fixed"`` (Newton only) lets only
    the start contacts interact — the tangent of the start network, which the linear response computes;
    ``"free"`` lets closing pairs interact (a secant including contact making).

A bonded state (:mod:`pack.interactions.bonds`) adds its intact bonds in parallel with the contacts (their
normal, shear, bending and twisting springs; :func:`pack.interactions.bonds.bonded_springs`); its strain probes
are relaxation probes (the bonds may break in them).

Rattlers (the rule of the model's contact law, :func:`pack.network.rattler_min_contacts`: fewer than 4 contacts
without tangential springs, fewer than 2 with them, an intact bond counting as two; iterative removal) are
removed with their contacts, one load-bearing grain's translation is pinned (rigid translations) and exactly
floppy spins are pinned; all of it is reported in ``ModuliResult.removed``. The pack's pressure p = -tr(sigma)/3
is compression positive.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from emt import IsotropicAverageResult, isotropic_moduli
from pack.interactions.bonds import bonded_springs, intact_bond_pairs
from pack.network import rattler_min_contacts
from pack.state import Contacts, PackState
from pack.response.probe import prepare_probe, relax_fixed_cell, relaxation_probe, start_imbalance
from pack.response.stiffness import (
    NonaffineSolution,
    assemble_stiffness,
    contact_network_springs,
    fast_contacts,
    find_rattlers,
    reduced_matrix,
    solve_held,
    solve_nonaffine,
    spring_mechanisms,
    tensor_to_voigt_stress,
    voigt_unit_strain,
)

__all__ = [
    "isotropic_projection",
    "RemovedDofs",
    "ProbeRecord",
    "ModuliResult",
    "moduli",
    "contact_stress",
    "SweepRow",
    "SweepResult",
    "strain_sweep",
    "PressureScalingResult",
    "fixed_network_scaling",
    "reprepared_scaling",
    "TheoryRow",
    "TheoryComparisonResult",
    "compare_with_theory",
    "AccuracyRow",
    "AccuracyStudyResult",
    "moduli_accuracy_study",
]

#: ``friction`` default of :func:`moduli`: the Coulomb coefficient of the state's contact law (sliding allowed in
#: the strain probe of a frictional pack, as a probe or a wave sees it), none for a frictionless state.
USE_STATE = "state"
#: Force tolerance of a frictional pack's relaxation probes (:func:`pack.response.probe.relaxation_probe`): their
#: residual is ~1e-5 of the forces a 1e-7 probe induces, so the unbalanced forces bias the moduli by < 1e-4.
RELAXATION_PROBE_FORCE_TOL = 1e-9
#: Newton force tolerance of the strain probe when none is given: max residual force / mean normal force.
#: 1e-10 keeps the probe's stress error (~ tol * p) far below a 1e-7 strain times the modulus.
DEFAULT_FORCE_TOL = 1e-10
#: Times a failed continuation step of the fixed-network compression is retried with half the increment.
MAX_CONTINUATION_HALVINGS = 6


def isotropic_projection(stiffness) -> IsotropicAverageResult:
    """Voigt/Reuss/Hill isotropic moduli [Pa] of the symmetric part of a 6x6 Voigt stiffness [Pa].

    Thin wrapper of ``emt.isotropic_moduli`` (Hill 1952; the one definition), applied to
    (C + C^T)/2 because a strain probe's matrix is symmetric only to its numerical error.

    >>> c = np.zeros((6, 6)); c[:3, :3] = 2e9; c[range(3), range(3)] = 6e9; c[range(3, 6), range(3, 6)] = 2e9
    >>> p = isotropic_projection(c)      # lambda = 2 GPa, mu = 2 GPa: K = 10/3 GPa, G = 2 GPa
    >>> print(f"{p.hill.bulk:.6e} {p.hill.shear:.6e}")
    3.333333e+09 2.000000e+09
    """
    c = np.asarray(stiffness, dtype=float)
    if c.shape != (6, 6):
        raise ValueError(f"stiffness has shape {c.shape}; allowed: (6, 6)")
    return isotropic_moduli(0.5 * (c + c.T))


@dataclass(frozen=True)
class RemovedDofs:
    """What was removed or pinned to make H non-singular (said explicitly).

    Attributes
    ----------
    rattlers : ndarray of int
        Grains removed with all their dofs and contacts (iterative rule ``rule``).
    rule : str
        The rattler rule used.
    pinned_grain : int
        Grain whose translation was pinned (removes the 3 rigid translations).
    spin_pins : int
        Floppy spin directions pinned (grains whose contacts are all collinear).
    removed_contacts : int
        Contacts touching a rattler, removed.
    regularization : float
        Diagonal shift s of the factorised matrix H + s I [N/m]; on the direct path it is removed again
        by iterative refinement (the solution is H^+ F, see pack.response.probe.solve_nonaffine); 0 if none.
    zero_modes : int
        (Near-)zero-energy modes left after rattler removal and spin pinning (pivots of H + s I below
        pack.response.probe.ZERO_PIVOT_FACTOR * s): multi-grain rolling modes of frictional packs. The
        affine forces do not load them when the solve converged; 0 when not measured (CG, probe).
    """

    rattlers: np.ndarray
    rule: str
    pinned_grain: int
    spin_pins: int
    removed_contacts: int
    regularization: float
    zero_modes: int = 0

    @property
    def rattler_count(self) -> int:
        return int(self.rattlers.size)


@dataclass(frozen=True)
class ProbeRecord:
    """One strain probe (one Voigt component, one sign).

    Attributes
    ----------
    component : int
        Voigt index 0..5 (11, 22, 33, 23, 13, 12).
    strain : float
        Signed amplitude [-] (engineering shear for 3..5).
    contacts_made, contacts_lost, sliding : int
        Contact changes against the start state: pairs overlapping at the end that were not in contact
        at the start (with ``network="fixed"`` these carry no force — contacts that would have been
        made), start contacts open at the end, contacts at the Coulomb cap.
    converged : bool
    residual : float
        Relative force residual [-].
    iterations : int
        Newton iterations.
    """

    component: int
    strain: float
    contacts_made: int
    contacts_lost: int
    sliding: int
    converged: bool
    residual: float
    iterations: int


@dataclass(frozen=True)
class ModuliResult:
    """Elastic moduli of a pack.

    Attributes
    ----------
    stiffness : ndarray, shape (6, 6)
        Voigt stiffness (11, 22, 33, 23, 13, 12; engineering shear) [Pa].
    affine : ndarray, shape (6, 6)
        Affine stiffness of the same contacts (S4 eq. 27) [Pa].
    isotropic, affine_isotropic : emt.IsotropicAverageResult
        Voigt/Reuss/Hill projections of ``stiffness`` and ``affine`` (``.voigt``, ``.reuss``, ``.hill``).
    method : str
        "linear-response" or "strain-probe".
    tangential, geometric_stiffness : bool
        Model switches.
    removed : RemovedDofs
        Rattlers and pins.
    probes : tuple of ProbeRecord
        Per-probe details (empty for linear response).
    pressure : float
        Mean contact stress of the input state, compression positive [Pa].
    contacts : int
        Load-bearing contacts used.
    converged : bool
        All solves converged.
    residual : float
        Worst relative residual of the solves [-].
    iterations : int
        Total solver iterations (1 per direct solve; Newton iterations summed for probes).
    strain : float
        Probe amplitude [-] (nan for linear response).
    wall_time : float
        [s].
    solver : str
        Linear response: "direct" (sparse LU) or "cg" (pack.response.probe.solve_nonaffine); "" for probes.
    network : str
        Strain probe: "free" or "fixed" contact network (module docstring); "" for linear response.
    friction : float or None
        Coulomb coefficient the strain probe slid with [-]; None without sliding.
    factor_nonzeros : int
        Linear response on the direct path: non-zeros of the LU factors (memory ~12 bytes each); else 0.
    """

    stiffness: np.ndarray
    affine: np.ndarray
    isotropic: IsotropicAverageResult
    affine_isotropic: IsotropicAverageResult
    method: str
    tangential: bool
    geometric_stiffness: bool
    removed: RemovedDofs
    probes: tuple = field(default=())
    pressure: float = float("nan")
    contacts: int = 0
    converged: bool = False
    residual: float = float("nan")
    iterations: int = 0
    strain: float = float("nan")
    wall_time: float = 0.0
    solver: str = ""
    factor_nonzeros: int = 0
    network: str = ""
    friction: float | None = None

    @property
    def bulk(self) -> float:
        """Hill bulk modulus K [Pa]."""
        return float(self.isotropic.hill.bulk)

    @property
    def shear(self) -> float:
        """Hill shear modulus G [Pa]."""
        return float(self.isotropic.hill.shear)

    @property
    def bulk_voigt(self) -> float:
        """Voigt bulk modulus [Pa]."""
        return float(self.isotropic.voigt.bulk)

    @property
    def shear_voigt(self) -> float:
        """Voigt shear modulus [Pa]."""
        return float(self.isotropic.voigt.shear)

    @property
    def bulk_reuss(self) -> float:
        """Reuss bulk modulus [Pa]."""
        return float(self.isotropic.reuss.bulk)

    @property
    def shear_reuss(self) -> float:
        """Reuss shear modulus [Pa]."""
        return float(self.isotropic.reuss.shear)

    @property
    def nonaffine_share_bulk(self) -> float:
        """1 - K / K_affine (Hill) [-]."""
        return 1.0 - self.bulk / float(self.affine_isotropic.hill.bulk)

    @property
    def nonaffine_share_shear(self) -> float:
        """1 - G / G_affine (Hill) [-]."""
        return 1.0 - self.shear / float(self.affine_isotropic.hill.shear)

    @property
    def nonaffine_share(self) -> float:
        """||C_affine - C||_F / ||C_affine||_F: share of the affine stiffness removed by relaxation [-]."""
        return float(np.linalg.norm(self.affine - self.stiffness) / np.linalg.norm(self.affine))

    @property
    def contacts_changed(self) -> int:
        """Probes in which any contact was made, lost or sliding."""
        return int(sum(1 for p in self.probes if p.contacts_made or p.contacts_lost or p.sliding))


def contact_stress(state: PackState, network=None) -> np.ndarray:
    """Contact stress sigma = -(1/V) sum f_n n (x) l of the normal forces, TENSION positive [Pa] (S4 eq. 22)."""
    net = contact_network_springs(state, tangential=False) if network is None else network
    fl = np.einsum("m,ma,mb->ab", net.normal_force, net.normal, net.branch)
    return -0.5 * (fl + fl.T) / state.volume


def _stress_correction(sigma: np.ndarray) -> np.ndarray:
    """Voigt matrix of -tr(e) sigma + sym(sigma e) for the six unit strains [Pa] (Cauchy stress tangent)."""
    out = np.zeros((6, 6))
    for k in range(6):
        e = voigt_unit_strain(k)
        se = sigma @ e
        out[:, k] = tensor_to_voigt_stress(-np.trace(e) * sigma + 0.5 * (se + se.T))
    return out


#: Relative residual of the bordered (mechanisms held) solve below which it counts as converged [-]: the moduli
#: are a quadratic form of the solution, so 1e-8 leaves them exact to ~1e-16 relative.
HELD_SOLVE_TOL = 1e-8


def _solve_mechanisms_held(state: PackState, net, system, kept: np.ndarray) -> NonaffineSolution:
    """H^-1 F of the prestressed system with the spring network's mechanisms held (module docstring)."""
    spring_sys = assemble_stiffness(state.n, net, state.volume, rotations=True, geometric_stiffness=False)
    h_s, pins = reduced_matrix(spring_sys, kept)
    scale = np.where((kept % 6) >= 3, 1.0 / float(np.mean(state.radii)), 1.0)
    mech = spring_mechanisms(h_s, scale)
    if mech.shape[1] == 0:  # no mechanism: the prestressed H is positive semi-definite (an energy minimum)
        return solve_nonaffine(system, kept)
    h, _ = reduced_matrix(system, kept)
    f = system.affine_forces[kept]
    x, res = solve_held(h, f, mech, scale)
    if not np.all(np.isfinite(x)):
        raise ArithmeticError(f"the prestressed linear response with {mech.shape[1]} mechanisms held gave "
                              f"non-finite displacements (bordered solve residual {res:.3e})")
    full = np.zeros_like(system.affine_forces)
    full[kept] = x
    corr = f.T @ x
    return NonaffineSolution(displacements=full, correction=0.5 * (corr + corr.T), residual=res,
                             converged=bool(res < HELD_SOLVE_TOL), iterations=1,
                             solver="direct-held", spin_pins=pins, regularization=0.0, zero_modes=int(mech.shape[1]))


def _check_common(method: str, strain: float) -> None:
    if method not in ("linear-response", "strain-probe"):
        raise ValueError(f"method = {method!r}; allowed: 'linear-response', 'strain-probe'")
    if not (np.isfinite(strain) and 0 < strain < 0.1):
        raise ValueError(f"strain = {strain!r} is outside the allowed range (0, 0.1)")


def moduli(state: PackState, method: str = "linear-response", tangential: bool = True,
           geometric_stiffness: bool = True, strain: float = 1e-7, force_tol: float | None = None,
           friction: float | None = USE_STATE, max_iterations: int = 50, min_contacts: int | None = None,
           network: str = "free", contacts: Contacts | None = None, solver: str = "auto",
           reference: str | None = None) -> ModuliResult:
    """Full 6x6 stiffness and isotropic moduli of a relaxed pack.

    Parameters
    ----------
    state : PackState
        A relaxed pack (forces balanced).
    method : {"linear-response", "strain-probe"}
        See the module docstring.
    tangential : bool
        Mindlin tangential springs and grain rotations (6 dof per grain) if True; normal springs and 3
        dof per grain otherwise.
    geometric_stiffness : bool
        Linear response only: the tangent of the prestressed pack (default, what a probe measures) or, False,
        the spring network's stiffness (module docstring). The strain probe always contains the prestress.
    strain : float
        Probe amplitude [-] in (0, 0.1) (engineering shear for shear components).
    force_tol : float or None
        Probe tolerance: max residual force / mean normal force [-]; None: ``DEFAULT_FORCE_TOL`` (Newton) or
        ``RELAXATION_PROBE_FORCE_TOL`` (relaxation probes of a frictional state).
    friction : float, None or "state"
        Coulomb coefficient mu [-] of the probe's sliding; None: springs never slide; "state" (default): the
        state's contact law (frictional states slide, frictionless ones have none).
    max_iterations : int
        Newton iteration cap per probe.
    min_contacts : int or None
        Rattler threshold (default: :func:`pack.network.rattler_min_contacts` of the model, 4 without
        tangential springs, 2 with).
    network : {"free", "fixed"}
        Probe only: "fixed" lets only the start contacts interact (tangent modulus of the start network,
        the elastic modulus the linear response computes; contacts that would have been made are still
        counted in the ProbeRecords); "free" lets pairs that close during the probe interact (secant
        response including contact making). See the module docstring.
    reference : {"relax", "dead-load", "none"} or None
        Newton probe only: how the input's residual imbalance (of order the preparation's force tolerance)
        is kept out of the probes. "relax": first re-relax the unstrained state in the probe's own model to
        ``force_tol`` and start every probe from it (its convergence, residual and iterations count in
        the result's); "dead-load": hold the start imbalance as a constant external load
        (pack.response.probe.start_imbalance), so the start state is an exact equilibrium — needed for
        frictional packs, whose multi-grain rolling zero modes make a re-relaxation below the
        preparation tolerance ill-posed; "none": relax each probe from the affinely strained input.
        None (default): "dead-load" for a state with stored tangential springs, "relax" otherwise.
    contacts : pack.state.Contacts or None
        Linear response only: the contacts to use (default: every touching pair of ``state``).
    solver : {"auto", "direct", "cg"}
        Linear solver: "auto" picks sparse LU (pack.linalg.SymmetricLU) up to
        pack.response.probe.direct_solver_limit dofs (measured crossover, DIRECT_SOLVER_MAX_DOFS for the linear
        response, NEWTON_DIRECT_MAX_DOFS for the probe's Newton steps) and block-Jacobi CG above.

    Returns
    -------
    ModuliResult

    Raises
    ------
    ArithmeticError
        When the prestressed linear response cannot be computed: the spring network's mechanisms could not be
        isolated (pack.response.stiffness.spring_mechanisms) or the held solve gave non-finite displacements.
    """
    _check_common(method, strain)
    if isinstance(friction, str) and friction == USE_STATE:
        friction = state.contact_law.friction if (tangential and state.contact_law.frictional) else None
    if reference is None:
        reference = "dead-load" if state.springs is not None else "relax"
    if reference not in ("relax", "dead-load", "none"):
        raise ValueError(f"reference = {reference!r}; allowed: 'relax', 'dead-load', 'none'")
    if network not in ("free", "fixed"):
        raise ValueError(f"network = {network!r}; allowed: 'free', 'fixed'")
    t0 = time.perf_counter()
    if method == "strain-probe" and contacts is not None:
        raise ValueError("contacts is only accepted by method='linear-response'")
    contacts = fast_contacts(state) if contacts is None else contacts
    net_all = contact_network_springs(state, contacts, tangential=tangential)
    mc = rattler_min_contacts(tangential) if min_contacts is None else min_contacts
    bi, bj = intact_bond_pairs(state)
    if state.bonds is not None:  # bonds in parallel with the contacts; a bond counts as two contacts (pack.network)
        if not tangential or (method == "strain-probe" and friction is None):
            raise ValueError("a bonded state needs tangential=True (bonds carry moments) and, for strain probes, the "
                             "relaxation engine (friction from the state's contact law)")
        net_all = bonded_springs(state, net_all)
    rattler, keep = find_rattlers(state.n, np.concatenate([net_all.i, bi]), np.concatenate([net_all.j, bj]), mc)
    net = net_all.subset(keep[:net_all.count])
    sigma0 = contact_stress(state, net)
    pressure = float(-np.trace(sigma0) / 3.0)
    dpg = 6 if tangential else 3
    active = np.nonzero(~rattler)[0]
    if active.size == 0:
        raise ValueError("every grain is a rattler: the pack has no load-bearing network")
    rule = f"iterative removal of grains with fewer than {mc} contacts"
    system = assemble_stiffness(state.n, net, state.volume, rotations=tangential,
                                geometric_stiffness=geometric_stiffness)
    affine_e = system.affine
    if method == "linear-response":
        kept = (active[:, None] * dpg + np.arange(dpg)).ravel()[3:]
        if tangential and geometric_stiffness:
            sol = _solve_mechanisms_held(state, net, system, kept)
        else:
            sol = solve_nonaffine(system, kept, solver=solver)
        c = system.affine - sol.correction / state.volume
        affine = affine_e
        if geometric_stiffness:
            corr = _stress_correction(sigma0)
            c = c + corr
            affine = affine_e + corr
        removed = RemovedDofs(rattlers=np.nonzero(rattler)[0], rule=rule, pinned_grain=int(active[0]),
                              spin_pins=sol.spin_pins, removed_contacts=int(np.sum(~keep)),
                              regularization=sol.regularization, zero_modes=sol.zero_modes)
        return ModuliResult(stiffness=c, affine=affine, isotropic=isotropic_projection(c),
                            affine_isotropic=isotropic_projection(affine), method=method, tangential=tangential,
                            geometric_stiffness=geometric_stiffness, removed=removed, pressure=pressure,
                            contacts=net.count, converged=sol.converged, residual=sol.residual, iterations=sol.iterations,
                            wall_time=time.perf_counter() - t0, solver=sol.solver,
                            factor_nonzeros=sol.factor_nonzeros)
    # strain probe
    if tangential and friction is not None:
        return _relaxation_probes(state, friction, strain, force_tol, net, affine_e, pressure, rule, active, keep,
                                  t0)
    force_tol = DEFAULT_FORCE_TOL if force_tol is None else force_tol
    d_mean = 2.0 * float(np.mean(state.radii))
    margin = d_mean * (0.02 + 20.0 * strain)
    pn = prepare_probe(state, tangential=tangential, margin=margin, min_contacts=mc, network=network)
    c = np.zeros((6, 6))
    records = []
    lu = None
    q0 = None
    hold = start_imbalance(pn, friction) if reference == "dead-load" else None
    ref_ok, ref_res, ref_its = True, 0.0, 0
    if reference == "relax":
        ref, lu = relax_fixed_cell(pn, np.zeros((3, 3)), friction=friction, force_tol=force_tol,
                                   max_iterations=max_iterations, solver=solver)
        q0 = ref.displacements
        ref_ok, ref_res, ref_its = ref.converged, ref.residual, ref.iterations
    for k in range(6):
        sig = []
        for sgn in (1.0, -1.0):
            res, lu = relax_fixed_cell(pn, sgn * strain * voigt_unit_strain(k), friction=friction,
                                       force_tol=force_tol, max_iterations=max_iterations, lu=lu, solver=solver,
                                       start=q0, dead_load=hold)
            sig.append(tensor_to_voigt_stress(res.stress))
            records.append(ProbeRecord(component=k, strain=sgn * strain, contacts_made=res.contacts_made,
                                       contacts_lost=res.contacts_lost, sliding=res.sliding,
                                       converged=res.converged, residual=res.residual, iterations=res.iterations))
        c[:, k] = (sig[0] - sig[1]) / (2.0 * strain)
    removed = RemovedDofs(rattlers=np.nonzero(pn.removed)[0], rule=rule, pinned_grain=int(active[0]), spin_pins=0,
                          removed_contacts=int(np.sum(~keep)), regularization=0.0)
    return ModuliResult(stiffness=c, affine=affine_e, isotropic=isotropic_projection(c),
                        affine_isotropic=isotropic_projection(affine_e), method=method, tangential=tangential,
                        geometric_stiffness=True, removed=removed, probes=tuple(records), pressure=pressure,
                        contacts=net.count, converged=ref_ok and all(r.converged for r in records),
                        residual=max([ref_res] + [r.residual for r in records]),
                        iterations=ref_its + sum(r.iterations for r in records), strain=strain,
                        wall_time=time.perf_counter() - t0, network=network)


def _relaxation_probes(state, friction, strain, force_tol, net, affine_e, pressure, rule, active, keep, t0):
    """The strain probe of a frictional pack by the relaxation engine (module docstring, "strain-probe")."""
    tol = RELAXATION_PROBE_FORCE_TOL if force_tol is None else force_tol
    from pack.compress import compress
    from pack.interactions.mindlin import frictional_forces

    p_now = max(abs(frictional_forces(state, friction).pressure), np.finfo(float).tiny)
    base = compress(state, state.grains, pressure=p_now, protocol="frictional", friction=friction,
                    cell_dof="fixed", force_tol=tol)
    c = np.zeros((6, 6))
    records = []
    for k in range(6):
        sig = []
        for sgn in (1.0, -1.0):
            res = relaxation_probe(base.state, sgn * strain * voigt_unit_strain(k), friction, tol)
            sig.append(tensor_to_voigt_stress(res.stress))
            records.append(ProbeRecord(component=k, strain=sgn * strain, contacts_made=res.contacts_made,
                                       contacts_lost=res.contacts_lost, sliding=res.sliding,
                                       converged=res.converged, residual=res.residual, iterations=res.iterations))
        c[:, k] = (sig[0] - sig[1]) / (2.0 * strain)
    removed = RemovedDofs(rattlers=np.zeros(0, int), rule="none (the relaxation's own rule, pack.network)",
                          pinned_grain=-1, spin_pins=0, removed_contacts=0, regularization=0.0)
    return ModuliResult(stiffness=c, affine=affine_e, isotropic=isotropic_projection(c),
                        affine_isotropic=isotropic_projection(affine_e), method="strain-probe", tangential=True,
                        geometric_stiffness=True, removed=removed, probes=tuple(records), pressure=pressure,
                        contacts=net.count, converged=bool(base.converged and all(r.converged for r in records)),
                        residual=max([base.residual] + [r.residual for r in records]),
                        iterations=base.iterations + sum(r.iterations for r in records), strain=strain,
                        wall_time=time.perf_counter() - t0, network="free", friction=float(friction))


# ----------------------------------------------------------------------------------------------------
# Amplitude sweep of the strain probe
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepRow:
    """One amplitude of a strain-probe sweep.

    Attributes
    ----------
    strain : float
        Probe amplitude [-].
    bulk, shear : float
        Hill K and G from the probe [Pa].
    contacts_made, contacts_lost, sliding : int
        Summed over the 12 probes (6 components x 2 signs).
    converged : bool
    wall_time : float
        [s].
    """

    strain: float
    bulk: float
    shear: float
    contacts_made: int
    contacts_lost: int
    sliding: int
    converged: bool
    wall_time: float

    @property
    def contacts_changed(self) -> bool:
        """Any contact made, lost or sliding in any of the probes."""
        return bool(self.contacts_made or self.contacts_lost or self.sliding)


@dataclass(frozen=True)
class SweepResult:
    """Strain-probe amplitude sweep.

    Attributes
    ----------
    rows : tuple of SweepRow
        One per amplitude, ascending.
    first_change : float
        Smallest amplitude at which a contact was made, lost or slid [-] (nan if none).
    friction : float or None
        Coulomb coefficient used [-].
    wall_time : float
        [s].
    network : str
        Probe contact network, "free" or "fixed" (:func:`moduli`).
    """

    rows: tuple
    first_change: float
    friction: float | None
    wall_time: float
    network: str = "free"

    @property
    def strains(self) -> np.ndarray:
        return np.array([r.strain for r in self.rows])

    @property
    def bulk(self) -> np.ndarray:
        return np.array([r.bulk for r in self.rows])

    @property
    def shear(self) -> np.ndarray:
        return np.array([r.shear for r in self.rows])


def strain_sweep(state: PackState, strains=(1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3), tangential: bool = True,
                 friction: float | None = None, force_tol: float = DEFAULT_FORCE_TOL,
                 max_iterations: int = 100, network: str = "free", reference: str | None = None) -> SweepResult:
    """Strain probe at several amplitudes: flat where no contact changes, and where contacts start to change.

    Parameters
    ----------
    state : PackState
        Relaxed pack.
    strains : sequence of float
        Amplitudes [-], each in (0, 0.1); sorted ascending here.
    tangential : bool
        Tangential springs and rotations.
    friction : float or None
        Coulomb coefficient mu [-]: with it the tangential springs slide at |f_t| = mu f_n.
    force_tol : float
        Newton tolerance [-].
    max_iterations : int
        Newton cap per probe.
    network : {"free", "fixed"}
        Probe contact network (:func:`moduli`); "free" (default) shows where contacts start to change.
    reference : {"relax", "dead-load", "none"} or None
        Handling of the input's residual imbalance (:func:`moduli`; None: its default for the state).

    Notes
    -----
    With ``friction`` the probes run in the relaxation engine from the preparation's stored springs, so
    contacts that the preparation left on the Coulomb cone slide at any amplitude, and the secant moduli fall
    with the amplitude from the smallest one on (``contacts_changed`` of the rows says where).
    """
    t0 = time.perf_counter()
    rows = []
    for a in sorted(float(x) for x in strains):
        m = moduli(state, method="strain-probe", tangential=tangential, strain=a, force_tol=force_tol,
                   friction=friction, max_iterations=max_iterations, network=network, reference=reference)
        rows.append(SweepRow(strain=a, bulk=m.bulk, shear=m.shear,
                             contacts_made=sum(p.contacts_made for p in m.probes),
                             contacts_lost=sum(p.contacts_lost for p in m.probes),
                             sliding=sum(p.sliding for p in m.probes), converged=m.converged,
                             wall_time=m.wall_time))
    changed = [r.strain for r in rows if r.contacts_changed]
    return SweepResult(rows=tuple(rows), first_change=changed[0] if changed else float("nan"), friction=friction,
                       wall_time=time.perf_counter() - t0, network=network)


# ----------------------------------------------------------------------------------------------------
# Fixed-network compression: K, G ~ p^(1/3)
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PressureScalingResult:
    """Moduli of one contact network compressed without contact changes, or of re-prepared packs.

    Attributes
    ----------
    pressure : ndarray
        Mean stress of each state, compression positive [Pa].
    bulk, shear : ndarray
        Hill K and G (linear response) [Pa].
    coordination : ndarray
        Contacts per load-bearing grain 2 M / N_active [-].
    bulk_exponent, shear_exponent : float
        Slopes of log K and log G against log p (least squares) [-].
    contacts_changed : int
        Start contacts lost along the path (0 expected: compression only closes contacts).
    suppressed_contacts : int
        Most pairs that overlapped at a stage without belonging to the start network; they are not
        allowed to interact (that is what "fixed network" means). 0 for re-prepared packs.
    converged : bool
        All relaxations converged.
    wall_time : float
        [s].
    """

    pressure: np.ndarray
    bulk: np.ndarray
    shear: np.ndarray
    coordination: np.ndarray
    bulk_exponent: float
    shear_exponent: float
    contacts_changed: int
    suppressed_contacts: int
    converged: bool
    wall_time: float


def _exponent(p, y) -> float:
    return float(np.polyfit(np.log(p), np.log(y), 1)[0])


def fixed_network_scaling(state: PackState, volumetric_strains, tangential: bool = True,
                          force_tol: float = DEFAULT_FORCE_TOL, steps_per_stage: int = 4) -> PressureScalingResult:
    """Compress ONE pack isotropically without letting contacts change; linear-response K, G at each stage.

    Parameters
    ----------
    state : PackState
        Relaxed starting pack.
    volumetric_strains : sequence of float
        Cumulative compressive volumetric strains -tr(eps) [-] (each in [0, 0.3)), ascending; the cell
        rows are mapped by (1 - e/3) and the pack re-relaxed by Newton with Hertz normal forces and
        no-slip tangential springs accumulated from the start state (pack.response.probe.relax_fixed_cell).
    tangential : bool
        Moduli with tangential springs and rotations.
    force_tol : float
        Newton tolerance [-].
    steps_per_stage : int
        Continuation steps between stages (Newton from the previous stage).

    Notes
    -----
    Only the pairs touching at the start interact (``network="fixed"``); the no-slip springs keep the
    network from rearranging, so it is unchanged (``contacts_changed`` counts any start contact that
    opened anyway) and, the contacts being Hertzian, K and G follow p^(1/3) once the overlaps
    are dominated by the compression (S4 Sec. 5.2: "in the case of constant structure, G and K both vary
    as p^(1/3)").
    """
    t0 = time.perf_counter()
    strains = np.asarray(volumetric_strains, dtype=float)
    if np.any(strains < 0) or np.any(strains >= 0.3):
        raise ValueError(f"volumetric_strains = {strains.tolist()!r} is outside the allowed range [0, 0.3)")
    d_mean = 2.0 * float(np.mean(state.radii))
    # one network for the whole path: only the start contacts interact, tangential springs (no slip)
    # accumulate from the start, Newton continues from the previous step's solution
    pn = prepare_probe(state, tangential=True, margin=0.01 * d_mean, network="fixed")
    pairs0 = set(zip(pn.i[pn.initial].tolist(), pn.j[pn.initial].tolist()))
    done, q = 0.0, None
    pressures, bulks, shears, zs = [], [], [], []
    ok = True
    changed = 0
    suppressed = 0
    current = state
    for e in strains:
        for sub in np.linspace(done, e, steps_per_stage + 1)[1:]:
            # adaptive continuation: a Newton solve that fails from the previous solution is retried from
            # there with the strain increment halved (up to MAX_CONTINUATION_HALVINGS times); the tolerance
            # is never relaxed, and a step that still fails is reported through ``converged``.
            target, halvings = sub, 0
            while done < sub:
                if target <= 0:
                    done = target = sub
                    break
                res, _ = relax_fixed_cell(pn, (-target / 3.0) * np.eye(3), force_tol=force_tol,
                                          max_iterations=100, start=q)
                if not res.converged and halvings < MAX_CONTINUATION_HALVINGS:
                    target, halvings = 0.5 * (done + target), halvings + 1
                    continue
                ok &= res.converged
                q = res.displacements
                current = res.state
                done, target, halvings = target, sub, 0
        c = fast_contacts(current)
        now = set(zip(c.i.tolist(), c.j.tolist()))
        changed += len(pairs0 - now)          # start contacts lost (new overlaps do not interact)
        suppressed = max(suppressed, len(now - pairs0))
        keep = np.array([(a, b) in pairs0 for a, b in zip(c.i.tolist(), c.j.tolist())], bool)
        c = type(c)(i=c.i[keep], j=c.j[keep], branch=c.branch[keep], normal=c.normal[keep], overlap=c.overlap[keep])
        m = moduli(current, tangential=tangential, contacts=c)
        ok &= m.converged
        pressures.append(m.pressure); bulks.append(m.bulk); shears.append(m.shear)
        zs.append(2.0 * m.contacts / (current.n - m.removed.rattler_count))
    p, k, g = np.array(pressures), np.array(bulks), np.array(shears)
    return PressureScalingResult(pressure=p, bulk=k, shear=g, coordination=np.array(zs),
                                 bulk_exponent=_exponent(p, k), shear_exponent=_exponent(p, g),
                                 contacts_changed=int(changed), suppressed_contacts=int(suppressed),
                                 converged=bool(ok), wall_time=time.perf_counter() - t0)


# ----------------------------------------------------------------------------------------------------
# Comparison with effective medium theory
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TheoryRow:
    """Moduli of one pack next to the EMT models evaluated at the pack's own p, phi, Z. All moduli [Pa].

    Attributes
    ----------
    label : str
    pressure : float
        [Pa].
    solid_fraction : float
        [-].
    coordination : float
        Mechanical Z, rattlers removed iteratively [-]: ``pack.contact_network`` (4-contact rule), or, when
        that leaves no network (frictional packs with Z < 6), the 2-contact rule of frictional spheres.
    coordination_rule : str
        Which of the two.
    bulk_rough, shear_rough : float
        Pack linear response with Mindlin tangential springs (no slip) and rotations.
    bulk_smooth, shear_smooth : float
        Pack linear response with normal springs only (NaN when iterative removal of grains with fewer
        than 4 contacts leaves no network, as in frictional packs with Z < 6).
    hertz_mindlin, walton_rough, walton_smooth, digby, pair_fluctuation : emt.Moduli
        emt models (pair fluctuation: NaN below its validity limit Z ~ 5.1).
    """

    label: str
    pressure: float
    solid_fraction: float
    coordination: float
    coordination_rule: str
    bulk_rough: float
    shear_rough: float
    bulk_smooth: float
    shear_smooth: float
    hertz_mindlin: object
    walton_rough: object
    walton_smooth: object
    digby: object
    pair_fluctuation: object


@dataclass(frozen=True)
class TheoryComparisonResult:
    """Pack moduli against EMT (no tuning).

    Attributes
    ----------
    rows : tuple of TheoryRow
    digby_bond_ratio : float
        Bonded radius ratio a/R given to Digby's model [-] (an input, not fitted).
    wall_time : float
        [s].
    """

    rows: tuple
    digby_bond_ratio: float
    wall_time: float

    def table(self) -> list[tuple]:
        """Rows as plain tuples: (label, p, phi, Z, K_rough, G_rough, K_smooth, G_smooth, then K, G of
        Hertz-Mindlin, Walton rough, Walton smooth, Digby, pair fluctuation)."""
        out = []
        for r in self.rows:
            out.append((r.label, r.pressure, r.solid_fraction, r.coordination, r.bulk_rough, r.shear_rough,
                        r.bulk_smooth, r.shear_smooth,
                        *[float(v) for m in (r.hertz_mindlin, r.walton_rough, r.walton_smooth, r.digby,
                                             r.pair_fluctuation) for v in (m.bulk, m.shear)]))
        return out


def compare_with_theory(states, labels=None, digby_bond_ratio: float = 0.01) -> TheoryComparisonResult:
    """K and G of relaxed packs (linear response, rough and smooth) next to EMT at each pack's p, phi, Z.

    Parameters
    ----------
    states : sequence of PackState
        Relaxed packs (single material: the first grain is used for the EMT models).
    labels : sequence of str, optional
        Row labels (e.g. protocol and target pressure).
    digby_bond_ratio : float
        Digby's initial bonded radius ratio a/R [-], in [0, 1) (an input of the model, not fitted).

    Notes
    -----
    Models (emt): Hertz-Mindlin with no_slip_fraction = 1, Walton rough and smooth, Digby, and the
    Jenkins et al. (2005) pair-fluctuation closed form (frictionless; NaN below Z ~ 5.1). The pack's
    "rough" moduli use Mindlin no-slip springs on every contact, its "smooth" ones normal springs only.
    """
    import emt
    from pack.network import contact_network

    t0 = time.perf_counter()
    rows = []
    labels = list(labels) if labels is not None else [f"pack {k}" for k in range(len(states))]
    for lab, s in zip(labels, states):
        rough = moduli(s, tangential=True)
        try:
            smooth = moduli(s, tangential=False)
            k_s, g_s = smooth.bulk, smooth.shear
        except ValueError:   # below Z = 6 a normal-spring network has no rigid cluster at all
            k_s, g_s = float("nan"), float("nan")
        net = contact_network(s)
        z = float(net.coordination)
        rule = "pack.contact_network (frictionless 4-contact rattler rule)"
        if not z > 0:   # frictional packs below Z = 6: the 2-contact rule of frictional spheres
            z = 2.0 * rough.contacts / (s.n - rough.removed.rattler_count)
            rule = rough.removed.rule
        phi = float(s.solid_fraction)
        p = rough.pressure
        g = s.grains[0]
        rows.append(TheoryRow(
            label=str(lab), pressure=p, solid_fraction=phi, coordination=z, coordination_rule=rule,
            bulk_rough=rough.bulk, shear_rough=rough.shear, bulk_smooth=k_s, shear_smooth=g_s,
            hertz_mindlin=emt.hertz_mindlin_moduli(g, p, phi, z, no_slip_fraction=1.0),
            walton_rough=emt.walton_moduli(g, p, phi, z, variant="rough"),
            walton_smooth=emt.walton_moduli(g, p, phi, z, variant="smooth"),
            digby=emt.digby_moduli(g, p, phi, z, digby_bond_ratio),
            pair_fluctuation=emt.pair_fluctuation_moduli(g, p, phi, z, on_invalid="nan")))
    return TheoryComparisonResult(rows=tuple(rows), digby_bond_ratio=digby_bond_ratio,
                                  wall_time=time.perf_counter() - t0)


# ----------------------------------------------------------------------------------------------------
# Accuracy costs time: strain probe against the linear response
# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AccuracyRow:
    """One strain-probe setting against the linear-response reference.

    Attributes
    ----------
    force_tol : float
        Newton tolerance [-].
    strain : float
        Probe amplitude [-].
    bulk_error, shear_error : float
        |K/K_ref - 1|, |G/G_ref - 1| [-].
    stiffness_error : float
        max |C - C_ref| / max |C_ref| [-].
    newton_iterations : int
        Summed over the 12 probes.
    converged : bool
    wall_time : float
        [s].
    """

    force_tol: float
    strain: float
    bulk_error: float
    shear_error: float
    stiffness_error: float
    newton_iterations: int
    converged: bool
    wall_time: float


@dataclass(frozen=True)
class AccuracyStudyResult:
    """Error and wall time of the strain probe, and time of the linear response itself.

    Attributes
    ----------
    rows : tuple of AccuracyRow
    reference_wall_time : float
        Linear response with the geometric term (the probe's exact tangent) [s].
    network_wall_time : float
        Linear response without it [s].
    reference_solver : str
        "direct" or "cg".
    grains : int
    tangential : bool
    """

    rows: tuple
    reference_wall_time: float
    network_wall_time: float
    reference_solver: str
    grains: int
    tangential: bool


def moduli_accuracy_study(state: PackState, force_tols=(1e-4, 1e-6, 1e-8, 1e-10), strains=(1e-8, 1e-7, 1e-6, 1e-5),
                          tangential: bool = True) -> AccuracyStudyResult:
    """Strain-probe error against the linear response over force tolerances x amplitudes, with wall times.

    Parameters
    ----------
    state : PackState
        Relaxed pack.
    force_tols : sequence of float
        Newton tolerances [-].
    strains : sequence of float
        Probe amplitudes [-].
    tangential : bool
        Tangential springs and rotations.

    Notes
    -----
    The reference is the linear response WITH the geometric term, the exact tangent of the stress the
    probe measures (module docstring); the network-only linear response is timed too.

    Measured on a 4000-grain pack (2 x 2 x 2 replica of pack.compress(500 grains, seed 1, 1e5 Pa),
    tangential springs, machine loaded by 3-4 processes on 2 cores): linear response 3.1 s (CG);
    stiffness_error of the probe 2.7e-1 at (force_tol 1e-4, strain 1e-8) — the tolerance dominates —,
    1.0e-5 at (1e-6, 1e-7), 1.4e-8 at (1e-8, 1e-7), 4.5e-9 at (1e-10, 1e-8); at 1e-5 strain 3.1e-4 for
    every tolerance (nonlinearity dominates); probe wall times 3-170 s.
    """
    t0 = time.perf_counter()
    ref = moduli(state, tangential=tangential, geometric_stiffness=True)
    t1 = time.perf_counter()
    moduli(state, tangential=tangential)
    t2 = time.perf_counter()
    rows = []
    scale = np.max(np.abs(ref.stiffness))
    for tol in force_tols:
        for a in strains:
            m = moduli(state, method="strain-probe", tangential=tangential, strain=a, force_tol=tol)
            rows.append(AccuracyRow(force_tol=float(tol), strain=float(a), bulk_error=abs(m.bulk / ref.bulk - 1),
                                    shear_error=abs(m.shear / ref.shear - 1),
                                    stiffness_error=float(np.max(np.abs(m.stiffness - ref.stiffness)) / scale),
                                    newton_iterations=m.iterations, converged=m.converged, wall_time=m.wall_time))
    return AccuracyStudyResult(rows=tuple(rows), reference_wall_time=t1 - t0, network_wall_time=t2 - t1,
                               reference_solver=ref.solver, grains=state.n,
                               tangential=tangential)


def reprepared_scaling(states, tangential: bool = True) -> PressureScalingResult:
    """Effective pressure exponent of packs prepared separately at each pressure (contacts free to change).

    Parameters
    ----------
    states : sequence of PackState
        Relaxed packs of the same protocol at different pressures (e.g. ``pack.compress`` outputs).
    tangential : bool
        Moduli with tangential springs and rotations.

    Notes
    -----
    Z grows with p along such a series, so the fitted exponent exceeds the fixed-network 1/3
    (S4 Sec. 5.2, eq. 34 and Fig. 5).
    """
    t0 = time.perf_counter()
    ms = [moduli(s, tangential=tangential) for s in states]
    p = np.array([m.pressure for m in ms])
    k = np.array([m.bulk for m in ms])
    g = np.array([m.shear for m in ms])
    z = np.array([2.0 * m.contacts / (s.n - m.removed.rattler_count) for m, s in zip(ms, states)])
    return PressureScalingResult(pressure=p, bulk=k, shear=g, coordination=z, bulk_exponent=_exponent(p, k),
                                 shear_exponent=_exponent(p, g), contacts_changed=0, suppressed_contacts=0,
                                 converged=all(m.converged for m in ms), wall_time=time.perf_counter() - t0)
