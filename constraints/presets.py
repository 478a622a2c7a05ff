"""Constraint sets for everyday UV jobs, built from mesh topology (pure numpy).

`grid_lines` (Gridify): the edge loops of the selected quads become straight lines locked
alternately to U and V (paper ch. 3, a line with a fixed direction, reduced to the rows of
ch. 4.2); the faces between them are left to the solver's distortion energy (ARAP keeps the
quads' lengths, ch. 6). Triangles, n-gons and the edges around poles carry no line.

`boundary_loop` (Rectify): the one boundary loop of a selection, which
`constraints.rectangle.split_rectangle` splits into the four sides of an axis-aligned
rectangle (ch. 8.4).

All indices are mesh-level (mesh vertex and polygon indices), as `constraints.chains.resolve`
expects.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from ..solvers.errors import ConstraintError
from .model import Constraint


def _quad_edges(face_sizes, corner_verts, quads):
    """(nq,4,2) vertex pairs of the quads' edges k = (corner k, corner k+1)."""
    start = np.cumsum(face_sizes) - face_sizes
    c = start[quads][:, None] + np.arange(4)
    v = np.asarray(corner_verts, dtype=np.int64)[c]
    return np.stack([v, np.roll(v, -1, axis=1)], axis=2)


def _families(edge_id, n_edges, seed_family):
    """Direction family (0 = U, 1 = V, -1 none) of every quad edge, propagated across shared
    edges breadth-first: in a quad, opposite edges share a family and adjacent edges differ.
    An edge reached with both families (around an odd-valence pole or a triangle) gets -1.

    edge_id : (nq,4) int edge index of each quad edge; seed_family(q) -> family of edge 0 of
    the first quad of a connected component.
    """
    nq = len(edge_id)
    fam = np.full(n_edges, -1, dtype=np.int64)
    clash = np.zeros(n_edges, dtype=bool)
    quads_of = [[] for _ in range(n_edges)]
    for q in range(nq):
        for e in edge_id[q]:
            quads_of[e].append(q)
    seen = np.zeros(nq, dtype=bool)
    for root in range(nq):
        if seen[root]:
            continue
        seen[root] = True
        todo = deque([(root, 0, seed_family(root))])
        while todo:
            q, k, f = todo.popleft()
            for j in range(4):
                e = edge_id[q, (k + j) % 4]
                want = f if j % 2 == 0 else 1 - f
                if fam[e] == -1 and not clash[e]:
                    fam[e] = want
                elif fam[e] != want:
                    clash[e] = True
                for r in quads_of[e]:
                    if not seen[r]:
                        seen[r] = True
                        todo.append((r, int(np.flatnonzero(edge_id[r] == e)[0]), want))
    fam[clash] = -1
    return fam


def _paths(pairs: np.ndarray, stop=frozenset()) -> tuple[list[np.ndarray], int]:
    """Maximal paths of an edge set through vertices of degree 2 that are not in `stop`.
    Returns (paths as (k,) vertex arrays, number of closed loops left out)."""
    adj: dict[int, list[int]] = {}
    for i, (a, b) in enumerate(pairs.tolist()):
        adj.setdefault(a, []).append(i)
        adj.setdefault(b, []).append(i)
    used = np.zeros(len(pairs), dtype=bool)
    out = []

    def walk(v, e):
        path, on = [v], {v}
        while True:
            used[e] = True
            a, b = pairs[e]
            v = int(b if a == v else a)
            if v in on:                 # a lasso closing on itself: its last edge stays free
                return np.array(path, dtype=np.int64)
            path.append(v)
            on.add(v)
            nxt = [x for x in adj[v] if not used[x]]
            if len(adj[v]) != 2 or v in stop or not nxt:
                return np.array(path, dtype=np.int64)
            e = nxt[0]

    for v, es in adj.items():
        if len(es) != 2 or v in stop:
            for e in es:
                if not used[e]:
                    out.append(walk(v, e))
    loops = 0
    for e in range(len(pairs)):
        if not used[e]:
            walk(int(pairs[e][0]), e)
            loops += 1
    return out, loops


# Rings of quads around a pole whose edges carry no line.
POLE_RINGS = 1


def _ring(pairs: np.ndarray, seeds, rings: int) -> np.ndarray:
    """(k,) int the vertices of the quads within `rings` quad rings of the `seeds`."""
    grow = np.fromiter(seeds, dtype=np.int64)
    quad_verts = pairs[:, :, 0]                                     # (nq,4)
    for _ in range(rings):
        grow = np.unique(quad_verts[np.isin(quad_verts, grow).any(axis=1)])
    return grow


def _drop_junctions(pairs: np.ndarray) -> np.ndarray:
    """The edges of one family without those at a vertex where more than two of them meet
    (two grid columns merging at a collapsed edge: locking both would squash the quads
    between them to zero width)."""
    if len(pairs) == 0:
        return pairs
    degree = np.bincount(pairs.ravel())
    return pairs[(degree[pairs] <= 2).all(axis=1)]


