"""Contact network statistics: coordination (mechanical, S4 eq. 33), rattlers, fabric, forces, stress.

One rattler rule per contact law (:func:`rattler_min_contacts`), used by the relaxation's convergence test,
:func:`contact_network`, the moduli and the report alike. A rattler is removed together with its contacts, and
the removal is repeated until every remaining grain has at least the law's number of contacts with other
remaining grains (iterative rattler removal):

- frictionless (normal forces only): d + 1 = 4 contacts in three dimensions — fewer cannot balance a grain
  with central forces in a stable way (O'Hern, Silbert, Liu & Nagel 2003, Phys. Rev. E 68, 011306, Sec. III);
- frictional (tangential springs and rotations; also the no-slip spring network of the moduli): 2 contacts —
  a grain with a single contact carries no force, while two contacts can balance force and torque when the
  force lies inside both friction cones; the force-carrying backbone of Agnolin & Roux (2007), Phys. Rev. E
  76, 061302, Sec. III, is what remains after removing grains with fewer than 2 contacts iteratively.
- bonded (cement bonds, :mod:`pack.interactions.bonds`): the frictional rule with every intact bond counted as
  two contacts — a bond carries normal and shear forces and bending and twisting moments, so one bond fixes
  all six degrees of freedom of a grain (the parallel bond of Potyondy & Cundall 2004, Int. J. Rock Mech. Min.
  Sci. 41, 1329, Sec. 2.2) and a grain held by a single bond is load-bearing.

``coordination`` is then Z = 2 N_c' / N' over the remaining (mechanically active) grains;
``coordination_eq33`` is S4 eq. 33, Z = (2 N_c - N_1) / (N - N_0 - N_1), which removes only the grains with
zero or one contact, without iteration (Thornton 2000).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from pack.state import ContactLaw, PackState, spring_forces

__all__ = ["ContactNetwork", "contact_network", "rattlers", "rattler_min_contacts", "mechanical_coordination",
           "RATTLER_MIN_CONTACTS", "FRICTIONAL_RATTLER_MIN_CONTACTS", "pack_contacts"]

#: d + 1 contacts are needed for frictionless force balance in d = 3 (see module docstring).
RATTLER_MIN_CONTACTS = 4
#: fewest contacts of a force-carrying grain with tangential forces (see module docstring).
FRICTIONAL_RATTLER_MIN_CONTACTS = 2


def rattler_min_contacts(law: ContactLaw | bool) -> int:
    """The rattler threshold of a contact law (module docstring): 4 frictionless, 2 with tangential forces (bonded
    laws too; there a bond counts as two contacts).

    ``law`` is a :class:`pack.state.ContactLaw`, or a bool saying whether the model has tangential springs.

    >>> rattler_min_contacts(ContactLaw()), rattler_min_contacts(ContactLaw(friction=0.5)), rattler_min_contacts(True)
    (4, 2, 2)
    """
    tangential = law.frictional if isinstance(law, ContactLaw) else bool(law)
    return FRICTIONAL_RATTLER_MIN_CONTACTS if tangential else RATTLER_MIN_CONTACTS


def mechanical_coordination(n: int, i: np.ndarray, j: np.ndarray) -> float:
    """Mechanical coordination number of a contact list, S4 eq. 33 (Thornton 2000) [-].

    .. math:: Z = \\frac{2 N^c - N_1}{N_B - N_0 - N_1}

    >>> print(f"{mechanical_coordination(4, np.array([0, 1, 2]), np.array([1, 2, 0])):.6e}")  # triangle + 1 loose
    2.000000e+00
    """
    counts = np.bincount(np.concatenate([i, j]).astype(int), minlength=n)
    n0 = int(np.sum(counts == 0))
    n1 = int(np.sum(counts == 1))
    denominator = n - n0 - n1
    return float((2 * len(i) - n1) / denominator) if denominator > 0 else 0.0


@numba.njit(cache=True)
def _rattlers(n, ci, cj, min_contacts):
    count = np.zeros(n, np.int64)
    for c in range(ci.shape[0]):
        count[ci[c]] += 1
        count[cj[c]] += 1
    alive = np.ones(ci.shape[0], np.bool_)
    removed = np.zeros(n, np.bool_)
    changed = True
    while changed:
        changed = False
        for g in range(n):
            if not removed[g] and count[g] < min_contacts:
                removed[g] = True
                changed = True
        if changed:
            for c in range(ci.shape[0]):
                if alive[c] and (removed[ci[c]] or removed[cj[c]]):
                    alive[c] = False
                    count[ci[c]] -= 1
                    count[cj[c]] -= 1
    return removed, alive


def rattlers(n: int, i: np.ndarray, j: np.ndarray, min_contacts: int = RATTLER_MIN_CONTACTS):
    """Iterative rattler removal. Returns (rattler mask (N,), mask of contacts between non-rattlers (M,))."""
    return _rattlers(int(n), np.asarray(i, np.int64), np.asarray(j, np.int64), int(min_contacts))


@dataclass(frozen=True)
class ContactNetwork:
    """Statistics of a pack's contact network (see module docstring for the rattler rule).

    Attributes
    ----------
    coordination : float
        Mechanical Z over non-rattlers after iterative rattler removal (``rule``) [-].
    coordination_eq33 : float
        S4 eq. 33: (2 N_c - N_1) / (N - N_0 - N_1) [-].
    coordination_std : float
        Standard deviation of the contact count over non-rattlers [-].
    rattler_fraction : float
        Fraction of grains that are rattlers [-].
    rattlers : ndarray of bool, shape (N,)
        Rattler mask.
    contacts_per_grain : ndarray of int, shape (N,)
        All contacts of each grain (rattlers included).
    fabric : ndarray, shape (3, 3)
        Fabric tensor <n (x) n> over non-rattler contacts [-] (trace 1).
    forces : ndarray, shape (M,)
        Normal force of every contact [N].
    i, j : ndarray of int, shape (M,)
        Contact pairs.
    branch : ndarray, shape (M, 3)
        Branch vectors x_j - x_i (minimum image) [m].
    overlap : ndarray, shape (M,)
        Overlaps [m].
    stress : ndarray, shape (3, 3)
        sigma = (1/V) sum_c f_c (x) l_c (S4 eq. 22), symmetrised, compression positive [Pa]; f_c the Hertz
        normal force plus, for a state with stored tangential springs, the Mindlin tangential force
        (:func:`pack.state.spring_forces`).
    pressure : float
        trace(stress) / 3 [Pa].
    n_contacts : int
        Number of contacts M.
    rule : str
        The rattler rule applied.
    """

    coordination: float
    coordination_eq33: float
    coordination_std: float
    rattler_fraction: float
    rattlers: np.ndarray
    contacts_per_grain: np.ndarray
    fabric: np.ndarray
    forces: np.ndarray
    i: np.ndarray
    j: np.ndarray
    branch: np.ndarray
    overlap: np.ndarray
    stress: np.ndarray
    pressure: float
    n_contacts: int
    rule: str = ""

    @property
    def mean_force(self) -> float:
        """Mean normal force [N]."""
        return float(self.forces.mean()) if self.forces.size else 0.0


def pack_contacts(state: PackState):
    """Contacts of a state via a skin-free neighbour list: (i, j, branch [m], overlap [m], Hertz normal force [N])."""
    from pack.interactions.hertz import contact_arrays
    from pack.neighbours import build_neighbours, material_tables

    e_table, _ = material_tables(state.grains)
    s = state.positions @ np.linalg.inv(state.cell)
    radii = np.ascontiguousarray(state.radii, float)
    nl, s_w = build_neighbours(s, state.cell, radii, state.material, e_table, 0.0)
    i, j, branch, overlap, force, _ = contact_arrays(s_w, state.cell, nl, radii)
    return i, j, branch, overlap, force


def contact_network(state: PackState, min_contacts: int | None = None) -> ContactNetwork:
    """Contact network statistics of a pack state (Hertz normal forces from ``emt.contact``, tangential forces
    from the state's stored springs).

    Parameters
    ----------
    state : PackState
        Grains in their periodic cell [m].
    min_contacts : int or None
        Rattler threshold of the iterative removal [-]; None: the rule of ``state.contact_law`` (module
        docstring: 4 frictionless, 2 frictional and bonded). ``coordination_eq33`` is rule-free. Bonds enter
        the rattler removal only: ``coordination``, ``forces`` and ``stress`` are those of the touching pairs.

    Returns
    -------
    ContactNetwork

    Examples
    --------
    >>> from pack.generate import lattice
    >>> net = contact_network(lattice("sc", cells=(3, 3, 3), diameter=1e-3, radius_disorder=0.0))
    >>> net.n_contacts  # touching exactly: zero overlap is not a contact
    0
    """
    n = state.n
    i, j, branch, overlap, force = pack_contacts(state)
    m = len(i)
    count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    if min_contacts is None:
        min_contacts = rattler_min_contacts(state.contact_law)
    if int(min_contacts) < 1:
        raise ValueError(f"min_contacts = {min_contacts!r} is outside the allowed range [1, inf)")
    bi, bj = (np.zeros(0, np.int64),) * 2
    if state.bonds is not None:  # an intact bond counts as two contacts (module docstring)
        ok = np.asarray(state.bonds.intact, bool)
        bi, bj = np.asarray(state.bonds.i)[ok], np.asarray(state.bonds.j)[ok]
    ratt, alive = rattlers(n, np.concatenate([i, bi, bi]), np.concatenate([j, bj, bj]), min_contacts)
    alive = alive[:m]
    n_active = int((~ratt).sum())
    if n_active:
        cnt_active = np.bincount(i[alive], minlength=n) + np.bincount(j[alive], minlength=n)
        z = 2.0 * int(alive.sum()) / n_active
        z_std = float(np.std(cnt_active[~ratt]))
    else:
        z, z_std = 0.0, 0.0
    n0 = int((count == 0).sum())
    n1 = int((count == 1).sum())
    z33 = (2.0 * m - n1) / (n - n0 - n1) if n - n0 - n1 > 0 else 0.0
    length = np.linalg.norm(branch, axis=1) if m else np.zeros(0)
    normal = branch / length[:, None] if m else np.zeros((0, 3))
    if alive.any():
        fabric = np.einsum("ca,cb->ab", normal[alive], normal[alive]) / int(alive.sum())
    else:
        fabric = np.zeros((3, 3))
    fc = force[:, None] * normal
    if state.springs is not None and m:  # the stored tangential springs carry part of the stress
        fc = fc + spring_forces(state, state.springs, i, j, overlap)[0]
    stress = np.einsum("ca,cb->ab", fc, branch) / state.volume if m else np.zeros((3, 3))
    stress = 0.5 * (stress + stress.T)
    return ContactNetwork(
        coordination=float(z), coordination_eq33=float(z33), coordination_std=z_std,
        rattler_fraction=float(ratt.mean()) if n else 0.0, rattlers=ratt, contacts_per_grain=count,
        fabric=fabric, forces=force, i=i, j=j, branch=branch, overlap=overlap, stress=stress,
        pressure=float(np.trace(stress) / 3.0), n_contacts=int(m),
        rule=f"iterative removal of grains with fewer than {int(min_contacts)} contacts ({state.contact_law.name}"
             + (", an intact bond counts as two)" if state.bonds is not None else ")"),
    )
