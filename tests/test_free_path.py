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


def _grid_with_holes():
    """A 10 x 10 grid with the faces around three interior vertices removed: three holes
    whose loop vertices interleave with the others in index order."""
    V, F = grid(9, 9, jitter=0.2)
    keep = ~np.isin(F, [23, 56, 62]).any(axis=1)
    used = np.unique(F[keep])
    new = np.full(len(V), -1)
    new[used] = np.arange(len(used))
    return V[used], new[F[keep]]


@pytest.mark.parametrize("mesh", ["halftunnel.off", "lion.off", "grid-holes"])
def test_filled_geometry_reuses_the_real_faces_arrays(mesh):
    V, F = _grid_with_holes() if mesh == "grid-holes" else real_mesh(mesh)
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
    # the edges merged with the spokes (no sort) are np.unique's of the filled mesh
    assert "_undirected" in filled.__dict__
    for got, want in zip(filled._undirected, fresh._undirected):
        assert got.dtype == want.dtype and np.array_equal(got, want)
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


# ------------------------------------------------------------------ small islands

def _small_patch():
    """A disc-like 86-vertex patch of lion.off: below linalg.DENSE_BELOW free vertices."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from meshes import patch
    return patch(*real_mesh("lion.off"), 50)


def test_compressed_matrix_is_scipys():
    import scipy.sparse as sp
    from constrained_unwrap.solvers.mesh import compressed_matrix
    rng = np.random.default_rng(2)
    indptr = np.array([0, 2, 2, 5], dtype=np.int64)
    indices = np.array([0, 3, 1, 2, 3], dtype=np.int64)
    for fmt, cls, shape in (("csr", sp.csr_matrix, (3, 4)), ("csc", sp.csc_matrix, (4, 3))):
        for data in (rng.standard_normal(5), rng.standard_normal(5) + 1j):
            A = compressed_matrix(fmt, data, indices, indptr, shape)
            B = cls((data, indices, indptr), shape=shape)
            assert type(A) is cls and A.shape == B.shape and A.format == fmt
            for name in ("data", "indices", "indptr"):
                a, b = getattr(A, name), getattr(B, name)
                assert a.dtype == b.dtype and np.array_equal(a, b), name
            assert A.has_sorted_indices and (A != B).nnz == 0
            assert np.array_equal((A @ np.ones(shape[1])), B @ np.ones(shape[1]))


def test_small_edge_lists_transpose_as_scipy(monkeypatch):
    from constrained_unwrap.solvers import mesh as mesh_module
    V, F = real_mesh("halftunnel.off")
    by_sort = MeshGeometry(V, F)._edge_pattern
    monkeypatch.setattr(mesh_module, "TRANSPOSE_SORT_BELOW", 0)
    by_scipy = MeshGeometry(V, F)._edge_pattern
    for a, b in zip(by_sort, by_scipy):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def test_one_loop_islands_count_pieces_on_the_symmetric_graph():
    from constrained_unwrap.solvers.errors import MeshError
    V, F = grid(3, 3)
    geom = MeshGeometry(V, F)
    geom.check_disc_like()
    assert geom._component_graph()[1:] == (True, "strong")
    # a disc and a closed tetrahedron: one boundary loop, two pieces
    T = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [0, 0, 2]], dtype=float)
    TF = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]) + len(V)
    both = MeshGeometry(np.vstack([V, T]), np.vstack([F, TF]))
    assert both._component_graph()[1:] == (True, "strong")
    with pytest.raises(MeshError, match=r"not connected \(2 pieces\)"):
        both.check_disc_like()
    # two discs: two loops, the upper triangle undirected
    two = MeshGeometry(np.vstack([V, V + 5]), np.vstack([F, F + len(V)]))
    assert two._component_graph()[1:] == (False, "weak")
    with pytest.raises(MeshError, match=r"not connected \(2 pieces\)"):
        two.check_disc_like()


@pytest.mark.parametrize("complex_", [False, True])
def test_dense_factor_solves_as_cholmod(complex_):
    # LAPACK's dense Cholesky against CHOLMOD's sparse one of the same small matrix: other
    # operation orders, so equal to rounding (measured: 5e-14 to 4e-13 relative at
    # 84-306 unknowns; a Cholesky's backward error is a few eps times the condition number)
    pytest.importorskip("cvxopt")
    V, F = _small_patch()
    geom = MeshGeometry(V, F)
    H = conformal_energy_matrix(geom) if complex_ else geom.laplacian.tocsr()
    A = PinnedQuadratic(H, [0, geom.n // 2]).Hff
    assert A.shape[0] < linalg.DENSE_BELOW
    rng = np.random.default_rng(4)
    b = rng.standard_normal(A.shape[0]) + (1j * rng.standard_normal(A.shape[0]) if complex_
                                           else 0)
    dense = linalg.factor_positive_definite(A)
    with linalg.use_backend("cholmod"):
        sparse = linalg.factor_positive_definite(A)
    assert dense.backend == "dense" and sparse.backend == "cholmod"
    x, x0 = dense.solve(b), sparse.solve(b)
    assert np.abs(x - x0).max() <= 1e-12 * np.abs(x0).max()
    assert np.abs(A @ x - b).max() <= 1e-10 * np.abs(b).max()
    assert np.abs(dense.refactor(A).solve(b) - x).max() == 0


def test_dense_factor_only_small_automatic_and_definite(monkeypatch):
    import scipy.sparse as sp
    A = sp.csc_matrix(np.array([[2.0, 1.0], [1.0, 2.0]]))
    assert linalg.factor_positive_definite(A).backend == "dense"
    assert linalg.factor_positive_definite(A, ordering=[1, 0]).backend != "dense"
    with linalg.use_backend("superlu"):
        assert linalg.factor_positive_definite(A).backend == "superlu"
    monkeypatch.setenv(linalg.ENVIRONMENT_VARIABLE, "superlu")
    assert linalg.factor_positive_definite(A).backend == "superlu"
    monkeypatch.delenv(linalg.ENVIRONMENT_VARIABLE)
    # indefinite: LAPACK stops, the sparse path factors it as before (SuperLU, with a note
    # when CHOLMOD refused it)
    B = sp.csc_matrix(np.array([[1.0, 2.0], [2.0, 1.0]]))
    f = linalg.factor_positive_definite(B)
    assert f.backend == "superlu" and np.allclose(B @ f.solve(np.ones(2)), 1.0)
    monkeypatch.setattr(linalg, "DENSE_BELOW", 2)
    assert linalg.factor_positive_definite(A).backend != "dense"


def test_small_island_layout_dense_as_cholmod():
    pytest.importorskip("cvxopt")
    V, F = _small_patch()
    UV, info = lscm(V, F)
    with linalg.use_backend("cholmod"):
        UV0, info0 = lscm(V, F)
    assert info.backend == "dense" and info0.backend == "cholmod"
    assert np.array_equal(info.pins, info0.pins) and info.flipped == info0.flipped
    # the pins are exact in both; the free vertices agree to the factors' rounding
    assert np.abs(UV - UV0).max() <= 1e-12 * np.ptp(UV0, axis=0).max()
    V, F = real_mesh("halftunnel.off")          # 831 vertices: the sparse path
    assert lscm(V, F)[1].backend == linalg.backend()


def test_filled_holes_and_outer_loop_as_rolled():
    V, F = real_mesh("halftunnel.off")
    geom = MeshGeometry(V, F)
    loops = geom.boundary_loops
    assert len(loops) == 3
    lengths = [np.linalg.norm(V[l] - V[np.roll(l, -1)], axis=1).sum() for l in loops]
    assert geom.outer_loop == int(np.argmax(lengths))
    Vf, Ff = geom.filled_holes()
    fans = [np.column_stack([np.roll(l, -1), l, np.full(len(l), geom.n + k)])
            for k, l in enumerate(l for i, l in enumerate(loops) if i != geom.outer_loop)]
    assert np.array_equal(Ff, np.vstack([F] + fans)) and Ff.dtype == np.int64


def test_small_island_free_lscm_agrees_across_factor_paths(monkeypatch):
    # a grid patch (dense) and halftunnel (sparse) against CHOLMOD alone
    pytest.importorskip("cvxopt")
    for V, F in (real_mesh("halftunnel.off"), grid(8, 8, jitter=0.3)):
        UV, info = lscm(V, F)
        with monkeypatch.context() as m:
            m.setattr(linalg, "DENSE_BELOW", 0)
            UV0, info0 = lscm(V, F)
        assert info0.backend == "cholmod"
        assert np.array_equal(info.pins, info0.pins) and info.flipped == info0.flipped
        assert np.abs(UV - UV0).max() <= 1e-12 * np.ptp(UV0, axis=0).max()


# ------------------------------------------------------------------ one-loop islands

def _patch(mesh, size):
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from meshes import patch
    return patch(*real_mesh(mesh), size)


def _general(monkeypatch, V, F, **kwargs):
    """lscm on the general path (MeshGeometry, two_pins, PinnedQuadratic)."""
    with monkeypatch.context() as m:
        m.setattr(lscm_module, "free_one_loop_lscm", lambda *a: None)
        return lscm(V, F, **kwargs)


ONE_LOOP_CASES = [("grid", None), ("lion.off", 50), ("lion.off", 150),
                  ("camelhead.off", 300), ("lion.off", 500), ("lion.off", 1000)]


def _case(mesh, size):
    """(V, F) of one ONE_LOOP_CASES entry: the jittered 6x6 grid or a patch of a real mesh."""
    return grid(6, 6, jitter=0.3) if mesh == "grid" else _patch(mesh, size)


def _case_disc(mesh, size):
    """(MeshGeometry, mesh.OneLoopDisc) of one ONE_LOOP_CASES entry."""
    from constrained_unwrap.solvers.mesh import one_loop_disc
    geom = MeshGeometry(*_case(mesh, size))
    return geom, one_loop_disc(geom.V, geom.F)


def _lean_and_general(monkeypatch, V, F, **kwargs):
    """((UV, info) of lscm, (UV, info) of the general path, whether the lean path gave
    lscm's result) for the same island."""
    calls = []
    lean = lscm_module.free_one_loop_lscm
    with monkeypatch.context() as m:
        m.setattr(lscm_module, "free_one_loop_lscm",
                  lambda *a: calls.append(a) or lean(*a))
        out = lscm(V, F, **kwargs)
    taken = bool(calls) and lean(*calls[0][:1], 0.0, *calls[0][2:]) is not None
    return out, _general(monkeypatch, V, F, **kwargs), taken


@pytest.mark.parametrize("mesh,size", ONE_LOOP_CASES)
def test_one_loop_layout_is_the_general_paths_bit_for_bit(mesh, size, monkeypatch):
    # the same operations on the same operands: identical layouts on the dense path
    # (49, 86 vertices) and on CHOLMOD's (185-528)
    V, F = _case(mesh, size)
    (UV, info), (UV0, info0), taken = _lean_and_general(monkeypatch, V, F)
    assert taken and len(V) < lscm_module.ONE_LOOP_BELOW
    assert np.array_equal(UV, UV0)
    assert np.array_equal(info.pins, info0.pins) and info.pins.dtype == info0.pins.dtype
    assert (info.flipped, info.backend, info.warnings) == \
        (info0.flipped, info0.backend, info0.warnings)
    assert set(info.timings) == set(info0.timings)
    expected = "dense" if len(V) - 2 < linalg.DENSE_BELOW else linalg.backend()
    assert info.backend == expected


@pytest.mark.parametrize("mesh,size", ONE_LOOP_CASES)
def test_one_loop_arrays_are_mesh_geometrys(mesh, size):
    geom, d = _case_disc(mesh, size)
    m = geom.m
    assert np.array_equal(d.vectors.reshape(3, m, 3).transpose(1, 0, 2), geom.edge_vectors)
    assert np.array_equal(d.double_areas, geom.double_areas)
    assert np.array_equal(d.cotangents, geom.cotangents.T.ravel())
    assert np.array_equal(d.boundary, geom.boundary_vertices)
    G = geom.edge_graph_symmetric
    assert np.array_equal(d.indptr, G.indptr) and np.array_equal(d.keys % geom.n, G.indices)
    assert np.array_equal(d.graph_lengths, G.data)
    # H's csr as the edge matrix writes it; the dense block is its transpose
    H = conformal_energy_matrix(geom)
    Hd = lscm_module._one_loop_energy(d)
    for name in ("indptr", "indices", "data"):
        a, b = getattr(Hd, name), getattr(H, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert np.array_equal(lscm_module._one_loop_energy_dense(d), H.toarray().T)


def _torus_with_a_hole(k=6):
    """A k x k torus with one triangle removed: one boundary loop and a handle."""
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    u, v = 2 * np.pi * i.ravel() / k, 2 * np.pi * j.ravel() / k
    V = np.column_stack([(2 + np.cos(v)) * np.cos(u), (2 + np.cos(v)) * np.sin(u), np.sin(v)])
    idx = lambda a, b: (a % k) * k + b % k          # noqa: E731
    F = []
    for a in range(k):
        for b in range(k):
            F += [[idx(a, b), idx(a + 1, b), idx(a + 1, b + 1)],
                  [idx(a, b), idx(a + 1, b + 1), idx(a, b + 1)]]
    return V, np.array(F[1:])


def _faulty(kind):
    V, F = grid(3, 3, jitter=0.2)
    if kind == "non-manifold edge":           # a third face on the interior edge 0-5
        return np.vstack([V, [0.3, 0.3, 1.0]]), np.vstack([F, [0, 5, 16]])
    if kind == "orientation":
        F = F.copy()
        F[4] = F[4, ::-1]
        return V, F
    if kind == "loose vertex":
        return np.vstack([V, [5.0, 5.0, 0.0]]), F
    if kind == "zero-area face":
        V = V.copy()
        V[5] = V[0]
        return V, F
    if kind == "two pieces":                  # a disc and a closed tetrahedron: one loop
        T = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [0, 0, 2]], dtype=float)
        TF = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]) + len(V)
        return np.vstack([V, T]), np.vstack([F, TF])
    if kind == "closed":
        T = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [0, 0, 2]], dtype=float)
        return T, np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    if kind == "bow-tie":
        B = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0]], dtype=float)
        return B, np.array([[0, 1, 2], [0, 3, 4]])
    if kind == "handle":
        return _torus_with_a_hole()
    if kind == "overflow":
        return V * 1e160, F
    if kind == "underflow":
        return V * 1e-170, F
    raise ValueError(kind)