def poles(face_sizes, corner_verts, face_mask) -> frozenset:
    """Interior vertices of the selection surrounded by quads only, not four of them (poles):
    a line ends there instead of turning through it."""
    from .rectangle import boundary_halfedges
    mask = np.asarray(face_mask, dtype=bool)
    cv = np.asarray(corner_verts, dtype=np.int64)
    corner_face = np.repeat(np.arange(len(face_sizes)), face_sizes)
    sel = mask[corner_face]
    quad = (face_sizes == 4)[corner_face]
    n = int(cv.max()) + 1
    n_quads = np.bincount(cv[sel & quad], minlength=n)
    n_other = np.bincount(cv[sel & ~quad], minlength=n)
    start = np.cumsum(face_sizes) - face_sizes
    he = boundary_halfedges(face_sizes[mask], np.concatenate(
        [cv[a:a + k] for a, k in zip(start[mask], face_sizes[mask])]))
    border = np.zeros(n, dtype=bool)
    border[he.ravel()] = True
    return frozenset(np.flatnonzero((n_quads > 0) & (n_quads != 4) & (n_other == 0)
                                    & ~border).tolist())


def grid_lines(face_sizes, corner_verts, face_mask, corner_uv=None,
               name: str = "Grid") -> tuple[list[Constraint], list[str]]:
    """Straight lines along U and V through the edge loops of the selected quads.

    Parameters
    ----------
    face_sizes : (P,) int corners per polygon (corners stored polygon after polygon)
    corner_verts : (L,) int mesh vertex of every corner
    face_mask : (P,) bool the selected polygons
    corner_uv : (L,2) float current UV of every corner, or None: the first edge of the first
        quad of each connected piece is U when its current UV runs more along U than V (so
        lines keep the layout's orientation); without UVs it is U
    name : prefix of the lines' names ("Grid U3", "Grid V0", ...)

    Returns
    -------
    lines : mesh-level line constraints, `vertices` ordered, direction "U" or "V"
    notes : what was left free (closed loops)

    Raises ConstraintError when no quad is selected.
    """
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    quads = np.flatnonzero(np.asarray(face_mask, dtype=bool) & (face_sizes == 4))
    if len(quads) == 0:
        raise ConstraintError("gridify: no quads in the selection: select faces that include "
                              "quads (triangles and n-gons alone have no edge loops)")
    pairs = _quad_edges(face_sizes, corner_verts, quads)            # (nq,4,2)
    key = np.sort(pairs.reshape(-1, 2), axis=1)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    edge_id = inverse.reshape(len(quads), 4)

    first = (np.cumsum(face_sizes) - face_sizes)[quads]

    def seed(q):
        if corner_uv is None:
            return 0
        d = np.abs(np.asarray(corner_uv[first[q] + 1], dtype=np.float64)
                   - np.asarray(corner_uv[first[q]], dtype=np.float64))
        return 0 if d[0] >= d[1] else 1

    fam = _families(edge_id, len(uniq), seed)
    stop = poles(face_sizes, corner_verts, face_mask)
    # edges of the quads around a pole stay free: the quads there cannot all be rectangles
    # (n right angles do not fill 2 pi unless n = 4), locking them forces flips
    near = _ring(pairs, stop, POLE_RINGS)
    fam[np.isin(uniq, near).any(axis=1)] = -1
    lines, notes = [], []
    for f, axis in ((0, "U"), (1, "V")):
        paths, loops = _paths(_drop_junctions(uniq[fam == f]), stop)
        # a line needs three vertices (validate); a single edge between poles stays free
        paths = sorted((p for p in paths if len(p) >= 3), key=lambda p: (-len(p), p.tolist()))
        for k, p in enumerate(paths):
            lines.append(Constraint(type="line", name=f"{name} {axis}{k}", vertices=p,
                                    direction=axis))
        if loops:
            notes.append(f"{loops} closed {axis} loop{'s' if loops > 1 else ''} left free "
                         "(a closed loop cannot be one straight line)")
    return lines, notes


def boundary_loop(face_sizes, corner_verts, face_mask) -> np.ndarray:
    """(k,) int the one boundary loop of the selected polygons, in polygon orientation.
    Raises ConstraintError when the selection's boundary is not one loop."""
    from .rectangle import boundary_halfedges
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    cv = np.asarray(corner_verts, dtype=np.int64)
    start = np.cumsum(face_sizes) - face_sizes
    mask = np.asarray(face_mask, dtype=bool)
    sel_corners = np.concatenate([cv[a:a + n] for a, n in zip(start[mask], face_sizes[mask])])
    he = boundary_halfedges(face_sizes[mask], sel_corners)
    if len(he) == 0:
        raise ConstraintError("rectify: the selection has no boundary (a closed surface): "
                              "mark seams and select one island")
    nxt = dict(zip(he[:, 0].tolist(), he[:, 1].tolist()))
    if len(nxt) != len(he):
        raise ConstraintError("rectify: the selection's boundary touches itself at a vertex")
    loop = [int(he[0, 0])]
    while nxt[loop[-1]] != loop[0]:
        loop.append(nxt[loop[-1]])
        if len(loop) > len(he):
            break
    if len(loop) != len(he):
        raise ConstraintError(f"rectify: the selection's boundary is {len(he)} edges in more "
                              "than one loop: select one island without holes")
    return np.array(loop, dtype=np.int64)
