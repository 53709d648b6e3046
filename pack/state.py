"""The state of a grain pack in a periodic (possibly sheared) cell: geometry, contact law, contact history.

Conventions
-----------
- ``cell`` is a (3, 3) array whose ROWS are the periodic cell vectors a1, a2, a3 [m]; the cell volume is
  ``abs(det(cell))``. A Cartesian position x has fractional coordinates s = x @ inv(cell).
- The minimum-image separation of grains i -> j is ``d = x_j - x_i`` wrapped in fractional space
  (``ds - round(ds)``) and mapped back with ``@ cell``.
- ``overlap`` delta = r_i + r_j - |d| [m]; a contact is a pair with delta > 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from emt import Grain

__all__ = ["PackState", "ContactLaw", "FRICTIONLESS", "BondSpec", "Bonds", "TangentialSprings", "Contacts",
           "find_contacts", "pair_constants", "contact_stiffness"]


@dataclass(frozen=True)
class BondSpec:
    """The cement of bonded contacts (:mod:`pack.interactions.bonds`): its material and strength.

    Attributes
    ----------
    cement : emt.Grain
        Cement material (e.g. ``emt.HYDRATE``) [Pa, -].
    tensile_strength : float
        Largest tensile stress at the bond periphery before it breaks [Pa], > 0 (inf: never in tension).
    shear_strength : float
        Largest shear stress at the bond periphery before it breaks [Pa], > 0 (inf: never in shear).
    """

    cement: Grain
    tensile_strength: float
    shear_strength: float

    def __post_init__(self):
        if not isinstance(self.cement, Grain):
            raise ValueError(f"cement = {self.cement!r} must be an emt.Grain")
        for name in ("tensile_strength", "shear_strength"):
            v = getattr(self, name)
            if not (v > 0):
                raise ValueError(f"{name} = {v!r} is outside the allowed range (0, inf] [Pa]")


@dataclass(frozen=True)
class ContactLaw:
    """The contact law a pack was prepared with, and with which its forces, network and moduli are evaluated.

    Attributes
    ----------
    friction : float or None
        None: frictionless (Hertz normal forces only, 3 degrees of freedom per grain). A number mu >= 0 [-]:
        Hertz normal forces plus Mindlin tangential springs with the Coulomb cone |f_t| <= mu f_n and grain
        rotations (6 degrees of freedom per grain); mu = 0 makes every tangential force zero.
    bond : BondSpec or None
        The cement of the pack's bonded contacts (:class:`Bonds`, :mod:`pack.interactions.bonds`), which act
        in parallel with the frictional contact; needs ``friction``. None: no bonds.

    >>> ContactLaw().name, ContactLaw(friction=0.5).name
    ('frictionless', 'frictional')
    """

    friction: float | None = None
    bond: BondSpec | None = None

    def __post_init__(self):
        if self.friction is not None and not (np.isfinite(self.friction) and self.friction >= 0):
            raise ValueError(f"friction = {self.friction!r} is outside the allowed range [0, inf) (or None: frictionless)")
        if self.bond is not None and self.friction is None:
            raise ValueError("bond needs friction: bonded contacts act in parallel with the frictional contact "
                             "(rotations, tangential springs); allowed: friction >= 0 with a bond")

    @property
    def frictional(self) -> bool:
        """True when the law has tangential springs (friction is a number)."""
        return self.friction is not None

    @property
    def bonded(self) -> bool:
        """True when the law has bonded contacts (a bond spec)."""
        return self.bond is not None

    @property
    def name(self) -> str:
        """"frictionless", "frictional" or "bonded"."""
        return "bonded" if self.bonded else ("frictional" if self.frictional else "frictionless")


#: The default contact law: Hertz normal forces only.
FRICTIONLESS = ContactLaw()


@dataclass(frozen=True)
class TangentialSprings:
    """History of the Mindlin tangential springs of a pack (one row per touching pair).

    Attributes
    ----------
    i, j : ndarray of int, shape (M,)
        Grain indices of each spring, i < j.
    displacement : ndarray, shape (M, 3)
        Elastic tangential displacement u of j relative to i at the contact, in the contact's tangent plane
        [m]; the tangential force on j is -k_t u (:mod:`pack.interactions.mindlin`).
    """

    i: np.ndarray
    j: np.ndarray
    displacement: np.ndarray

    @property
    def count(self) -> int:
        """Number of springs."""
        return int(self.i.shape[0])

    @staticmethod
    def empty() -> "TangentialSprings":
        """No springs."""
        return TangentialSprings(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)))


@dataclass(frozen=True)
class Bonds:
    """Cemented (bonded) contacts of a pack, one row per bond (:mod:`pack.interactions.bonds`).

    Attributes
    ----------
    i, j : ndarray of int, shape (B,)
        Grain indices of each bond, i < j.
    radius : ndarray, shape (B,)
        Bond (cement disc) radius a [m].
    normal_stiffness, shear_stiffness : ndarray, shape (B,)
        Bond stiffness k_n^b, k_t^b [N/m].
    bending_stiffness, twisting_stiffness : ndarray, shape (B,)
        Bond rotational stiffness k_b, k_w [N m / rad].
    length : ndarray, shape (B,)
        Centre-to-centre distance at which the bond carries no normal force (its formation) [m].
    shear_displacement : ndarray, shape (B, 3)
        Elastic tangential displacement of j relative to i stored in the bond [m].
    bending_rotation : ndarray, shape (B, 3)
        Relative rotation of j against i perpendicular to the bond axis, stored in the bond [rad].
    twisting_rotation : ndarray, shape (B,)
        Relative rotation of j against i about the axis i -> j, stored in the bond [rad].
    intact : ndarray of bool, shape (B,)
        False once the bond has broken (it then carries nothing; the contact stays a frictional one).
    """

    i: np.ndarray
    j: np.ndarray
    radius: np.ndarray
    normal_stiffness: np.ndarray
    shear_stiffness: np.ndarray
    bending_stiffness: np.ndarray
    twisting_stiffness: np.ndarray
    length: np.ndarray
    shear_displacement: np.ndarray
    bending_rotation: np.ndarray
    twisting_rotation: np.ndarray
    intact: np.ndarray

    @property
    def count(self) -> int:
        """Number of bonds, intact or broken."""
        return int(self.i.shape[0])

    @property
    def intact_count(self) -> int:
        """Number of intact bonds."""
        return int(np.count_nonzero(self.intact))


@dataclass(frozen=True)
class PackState:
    """Grains in a periodic cell.

    Attributes
    ----------
    cell : ndarray, shape (3, 3)
        Rows are the cell vectors [m].
    positions : ndarray, shape (N, 3)
        Grain centres, Cartesian [m].
    radii : ndarray, shape (N,)
        Grain radii [m].
    material : ndarray of int, shape (N,)
        Index of each grain's material in ``grains``.
    grains : tuple of emt.Grain
        Materials.
    rotations : ndarray, shape (N, 3) or None
        Accumulated small rotation vectors [rad]; None when rotations are not simulated.
    contact_law : ContactLaw
        The contact law of the pack (frictionless by default); it decides the rattler rule and the moduli
        model of the next steps.
    springs : TangentialSprings or None
        Tangential spring history of a frictional pack (None: no springs, e.g. a frictionless pack).
    bonds : Bonds or None
        Bonded contacts of a pack whose contact law has a bond spec (None: no bonds).
    """

    cell: np.ndarray
    positions: np.ndarray
    radii: np.ndarray
    material: np.ndarray
    grains: tuple[Grain, ...]
    rotations: np.ndarray | None = None
    contact_law: ContactLaw = FRICTIONLESS
    springs: TangentialSprings | None = field(default=None, compare=False, repr=False)
    bonds: Bonds | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if (self.bonds is not None) != self.contact_law.bonded:
            raise ValueError(f"bonds = {'given' if self.bonds is not None else 'None'} does not match the contact law "
                             f"{self.contact_law.name!r}: a bonded law needs bonds and bonds need a bonded law")

    @property
    def n(self) -> int:
        """Number of grains."""
        return int(self.radii.shape[0])

    @property
    def volume(self) -> float:
        """Cell volume |det(cell)| [m^3]."""
        return float(abs(np.linalg.det(self.cell)))

    @property
    def solid_fraction(self) -> float:
        """Solid fraction phi = sum(4/3 pi r^3) / V [-] (overlaps not subtracted)."""
        return float(np.sum(4.0 / 3.0 * np.pi * self.radii**3) / self.volume)

    @property
    def masses(self) -> np.ndarray:
        """Grain masses [kg]."""
        dens = np.array([g.density for g in self.grains])[self.material]
        return dens * 4.0 / 3.0 * np.pi * self.radii**3


@dataclass(frozen=True)
class Contacts:
    """Contact geometry of a pack (pairs with positive overlap).

    Attributes
    ----------
    i, j : ndarray of int, shape (M,)
        Grain indices, i < j.
    branch : ndarray, shape (M, 3)
        Minimum-image centre-to-centre vector from i to j [m].
    normal : ndarray, shape (M, 3)
        Unit vector branch / |branch|.
    overlap : ndarray, shape (M,)
        r_i + r_j - |branch| [m], > 0.
    """

    i: np.ndarray
    j: np.ndarray
    branch: np.ndarray
    normal: np.ndarray
    overlap: np.ndarray

    @property
    def count(self) -> int:
        return int(self.i.shape[0])


def find_contacts(state: PackState) -> Contacts:
    """All pairs with positive overlap, by a plain all-pairs search (reference implementation).

    O(N^2) in memory chunks; the relaxation uses neighbour lists instead. Suitable for N up to a few
    thousand and as the reference in tests.
    """
    x = np.asarray(state.positions, dtype=float)
    r = np.asarray(state.radii, dtype=float)
    inv = np.linalg.inv(state.cell)
    s = x @ inv
    ii, jj, bb = [], [], []
    chunk = max(1, 2_000_000 // max(1, len(r)))
    for start in range(0, len(r), chunk):
        sl = slice(start, min(len(r), start + chunk))
        ds = s[None, :, :] - s[sl, None, :]
        ds -= np.round(ds)
        d = ds @ state.cell
        dist = np.linalg.norm(d, axis=-1)
        ov = r[sl, None] + r[None, :] - dist
        a, b = np.nonzero(ov > 0)
        a = a + start
        keep = b > a
        ii.append(a[keep]); jj.append(b[keep]); bb.append(d[a[keep] - start, b[keep]])
    i = np.concatenate(ii) if ii else np.zeros(0, int)
    j = np.concatenate(jj) if jj else np.zeros(0, int)
    branch = np.concatenate(bb) if bb else np.zeros((0, 3))
    length = np.linalg.norm(branch, axis=1)
    return Contacts(i=i, j=j, branch=branch, normal=branch / length[:, None], overlap=r[i] + r[j] - length)


def pair_constants(state: PackState, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pair contact constants (E* [Pa], G* [Pa], R* [m]) from emt's contact law (one definition).

    Grains i and j may differ in radius and material.
    """
    from emt import contact

    shear = np.array([g.shear_modulus for g in state.grains])
    nu = np.array([g.poisson_ratio for g in state.grains])
    mi, mj = state.material[i], state.material[j]
    e_star = contact.effective_young_modulus(shear[mi], nu[mi], shear[mj], nu[mj])
    g_star = contact.effective_shear_modulus(shear[mi], nu[mi], shear[mj], nu[mj])
    r_star = contact.effective_radius(state.radii[i], state.radii[j])
    return e_star, g_star, r_star


