"""A flip-free layout in which one interior chain lies on a straight segment (Tutte 1963,
Floater 2003), the start of the distortion refinement when the constrained ARAP map folds
around a long interior line (paper ch. 6.3's overlap prevention cannot unfold those: the
line's vertices are held).

Construction. Extend the chain at both ends by an edge path to the outer boundary; the
extended chain (the *cut*) splits the disc into two discs. Map the outer boundary onto a
circle and the cut onto one of its diameters, the chain's vertices at the positions the
constraint rows ask for; every other vertex is a convex combination of its neighbours with
Floater's mean-value weights of the 3D mesh. Each half is then a convex combination map of
a disc onto a convex domain (half of the circle), which Floater's theorem makes an
embedding: no triangle is flipped, provided no edge joins two cut vertices that are not
consecutive along the cut (such an edge would lie on the diameter, and its triangles would
be degenerate). The chain itself is checked for that; the extensions are chosen so (a
shortest path through vertices that touch no other cut vertex is induced, so it has no such
edge). The map is flip-free for any positive weights and extensions; the weights and the
extensions' shape decide how thin its thinnest triangles are (`_mean_value_weights`,
`_extension`, `_wedge_cost`: measured smallest det J on face-200k's bench line 1.5e-10
with uniform weights and hop-shortest extensions, 5.9e-4 now).

The layout satisfies every row of a single line (similar or exact) by construction; the
refinement (`refine.py`) then lowers its distortion without leaving the rows or folding.

Tried first and dropped: reaching the rows from the unconstrained flip-free map by
flip-free proxy steps (the infeasible-start step with the rows as equalities, and a penalty
homotopy SD + mu |C z - d|^2 with mu raised by decades). Straightening a chain that runs as
a U in the isometric map needs a deformation of the whole island; the Laplacian proxy puts
it next to the chain, so every step meets det J = 0 after a tiny fraction of its length
and the residual barely moves.
"""
from __future__ import annotations

import numpy as np

from .errors import MeshError
from .mesh import MeshGeometry


def _adjacency(geom: MeshGeometry):
    """(n,n) sparse symmetric vertex adjacency of the mesh's edges, each entry the edge's 3D
    length (floored at a tiny share of the mean, so a zero-length edge stays an edge)."""
    import scipy.sparse as sp
    E = geom.edges
    length = np.linalg.norm(geom.V[E[:, 1]] - geom.V[E[:, 0]], axis=1)
    length = np.maximum(length, 1e-12 * (float(length.mean()) if len(length) else 1.0))
    rows, cols = np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]]
    A = sp.coo_matrix((np.r_[length, length], (rows, cols)), shape=(geom.n, geom.n))
    return A.tocsr()


def _touching(A, vertices) -> np.ndarray:
    """(n,) bool: the vertices and their neighbours."""
    mask = np.zeros(A.shape[0], dtype=bool)
    mask[vertices] = True
    mask[A[np.asarray(vertices)].indices] = True
    return mask


