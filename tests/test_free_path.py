"""Free LSCM's own path builds what the generic one built: the pinned blocks cut from H's
csr arrays (`constrained.PinnedQuadratic`) against `ConstrainedQuadratic` without rows, the
hole-filled geometry with the real faces' arrays reused against a fresh `MeshGeometry`, the
symmetric edge graph against the upper triangle; the layouts are the same numbers."""
import numpy as np
import pytest

from constrained_unwrap.solvers import linalg, lscm as lscm_module
from constrained_unwrap.solvers.constrained import ConstrainedQuadratic, PinnedQuadratic
from constrained_unwrap.solvers.lscm import conformal_energy_matrix, lscm
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import grid, real_mesh

PER_FACE = ("edge_vectors", "face_normals_scaled", "double_areas", "areas",
            "squared_edge_lengths", "cotangents")


@pytest.mark.parametrize("mesh", ["halftunnel.off", "lion.off", "grid"])
def test_pinned_blocks_solve_as_the_constrained_quadratic(mesh):
    # the same entries of H_ff go to the same factorization (identical factors); H_fb zc
    # is summed per row in the same order, but numpy's complex products may round the
    # last bit differently from scipy's (measured: 2.8e-17 on the grid, 0 on the real
    # meshes with two pins), so the layouts agree to rounding, 1e-12 of their size
    V, F = grid(4, 3) if mesh == "grid" else real_mesh(mesh)
    geom = MeshGeometry(V, F).filled_geometry()
    rng = np.random.default_rng(3)
    b = np.array([0, geom.n // 2, geom.n - 1])
    zc = rng.standard_normal(3) + 1j * rng.standard_normal(3)
    r = rng.standard_normal(geom.n) + 1j * rng.standard_normal(geom.n)
    for H in (conformal_energy_matrix(geom), geom.laplacian.tocsr()):
        ref = ConstrainedQuadratic(H, b)
        got = PinnedQuadratic(H, b)
        assert np.array_equal(got.fi, ref.fi)
        assert abs(got.Hff - ref.Hff).max() == 0
        one = np.ones(len(ref.fi))
        assert np.array_equal(got.factor.solve(one), ref.factor.solve(one))
        for kwargs in ({"zc": zc}, {"r": r, "zc": zc}, {}):
            z0 = ref.unconstrained(**kwargs)
            assert np.abs(got.unconstrained(**kwargs) - z0).max() <= \
                1e-12 * max(np.abs(z0).max(), 1.0)
    with pytest.raises(ValueError, match="pinned twice"):
        PinnedQuadratic(conformal_energy_matrix(geom), [1, 1])


@pytest.mark.parametrize("mesh", ["halftunnel.off", "lion.off"])
def test_filled_geometry_reuses_the_real_faces_arrays(mesh):
    V, F = real_mesh(mesh)
    geom = MeshGeometry(V, F)
    geom.check_disc_like()
    geom.areas
    filled = geom.filled_geometry()
    fresh = MeshGeometry(*geom.filled_holes())
    if len(geom.boundary_loops) == 1:
        assert filled is geom              # nothing to fill
        return
    assert np.array_equal(filled.V, fresh.V) and np.array_equal(filled.F, fresh.F)
    for name in PER_FACE + ("boundary_vertices",):
        assert np.array_equal(getattr(filled, name), getattr(fresh, name)), name
    assert filled.areas.shape == (fresh.m,)


@pytest.mark.parametrize("mesh", ["halftunnel.off", "camelhead.off"])
def test_symmetric_edge_graph_gives_the_same_shortest_paths(mesh):
    from scipy.sparse.csgraph import dijkstra
    from constrained_unwrap.solvers.geodesic import edge_path_distance
    V, F = real_mesh(mesh)
    for first in ("upper", "symmetric"):          # lengths taken over or computed
        geom = MeshGeometry(V, F)
        if first == "upper":
            geom.edge_graph
        G, U = geom.edge_graph_symmetric, geom.edge_graph
        assert (G != (U + U.T)).nnz == 0 and G.diagonal().max() == 0
        assert G.nnz == 2 * len(geom.edges)
        sources = [0, geom.n // 3]
        expected = dijkstra(U, directed=False, indices=sources, min_only=True)
        # the same lengths summed along the same shortest paths: bit for bit
        assert np.array_equal(edge_path_distance(geom, sources), expected)


@pytest.mark.parametrize("mesh", ["halftunnel.off", "lion.off"])
def test_free_lscm_layout_is_the_generic_paths(mesh, monkeypatch):
    V, F = real_mesh(mesh)
    UV, info = lscm(V, F)
    # the generic path as before: a fresh MeshGeometry of the filled mesh and the
    # constrained set-up without rows
    monkeypatch.setattr(lscm_module, "PinnedQuadratic", ConstrainedQuadratic)
    monkeypatch.setattr(MeshGeometry, "filled_geometry",
                        lambda self: MeshGeometry(*self.filled_holes()))
    UV0, info0 = lscm(V, F)
    assert np.array_equal(info.pins, info0.pins)
    extent = np.ptp(UV0, axis=0).max()
    assert np.abs(UV - UV0).max() <= 1e-12 * extent     # measured: 0 (identical)
    assert info.flipped == info0.flipped and info.backend == info0.backend


def test_small_factors_skip_the_memory_read(monkeypatch):
    pytest.importorskip("cvxopt")
    V, F = grid(4, 4)
    A = MeshGeometry(V, F).laplacian[1:, 1:]
    calls = []
    monkeypatch.setattr(linalg, "available_memory", lambda: calls.append(1) or 1)
    with linalg.use_backend("cholmod"):
        x = linalg.factor_positive_definite(A).solve(np.ones(A.shape[0]))
    assert calls == [] and np.allclose(A @ x, 1.0, atol=1e-10)


@pytest.mark.parametrize("mesh", ["halftunnel.off", "camelhead.off", "grid"])
def test_undirected_edges_as_np_unique(mesh):
    V, F = grid(3, 2) if mesh == "grid" else real_mesh(mesh)
    geom = MeshGeometry(V, F)
    H = geom.halfedges
    key = np.minimum(H[:, 0], H[:, 1]) * geom.n + np.maximum(H[:, 0], H[:, 1])
    ukey, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    uniq, inv, cnt = geom._undirected
    assert np.array_equal(uniq, np.column_stack([ukey // geom.n, ukey % geom.n]))
    assert np.array_equal(inv, inverse.ravel()) and inv.dtype == np.intp
    assert np.array_equal(cnt, counts)


def test_row_norms_are_numpys():
    from constrained_unwrap.solvers.mesh import row_norms
    rng = np.random.default_rng(5)
    X = rng.standard_normal((1000, 3)) * 10.0 ** rng.integers(-150, 150, (1000, 1))
    assert np.array_equal(row_norms(X), np.linalg.norm(X, axis=1))
    V, F = real_mesh("lion.off")
    geom = MeshGeometry(V, F)
    assert np.array_equal(geom.double_areas, np.linalg.norm(geom.face_normals_scaled, axis=1))
    E = geom.edges
    assert np.array_equal(geom.edge_graph.data, np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1))
