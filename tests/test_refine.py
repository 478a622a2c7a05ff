"""Flip-free symmetric-Dirichlet refinement (solvers/refine.py)."""
import numpy as np
import pytest

from constrained_unwrap.solvers.arap import ARAPSolver
from constrained_unwrap.solvers.errors import MeshError
from constrained_unwrap.solvers.linalg import factor_positive_definite
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.metrics import distortion, jacobians
from constrained_unwrap.solvers.refine import (laplacian_proxy, max_flip_free_step,
                                               refine_symmetric_dirichlet,
                                               symmetric_dirichlet,
                                               symmetric_dirichlet_gradient)

from meshgen import disc, grid, real_mesh

# Blender MINIMUM_STRETCH (SLIM) on the same meshes (DESIGN.md, measured facts); the refinement
# must reach symmetric Dirichlet within 10 % of these
SLIM_SD = {"lion.off": 1.64, "camelhead.off": 1.87, "face.obj": 1.76}


def height_field(nx=8, ny=6, seed=1):
    """A bumpy height field over a jittered grid and its orthographic projection: the
    projection is a flip-free, non-isometric map (triangles stretched along the slopes)."""
    V, F = grid(nx, ny, jitter=0.3, seed=seed)
    x, y = V[:, 0], V[:, 1]
    V = V.copy()
    V[:, 2] = 0.4 * np.sin(3 * x) * np.cos(2 * y) + 0.3 * x * y
    return V, F, x + 1j * y


def test_energy_matches_singular_values():
    V, F, z = height_field()
    g = MeshGeometry(V, F)
    J = jacobians(V, F, np.column_stack([z.real, z.imag]))
    s = np.linalg.svd(J, compute_uv=False)
    expected = (g.areas * (s ** 2 + s ** -2.0).sum(axis=1)).sum()
    assert symmetric_dirichlet(g, z) == pytest.approx(expected, rel=1e-12)


def test_gradient_matches_finite_differences():
    V, F, z = height_field()
    g = MeshGeometry(V, F)
    grad = symmetric_dirichlet_gradient(g, z)
    h = 1e-6
    fd = np.empty(g.n, dtype=np.complex128)
    for i in range(g.n):
        parts = []
        for step in (h, 1j * h):
            zp, zm = z.copy(), z.copy()
            zp[i] += step
            zm[i] -= step
            parts.append((symmetric_dirichlet(g, zp) - symmetric_dirichlet(g, zm)) / (2 * h))
        fd[i] = parts[0] + 1j * parts[1]
    # central differences: truncation O(h^2 E''') and rounding O(eps E / h) ~ 1e-10 relative
    assert np.abs(grad - fd).max() <= 1e-6 * np.abs(grad).max()


def test_max_flip_free_step_is_where_det_vanishes():
    rng = np.random.default_rng(3)
    k = 2000
    a = 1 + 0.3 * (rng.standard_normal(k) + 1j * rng.standard_normal(k))
    b = 0.3 * (rng.standard_normal(k) + 1j * rng.standard_normal(k))
    keep = np.abs(a) > np.abs(b)
    a, b = a[keep], b[keep]
    da = rng.standard_normal(len(a)) + 1j * rng.standard_normal(len(a))
    db = rng.standard_normal(len(a)) + 1j * rng.standard_normal(len(a))
    t = max_flip_free_step(a, b, da, db)
    finite = np.isfinite(t)
    assert finite.sum() > len(a) // 2 and (t > 0).all()
    det = lambda s: np.abs(a + s * da) ** 2 - np.abs(b + s * db) ** 2
    tf = t[finite]
    scale = (np.abs(a) ** 2 + np.abs(b) ** 2)[finite] + tf ** 2 * (
        np.abs(da) ** 2 + np.abs(db) ** 2)[finite]
    assert np.abs(det(np.where(finite, t, 0.0))[finite]).max() <= 1e-12 * scale.max()
    # no earlier root: det stays positive on a fine sampling of (0, t)
    for frac in np.linspace(0.01, 0.99, 50):
        assert (det(frac * np.where(finite, t, 1e3)) > 0).all()


def test_isometric_disc_is_a_fixed_point():
    V, F = disc(6)
    g = MeshGeometry(V, F)
    z = V[:, 0] + 1j * V[:, 1]
    grad = symmetric_dirichlet_gradient(g, z)
    assert np.abs(grad).max() < 1e-12 * g.areas.sum()
    for free_scale in (False, True):
        z2, info = refine_symmetric_dirichlet(g, z, laplacian_proxy(g), free_scale=free_scale)
        assert np.abs(z2 - z).max() <= 1e-10
        assert info.energies[-1] == pytest.approx(4 * g.areas.sum(), rel=1e-12)
        assert info.flipped == 0