def _extension(A, start: int, cut: np.ndarray, on_boundary: np.ndarray,
               cost: np.ndarray | None = None) -> np.ndarray:
    """Shortest path (q1, ..., p) from `start` (an end of the cut) to an outer-boundary vertex
    p, each edge costing its 3D length times `cost` of the vertex it enters: q1 a neighbour
    of `start` touching no other cut vertex, the rest touching no cut vertex at all (so the
    extended cut has no edge between non-consecutive vertices). By length rather than by
    hops: among the many hop-shortest paths the search takes any, and one that runs round
    the chain's end encloses a crushed pocket (measured on face-200k's bench line: smallest
    det J 1.5e-10 by hops, 2.7e-5 by length, both with uniform weights).
    Returns (k,) int64, empty if `start` is on the boundary. Raises MeshError when no such
    path exists.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra
    if on_boundary[start]:
        return np.zeros(0, dtype=np.int64)
    in_cut = np.zeros(A.shape[0], dtype=bool)
    in_cut[cut] = True
    touches = _touching(A, cut)
    others = in_cut.copy()
    others[start] = False
    first = A[start].indices
    first = np.array([q for q in first if not in_cut[q]
                      and not others[A[q].indices].any()], dtype=np.int64)
    allowed = ~touches
    allowed[first] = True
    if len(first) == 0:
        raise MeshError("no edge path from the line's end to the boundary avoids the line")
    # from `start` itself (only its edges to `first` are kept), so the first edge's length
    # counts as well
    allowed[start] = True
    keep = np.flatnonzero(allowed)
    index = np.full(A.shape[0], -1)
    index[keep] = np.arange(len(keep))
    G = A[keep][:, keep].tocsr()
    if cost is not None:
        G = G.multiply(cost[keep][None, :])                   # entering v costs cost[v]
    dist, pred = dijkstra(sp.csr_matrix(G), directed=True, indices=index[start],
                          return_predecessors=True)
    hit = np.flatnonzero(on_boundary[keep] & np.isfinite(dist))
    if len(hit) == 0:
        raise MeshError("no edge path from the line's end to the boundary avoids the line")
    v = int(hit[np.argmin(dist[hit])])
    out = [v]
    while pred[v] >= 0:
        v = int(pred[v])
        out.append(v)
    return keep[np.array(out[::-1][1:], dtype=np.int64)]


# `_away_cost`: vertices closer than this share of the chain's edge count (in hops) to the
# chain's far part cost `_AWAY_PENALTY` times their edges' lengths
_AWAY_SHARE = 0.25
_AWAY_PENALTY = 100.0


def _away_cost(A, path: np.ndarray, start: int) -> np.ndarray:
    """(n,) cost of entering each vertex on the extension from the chain's end `start`:
    1, or `_AWAY_PENALTY` within D = max(2, `_AWAY_SHARE` x edges) hops of the chain's
    vertices more than D edges from `start`. A shortest path to the nearest boundary
    can turn back along the chain; the strip between the two then lies on both sides of
    the diameter's end in the Tutte map, and its triangles are crushed flat (measured:
    camelhead with the middle third of its interior chain, smallest det J 2.6e-10)."""
    from scipy.sparse.csgraph import dijkstra
    path = np.asarray(path)
    D = max(2, int(_AWAY_SHARE * (len(path) - 1)))
    k = int(np.flatnonzero(path == start)[0])
    far = path[np.abs(np.arange(len(path)) - k) > D]
    cost = np.ones(A.shape[0])
    if len(far):
        near = dijkstra(A, unweighted=True, indices=far, min_only=True, limit=D)
        cost[np.isfinite(near)] = _AWAY_PENALTY
    return cost


# `_wedge_cost`: the band (in hops) about the cut in which an extension must not come closer
# to the cut's other vertices than to its own start
_WEDGE_HOPS = 3


def _wedge_cost(A, cut: np.ndarray, start: int, cost: np.ndarray | None) -> np.ndarray:
    """(n,) cost of entering each vertex on the extension from `start`: `cost` (1 if None),
    raised to `_AWAY_PENALTY` where a vertex lies within `_WEDGE_HOPS` hops of the cut's
    other vertices and closer to them than to `start`. A shortest path that curls back
    towards the cut encloses a pocket whose only way out is a gap of a hop or two between
    cut vertices; the convex combination map puts both sides of the gap on the diameter,
    so the pocket is crushed onto it (README, ARAP: the smallest det J with and without
    this cost)."""
    from scipy.sparse.csgraph import dijkstra
    cut = np.asarray(cut)
    others = cut[cut != start]
    out = np.ones(A.shape[0]) if cost is None else cost.copy()
    if len(others) == 0:
        return out
    near = dijkstra(A, unweighted=True, indices=others, min_only=True, limit=_WEDGE_HOPS)
    own = dijkstra(A, unweighted=True, indices=[start], min_only=True,
                   limit=_WEDGE_HOPS + 1)
    out[np.isfinite(near) & (near < own)] = max(_AWAY_PENALTY, out.max())
    return out


# The plain extensions are tried only when the avoiding ones' thinnest triangle has det J
# below this share of the layout's mean (its UV over 3D area): the second choice costs a
# second LU factorization of the whole disc and wins only when the first is thin (measured,
# smallest det J avoiding / plain: lion 8.0e-4 / 9.9e-5, camelhead's 33-edge line
# 8.6e-4 / 5.0e-5, its 98-edge chain 2.3e-3 / 1.2e-5, face-50k 1.8e-3 / 1.4e-3, face-200k
# 1.1e-6 / 5.9e-4)
_WIDE_ENOUGH = 1e-4


def _chain_is_induced(A, cut: np.ndarray) -> bool:
    """True when the only edges among the cut's vertices join consecutive ones."""
    sub = A[cut][:, cut].tocoo()
    return bool((np.abs(sub.row - sub.col) == 1).all())


