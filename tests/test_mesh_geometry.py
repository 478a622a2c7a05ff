"""MeshGeometry: hand-checkable operators and the up-front checks with their messages."""
import numpy as np
import pytest

from constrained_unwrap.solvers.errors import MeshError
from constrained_unwrap.solvers.lscm import conformal_energy_matrix
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import cylinder_patch, disc, grid


def test_right_triangle_by_hand():
    # Right isosceles triangle: angles 90, 45, 45 -> cotangents 0, 1, 1.
    g = MeshGeometry([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    np.testing.assert_allclose(g.cotangents, [[0, 1, 1]], atol=1e-15)
    np.testing.assert_allclose(g.areas, [0.5])
    # L_ij = -(cot of the opposite angle)/2: edge (1,2) is opposite the right angle.
    expect = np.array([[1, -0.5, -0.5], [-0.5, 0.5, 0], [-0.5, 0, 0.5]])
    np.testing.assert_allclose(g.laplacian.toarray(), expect, atol=1e-15)


def test_laplacian_is_gradient_gram_matrix():
    V, F, _ = cylinder_patch()
    g = MeshGeometry(V, F)
    import scipy.sparse as sp
    GtAG = g.gradient.T @ sp.diags(np.repeat(g.areas, 3)) @ g.gradient
    assert abs(GtAG - g.laplacian).max() < 1e-12 * abs(g.laplacian).max()



@pytest.mark.parametrize("mesh", ["jittered grid", "camelhead"])
def test_gradient_built_as_csr_equals_the_coo_build(mesh):
    """The gradient is assembled as CSR directly (row pointer 0, 3, 6, ...); the COO build
    it replaced (summing no duplicates: each row holds one face's three corners) gives
    the same matrix bit for bit: same row pointer, column indices and values."""
    import scipy.sparse as sp
    from meshgen import real_mesh
    V, F = grid(30, 20, jitter=0.3) if mesh == "jittered grid" else real_mesh("camelhead.off")
    g = MeshGeometry(V, F)
    N = g.face_normals_scaled / g.double_areas[:, None]
    gr = np.cross(N[:, None, :], g.edge_vectors) / g.double_areas[:, None, None]
    rows = np.broadcast_to(3 * np.arange(g.m)[:, None, None] + np.arange(3)[None, None, :],
                           (g.m, 3, 3))
    cols = np.broadcast_to(g.F[:, :, None], (g.m, 3, 3))
    old = sp.csr_matrix((gr.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * g.m, g.n))
    new = g.gradient
    assert new.has_canonical_format and old.has_canonical_format
    np.testing.assert_array_equal(new.indptr, old.indptr)
    np.testing.assert_array_equal(new.indices, old.indices)
    np.testing.assert_array_equal(new.data, old.data)

def per_face_energy_matrix(g, weight):
    """Reference assembly: H = sum_T w_T/(8 A_T) conj(e) e^T face by face, from
    dz/dw_bar = (i/4A) sum_k z_k e_k (e_k the flat edge opposite corner k)."""
    import scipy.sparse as sp
    W = g.local_coordinates
    E = np.stack([W[:, 2] - W[:, 1], W[:, 0] - W[:, 2], W[:, 1] - W[:, 0]], axis=1)
    w = weight / (4.0 * g.double_areas)
    block = np.conj(E)[:, :, None] * E[:, None, :] * w[:, None, None]
    rows = np.broadcast_to(g.F[:, :, None], block.shape)
    cols = np.broadcast_to(g.F[:, None, :], block.shape)
    return sp.csr_matrix((block.ravel(), (rows.ravel(), cols.ravel())), shape=(g.n, g.n))


def test_conformal_matrix_real_part_is_half_laplacian_and_energy_is_ED_minus_A():
    V, F, _ = cylinder_patch(jitter=0.3)
    g = MeshGeometry(V, F)
    H = conformal_energy_matrix(g)
    assert abs(H.real - 0.5 * g.laplacian).max() < 1e-12
    assert abs(H - H.conj().T).max() < 1e-14          # Hermitian
    rng = np.random.default_rng(1)
    UV = rng.standard_normal((g.n, 2))
    z = UV[:, 0] + 1j * UV[:, 1]
    E_C = np.vdot(z, H @ z).real
    E_D = 0.5 * (UV[:, 0] @ (g.laplacian @ UV[:, 0]) + UV[:, 1] @ (g.laplacian @ UV[:, 1]))
    T = UV[g.F]
    d1, d2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    area = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum()
    assert E_C == pytest.approx(E_D - area, rel=1e-12)
    # The area term lives on the boundary only: interior rows of Im(H) vanish.
    interior = np.setdiff1d(np.arange(g.n), g.boundary_vertices)
    assert abs(H.imag[interior][:, interior]).max() < 1e-12
    # The boundary-term assembly equals the face-by-face sum of |dz/dw_bar|^2 terms.
    assert abs(H - per_face_energy_matrix(g, np.ones(g.m))).max() < 1e-12
    Hw = conformal_energy_matrix(g, g.areas.mean() / g.areas)
    assert abs(Hw - per_face_energy_matrix(g, g.areas.mean() / g.areas)).max() < 1e-12


def test_area_weighted_energy_vanishes_on_similarities_only():
    V, F, P = cylinder_patch(jitter=0.3)
    g = MeshGeometry(V, F)
    Hw = conformal_energy_matrix(g, g.areas.mean() / g.areas)
    z = (P[:, 0] + 1j * P[:, 1]) * (0.3 - 2j) + 5
    dirichlet = np.vdot(z, g.laplacian @ z).real    # same scale, zero only for constants
    assert abs(np.vdot(z, Hw @ z)) < 1e-12 * dirichlet
    z2 = P[:, 0] * 2 + 1j * P[:, 1]   # anisotropic stretch: not conformal
    assert np.vdot(z2, Hw @ z2).real > 1e-2 * np.vdot(z2, g.laplacian @ z2).real


def test_boundary_loops_of_annulus_follow_orientation():
    V, F = grid(6, 6)
    keep = ~np.isin(F, [24]).any(axis=1)   # remove the fan around the centre vertex -> hole
    g = MeshGeometry(V, F[keep])
    loops = g.boundary_loops
    assert [len(l) for l in loops] == [24, 6]
    # outer loop counter-clockwise (surface to its left), hole clockwise
    for loop, sign in zip(loops, [1, -1]):
        P = V[loop, :2]
        area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
        assert np.sign(area) == sign


@pytest.mark.parametrize("case, message", [
    ("closed", "closed (0 boundary loops): mark seams"),
    ("nonmanifold", "non-manifold edges"),
    ("zero_area", "zero-area faces"),
    ("disconnected", "not connected (2 pieces)"),
    ("flipped", "opposite orientation across the edge between vertices"),
    ("loose", "vertices not used by any face"),
    ("handle", "1 handle(s) (genus 1)"),
])
def test_checks_name_the_problem(case, message):
    V, F = disc(4)
    if case == "closed":
        V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
        F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    elif case == "nonmanifold":
        V = np.vstack([V, [[0, 0, 1.0]]])
        i, j = F[0, 0], F[0, 1]
        F = np.vstack([F, [[i, j, len(V) - 1]]])
    elif case == "zero_area":
        # triangle (0,2,1) has collinear corners; the strip is otherwise a valid disc
        V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0.0]])
        F = np.array([[0, 1, 3], [1, 2, 3], [0, 2, 1]])
    elif case == "disconnected":
        F = np.vstack([F, F + len(V)])
        V = np.vstack([V, V + [5, 0, 0]])
    elif case == "flipped":
        F = F.copy()
        F[3] = F[3, [0, 2, 1]]
    elif case == "loose":
        V = np.vstack([V, [[9, 9, 9]]])
    elif case == "handle":
        # torus from a periodic 8x6 grid, one quad removed so it has a boundary
        nu, nv = 8, 6
        i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
        a, b = 2 * np.pi * i.ravel() / nu, 2 * np.pi * j.ravel() / nv
        V = np.column_stack([(2 + np.cos(b)) * np.cos(a), (2 + np.cos(b)) * np.sin(a), np.sin(b)])
        idx = lambda i, j: (i % nu) * nv + (j % nv)
        quads = [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1))
                 for i in range(nu) for j in range(nv)][1:]
        F = np.array([t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])
    with pytest.raises(MeshError, match=message.replace("(", r"\(").replace(")", r"\)")):
        MeshGeometry(V, F).check_disc_like()


