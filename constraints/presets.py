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

import numpy as np

from ..solvers.errors import ConstraintError
from .model import Constraint


def _quad_edges(face_sizes, corner_verts, quads):
    """(nq,4,2) vertex pairs of the quads' edges k = (corner k, corner k+1)."""
    start = np.cumsum(face_sizes) - face_sizes
    c = start[quads][:, None] + np.arange(4)
    v = np.asarray(corner_verts, dtype=np.int64)[c]
    return np.stack([v, np.roll(v, -1, axis=1)], axis=2)


def _edge_quads(edge_id, n_edges):
    """CSR of the quads of every edge: (quads, offsets, counts); each edge's quads ascending
    (a quad holding an edge twice is listed twice)."""
    flat = edge_id.ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n_edges)
    return order // 4, np.cumsum(counts) - counts, counts


def _families(edge_id, n_edges, seed_family):
    """Direction family (0 = U, 1 = V, -1 none) of every quad edge, propagated across shared
    edges breadth-first: in a quad, opposite edges share a family and adjacent edges differ.
    An edge reached with both families (around an odd-valence pole or a triangle) gets -1.

    edge_id : (nq,4) int edge index of each quad edge; seed_family(q) -> family of edge 0 of
    the first quad of a connected component.

    Each quad takes the families it is entered with from the quad that reaches it first in
    a breadth-first search from the lowest quad of its component (neighbours taken edge by
    edge from the entry edge, then by quad index); an edge keeps a family only when every
    quad around it agrees. The search runs one level at a time on arrays: within a level,
    the quads found are ordered by where they first appear in the level's neighbour list,
    which is the order a queue would visit them in.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    nq = len(edge_id)
    quad_of, offset, count = _edge_quads(edge_id, n_edges)
    rows = np.repeat(np.arange(nq), 4)
    graph = coo_matrix((np.ones(4 * nq), (rows, nq + edge_id.ravel())),
                       shape=(nq + n_edges,) * 2)
    label = connected_components(graph, directed=False)[1][:nq]
    roots = np.sort(np.unique(label, return_index=True)[1])
    entry_k = np.zeros(nq, dtype=np.int64)             # local edge the quad is entered by
    entry_f = np.zeros(nq, dtype=np.int64)             # family of that edge
    entry_f[roots] = [seed_family(int(q)) for q in roots]
    seen = np.zeros(nq, dtype=bool)
    seen[roots] = True
    frontier, step = roots, np.arange(4)
    while len(frontier):
        e = edge_id[frontier[:, None], (entry_k[frontier][:, None] + step) % 4].ravel()
        want = (entry_f[frontier][:, None] ^ (step & 1)).ravel()
        n = count[e]
        at = np.repeat(np.arange(len(e)), n)
        r = quad_of[offset[e][at] + np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)]
        fresh = ~seen[r]
        r, at = r[fresh], at[fresh]
        first = np.sort(np.unique(r, return_index=True)[1])
        frontier, at = r[first], at[first]
        entry_k[frontier] = np.argmax(edge_id[frontier] == e[at][:, None], axis=1)
        entry_f[frontier] = want[at]
        seen[frontier] = True
    wants = ((entry_f ^ (entry_k & 1))[:, None] ^ (step & 1)).ravel()
    lo = np.full(n_edges, 2, dtype=np.int64)
    hi = np.full(n_edges, -1, dtype=np.int64)
    np.minimum.at(lo, edge_id.ravel(), wants)
    np.maximum.at(hi, edge_id.ravel(), wants)
    return np.where(lo == hi, lo, -1)


def _paths(pairs: np.ndarray, stop=frozenset()) -> tuple[list[np.ndarray], int]:
    """Maximal paths of an edge set through vertices of degree 2 that are not in `stop`.
    Returns (paths as (k,) vertex arrays, number of closed loops left out).

    The edge set is cut at every vertex of another degree or in `stop` (one copy of it per
    edge there); each piece is a path or a closed loop. A path runs from the end that comes
    first in `pairs` (row by row); a piece that starts and ends at the same vertex (a lasso)
    starts along its lower-numbered edge and leaves its closing edge free.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, dijkstra
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        return [], 0
    ne, n = len(pairs), int(pairs.max()) + 1
    stops = np.fromiter((v for v in stop if 0 <= v < n), dtype=np.int64)
    cut = np.bincount(pairs.ravel(), minlength=n) != 2
    cut[stops] = True
    is_cut = cut[pairs]                                          # (ne,2) ends at a cut
    node = np.where(is_cut, n + np.arange(2 * ne).reshape(ne, 2), pairs)
    graph = coo_matrix((np.ones(ne), (node[:, 0], node[:, 1])), shape=(n + 2 * ne,) * 2)
    label = connected_components(graph, directed=False)[1]
    piece = label[node[:, 0]]                                    # (ne,) piece of each edge
    ends = np.flatnonzero(is_cut.ravel())                        # cut incidences
    loops = len(np.setdiff1d(np.unique(piece), piece[ends // 2]))
    if len(ends) == 0:
        return [], loops
    values, rank = np.unique(pairs.ravel(), return_index=True)
    first_seen = np.zeros(n, dtype=np.int64)
    first_seen[values] = rank
    # per piece, its two end incidences ordered by (vertex first seen, edge index)
    order = np.lexsort((ends // 2, first_seen[pairs.ravel()[ends]], piece[ends // 2]))
    ends = ends[order]
    starts, finishes = ends[0::2], ends[1::2]
    dist = dijkstra(graph, directed=False, unweighted=True, min_only=True,
                    indices=n + starts)
    copy_of = np.concatenate([np.arange(n), pairs.ravel()])      # node -> mesh vertex
    members = np.unique(node[np.isin(piece, piece[starts // 2])])
    members = members[np.lexsort((dist[members], label[members]))]
    bounds = np.flatnonzero(np.diff(label[members])) + 1
    lasso = pairs.ravel()[starts] == pairs.ravel()[finishes]
    out = []
    for chain, closes in zip(np.split(members, bounds), lasso[np.argsort(piece[starts // 2])]):
        out.append(copy_of[chain[:-1] if closes else chain])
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


def _edge_keys(edges: np.ndarray) -> np.ndarray:
    """(h,) int64 one key per undirected edge (h,2): low * n + high, so sorting the keys sorts
    the edges by (low, high) vertex, as a row-wise unique would."""
    lo, hi = edges.min(axis=1), edges.max(axis=1)
    return lo * (int(edges.max(initial=0)) + 1) + hi


def _boundary_edges(face_sizes, corner_verts, corner_mask) -> np.ndarray:
    """(h,2) the edges of the masked corners' polygons (corner -> next corner of its
    polygon) that belong to one of those polygons only (the selection's boundary)."""
    start = np.cumsum(face_sizes) - face_sizes
    corner = np.arange(len(corner_verts))
    face = np.repeat(np.arange(len(face_sizes)), face_sizes)
    nxt = np.where(corner + 1 == start[face] + face_sizes[face], start[face], corner + 1)
    edges = np.column_stack([corner_verts[corner], corner_verts[nxt]])[corner_mask]
    _, inverse, counts = np.unique(_edge_keys(edges), return_inverse=True, return_counts=True)
    return edges[counts[inverse] == 1]


def poles(face_sizes, corner_verts, face_mask) -> frozenset:
    """Interior vertices of the selection surrounded by quads only, not four of them (poles):
    a line ends there instead of turning through it."""
    mask = np.asarray(face_mask, dtype=bool)
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    cv = np.asarray(corner_verts, dtype=np.int64)
    corner_face = np.repeat(np.arange(len(face_sizes)), face_sizes)
    sel = mask[corner_face]
    quad = (face_sizes == 4)[corner_face]
    n = int(cv.max()) + 1
    n_quads = np.bincount(cv[sel & quad], minlength=n)
    n_other = np.bincount(cv[sel & ~quad], minlength=n)
    border = np.zeros(n, dtype=bool)
    border[_boundary_edges(face_sizes, cv, sel).ravel()] = True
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
    flat = pairs.reshape(-1, 2)
    keys, first, inverse = np.unique(_edge_keys(flat), return_index=True, return_inverse=True)
    uniq = np.sort(flat[first], axis=1)                # rows in (low, high) vertex order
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