def contact_stiffness(state: PackState, contacts: Contacts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normal force f_n [N], normal stiffness k_n [N/m] and Mindlin tangential stiffness k_t [N/m] per contact."""
    from emt import contact

    e_star, g_star, r_star = pair_constants(state, contacts.i, contacts.j)
    return (
        contact.hertz_force(contacts.overlap, e_star, r_star),
        contact.hertz_stiffness(contacts.overlap, e_star, r_star),
        contact.mindlin_stiffness(contacts.overlap, g_star, r_star),
    )


def spring_forces(state: PackState, springs: TangentialSprings, i: np.ndarray, j: np.ndarray,
                  overlap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mindlin tangential force f_t = -k_t u on j [N] and k_t [N/m] of the touching pairs (i, j) with overlaps
    ``overlap`` [m], from the spring displacements u of ``springs`` (zero for a pair without a spring)."""
    from emt import contact

    key = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(springs.i, springs.j))}
    u = np.zeros((len(i), 3))
    for k, (a, b) in enumerate(zip(i, j)):
        q = key.get((int(a), int(b)))
        if q is not None:
            u[k] = springs.displacement[q]
    _e, g_star, r_star = pair_constants(state, i, j)
    kt = contact.mindlin_stiffness(overlap, g_star, r_star)
    return -kt[:, None] * u, kt