def _assert_general_error(monkeypatch, V, F):
    """lscm raises the general path's MeshError, message for message, and the lean path
    steps aside (None)."""
    from constrained_unwrap.solvers.errors import MeshError
    with pytest.raises(MeshError) as general:
        _general(monkeypatch, V, F)
    with pytest.raises(MeshError) as lean:
        lscm(V, F)
    assert str(lean.value) == str(general.value)
    assert lscm_module.free_one_loop_lscm(MeshGeometry(V, F), 0.0) is None


FAULTS = ["non-manifold edge", "orientation", "loose vertex", "zero-area face", "two pieces",
          "closed", "bow-tie", "handle", "overflow", "underflow"]


@pytest.mark.parametrize("kind", FAULTS)
def test_one_loop_path_leaves_faults_to_the_general_checks(kind, monkeypatch):
    # every fault the general checks name makes the lean path step aside (the disc check
    # or, for a second piece, the pins' sweep), so lscm raises the general path's error
    _assert_general_error(monkeypatch, *_faulty(kind))


def test_one_loop_path_only_for_free_unit_weight_islands(monkeypatch):
    # pins, area weights, holes and large islands take the general path
    V, F = grid(5, 5, jitter=0.2)
    calls = []
    lean = lscm_module.free_one_loop_lscm
    monkeypatch.setattr(lscm_module, "free_one_loop_lscm",
                        lambda *a: calls.append(1) or lean(*a))
    lscm(V, F, b=[0, 7], bc=[[0, 0], [1, 0]])
    lscm(V, F, area_weighted=True)
    assert calls == []
    Vh, Fh = _grid_with_holes()
    UV, info = lscm(Vh, Fh)
    assert calls == [1]                        # tried, stepped aside: four loops
    assert np.array_equal(UV, _general(monkeypatch, Vh, Fh)[0])
    # its edges are left for the general path, as MeshGeometry makes them
    from constrained_unwrap.solvers.mesh import one_loop_disc
    geom, fresh = MeshGeometry(Vh, Fh), MeshGeometry(Vh, Fh)
    assert one_loop_disc(geom.V, geom.F, geom) is None
    for got, want in zip(geom.__dict__["_undirected"], fresh._undirected):
        assert got.dtype == want.dtype and np.array_equal(got, want)
    monkeypatch.setattr(lscm_module, "ONE_LOOP_BELOW", len(V))
    lscm(V, F)
    assert calls == [1]


