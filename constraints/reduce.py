"""Reduce high-level constraints to low-level relations (paper ch. 3), pure numpy.

Every high-level constraint of one island (island-vertex paths from `constraints.chains`)
becomes rows of two kinds, both linear in the complex UV z = u + iv (paper ch. 4.2):

- `EdgeRelation` "edge (k,l) equals edge (i,j) rotated by angle and scaled by scale";
- `SimilarTriangle` "triangle f maps onto its flat target by a similarity"
  (Cauchy-Riemann row sum_k z_k e_k = 0, e_k the target edge opposite corner k).

The targets are always exactly realisable in the plane (a straight polyline, a cyclic
polygon, the projection of a curve or region onto its best-fit plane, a rectangle with
averaged opposite sides), so hard rows of one constraint are consistent by construction;
rows may be linearly dependent (a closed loop's last two relations follow from the others),
which the solver accepts.

Orientation. UV layouts are counter-clockwise where the surface is (faces keep their
orientation), so a loop turns left when the region it encloses lies on its left in the
surface. `loop_orientation` decides that topologically; planar fits orient their normal
along the surface normal of the faces they touch.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..solvers.errors import ConstraintError
from ..solvers.planar import cyclic_polygon, face_normals, plane_fit, project  # noqa: F401
from .model import (RECTANGLE_SIDES, Constraint, EdgeRelation, FixedVertex,
                    SimilarTriangle)
from .rectangle import is_multi_chain, rectangle_frame
from .validate import validate_constraints

# Above this relative distance from the best-fit plane a kept shape or region gets a warning:
# 0.1 % of its size is about one texel on a 1k texture for an island filling the tile.
PLANARITY_WARNING = 1e-3

_DIRECTION_ANGLE = {"U": 0.0, "V": np.pi / 2}


@dataclass
class Reduction:
    """Low-level rows of one island's constraints plus what residuals and the solver need.

    relations : EdgeRelation rows
    triangles : SimilarTriangle rows
    fixed : FixedVertex rows (pins)
    flippable : indices into `relations` whose angle is only defined modulo pi (relations
        between two undirected lines); the solver picks angle or angle + pi, whichever is
        closer to the unconstrained layout
    locks : (name, i, j, theta) per line locked to a direction (and axis-aligned rectangle
        bottom): edge (i,j) must point along theta modulo pi after the final rotation
    collinear : (name, path (k,) island vertices, theta or None) per *hard* line: its
        vertices lie on one straight line of direction theta (None: the solver chooses),
        with the positions along it free. These rows are real-linear, not complex-linear:
        fixing every edge's length ratio instead (the turning-angle-0 relations of ch. 3)
        forces lengths a conformal map wants to change and folds triangles next to long
        curved chains (measured on camelhead, a 98-edge chain: 2777 flips against 0)
    links : (name, line a, line b, angle) per hard angle between two hard lines: line b's
        direction is line a's rotated by angle (modulo pi: lines are undirected)
    targets : name -> (k,) complex flat target of a keep_shape chain (its projected vertices)
    planarity : name -> max distance to the best-fit plane / size (keep_shape, keep_region)
    warnings : messages for the report
    """
    relations: list[EdgeRelation] = field(default_factory=list)
    triangles: list[SimilarTriangle] = field(default_factory=list)
    fixed: list[FixedVertex] = field(default_factory=list)
    flippable: list[int] = field(default_factory=list)
    locks: list[tuple] = field(default_factory=list)
    collinear: list[tuple] = field(default_factory=list)
    links: list[tuple] = field(default_factory=list)
    targets: dict = field(default_factory=dict)
    planarity: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------- geometry
def loop_orientation(V, F, loop, geom=None) -> int:
    """+1 if a loop, in its vertex order, encloses the region on its left in the surface.

    A simple loop on a disc with holes (genus 0) splits the surface in two sides; the
    *enclosed* one is the side the loop bounds in the layout, the other reaches the outer
    boundary (the longest boundary loop in 3D, the one the solvers keep outside) or, for a
    loop along the outer boundary, is empty. Faces keep their orientation in UV, so the
    loop turns counter-clockwise in the layout exactly when the result is +1 (paper ch. 3:
    the conjugate angles of inner loops are the -1 case). Cases, each in both directions:
    the outer boundary (+1 with the surface on its left), a hole's boundary (+1 with the
    hole on its left), an interior loop (+1 with the side away from the outer boundary on
    its left).

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int the island
    loop : (k,) int island vertices of a simple closed edge loop, first not repeated
    geom : the island's `solvers.mesh.MeshGeometry` if already built (else built here)

    Returns
    -------
    +1 or -1
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from ..solvers.mesh import MeshGeometry
    geom = MeshGeometry(V, F) if geom is None else geom
    loop = np.asarray(loop, dtype=np.int64)
    n = geom.n
    nxt = np.roll(loop, -1)
    key = lambda a, b: np.minimum(a, b) * n + np.maximum(a, b)
    loop_keys = key(loop, nxt)
    outer = geom.boundary_loops[geom.outer_loop]
    outer_keys = key(outer, np.roll(outer, -1))
    # halfedge h of block k is the edge opposite corner k of face h % m
    Hf = geom.halfedges
    face_of = np.tile(np.arange(geom.m), 3)
    # the face on the left of the directed loop edge a->b holds the halfedge a->b
    dkey = Hf[:, 0] * n + Hf[:, 1]
    left = np.flatnonzero(np.isin(dkey, loop * n + nxt))
    if len(left) == 0:
        # every loop edge is a boundary edge with the surface on its right: the loop is a
        # whole boundary loop run backwards. Along the outer boundary its left is the empty
        # outside (the surface, on its right, is enclosed); along a hole its left is the
        # hole, which it encloses.
        return -1 if np.isin(loop_keys, outer_keys).all() else 1
    # faces joined across edges that are not loop edges: the two sides of the loop
    hkey = key(Hf[:, 0], Hf[:, 1])
    on_loop = np.isin(hkey, loop_keys)
    _, inverse, counts = geom._undirected
    order = np.argsort(inverse, kind="stable")
    inv_sorted = inverse[order]
    pair_start = np.flatnonzero(np.r_[True, inv_sorted[1:] != inv_sorted[:-1]])
    two = counts[inv_sorted[pair_start]] == 2
    h0, h1 = order[pair_start[two]], order[pair_start[two] + 1]
    keep = ~on_loop[h0]
    A = coo_matrix((np.ones(keep.sum()), (face_of[h0[keep]], face_of[h1[keep]])),
                   shape=(geom.m, geom.m))
    _, label = connected_components(A, directed=False)
    region = label == label[face_of[left[0]]]
    # the left side is the outside when it reaches an outer boundary edge off the loop
    # (a loop that is the whole outer boundary, surface on its left, reaches none)
    okeys = outer_keys[~np.isin(outer_keys, loop_keys)]
    touches = np.isin(hkey[region[face_of]], okeys).any()
    return -1 if touches else 1