def test_flipped_start_is_refused():
    V, F, z = height_field()
    z = z.copy()
    z[20] += 0.5          # drags an interior vertex across its neighbours
    g = MeshGeometry(V, F)
    with pytest.raises(MeshError, match="flip-free start"):
        refine_symmetric_dirichlet(g, z, laplacian_proxy(g))


def test_constrained_proxy_keeps_pinned_vertices_and_descends():
    """A proxy in homogeneous constraint form (here: pinned vertices, p_b = 0) keeps every
    iterate on the constraints; without free scale nothing else moves them."""
    V, F, z = height_field(12, 10)
    g = MeshGeometry(V, F)
    pins = np.array([0, g.n - 1])
    free = np.setdiff1d(np.arange(g.n), pins)
    factor = factor_positive_definite(g.laplacian[free][:, free].tocsc())

    def pinned_proxy(grad):
        p = np.zeros(g.n, dtype=np.complex128)
        p[free] = -factor.solve(grad[free])
        return p

    z2, info = refine_symmetric_dirichlet(g, z, pinned_proxy, iterations=20, tolerance=0.0)
    assert np.array_equal(z2[pins], z[pins])
    e = np.array(info.energies)
    assert info.iterations == 20 and (np.diff(e) <= 0).all()
    assert symmetric_dirichlet(g, z2) == pytest.approx(e[-1], rel=1e-10)
    # converged: a long run stops at a stationary point (|dE/dt| at rounding level) that
    # 20 iterations already reach to 1e-3 of the total decrease (measured: 2e-5)
    _, long_run = refine_symmetric_dirichlet(g, z, pinned_proxy, iterations=200, tolerance=0.0)
    e_opt = long_run.energies[-1]
    assert long_run.converged and long_run.iterations < 200
    assert e[-1] - e_opt <= 1e-3 * (e[0] - e_opt)


@pytest.mark.parametrize("name", ["lion.off", pytest.param("camelhead.off", marks=pytest.mark.slow),
                                  pytest.param("face.obj", marks=pytest.mark.slow)])
def test_refined_arap_is_flip_free_and_near_slim(name):
    V, F = real_mesh(name)
    UV, arap_info = ARAPSolver(V, F).solve()
    assert arap_info.flipped == 0
    g = MeshGeometry(V, F)
    z = UV[:, 0] + 1j * UV[:, 1]
    flips = []

    def record(zk):
        J = jacobians(V, F, np.column_stack([zk.real, zk.imag]))
        flips.append(int((np.linalg.det(J) <= 0).sum()))

    z2, info = refine_symmetric_dirichlet(g, z, laplacian_proxy(g), free_scale=True,
                                          callback=record)
    e = np.array(info.energies)
    assert len(flips) == len(e) - 1 and max(flips) == 0 and info.flipped == 0
    # every step is a line-search decrease and every rescaling an exact minimum; rescaling
    # rounds at 1e-16 relative
    assert (np.diff(e) <= 1e-14 * e[0]).all()
    assert symmetric_dirichlet(g, z2) == pytest.approx(e[-1], rel=1e-10)
    m = distortion(V, F, np.column_stack([z2.real, z2.imag]))
    assert m["flipped"] == 0
    assert m["symmetric_dirichlet_mean"] <= 1.10 * SLIM_SD[name]


def test_move_toward_keeps_rows_lowers_energy_and_never_flips():
    """From a stretched flip-free map towards a better one with one vertex pushed across
    its neighbours (folded): E drops, no face flips (the fold is never reached), and a
    vertex both maps agree on stays fixed (a row both satisfy)."""
    from constrained_unwrap.solvers.refine import move_toward
    V, F, z = height_field()
    g = MeshGeometry(V, F)
    start = 2.0 * z.real + 1j * z.imag
    target = z.copy()
    inner = np.setdiff1d(np.arange(g.n), g.boundary_vertices)[0]
    target[inner] += 3 * g.mean_edge_length
    a, b = g.complex_derivatives(target)
    assert (np.abs(b) > np.abs(a)).any()            # the target folds
    w = move_toward(g, start, target, rounds=5)
    assert symmetric_dirichlet(g, w) < symmetric_dirichlet(g, start)
    a, b = g.complex_derivatives(w)
    assert (np.abs(a) > np.abs(b)).all()
    assert w[0] == start[0] == target[0]