def test_one_loop_path_through_solve_island(monkeypatch):
    from constrained_unwrap.solve import solve_island
    V, F = _small_patch()
    UV, info = solve_island("LSCM", V, F)
    UV0, info0 = _general(monkeypatch, V, F)
    assert np.array_equal(UV, UV0) and info.backend == info0.backend == "dense"


@pytest.mark.parametrize("mesh,size", ONE_LOOP_CASES)
def test_small_sweep_is_scipys_dijkstra(mesh, size):
    # the heapq sweep of the smallest islands gives scipy's distances bit for bit, from
    # any source (ties broken otherwise change no value), and inf where a piece is apart
    from scipy.sparse.csgraph import dijkstra
    from constrained_unwrap.solvers.mesh import compressed_matrix
    geom, d = _case_disc(mesh, size)
    n = d.n
    G = compressed_matrix("csr", d.graph_lengths, d.keys % n, d.indptr, (n, n))
    for a in (0, int(d.boundary[-1]), n // 2):
        expected = dijkstra(G, directed=True, indices=np.array([a]), min_only=True)
        assert np.array_equal(lscm_module._small_sweep(d, a), expected)
    # two copies of the graph side by side: the second is out of reach
    from types import SimpleNamespace
    rows, cols = d.keys // n, d.keys % n
    two = SimpleNamespace(n=2 * n, keys=np.concatenate([rows * 2 * n + cols,
                                                        (rows + n) * 2 * n + cols + n]),
                          graph_lengths=np.tile(d.graph_lengths, 2),
                          indptr=np.concatenate([d.indptr, d.indptr[1:] + d.indptr[-1]]))
    got = lscm_module._small_sweep(two, 0)
    assert np.array_equal(got[:n], lscm_module._small_sweep(d, 0)) and np.isinf(got[n:]).all()


@pytest.mark.parametrize("size", [150, 300])
def test_cholmod_pinned_solve_is_pinned_quadratics(size):
    # CHOLMOD called on the lower triangle cut from the halfedge arrays: the numbers of
    # PinnedQuadratic's factor and solve, bit for bit, for any two pins
    pytest.importorskip("cvxopt")
    from constrained_unwrap.solvers.mesh import one_loop_disc
    V, F = _patch("lion.off", size)
    geom = MeshGeometry(V, F)
    d = one_loop_disc(geom.V, geom.F)
    arrays = lscm_module._one_loop_energy_arrays(d)
    H = lscm_module._one_loop_energy(d)
    for p, q in ((0, d.n - 1), (d.n // 2, 3), (int(d.boundary[0]), int(d.boundary[-1]))):
        z = lscm_module._cholmod_pinned_solve(arrays, d.n, p, q, 1.7, {})
        z0 = PinnedQuadratic(H, [p, q]).unconstrained(zc=np.array([0.0, 1.7 + 0j]))
        assert np.array_equal(z, z0)
    # an indefinite or non-finite H steps aside (the general path reports it)
    data, indices, indptr, rows = arrays
    assert lscm_module._cholmod_pinned_solve((-data, indices, indptr, rows), d.n, 0, 1,
                                             1.0, {}) is None
    bad = data.copy()
    bad[0] = np.nan
    assert lscm_module._cholmod_pinned_solve((bad, indices, indptr, rows), d.n, 3, 1,
                                             1.0, {}) is None


def test_flip_count_is_flipped_triangles():
    # the lean path's count of flipped and zero-area triangles: metrics' on any layout,
    # mirrored or not
    from constrained_unwrap.solvers.metrics import flipped_triangles
    V, F = grid(6, 6, jitter=0.3)
    rng = np.random.default_rng(5)
    z0 = V[:, 0] + 1j * V[:, 1]
    for z in (z0, np.conj(z0), z0 + 0.08 * (rng.standard_normal(len(z0))
                                            + 1j * rng.standard_normal(len(z0))),
              np.where(np.arange(len(z0)) % 7 == 0, 0.5 + 0.5j, z0)):
        UV = np.column_stack([z.real, z.imag])
        expected = int(np.count_nonzero(flipped_triangles(F, UV)))
        assert lscm_module._flip_count(z, F) == expected
    assert expected > 0


def test_key_order_sorts_vertex_pair_keys():
    # both ways (quicksort below RADIX_SORT_ABOVE keys, two radix passes above) sort
    from constrained_unwrap.solvers import mesh
    rng = np.random.default_rng(2)
    for count in (50, mesh.RADIX_SORT_ABOVE + 1, 3 * mesh.RADIX_SORT_ABOVE):
        n = 1500
        keys = rng.integers(0, n, count) * n + rng.integers(0, n, count)
        keys[::3] = keys[1::3][:len(keys[::3])]            # pairs of equal keys
        order = mesh._key_order(keys, n)
        assert np.array_equal(np.sort(order), np.arange(count))
        assert np.array_equal(keys[order], np.sort(keys))


@pytest.mark.parametrize("mesh", ["lion.off", "camelhead.off"])
def test_one_loop_path_on_whole_meshes_is_the_general_paths(mesh, monkeypatch):
    # the lean path below ONE_LOOP_BELOW vertices: 8k-11k vertices, radix-sorted keys,
    # CHOLMOD's factor of the same H_ff; the same layout, pins and flips bit for bit
    V, F = real_mesh(mesh)
    (UV, info), (UV0, info0), taken = _lean_and_general(monkeypatch, V, F)
    assert taken and len(V) < lscm_module.ONE_LOOP_BELOW
    assert np.array_equal(UV, UV0) and np.array_equal(info.pins, info0.pins)
    assert (info.flipped, info.backend, info.warnings) == \
        (info0.flipped, info0.backend, info0.warnings)


@pytest.mark.parametrize("mesh", ["halftunnel.off", "grid-holes"])
def test_islands_with_holes_take_the_lean_path_bit_for_bit(mesh, monkeypatch):
    # the holes filled by the same fans (MeshGeometry.filled_holes), the fans weighted as the
    # general path weights them: the same layout, pins, flips and backend, on CHOLMOD's
    # path (halftunnel, 831 vertices), the dense one (the grid, 100) and, forced, the
    # other backends
    V, F = _grid_with_holes() if mesh == "grid-holes" else real_mesh(mesh)
    cases = [None] if mesh == "halftunnel.off" else [None, "sparse", "superlu"]
    for case in cases:
        with monkeypatch.context() as m:
            if case == "sparse":
                m.setattr(linalg, "DENSE_BELOW", 0)
            if case == "superlu":
                m.setenv(linalg.ENVIRONMENT_VARIABLE, "superlu")
            (UV, info), (UV0, info0), taken = _lean_and_general(monkeypatch, V, F)
        assert taken
        assert np.array_equal(UV, UV0) and UV.shape == (len(V), 2)
        assert np.array_equal(info.pins, info0.pins)
        assert (info.flipped, info.backend, info.warnings) == \
            (info0.flipped, info0.backend, info0.warnings)
        assert set(info.timings) == set(info0.timings)
        expected = {"sparse": "cholmod", "superlu": "superlu"}.get(case)
        assert expected is None or info.backend == expected
    # unfilled holes: the general path alone
    (UV, _), (UV0, _), taken = _lean_and_general(monkeypatch, V, F, fill_holes=False)
    assert not taken and np.array_equal(UV, UV0)


def _holes_faulty(kind):
    V, F = _grid_with_holes()
    if kind == "zero-area face":
        V = V.copy()
        V[F[0, 1]] = V[F[0, 0]]
        return V, F
    if kind == "handle":                       # the torus with a second hole
        V, F = _torus_with_a_hole()
        return V, F[1:]
    if kind == "bow-tie":                      # a second grid touching at one corner
        W = V + (V[0] - V[-1])
        keep = np.arange(len(W)) != len(W) - 1
        new = np.cumsum(keep) - 1 + len(V)
        new[-1] = 0
        return np.vstack([V, W[keep]]), np.vstack([F, new[F]])
    raise ValueError(kind)


@pytest.mark.parametrize("kind", ["zero-area face", "handle", "bow-tie"])
def test_holes_path_leaves_faults_to_the_general_checks(kind, monkeypatch):
    _assert_general_error(monkeypatch, *_holes_faulty(kind))
