"""Small-strain dynamic operators at a geostatic state, and modal analysis.

About the geostatic state the incremental stiffness of the hypoelastic law is the isotropic tangent
D(p0) = K_dyn(p0) I x I + 2 G(p0) I_dev (see :mod:`fem.geostatic`; initial-stress stiffness neglected), so

.. math::

    \\int_\\Omega \\rho\\,\\ddot{\\mathbf u}\\cdot\\mathbf v
      + \\int_\\Omega \\boldsymbol\\varepsilon(\\mathbf u) : \\mathbf D(p_0) : \\boldsymbol\\varepsilon(\\mathbf v) = 0

and the modes solve K x = omega^2 M x (base fixed, free surface, sides periodic or on rollers).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from skfem import BilinearForm

from fem.column import factorize
from fem.geostatic import GeostaticResult

__all__ = ["modes", "ModesResult", "dynamic_operators", "require_converged"]


def require_converged(s: GeostaticResult) -> None:
    """Raise ValueError if the geostatic state did not converge (its moduli would be meaningless)."""
    if not s.converged:
        raise ValueError(f"the geostatic state did not converge (relative residual {s.residual:.3e}); "
                         "modes and waves need a converged state: raise max_iterations or load_steps")


def dynamic_operators(s: GeostaticResult):
    """Assemble the small-strain stiffness K [N/m] and consistent mass M [kg] (full dofs) at state ``s``."""
    disc = s.column.discretization

    @BilinearForm
    def mass(u, v, w):
        return w["rho"] * np.sum(u * v, axis=0)

    f = s.fields
    K = disc.operator.stiffness(f.bulk_dynamic, f.shear)
    M = mass.assemble(disc.basis, rho=f.density * np.ones_like(f.shear))
    return K.tocsr(), M.tocsr()


@dataclass(frozen=True, eq=False)
class ModesResult:
    """Natural modes of a column about its geostatic state.

    Attributes
    ----------
    frequencies : ndarray (k,)
        Natural frequencies f = omega / (2 pi) [Hz], ascending.
    kinds : tuple of str
        "shear" if most of the mode's kinetic energy is in horizontal motion, else "compression".
    horizontal_fraction : ndarray (k,)
        Fraction of kinetic energy x^T M_h x / x^T M x in the horizontal components [-].
    shapes : ndarray (k, N)
        Mode shapes (full dof vectors, mass-normalised) [m kg^-1/2].
    wall_time : float
        [s].
    converged : bool
        ARPACK returned k eigenpairs (it raises otherwise).
    """

    frequencies: np.ndarray
    kinds: tuple
    horizontal_fraction: np.ndarray
    shapes: np.ndarray
    wall_time: float
    converged: bool = True


def modes(s: GeostaticResult, k: int = 5) -> ModesResult:
    """The ``k`` lowest natural modes, by shift-invert Lanczos (``scipy.sparse.linalg.eigsh``, sigma = 0).

    Parameters
    ----------
    s : GeostaticResult
        The state whose tangent moduli set the stiffness.
    k : int
        Number of modes, in [1, n_free - 1].

    Returns
    -------
    ModesResult

    Examples
    --------
    >>> from fem import Column, ConstantLaw, geostatic
    >>> col = Column(height=10.0, law=ConstantLaw(bulk=1e8, shear=5e7), density=2000.0, elements=40, order=2)
    >>> md = modes(geostatic(col), k=2)
    >>> md.kinds
    ('shear', 'compression')
    >>> print(f"{md.frequencies[0]:.4f} {(5e7 / 2000.0) ** 0.5 / 40.0:.4f}")   # V_S / (4 H)
    3.9528 3.9528
    """
    t0 = time.perf_counter()
    require_converged(s)
    disc = s.column.discretization
    T = disc.reduction_fixed_base
    if int(k) != k or not (1 <= k < T.shape[1] - 1):
        raise ValueError(f"k = {k!r} is outside the allowed range [1, {T.shape[1] - 2}]")
    K, M = dynamic_operators(s)
    Kr = (T.T @ K @ T).tocsc()
    Mr = (T.T @ M @ T).tocsc()
    lu = factorize(Kr)
    OPinv = spla.LinearOperator(Kr.shape, matvec=lu.solve, dtype=float)
    # A fixed Lanczos start vector makes the modes bit-reproducible (ARPACK otherwise draws a random one).
    start = np.ones(Kr.shape[0]) / np.sqrt(Kr.shape[0])
    lam, vec = spla.eigsh(Kr, k=int(k), M=Mr, sigma=0.0, which="LM", OPinv=OPinv, v0=start)
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    shapes = (T @ vec).T
    Mx = (M @ shapes.T).T
    total = np.sum(shapes * Mx, axis=1)
    horiz = np.zeros_like(total)
    for c in range(disc.ncomp):
        if c != disc.vcomp:
            idx = disc.components[c]
            horiz += np.sum(shapes[:, idx] * Mx[:, idx], axis=1)
    frac = horiz / total
    kinds = tuple("shear" if f > 0.5 else "compression" for f in frac)
    freqs = np.sqrt(np.maximum(lam, 0.0)) / (2.0 * np.pi)
    return ModesResult(frequencies=freqs, kinds=kinds, horizontal_fraction=frac, shapes=shapes,
                       wall_time=time.perf_counter() - t0)
