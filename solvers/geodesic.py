"""Geodesic distance by the heat method (Crane et al. 2013; paper ch. 4.1 uses it for pins).

1. integrate heat for a short time t = h^2:  (M + t L) u = delta_sources
2. normalise its gradient:                   X = -grad u / |grad u|   (per face)
3. recover the distance:                     L phi = G^T A X          (least-squares fit
                                             of grad phi to X; Neumann boundary)

Both steps use direct factorizations cached on the geometry, so every further distance query
is two back-substitutions; `prefactor` computes the two at once on two threads (SuperLU
releases the GIL for real matrices; measured: 1.5 s -> 1.0 s for both at 100k vertices).
Step 1 is well conditioned, but its solution decays like exp(-d/h) away from the source: an
iterative solve stopped at a residual tolerance loses the far field entirely (errors of ~1 on
a unit patch), a sparse Cholesky keeps it. Its far field also underflows on fine meshes
(u ~ exp(-d^2 / 4t) with t = h^2 falls below 1e-308 beyond about 26 edge lengths from the
sources), where the normalised gradient is then zero and the distance too short.

`edge_path_distance` is the cheap alternative the pin choice uses: shortest paths along
the edges (Dijkstra), no factorization; exact on the edge graph, above the surface geodesic
by the metrication error of the triangulation (a few per cent on scanned meshes).
"""
from __future__ import annotations

import numpy as np

from .linalg import factor_positive_definite
from .mesh import MeshGeometry


def _heat_factor(geom: MeshGeometry):
    """Factor of M + t L, t = h^2 (h the mean edge length): the backward-Euler heat step."""
    import scipy.sparse as sp
    return geom.factor("heat_operator", lambda: factor_positive_definite(
        sp.diags(geom.mass) + geom.mean_edge_length ** 2 * geom.laplacian))


def _laplacian_factor(geom: MeshGeometry):
    """Factor of L with vertex 0 removed (L is singular: constants are its null space)."""
    return geom.factor("laplacian_grounded",
                       lambda: factor_positive_definite(geom.laplacian[1:, 1:]))


def prefactor(geom: MeshGeometry) -> None:
    """Compute (and cache) both factorizations concurrently, before a series of queries."""
    from concurrent.futures import ThreadPoolExecutor
    geom.laplacian, geom.mass, geom.mean_edge_length  # shared inputs, built once up front
    with ThreadPoolExecutor(max_workers=2) as pool:
        for future in [pool.submit(_heat_factor, geom), pool.submit(_laplacian_factor, geom)]:
            future.result()


def heat_geodesic(geom: MeshGeometry, sources) -> np.ndarray:
    """Approximate geodesic distance from a set of source vertices.

    Parameters
    ----------
    geom : MeshGeometry of a connected mesh
    sources : (k,) int vertex indices

    Returns
    -------
    d : (n,) float64 distances in the units of V, zero at the nearest source.
    """
    sources = np.atleast_1d(np.asarray(sources, dtype=np.int64))
    delta = np.zeros(geom.n)
    delta[sources] = 1.0
    u = _heat_factor(geom).solve(delta)
    grad = (geom.gradient @ u).reshape(-1, 3)
    norm = np.linalg.norm(grad, axis=1)
    X = -grad / np.where(norm > 0, norm, 1.0)[:, None]
    rhs = geom.gradient.T @ (X * geom.areas[:, None]).ravel()
    phi = np.zeros(geom.n)
    phi[1:] = _laplacian_factor(geom).solve(rhs[1:])
    return phi - phi[sources].min()


def edge_path_distance(geom: MeshGeometry, sources) -> np.ndarray:
    """(n,) float64 length of the shortest path along the mesh edges from the nearest of
    the vertices `sources` (k,) int (Dijkstra on the edge graph weighted by 3D lengths).

    Costs O(E log n) and no factorization (the heat method's two factorizations took 1.8
    CPU seconds at 200k vertices, these two sweeps 0.4); it never underflows far from the
    sources. Its upper bound on the surface distance is good enough to choose the farthest
    pair of vertices, which is all `pins.two_pins` asks of a distance.
    """
    from scipy.sparse.csgraph import dijkstra
    # the symmetric graph as a directed one: the same distances (a shortest path's
    # length does not depend on the order edges are relaxed in), no transpose per call
    return dijkstra(geom.edge_graph_symmetric, directed=True,
                    indices=np.atleast_1d(np.asarray(sources, dtype=np.int64)),
                    min_only=True)
