"""pack.response.stiffness.spring_mechanisms: the zero-energy modes of a spring stiffness, counted by inertia.

Synthetic positive semi-definite matrices H = B^T B with a known null space: B = [banded, R] P with a
full-rank banded block, a sparse random block R of q columns and a column permutation P, so the q mechanisms
are spread over many dofs (as the rolling chains of a frictional pack are) and the spectrum elsewhere is
bounded away from zero.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from pack.linalg import SymmetricLU
from pack.response.stiffness import (MECHANISM_SHIFT, MECHANISM_TOL, ZERO_PIVOT_FACTOR, _negative_inertia,
                                     spring_mechanisms)

#: ||H N|| / mean diagonal of the returned basis: exact null vectors give round-off (~1e-15 here); 1e-10 is the
#: mechanism threshold MECHANISM_TOL itself, so a basis meeting it holds no elastic mode
NULL_RESIDUAL = MECHANISM_TOL
#: distance of the returned subspace from the true null space (spectral norm of the projector difference): the
#: dense eigenvectors are exact to ~1e-12 on these matrices
SUBSPACE_TOL = 1e-8


def psd_with_null(size: int, q: int, seed: int) -> sp.csr_matrix:
    rng = np.random.default_rng(seed)
    m = size - q
    band = sp.diags([np.full(m, 2.0), rng.uniform(-0.5, 0.5, m - 1)], [0, 1], shape=(m, m))
    if q:
        r = sp.random(m, q, density=min(1.0, 8.0 / q), random_state=seed, data_rvs=rng.standard_normal)
    else:
        r = sp.csr_matrix((m, 0))
    b = sp.hstack([band, r]).tocsr()[:, rng.permutation(size)]
    return (b.T @ b).tocsr()


def true_null_space(h: sp.spmatrix, q: int) -> np.ndarray:
    w, v = np.linalg.eigh(h.toarray())
    return v[:, :q]


@pytest.mark.parametrize("size, q", [(300, 0), (300, 1), (300, 3), (600, 40)])
def test_finds_exactly_the_null_space(size, q):
    h = psd_with_null(size, q, seed=1)
    n = spring_mechanisms(h, np.ones(size))
    assert n.shape == (size, q)
    if q == 0:
        return
    diag = float(np.mean(h.diagonal()))
    assert np.linalg.norm(h @ n, axis=0).max() / diag < NULL_RESIDUAL
    assert np.allclose(n.T @ n, np.eye(q), atol=1e-12)  # orthonormal (QR): round-off
    z = true_null_space(h, q)
    assert np.linalg.norm(n @ n.T - z @ z.T, 2) < SUBSPACE_TOL


def test_a_spread_mechanism_leaves_no_small_pivot():
    """The reason the count is by inertia: this one mechanism leaves every pivot of the shifted factorisation
    above the small-pivot threshold an earlier version used (ZERO_PIVOT_FACTOR x shift), which missed it."""
    h = psd_with_null(300, 1, seed=1)
    diag = float(np.mean(h.diagonal()))
    lu = SymmetricLU(h + MECHANISM_SHIFT * diag * sp.identity(300, format="csr"))
    assert np.min(np.abs(lu.pivots)) > ZERO_PIVOT_FACTOR * MECHANISM_SHIFT * diag
    assert _negative_inertia(h, MECHANISM_TOL * diag) == 1
    assert spring_mechanisms(h, np.ones(300)).shape == (300, 1)


def test_scaled_dofs():
    """``scale`` makes the dofs commensurate: the mechanisms are those of diag(scale) h diag(scale)."""
    h = psd_with_null(300, 3, seed=2)
    scale = np.where(np.arange(300) % 2, 1e-3, 1.0)  # rotations scaled by 1 / r with r = 1 mm
    d_inv = sp.diags(1.0 / scale)
    n = spring_mechanisms((d_inv @ h @ d_inv).tocsr(), scale)
    z = true_null_space(h, 3)
    assert np.linalg.norm(n @ n.T - z @ z.T, 2) < SUBSPACE_TOL


def test_inertia_counts_the_eigenvalues_below_the_shift():
    h = psd_with_null(200, 5, seed=3)
    w = np.linalg.eigvalsh(h.toarray())
    for shift in (1e-10, 0.5, 1.0, 2.0):
        assert _negative_inertia(h, shift) == int(np.sum(w < shift))


def test_empty_and_springless():
    assert spring_mechanisms(sp.csr_matrix((0, 0)), np.ones(0)).shape == (0, 0)
    n = spring_mechanisms(sp.csr_matrix((4, 4)), np.ones(4))  # no spring: every dof is a mechanism
    assert np.allclose(n, np.eye(4))
