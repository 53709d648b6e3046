"""pack.linalg: nested-dissection ordered LU of symmetric sparse systems."""

import numpy as np
import pytest
import scipy.sparse as sp

from pack.linalg import SymmetricLU, nested_dissection

#: Relative residual of a direct solve: round-off of a well-conditioned 400 x 400 system is ~1e-14;
#: 1e-10 leaves room for pivot growth.
SOLVE_TOL = 1e-10


def _laplacian_3d(m: int) -> sp.csr_matrix:
    """Periodic 3D grid Laplacian + identity (the graph of a pack's contact network, roughly)."""
    one = sp.diags([np.ones(m - 1), np.ones(m - 1)], [-1, 1], shape=(m, m)).tolil()
    one[0, m - 1] = one[m - 1, 0] = 1.0
    one = one.tocsr()
    eye = sp.identity(m)
    adj = sp.kron(sp.kron(one, eye), eye) + sp.kron(sp.kron(eye, one), eye) + sp.kron(sp.kron(eye, eye), one)
    return (sp.diags(np.asarray(adj.sum(axis=1)).ravel() + 1.0) - adj).tocsr()


def test_ordering_is_a_permutation():
    a = _laplacian_3d(6)
    perm = nested_dissection(a)
    assert sorted(perm.tolist()) == list(range(a.shape[0]))


def test_solve_matches_matrix():
    a = _laplacian_3d(7)
    b = np.random.default_rng(0).normal(size=(a.shape[0], 3))
    x = SymmetricLU(a).solve(b)
    assert np.linalg.norm(a @ x - b) / np.linalg.norm(b) < SOLVE_TOL


def test_indefinite_system_with_pivoting():
    a = _laplacian_3d(5) - 2.5 * sp.identity(125)  # eigenvalues of both signs
    b = np.random.default_rng(1).normal(size=125)
    x = SymmetricLU(a, pivot_threshold=0.1).solve(b)
    assert np.linalg.norm(a @ x - b) / np.linalg.norm(b) < SOLVE_TOL


def test_nested_dissection_fills_less_than_natural_order():
    a = _laplacian_3d(10).tocsc()
    import scipy.sparse.linalg as spla

    natural = spla.splu(a, permc_spec="NATURAL", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
    assert SymmetricLU(a).nnz < natural.L.nnz + natural.U.nnz


def test_tiny_systems():
    for a in (sp.csr_matrix([[2.0]]), sp.diags([1.0, 3.0]).tocsr()):
        x = SymmetricLU(a).solve(np.ones(a.shape[0]))
        assert np.allclose(a @ x, 1.0)


def test_bad_pivot_threshold_names_the_value():
    with pytest.raises(ValueError, match="pivot_threshold = 2"):
        SymmetricLU(sp.identity(3), pivot_threshold=2.0)