# ---------------------------------------------------------------------------- per type
def _lengths(V, path, closed):
    P = V[path]
    D = (np.roll(P, -1, axis=0) - P) if closed else np.diff(P, axis=0)
    return np.linalg.norm(D, axis=1)


def _consecutive(path, closed):
    """Edges (a_t, b_t) of a path and the index pairs of consecutive edges."""
    path = np.asarray(path, dtype=np.int64)
    a = path if closed else path[:-1]
    b = np.roll(path, -1) if closed else path[1:]
    e = len(a)
    pairs = [(t, (t + 1) % e) for t in range(e if closed else e - 1)]
    return a, b, pairs


def _relations(c: Constraint, a, b, pairs, angles, scales) -> list[EdgeRelation]:
    return [EdgeRelation(int(a[s]), int(b[s]), int(a[t]), int(b[t]), float(ang), float(sc),
                         c.name, c.hard, c.weight)
            for (s, t), ang, sc in zip(pairs, angles, scales)]


def line_relations(V, c: Constraint) -> list[EdgeRelation]:
    """Consecutive edges at turning angle 0, scale = length ratio (an open chain)."""
    path = np.asarray(c.vertices)
    l = _lengths(V, path, False)
    a, b, pairs = _consecutive(path, False)
    return _relations(c, a, b, pairs, np.zeros(len(pairs)),
                      [l[t] / l[s] for s, t in pairs])


