"""UV pins of one island: the user's, the compiled pin constraints, and automatic ones.

Conformal energies are invariant under z -> a z + b (ch. 4.1), so two vertices are fixed.
Without user pins the farthest pair of *boundary* vertices is taken (double sweep): pinning
interior vertices, as Blender's bounding-box choice can, folds the map around them. The
distance is the shortest path along the edges for LSCM (`geodesic.edge_path_distance`:
Dijkstra, no factorization) and Euclidean for LinABF, whose flattened triangulation does not
depend on the pins (ch. 5.1.1) so a cheap choice does.
"""
from __future__ import annotations

import numpy as np

from .errors import MeshError
from .geodesic import edge_path_distance
from .mesh import row_norms


def island_pins(V, b, bc, rows):
    """The UV pins of one island, checked, with the pins of the compiled constraints merged
    in (shared by LSCM, LinABF and ARAP).

    V (n,3) the island's own vertices (no hole fans); b (k,) int or None, bc (k,2) or None;
    rows : `rows.IslandRows` or None. Returns (b (k',) int64 sorted unique, bc (k',2),
    warnings: the compiled constraints' notes for every method). Raises MeshError for
    malformed pins, ConstraintError (naming them) for pins that disagree.
    """
    n = len(V)
    b = np.zeros(0, dtype=np.int64) if b is None else np.asarray(b, dtype=np.int64).ravel()
    bc = np.zeros((0, 2)) if bc is None else np.asarray(bc, dtype=np.float64).reshape(-1, 2)
    if len(b) != len(bc):
        raise MeshError(f"{len(b)} pinned vertices but {len(bc)} pin positions")
    warnings = list(rows.warnings) if rows is not None else []
    fixed = rows.fixed if rows is not None else []
    if len(b) and (b.min() < 0 or b.max() >= n):
        bad = int(b[(b < 0) | (b >= n)][0])
        raise MeshError(f"UV pin on vertex {bad} is outside the island (vertices 0..{n - 1}): "
                        "pin vertices of this island only")
    if not np.isfinite(bc).all():
        bad = int(b[~np.isfinite(bc).all(axis=1)][0])
        raise MeshError(f"UV pin on vertex {bad} has position "
                        f"{tuple(map(float, bc[~np.isfinite(bc).all(axis=1)][0]))}: give it a "
                        "finite UV position")
    if len(b) == 0 and not fixed:
        return b, bc, warnings          # no pins: nothing to merge (the automatic pair)
    b, bc = _merge_pins(b, bc, fixed)
    b, first = np.unique(b, return_index=True)
    return b, bc[first], warnings


def _merge_pins(b, bc, fixed):
    """User pins plus pin constraints; the same vertex pinned to two different UVs is an
    error naming the vertex (ConstraintError naming the pin constraints involved, else
    UnwrapError); identical duplicates are one pin."""
    from .errors import ConstraintError, UnwrapError
    b2 = np.concatenate([b, [f.vertex for f in fixed]]).astype(np.int64)
    bc2 = np.vstack([bc] + ([np.array([f.uv for f in fixed], dtype=np.float64)] if fixed
                            else []))
    src = ["a UV pin"] * len(b) + [f"pin '{f.source}'" for f in fixed]
    order = np.argsort(b2, kind="stable")
    for p, q in zip(order[:-1], order[1:]):
        if b2[p] == b2[q] and not np.array_equal(bc2[p], bc2[q]):
            names = [f.source for f in fixed if f.vertex == b2[p]]
            message = (f"vertex {int(b2[p])} is pinned twice to different UVs: "
                       f"{src[p]} at {tuple(map(float, bc2[p]))} and {src[q]} at "
                       f"{tuple(map(float, bc2[q]))}; remove one pin or give both the same UV")
            if names:
                raise ConstraintError(message, names)
            raise UnwrapError(message)
    return b2, bc2


def geodesic_distance(geom, sources) -> np.ndarray:
    """(n,) distance along the surface from the vertices `sources`: the shortest path along
    the edges (`geodesic.edge_path_distance`). The heat method (`geodesic.heat_geodesic`,
    ch. 8.3) cost two factorizations and chose shorter pairs (its Neumann boundary
    underestimates distances along the boundary, and its far field underflows on fine
    meshes: README, "The conformal solver")."""
    return edge_path_distance(geom, sources)


def euclidean_distance(geom, sources) -> np.ndarray:
    """(n,) straight-line 3D distance from the vertex sources[0]."""
    return np.linalg.norm(geom.V - geom.V[int(np.ravel(sources)[0])], axis=1)


def farthest_boundary_pair(geom, distance=geodesic_distance) -> tuple[int, int, float]:
    """Two boundary vertices approximately farthest apart by `distance`.

    Double sweep: from the boundary vertex farthest (in space) from the area centroid, the
    boundary vertex a farthest from it in space; from a, the farthest boundary vertex b by
    `distance`. The first hop is in space because it only has to reach an extreme of the
    boundary: by edge paths it gave the same pairs on camelhead and lion, pairs 0.2-2.5 %
    longer on face.obj and its 10k-200k resamplings and 0.4 % shorter on halftunnel, for
    one shortest-path sweep instead of two. Geometry alone decides, so the choice does not
    depend on vertex order or on rigid motions of the input.

    Returns
    -------
    a, b : vertex indices; d : their distance.
    """
    bnd = geom.boundary_vertices
    # face centroids as sum/3 of contiguous corner arrays: what mean(V[F], axis=1) gives
    A, B, C = geom.corner_positions
    centroid = ((A + B + C) / 3 * geom.areas[:, None]).sum(0) / geom.areas.sum()
    Vb = geom.V.take(bnd, axis=0)
    # row_norms: np.linalg.norm(axis=1) bit for bit, without its wrapper's checks
    start = bnd[np.argmax(row_norms(Vb - centroid))]
    a = bnd[np.argmax(row_norms(Vb - geom.V[start]))]
    da = distance(geom, [a])
    b = bnd[np.argmax(da[bnd])]
    if a == b:
        raise MeshError("could not find two distinct boundary vertices to pin")
    return int(a), int(b), float(da[b])


def two_pins(geom, b, zc, distance, warnings):
    """At least two pins: none given, the farthest boundary pair (the second along +u at
    their distance); one given, the boundary vertex farthest from it, along +u at its
    distance (scale and rotation are otherwise free), with a warning.

    geom : MeshGeometry; b : (k,) int64 pins, zc : (k,) complex their UVs; distance :
    `geodesic_distance` or `euclidean_distance`. Returns (b, zc).

    Raises MeshError when every pin has the same UV.
    """
    if len(b) == 0:
        p, q, dist = farthest_boundary_pair(geom, distance)
        b, zc = np.array([p, q]), np.array([0.0, dist + 0j])
    elif len(b) == 1:
        d = distance(geom, b)
        bnd = geom.boundary_vertices
        c = int(bnd[np.argmax(d[bnd])])
        b, zc = np.array([b[0], c]), np.array([zc[0], zc[0] + d[c]])
        warnings.append("one UV pin given: a second pin was chosen on the boundary")
    if np.ptp(zc.real) == 0 and np.ptp(zc.imag) == 0:
        raise MeshError("all pinned vertices have the same UV position: move one pin")
    return b, zc
