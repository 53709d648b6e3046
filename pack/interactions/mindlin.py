"""The Mindlin tangential interaction with the one Coulomb update, and the frictional pack system built on it.

For a pair i -> j with unit normal n (from i to j), overlap delta and elastic spring displacement u (in the
tangent plane; the single definition of the contact law is :mod:`emt.contact`):

.. math::

    \\mathbf f_j = f_n \\mathbf n + \\mathbf f_t, \\qquad f_n = \\tfrac43 E^* \\sqrt{R^*}\\,\\delta^{3/2}, \\qquad
    \\mathbf f_t = -k_t \\mathbf u, \\quad k_t = 8 G^* \\sqrt{R^* \\delta}, \\qquad |\\mathbf f_t| \\le \\mu f_n

(Hertz: Johnson 1985 eq. 4.23; Mindlin no-slip stiffness: Johnson 1985 eq. 7.33; the Coulomb cone as in the
DEM of Cundall & Strack 1979, Géotechnique 29(1), eq. 8). The spring increment of a step is the tangential
part of the relative displacement of the contact point,

.. math::

    \\Delta\\mathbf u = \\Delta\\mathbf l - (\\ell_i \\Delta\\boldsymbol\\theta_i + \\ell_j \\Delta\\boldsymbol\\theta_j)
    \\times \\mathbf n, \\qquad \\ell_i = r_i - \\delta/2, \\ \\ell_j = r_j - \\delta/2,

with the branch vector l including the affine cell change; the lever arms place the contact point at the
centre of the overlap lens. Before the increment is added the stored spring is projected onto the new tangent
plane and rescaled to its old length (rotation with the contact plane; Luding 2008, Granular Matter 10, 235,
eq. 15, the rigid spin about n neglected); a trial force beyond the cone is shortened to the cone (sliding).
This update (:func:`tangential_spring_step`, compiled as ``_pair_tangential``) is THE Coulomb update of the
toolkit: relaxation, strain probes, cycles and :func:`advance` all use it. Forces on i are -f_j; torques are
T_i = -l_i n x f_t and T_j = -l_j n x f_t, so a pair conserves angular momentum exactly (l_i + l_j = |l|).
Springs live on the pairs of the neighbour list, are carried over a rebuild by their pair (i, j) (the cell
must hold one periodic image per pair in reach: width > 2 (2 r_max + skin)), start from zero when a contact
forms during a step, and are deleted when it opens. A pack's springs and rotations travel in its
:class:`pack.state.PackState` (``springs``, ``rotations``, ``contact_law``), so the next step continues the
same history. Friction mu = 0 makes every tangential force and torque exactly zero.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np

from emt import contact
from pack.interactions.hertz import (_contact_radius, _hertz_force, _hertz_stiffness, _in_contact, _jit_contact_law,
                                     _overlap, _sep)
from pack.network import rattler_min_contacts
from pack.neighbours import _cell_strain2, _max_disp2, perpendicular_widths
from pack.state import Bonds, ContactLaw, PackState, TangentialSprings, spring_forces
from pack.minimize.fire import _fire_update
from pack.minimize.lbfgs_kernel import _inv3
from pack.system import System, _rattler_residual

__all__ = ["FrictionalEval", "FrictionalForces", "FrictionalSystem", "tangential_spring_step", "frictional_forces",
           "advance", "check_one_image"]

_mindlin_stiffness = _jit_contact_law(contact.mindlin_stiffness, contact_radius=_contact_radius)


# --------------------------------------------------------------------------------------------------------
# One pair: the tangential spring update (physics for one pair; the kernel lifts it to the pack).
@numba.njit(cache=True)
def _pair_tangential(u0, u1, u2, du0, du1, du2, n0, n1, n2, kt, fn, mu):
    # project the stored spring on the current tangent plane, keep its length (rotation with the plane)
    old = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    un = u0 * n0 + u1 * n1 + u2 * n2
    u0 -= un * n0
    u1 -= un * n1
    u2 -= un * n2
    new = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if new > 0.0:
        s = old / new
        u0 *= s
        u1 *= s
        u2 *= s
    # add the tangential part of the increment
    dn = du0 * n0 + du1 * n1 + du2 * n2
    u0 += du0 - dn * n0
    u1 += du1 - dn * n1
    u2 += du2 - dn * n2
    # Coulomb cone
    trial = kt * np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    cap = mu * fn
    sliding = False
    if trial > cap:
        sliding = True
        if cap > 0.0:
            s = cap / trial
            u0 *= s
            u1 *= s
            u2 *= s
        else:
            u0 = 0.0
            u1 = 0.0
            u2 = 0.0
    return u0, u1, u2, -kt * u0, -kt * u1, -kt * u2, sliding


def tangential_spring_step(spring, increment, normal, tangential_stiffness, normal_force, friction):
    """Advance one tangential spring by a relative contact displacement (Mindlin spring + Coulomb cone).

    .. math::

        \\mathbf u \\leftarrow \\frac{|\\mathbf u|}{|P\\mathbf u|} P\\mathbf u + P\\,\\Delta\\mathbf u, \\quad
        P = I - \\mathbf n\\mathbf n^T, \\qquad
        \\mathbf f_t = -k_t \\mathbf u, \\quad
        |\\mathbf f_t| > \\mu f_n \\Rightarrow \\mathbf u \\leftarrow \\mathbf u\\, \\mu f_n / |k_t \\mathbf u|

    (Cundall & Strack 1979, eq. 8; rotation with the contact plane as Luding 2008 eq. 15.)

    Parameters
    ----------
    spring : array_like, shape (3,)
        Stored spring displacement u of j relative to i [m].
    increment : array_like, shape (3,)
        Relative displacement of the contact point of j with respect to i during the step [m].
    normal : array_like, shape (3,)
        Current unit normal from i to j [-].
    tangential_stiffness : float
        Mindlin k_t [N/m] (``emt.contact.mindlin_stiffness``).
    normal_force : float
        Hertz normal force f_n [N].
    friction : float
        Coulomb coefficient mu [-], >= 0.

    Returns
    -------
    spring : ndarray, shape (3,)
        Updated spring [m].
    force : ndarray, shape (3,)
        Tangential force on j [N].
    sliding : bool
        True when the cone limited the force.

    >>> u, f, slid = tangential_spring_step([0, 0, 0], [1e-7, 0, 0], [0, 0, 1], 1e6, 1.0, 0.3)
    >>> print(f"{f[0]:.6e}", slid)      # -k_t * 1e-7
    -1.000000e-01 False
    >>> u, f, slid = tangential_spring_step(u, [1e-6, 0, 0], [0, 0, 1], 1e6, 1.0, 0.3)
    >>> print(f"{f[0]:.6e}", slid)      # capped at mu f_n
    -3.000000e-01 True
    """
    if friction < 0 or not np.isfinite(friction):
        raise ValueError(f"friction = {friction!r} is outside the allowed range [0, inf)")
    u = np.asarray(spring, dtype=float)
    du = np.asarray(increment, dtype=float)
    n = np.asarray(normal, dtype=float)
    r = _pair_tangential(u[0], u[1], u[2], du[0], du[1], du[2], n[0], n[1], n[2],
                         float(tangential_stiffness), float(normal_force), float(friction))
    return np.array(r[0:3]), np.array(r[3:6]), bool(r[6])




@numba.njit(cache=True)
def _contact_increment(x, y, z, px, py, pz, n0, n1, n2, w0, w1, w2):
    """Relative displacement of the contact point of j against i since the previous evaluation [m]: the branch
    change (x - px, ...) less w x n, w = l_i dtheta_i + l_j dtheta_j [m] (module docstring)."""
    return (x - px) - (w1 * n2 - w2 * n1), (y - py) - (w2 * n0 - w0 * n2), (z - pz) - (w0 * n1 - w1 * n0)


@numba.njit(cache=True)
def _add_pair_force(forces, torques, virial, a, b, g0, g1, g2, f0, f1, f2, n0, n1, n2, la, lb, x, y, z):
    """Force g on b and -g on a [N], the torques -l n x f of its tangential part f [N m] (lever arms la, lb
    [m]), and g (x) l to the virial [N m] (branch l = (x, y, z) [m])."""
    forces[b, 0] += g0
    forces[b, 1] += g1
    forces[b, 2] += g2
    forces[a, 0] -= g0
    forces[a, 1] -= g1
    forces[a, 2] -= g2
    c0 = n1 * f2 - n2 * f1  # T = -l n x f_t
    c1 = n2 * f0 - n0 * f2
    c2 = n0 * f1 - n1 * f0
    torques[a, 0] -= la * c0
    torques[a, 1] -= la * c1
    torques[a, 2] -= la * c2
    torques[b, 0] -= lb * c0
    torques[b, 1] -= lb * c1
    torques[b, 2] -= lb * c2
    virial[0, 0] += g0 * x
    virial[0, 1] += g0 * y
    virial[0, 2] += g0 * z
    virial[1, 0] += g1 * x
    virial[1, 1] += g1 * y
    virial[1, 2] += g1 * z
    virial[2, 0] += g2 * x
    virial[2, 1] += g2 * y
    virial[2, 2] += g2 * z


@numba.njit(cache=True)
def _mindlin_evaluate(s, s_prev, cell, cell_prev, dtheta, pi, pj, shift, e_star, r_star, material, g_table, radii,
                      mu, springs, forces, torques, virial, count, sliding, scal):
    """Consume the displacement since the previous evaluation (s_prev, cell_prev, dtheta) into the springs of
    the list pairs, and write net forces [N], torques [N m], the virial sum_c f_c (x) l_c [N m] (full, not
    symmetrised), contacts per grain, the sliding flag of each pair, and scal = [sum f_n [N], contacts,
    sliding contacts, largest k_n + k_t [N/m]]."""
    n = s.shape[0]
    for a in range(n):
        count[a] = 0
        for k in range(3):
            forces[a, k] = 0.0
            torques[a, k] = 0.0
    for a in range(3):
        for b in range(3):
            virial[a, b] = 0.0
    fsum = 0.0
    nc = 0
    nslide = 0
    kmax = 0.0
    for c in range(pi.shape[0]):
        a = pi[c]
        b = pj[c]
        sliding[c] = False
        x, y, z = _sep(s, cell, shift, a, b, c)
        rsum = radii[a] + radii[b]
        hit, r2, dist, ov = _overlap(x, y, z, rsum)
        if not hit:
            springs[c, 0] = 0.0  # contact open: the spring is deleted
            springs[c, 1] = 0.0
            springs[c, 2] = 0.0
            continue
        n0 = x / dist
        n1 = y / dist
        n2 = z / dist
        px, py, pz = _sep(s_prev, cell_prev, shift, a, b, c)
        la = radii[a] - 0.5 * ov
        lb = radii[b] - 0.5 * ov
        if _in_contact(px, py, pz, rsum):
            du0, du1, du2 = _contact_increment(x, y, z, px, py, pz, n0, n1, n2, la * dtheta[a, 0] + lb * dtheta[b, 0],
                                               la * dtheta[a, 1] + lb * dtheta[b, 1],
                                               la * dtheta[a, 2] + lb * dtheta[b, 2])
        else:  # the contact forms during this increment: its spring starts from zero
            springs[c, 0] = 0.0
            springs[c, 1] = 0.0
            springs[c, 2] = 0.0
            du0 = 0.0
            du1 = 0.0
            du2 = 0.0
        fn = _hertz_force(ov, e_star[c], r_star[c])
        kn = _hertz_stiffness(ov, e_star[c], r_star[c])
        kt = _mindlin_stiffness(ov, g_table[material[a], material[b]], r_star[c])
        if kn + kt > kmax:
            kmax = kn + kt
        u0, u1, u2, f0, f1, f2, sl = _pair_tangential(springs[c, 0], springs[c, 1], springs[c, 2],
                                                      du0, du1, du2, n0, n1, n2, kt, fn, mu)
        springs[c, 0] = u0
        springs[c, 1] = u1
        springs[c, 2] = u2
        sliding[c] = sl
        if sl:
            nslide += 1
        _add_pair_force(forces, torques, virial, a, b, fn * n0 + f0, fn * n1 + f1, fn * n2 + f2, f0, f1, f2, n0, n1,
                        n2, la, lb, x, y, z)
        fsum += fn
        nc += 1
        count[a] += 1
        count[b] += 1
    scal[0] = fsum
    scal[1] = nc
    scal[2] = nslide
    scal[3] = kmax


@numba.njit(cache=True)
def _quick_residual(forces, torques, count, radii, min_contacts):
    """max over grains with at least ``min_contacts`` contacts of max(|f|^2, |t|^2 / r^2), or -1 if none."""
    worst = -1.0
    for a in range(forces.shape[0]):
        if count[a] >= min_contacts:
            v = forces[a, 0] ** 2 + forces[a, 1] ** 2 + forces[a, 2] ** 2
            t = (torques[a, 0] ** 2 + torques[a, 1] ** 2 + torques[a, 2] ** 2) / (radii[a] * radii[a])
            v = max(v, t)
            if v > worst:
                worst = v
    return worst


#: Status codes of :func:`_fire_chunk`.
CHUNK_CHECK = 0      # the quick residuals are below the tolerances: the caller checks the full rule
CHUNK_REBUILD = 1    # the next step may leave the neighbour list's skin: the caller rebuilds
CHUNK_BUDGET = 2     # the step budget of this call is used (a history step follows)
CHUNK_NONFINITE = 3  # a force or the stress is not finite


@numba.njit(cache=True)
def _cell_force_stress(virial, vol, target, p_t, basis, q):
    """q_m = V (sigma - sigma_t) : B_m [J] from the symmetrised virial, and the stress residual of
    :func:`pack.cell.stress_residual` [-]."""
    worst = abs((virial[0, 0] + virial[1, 1] + virial[2, 2]) / (3.0 * vol) - p_t)
    for m in range(basis.shape[0]):
        acc = 0.0
        for a in range(3):
            for b in range(3):
                acc += (0.5 * (virial[a, b] + virial[b, a]) - vol * target[a, b]) * basis[m, a, b]
        q[m] = acc
        if abs(acc) / vol > worst:
            worst = abs(acc) / vol
    return worst / p_t if basis.shape[0] > 0 else 0.0


@numba.njit(cache=True)
def _chunk_check(steps, max_steps, s, cell, inv, virial, target, p_t, basis, q, forces, torques, count, radii,
                 min_contacts, scal, diag, force_tol, pressure_tol, s_ref, inv_cell_ref, skin, reach):
    """The tests before a FIRE step of a compiled chunk: writes inv = cell^-1, the cell forces q and diag =
    [quick force residual, stress residual]; returns a status code, or -1 when the step may be taken."""
    vol = _inv3(cell, inv)
    pres = _cell_force_stress(virial, vol, target, p_t, basis, q)
    quick = _quick_residual(forces, torques, count, radii, min_contacts)
    fmean = scal[0] / scal[1] if scal[1] > 0 else 0.0
    diag[0] = np.sqrt(quick) / fmean if (quick >= 0 and fmean > 0) else np.inf
    diag[1] = pres
    if not (np.isfinite(pres) and np.isfinite(scal[0]) and np.isfinite(quick)):
        return CHUNK_NONFINITE
    if diag[0] <= force_tol and pres <= pressure_tol:
        return CHUNK_CHECK
    if steps >= max_steps:
        return CHUNK_BUDGET
    # half-skin rule of pack.neighbours.needs_rebuild, for the step about to be taken
    u2 = _max_disp2(s, s_ref, cell)
    strain2 = _cell_strain2(inv_cell_ref, cell)
    if 2.0 * np.sqrt(u2) + np.sqrt(strain2) * reach >= skin:
        return CHUNK_REBUILD
    return -1


@numba.njit(cache=True)
def _chunk_step(s, cell, theta, dtheta, inv, q, forces, torques, count, scal, basis, inv_mass, vlim, v, fs, ns, spec,
                n_min, dt_factor, dt_max, m_min, force, frozen, back, step):
    """One FIRE step (:func:`pack.minimize.fire._fire_update`, physical masses) from the current forces: moves
    the grains (with inv = cell^-1), turns them (theta and the increment dtheta) and strains the cell.
    ``force``, ``frozen``, ``back``, ``step`` are work arrays of the 6 N + n_cell coordinates."""
    n = s.shape[0]
    ncell = basis.shape[0]
    nd = 6 * n + ncell
    # generalised forces (grains without contacts carry no momentum: quasi-static)
    for a in range(n):
        loose = count[a] == 0
        for k in range(3):
            force[3 * a + k] = forces[a, k]
            force[3 * n + 3 * a + k] = torques[a, k]
            frozen[3 * a + k] = loose
            frozen[3 * n + 3 * a + k] = loose
    for m in range(ncell):
        force[6 * n + m] = q[m]
    dt_cap = dt_factor * np.sqrt(m_min / scal[3]) if scal[3] > 0 else dt_max
    has_back = _fire_update(v, force, inv_mass, True, frozen, True, vlim, True, fs, ns, spec, n_min,
                            min(dt_cap, dt_max), np.inf, back, step)
    if has_back:
        for t in range(nd):
            step[t] += back[t]
    # move: translations (Cartesian -> fractional, with inv = cell^-1), rotations, then the cell
    for a in range(n):
        dx0 = step[3 * a]
        dx1 = step[3 * a + 1]
        dx2 = step[3 * a + 2]
        for k in range(3):
            s[a, k] += dx0 * inv[0, k] + dx1 * inv[1, k] + dx2 * inv[2, k]
            dth = step[3 * n + 3 * a + k]
            theta[a, k] += dth
            dtheta[a, k] += dth
    if ncell:
        fmat = np.empty((3, 3))
        cnew = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                fmat[a, b] = 1.0 if a == b else 0.0
        for m in range(ncell):
            for a in range(3):
                for b in range(3):
                    fmat[a, b] += step[6 * n + m] * basis[m, a, b]
        for a in range(3):  # cell @ F^T, row by row
            c0, c1, c2 = cell[a, 0], cell[a, 1], cell[a, 2]
            for b in range(3):
                cnew[a, b] = c0 * fmat[b, 0] + c1 * fmat[b, 1] + c2 * fmat[b, 2]
        for a in range(3):
            for b in range(3):
                cell[a, b] = cnew[a, b]


@numba.njit(cache=True)
def _chunk_work(n, ncell):
    """Work arrays of a chunk: cell forces q (n_cell,), cell^-1 (3, 3), and force, frozen, back, step of the
    6 n + n_cell coordinates."""
    nd = 6 * n + ncell
    return (np.empty(ncell), np.empty((3, 3)), np.empty(nd), np.zeros(nd, np.bool_), np.empty(nd), np.empty(nd))


@numba.njit(cache=True)
def _chunk_commit(s, s_eval, cell, cell_eval, dtheta):
    """The evaluated configuration becomes the start of the next increment."""
    s_eval[:, :] = s
    cell_eval[:, :] = cell
    dtheta[:, :] = 0.0


@numba.njit(cache=True)
def _fire_chunk(max_steps, s, s_eval, cell, cell_eval, theta, dtheta, pi, pj, shift, e_star, r_star, material,
                g_table, radii, mu, springs, s_ref, inv_cell_ref, skin, reach, basis, target, p_t, inv_mass, vlim, v,
                fs, ns, spec, n_min, dt_factor, dt_max, m_min, min_contacts, force_tol, pressure_tol,
                forces, torques, virial, count, sliding, scal, diag):
    """Up to ``max_steps`` FIRE steps (:func:`_chunk_step`) of the frictional system, evaluating with
    :func:`_mindlin_evaluate` after each. The arrays are the system's and are updated in place; the evaluation
    arrays hold the current point's forces on entry and on return. Returns (status, steps); diag = [quick force
    residual, stress residual]."""
    q, inv, force, frozen, back, step = _chunk_work(s.shape[0], basis.shape[0])
    steps = 0
    while True:
        status = _chunk_check(steps, max_steps, s, cell, inv, virial, target, p_t, basis, q, forces, torques, count,
                              radii, min_contacts, scal, diag, force_tol, pressure_tol, s_ref, inv_cell_ref, skin,
                              reach)
        if status >= 0:
            return status, steps
        _chunk_step(s, cell, theta, dtheta, inv, q, forces, torques, count, scal, basis, inv_mass, vlim, v, fs, ns,
                    spec, n_min, dt_factor, dt_max, m_min, force, frozen, back, step)
        _mindlin_evaluate(s, s_eval, cell, cell_eval, dtheta, pi, pj, shift, e_star, r_star, material, g_table,
                          radii, mu, springs, forces, torques, virial, count, sliding, scal)
        _chunk_commit(s, s_eval, cell, cell_eval, dtheta)
        steps += 1



@dataclass(frozen=True)
class FrictionalEval:
    """Forces of a frictional pack at one configuration (after the springs consumed the last increment).

    Attributes
    ----------
    forces, torques : ndarray, shape (N, 3)
        Net contact force [N] and torque about the centre [N m] of each grain.
    virial : ndarray, shape (3, 3)
        sum_c f_c (x) l_c [N m] (the contact stress is its symmetric part / V, S4 eq. 22).
    contacts_per_grain : ndarray of int, shape (N,)
    sliding : ndarray of bool, shape (M,)
        Per list pair: the trial force reached the Coulomb cone in this evaluation.
    force_sum : float
        sum_c f_n [N].
    n_contacts, n_sliding : int
    max_stiffness : float
        Largest k_n + k_t of a contact [N/m] (the time-step bound of FIRE).
    """

    forces: np.ndarray
    torques: np.ndarray
    virial: np.ndarray
    contacts_per_grain: np.ndarray
    sliding: np.ndarray
    force_sum: float
    n_contacts: int
    n_sliding: int
    max_stiffness: float

    @property
    def mean_force(self) -> float:
        """Mean normal contact force [N] (0 if there are none)."""
        return self.force_sum / self.n_contacts if self.n_contacts else 0.0


def check_one_image(cell: np.ndarray, radii: np.ndarray, skin: float):
    """Raise ValueError unless every pair within the list's reach has one periodic image (springs are keyed by
    the pair): every perpendicular cell width must exceed 2 (2 r_max + skin) [m]."""
    reach = 2.0 * float(np.max(radii)) + float(skin)
    width = float(perpendicular_widths(np.asarray(cell, float)).min())
    if 2.0 * reach >= width:
        raise ValueError(f"cell width = {width!r} m is too small for tangential springs (one periodic image per "
                         f"pair); allowed: > 2 (2 r_max + skin) = {2.0 * reach!r} m")


class FrictionalSystem(System):
    """A frictional pack (Hertz + Mindlin springs + Coulomb, 6 degrees of freedom per grain) — module docstring.

    Besides the :class:`pack.system.System` state it holds the rotations ``theta`` (N, 3) [rad], one spring
    per list pair ``springs`` (M, 3) [m], and the configuration of the last evaluation, from which the next
    evaluation takes its increment. Interactions that add to the Mindlin contact (bonded contacts,
    :mod:`pack.interactions.bonds`) subclass it and register in ``VARIANTS``; :meth:`for_state` picks the one
    of a state's contact law.
    """

    #: Subclasses by contact-law name (``pack.state.ContactLaw.name``), registered by their modules.
    VARIANTS: dict = {}
    #: The compiled FIRE loop (:func:`_fire_chunk`); a variant's loop takes its :meth:`_interaction_arrays`
    #: after the springs.
    _chunk_kernel = staticmethod(_fire_chunk)
    #: Bonds broken since the system was built (a variant with bonds counts them).
    bonds_broken = 0

    @classmethod
    def for_state(cls, state: PackState, grains, target_stress, cell_dof: str, skin: float,
                  friction: float) -> "FrictionalSystem":
        """The system of ``state``'s contact law: a registered variant (e.g. "bonded") or this class."""
        variant = FrictionalSystem.VARIANTS.get(state.contact_law.name, FrictionalSystem)
        return variant(state, grains, target_stress, cell_dof, skin, friction)

    def _interaction_arrays(self) -> tuple:
        """Arrays a variant's compiled kernels take after the springs (none for the Mindlin contact)."""
        return ()

    def __init__(self, state: PackState, grains, target_stress, cell_dof: str, skin: float, friction: float):
        check_one_image(state.cell, state.radii, skin)
        self.friction = float(friction)
        self.contact_law = ContactLaw(friction=self.friction)
        self._springs = np.zeros((0, 3))
        super().__init__(state, grains, target_stress, cell_dof, skin)
        theta = np.zeros((state.n, 3)) if state.rotations is None else np.asarray(state.rotations, float)
        self.theta = np.array(self._sorted(theta), dtype=float, order="C")  # a copy: the caller's state stays
        self.dtheta = np.zeros_like(self.theta)
        self._springs = self._springs_from(state.springs)
        self.s_eval = self.s.copy()
        self.cell_eval = self.cell.copy()

    # --- springs on the list, carried over rebuilds by pair key
    def _keys(self, i, j):
        return np.asarray(i, np.int64) * self.radii.shape[0] + np.asarray(j, np.int64)

    def _transfer(self, keys_old, disp_old) -> np.ndarray:
        out = np.zeros((self.nl.count, 3))
        if keys_old.size == 0 or self.nl.count == 0:
            return out
        order = np.argsort(keys_old)
        ko = keys_old[order]
        kn = self._keys(self.nl.i, self.nl.j)
        pos = np.minimum(np.searchsorted(ko, kn), ko.size - 1)
        hit = ko[pos] == kn
        out[hit] = disp_old[order][pos[hit]]
        return out

    def _springs_from(self, springs: TangentialSprings | None) -> np.ndarray:
        """Springs of a PackState (caller's grain order) on the list pairs (internal order)."""
        if springs is None or springs.count == 0:
            return np.zeros((self.nl.count, 3))
        i, j, u = np.asarray(springs.i, np.int64), np.asarray(springs.j, np.int64), np.asarray(springs.displacement)
        if self.order is not None:
            rank = np.empty_like(self.order)
            rank[self.order] = np.arange(self.order.size)
            i, j = rank[i], rank[j]
        swap = i > j  # the list holds i <= j: a swapped pair's displacement (j relative to i) changes sign
        i, j = np.where(swap, j, i), np.where(swap, i, j)
        u = np.where(swap[:, None], -u, u)
        return self._transfer(self._keys(i, j), u)

    def rebuild(self):
        """A new neighbour list; the springs follow their pairs (the evaluation buffers keep the forces)."""
        old = None if self.nl is None else (self._keys(self.nl.i, self.nl.j), self._springs)
        super().rebuild()
        if old is not None:
            self._springs = self._transfer(*old)
            buf = getattr(self, "_buf", None)
            if buf is not None:  # the per-pair sliding flags belong to the old list
                self._buf = buf[:4] + (np.zeros(self.nl.count, np.bool_), buf[5])

    def move(self, dx, de, dtheta=None):
        """Displace grains by dx [m], strain the cell by sum de_m B_m, and turn grains by dtheta [rad]."""
        super().move(dx, de)
        if dtheta is not None:
            self.theta = self.theta + dtheta
            self.dtheta = self.dtheta + dtheta

    def _buffers(self):
        n, m = self.radii.shape[0], self.nl.count
        if getattr(self, "_buf", None) is None or self._buf[4].shape[0] != m:
            self._buf = (np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((3, 3)), np.zeros(n, np.int64),
                         np.zeros(m, np.bool_), np.zeros(4))
        return self._buf

    def _eval_from_buffers(self) -> FrictionalEval:
        f, t, vir, cnt, sl, scal = self._buf
        return FrictionalEval(f.copy(), t.copy(), vir.copy(), cnt.copy(), sl.copy(), float(scal[0]), int(scal[1]),
                              int(scal[2]), float(scal[3]))

    def evaluate(self) -> FrictionalEval:
        """Forces after the springs consumed the increment since the last evaluation (which becomes this one)."""
        forces, torques, virial, count, sliding, scal = self._buffers()
        nl = self.nl
        _mindlin_evaluate(self.s, self.s_eval, self.cell, self.cell_eval, self.dtheta, nl.i, nl.j, nl.shift,
                          nl.e_star, nl.r_star, self.material, self.g_table, self.radii, self.friction,
                          self._springs, forces, torques, virial, count, sliding, scal)
        self.s_eval = self.s.copy()
        self.cell_eval = self.cell.copy()
        self.dtheta = np.zeros_like(self.theta)
        return self._eval_from_buffers()

    def fire_chunk(self, max_steps: int, fire_arrays, inv_mass, vlim, dt_factor: float, dt_max: float, m_min: float,
                   force_tol: float, pressure_tol: float) -> tuple[int, int, FrictionalEval, np.ndarray]:
        """Run up to ``max_steps`` compiled FIRE steps from the last evaluation (:func:`_fire_chunk`, or the
        interaction's ``_chunk_kernel``); returns (status, steps, evaluation, diag). ``fire_arrays`` = (velocity,
        [dt, alpha], [n_pos], spec array, n_min)."""
        forces, torques, virial, count, sliding, scal = self._buffers()
        v, fs, ns, spec, n_min = fire_arrays
        nl = self.nl
        cell = self.cell.copy()
        diag = np.zeros(2)
        status, steps = self._chunk_kernel(int(max_steps), self.s, self.s_eval, cell, self.cell_eval, self.theta,
                                           self.dtheta, nl.i, nl.j, nl.shift, nl.e_star, nl.r_star, self.material,
                                           self.g_table, self.radii, self.friction, self._springs,
                                           *self._interaction_arrays(), nl.s_ref, np.linalg.inv(nl.cell_ref), nl.skin,
                                           nl.reach, self.basis, self.target, self.p_t, inv_mass, vlim, v, fs, ns, spec,
                                           int(n_min), float(dt_factor), float(dt_max), float(m_min),
                                           rattler_min_contacts(self.contact_law), float(force_tol),
                                           float(pressure_tol), forces, torques, virial, count, sliding, scal, diag)
        self.cell = cell
        return int(status), int(steps), self._eval_from_buffers(), diag

    def residual(self, ev: FrictionalEval) -> tuple[float, np.ndarray]:
        """Force residual of the convergence rule (|f| and |t| / r over non-rattlers) and the rattler mask."""
        nl = self.nl
        worst, ratt = _rattler_residual(self.s, self.cell, nl.i, nl.j, nl.shift, self.radii, ev.forces, ev.torques,
                                        True, rattler_min_contacts(self.contact_law))
        if ev.n_contacts == 0 or ev.mean_force <= 0 or worst < 0:
            return float("inf"), ratt
        return float(np.sqrt(worst)) / ev.mean_force, ratt

    def quick_residual(self, ev: FrictionalEval) -> float:
        """An upper bound of :meth:`residual` (grains with at least the rattler threshold of contacts)."""
        if ev.n_contacts == 0 or ev.mean_force <= 0:
            return float("inf")
        worst = _quick_residual(ev.forces, ev.torques, ev.contacts_per_grain, self.radii,
                                rattler_min_contacts(self.contact_law))
        return float("inf") if worst < 0 else float(np.sqrt(worst)) / ev.mean_force

    def springs(self) -> TangentialSprings:
        """The springs of touching pairs in the caller's grain order (i < j)."""
        nl = self.nl
        keep = np.zeros(nl.count, np.bool_)
        from pack.interactions.hertz import _contact_flags  # the one contact test
        _contact_flags(self.s, self.cell, nl.i, nl.j, nl.shift, self.radii, keep)
        i, j, u = nl.i[keep], nl.j[keep], self._springs[keep]
        if self.order is not None:
            i, j = self.order[i], self.order[j]
        swap = i > j
        i, j = np.where(swap, j, i), np.where(swap, i, j)
        u = np.where(swap[:, None], -u, u)
        order = np.lexsort((j, i))
        return TangentialSprings(i=np.ascontiguousarray(i[order]), j=np.ascontiguousarray(j[order]),
                                 displacement=np.ascontiguousarray(u[order]))

    def bonds(self) -> Bonds | None:
        """Bonds of the pack (a variant with bonds returns them; none here)."""
        return None

    def to_state(self, template: PackState) -> PackState:
        """The current pack as a PackState with its rotations, springs (bonds) and contact law."""
        return PackState(cell=self.cell.copy(), positions=self.positions(), radii=template.radii.copy(),
                         material=template.material.copy(), grains=self.grains,
                         rotations=self._unsorted(self.theta).copy(), contact_law=self.contact_law,
                         springs=self.springs(), bonds=self.bonds())


