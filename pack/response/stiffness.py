"""Stiffness (Hessian) matrix of a Hertz–Mindlin contact network and the affine forces of unit strains.

Kinematics (one contact c between grains i < j, branch l = x_j - x_i, n = l / |l|)
---------------------------------------------------------------------------------
Each grain carries a translation u (3 dof) and, when tangential springs are on, a small rotation w
(3 dof). The relative displacement of the two contact points is

.. math::

    \\Delta = \\epsilon\\,l + u_j - u_i - (a_i w_i + a_j w_j) \\times n,
    \\qquad a_i = r_i - \\delta/2,\\; a_j = r_j - \\delta/2

where epsilon is the (symmetric) macroscopic strain and the lever arms a place the contact point at
the middle of the overlap lens, so that a_i + a_j = |l| and a rigid rotation of the whole assembly
(translations W x and spins w) produces Delta = 0 exactly. The harmonic energy of the contact is

.. math::

    U_c = \\tfrac12 k_n (n\\cdot\\Delta)^2 + \\tfrac12 k_t\\,|P\\Delta|^2
          - \\tfrac12 g\\,\\frac{f_n}{|l|}\\,|P\\,\\Delta_0|^2,
    \\qquad P = I - n n^T,\\; \\Delta_0 = \\epsilon\\,l + u_j - u_i

with k_n = 2 E* a, k_t = 8 G* a (DESIGN.md / emt.contact, S4 eqs. 20-21) and g = 1 when the prestress
(geometric) term is on: it is the transverse part of the Hessian of the Hertz energy U(|l|),
d^2U/dl dl = k_n n n^T - (f_n/|l|) P. Summed over contacts,
U = 1/2 q^T H q + q^T F e + 1/2 V e^T C_affine e for the grain dofs q and the Voigt strain e, so

.. math::

    C = C_{\\mathrm{affine}} - \\frac{1}{V} F^T H^{+} F
    \\qquad (C_{\\mathrm{affine}} = \\text{S4 eq. 27 when } g = 0).

Voigt order 11, 22, 33, 23, 13, 12 with engineering shear strains (gamma_23 = 2 epsilon_23), the
convention of ``emt.affine_stiffness``.

The strain probe that re-relaxes the nonlinear contacts is :mod:`pack.response.probe`.

References
----------
S4 eqs. 20-22 and 24-27. Makse, Gland, Johnson & Schwartz (2004), Phys. Rev. E 70, 061302, Sec. IV
(linear response of a relaxed pack, affine vs relaxed moduli). Maloney & Lemaitre (2006), Phys. Rev.
E 74, 016118, eq. 9 (non-affine correction C = C_Born - Xi^T H^-1 Xi / V).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from pack.linalg import SymmetricLU
from pack.state import Contacts, PackState, contact_stiffness

__all__ = [
    "VOIGT_PAIRS",
    "voigt_unit_strain",
    "voigt_to_tensor_strain",
    "tensor_to_voigt_stress",
    "fast_contacts",
    "SpringNetwork",
    "contact_network_springs",
    "find_rattlers",
    "StiffnessSystem",
    "assemble_stiffness",
    "NonaffineSolution",
    "DIRECT_SOLVER_MAX_DOFS",
    "NEWTON_DIRECT_MAX_DOFS",
    "direct_solver_limit",
    "CG_TOLERANCE",
    "LinearSolver",
    "reduced_matrix",
    "solve_nonaffine",
    "candidate_pairs",
]

#: Voigt index -> tensor index pair (11, 22, 33, 23, 13, 12), as in emt.affine_stiffness.
VOIGT_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def voigt_unit_strain(k: int) -> np.ndarray:
    """Symmetric 3x3 strain tensor of the unit Voigt strain e_k (engineering shear: eps_ab = 1/2).

    >>> voigt_unit_strain(3)
    array([[0. , 0. , 0. ],
           [0. , 0. , 0.5],
           [0. , 0.5, 0. ]])
    """
    if k not in range(6):
        raise ValueError(f"k = {k!r} is outside the allowed range 0..5")
    a, b = VOIGT_PAIRS[k]
    e = np.zeros((3, 3))
    if a == b:
        e[a, a] = 1.0
    else:
        e[a, b] = e[b, a] = 0.5
    return e


def voigt_to_tensor_strain(voigt) -> np.ndarray:
    """3x3 strain tensor [-] from a Voigt strain vector [-] with engineering shears."""
    v = np.asarray(voigt, dtype=float)
    if v.shape != (6,):
        raise ValueError(f"voigt strain has shape {v.shape}; allowed: (6,)")
    return sum(v[k] * voigt_unit_strain(k) for k in range(6))


def tensor_to_voigt_stress(sigma) -> np.ndarray:
    """Voigt stress vector (s11, s22, s33, s23, s13, s12) [Pa] of a 3x3 stress [Pa] (symmetrised)."""
    s = 0.5 * (np.asarray(sigma, dtype=float) + np.asarray(sigma, dtype=float).T)
    return np.array([s[a, b] for a, b in VOIGT_PAIRS])


def _cross_matrix(n: np.ndarray) -> np.ndarray:
    """[n]_x with [n]_x w = n x w, shape (M, 3, 3)."""
    m = np.zeros(n.shape[:-1] + (3, 3))
    m[..., 0, 1] = -n[..., 2]
    m[..., 0, 2] = n[..., 1]
    m[..., 1, 0] = n[..., 2]
    m[..., 1, 2] = -n[..., 0]
    m[..., 2, 0] = -n[..., 1]
    m[..., 2, 1] = n[..., 0]
    return m


@dataclass(frozen=True)
class SpringNetwork:
    """Linearised springs of a contact network (one row per contact).

    Attributes
    ----------
    i, j : ndarray of int, shape (M,)
        Grain indices.
    branch : ndarray, shape (M, 3)
        Branch vectors l = x_j - x_i (minimum image) [m].
    normal : ndarray, shape (M, 3)
        Unit normals l / |l|.
    lever_i, lever_j : ndarray, shape (M,)
        Centre-to-contact-point distances a_i = r_i - delta/2, a_j = r_j - delta/2 [m].
    normal_force : ndarray, shape (M,)
        Hertz normal force f_n [N] (repulsive positive).
    k_n, k_t : ndarray, shape (M,)
        Normal and tangential stiffness [N/m] (k_t is zero where tangential springs are off).
    tangent : ndarray, shape (M, 3, 3), or None
        Tangential stiffness tensor K_t [N/m] replacing k_t P where given (the consistent tangent of sliding
        contacts, :mod:`pack.response.probe`; possibly non-symmetric); None: k_t P on every contact.
    k_bend, k_twist : ndarray, shape (M,), or None
        Rotational springs on the relative rotation w_j - w_i of bonded contacts (:mod:`pack.interactions.bonds`):
        bending k_b P and twisting k_w n n^T [N m/rad]; None: none.
    """

    i: np.ndarray
    j: np.ndarray
    branch: np.ndarray
    normal: np.ndarray
    lever_i: np.ndarray
    lever_j: np.ndarray
    normal_force: np.ndarray
    k_n: np.ndarray
    k_t: np.ndarray
    tangent: np.ndarray | None = None
    k_bend: np.ndarray | None = None
    k_twist: np.ndarray | None = None

    @property
    def count(self) -> int:
        """Number of contacts M."""
        return int(self.i.shape[0])

    @property
    def branch_length(self) -> np.ndarray:
        """|l| [m]."""
        return np.linalg.norm(self.branch, axis=1)

    def subset(self, keep: np.ndarray) -> "SpringNetwork":
        """The network restricted to contacts where ``keep`` is True."""
        return SpringNetwork(*(getattr(self, f)[keep] for f in
                                ("i", "j", "branch", "normal", "lever_i", "lever_j", "normal_force", "k_n", "k_t")),
                             *(None if getattr(self, f) is None else getattr(self, f)[keep]
                               for f in ("tangent", "k_bend", "k_twist")))


def fast_contacts(state: PackState) -> Contacts:
    """All touching pairs of a pack (same result as ``pack.state.find_contacts``, via a periodic KD-tree).

    Pairs come out sorted by (i, j).
    """
    i, j, shift = candidate_pairs(state, 0.0)
    cell = np.asarray(state.cell, dtype=float)
    frac = np.asarray(state.positions, dtype=float) @ np.linalg.inv(cell)
    branch = (frac[j] - frac[i] + shift) @ cell
    length = np.linalg.norm(branch, axis=1)
    r = np.asarray(state.radii, dtype=float)
    overlap = r[i] + r[j] - length
    keep = overlap > 0
    order = np.lexsort((j[keep], i[keep]))
    i, j, branch, length, overlap = (a[keep][order] for a in (i, j, branch, length, overlap))
    return Contacts(i=i, j=j, branch=branch, normal=branch / length[:, None], overlap=overlap)


def contact_network_springs(state: PackState, contacts: Contacts | None = None,
                            tangential: bool = True) -> SpringNetwork:
    """Springs of the pack's contacts from ``pack.state.contact_stiffness`` (the one contact law).

    Parameters
    ----------
    state : PackState
        The (relaxed) pack.
    contacts : Contacts, optional
        Its contacts; found with :func:`fast_contacts` when omitted.
    tangential : bool
        Include Mindlin tangential springs (k_t = 8 G* a); otherwise k_t = 0.
    """
    c = fast_contacts(state) if contacts is None else contacts
    f_n, k_n, k_t = contact_stiffness(state, c)
    r = np.asarray(state.radii, dtype=float)
    return SpringNetwork(
        i=np.asarray(c.i), j=np.asarray(c.j), branch=np.asarray(c.branch), normal=np.asarray(c.normal),
        lever_i=r[c.i] - 0.5 * c.overlap, lever_j=r[c.j] - 0.5 * c.overlap,
        normal_force=np.asarray(f_n, dtype=float), k_n=np.asarray(k_n, dtype=float),
        k_t=np.asarray(k_t, dtype=float) if tangential else np.zeros(c.count),
    )


def find_rattlers(n_grains: int, i: np.ndarray, j: np.ndarray, min_contacts: int) -> tuple[np.ndarray, np.ndarray]:
    """Iterative rattler removal: drop grains with fewer than ``min_contacts`` contacts until none is left.

    Parameters
    ----------
    n_grains : int
        Number of grains N.
    i, j : ndarray of int
        Contact pairs.
    min_contacts : int
        Minimum number of contacts of a mechanically stable grain (d + 1 = 4 for frictionless spheres
        in 3D; 2 with tangential springs). Must be >= 1.

    Returns
    -------
    rattler : ndarray of bool, shape (N,)
        Grains removed.
    kept_contacts : ndarray of bool, shape (M,)
        Contacts between non-rattlers.

    >>> r, k = find_rattlers(3, np.array([0, 0]), np.array([1, 2]), 2)
    >>> r.tolist(), k.tolist()
    ([True, True, True], [False, False])
    """
    if min_contacts < 1:
        raise ValueError(f"min_contacts = {min_contacts!r} is outside the allowed range >= 1")
    rattler = np.zeros(n_grains, bool)
    keep = np.ones(len(i), bool)
    while True:
        z = np.bincount(i[keep], minlength=n_grains) + np.bincount(j[keep], minlength=n_grains)
        new = (~rattler) & (z < min_contacts)
        if not new.any():
            return rattler, keep
        rattler |= new
        keep &= ~(rattler[i] | rattler[j])


@dataclass(frozen=True)
class StiffnessSystem:
    """Assembled linear-response system of a contact network.

    Attributes
    ----------
    hessian : scipy.sparse.csr_matrix, shape (D, D)
        Stiffness matrix of all N grains' dofs [N/m, N, N m] (translations then rotations per grain).
    affine_forces : ndarray, shape (D, 6)
        Generalised forces dU/dq de_k of the six unit Voigt strains [N, N m].
    affine_energy : ndarray, shape (6, 6)
        sum_c (E_k l)^T K_c (E_l l) [N m]; C_affine = affine_energy / V.
    dofs_per_grain : int
        6 with rotations, 3 without.
    volume : float
        Cell volume V [m^3].
    """

    hessian: sp.csr_matrix
    affine_forces: np.ndarray
    affine_energy: np.ndarray
    dofs_per_grain: int
    volume: float

    @property
    def affine(self) -> np.ndarray:
        """Affine stiffness tensor C_affine (6x6 Voigt) [Pa]."""
        return self.affine_energy / self.volume


def assemble_stiffness(n_grains: int, network: SpringNetwork, volume: float, rotations: bool,
                       geometric_stiffness: bool = False) -> StiffnessSystem:
    """Assemble the stiffness matrix H, affine forces F and affine energy of a contact network.

    Parameters
    ----------
    n_grains : int
        Number of grains N (dofs of every grain are assembled; remove rows for rattlers/pins).
    network : SpringNetwork
        The springs.
    volume : float
        Cell volume V [m^3].
    rotations : bool
        6 dof per grain (translations + small rotations) if True, else 3.
    geometric_stiffness : bool
        Add the prestress term -(f_n/|l|) P on the centre-to-centre displacement.

    Notes
    -----
    Per contact the 3x(2 dofs) operator B maps the generalised displacements of grains i, j to Delta
    (module docstring); the contact block is B^T (k_n n n^T + k_t P) B - g (f_n/|l|) D^T P D with D the
    translation-only part, plus R^T (k_b P + k_w n n^T) R on the relative rotation R q = w_j - w_i of bonded
    contacts (``network.k_bend``, ``k_twist``; the bond's prestress moments are left out, as the tangential
    forces are). Assembled in COO form with scipy.sparse (duplicates summed).
    """
    net = network
    m = net.count
    dpg = 6 if rotations else 3
    n = net.normal
    nn = n[:, :, None] * n[:, None, :]
    proj = np.eye(3)[None] - nn
    tang = net.k_t[:, None, None] * proj if net.tangent is None else net.tangent
    k_spring = net.k_n[:, None, None] * nn + tang
    eye = np.broadcast_to(np.eye(3), (m, 3, 3))
    # B: (M, 3, 2*dpg): [-I, a_i [n]x, I, a_j [n]x]  (w x n = -[n]x w, Delta has -(a w) x n = +a [n]x w)
    b = np.zeros((m, 3, 2 * dpg))
    b[:, :, 0:3] = -eye
    b[:, :, dpg:dpg + 3] = eye
    if rotations:
        cx = _cross_matrix(n)
        b[:, :, 3:6] = net.lever_i[:, None, None] * cx
        b[:, :, dpg + 3:dpg + 6] = net.lever_j[:, None, None] * cx
    kb = np.einsum("mab,mbj->maj", k_spring, b)
    block = np.einsum("mai,maj->mij", b, kb)
    if rotations and net.k_bend is not None:  # bond moments: k_b P + k_w n n^T on w_j - w_i
        k_rot = net.k_bend[:, None, None] * proj + net.k_twist[:, None, None] * nn
        for p_, q_, sgn in ((3, 3, 1.0), (dpg + 3, dpg + 3, 1.0), (3, dpg + 3, -1.0), (dpg + 3, 3, -1.0)):
            block[:, p_:p_ + 3, q_:q_ + 3] += sgn * k_rot
    # affine relative displacements of the six unit strains: (M, 6, 3)
    unit = np.stack([voigt_unit_strain(k) for k in range(6)])
    d_aff = np.einsum("kab,mb->mka", unit, net.branch)
    f_loc = np.einsum("mai,mka->mik", kb, d_aff)             # B^T K (E_k l): (M, 2dpg, 6)
    e_aff = np.einsum("mka,mab,mlb->kl", d_aff, k_spring, d_aff)
    if geometric_stiffness:
        g = net.normal_force / net.branch_length
        d = np.zeros((m, 3, 2 * dpg))
        d[:, :, 0:3] = -eye
        d[:, :, dpg:dpg + 3] = eye
        gp = g[:, None, None] * proj
        gpd = np.einsum("mab,mbj->maj", gp, d)
        block -= np.einsum("mai,maj->mij", d, gpd)
        f_loc -= np.einsum("mai,mka->mik", gpd, d_aff)
        e_aff -= np.einsum("mka,mab,mlb->kl", d_aff, gp, d_aff)
    dof = np.concatenate([net.i[:, None] * dpg + np.arange(dpg), net.j[:, None] * dpg + np.arange(dpg)], axis=1)
    rows = np.broadcast_to(dof[:, :, None], block.shape).ravel()
    cols = np.broadcast_to(dof[:, None, :], block.shape).ravel()
    ndof = n_grains * dpg
    h = sp.coo_matrix((block.ravel(), (rows, cols)), shape=(ndof, ndof)).tocsr()
    forces = np.zeros((ndof, 6))
    np.add.at(forces, dof.ravel(), f_loc.reshape(-1, 6))
    return StiffnessSystem(hessian=h, affine_forces=forces, affine_energy=0.5 * (e_aff + e_aff.T),
                           dofs_per_grain=dpg, volume=float(volume))


#: Largest one-shot linear-response system (dofs, per dofs-per-grain 3 or 6) solved by sparse LU in
#: nested-dissection order (pack.linalg.SymmetricLU); larger ones by block-Jacobi preconditioned CG.
#: Set from the measured crossover of the two (six right-hand sides, frictionless glass packs at 1e5 Pa
#: from pack.compress or 2x2x2 replicas of them, one core, OPENBLAS_NUM_THREADS=1, machine shared by
#: two engineers; wall time of solve_nonaffine, LU factor non-zeros in brackets):
#:
#: ======  =======  ==============================  =============================
#: grains  dofs     3 dof/grain: LU vs CG [s]       6 dof/grain: LU vs CG [s]
#: ======  =======  ==============================  =============================
#: 500     1.5k/3k  0.04 (3.4e5) vs 0.23 (747 it)   0.13 (1.3e6) vs 0.15 (149 it)
#: 1000    3k/6k    0.10 (9.9e5) vs 0.54 (927 it)   0.56 (3.8e6) vs 0.34 (176 it)
#: 2000    6k/12k   0.28 (2.7e6) vs 1.04 (1066 it)  1.94 (1.1e7) vs 0.58 (210 it)
#: 4000    12k/24k  1.22 (7.3e6) vs 3.17 (1278 it)  9.04 (3.0e7) vs 2.34 (274 it)
#: 16000   47k/94k  18.9 (5.5e7) vs 19.6 (1651 it)  (LU not run: > 1e8 factor non-zeros) vs CG
#: ======  =======  ==============================  =============================
#:
#: Normal springs only (3 dof) give a nearly isostatic, ill-conditioned H (CG needs ~1000+ iterations),
#: so LU wins up to ~47k dofs (factor memory then ~0.7 GB); tangential springs (6 dof) condition H well
#: (~200 CG iterations) while the factor fills twice as fast, so CG wins above ~3k dofs.
DIRECT_SOLVER_MAX_DOFS = {3: 48000, 6: 3000}

#: The same limit for the Newton steps of the strain probe (:func:`relax_fixed_cell`), where one
#: factorisation serves every Newton step of all twelve probes while convergence is fast (modified
#: Newton), so LU pays off to larger systems than in the one-shot solve. Measured (12 probes at 1e-7,
#: same conditions): 2000 grains with rotations (11.8k dofs) LU 3.0 s vs CG 4.3 s; 4000 grains
#: (23.6k dofs) LU 12.4 s vs CG 11.5 s, so 6-dof systems switch to CG at 20k dofs. For 3 dof the
#: one-shot crossover (LU faster already there) is kept.
NEWTON_DIRECT_MAX_DOFS = {3: 48000, 6: 20000}


def direct_solver_limit(dofs_per_grain: int, newton: bool = False) -> int:
    """Largest system size [dofs] solved by sparse LU for ``dofs_per_grain`` 3 or 6 (see the tables above).

    >>> direct_solver_limit(6), direct_solver_limit(3), direct_solver_limit(6, newton=True)
    (3000, 48000, 20000)
    """
    table = NEWTON_DIRECT_MAX_DOFS if newton else DIRECT_SOLVER_MAX_DOFS
    if dofs_per_grain not in table:
        raise ValueError(f"dofs_per_grain = {dofs_per_grain!r}; allowed: 3, 6")
    return int(table[dofs_per_grain])

#: Relative residual ||H x - b|| / ||b|| at which CG stops. The moduli are a quadratic functional
#: F^T x of the solution, whose error falls like the square of the energy-norm error, so 1e-10 leaves
#: them exact to far below 1e-8.
CG_TOLERANCE = 1e-10


class LinearSolver:
    """Solver for H x = b on a reduced (kept-dof) stiffness matrix: sparse LU or block-Jacobi PCG.

    Parameters
    ----------
    h : scipy.sparse matrix, shape (D, D)
        Symmetric stiffness matrix.
    groups : ndarray of int, shape (D,)
        Grain of each dof (the block-Jacobi blocks).
    positions : ndarray of int, shape (D,)
        Position of each dof inside its grain's block (0..dpg-1).
    dofs_per_grain : int
        Block size.
    method : {"auto", "direct", "cg"}
        "auto": direct up to ``direct_solver_limit(dofs_per_grain, newton=True)`` dofs (this solver's
        factorisation is reused over Newton steps), CG above. Direct: :class:`pack.linalg.SymmetricLU`
        (nested-dissection ordered sparse LU); an exactly singular matrix is shifted by 1e-12 x its mean
        diagonal (reported in ``regularization``).
    tolerance : float
        CG relative residual [-].
    max_iterations : int
        CG iteration cap.
    """

    def __init__(self, h, groups, positions, dofs_per_grain, method="auto", tolerance=CG_TOLERANCE,
                 max_iterations=20000):
        if method not in ("auto", "direct", "cg"):
            raise ValueError(f"solver = {method!r}; allowed: 'auto', 'direct', 'cg'")
        self.h = h.tocsr()
        self.regularization = 0.0
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        d = h.shape[0]
        if method == "auto":
            method = "direct" if d <= direct_solver_limit(int(dofs_per_grain), newton=True) else "cg"
        self.method = method
        if self.method == "direct":
            try:
                self._lu = SymmetricLU(self.h)
            except RuntimeError:
                self.regularization = 1e-12 * float(np.mean(np.abs(self.h.diagonal())))
                self._lu = SymmetricLU(self.h + self.regularization * sp.identity(d, format="csr"))
        else:
            _, g = np.unique(groups, return_inverse=True)
            self._g, self._pos, self._dpg = g, np.asarray(positions), int(dofs_per_grain)
            ng = int(g.max()) + 1 if g.size else 0
            blocks = np.zeros((ng, self._dpg, self._dpg))
            present = np.zeros((ng, self._dpg), bool)
            present[g, self._pos] = True
            # identity on padding dofs (the pinned grain's translation), H's diagonal blocks elsewhere
            blocks[:, range(self._dpg), range(self._dpg)] = np.where(present, 0.0, 1.0)
            coo = self.h.tocoo()
            same = g[coo.row] == g[coo.col]
            blocks[g[coo.row[same]], self._pos[coo.row[same]], self._pos[coo.col[same]]] += coo.data[same]
            inv = np.linalg.pinv(blocks, hermitian=True)
            # block-diagonal inverse as a sparse matrix on the kept dofs
            slot = -np.ones((ng, self._dpg), int)
            slot[g, self._pos] = np.arange(d)
            rr = np.broadcast_to(slot[:, :, None], inv.shape)
            cc = np.broadcast_to(slot[:, None, :], inv.shape)
            ok = (rr >= 0) & (cc >= 0)
            self._m = sp.csr_matrix((inv[ok], (rr[ok], cc[ok])), shape=(d, d))

    def _precondition(self, r):
        return self._m @ r

    def solve(self, b: np.ndarray, x0: np.ndarray | None = None) -> tuple[np.ndarray, float, int]:
        """x, worst relative residual [-], iterations (1 for LU)."""
        b2 = b.reshape(b.shape[0], -1)
        bn = np.linalg.norm(b2, axis=0)
        bn_safe = np.where(bn > 0, bn, 1.0)
        if self.method == "direct":
            x = self._lu.solve(b2)
            res = float(np.max(np.linalg.norm(self.h @ x - b2, axis=0) / bn_safe))
            return x.reshape(b.shape), res, 1
        x = np.zeros_like(b2) if x0 is None else x0.reshape(b2.shape).copy()
        r = b2 - self.h @ x
        z = self._precondition(r)
        p = z.copy()
        rz = np.einsum("ik,ik->k", r, z)
        it = 0
        rel = np.sqrt(np.einsum("ik,ik->k", r, r)) / bn_safe
        active = (rel > self.tolerance) & (bn > 0)
        while active.any() and it < self.max_iterations:
            ap = self.h @ p
            pap = np.einsum("ik,ik->k", p, ap)
            alpha = np.where(active & (pap != 0), rz / np.where(pap != 0, pap, 1.0), 0.0)
            x += alpha * p
            r -= alpha * ap
            rel = np.sqrt(np.einsum("ik,ik->k", r, r)) / bn_safe
            active = (rel > self.tolerance) & (bn > 0)
            z = self._precondition(r)
            rz_new = np.einsum("ik,ik->k", r, z)
            beta = np.where(active, rz_new / np.where(rz != 0, rz, 1.0), 0.0)
            p = z + beta * p
            rz = rz_new
            it += 1
        res = float(np.max(np.linalg.norm(b2 - self.h @ x, axis=0) / bn_safe))
        return x.reshape(b.shape), res, it


@dataclass(frozen=True)
class NonaffineSolution:
    """Solution of H x = F for the non-affine relaxation of the six unit strains.

    Attributes
    ----------
    displacements : ndarray, shape (D, 6)
        Non-affine generalised displacements per unit strain (zero on removed/pinned dofs) [m, rad].
    correction : ndarray, shape (6, 6)
        F^T H^+ F [N m] (subtract / V from the affine tensor).
    residual : float
        max_k ||H x_k - F_k|| / ||F_k|| over the kept dofs [-].
    converged : bool
        residual below ``tolerance``.
    iterations : int
        1 for the direct (sparse LU) solve; CG iterations otherwise.
    solver : str
        "direct" or "cg".
    spin_pins : int
        Number of floppy spin directions pinned (grains whose contacts are all collinear).
    regularization : float
        Diagonal shift s of the factorised matrix H + s I (direct path, removed again by iterative
        refinement; see :func:`solve_nonaffine`), or the shift CG's preconditioner needed [same units as
        H]; 0 if none.
    zero_modes : int
        Direct path: pivots of H + s I below ZERO_PIVOT_FACTOR * s, i.e. (near-)zero-energy modes left
        after rattler removal and spin pinning (rolling chains of frictional packs); 0 for CG (not
        measured).
    factor_nonzeros : int
        Direct path: non-zeros of the LU factors (memory ~12 bytes each); 0 for CG.
    """

    displacements: np.ndarray
    correction: np.ndarray
    residual: float
    converged: bool
    iterations: int
    solver: str
    spin_pins: int
    regularization: float
    zero_modes: int = 0
    factor_nonzeros: int = 0


def reduced_matrix(system: StiffnessSystem, kept_dofs: np.ndarray):
    """H restricted to ``kept_dofs`` with exactly floppy spins pinned; returns (H_kept, spin_pins)."""
    h = system.hessian[kept_dofs][:, kept_dofs].tocsc()
    if system.dofs_per_grain == 6:
        return _pin_floppy_spins(h, kept_dofs)
    return h, 0


#: Diagonal shift of the factorised nonaffine system, relative to the mean diagonal of H [-]. Frictional
#: packs keep zero-energy modes after the 2-contact rattler rule (chains of 2-3-contact grains rolling on
#: each other without slip: a_i w_i + a_j w_j parallel to n at every contact), which the per-grain spin
#: test of :func:`_pin_floppy_spins` cannot see; LU without pivoting then breaks down on zero pivots.
#: The shifted matrix H + s I is positive definite for every PSD H; iterative refinement against the
#: unshifted H removes the bias on every mode whose stiffness is >> s (rate s / (lambda + s) per step).
NULLSPACE_SHIFT = 1e-12

#: Iteration cap of the refinement (each step is one pair of triangular solves with six right-hand sides).
REFINEMENT_MAX_ITERATIONS = 400

#: A pivot of the shifted factorisation below this multiple of the shift marks a (near-)zero-energy mode
#: (its stiffness is at most ~ this multiple of s) [-]; reported as ``zero_modes``.
ZERO_PIVOT_FACTOR = 100.0


def solve_nonaffine(system: StiffnessSystem, kept_dofs: np.ndarray, tolerance: float = 1e-8,
                    solver: str = "auto") -> NonaffineSolution:
    """Solve H x = F on the kept dofs (sparse LU up to ``direct_solver_limit`` dofs, block-Jacobi PCG above; six RHS).

    Parameters
    ----------
    system : StiffnessSystem
        Assembled H and F.
    kept_dofs : ndarray of int
        Dofs that remain after removing rattlers and pinning one grain's translation.
    tolerance : float
        Relative residual ||H x - F|| / ||F|| below which the solve counts as converged [-].
    solver : {"auto", "direct", "cg"}
        "auto": direct (:class:`pack.linalg.SymmetricLU`, nested-dissection ordered sparse LU) up to
        ``direct_solver_limit(dofs_per_grain)`` dofs (``DIRECT_SOLVER_MAX_DOFS``, the measured crossover),
        block-Jacobi PCG (:class:`LinearSolver`) above.

    Notes
    -----
    H is positive semi-definite. Exactly floppy single-grain spins (a grain whose contact normals are
    all collinear has a free spin about that axis) are pinned by adding lambda v v^T to H: v is an exact
    null vector with F . v = 0, so the solution on the range of H is unchanged.

    Zero modes spread over several grains (frictional packs: chains of grains with 2-3 contacts rolling
    on each other without slip, Z ~ 4.5) are not found by that test. The direct path therefore solves
    the consistent singular system by iterated Tikhonov refinement (Hanke & Groetsch 1998, J. Optim.
    Theory Appl. 98, 37, eq. 1.3):

    .. math::

        x_0 = 0,\\qquad x_{k+1} = x_k + (H + sI)^{-1}(F - H x_k),\\qquad s = \\mathrm{NULLSPACE\\_SHIFT}\\,
        \\overline{\\mathrm{diag}\\,H}

    which converges to the pseudo-inverse solution H^+ F whenever F lies in the range of H. An exact
    zero mode v has B v = 0 at every contact, hence F . v = (B v)^T K (E l) = 0: the affine forces never
    load it and the moduli are defined. If F did load a zero mode, the residual would stall at
    ||P_null F|| / ||F|| > tolerance and the result is flagged ``converged = False`` (the modulus is then
    genuinely undefined: nothing is clipped or hidden). The shift is reported in ``regularization`` and
    the number of (near-)zero pivots in ``zero_modes``.

    The CG path (large systems) needs no change: preconditioned CG on a consistent positive semi-definite
    system converges to a solution on the range of H (Kaasschieter 1988, J. Comput. Appl. Math. 24,
    265); measured on the 200-grain frictional case: 257 iterations, C within 1e-8 of the direct path.
    Its ``zero_modes`` is not measured (0).
    """
    h, pins = reduced_matrix(system, kept_dofs)
    f = system.affine_forces[kept_dofs]
    dpg = system.dofs_per_grain
    d = h.shape[0]
    if solver not in ("auto", "direct", "cg"):
        raise ValueError(f"solver = {solver!r}; allowed: 'auto', 'direct', 'cg'")
    method = ("direct" if d <= direct_solver_limit(dpg) else "cg") if solver == "auto" else solver
    zero_modes = 0
    factor_nnz = 0
    if method == "direct":
        hc = h.tocsr()
        shift = NULLSPACE_SHIFT * float(np.mean(np.abs(hc.diagonal())))
        lu = SymmetricLU(hc + shift * sp.identity(d, format="csr"))
        zero_modes = int(np.sum(np.abs(lu.pivots) < ZERO_PIVOT_FACTOR * shift))
        factor_nnz = int(lu.nnz)
        fn = np.linalg.norm(f, axis=0)
        fn_safe = np.where(fn > 0, fn, 1.0)
        x = np.zeros_like(f)
        r = f.copy()
        residual = float(np.max(np.linalg.norm(r, axis=0) / fn_safe))
        its = 0
        while its < REFINEMENT_MAX_ITERATIONS and residual >= 1e-3 * tolerance:
            x = x + lu.solve(r)
            r = f - hc @ x
            new = float(np.max(np.linalg.norm(r, axis=0) / fn_safe))
            its += 1
            stalled = new > 0.999 * residual
            residual = new
            if stalled and residual < tolerance:
                break
        regularization = shift
    else:
        ls = LinearSolver(h, kept_dofs // dpg, kept_dofs % dpg, dpg, method=method)
        x, residual, its = ls.solve(f)
        regularization = ls.regularization
    full = np.zeros_like(system.affine_forces)
    full[kept_dofs] = x
    corr = f.T @ x
    return NonaffineSolution(displacements=full, correction=0.5 * (corr + corr.T), residual=residual,
                             converged=bool(residual < tolerance and np.all(np.isfinite(x))), iterations=its,
                             solver=method, spin_pins=pins, regularization=regularization,
                             zero_modes=zero_modes, factor_nonzeros=factor_nnz)


def _pin_floppy_spins(h: sp.csc_matrix, kept_dofs: np.ndarray) -> tuple[sp.csc_matrix, int]:
    """Add lambda v v^T for exact null spin directions of the 3x3 rotational diagonal blocks."""
    is_rot = (kept_dofs % 6) >= 3
    rot_pos = np.nonzero(is_rot)[0]
    if rot_pos.size == 0:
        return h, 0
    # kept rotational dofs come in complete triples per grain (rattlers are removed whole)
    trip = rot_pos.reshape(-1, 3)
    blocks = np.zeros((trip.shape[0], 3, 3))
    hcsr = h.tocsr()
    for a in range(3):
        for b in range(3):
            blocks[:, a, b] = np.asarray(hcsr[trip[:, a], trip[:, b]]).ravel()
    w, v = np.linalg.eigh(blocks)
    scale = np.maximum(w[:, -1], np.finfo(float).tiny)
    floppy = w < 1e-10 * scale[:, None]
    if not floppy.any():
        return h, 0
    gi, mode = np.nonzero(floppy)
    rows, cols, vals = [], [], []
    for g, md in zip(gi, mode):
        vec = v[g, :, md]
        for a in range(3):
            for b in range(3):
                rows.append(trip[g, a]); cols.append(trip[g, b]); vals.append(scale[g] * vec[a] * vec[b])
    add = sp.coo_matrix((vals, (rows, cols)), shape=h.shape).tocsc()
    return (h + add).tocsc(), int(len(gi))


def candidate_pairs(state: PackState, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (i < j) whose surface gap is below ``margin`` [m], with the integer image shift of j.

    Returns i, j and shift (M, 3) such that l = (s_j - s_i + shift) @ cell is the minimum image.
    """
    cell = np.asarray(state.cell, dtype=float)
    r = np.asarray(state.radii, dtype=float)
    s_raw = np.asarray(state.positions, dtype=float) @ np.linalg.inv(cell)
    s = s_raw - np.floor(s_raw)
    cutoff = 2.0 * r.max() + margin
    if np.allclose(cell, np.diag(np.diag(cell))):
        box = np.diag(cell).copy()
        x = s * box
        x = np.where(x >= box, x - box, x)
        tree = cKDTree(x, boxsize=box)
        pairs = tree.query_pairs(cutoff, output_type="ndarray")
        i, j = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    else:
        ii, jj = [], []
        for a in range(len(r)):
            ds = s[a + 1:] - s[a]
            ds -= np.round(ds)
            d = np.linalg.norm(ds @ cell, axis=1)
            b = np.nonzero(d < cutoff)[0] + a + 1
            ii.append(np.full(b.size, a)); jj.append(b)
        i = np.concatenate(ii) if ii else np.zeros(0, int)
        j = np.concatenate(jj) if jj else np.zeros(0, int)
    ds = s_raw[j] - s_raw[i]           # shifts refer to the unwrapped coordinates callers use
    shift = -np.round(ds)
    l = (ds + shift) @ cell
    gap = np.linalg.norm(l, axis=1) - r[i] - r[j]
    keep = gap < margin
    return i[keep], j[keep], shift[keep]


