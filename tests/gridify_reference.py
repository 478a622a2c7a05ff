"""The Python-loop Gridify line builder (`constraints.presets.grid_lines` before its hot loops
were vectorised), kept as the oracle its numpy version must match exactly
(tests/test_gridify_vectorised.py) and as the "before" of benchmarks/gridify_bench.py."""
from __future__ import annotations

from collections import deque

import numpy as np

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.constraints.presets import POLE_RINGS, _drop_junctions, _quad_edges, _ring
from constrained_unwrap.solvers.errors import ConstraintError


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


def reference_poles(face_sizes, corner_verts, face_mask) -> frozenset:
    """Interior vertices of the selection surrounded by quads only, not four of them (poles):
    a line ends there instead of turning through it."""
    from constrained_unwrap.constraints.rectangle import boundary_halfedges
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


def reference_grid_lines(face_sizes, corner_verts, face_mask, corner_uv=None,
               name: str = "Grid") -> tuple[list[Constraint], list[str]]:
    """`constraints.presets.grid_lines` as it was, loop by loop (same arguments, same
    returns)."""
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
    stop = reference_poles(face_sizes, corner_verts, face_mask)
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
