"""LinABF's faster paths solve the same problem as the ones they replace (paper ch. 5.1,
8.2): the AMD vertex order against SuperLU's minimum degree, and the angle rows scaled in
place against the product with diag(alpha*)."""
import numpy as np
import pytest
import scipy.sparse as sp

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers import linabf as L
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import Walker, real_mesh

# Two elimination orders factor the same SPD matrix; their solutions differ by rounding
# amplified by the condition number (cond ~1e3 for the angle system: 4e-14 rad measured on
# camelhead), and the rebuild (cond ~1e6 on 1e-16 data) by 4e-12 of the UV extent. The
# tolerances leave three orders of magnitude above those.
ANGLE_TOL = 1e-10
UV_TOL = 1e-9


@pytest.fixture(scope="module")
def camel():
    V, F = real_mesh("camelhead.off")
    return V, F, Walker(V, F)


def _with_order(monkeypatch, method):
    original = L.vertex_order
    monkeypatch.setattr(L, "vertex_order", lambda geom, m=None: original(geom, method))


@pytest.mark.parametrize("name", ["camelhead.off", "halftunnel.off"])
def test_amd_order_solves_like_the_minimum_degree_order(name, monkeypatch):
    pytest.importorskip("cvxopt.amd")
    V, F = real_mesh(name)
    geom = MeshGeometry(V, F)
    work = MeshGeometry(*geom.filled_holes())
    orders = {m: L.vertex_order(work, m) for m in ("amd", "mmd")}
    for pos in orders.values():          # each is a permutation of the vertices
        np.testing.assert_array_equal(np.sort(pos), np.arange(work.n))
    assert not np.array_equal(orders["amd"], orders["mmd"])     # two different paths
    a, b = (L.flatten_angles(work, order=orders[m]) for m in ("amd", "mmd"))
    np.testing.assert_allclose(a.angles, b.angles, rtol=0, atol=ANGLE_TOL)
    UV = {}
    for m in ("amd", "mmd"):
        _with_order(monkeypatch, m)
        UV[m] = L.linabf(V, F)[0]
    extent = np.ptp(UV["mmd"], axis=0).max()
    np.testing.assert_allclose(UV["amd"], UV["mmd"], rtol=0, atol=UV_TOL * extent)


def test_constrained_solve_does_not_depend_on_the_order(camel, monkeypatch):
    # a hard line across the centre (constraint rows ordered after the vertex rows) and a
    # soft kept region (slack unknowns): both orders meet the same rows, same angles and UVs
    pytest.importorskip("cvxopt.amd")
    V, F, w = camel
    faces, _ = w.disc(3)
    cons = [Constraint("line", "line", vertices=w.chord(8, turn=0.3)),
            Constraint("keep_region", "soft", faces=faces, hard=False, weight=1.0)]
    out = {}
    for m in ("amd", "mmd"):
        _with_order(monkeypatch, m)
        out[m] = solve_island("ABF", V, F, constraints=cons, return_angles=True)
    (UVa, _, sa), (UVm, _, sm) = out["amd"], out["mmd"]
    np.testing.assert_allclose(sa.angles, sm.angles, rtol=0, atol=ANGLE_TOL)
    np.testing.assert_allclose(sa.row_residuals, sm.row_residuals, rtol=0, atol=ANGLE_TOL)
    extent = np.ptp(UVm, axis=0).max()
    np.testing.assert_allclose(UVa, UVm, rtol=0, atol=UV_TOL * extent)


def test_relative_rows_equal_the_product_with_the_targets(camel):
    # C = A diag(alpha*) (ch. 5.1), now by scaling A's stored entries: each entry is the
    # same single product a_ij alpha*_j, so the two agree exactly
    V, F, w = camel
    geom = w.geom
    corners = L._Corners(geom.F, geom.n)
    interior = np.ones(geom.n, dtype=bool)
    interior[geom.boundary_vertices] = False
    free, fixed, soft = L._kept_corners(None, geom.m)
    target = L._rescaled_targets(geom.angles.ravel(), corners.vertex, interior, free, fixed,
                                 None)
    rows = L._constraint_rows(geom, None, corners, geom.n, soft)
    A_lin = L._linear_rows(corners.vertex, interior, rows, geom.m)
    s = L._angle_system(target, free, corners.vertex, interior, A_lin, rows,
                        np.arange(geom.n), None)
    A_w, _ = L._wheel_rows(s, target)
    A = sp.vstack([A_lin, A_w]).tocsr()
    k = A.shape[0]
    B = L._relative_rows(s, A, np.ones(k, dtype=bool), np.ones(k))
    expected = (A @ sp.diags(target)).tocsr()
    assert abs(B - expected).max() == 0.0
    assert B.shape == expected.shape
