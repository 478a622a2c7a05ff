"""Split the selected faces of a polygon mesh into UV islands (pure numpy, no bpy).

An island is a connected component of selected faces, joined across edges that are neither
cut (seam) nor on the boundary of the selection. Mesh vertices are split into *island
vertices*: two corners (loops) of the same mesh vertex share an island vertex only when they
are connected around that vertex through joined edges. This is what makes a seam open up in
UV space and what turns a bow-tie vertex into two vertices.

The Blender conventions used here: corners of polygon ``p`` are
``loop_start[p] : loop_start[p] + face_sizes[p]`` with ``loop_start = cumsum(face_sizes)``
shifted by one, and the edge of corner ``c`` joins ``corner_verts[c]`` to the vertex of the
next corner of the same polygon.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..solvers.errors import MeshError

# A polygon whose area is below this fraction of its longest edge squared is degenerate.
# Blender stores float32 positions, so exactly collinear input comes back with a relative
# area of about 1e-7 at worst; a genuine sliver that thin cannot be parameterized anyway.
_ZERO_AREA_RELATIVE = 1e-10


@dataclass
class Island:
    """One connected piece of the selection, ready for a solver.

    V : (n,3) float64 island vertex positions.
    F : (m,3) int64 triangles indexing V, consistently oriented with the polygons.
    face_index : (m,) int64 polygon index of each triangle.
    vert_index : (n,) int64 mesh vertex of each island vertex.
    corners : (k,) int64 mesh corner (loop) indices of this island, ascending.
    corner_vertex : (k,) int64 island vertex of each entry of ``corners``.
    """
    V: np.ndarray
    F: np.ndarray
    face_index: np.ndarray
    vert_index: np.ndarray
    corners: np.ndarray
    corner_vertex: np.ndarray


@dataclass
class IslandSet:
    """All islands of a selection plus the per-corner maps back to the mesh.

    islands : list of Island, ordered by their smallest polygon index.
    corner_island : (L,) int64 island of each corner, -1 for corners of unselected faces.
    corner_to_island_vertex : (L,) int64 island-local vertex of each corner, -1 when unselected.
    """
    islands: list[Island]
    corner_island: np.ndarray
    corner_to_island_vertex: np.ndarray


def _components(n: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Connected-component labels of ``n`` nodes joined by the pairs ``(a[i], b[i])``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return labels


def _rank_by_min(labels: np.ndarray, key: np.ndarray) -> np.ndarray:
    """Relabel components 0.. in order of the smallest ``key`` they contain (deterministic)."""
    n_comp = labels.max() + 1 if len(labels) else 0
    smallest = np.full(n_comp, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(smallest, labels, key)
    order = np.argsort(smallest, kind="stable")
    rank = np.empty(n_comp, dtype=np.int64)
    rank[order] = np.arange(n_comp)
    return rank[labels]


def _fan(positions: np.ndarray, corner_verts: np.ndarray, face_sizes: np.ndarray,
         loop_start: np.ndarray, faces: np.ndarray):
    """Fan triangulation (corner indices) of the polygons ``faces``.

    The apex of each fan is the corner that maximises the smallest triangle area measured
    along the polygon's (Newell) normal, so n-gons with collinear corners (a quad split by a
    vertex on one side) and polygons that are star-shaped from some corner get no degenerate
    or inverted triangles. Returns ``(tris (T,3) corner indices, tri_face (T,))``.
    """
    tri_parts, face_parts = [], []
    sizes = face_sizes[faces]
    for k in np.unique(sizes):
        group = faces[sizes == k]
        ring = loop_start[group][:, None] + np.arange(k)[None, :]       # (g,k) corners
        p = positions[corner_verts[ring]]                               # (g,k,3)
        normal = np.cross(p, np.roll(p, -1, axis=1)).sum(axis=1)        # Newell, (g,3)
        best = np.zeros(len(group), dtype=np.int64)
        if k > 3:
            score = np.empty((len(group), k))
            for s in range(k):
                a = p[:, s]
                b = p[:, (s + 1 + np.arange(k - 2)) % k]
                c = p[:, (s + 2 + np.arange(k - 2)) % k]
                area = np.einsum("gtj,gj->gt", np.cross(b - a[:, None], c - a[:, None]), normal)
                score[:, s] = area.min(axis=1)
            best = np.argmax(score, axis=1)  # first maximum: deterministic
        t = np.arange(k - 2)
        apex = best[:, None]
        tri = np.stack([np.broadcast_to(apex, (len(group), k - 2)),
                        (apex + 1 + t) % k, (apex + 2 + t) % k], axis=2)   # (g,k-2,3) in ring
        tri_parts.append(np.take_along_axis(ring[:, None, :].repeat(k - 2, axis=1),
                                            tri, axis=2).reshape(-1, 3))
        face_parts.append(np.repeat(group, k - 2))
    tris = np.concatenate(tri_parts)
    tri_face = np.concatenate(face_parts)
    # keep triangles grouped by polygon in polygon order (deterministic, like loop_triangles)
    order = np.argsort(tri_face, kind="stable")
    return tris[order], tri_face[order]


def triangulate(positions: np.ndarray, face_sizes: np.ndarray, corner_verts: np.ndarray):
    """Triangles (vertex indices) of a polygon mesh by the same fan rule as the islands.

    Returns ``(F (T,3) int64 vertex indices, tri_face (T,) polygon of each triangle)``, in
    polygon order.
    """
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    loop_start = np.concatenate([[0], np.cumsum(face_sizes)[:-1]])
    tris, tri_face = _fan(np.asarray(positions, dtype=np.float64), np.asarray(corner_verts),
                          face_sizes, loop_start, np.arange(len(face_sizes)))
    return np.asarray(corner_verts, dtype=np.int64)[tris], tri_face


def _check_corner_vertices(corner_verts: np.ndarray, face_sizes: np.ndarray, n: int) -> None:
    """MeshError naming the first polygon with a vertex index outside 0..n-1 (numpy would
    wrap a negative one round to the last vertices, and fail later on a large one)."""
    bad = np.flatnonzero((corner_verts < 0) | (corner_verts >= n))
    if len(bad):
        face = int(np.searchsorted(np.cumsum(face_sizes), bad[0], side="right"))
        raise MeshError(f"face {face} refers to vertex {int(corner_verts[bad[0]])}, but the "
                        f"mesh has vertices 0..{n - 1}: fix the face list")


def build_islands(positions: np.ndarray, face_sizes: np.ndarray, corner_verts: np.ndarray,
                  corner_edges: np.ndarray, edge_is_cut: np.ndarray, face_mask: np.ndarray,
                  corner_tris: np.ndarray | None = None,
                  tri_faces: np.ndarray | None = None) -> IslandSet:
    """Islands of the masked faces of a polygon mesh.

    Parameters
    ----------
    positions : (nv,3) float vertex positions
    face_sizes : (P,) int corners per polygon
    corner_verts : (L,) int vertex of each corner, polygons stored one after the other
    corner_edges : (L,) int edge from each corner to the next corner of its polygon
    edge_is_cut : (E,) bool edges that separate islands (seams)
    face_mask : (P,) bool polygons to unwrap
    corner_tris : (T,3) int, optional triangulation of the polygons as corner indices
        (Blender's ``loop_triangles``, which handles concave n-gons); fan triangulation if None.
    tri_faces : (T,) int polygon of each row of ``corner_tris`` (required with corner_tris).

    Returns
    -------
    IslandSet

    Raises
    ------
    MeshError
        a vertex index out of range, empty selection, a polygon with fewer than 3 corners,
        duplicate or zero-area polygons,
        an edge shared by more than two selected polygons, inconsistent polygon orientation
        across an edge, or an island without boundary.
    """
    positions = np.asarray(positions, dtype=np.float64)
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    corner_verts = np.asarray(corner_verts, dtype=np.int64)
    corner_edges = np.asarray(corner_edges, dtype=np.int64)
    edge_is_cut = np.asarray(edge_is_cut, dtype=bool)
    face_mask = np.asarray(face_mask, dtype=bool)
    faces = _selected_faces(positions, face_sizes, corner_verts, corner_edges, face_mask)
    loop_start = np.cumsum(face_sizes) - face_sizes
    corner_face = np.repeat(np.arange(len(face_sizes)), face_sizes)
    corners = np.flatnonzero(face_mask[corner_face])
    # next corner inside the same polygon (wraps to the polygon's first corner)
    nxt = np.arange(len(corner_verts)) + 1
    nxt[loop_start + face_sizes - 1] = loop_start

    _check_duplicates(faces, face_sizes, loop_start, corner_verts)
    tris, tri_face = _triangles(positions, corner_verts, face_sizes, loop_start, faces,
                                face_mask, corner_tris, tri_faces)
    # polygon areas from the triangles (their sum handles non-planar n-gons)
    _check_areas(positions, corner_verts, faces, face_sizes, loop_start, nxt, tris, tri_face)
    ua, ub = _joined_pairs(corners, corner_edges, edge_is_cut, corner_verts, corner_face)
    island_of_face = _island_of_face(len(face_sizes), faces, corners, corner_face, ua, ub)
    corner_island = np.full(len(corner_verts), -1, dtype=np.int64)
    corner_island[corners] = island_of_face[corner_face[corners]]
    # consistent orientation: ua runs u->v, ub runs v->u; corner at u of A meets nxt of B
    corner_label = _components(len(corner_verts), np.concatenate([ua, nxt[ua]]),
                               np.concatenate([nxt[ub], ub]))
    corner_to_island_vertex, gv_mesh_vert, first_vertex = _island_vertices(
        corners, corner_label, corner_island, corner_verts)
    islands = _assemble(positions, corners, corner_island, corner_to_island_vertex,
                        gv_mesh_vert, first_vertex, tris, tri_face)
    return IslandSet(islands, corner_island, corner_to_island_vertex)


def _selected_faces(positions, face_sizes, corner_verts, corner_edges, face_mask):
    """(S,) int64 the masked polygons, after the checks of the input arrays."""
    n_poly, n_corner = len(face_sizes), len(corner_verts)
    if face_mask.shape != (n_poly,):
        raise MeshError(f"face mask has shape {face_mask.shape}, expected ({n_poly},)")
    if face_sizes.sum() != n_corner or len(corner_edges) != n_corner:
        raise MeshError("polygon sizes do not match the number of corners")
    _check_corner_vertices(corner_verts, face_sizes, len(positions))
    faces = np.flatnonzero(face_mask)
    if len(faces) == 0:
        raise MeshError("no faces selected: select the faces to unwrap")
    small = faces[face_sizes[faces] < 3]
    if len(small):
        raise MeshError(f"face {small[0]} has {face_sizes[small[0]]} corners (needs 3 or more)")
    return faces


def _triangles(positions, corner_verts, face_sizes, loop_start, faces, face_mask,
               corner_tris, tri_faces):
    """(T,3) corner triangles and (T,) polygons of the masked faces: the given triangulation
    restricted to them, or the fan triangulation when none is given."""
    if corner_tris is None:
        return _fan(positions, corner_verts, face_sizes, loop_start, faces)
    if tri_faces is None:
        raise MeshError("corner_tris given without tri_faces")
    corner_tris = np.asarray(corner_tris, dtype=np.int64).reshape(-1, 3)
    tri_faces = np.asarray(tri_faces, dtype=np.int64)
    keep = face_mask[tri_faces]
    return corner_tris[keep], tri_faces[keep]


def _joined_pairs(corners, corner_edges, edge_is_cut, corner_verts, corner_face):
    """The two selected corners (ua, ub) of every edge that joins two faces of an island:
    used twice by selected corners and not cut. Raises MeshError for an edge used more than
    twice (non-manifold) and for two faces of opposite orientation across an edge."""
    use_edge = corner_edges[corners]
    n_edge = len(edge_is_cut)
    if len(use_edge) and use_edge.max() >= n_edge:
        raise MeshError("corner edge index out of range of the edge array")
    count = np.bincount(use_edge, minlength=n_edge)
    bad = np.flatnonzero(count > 2)
    if len(bad):
        raise MeshError(f"non-manifold edge {bad[0]}: shared by {count[bad[0]]} selected faces "
                        f"({len(bad)} such edges); separate them or mark seams")
    order = np.argsort(use_edge, kind="stable")
    sorted_edge = use_edge[order]
    # pairs of consecutive uses of the same edge (count == 2 guarantees exactly one pair)
    pair = np.flatnonzero(sorted_edge[1:] == sorted_edge[:-1])
    ua, ub = corners[order[pair]], corners[order[pair + 1]]
    joined = ~edge_is_cut[sorted_edge[pair]]
    ua, ub = ua[joined], ub[joined]
    same_dir = corner_verts[ua] == corner_verts[ub]
    if np.any(same_dir):
        e = corner_edges[ua[same_dir][0]]
        raise MeshError(f"faces {corner_face[ua[same_dir][0]]} and {corner_face[ub[same_dir][0]]} "
                        f"have opposite orientation across edge {e}: recalculate normals")
    return ua, ub


def _island_of_face(n_poly: int, faces, corners, corner_face, ua, ub) -> np.ndarray:
    """(P,) int64 island of every polygon (-1 unselected): components of the faces joined
    across the pairs, numbered by their smallest polygon. Raises MeshError for an island
    without boundary (no selected corner whose edge is not joined)."""
    face_label = _components(n_poly, corner_face[ua], corner_face[ub])
    island_of_face = np.full(n_poly, -1, dtype=np.int64)
    island_of_face[faces] = _rank_by_min(_compact(face_label[faces]), faces)
    n_island = island_of_face.max() + 1
    is_joined = np.zeros(len(corner_face), dtype=bool)
    is_joined[ua] = True
    is_joined[ub] = True
    has_boundary = np.zeros(n_island, dtype=bool)
    open_corner = corners[~is_joined[corners]]
    has_boundary[island_of_face[corner_face[open_corner]]] = True
    closed = np.flatnonzero(~has_boundary)
    if len(closed):
        raise MeshError(f"island {closed[0]} is closed: mark seams")
    return island_of_face


def _island_vertices(corners, corner_label, corner_island, corner_verts):
    """Island vertices: components of corners joined around shared vertices, numbered by
    (island, smallest corner).

    Returns corner_to_island_vertex (L,) (-1 unselected), the mesh vertex of every global
    island vertex (G,), and the first global vertex of every island (n_island+1,).
    """
    n_island = int(corner_island.max()) + 1
    gvert = _rank_by_min(_compact(corner_label[corners]), corners)
    # components are ranked by smallest corner; re-sort them by island first
    n_gv = gvert.max() + 1
    gv_island = np.empty(n_gv, dtype=np.int64)
    gv_island[gvert] = corner_island[corners]
    gv_order = np.lexsort((np.arange(n_gv), gv_island))
    gv_rank = np.empty(n_gv, dtype=np.int64)
    gv_rank[gv_order] = np.arange(n_gv)
    gvert = gv_rank[gvert]
    gv_island = gv_island[gv_order]
    first_vertex = np.searchsorted(gv_island, np.arange(n_island + 1))
    corner_to_island_vertex = np.full(len(corner_verts), -1, dtype=np.int64)
    corner_to_island_vertex[corners] = gvert - first_vertex[corner_island[corners]]
    gv_mesh_vert = np.empty(n_gv, dtype=np.int64)
    gv_mesh_vert[gvert] = corner_verts[corners]
    return corner_to_island_vertex, gv_mesh_vert, first_vertex


def _assemble(positions, corners, corner_island, corner_to_island_vertex, gv_mesh_vert,
              first_vertex, tris, tri_face) -> list[Island]:
    """One ``Island`` per island from the global numbering (triangles and corners grouped
    by island, in their order)."""
    n_island = len(first_vertex) - 1
    tri_island = corner_island[tris[:, 0]]
    tri_order = np.argsort(tri_island, kind="stable")
    tri_bounds = np.searchsorted(tri_island[tri_order], np.arange(n_island + 1))
    corner_order = np.argsort(corner_island[corners], kind="stable")
    corner_bounds = np.searchsorted(corner_island[corners][corner_order], np.arange(n_island + 1))
    islands = []
    for i in range(n_island):
        vert_index = gv_mesh_vert[first_vertex[i]:first_vertex[i + 1]]
        sel = tri_order[tri_bounds[i]:tri_bounds[i + 1]]
        isl_corners = corners[corner_order[corner_bounds[i]:corner_bounds[i + 1]]]
        islands.append(Island(
            V=positions[vert_index].copy(),
            F=corner_to_island_vertex[tris[sel]],
            face_index=tri_face[sel].copy(),
            vert_index=vert_index,
            corners=isl_corners,
            corner_vertex=corner_to_island_vertex[isl_corners],
        ))
    return islands


def _compact(labels: np.ndarray) -> np.ndarray:
    """Renumber arbitrary labels to 0..k-1 (order irrelevant, ranked afterwards)."""
    return np.unique(labels, return_inverse=True)[1].astype(np.int64)


def _check_duplicates(faces, face_sizes, loop_start, corner_verts):
    """Raise when two selected polygons use the same set of vertices."""
    width = int(face_sizes[faces].max())
    keys = np.full((len(faces), width + 1), -1, dtype=np.int64)
    keys[:, 0] = face_sizes[faces]
    sizes = face_sizes[faces]
    row = np.repeat(np.arange(len(faces)), sizes)
    col = np.arange(len(row)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    idx = np.repeat(loop_start[faces], sizes) + col
    keys[row, col + 1] = corner_verts[idx]
    keys[:, 1:] = -np.sort(-keys[:, 1:], axis=1)  # descending keeps the -1 padding last
    _, first, counts = np.unique(keys, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = np.flatnonzero(counts > 1)
        rows = np.flatnonzero((keys == keys[first[dup[0]]]).all(axis=1))
        raise MeshError(f"duplicate faces {faces[rows[0]]} and {faces[rows[1]]} use the same "
                        f"vertices ({int(counts[counts > 1].sum() - len(dup))} duplicates): "
                        "delete them (Merge by Distance)")


def _check_areas(positions, corner_verts, faces, face_sizes, loop_start, nxt, tris, tri_face):
    """Raise when a selected polygon has (numerically) zero area."""
    from ..solvers.methods import normalising_scale
    # measured on the mesh scaled by a power of two into range: areas of 1e200-sized faces
    # would overflow to inf (and read as zero area relative to an infinite edge)
    finite = np.isfinite(positions).all(axis=1)
    if finite.all():
        positions = positions * normalising_scale(positions)
    p = positions[corner_verts[tris]]
    tri_area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    poly_area = np.zeros(len(face_sizes))
    np.add.at(poly_area, tri_face, tri_area)
    sizes = face_sizes[faces]
    c = np.repeat(loop_start[faces], sizes) + (
        np.arange(sizes.sum()) - np.repeat(np.cumsum(sizes) - sizes, sizes))
    edge_len2 = np.sum((positions[corner_verts[nxt[c]]] - positions[corner_verts[c]]) ** 2, axis=1)
    longest2 = np.zeros(len(face_sizes))
    np.maximum.at(longest2, np.repeat(faces, sizes), edge_len2)
    degenerate = faces[poly_area[faces] <= _ZERO_AREA_RELATIVE * longest2[faces]]
    if len(degenerate):
        raise MeshError(f"face {degenerate[0]} has zero area ({len(degenerate)} such faces): "
                        "dissolve degenerate faces")
