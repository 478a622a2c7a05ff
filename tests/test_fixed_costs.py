"""The cheaper set-up paths build exactly what the ones they replace built: edge matrices
written into a cached pattern instead of assembled from COO triplets, CHOLMOD's lower
triangle by a mask instead of sp.tril, and the mesh checks on the cached edge graph."""
import numpy as np
import pytest
import scipy.sparse as sp

from constrained_unwrap.solvers.errors import MeshError
from constrained_unwrap.solvers.lscm import conformal_energy_matrix
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import grid, real_mesh


def _coo_edge_matrix(geom, w):
    """The edge matrix as it was built before: COO triplets, summed by scipy, csc."""
    E, n = geom.edges, geom.n
    diag = np.bincount(E.ravel(), weights=np.repeat(w.real, 2), minlength=n)
    rows = np.concatenate([E[:, 0], E[:, 1], np.arange(n)])
    cols = np.concatenate([E[:, 1], E[:, 0], np.arange(n)])
    A = sp.csc_matrix((np.concatenate([-w, -np.conj(w), diag]), (rows, cols)), shape=(n, n))
    A.sort_indices()
    return A


def _same(A, B):
    """Identical storage: same format, pattern (sorted) and values, bit for bit."""
    return (A.format == B.format and A.shape == B.shape
            and np.array_equal(A.indptr, B.indptr) and np.array_equal(A.indices, B.indices)
            and np.array_equal(A.data, B.data))


@pytest.mark.parametrize("mesh", ["halftunnel.off", "lion.off", "grid"])
def test_edge_matrix_equals_the_coo_assembly(mesh):
    # the same 2E + n numbers land in the same places (no sums: every entry is written
    # once), so the matrices are identical, not merely close
    V, F = grid(3, 2) if mesh == "grid" else real_mesh(mesh)
    geom = MeshGeometry(V, F)
    rng = np.random.default_rng(1)
    m = len(geom.edges)
    for w in (rng.standard_normal(m), rng.standard_normal(m) + 1j * rng.standard_normal(m)):
        expected = _coo_edge_matrix(geom, w)
        assert _same(geom.edge_matrix(w), expected)
        csr = expected.tocsr()
        csr.sort_indices()
        assert _same(geom.edge_matrix(w, fmt="csr"), csr)
    assert _same(geom.laplacian, _coo_edge_matrix(geom, geom.cotangent_edge_weights()))
    H = conformal_energy_matrix(geom)
    assert H.format == "csr" and abs(H - H.conj().T).max() == 0.0      # Hermitian
    with pytest.raises(ValueError, match="fmt"):
        geom.edge_matrix(np.ones(m), fmt="coo")


def test_cholmod_lower_triangle_equals_tril():
    pytest.importorskip("cvxopt")
    from constrained_unwrap.solvers.linalg import _checked, _lower
    V, F = real_mesh("lion.off")
    geom = MeshGeometry(V, F)
    for A in (geom.laplacian, conformal_energy_matrix(geom)):
        A = _checked(A)
        L = sp.tril(A, format="csc")
        L.sort_indices()
        got = _lower(A)
        assert got.size == A.shape
        assert np.array_equal(np.asarray(got.V).ravel(), L.data)
        assert np.array_equal(np.asarray(got.I).ravel(), L.indices)
        assert np.array_equal(np.asarray(got.J).ravel(),
                              np.repeat(np.arange(A.shape[0]), np.diff(L.indptr)))


def test_checks_on_the_edge_graph_still_find_pieces_and_overflow():
    V, F = grid(3, 3)
    two = np.vstack([V, V + [5.0, 0, 0]]), np.vstack([F, F + len(V)])
    with pytest.raises(MeshError, match="not connected"):
        MeshGeometry(*two).check_disc_like()
    with pytest.raises(MeshError, match="too large for float64"):
        MeshGeometry(V * 1e160, F).check_disc_like()
    MeshGeometry(V * 1e75, F).check_disc_like()    # squared areas 1e300: still finite


def test_edge_matrices_do_not_share_their_index_arrays():
    V, F = grid(3, 3)
    geom = MeshGeometry(V, F)
    w = np.linspace(0.0, 1.0, len(geom.edges))     # one zero weight: an explicit zero
    A = geom.edge_matrix(w)
    A.eliminate_zeros()                            # rewrites A's indices in place
    assert _same(geom.edge_matrix(w), _coo_edge_matrix(geom, w))