def circle_relations(V, F, c: Constraint, geom=None) -> list[EdgeRelation]:
    """Consecutive edges of a closed loop at the turning angles of its cyclic polygon."""
    loop = np.asarray(c.vertices)
    l = _lengths(V, loop, True)
    try:
        alpha, _, _ = cyclic_polygon(l)
    except ValueError as exc:
        raise ConstraintError(f"circle '{c.name}': {exc}", [c.name]) from None
    sign = loop_orientation(V, F, loop, geom)
    a, b, pairs = _consecutive(loop, True)
    # turning angle from side s to side t at their common vertex: half the two central angles
    turn = [sign * (alpha[s] + alpha[t]) / 2 for s, t in pairs]
    return _relations(c, a, b, pairs, turn, [l[t] / l[s] for s, t in pairs])


def _surface_up(V, F, verts) -> np.ndarray:
    # a vertex mask gathered per corner: np.isin sorts the whole (m,3) face array
    marked = np.zeros(len(V), dtype=bool)
    marked[np.asarray(verts, dtype=np.int64)] = True
    touching = marked[F].any(axis=1)
    return face_normals(V, F[touching]).sum(axis=0)


def keep_shape_relations(V, F, c: Constraint, closed: bool):
    """PCA plane fit, projection, consecutive edge angles of the projected curve.

    Returns relations, the projected curve (k,) complex and the planarity (max distance to
    the plane / 3D chain length).
    """
    path = np.asarray(c.vertices)
    centroid, frame, dist = plane_fit(V[path], _surface_up(V, F, path))
    q = project(V[path], centroid, frame)
    d = (np.roll(q, -1) - q) if closed else np.diff(q)
    size = _lengths(V, path, closed).sum()
    if (np.abs(d) <= 1e-12 * size).any():
        raise ConstraintError(f"keep shape '{c.name}': an edge projects to a point on the "
                              "chain's best-fit plane (the chain is far from planar)", [c.name])
    a, b, pairs = _consecutive(path, closed)
    ratio = [d[t] / d[s] for s, t in pairs]
    rel = _relations(c, a, b, pairs, np.angle(ratio), np.abs(ratio))
    return rel, q, float(np.abs(dist).max() / size)


def keep_region_triangles(V, F, c: Constraint):
    """The region projected onto its best-fit plane gives each triangle's target corners.

    Returns SimilarTriangle rows and the planarity (max distance to the plane / diameter of
    the projected region).
    """
    faces = np.asarray(c.faces, dtype=np.int64)
    verts = np.unique(F[faces])
    centroid, frame, dist = plane_fit(V[verts], face_normals(V, F[faces]).sum(axis=0))
    q = np.zeros(len(V), dtype=np.complex128)
    q[verts] = project(V[verts], centroid, frame)
    W = q[F[faces]]
    signed = np.imag(np.conj(W[:, 1] - W[:, 0]) * (W[:, 2] - W[:, 0]))
    diameter = np.abs(q[verts] - q[verts].mean()).max() * 2
    if (signed <= 1e-12 * diameter ** 2).any():
        raise ConstraintError(
            f"keep region '{c.name}': {int((signed <= 1e-12 * diameter ** 2).sum())} "
            "triangles fold over when the region is projected onto its best-fit plane "
            "(the region is too curved to keep)", [c.name])
    tris = [SimilarTriangle(int(f), np.column_stack([w.real, w.imag]), c.name, c.hard,
                            c.weight) for f, w in zip(faces, W)]
    return tris, float(np.abs(dist).max() / diameter)


def _middle_edge(V, path) -> tuple[int, int, float]:
    """(i, j, 3D length) of a chain's middle edge, the same edge whichever way the chain
    runs: for an even number of edges, of the two around the middle vertex the longer in 3D
    (an exact tie: the one with the smaller vertex index), not the one a fixed index picks
    in one direction. An edge, not a longer span: LinABF turns relations into angle rows
    between edges."""
    path = np.asarray(path, dtype=np.int64)
    e = len(path) - 1
    t = (e - 1) // 2
    if e % 2 == 0:
        l = _lengths(V, path[t:t + 3], False)
        if l[1] > l[0] or (l[1] == l[0] and min(path[t + 1:t + 3]) < min(path[t:t + 2])):
            t += 1
    return int(path[t]), int(path[t + 1]), float(np.linalg.norm(V[path[t + 1]] - V[path[t]]))


