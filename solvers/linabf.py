"""Linearised angle-based flattening (LinABF) with angle constraints (paper ch. 5).

Angles. Every corner c of the island gets an unknown flattened angle. The targets alpha*_c
are the 3D angles rescaled to add up to 2 pi around each interior vertex (ch. 5.1); at a
vertex touched by a kept region only the free angles are rescaled, so that free plus kept
angles add up to 2 pi (ch. 5.2). The flattened angles must satisfy

- triangle rows: the three angles of a face add up to pi;
- vertex rows: the angles around an interior vertex add up to 2 pi;
- wheel rows: the sine law around an interior vertex, prod sin(alpha_{k+1}) / sin(alpha_{k+2})
  = 1 over its faces (k the corner at the vertex), linearised at the targets:
  sum cot(alpha_{k+1}) e_{k+1} - cot(alpha_{k+2}) e_{k+2} =
  -sum (log sin(alpha_{k+1}) - log sin(alpha_{k+2})) (ch. 5.1, Zayer et al. 2007);
- constraint rows (ch. 5.2): the direction of an edge relative to another one is a signed sum
  of corner angles along a path of vertices between them (plus pi per intermediate vertex),
  so "edge (k,l) makes angle theta with edge (i,j)" is one linear row. At a shared vertex the
  path has one vertex and the row is a wedge of its corners: for an interior vertex it splits
  the vertex row in two (the wedge gets pi - theta, the rest pi + theta), for a boundary
  vertex it is a new row. Lines (turning angle 0 at each inner chain vertex), circles and
  kept shapes (the turning angles of their targets), rectangles (lines, right-angle corners,
  parallel opposite sides) and angles between lines all become such rows. Kept regions take
  their angles out of the unknowns (fixed at the flat target's angles).

With relative errors r_c = (alpha_c - alpha*_c) / alpha*_c the problem is the least-norm
solution of C r = d, C = A diag(alpha*): r = C^T (C C^T)^-1 d (ch. 5.1). The triangle rows
touch disjoint unknowns, so they are eliminated exactly: with P the per-face projector onto
the complement of the triangle row, C C^T reduces to the Schur complement B P B^T over the
vertex, wheel and constraint rows B (about 2 rows per interior vertex instead of 4), assembled
as B B^T - G G^T (G = B times the unit triangle rows) and factored once (CHOLMOD or SuperLU,
`solvers.linalg`) in an elimination order of the vertex graph computed once and shared with
the rebuild (`vertex_order`, ch. 8.2). Rows that depend on each other (a closed loop's last
turning angle follows from the others) make it singular; a relative regularisation of 1e-10
with iterative refinement (proximal point) returns the least-norm solution of the consistent
system, and a hard row that still misses by more than `ANGLE_TOL` is a contradiction, raised
as ConstraintError naming the constraints involved. Soft constraints get a slack unknown per
row (weight w: a miss of one mean angle costs like one corner changed by its own size), i.e.
least squares against the angle change.

Lengths are not unknowns: ABF fixes a chain's angles but not the lengths of its edges
(ch. 5.3).

Limits of the linearisation (measured on camelhead): the least-norm change concentrates near
the constrained edges, so a constraint far from the unconstrained layout (an angle between two
lines changed by ~25 degrees or more, a straight line across a strongly curved region) drives
some corners through zero; they are clamped for the rebuild and reported. A hard line through
two edges of one triangle, or visiting a vertex twice, is refused (it would collapse a
triangle).

Positions (ch. 5.1.1): an LSCM solve whose energy is the conformal energy towards the
flattened angles (`lscm.conformal_energy_matrix(..., cotangents=...)`), with two pins. The
same hard rows as constrained LSCM (`lscm.solve_constrained`) are added, so lines, circles,
regions and rectangles hold exactly in UV although the linearised sine law leaves the angles
very slightly inconsistent. Islands with several boundary loops are closed by virtual fans
first (as LSCM and Blender's ABF do) and the fans are flattened with the rest, so each hole's
closure conditions hold; the fans are dropped from the result.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .constrained import MAX_SOFT_WEIGHT
from .errors import ConstraintError, MeshError, listing, quoted
from .linalg import amd_order, records_backend
from .mesh import MeshGeometry

# A 3D angle below this (radians) makes the island unusable: the linearised sine law at an
# angle a has cot(a) ~ 1/a and log sin(a) ~ log a, and an angle of 1e-6 rad is a sliver whose
# shape the map cannot meaningfully preserve. The shared meshes' smallest angle is 9.7e-3.
MIN_ANGLE = 1e-6
# A hard angle row holds when it misses by at most this (radians). The regularised,
# refined solve reaches 1e-13 to 1e-12 on the shared meshes; contradictions miss by 1e-3 and
# more.
ANGLE_TOL = 1e-9
# Relative regularisation delta of the Schur complement (times its mean diagonal).
REGULARISATION = 1e-10
REFINEMENT_STEPS = 40
# Flattened angles are kept at least this large for the position rebuild (radians).
MIN_FLAT_ANGLE = 1e-4


@dataclass
class AngleSolution:
    """Flattened angles of one island and how well their rows hold.

    angles : (M,3) float64 flattened corner angles (M faces, virtual hole fans last)
    targets : (M,3) float64 rescaled targets alpha* (kept-region corners: their fixed angle)
    free : (M,3) bool corners that were unknowns (False: kept region)
    counts : rows per kind (triangle, vertex, wheel, constraint, soft), unknowns (free
        angles) and hard_equations (the non-empty hard rows, triangle rows included)
    base_residual : max |row - target| over triangle and vertex rows, radians
    constraint_residual : max over the hard constraint rows, radians (0 without any)
    sine_residual : max over interior vertices of |sum log sin ratio| of the flattened
        angles: the nonlinear sine-law mismatch the linearisation leaves
    row_sources : (k,) constraint name of each constraint row (hard and soft)
    row_residuals : (k,) float64 |row - target| of each constraint row, radians
    warnings : notes for the report
    timings : seconds per phase
    """
    angles: np.ndarray
    targets: np.ndarray
    free: np.ndarray
    counts: dict
    base_residual: float
    constraint_residual: float
    sine_residual: float
    row_sources: np.ndarray
    row_residuals: np.ndarray
    warnings: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- corner walks
class _Corners:
    """Corner c = 3 f + k of face f at vertex F[f, k], spanning counter-clockwise from the
    edge towards F[f, k+1] to the edge towards F[f, k+2]; lookup of the corner at v whose
    first edge points to x, for walking around a vertex."""

    def __init__(self, F: np.ndarray, n: int):
        self.n = n
        self.vertex = F.ravel()
        self.nxt = F[:, [1, 2, 0]].ravel()
        self.prv = F[:, [2, 0, 1]].ravel()
        key = self.vertex * n + self.nxt
        self.order = np.argsort(key, kind="stable")
        self.keys = key[self.order]

    def at(self, v: int, x: int) -> int:
        """Corner at v whose first edge is v -> x, or -1 (no face on that side)."""
        k = v * self.n + x
        i = int(np.searchsorted(self.keys, k))
        return int(self.order[i]) if i < len(self.keys) and self.keys[i] == k else -1

    def wedge(self, v: int, p: int, q: int) -> list[int] | None:
        """Corners swept rotating counter-clockwise around v from edge v->p to edge v->q, or
        None if the sweep leaves the surface (a boundary) or p, q are not both neighbours."""
        out, x = [], p
        for _ in range(len(self.keys)):
            c = self.at(v, x)
            if c < 0:
                return None
            out.append(c)
            x = int(self.prv[c])
            if x == q:
                return out
            if x == p:
                return None
        return None


def _direction_terms(corners: _Corners, path) -> tuple[dict, int]:
    """Direction of the last edge of a vertex path minus that of its first edge, as
    (corner -> sign) and a number of pi: at each inner vertex v (from p to q) the edge turns
    by pi + (counter-clockwise wedge from v->p to v->q), or pi - (wedge from v->q to v->p)
    when the first sweep would leave the surface; of two valid sweeps the one with fewer
    corners (they differ by the vertex row, 2 pi)."""
    terms: dict[int, float] = {}
    for t in range(1, len(path) - 1):
        p, v, q = int(path[t - 1]), int(path[t]), int(path[t + 1])
        ccw, cw = corners.wedge(v, p, q), corners.wedge(v, q, p)
        if ccw is None and cw is None:
            raise MeshError(f"vertices {p}, {v}, {q} do not form a path of mesh edges")
        if ccw is not None and (cw is None or len(ccw) <= len(cw)):
            sign, cs = 1.0, ccw
        else:
            sign, cs = -1.0, cw
        for c in cs:
            terms[c] = terms.get(c, 0.0) + sign
    return terms, len(path) - 2


class _PathFinder:
    """Shortest vertex paths (3D edge lengths, scipy.sparse.csgraph) on the real mesh."""

    def __init__(self, geom: MeshGeometry):
        import scipy.sparse as sp
        E = geom.edges
        w = np.linalg.norm(geom.V[E[:, 0]] - geom.V[E[:, 1]], axis=1)
        n = geom.n
        self.n = n
        self.G = sp.coo_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                               shape=(n, n)).tocsr()

    def path(self, a: int, b: int, avoid=()) -> np.ndarray:
        from scipy.sparse.csgraph import dijkstra
        G = self.G
        avoid = [v for v in avoid if v not in (a, b)]
        if avoid:
            keep = np.ones(self.n)
            keep[avoid] = 0.0
            G = (G.multiply(keep[:, None]).multiply(keep[None, :])).tocsr()
            G.eliminate_zeros()
        _, pred = dijkstra(G, directed=False, indices=a, return_predecessors=True)
        if pred[b] < 0 and a != b:
            raise MeshError(f"no mesh path from vertex {a} to vertex {b}")
        p = [b]
        while p[-1] != a:
            p.append(int(pred[p[-1]]))
        return np.array(p[::-1], dtype=np.int64)


def _edge_pair_path(finder: _PathFinder, e1, e2) -> tuple[list, float]:
    """Vertex path whose first edge is e1 = (i, j) (either way) and last edge e2 = (k, l),
    and the angle (a multiple of pi) to add to theta for the edges' reorientation: direction
    of (k->l) - direction of (i->j) = theta becomes last - first = theta + offset."""
    i, j = e1
    k, l = e2
    # reversing an edge adds pi to its direction
    for (a, b, oa), (c, d, oc) in (((i, j, 0), (k, l, 0)), ((j, i, 1), (k, l, 0)),
                                   ((i, j, 0), (l, k, 1)), ((j, i, 1), (l, k, 1))):
        if b == c and a != d:
            return [a, b, d], np.pi * (oc - oa)
    mid = finder.path(j, k, avoid=(i, l))
    return [i, *mid.tolist(), l], 0.0


def _closest_edges(V, pa, pb):
    """The edge of path pa and the edge of path pb with the closest midpoints."""
    ma = (V[pa[:-1]] + V[pa[1:]]) / 2
    mb = (V[pb[:-1]] + V[pb[1:]]) / 2
    d = np.linalg.norm(ma[:, None] - mb[None], axis=2)
    s, t = np.unravel_index(np.argmin(d), d.shape)
    return (int(pa[s]), int(pa[s + 1])), (int(pb[t]), int(pb[t + 1]))


def constraint_angle_rows(reduction, corners: _Corners, finder: _PathFinder, V):
    """Angle rows of an island's low-level constraints (ch. 5.2).

    Returns a list of (terms {corner: sign}, pi_count, theta, period, source, hard, weight):
    the row sum_c sign_c alpha_c + pi_count pi = theta (mod period).
    """
    rows = []
    for name, path, _ in reduction.collinear:      # hard lines: turning angle 0
        path = np.asarray(path, dtype=np.int64)
        for t in range(1, len(path) - 1):
            terms, npi = _direction_terms(corners, path[t - 1:t + 2])
            rows.append((terms, npi, 0.0, 2 * np.pi, name, True, 1.0))
    flippable = set(reduction.flippable)
    for r, rel in enumerate(reduction.relations):
        if not rel.hard and rel.weight <= 0:
            continue
        path, offset = _edge_pair_path(finder, (rel.i, rel.j), (rel.k, rel.l))
        terms, npi = _direction_terms(corners, path)
        period = np.pi if r in flippable else 2 * np.pi
        rows.append((terms, npi, rel.angle + offset, period, rel.source, rel.hard, rel.weight))
    paths = {name: np.asarray(p, dtype=np.int64) for name, p, _ in reduction.collinear}
    for name, a, b, theta in reduction.links:      # angle between two hard lines, mod pi
        e1, e2 = _closest_edges(V, paths[a], paths[b])
        path, offset = _edge_pair_path(finder, e1, e2)
        terms, npi = _direction_terms(corners, path)
        rows.append((terms, npi, theta + offset, np.pi, name, True, 1.0))
    return rows


def _triangle_angles(W: np.ndarray) -> np.ndarray:
    """(k,3) corner angles of flat triangles given as (k,3) complex corners."""
    a = np.angle((np.roll(W, -1, axis=1) - W) / (np.roll(W, 1, axis=1) - W))
    return np.abs(a)


# ----------------------------------------------------------------------------- the solve
def vertex_order(geom: MeshGeometry, method: str | None = None) -> np.ndarray:
    """(n,) position of each vertex in a fill-reducing elimination order of the mesh's
    vertex graph (ch. 8.2).

    method : 'amd' (approximate minimum degree, `cvxopt.amd`: the ordering CHOLMOD itself
        uses), 'mmd' (SuperLU's minimum degree on the pattern of a graph Laplacian) or None:
        'amd' when cvxopt imports, else 'mmd'.

    The angle system has two rows per interior vertex coupled like the vertex graph and the
    rebuild one complex unknown per vertex, so one order serves both: ordering the
    400k x 400k angle system itself took a third of its 9 s factorization at 200k vertices
    (measured), ordering the 200k graph once and expanding it costs less than that. SuperLU
    offers its ordering only with a factorization (1.6 s at 200k vertices, dropped after);
    AMD orders the same graph in 0.3 s with 2 % more fill (9.02M against 8.87M entries of
    the graph Laplacian's factor, measured).
    """
    if method is None:
        method = "amd" if _amd() is not None else "mmd"
    if method == "amd":
        return _amd_order(geom)
    if method != "mmd":
        raise ValueError(f"vertex order method must be 'amd' or 'mmd', got {method!r}")
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    E, n = geom.edges, geom.n
    ones = np.ones(2 * len(E))
    L = sp.coo_matrix((-ones, (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                      shape=(n, n)).tocsc()
    L = (L + sp.diags(np.bincount(E.ravel(), minlength=n) + 1.0)).tocsc()   # SPD pattern
    L.sort_indices()
    lu = spla.splu(L, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    return np.asarray(lu.perm_c, dtype=np.int64)


def _amd():
    """The `cvxopt.amd` module, or None when cvxopt does not import."""
    try:
        import cvxopt.amd as amd
    except Exception:  # noqa: BLE001 - any import failure: the SuperLU ordering serves
        return None
    return amd


def _amd_order(geom: MeshGeometry) -> np.ndarray:
    """(n,) position of each vertex in AMD's order of the vertex graph (lower triangle and
    diagonal: the pattern of every vertex matrix on the mesh)."""
    import cvxopt
    if _amd() is None:
        raise ValueError("vertex order 'amd' needs cvxopt, which does not import")
    E, n = geom.edges, geom.n          # E[:, 0] < E[:, 1]: (E1, E0) is strictly lower
    rows = np.r_[E[:, 1], np.arange(n)].astype(np.int64)
    cols = np.r_[E[:, 0], np.arange(n)].astype(np.int64)
    p = amd_order(cvxopt.spmatrix(1.0, rows, cols, (n, n)))
    pos = np.empty(n, dtype=np.int64)
    pos[p] = np.arange(n)
    return pos


@dataclass
class _ConstraintRows:
    """The kc constraint rows of an angle system, sum_c sign_c alpha_c = base (mod period)
    (ch. 5.2): the rows of `constraint_angle_rows`, then one row per corner of a soft kept
    region (its angle at the flat target's, no branch).

    r, c, v : (t,) int64, int64, float64 triplets (row, corner, sign)
    base : (kc,) float64 theta - pi_count pi
    period : (kc,) float64 2 pi, pi (between lines, whose direction flips) or 0 (no branch)
    long_path : (kc,) bool rows along a path with more than one inner vertex
    src : (kc,) object constraint name; hard : (kc,) bool; weight : (kc,) float64
    """
    r: np.ndarray
    c: np.ndarray
    v: np.ndarray
    base: np.ndarray
    period: np.ndarray
    long_path: np.ndarray
    src: np.ndarray
    hard: np.ndarray
    weight: np.ndarray


@dataclass
class _AngleSystem:
    """One island's angle rows and what their elimination needs (ch. 5.1), built once and
    solved once per choice of branches.

    target : (3M,) float64 rescaled targets alpha* (kept corners: their fixed angle)
    free : (3M,) bool corners that are unknowns; fcols : their indices
    cv : (3M,) int64 vertex of each corner; n, M : vertex and face counts
    A_lin : (k0 + kc, 3M) csr vertex rows (interior vertices `iv`, k0 of them) then the
        constraint rows `rows`; A_con : its last kc rows
    wheel_v : (w,) vertices with a wheel row; w_of (h,) the wheel row of corner cw (h,);
        c_next, c_prev : (h,) the face's next and previous corner of cw
    tf : faces with a triangle row; fr (p,) the free corners (positions in fcols) of those
        faces, frow (p,) their face's position in tf, t_vals (p,) their targets,
        t_norm (len(tf),) the norm of each face's triangle row in relative errors
    g_t : (M,) triangle rows' right-hand side in the changes alpha - alpha*
    mean_angle : mean free target, the unit of soft weights
    pos : (n,) position of each vertex in the elimination order (`vertex_order`)
    reduction : the island's `Reduction`, for naming kept regions in errors
    """
    target: np.ndarray
    free: np.ndarray
    fcols: np.ndarray
    cv: np.ndarray
    n: int
    M: int
    A_lin: object
    A_con: object
    iv: np.ndarray
    k0: int
    rows: _ConstraintRows
    wheel_v: np.ndarray
    w_of: np.ndarray
    cw: np.ndarray
    c_next: np.ndarray
    c_prev: np.ndarray
    tf: np.ndarray
    fr: np.ndarray
    frow: np.ndarray
    t_vals: np.ndarray
    t_norm: np.ndarray
    g_t: np.ndarray
    mean_angle: float
    pos: np.ndarray
    reduction: object


def _check_angles(alpha3d: np.ndarray) -> None:
    """Raise MeshError for (3M,) 3D corner angles below MIN_ANGLE (slivers)."""
    small = alpha3d < MIN_ANGLE
    if small.any():
        raise MeshError(f"island has {int(small.sum() // 1)} corner angles below "
                        f"{MIN_ANGLE:g} rad (nearly degenerate triangles): angle-based "
                        "flattening cannot preserve them; dissolve degenerate geometry or "
                        "use LSCM")


def _kept_corners(reduction, M: int) -> tuple[np.ndarray, np.ndarray, list]:
    """Corners of kept regions (ch. 5.2): a hard region's corners leave the unknowns, fixed
    at the flat target's angles; a soft region's get soft rows towards them.

    Returns free (3M,) bool, fixed_value (3M,) float64 (0 at free corners) and a list of
    (corner, target angle, source, weight) of soft region corners.
    """
    free = np.ones(3 * M, dtype=bool)
    fixed_value = np.zeros(3 * M)
    soft_corner = []
    if reduction is not None:
        for tri in reduction.triangles:
            w = tri.target[:, 0] + 1j * tri.target[:, 1]
            ang = _triangle_angles(w[None])[0]
            cs = 3 * tri.face + np.arange(3)
            if tri.hard:
                free[cs] = False
                fixed_value[cs] = ang
            elif tri.weight > 0:
                soft_corner += [(int(c), float(a), tri.source, tri.weight)
                                for c, a in zip(cs, ang)]
    return free, fixed_value, soft_corner


def _rescaled_targets(alpha3d, cv, interior, free, fixed_value, reduction) -> np.ndarray:
    """(3M,) targets alpha* (ch. 5.1): the free 3D angles (3M,) around an interior vertex
    (interior (n,) bool; cv (3M,) corner vertex) rescaled to share 2 pi minus the kept
    corners' fixed_value (3M,); boundary vertices keep their 3D angles.

    Raises ConstraintError naming the kept regions that use 2 pi or more at a vertex.
    """
    n = len(interior)
    free_sum = np.bincount(cv, weights=np.where(free, alpha3d, 0.0), minlength=n)
    fixed_sum = np.bincount(cv, weights=np.where(free, 0.0, fixed_value), minlength=n)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(interior & (free_sum > 0), (2 * np.pi - fixed_sum) / free_sum, 1.0)
    if (scale <= 0).any():
        bad = np.flatnonzero(scale <= 0)
        names = _region_names(reduction, bad, cv, free)
        raise ConstraintError(f"kept regions {quoted(names)} already use 2 pi or "
                              f"more around {len(bad)} interior vertices (first "
                              f"{listing(bad.tolist())}): no angle is left for the rest of "
                              "the surface there; shrink or unmark a region around them", names)
    return np.where(free, alpha3d * scale[cv], fixed_value)


def _constraint_rows(geom: MeshGeometry, reduction, corners: _Corners, n_real: int,
                     soft_corner: list) -> _ConstraintRows:
    """The constraint rows (ch. 5.2) of the island's reduction and its soft region corners;
    paths between edges run over the real island (the first n_real vertices), not the hole
    fans."""
    crow_r, crow_c, crow_v, bases, periods, long_path, src, hard, weight = ([] for _ in range(9))
    if reduction is not None:
        F = geom.F
        finder = _PathFinder(MeshGeometry(geom.V[:n_real], F[:_real_faces(F, n_real)]))
        for r, (terms, npi, theta, period, name, h, w) in enumerate(
                constraint_angle_rows(reduction, corners, finder, geom.V)):
            cs = np.fromiter(terms.keys(), dtype=np.int64)
            sg = np.fromiter(terms.values(), dtype=np.float64)
            crow_r += [r] * len(cs); crow_c += cs.tolist(); crow_v += sg.tolist()
            bases.append(theta - npi * np.pi); periods.append(period)
            long_path.append(npi > 1)
            src.append(name); hard.append(h); weight.append(w)
        for c, a, name, w in soft_corner:
            crow_r.append(len(bases)); crow_c.append(c); crow_v.append(1.0)
            bases.append(a); periods.append(0.0); long_path.append(False)
            src.append(name); hard.append(False); weight.append(w)
    return _ConstraintRows(np.asarray(crow_r, dtype=np.int64), np.asarray(crow_c, dtype=np.int64),
                           np.asarray(crow_v, dtype=np.float64),
                           np.array(bases, dtype=np.float64), np.array(periods, dtype=np.float64),
                           np.array(long_path, dtype=bool), np.array(src, dtype=object),
                           np.array(hard, dtype=bool), np.array(weight, dtype=np.float64))


def _linear_rows(cv: np.ndarray, interior: np.ndarray, rows: _ConstraintRows, M: int):
    """Linear rows A alpha = g over the (3M,) corners: a vertex row (angle sum 2 pi) per
    interior vertex (in vertex order), then the constraint rows: (k0 + kc, 3M) csr."""
    import scipy.sparse as sp
    iv = np.flatnonzero(interior)
    vrow = np.full(len(interior), -1)
    vrow[iv] = np.arange(len(iv))
    ci = np.flatnonzero(interior[cv])
    k0 = len(iv)
    A_lin = sp.csr_matrix((np.r_[np.ones(len(ci)), rows.v],
                           (np.r_[vrow[cv[ci]], rows.r + k0], np.r_[ci, rows.c])),
                          shape=(k0 + len(rows.base), 3 * M))
    return A_lin


def _angle_system(target, free, cv, interior, A_lin, rows, pos, reduction) -> _AngleSystem:
    """Index the wheel rows and the triangle elimination of an angle system (ch. 5.1).

    Wheel rows sit at interior vertices whose faces are not all kept; triangle rows at faces
    with a free corner, each as its unit row t_f / |t_f| over the free corners in relative
    errors (t_f the targets), so that the projector onto its complement is I - t t^T.
    """
    n, M = len(interior), len(free) // 3
    iv = np.flatnonzero(interior)
    fcols = np.flatnonzero(free)
    face = np.arange(3 * M) // 3
    wheel_v = np.flatnonzero(interior & (np.bincount(cv, weights=free, minlength=n) > 0))
    wrow = np.full(n, -1)
    wrow[wheel_v] = np.arange(len(wheel_v))
    cw = np.flatnonzero(wrow[cv] >= 0)
    tri_free = free.reshape(M, 3).any(axis=1)
    tf = np.flatnonzero(tri_free)
    fr = np.flatnonzero(tri_free[face[fcols]])
    t_vals = target[fcols[fr]]
    frow = np.searchsorted(tf, face[fcols[fr]])
    return _AngleSystem(
        target=target, free=free, fcols=fcols, cv=cv, n=n, M=M, A_lin=A_lin,
        A_con=A_lin[len(iv):], iv=iv, k0=len(iv), rows=rows, wheel_v=wheel_v,
        w_of=wrow[cv[cw]], cw=cw, c_next=3 * face[cw] + (cw % 3 + 1) % 3,
        c_prev=3 * face[cw] + (cw % 3 + 2) % 3, tf=tf, fr=fr, frow=frow, t_vals=t_vals,
        t_norm=np.sqrt(np.bincount(frow, weights=t_vals ** 2, minlength=len(tf))),
        g_t=np.pi - target.reshape(M, 3).sum(axis=1),
        mean_angle=float(target[free].mean()) if free.any() else 1.0, pos=pos,
        reduction=reduction)


def _branches(s: _AngleSystem, x: np.ndarray) -> np.ndarray:
    """(kc,) constraint targets theta (mod period) on the branch nearest to the (3M,)
    angles x: each row's direction difference is only defined modulo 2 pi (pi between
    lines)."""
    cur = s.A_con @ x
    periods, bases = s.rows.period, s.rows.base
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(periods > 0, np.round((cur - bases) / np.where(periods > 0, periods,
                                                                     1.0)), 0.0)
    return bases + periods * k


def _wheel_rows(s: _AngleSystem, x: np.ndarray):
    """The sine-law wheel rows linearised at the (3M,) angles x (ch. 5.1): A_w (w, 3M)
    with cot(alpha_next), -cot(alpha_prev), and s_x (w,) the log sine ratio sum at x."""
    import scipy.sparse as sp
    cot_n, cot_p = 1 / np.tan(x[s.c_next]), 1 / np.tan(x[s.c_prev])
    A_w = sp.csr_matrix((np.r_[cot_n, -cot_p],
                         (np.r_[s.w_of, s.w_of], np.r_[s.c_next, s.c_prev])),
                        shape=(len(s.wheel_v), 3 * s.M))
    s_x = np.bincount(s.w_of, weights=np.log(np.sin(x[s.c_next])) -
                      np.log(np.sin(x[s.c_prev])), minlength=len(s.wheel_v))
    return A_w, s_x


def _check_empty_rows(s: _AngleSystem, empty, rhs, hard_use, src_use) -> None:
    """Raise ConstraintError for hard rows without an unknown that do not hold already (a
    constraint inside a kept region asking for another angle than the region's shape).

    empty : (k,) bool rows without a free corner; rhs (k,) their misses; hard_use,
    src_use (k,) the rows' kinds and names ("" for vertex rows)
    """
    bad = empty & hard_use & (np.abs(rhs) > ANGLE_TOL)
    if bad.any():
        names = sorted(set(src_use[bad]) - {""} |
                       set(_region_names(s.reduction, np.arange(s.n), s.cv, s.free)))
        raise ConstraintError(
            f"constraints {quoted(names)} prescribe angles inside "
            "a kept region that its shape does not have: move the chain out of "
            "the region or unmark those faces", names)


def _relative_rows(s: _AngleSystem, A_f, is_hard, w_all):
    """Rows B of B r = rhs in relative errors r = (alpha - alpha*) / alpha* of the free corners:
    C = A diag(alpha*) (ch. 5.1), and one slack unknown per soft row, scaled so that
    a miss of one mean angle costs like one corner changed by its own size.

    A_f (k, len(fcols)) the non-empty rows over the free corners, is_hard (k,) and
    w_all (k,) their kinds and weights. Returns B (k, len(fcols) + soft rows) csr.
    """
    import scipy.sparse as sp
    # C = A diag(alpha*): each stored entry scaled by its column's target (no product)
    B = sp.csr_matrix(A_f, copy=True)
    B.data *= s.target[s.fcols][B.indices]
    soft = ~is_hard
    ns = int(soft.sum())
    if ns:
        omega = np.minimum(w_all[soft], MAX_SOFT_WEIGHT) / s.mean_angle ** 2
        slack = sp.csr_matrix((-1 / np.sqrt(omega), (np.flatnonzero(soft), np.arange(ns))),
                              shape=(B.shape[0], ns))
        B = sp.hstack([B, slack]).tocsr()
    return B


def _triangle_elimination(s: _AngleSystem, width: int):
    """Tm (width, len(tf)) csc, the unit triangle rows as columns over the relative-error
    unknowns (slacks have none), and r0 (width,) the least-norm part that meets the
    triangle rows alone."""
    import scipy.sparse as sp
    Tm = sp.csc_matrix((s.t_vals / s.t_norm[s.frow], (s.fr, s.frow)), shape=(width, len(s.tf)))
    return Tm, Tm @ (s.g_t[s.tf] / s.t_norm)


def _row_ordering(s: _AngleSystem, n_use: int, keep: np.ndarray) -> np.ndarray:
    """Elimination order of the Schur complement's rows: a vertex's vertex and wheel rows
    together in the vertex graph's order (ch. 8.2), constraint rows last, like a separator.

    n_use : vertex plus active constraint rows; keep : (n_use + w,) bool non-empty rows
    """
    k0 = s.k0
    row_v = np.r_[s.iv, np.full(n_use - k0, -1), s.wheel_v][keep]
    kind = np.r_[np.zeros(k0), np.zeros(n_use - k0), np.ones(len(s.wheel_v))]
    key = np.where(row_v >= 0, 2.0 * s.pos[np.maximum(row_v, 0)] + kind[keep],
                   2.0 * s.n + np.arange(len(row_v)))
    return np.argsort(key, kind="stable")


def _regularised_solve(S, rhs, ordering, timings: dict, suffix: str):
    """Solve the (k,k) Schur complement S lam = rhs (k,) with a relative regularisation
    and proximal-point refinement towards it vanishing; returns lam (k,) and the
    refinement steps taken. Records factor/solve seconds in timings under suffix."""
    import scipy.sparse as sp
    from .linalg import factor_positive_definite
    t3 = time.perf_counter()
    delta = REGULARISATION * float(S.diagonal().mean())
    fac = factor_positive_definite(S + delta * sp.eye(S.shape[0]), ordering=ordering)
    t4 = time.perf_counter()
    timings[f"factor{suffix}"] = t4 - t3
    # two steps reach the rounding floor (1e-14 relative) on consistent systems; stop when a
    # step no longer halves the residual (the floor, or what contradictory rows cannot
    # meet) or when the rows hold 1000 times tighter than ANGLE_TOL: res is exactly the
    # angle rows' miss C r - d in radians, nothing is gained below that
    lam = fac.solve(rhs)
    last = np.inf
    steps = 0
    for steps in range(REFINEMENT_STEPS):
        res = rhs - S @ lam
        now = float(np.abs(res).max())
        if now > 0.5 * last or now <= 1e-3 * ANGLE_TOL:
            break
        lam, last = lam + fac.solve(res), now
    timings[f"solve{suffix}"] = time.perf_counter() - t4
    return lam, steps


def _least_norm(s: _AngleSystem, active, g_con, iters: int, tag: str, counts: dict,
                timings: dict) -> np.ndarray:
    """(3M,) flattened angles: least-norm relative change meeting the triangle, vertex and
    wheel rows and the constraint rows `active` (kc,) bool at targets g_con (kc,) (ch. 5.1),
    re-linearising the wheel rows `iters` times. tag names the timings and counts."""
    import scipy.sparse as sp
    k0, rows = s.k0, s.rows
    x = s.target.copy()
    use = np.r_[np.ones(k0, dtype=bool), active]
    A_use = s.A_lin[use]
    g_use = np.r_[np.full(k0, 2 * np.pi), g_con][use]
    hard_use = np.r_[np.ones(k0, dtype=bool), rows.hard][use]
    w_use = np.r_[np.ones(k0), rows.weight][use]
    src_use = np.r_[np.full(k0, "", dtype=object), rows.src][use]
    for it in range(max(1, iters)):
        suffix = f"{tag}{it or ''}"
        t2 = time.perf_counter()
        A_w, s_x = _wheel_rows(s, x)
        A = sp.vstack([A_use, A_w]).tocsr()
        rhs = np.r_[g_use, A_w @ x - s_x] - A @ s.target
        is_hard = np.r_[hard_use, np.ones(len(s.wheel_v), dtype=bool)]
        A_f = A if len(s.fcols) == 3 * s.M else A[:, s.fcols]
        empty = np.diff(A_f.indptr) == 0
        if it == 0:
            _check_empty_rows(s, empty[:len(g_use)], rhs[:len(g_use)], hard_use, src_use)
            if tag == "":
                # more equations than unknowns need not contradict (a closed chain's last
                # turning angle follows from the others): the regularised solve finds out,
                # and a miss is raised by `_checked_solution` with these counts
                counts["hard_equations"] = int((~empty & is_hard).sum()) + len(s.tf)
        keep = ~empty
        B = _relative_rows(s, A_f[keep], is_hard[keep],
                           np.r_[w_use, np.ones(len(s.wheel_v))][keep])
        Tm, r0 = _triangle_elimination(s, B.shape[1])
        # S = B P B^T with P = I - Tm Tm^T: as B B^T - G G^T, G = B Tm (one column per
        # face), which multiplies B's own sparsity instead of the denser B P's (the
        # projection spreads each row over whole faces)
        G = (B @ Tm).tocsr()
        S = (B @ B.T - G @ G.T).tocsr()
        rhs_s = rhs[keep] - B @ r0
        timings[f"assemble{suffix}"] = time.perf_counter() - t2
        lam = np.zeros(S.shape[0])
        if S.shape[0]:
            lam, steps = _regularised_solve(S, rhs_s, _row_ordering(s, len(g_use), keep),
                                            timings, suffix)
            counts[f"refinement_steps{suffix}"] = steps
        r = r0 + B.T @ lam - Tm @ (G.T @ lam)
        x = s.target.copy()
        x[s.fcols] = s.target[s.fcols] * (1 + r[:len(s.fcols)])
        if not np.isfinite(x).all():
            from .errors import non_finite
            raise non_finite(rows.src, "angles")
    return x


def _solve_branches(s: _AngleSystem, iterations: int, counts: dict, timings: dict):
    """Flattened angles x (3M,) and the constraint targets g_con (kc,) on their branches.

    A row between nearby edges takes the branch nearest to the rescaled targets. Along a
    longer path the targets' direction difference is off by the curvature the path passes
    (177 degrees against 26 in the flattening, measured on camelhead), so those rows take
    the branch nearest to a flattening without them: one more factorization.
    """
    long_path = s.rows.long_path
    x = s.target
    if long_path.any():
        x = _least_norm(s, ~long_path, _branches(s, s.target), 1, "_branch", counts, timings)
    g_con = _branches(s, x)
    x = _least_norm(s, np.ones(len(long_path), dtype=bool), g_con, iterations, "", counts,
                    timings)
    return x, g_con


def _checked_solution(s: _AngleSystem, x, g_con, counts: dict, timings: dict) -> AngleSolution:
    """The AngleSolution of the (3M,) angles x, with every row's residual.

    Raises ConstraintError / MeshError (`_angle_contradiction`) when a hard row misses by
    more than ANGLE_TOL.
    """
    k0, M, rows = s.k0, s.M, s.rows
    hard, src = rows.hard, rows.src
    g_lin = np.r_[np.full(k0, 2 * np.pi), g_con]
    res_lin = np.abs(s.A_lin @ x - g_lin)
    res_t = np.abs(x.reshape(M, 3).sum(axis=1) - np.pi)
    base = float(max(res_lin[:k0].max(initial=0.0), res_t.max(initial=0.0)))
    row_res = res_lin[k0:]
    log_sin = np.log(np.maximum(np.sin(x), 1e-300))
    s_fin = np.bincount(s.w_of, weights=log_sin[s.c_next] - log_sin[s.c_prev],
                        minlength=len(s.wheel_v))
    bad_rows = np.flatnonzero(hard & (row_res > ANGLE_TOL))
    if bad_rows.size or base > ANGLE_TOL:
        touched = np.zeros(3 * M, dtype=bool)
        touched[np.isin(s.cv, s.iv[res_lin[:k0] > ANGLE_TOL])] = True
        touched[np.repeat(res_t > ANGLE_TOL, 3)] = True
        near = np.array([touched[s.A_lin[k0 + i].indices].any() for i in range(len(hard))],
                        dtype=bool)
        raise _angle_contradiction(src, hard, near, bad_rows,
                                   float(max(row_res[hard].max(initial=0.0), base)), counts,
                                   s.iv[res_lin[:k0] > ANGLE_TOL])
    warnings = []
    if counts.get("hard_equations", 0) > counts["unknowns"]:
        warnings.append(f"over-determined angle system: {counts['hard_equations']} hard "
                        f"equations ({_count_text(counts)}) for {counts['unknowns']} unknown "
                        "angles; they are dependent and all hold")
    angles = x.reshape(M, 3)
    if (angles < MIN_FLAT_ANGLE).any():
        k = int((angles < MIN_FLAT_ANGLE).sum())
        warnings.append(f"{k} flattened angles below {MIN_FLAT_ANGLE:g} rad, lowest "
                        f"{float(angles.min()):.2g} (the constraints ask for more turning than "
                        "the linearised angle solve can spread, ch. 5.1): clamped for the "
                        "position rebuild, expect distortion near the constraints")
    return AngleSolution(angles, s.target.reshape(M, 3), s.free.reshape(M, 3), counts, base,
                         float(row_res[hard].max(initial=0.0)),
                         float(np.abs(s_fin).max(initial=0.0)), src, row_res, warnings,
                         timings)


def flatten_angles(geom: MeshGeometry, reduction=None, n_real: int | None = None,
                   iterations: int = 1, order: np.ndarray | None = None) -> AngleSolution:
    """LinABF flattened angles of a disc-like (hole-filled) island, with constraint rows.

    Parameters
    ----------
    geom : MeshGeometry of the island, holes already closed (one boundary loop)
    reduction : `constraints.reduce.Reduction` of the island's constraints, or None
    n_real : vertices of the real island (the rest are hole-fan centres), default all
    iterations : linearisations of the sine law; 1 is LinABF (ch. 5.1), each further one
        re-linearises the wheel rows at the previous solution (one more factorization)
    order : (n,) `vertex_order(geom)`, or None to compute it here

    Returns
    -------
    AngleSolution

    Raises
    ------
    MeshError for nearly degenerate triangles; ConstraintError (naming the constraints) for
    an over-determined or contradictory set of hard constraints.
    """
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    F, n, M = geom.F, geom.n, geom.m
    n_real = n if n_real is None else n_real
    alpha3d = geom.angles.ravel().copy()
    _check_angles(alpha3d)
    if order is None:
        t1 = time.perf_counter()
        order = vertex_order(geom)
        timings["order"] = time.perf_counter() - t1
    corners = _Corners(F, n)
    interior = np.ones(n, dtype=bool)
    interior[geom.boundary_vertices] = False
    free, fixed_value, soft_corner = _kept_corners(reduction, M)
    target = _rescaled_targets(alpha3d, corners.vertex, interior, free, fixed_value, reduction)
    timings["setup"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    rows = _constraint_rows(geom, reduction, corners, n_real, soft_corner)
    A_lin = _linear_rows(corners.vertex, interior, rows, M)
    timings["rows"] = time.perf_counter() - t1
    s = _angle_system(target, free, corners.vertex, interior, A_lin, rows, order, reduction)
    counts = dict(triangle=len(s.tf), vertex=s.k0, wheel=len(s.wheel_v),
                  constraint=int(rows.hard.sum()), soft=int((~rows.hard).sum()),
                  unknowns=len(s.fcols))
    x, g_con = _solve_branches(s, iterations, counts, timings)
    sol = _checked_solution(s, x, g_con, counts, timings)
    timings["angles"] = time.perf_counter() - t0
    return sol


def _angle_contradiction(src, hard, near, bad_rows, worst, counts, vertices):
    """The error for an angle solve whose hard rows do not hold, naming what to change.

    src, hard (k,) the constraint rows' names and kinds; near (k,) rows touching a missed
    vertex or triangle row; bad_rows: hard constraint rows that miss; worst: the largest
    miss, radians; counts: `flatten_angles`' row counts; vertices: interior vertices whose
    angle sum misses. Hard constraint rows that miss are a contradiction; when only the
    triangle and vertex sums miss, the hard constraints there are, or else the soft ones
    there (a soft row cannot contradict: they are then too stiff for the regularised
    solve), or else no constraint is involved and the triangles are (a MeshError).
    """
    from .errors import listing, quoted
    size = (f"angle system: {counts.get('hard_equations', 0)} equations for "
            f"{counts['unknowns']} unknown angles")
    names = sorted(set(src[bad_rows])) or sorted(set(src[hard & near]))
    if names:
        return ConstraintError(
            f"constraints {quoted(names)} ask for corner angles that cannot all hold (the "
            f"nearest flattening misses one by {np.degrees(worst):.2g} degrees): remove one "
            f"of them, make one soft (give it a weight) or change its angle ({size})", names)
    soft = sorted(set(src[~hard & near]))
    if soft:
        return ConstraintError(
            f"soft constraints {quoted(soft)} are too stiff for the angle solve: the angles "
            f"around vertices {listing(vertices.tolist())} miss their sum by "
            f"{np.degrees(worst):.2g} degrees; lower their weight or make them hard ({size})",
            soft)
    return MeshError(
        f"the angle solve cannot close the angles around vertices "
        f"{listing(vertices.tolist())} (off by {np.degrees(worst):.2g} degrees): the triangles "
        "there are nearly degenerate; dissolve them or use LSCM")


def _count_text(counts: dict) -> str:
    """'t triangle + v vertex + w wheel + c constraint' rows of an angle system."""
    parts = [f"{counts[k]} {k}" for k in ("triangle", "vertex", "wheel", "constraint")]
    if counts["soft"]:
        parts.append(f"{counts['soft']} soft")
    return " + ".join(parts)


def _real_faces(F, n_real) -> int:
    """Number of leading faces that use real vertices only (hole fans come last)."""
    virtual = (F >= n_real).any(axis=1)
    return int(np.argmax(virtual)) if virtual.any() else len(F)


def _region_names(reduction, vertices, cv, free) -> list[str]:
    if reduction is None:
        return []
    at = np.isin(cv, vertices) & ~free
    faces = set((np.flatnonzero(at) // 3).tolist())
    return sorted({t.source for t in reduction.triangles if t.hard and t.face in faces})


# ----------------------------------------------------------------------------- the method

@dataclass(frozen=True)
class ABFSettings:
    """Options of `linabf`.

    fill_holes : close inner boundary loops with virtual fans, flattened with the island
    iterations : sine-law linearisations (1: LinABF, ch. 5.1)
    """
    fill_holes: bool = True
    iterations: int = 1


@records_backend
def linabf(V, F, b=None, bc=None, rows=None, geom=None, return_angles: bool = False,
           **options):
    """Angle-based unwrap of one disc-like island: LinABF angles, then LSCM positions.

    Parameters
    ----------
    V : (n,3) float64 vertex positions
    F : (m,3) int triangles (one connected, consistently oriented, manifold piece with a
        boundary; several boundary loops are closed by virtual fans for the solve)
    b : (k,) int pinned vertices, or None/empty (two far-apart boundary vertices are pinned
        for the rebuild; on a planar triangulation their choice does not matter)
    bc : (k,2) float64 UV positions of the pins
    rows : `rows.IslandRows` of the island's constraints (ch. 5.2, `constraints.compile`)
    geom : MeshGeometry of (V, F) when the caller built it already
    return_angles : also return the `AngleSolution` (flattened angles, row counts and
        angle-space residuals of every row)
    options : fields of `ABFSettings`

    Returns
    -------
    UV : (n,2) float64
    info : SolveInfo (method "ABF"; timings per phase; with constraints a note with the
        angle system's size and angle-space residuals)
    angles : AngleSolution, only with return_angles

    Raises
    ------
    MeshError for an island that cannot be unwrapped (including nearly degenerate
    triangles); ConstraintError naming over-determined or contradictory hard constraints.
    """
    from .assemble import row_vertices
    from .constrained import ConstrainedQuadratic, ordered, rows_last
    from .info import SolveInfo
    from .lscm import (ConstrainedLSCM, conformal_energy_matrix, report_flips,
                       solve_constrained)
    from .pins import euclidean_distance, island_pins, two_pins
    t0 = time.perf_counter()
    opt = ABFSettings(**options)
    geom = MeshGeometry(V, F) if geom is None else geom
    geom.check_disc_like()
    n_real, m_real = geom.n, geom.m
    b, bc, warnings = island_pins(geom.V, b, bc, rows)
    reduction = rows
    if rows is not None:
        chains = list(rows.notes.get("angles", ()))
        if chains:
            warnings.append(f"ABF prescribes angles only: lengths along the chains "
                            f"{quoted(chains)} are not controlled by the angle "
                            "solve (paper ch. 5.3)")
    n_user_pins = len(b)
    zc = bc[:, 0] + 1j * bc[:, 1]
    weight = np.ones(m_real)
    work = geom
    if opt.fill_holes and len(geom.boundary_loops) > 1:
        mean_area = geom.areas.mean()
        work = MeshGeometry(*geom.filled_holes())
        weight = np.concatenate([weight, mean_area / work.areas[m_real:]])
    timings = {"checks": time.perf_counter() - t0}

    t1 = time.perf_counter()
    order = vertex_order(work)
    timings["order"] = time.perf_counter() - t1
    sol = flatten_angles(work, reduction, n_real, opt.iterations, order)
    warnings += sol.warnings
    if reduction is not None:
        c = sol.counts
        warnings.append(
            f"ABF angle system: {c['hard_equations']} hard equations ({_count_text(c)}) for "
            f"{c['unknowns']} unknown angles; constraint rows hold to "
            f"{sol.constraint_residual:.1e} rad, the linearised sine law leaves "
            f"{sol.sine_residual:.1e}")
    timings.update({f"abf_{k}": v for k, v in sol.timings.items()})

    t1 = time.perf_counter()
    b, zc = two_pins(geom, b, zc, euclidean_distance, warnings)
    # the rebuild's triangles: flattened angles, kept away from 0 and renormalised to pi
    ang = np.maximum(sol.angles, MIN_FLAT_ANGLE)
    ang = ang * (np.pi / ang.sum(axis=1, keepdims=True))
    H = conformal_energy_matrix(work, weight, cotangents=1 / np.tan(ang))
    # with rows their vertices go last: the constrained solve reuses this factor
    # (`ConstrainedQuadratic`'s rows-last path)
    plain = ConstrainedQuadratic(H, b, factor=ordered(order) if rows is None else
                                 rows_last(row_vertices(rows, work.F), order))
    z = plain.unconstrained(zc=zc)
    timings["rebuild"] = time.perf_counter() - t1
    if rows is not None:
        local: list[str] = []
        problem = ConstrainedLSCM(work, b, zc, rows, n_real, m_real, n_user_pins)
        z = solve_constrained(problem, H, z, local, timings, plain.factor)
        warnings += [s.replace("by LSCM", "by ABF") for s in local]
    UV = np.column_stack([z.real, z.imag])[:n_real]
    flipped = report_flips(UV, geom.F, warnings, "ABF")
    info = SolveInfo("ABF", time.perf_counter() - t0, b, warnings, timings, [], flipped)
    return (UV, info, sol) if return_angles else (UV, info)