@dataclass(frozen=True)
class FrictionalForces:
    """Contact forces of a pack with tangential springs (evaluated without moving anything).

    Attributes
    ----------
    i, j : ndarray of int, shape (M,)
        Touching pairs, i < j.
    branch : ndarray, shape (M, 3)
        Minimum-image centre-to-centre vectors i -> j [m].
    normal : ndarray, shape (M, 3)
        Unit normals from i to j.
    overlap : ndarray, shape (M,)
        Overlaps delta [m].
    normal_force : ndarray, shape (M,)
        Hertz normal force magnitude f_n [N].
    tangential_force : ndarray, shape (M, 3)
        Tangential force on j, f_t = -k_t u [N] (force on i is the opposite).
    tangential_stiffness : ndarray, shape (M,)
        Mindlin k_t [N/m].
    sliding : ndarray of bool, shape (M,)
        |f_t| at the Coulomb cone mu f_n (to 1e-9 relative).
    net_force : ndarray, shape (N, 3)
        Sum of contact forces on each grain [N].
    net_torque : ndarray, shape (N, 3)
        Sum of contact torques on each grain about its centre [N m].
    stress : ndarray, shape (3, 3)
        sigma = (1/V) sum f_j (x) l, symmetrised, compression positive (S4 eq. 22) [Pa].
    """

    i: np.ndarray
    j: np.ndarray
    branch: np.ndarray
    normal: np.ndarray
    overlap: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    tangential_stiffness: np.ndarray
    sliding: np.ndarray
    net_force: np.ndarray
    net_torque: np.ndarray
    stress: np.ndarray

    @property
    def pressure(self) -> float:
        """Mean stress trace(sigma)/3, compression positive [Pa]."""
        return float(np.trace(self.stress) / 3.0)