#: An eigenvalue of the scaled spring stiffness below this fraction of its mean diagonal is a mechanism [-]
#: (exact mechanisms are zero to round-off, ~1e-16; the softest elastic modes of the packs are ~1e-6).
MECHANISM_TOL = 1e-10
#: Smallest block of the block iteration (the block holds at least twice the mechanisms counted), its largest
#: number of sweeps, and the shift of the factorised matrix relative to its mean diagonal (far below the softest
#: elastic mode, far above round-off).
MECHANISM_BATCH = 32
MECHANISM_MAX_SWEEPS = 8
MECHANISM_SHIFT = 1e-12


def _negative_inertia(a: sp.spmatrix, shift: float) -> int:
    """Number of eigenvalues of the symmetric ``a`` below ``shift``: the negative pivots of A - shift I.

    The LU factors are computed in nested-dissection order with no pivot off the diagonal, so A - shift I =
    L D L^T with D the pivots, and Sylvester's law of inertia gives the count of negative eigenvalues as the
    count of negative pivots (Parlett, The Symmetric Eigenvalue Problem, 1998, Sec. 3.3). Raises
    ``ArithmeticError`` if SuperLU had to leave the diagonal (an exactly zero pivot), where the count would
    not hold.
    """
    size = a.shape[0]
    try:
        lu = SymmetricLU(a - shift * sp.identity(size, format="csr"), pivot_threshold=0.0)
    except RuntimeError as exc:  # an exactly singular pivot
        raise ArithmeticError(f"inertia count of the spring stiffness failed: {exc}") from exc
    if not np.array_equal(lu.row_permutation, np.arange(size)):
        raise ArithmeticError("inertia count of the spring stiffness failed: a pivot left the diagonal")
    return int(np.sum(lu.pivots < 0.0))


