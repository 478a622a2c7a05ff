"""Baselines the batch compares against: xatlas on the same islands (``--baseline xatlas``).
"""
from __future__ import annotations

import time

import numpy as np

from ..solvers.errors import UnwrapError
from .report import metrics_subset


def xatlas_baseline(arrays, solution) -> tuple[np.ndarray, dict]:
    """xatlas's parameterization of exactly the islands our solve used.

    All islands go to ONE ``xatlas.parametrize`` call as a single triangle soup whose pieces
    are our islands (island vertices are duplicated along seams, so xatlas cannot re-join
    what the seams cut). That is the fairest comparison we found: same triangles, same cuts,
    and xatlas still does what it normally does inside them (it may split an island into
    several charts; it packs everything into one atlas). Its time includes its charting and
    packing, its normal cost, as ours includes our placement.

    Parameters
    ----------
    arrays : ``bridge.arrays.MeshArrays`` the solution was computed on (all faces).
    solution : ``unwrap.MeshSolution`` of those arrays.

    Returns
    -------
    loop_uv : (n_loops,2) float64 xatlas UV per mesh corner. Where xatlas split the triangles
        of one n-gon into different charts, the corner takes the UV of the first triangle of
        its polygon that uses it (a mesh corner holds one UV); the metrics are measured on
        xatlas's own triangles, so this does not affect them.
    baseline : dict ``{"method": "xatlas", "time_s", "metrics": {...}, "error": None}``,
        metrics over xatlas's triangles, measured with the same ``distortion`` as ours.
    """
    import xatlas
    from ..bridge.islands import build_islands
    from ..pipeline import stacked
    from ..solvers.metrics import distortion
    # Rebuild the islands from the same mesh arrays: build_islands is deterministic, and its
    # per-corner maps are what lets xatlas's UVs go back to the mesh corners.
    island_set = build_islands(arrays.positions, arrays.face_sizes, arrays.corner_verts,
                               arrays.corner_edges, arrays.seams,
                               np.ones(len(arrays.face_sizes), dtype=bool),
                               arrays.corner_tris, arrays.tri_faces)
    islands = island_set.islands
    if len(islands) != len(solution.islands) or any(
            not np.array_equal(a.F, b.F) for a, b in zip(islands, solution.islands)):
        raise UnwrapError("xatlas baseline: islands differ from the solved ones")
    V, F, offsets = stacked(islands)
    tri_face = np.concatenate([isl.face_index for isl in islands])
    tri_island = np.repeat(np.arange(len(islands)), [isl.F.shape[0] for isl in islands])

    t0 = time.perf_counter()
    vmapping, indices, uvs = xatlas.parametrize(V.astype(np.float32), F.astype(np.uint32))
    time_s = time.perf_counter() - t0
    indices = np.asarray(indices, dtype=np.int64).reshape(-1, 3)
    vmapping = np.asarray(vmapping, dtype=np.int64)
    # xatlas keeps the triangle order and maps its output vertices back to input vertices;
    # both are checked, since the mapping to mesh corners relies on them.
    if indices.shape[0] != F.shape[0] or not np.array_equal(vmapping[indices], F):
        raise UnwrapError(f"xatlas returned a different triangle list ({indices.shape[0]} "
                          f"triangles for {F.shape[0]}); cannot map its UVs back")
    uvs = np.asarray(uvs, dtype=np.float64)
    # xatlas works in image space (v grows downwards); Blender's v grows upwards. Without
    # this conversion every xatlas chart would be a mirror image (all triangles "flipped").
    uvs[:, 1] = 1.0 - uvs[:, 1]
    mirrored = _unmirror_charts(indices, uvs)
    metrics = metrics_subset(distortion(V[vmapping], indices, uvs, island=tri_island))

    # Corner (polygon p, island vertex g) -> the first triangle corner with the same pair.
    n_glob = np.int64(V.shape[0])
    tri_key = (np.repeat(tri_face, 3) * n_glob + F.ravel())
    key_sorted, first = np.unique(tri_key, return_index=True)
    corner_face = np.repeat(np.arange(len(arrays.face_sizes)), arrays.face_sizes)
    loop_uv = np.zeros((len(arrays.corner_verts), 2), dtype=np.float64)
    for isl, off in zip(islands, offsets):
        keys = corner_face[isl.corners] * n_glob + (isl.corner_vertex + off)
        pos = np.searchsorted(key_sorted, keys)
        if np.any(pos >= key_sorted.shape[0]) or np.any(key_sorted[pos] != keys):
            raise UnwrapError("xatlas baseline: a face corner is in no triangle of its face")
        loop_uv[isl.corners] = uvs[indices.ravel()[first[pos]]]
    return loop_uv, {"method": "xatlas", "time_s": time_s, "metrics": metrics,
                     "mirrored_charts": mirrored, "error": None}


def _unmirror_charts(indices: np.ndarray, uvs: np.ndarray) -> int:
    """Reflect, in place, every xatlas chart whose triangles are mostly mirrored.

    xatlas ignores orientation: on lion it emits about half of its charts as mirror images
    (every triangle of the chart reversed, none folded). A texture painted in Blender would
    show mirrored there, but the chart is not a fold, so counting its triangles as flips
    would make the comparison meaningless. Each such chart is reflected about the vertical
    line through the middle of its bounding box, which keeps the box and so xatlas's packing.
    Returns the number of charts reflected (reported next to the metrics).

    indices : (m,3) int output triangles; uvs : (k,2) float64 output UVs, modified.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    m, k = indices.shape[0], uvs.shape[0]
    # Charts are the components of output triangles joined through shared output vertices.
    tri_vert = coo_matrix((np.ones(3 * m, dtype=np.int8),
                           (np.repeat(np.arange(m), 3), indices.ravel() + m)),
                          shape=(m + k, m + k))
    _, label = connected_components(tri_vert, directed=False)
    chart = label[:m]
    d1 = uvs[indices[:, 1]] - uvs[indices[:, 0]]
    d2 = uvs[indices[:, 2]] - uvs[indices[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    n_chart = label.max() + 1
    signed = np.bincount(chart, weights=np.sign(det), minlength=n_chart)
    mirror = signed < 0
    vert_chart = label[m:]
    umin = np.full(n_chart, np.inf)
    umax = np.full(n_chart, -np.inf)
    np.minimum.at(umin, vert_chart, uvs[:, 0])
    np.maximum.at(umax, vert_chart, uvs[:, 0])
    sel = mirror[vert_chart]
    uvs[sel, 0] = umin[vert_chart[sel]] + umax[vert_chart[sel]] - uvs[sel, 0]
    return int(np.count_nonzero(mirror & (np.bincount(chart, minlength=n_chart) > 0)))