def angle_relation(V, c: Constraint, a_path, b_path) -> EdgeRelation:
    """Middle edge of line b = middle edge of line a rotated by `degrees`, scaled by their
    3D length ratio (`_middle_edge`).

    The two edges need not share a vertex (paper ch. 4.2). Any edge would do once both
    lines are straight; the middle one is the least sensitive to what happens at the chains'
    ends while soft constraints are not yet met. The solver takes the relation modulo pi
    (lines are undirected), so reversing either line gives the same constraint.
    """
    a0, a1, la = _middle_edge(V, a_path)
    b0, b1, lb = _middle_edge(V, b_path)
    return EdgeRelation(a0, a1, b0, b1, float(np.radians(c.degrees)), float(lb / la), c.name,
                        c.hard, c.weight)


def rectangle_size(V, c: Constraint) -> tuple[float, float]:
    """(width, height) of a rectangle's target: user-given `size`, or the means of the 3D
    lengths of opposite sides (ch. 8.4), so that the rectangle closes exactly."""
    if len(c.size):
        w, h = map(float, c.size)
        if not (w > 0 and h > 0 and np.isfinite(w) and np.isfinite(h)):
            raise ConstraintError(f"rectangle '{c.name}': size must be two positive numbers, "
                                  f"got {tuple(c.size)}", [c.name])
        return w, h
    L = [_lengths(V, np.asarray(s, dtype=np.int64), False).sum() for s in c.sides]
    return (L[0] + L[2]) / 2, (L[1] + L[3]) / 2


def rectangle_relations(V, F, c: Constraint, geom=None) -> list[EdgeRelation]:
    """Four lines, right-angle corners and opposite sides parallel.

    Opposite sides get the mean of their 3D lengths (so the rectangle closes exactly); each
    edge keeps its share of its side. Sides run bottom, right, top, left, each starting at
    the previous one's end; the corner turns left when the rectangle encloses the region on
    its left (`loop_orientation`).
    """
    sides = [np.asarray(s, dtype=np.int64) for s in c.sides]
    loop = np.concatenate([s[:-1] for s in sides])
    sign = loop_orientation(V, F, loop, geom)
    L = np.array([_lengths(V, s, False).sum() for s in sides])
    T = rectangle_size(V, c)
    T = np.array([T[0], T[1]] * 2)
    target = [_lengths(V, s, False) * T[k] / L[k] for k, s in enumerate(sides)]
    direction = sign * np.arange(4) * np.pi / 2
    rel = []
    for k, s in enumerate(sides):
        a, b, pairs = _consecutive(s, False)
        rel += _relations(c, a, b, pairs, np.zeros(len(pairs)),
                          [target[k][t] / target[k][u] for u, t in pairs])

    def between(ka, ea, kb, eb):
        sa, sb = sides[ka], sides[kb]
        return EdgeRelation(int(sa[ea]), int(sa[ea + 1]), int(sb[eb]), int(sb[eb + 1]),
                            float(direction[kb] - direction[ka]),
                            float(target[kb][eb] / target[ka][ea]), c.name, c.hard, c.weight)
    for k in range(4):
        rel.append(between(k, len(sides[k]) - 2, (k + 1) % 4, 0))
    rel.append(between(0, 0, 2, 0))
    rel.append(between(1, 0, 3, 0))
    return rel


def side_chain_pins(V, F, c: Constraint) -> list[FixedVertex]:
    """A rectangle whose sides are lists of boundary chains (ch. 8.4) as fixed vertices: each
    labelled vertex at its place on the axis-aligned rectangle (`rectangle_frame`), the rest
    of the boundary (what the surface's trim cuts away) free inside it.

    Fixing the frame instead of relating its edges: the chains of one side need not touch, so
    "on the same line" ties vertices that share no edge, which the edge relations and line
    rows (built on consecutive edges) cannot express; with the frame at its 3D size every
    method keeps it exactly. Raises ConstraintError for a soft one, a chain that is not on
    the island's boundary or runs clockwise along it.
    """
    if not c.hard:
        raise ConstraintError(f"rectangle '{c.name}': sides of several chains must be hard "
                              "(remove its weight)", [c.name])
    half = {}
    for f in np.asarray(F, dtype=np.int64):
        for t in range(3):
            half[(int(f[t]), int(f[(t + 1) % 3]))] = half.get((int(f[t]), int(f[(t + 1) % 3])),
                                                               0) + 1
    for label, side in zip(RECTANGLE_SIDES, c.sides):
        for j, ch in enumerate(side):
            for a, b in zip(ch[:-1].tolist(), ch[1:].tolist()):
                fwd, back = half.get((a, b), 0), half.get((b, a), 0)
                if fwd + back != 1:
                    raise ConstraintError(
                        f"rectangle '{c.name}': side {label} chain {j + 1}: edge ({a}, {b}) is "
                        "not on the boundary of the patch; label boundary chains only",
                        [c.name])
                if back:
                    raise ConstraintError(
                        f"rectangle '{c.name}': side {label} chain {j + 1} runs clockwise "
                        f"along the boundary (edge {a} -> {b}); give every chain "
                        "counter-clockwise, the patch on its left", [c.name])
    verts, uv, _ = rectangle_frame(V, c.sides, c.size)
    if c.mode == "exact":
        uv = uv * c.scale                  # lengths are the 3D lengths times `scale`
    _check_frame_triangles(F, c.name, verts, uv)
    return [FixedVertex(int(v), (float(p[0]), float(p[1])), c.name) for v, p in zip(verts, uv)]