#: |f_t| >= (1 - SLIDING_RTOL) mu f_n counts as sliding in :func:`frictional_forces` (round-off of the cap).
SLIDING_RTOL = 1e-9


def _friction_of(state: PackState, friction: float | None) -> float:
    if friction is None:
        friction = state.contact_law.friction if state.contact_law.frictional else 0.0
    if not (np.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction = {friction!r} is outside the allowed range [0, inf)")
    return float(friction)


def frictional_forces(state: PackState, friction: float | None = None) -> FrictionalForces:
    """Contact forces, torques and stress of a pack with its stored tangential springs.

    Nothing moves: the springs of ``state.springs`` (zero if None) are evaluated at the current geometry with
    the Coulomb cone of ``friction`` [-] (default: the state's contact law, or 0 for a frictionless state).
    Used to check equilibrium and the Coulomb condition, and to start a strain probe. A bonded state's bond
    forces and moments (:mod:`pack.interactions.bonds`) are in ``net_force``, ``net_torque`` and ``stress``;
    the per-contact arrays hold the frictional contacts only.
    """
    from pack.generate import as_grains

    mu = _friction_of(state, friction)
    sysm = FrictionalSystem.for_state(state, as_grains(state.grains), np.zeros((3, 3)), "fixed", 0.0, mu)
    ev = sysm.evaluate()  # zero increment: the springs are projected and capped, nothing else
    sp_ = sysm.springs()
    from pack.network import pack_contacts

    i, j, branch, overlap, fn = pack_contacts(state)
    dist = np.linalg.norm(branch, axis=1)
    normal = branch / dist[:, None] if i.size else np.zeros((0, 3))
    ft, kt = spring_forces(state, sp_, i, j, overlap)
    fj = fn[:, None] * normal + ft
    sig = np.einsum("ca,cb->ab", fj, branch) / state.volume
    if state.bonds is not None:  # the bonds' forces are in the system's virial, not in the contact arrays
        sig = sysm.stress(ev)
    sliding = np.linalg.norm(ft, axis=1) >= (1.0 - SLIDING_RTOL) * mu * fn if mu > 0 else np.zeros(i.size, bool)
    return FrictionalForces(i=i, j=j, branch=branch, normal=normal, overlap=overlap, normal_force=fn,
                            tangential_force=ft, tangential_stiffness=kt, sliding=sliding,
                            net_force=sysm._unsorted(ev.forces), net_torque=sysm._unsorted(ev.torques),
                            stress=0.5 * (sig + sig.T))


def advance(state: PackState, positions: np.ndarray | None = None, rotations: np.ndarray | None = None,
            cell: np.ndarray | None = None, friction: float | None = None) -> PackState:
    """Move grains (and/or the cell) in one increment and update the tangential springs accordingly.

    The springs of ``state.springs`` are advanced with the relative contact-point displacement of the
    increment (module docstring), rotated with the contact plane and capped by the Coulomb cone; springs of
    pairs that no longer touch are deleted and new contacts start from zero. Pairs must not move by more than
    about a radius in one increment.

    Parameters
    ----------
    state : PackState
        Pack with (optionally) stored springs.
    positions : ndarray, shape (N, 3), optional
        New centres [m]; default: unchanged fractional coordinates (an affine move when ``cell`` changes).
    rotations : ndarray, shape (N, 3), optional
        New accumulated rotation vectors [rad]; default: unchanged.
    cell : ndarray, shape (3, 3), optional
        New cell (rows are cell vectors) [m]; default: unchanged.
    friction : float, optional
        Coulomb coefficient mu [-], >= 0; default: the state's contact law (0 for a frictionless state).

    Returns
    -------
    PackState
        With updated positions, rotations, cell and springs, and the frictional contact law of ``friction``.
    """
    from pack.generate import as_grains

    mu = _friction_of(state, friction)
    cell_new = np.asarray(state.cell, float) if cell is None else np.ascontiguousarray(cell, dtype=float)
    skin = 2.0 * float(np.max(state.radii))  # wide: pairs may close by up to about a radius in the increment
    check_one_image(cell_new, state.radii, skin)
    sysm = FrictionalSystem.for_state(state, as_grains(state.grains), np.zeros((3, 3)), "fixed", skin, mu)
    s_prev = sysm.s.copy()
    sysm.cell = cell_new
    if positions is not None:
        s_new = sysm._sorted(np.asarray(positions, float)) @ sysm.inv_cell
        s_new = s_new - np.round(s_new - s_prev)  # each grain's image continuous with its previous one
        sysm.s = np.ascontiguousarray(s_new)
    if rotations is not None:
        theta_new = sysm._sorted(np.asarray(rotations, float))
        sysm.dtheta = theta_new - sysm.theta
        sysm.theta = np.ascontiguousarray(theta_new)
    sysm.rebuild()
    sysm.evaluate()
    return sysm.to_state(state)