def spring_mechanisms(h: sp.spmatrix, scale: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the zero-energy modes (mechanisms) of a positive semi-definite spring stiffness.

    ``h`` is the reduced spring-only stiffness (kept dofs, no prestress term) [N/m, N, N m]; ``scale`` (D,) makes
    the dofs commensurate (1 for translations, 1 / r for rotations). The mechanisms of frictional packs are
    chains of grains that roll on each other without slip; with the prestress term they are unstable, so the
    prestressed tangent holds them (:func:`solve_held`).

    How many there are is counted first, exactly: the eigenvalues below ``MECHANISM_TOL`` times the mean
    diagonal, by the inertia of the shifted matrix (:func:`_negative_inertia`). A mechanism spread over many
    grains need not leave a small pivot, so pivot sizes cannot count them. The basis then comes from subspace
    (block inverse) iteration with the factorised, slightly shifted scaled matrix (Saad, Numerical Methods for
    Large Eigenvalue Problems, 2nd ed. 2011, Sec. 5.1): a zero mode converges at the rate shift / lambda_min
    ~ 1e-6 per sweep against the softest elastic mode. Returns shape (D, k); raises ``ArithmeticError`` when
    the iteration does not find as many mechanisms as counted within ``MECHANISM_MAX_SWEEPS`` sweeps.
    """
    d = sp.diags(scale)
    a = (d @ h @ d).tocsr()
    a = 0.5 * (a + a.T)
    size = a.shape[0]
    if size == 0:
        return np.zeros((0, 0))
    diag = float(np.mean(np.abs(a.diagonal())))
    if diag == 0.0:  # no spring at all: every dof is a mechanism
        return np.eye(size)
    count = _negative_inertia(a, MECHANISM_TOL * diag)
    if count == 0:
        return np.zeros((size, 0))
    lu = SymmetricLU(a + MECHANISM_SHIFT * diag * sp.identity(size, format="csr"))
    rng = np.random.default_rng(0)  # fixed: the same pack gives the same basis
    k = min(max(MECHANISM_BATCH, 2 * count), size)
    x = np.linalg.qr(rng.standard_normal((size, k)))[0]
    found = 0
    for sweep in range(MECHANISM_MAX_SWEEPS):
        x = np.linalg.qr(lu.solve(x))[0]
        ritz = x.T @ (a @ x)
        w, v = np.linalg.eigh(0.5 * (ritz + ritz.T))
        zero = w < MECHANISM_TOL * diag
        found = int(zero.sum())
        if found == count and sweep >= 1:  # a second sweep takes the basis from ~1e-10 to round-off
            return np.linalg.qr(x @ v[:, zero])[0]
    raise ArithmeticError(f"spring_mechanisms: the block iteration found {found} of the {count} mechanisms "
                          f"(eigenvalues below {MECHANISM_TOL:g} of the mean diagonal) in "
                          f"{MECHANISM_MAX_SWEEPS} sweeps")


def solve_held(h: sp.spmatrix, f: np.ndarray, mechanisms: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, float]:
    """x with H x = f - N lam and N^T x = 0 in the scaled dofs: the response with the mechanisms N held.

    The bordered system [[S H S, c N], [c N^T, 0]] [y; lam] = [S f; 0] (x = S y, c the mean diagonal) by sparse LU
    with partial pivoting; returns (x, relative residual of the bordered solve)."""
    import scipy.sparse.linalg as spla

    d = sp.diags(scale)
    a = (d @ h @ d).tocsr()
    c = float(np.mean(np.abs(a.diagonal()))) if a.shape[0] else 1.0
    nm = sp.csr_matrix(mechanisms * c)
    mat = sp.bmat([[a, nm], [nm.T, None]], format="csc") if mechanisms.shape[1] else a.tocsc()
    rhs = np.zeros((mat.shape[0],) + f.shape[1:])
    rhs[: a.shape[0]] = f * (scale[:, None] if f.ndim == 2 else scale)
    lu = spla.splu(mat)
    y = lu.solve(rhs)
    y = y + lu.solve(rhs - mat @ y)
    res = float(np.linalg.norm(rhs - mat @ y) / max(np.linalg.norm(rhs), 1e-300))
    x = y[: a.shape[0]]
    return x * (scale[:, None] if f.ndim == 2 else scale), res