def _check_frame_triangles(F, name: str, verts, uv) -> None:
    """ConstraintError for a triangle with all three corners fixed by the frame that it
    collapses or turns over (an "ear": two boundary edges of one triangle on one side)."""
    F = np.asarray(F, dtype=np.int64)
    slot = np.full(max(int(F.max()), int(verts.max())) + 1, -1, dtype=np.int64)
    slot[verts] = np.arange(len(verts))
    loc = slot[F]
    on = np.flatnonzero((loc >= 0).all(axis=1))
    if len(on) == 0:
        return
    W = uv[loc[on]]
    e1, e2 = W[:, 1] - W[:, 0], W[:, 2] - W[:, 0]
    double = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    longest = np.max([np.sum((W[:, t] - W[:, t - 1]) ** 2, axis=1) for t in range(3)], axis=0)
    bad = np.flatnonzero(double <= FOLD_TOLERANCE * longest)
    if len(bad):
        f = int(on[bad[0]])
        tri = ", ".join(str(int(v)) for v in F[f])
        raise ConstraintError(
            f"rectangle '{name}': triangle {f} (vertices {tri}) has all three corners on the "
            "rectangle's sides, which collapses or turns it over; leave one of its vertices "
            "out of the chains (end one chain before it and start the next after it)", [name])


def chain_target(path, closed: bool, relations) -> np.ndarray:
    """Positions of a chain's vertices that satisfy its own relations exactly.

    The relations of a circle, rectangle or kept shape (ch. 3) relate consecutive edges
    (and a rectangle's last edge of one side to the first of the next): walking them from a
    unit first edge gives the target shape up to a similarity with positive determinant.

    Parameters
    ----------
    path : (k,) int island vertices in order (a loop without its repeated first vertex)
    closed : bool
    relations : EdgeRelation rows of this chain alone

    Returns
    -------
    (k,) complex128 target positions, first vertex at 0
    """
    a, b, _ = _consecutive(path, closed)
    edge_of = {(int(i), int(j)): t for t, (i, j) in enumerate(zip(a, b))}
    e = np.full(len(a), np.nan, dtype=np.complex128)
    e[0] = 1.0
    pending = [(edge_of[(r.i, r.j)], edge_of[(r.k, r.l)], r.scale * np.exp(1j * r.angle))
               for r in relations if (r.i, r.j) in edge_of and (r.k, r.l) in edge_of]
    while pending:
        rest = [(s, t, q) for s, t, q in pending if np.isnan(e[t])]
        for s, t, q in rest:
            if not np.isnan(e[s]):
                e[t] = q * e[s]
        if len(rest) == len(pending) and all(np.isnan(e[s]) for s, _, _ in rest):
            break
        pending = [(s, t, q) for s, t, q in rest if np.isnan(e[t])]
    return np.concatenate([[0j], np.cumsum(e)])[:len(path)]


# A triangle with every corner on one hard target whose target triangle has a signed double
# area at or below this fraction of its longest target edge squared is flattened or turned
# over by the constraint. Three points of one straight target give 0 up to rounding (1e-16);
# the flattest legitimate one, three consecutive vertices of a round loop of N edges, about
# 2 pi / N (6e-4 for N = 10^4).
FOLD_TOLERANCE = 1e-12