def slit_embedding(geom: MeshGeometry, path: np.ndarray, along: np.ndarray) -> np.ndarray:
    """Flip-free layout of a disc with the chain `path` on the real axis at `along`.

    Parameters
    ----------
    geom : MeshGeometry of a disc (holes already filled: one boundary loop).
    path : (k,) int vertex chain (an edge path, k >= 2), interior except maybe its ends.
    along : (k,) float strictly increasing positions of the chain's vertices on the real
        axis (arc lengths for an exact line).

    Returns
    -------
    (n,) complex layout, orientation preserving, with z[path] = along exactly. The outer
    boundary lies on a circle about the chain's midpoint whose diameter holds the chain and
    its two extensions (section "Construction" above).

    Raises
    ------
    MeshError when the chain has an edge between non-consecutive vertices (a shortcut: its
    triangles would be degenerate on the line), touches the boundary between its ends, or
    cannot be extended to the boundary at both ends without touching itself.
    """
    path = np.asarray(path, dtype=np.int64)
    along = np.asarray(along, dtype=np.float64)
    loops = geom.boundary_loops
    if len(loops) != 1:
        raise MeshError("slit embedding needs a disc with one boundary loop")
    loop = loops[0]
    on_boundary = np.zeros(geom.n, dtype=bool)
    on_boundary[loop] = True
    if on_boundary[path[1:-1]].any():
        raise MeshError("the line touches the boundary between its ends")
    A = _adjacency(geom)
    if not _chain_is_induced(A, path):
        raise MeshError("an edge joins two vertices of the line that are not consecutive")
    best, best_det, error = None, 0.0, None
    from .substitution import vertex_order
    order = vertex_order(A.tocsc())     # one fill-reducing order for both choices' systems
    # two choices of extension (`_away_cost`, and plain shortest paths): the layout
    # kept is the flip-free one whose thinnest triangle is widest (smallest det J largest).
    # On face-200k's bench line the avoiding paths give the thinner layout (smallest det J
    # 1.5e-6 against the plain ones' 5.9e-4; by hops the avoiding head went round the
    # line's end and collapsed a region onto the diameter); plain hop paths crushed
    # camelhead's 33-edge line. The plain ones are tried only when the avoiding ones'
    # layout is thin (`_WIDE_ENOUGH`).
    for away in (True, False):
        try:
            head = _extension(A, int(path[0]), path, on_boundary, _wedge_cost(
                A, path, int(path[0]), _away_cost(A, path, int(path[0])) if away else None))
            tail = _extension(A, int(path[-1]), np.r_[head, path], on_boundary, _wedge_cost(
                A, np.r_[head, path], int(path[-1]),
                _away_cost(A, path, int(path[-1])) if away else None))
        except MeshError as exc:
            error = exc
            continue
        cut = np.r_[head[::-1], path, tail]
        if not _chain_is_induced(A, cut):
            error = MeshError("the line's extensions to the boundary touch each other")
            continue
        z = _tutte_with_cut(geom, loop, cut, _cut_positions(geom.V, head, tail, along),
                            order)
        a, b = geom.complex_derivatives(z)
        det = np.abs(a) ** 2 - np.abs(b) ** 2
        if det.min() > best_det:
            best, best_det = z, float(det.min())
        if away and best_det >= _WIDE_ENOUGH * float(
                (det * geom.areas).sum() / geom.areas.sum()):
            break
    if best is None:
        raise error if error is not None else MeshError(
            "the slit embedding flips (its extensions to the boundary cross)")
    return best


def _cut_positions(V, head, tail, along):
    """(len(cut),) positions on the diameter [-R, R]: the chain at `along` (recentred), the
    extensions spaced by their 3D edge lengths out to the circle. R leaves each extension at
    least its own 3D length, so its triangles are not crushed against the chain's ends."""
    along = along - 0.5 * (along[0] + along[-1])

    def arc(vs):
        return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(V[vs], axis=0), axis=1))]
    half = 0.5 * (along[-1] - along[0])
    # head runs from the boundary to the chain's first vertex (exclusive)
    lh = arc(head) if len(head) else np.zeros(0)
    lt = arc(tail) if len(tail) else np.zeros(0)
    reach = max(lh[-1] if len(lh) else 0.0, lt[-1] if len(lt) else 0.0)
    step = float(np.abs(np.diff(along)).min())
    R = half + max(reach, step * max(len(head), len(tail), 1))
    pos = [along]
    if len(head):
        # head[0] next to the chain, head[-1] on the boundary at -R
        t = (np.arange(1, len(head) + 1)) / len(head)
        pos.insert(0, (along[0] + t * (-R - along[0]))[::-1])
    if len(tail):
        t = (np.arange(1, len(tail) + 1)) / len(tail)
        pos.append(along[-1] + t * (R - along[-1]))
    return np.concatenate(pos), R