def test_orientation_error_names_two_faces_and_their_edge():
    """One face of a disc turned over: the message names it, a neighbour across an edge
    both run the same way, and that edge's vertices."""
    import re
    V, F = disc(4)
    F = F.copy()
    F[3] = F[3, [0, 2, 1]]
    with pytest.raises(MeshError) as exc:
        MeshGeometry(V, F).check_disc_like()
    found = re.search(r"faces (\d+) and (\d+) have opposite orientation across the edge "
                      r"between vertices (\d+) and (\d+) \((\d+) such edges\): recalculate "
                      r"normals", str(exc.value))
    assert found, str(exc.value)
    f1, f2, i, j, count = map(int, found.groups())
    assert 3 in (f1, f2)
    for f in (f1, f2):
        assert {i, j} <= set(F[f].tolist())
    # the two faces run the shared edge in the same direction (that is the inconsistency)
    runs = [[(int(F[f, k]), int(F[f, (k + 1) % 3])) for k in range(3)] for f in (f1, f2)]
    assert (i, j) in runs[0] and (i, j) in runs[1] or (j, i) in runs[0] and (j, i) in runs[1]
    # every interior edge of the turned face is one (a disc face has at least two)
    g = MeshGeometry(V, F)
    _, inverse, counts = g._undirected
    interior_of_3 = sum(counts[inverse[h]] == 2 for h in (3, 3 + g.m, 3 + 2 * g.m))
    assert count == interior_of_3


def test_bowtie_error_names_the_vertex():
    """Two triangles meeting only at vertex 2: the boundary loop cannot pass it twice."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [1, 1, 0.0]])
    F = np.array([[0, 1, 2], [2, 4, 3]])
    with pytest.raises(MeshError, match=r"vertex 2 is a non-manifold \(bow-tie\) vertex"):
        MeshGeometry(V, F).check_disc_like()
    with pytest.raises(MeshError, match=r"vertex 2 is a non-manifold"):
        MeshGeometry(V, F).boundary_loops


def test_cross2_is_the_z_component_of_the_3d_cross_product():
    from constrained_unwrap.solvers.mesh import cross2
    rng = np.random.default_rng(7)
    a, b = rng.standard_normal((5, 4, 2)), rng.standard_normal((4, 2))
    pad = lambda X: np.concatenate([X, np.zeros(X.shape[:-1] + (1,))], axis=-1)  # noqa: E731
    # a_x b_y - a_y b_x is the very expression numpy 1.x evaluates for the z component, so
    # the two agree bit for bit, broadcasting included
    np.testing.assert_array_equal(cross2(a, b), np.cross(pad(a), pad(b))[..., 2])
    assert cross2(a, b).shape == (5, 4)
    # counter-clockwise positive: twice the signed area of (0, a, b)
    assert cross2([1.0, 0.0], [0.0, 1.0]) == 1.0 and cross2([0.0, 1.0], [1.0, 0.0]) == -1.0