def check_folds(F, kind: str, name: str, path, target, closed: bool, part: str = "") -> None:
    """Refuse a hard target that flattens or turns over a triangle with all three corners on
    it. The targets are exact (ch. 3), so the solver would realise the collapse: two edges of
    one triangle on one straight line (a line, or a rectangle side through a boundary "ear"),
    or a triangle outside a circle, rectangle or kept shape with every corner on it (a circle
    puts its corners in the other order: inscribed triangles lie inside). A triangle inside a
    circle with every corner on it is inscribed, of positive area, and accepted; so is a
    rectangle's corner (a right angle).

    Parameters
    ----------
    F : (m,3) int island triangles, counter-clockwise in UV
    kind, name : the constraint's type ("line", "circle", "rectangle", "keep shape") and name
    path : (k,) int island vertices of the chain in order (loops: first not repeated)
    target : (k,) complex target positions of `path`, up to a similarity of positive
        determinant (lines: any positions on the real axis)
    closed : bool
    part : names the part of the constraint in messages (" side right")

    Raises
    ------
    ConstraintError naming the constraint, the triangle and its corners, and saying what to
    do: subdivide the triangle's edge that is not on the chain (the new vertex is free), or
    move a line's end / a rectangle's corner to the triangle's middle vertex.
    """
    F = np.asarray(F, dtype=np.int64)
    path = np.asarray(path, dtype=np.int64)
    slot = np.full(max(int(F.max()), int(path.max())) + 1, -1, dtype=np.int64)
    slot[path] = np.arange(len(path))
    loc = slot[F]
    on = np.flatnonzero((loc >= 0).all(axis=1))
    if len(on) == 0:
        return
    W = np.asarray(target)[loc[on]]
    double_area = np.imag(np.conj(W[:, 1] - W[:, 0]) * (W[:, 2] - W[:, 0]))
    longest = (np.abs(W - np.roll(W, 1, axis=1)) ** 2).max(axis=1)
    bad = np.flatnonzero(double_area <= FOLD_TOLERANCE * longest)
    if len(bad) == 0:
        return
    k = int(bad[0])
    f, tri = int(on[k]), [int(v) for v in F[on[k]]]
    a, b, _ = _consecutive(path, closed)
    chain_edges = {frozenset((int(u), int(v))) for u, v in zip(a, b)}
    sides = [(tri[t], tri[(t + 1) % 3]) for t in range(3)]
    off = [e for e in sides if frozenset(e) not in chain_edges]
    corners = f"triangle {f} (vertices {tri[0]}, {tri[1]}, {tri[2]})"
    fix = (f"subdivide its edge {off[0][0]}-{off[0][1]}, which is not on the {kind}"
           if off else "subdivide one of its edges")
    on_chain = [e for e in sides if frozenset(e) in chain_edges]
    if len(on_chain) == 2 and kind in ("line", "rectangle"):
        middle = ({on_chain[0][0], on_chain[0][1]} & {on_chain[1][0], on_chain[1][1]}).pop()
        fix += (f", or end the line at vertex {middle}" if kind == "line" else
                f", or put a corner of the rectangle at vertex {middle}")
    head = f"{kind} {name!r}{part}"
    if abs(double_area[k]) <= FOLD_TOLERANCE * longest[k]:
        what = (f"runs along two edges of {corners} and holds them on one straight line"
                if len(on_chain) == 2 else
                f"holds all three corners of {corners} on one straight line")
        raise ConstraintError(f"{head} {what}: that collapses the triangle to zero area; "
                              f"{fix}", [name])
    raise ConstraintError(f"{head} has all three corners of {corners} on it with the triangle "
                          f"outside it: holding it turns the triangle over; {fix}", [name])


def check_lines(collinear, F) -> None:
    """Hard lines that no flattening can make straight: a chain that visits a vertex twice
    (a closed loop marked as a line) or has all three corners of a triangle on it (two edges
    of one triangle at turning angle 0 make that corner pi and the other angles 0):
    ConstraintError naming the line, for every method (LSCM, ARAP, ABF)."""
    for name, path, _ in collinear:
        path = np.asarray(path, dtype=np.int64)
        u, cnt = np.unique(path, return_counts=True)
        if (cnt > 1).any():
            raise ConstraintError(
                f"line {name!r} visits vertex {int(u[cnt > 1][0])} twice: a closed or "
                "self-touching chain cannot be straight (mark it as a circle or keep shape)",
                [name])
        check_folds(F, "line", name, path, np.arange(len(path), dtype=np.complex128), False)