def _tutte_with_cut(geom, loop, cut, positions, order=None):
    """Floater map (mean-value weights, `_mean_value_weights`) with the boundary on a circle
    and `cut` on its diameter. order : (n,) int a fill-reducing order of the mesh's
    vertices (restricted to the free ones for the LU), or None (SuperLU's own)."""
    import scipy.sparse as sp
    from .linalg import factor_general
    x, R = positions
    ends = (int(cut[0]), int(cut[-1]))
    z = np.zeros(geom.n, dtype=np.complex128)
    fixed = np.zeros(geom.n, dtype=bool)
    # the loop runs counter-clockwise (surface on its left): from the cut's first end at
    # angle pi through the lower half to the other end at angle 2 pi, then back above
    start = int(np.flatnonzero(loop == ends[0])[0])
    loop = np.roll(loop, -start)
    mid = int(np.flatnonzero(loop == ends[1])[0])
    closed = np.r_[loop, loop[0]]
    step = np.linalg.norm(np.diff(geom.V[closed], axis=0), axis=1)
    for lo, hi, a0, a1 in ((0, mid, np.pi, 2 * np.pi), (mid, len(loop), 0.0, np.pi)):
        s = np.r_[0.0, np.cumsum(step[lo:hi])]
        vs = closed[lo:hi + 1]
        z[vs] = R * np.exp(1j * (a0 + (a1 - a0) * s / s[-1]))
        fixed[vs] = True
    z[cut] = x
    fixed[cut] = True
    W = _mean_value_weights(geom)
    Lg = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    free = np.flatnonzero(~fixed)
    fix = np.flatnonzero(fixed)
    within = None
    if order is not None:
        rank = np.empty(geom.n, dtype=np.int64)
        rank[order] = np.arange(geom.n)
        within = np.argsort(rank[free], kind="stable")
    factor = factor_general(Lg[free][:, free].tocsc(), ordering=within)
    z[free] = factor.solve(-(Lg[free][:, fix] @ z[fix]))
    return z


def _mean_value_weights(geom) -> "sp.csr_matrix":
    """(n,n) sparse non-symmetric Floater mean-value weights of the 3D mesh (Floater 2003,
    "Mean value coordinates"): w_ij = (tan(a/2) + tan(b/2)) / |x_j - x_i| over the angles a,
    b at vertex i of the two faces on edge ij. All positive (angles below pi), so the
    convex-combination theorem holds as for uniform weights, but they follow the mesh's
    density and shape where uniform ones shrink dense regions (README, ARAP: the smallest
    det J before and after). The matrix is not symmetric, so it is factored by LU
    (`factor_general`)."""
    import scipy.sparse as sp
    F, V = geom.F, geom.V
    half = np.tan(0.5 * np.nan_to_num(geom.angles, nan=0.0))       # (m,3) at each corner
    rows, cols, vals = [], [], []
    for k in range(3):
        i = F[:, k]
        for j in (F[:, (k + 1) % 3], F[:, (k + 2) % 3]):
            length = np.linalg.norm(V[j] - V[i], axis=1)
            rows.append(i)
            cols.append(j)
            vals.append(half[:, k] / np.maximum(length, 1e-300))
    vals = np.concatenate(vals)
    # degenerate faces (zero angles or lengths) must not leave a vertex without weight
    # or give an infinite one: floor every weight at a tiny share of the median
    good = np.isfinite(vals) & (vals > 0)
    floor = 1e-9 * float(np.median(vals[good])) if good.any() else 1.0
    vals = np.where(good, np.maximum(vals, floor), floor)
    W = sp.coo_matrix((vals, (np.concatenate(rows), np.concatenate(cols))),
                      shape=(geom.n, geom.n))
    return W.tocsr()
