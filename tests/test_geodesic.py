"""Heat-method geodesics against exact distances on developable surfaces; shortest edge
paths (the pin choice's distance) against their bounds."""
import numpy as np

from constrained_unwrap.solvers.geodesic import edge_path_distance, heat_geodesic
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import cylinder_patch, grid


def test_flat_grid_distance_is_euclidean_to_mesh_resolution():
    V, F = grid(40, 40, jitter=0.2)
    g = MeshGeometry(V, F)
    src = int(np.argmin(np.linalg.norm(V - [0.5, 0.5, 0], axis=1)))
    d = heat_geodesic(g, [src])
    exact = np.linalg.norm(V - V[src], axis=1)
    # The heat method with t = h^2 is first-order accurate: error O(h), h = 1/40 here.
    assert np.abs(d - exact).max() < 2.0 / 40
    assert d[src] == 0.0


def test_cylinder_patch_distance_is_the_unrolled_distance():
    V, F, P = cylinder_patch(nu=40, nv=20, jitter=0.1)
    g = MeshGeometry(V, F)
    d = heat_geodesic(g, [0])
    exact = np.linalg.norm(P - P[0], axis=1)
    assert np.abs(d - exact).max() < 2.0 * g.mean_edge_length * 1.5


def test_laplacian_factor_is_cached_for_reuse():
    V, F = grid(10, 10)
    g = MeshGeometry(V, F)
    heat_geodesic(g, [0])
    factor = g._factors["laplacian_grounded"]
    heat_geodesic(g, [5])
    assert g._factors["laplacian_grounded"] is factor


def test_edge_paths_on_a_flat_grid_are_between_euclid_and_manhattan():
    """On a regular planar grid every edge path is at least the straight distance (the
    plane's shortest path) and the best one at most the axis-parallel (Manhattan)
    distance, which is at most sqrt(2) times the straight one; along a grid row it is
    the straight distance itself (to rounding of the summed edge lengths)."""
    V, F = grid(20, 12)
    g = MeshGeometry(V, F)
    src = 0
    d = edge_path_distance(g, [src])
    straight = np.linalg.norm(V - V[src], axis=1)
    manhattan = np.abs(V - V[src]).sum(axis=1)
    assert d[src] == 0.0
    assert (d >= straight - 1e-12).all()
    assert (d <= manhattan + 1e-12).all() and (manhattan <= np.sqrt(2) * straight + 1e-12).all()
    row = np.flatnonzero(np.abs(V[:, 1] - V[src, 1]) < 1e-12)
    np.testing.assert_allclose(d[row], straight[row], rtol=1e-12, atol=1e-15)


def test_edge_paths_from_several_sources_take_the_nearest():
    V, F = grid(10, 10, jitter=0.2)
    g = MeshGeometry(V, F)
    both = edge_path_distance(g, [0, 57])
    np.testing.assert_array_equal(both, np.minimum(edge_path_distance(g, [0]),
                                                   edge_path_distance(g, [57])))