# ---------------------------------------------------------------------------- one island
def reduce_island(V, F, constraints: list[Constraint], geom=None) -> Reduction:
    """All low-level rows of one island's (island-level, enabled) constraints.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int64 the island
    constraints : island-level constraints from `constraints.chains.resolve`
    geom : the island's `solvers.mesh.MeshGeometry` if already built

    Raises
    ------
    ConstraintError naming the constraint: a field `validate.validate_constraints` refuses
    (indices beyond the island among them), or a constraint that cannot be reduced.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    constraints = validate_constraints(constraints, len(V), len(F))
    red = Reduction()
    lines = {c.name: c for c in constraints if c.type == "line"}
    folds = []                   # (kind, name, path, closed, relations) of hard chain targets
    for c in constraints:
        if c.type == "line":
            theta = None
            if c.direction != "FREE":
                theta = _DIRECTION_ANGLE.get(c.direction, np.radians(c.direction_degrees))
                red.locks.append((c.name, int(c.vertices[0]), int(c.vertices[1]), theta))
            if c.hard:
                red.collinear.append((c.name, np.asarray(c.vertices, dtype=np.int64), theta))
            else:
                red.relations += line_relations(V, c)
        elif c.type == "circle":
            rel = circle_relations(V, F, c, geom)
            red.relations += rel
            if c.hard:
                folds.append(("circle", c.name, np.asarray(c.vertices), True, rel))
        elif c.type == "keep_shape":
            closed = len(c.vertices) > 2 and c.vertices[0] == c.vertices[-1]
            path = np.asarray(c.vertices[:-1] if closed else c.vertices)
            cc = Constraint(**{**c.__dict__, "vertices": path})
            rel, q, planarity = keep_shape_relations(V, F, cc, closed)
            red.relations += rel
            red.targets[c.name] = q
            if c.hard:
                folds.append(("keep shape", c.name, path, closed, rel))
            red.planarity[c.name] = planarity
        elif c.type == "keep_region":
            tris, planarity = keep_region_triangles(V, F, c)
            red.triangles += tris
            red.planarity[c.name] = planarity
        elif c.type == "angle":
            missing = [n for n in (c.a, c.b) if n not in lines]
            if missing:
                raise ConstraintError(f"angle '{c.name}': {', '.join(map(repr, missing))} "
                                      "is not a line constraint of this island",
                                      [c.name, *missing])
            if c.hard and lines[c.a].hard and lines[c.b].hard:
                red.links.append((c.name, c.a, c.b, float(np.radians(c.degrees))))
            else:
                red.flippable.append(len(red.relations))
                red.relations.append(angle_relation(V, c, lines[c.a].vertices,
                                                    lines[c.b].vertices))
        elif c.type == "rectangle" and is_multi_chain(c):
            red.fixed += side_chain_pins(V, F, c)
        elif c.type == "rectangle":
            rel = rectangle_relations(V, F, c, geom)
            red.relations += rel
            if c.hard:
                for label, side in zip(RECTANGLE_SIDES, c.sides):
                    check_folds(F, "rectangle", c.name, side,
                                np.arange(len(side), dtype=np.complex128), False,
                                f" side {label}")
                loop = np.concatenate([np.asarray(s)[:-1] for s in c.sides])
                folds.append(("rectangle", c.name, loop, True, rel))
            if c.axis_aligned:
                s = c.sides[0]
                red.locks.append((c.name, int(s[0]), int(s[1]), 0.0))
        elif c.type == "pin":
            red.fixed.append(FixedVertex(int(c.vertex), tuple(map(float, c.uv)), c.name))
        else:
            raise ConstraintError(f"constraint '{c.name}' has unknown type {c.type!r}", [c.name])
        if c.name in red.planarity and red.planarity[c.name] > PLANARITY_WARNING:
            kind = "region" if c.type == "keep_region" else "shape"
            red.warnings.append(f"{kind} '{c.name}' is {100 * red.planarity[c.name]:.2g}% "
                                "from planar")
    check_lines(red.collinear, F)
    for kind, name, path, closed, rel in folds:
        check_folds(F, kind, name, path, chain_target(path, closed, rel), closed)
    return red
