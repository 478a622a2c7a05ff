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
as B B^T - G G^T (G = B times the unit triangle rows) and factored once by SuperLU
(`solvers.linalg`) in an elimination order of the vertex graph computed once and shared with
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
def vertex_order(geom: MeshGeometry) -> np.ndarray:
    """(n,) position of each vertex in a fill-reducing elimination order of the mesh's
    vertex graph: SuperLU's minimum degree on the pattern of a graph Laplacian (ch. 8.2).

    The angle system has two rows per interior vertex coupled like the vertex graph and the
    rebuild one complex unknown per vertex, so one order serves both: ordering the
    400k x 400k angle system itself took a third of its 9 s factorization at 200k vertices
    (measured), ordering the 200k graph once and expanding it costs less than that. Only the
    ordering is kept; the (cheap, real) factorization that computes it is dropped.
    """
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
    import scipy.sparse as sp
    from .linalg import factor_positive_definite
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    warnings: list[str] = []
    F, n, M = geom.F, geom.n, geom.m
    n_real = n if n_real is None else n_real
    alpha3d = geom.angles.ravel().copy()
    small = alpha3d < MIN_ANGLE
    if small.any():
        raise MeshError(f"island has {int(small.sum() // 1)} corner angles below "
                        f"{MIN_ANGLE:g} rad (nearly degenerate triangles): angle-based "
                        "flattening cannot preserve them; dissolve degenerate geometry or "
                        "use LSCM")
    if order is None:
        t1 = time.perf_counter()
        order = vertex_order(geom)
        timings["order"] = time.perf_counter() - t1
    pos = order
    corners = _Corners(F, n)
    cv = corners.vertex
    interior = np.ones(n, dtype=bool)
    interior[geom.boundary_vertices] = False

    # kept regions: their corners leave the unknowns, fixed at the flat target's angles
    free = np.ones(3 * M, dtype=bool)
    fixed_value = np.zeros(3 * M)
    soft_corner = []        # (corner, target, source, weight) of soft regions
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
    # rescaling (ch. 5.1): free angles around an interior vertex share 2 pi minus the kept ones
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
    target = np.where(free, alpha3d * scale[cv], fixed_value)
    timings["setup"] = time.perf_counter() - t0

    # linear rows A alpha = g: vertex rows then constraint rows (triangle rows apart)
    t1 = time.perf_counter()
    iv = np.flatnonzero(interior)
    vrow = np.full(n, -1)
    vrow[iv] = np.arange(len(iv))
    at_interior = interior[cv]
    ci = np.flatnonzero(at_interior)
    rows_v = (vrow[cv[ci]], ci, np.ones(len(ci)))
    g_v = np.full(len(iv), 2 * np.pi)
    k0 = len(iv)
    crow_r, crow_c, crow_v, g_c, src, hard, weight = [], [], [], [], [], [], []
    bases, periods, long_path = [], [], []
    if reduction is not None:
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
    kc = len(bases)
    src = np.array(src, dtype=object)
    hard = np.array(hard, dtype=bool)
    weight = np.array(weight, dtype=np.float64)
    bases, periods = np.array(bases, dtype=np.float64), np.array(periods, dtype=np.float64)
    long_path = np.array(long_path, dtype=bool)
    A_lin = sp.csr_matrix((np.r_[rows_v[2], np.asarray(crow_v, dtype=np.float64)],
                           (np.r_[rows_v[0], np.asarray(crow_r, dtype=np.int64) + k0],
                            np.r_[rows_v[1], np.asarray(crow_c, dtype=np.int64)])),
                          shape=(k0 + kc, 3 * M))
    A_con = A_lin[k0:]

    def branches(x):
        """Constraint targets theta (mod period) on the branch nearest to the angles x:
        each row's direction difference is only defined modulo 2 pi (pi between lines)."""
        cur = A_con @ x
        with np.errstate(invalid="ignore", divide="ignore"):
            k = np.where(periods > 0, np.round((cur - bases) / np.where(periods > 0, periods,
                                                                         1.0)), 0.0)
        return bases + periods * k
    # triangle rows: faces with a free corner
    tri_free = free.reshape(M, 3).any(axis=1)
    # (their right-hand side in the changes e = alpha - alpha*)
    g_t = np.pi - target.reshape(M, 3).sum(axis=1)
    timings["rows"] = time.perf_counter() - t1

    fcols = np.flatnonzero(free)
    face = np.arange(3 * M) // 3
    # wheel rows at interior vertices whose faces are not all kept
    wheel_v = np.flatnonzero(interior & (np.bincount(cv, weights=free, minlength=n) > 0))
    wrow = np.full(n, -1)
    wrow[wheel_v] = np.arange(len(wheel_v))
    cw = np.flatnonzero(wrow[cv] >= 0)                 # corners at a wheel vertex
    c_next = 3 * face[cw] + (cw % 3 + 1) % 3
    c_prev = 3 * face[cw] + (cw % 3 + 2) % 3
    mean_angle = float(target[free].mean()) if free.any() else 1.0
    # triangle elimination: unit row t_f / |t_f| of each face over its free corners
    tf = np.flatnonzero(tri_free)
    fr = np.flatnonzero(tri_free[face[fcols]])
    t_vals = target[fcols[fr]]
    frow = np.searchsorted(tf, face[fcols[fr]])
    t_norm = np.sqrt(np.bincount(frow, weights=t_vals ** 2, minlength=len(tf)))

    counts = dict(triangle=int(tri_free.sum()), vertex=k0, wheel=len(wheel_v),
                  constraint=int(hard.sum()), soft=int((~hard).sum()),
                  unknowns=len(fcols))

    def least_norm(active, g_con, iters, tag):
        """Flattened angles with the constraint rows `active` (kc,) bool at targets g_con."""
        x = target.copy()
        use = np.r_[np.ones(k0, dtype=bool), active]
        A_use = A_lin[use]
        g_use = np.r_[np.full(k0, 2 * np.pi), g_con][use]
        hard_use = np.r_[np.ones(k0, dtype=bool), hard][use]
        w_use = np.r_[np.ones(k0), weight][use]
        src_use = np.r_[np.full(k0, "", dtype=object), src][use]
        for it in range(max(1, iters)):
            t2 = time.perf_counter()
            cot_n, cot_p = 1 / np.tan(x[c_next]), 1 / np.tan(x[c_prev])
            A_w = sp.csr_matrix((np.r_[cot_n, -cot_p],
                                 (np.r_[wrow[cv[cw]], wrow[cv[cw]]], np.r_[c_next, c_prev])),
                                shape=(len(wheel_v), 3 * M))
            s_x = np.bincount(wrow[cv[cw]], weights=np.log(np.sin(x[c_next])) -
                              np.log(np.sin(x[c_prev])), minlength=len(wheel_v))
            A = sp.vstack([A_use, A_w]).tocsr()
            rhs = np.r_[g_use, A_w @ x - s_x] - A @ target
            is_hard = np.r_[hard_use, np.ones(len(wheel_v), dtype=bool)]
            # rows without an unknown must already hold (a constraint inside a kept region)
            A_f = A if len(fcols) == 3 * M else A[:, fcols]
            empty = np.diff(A_f.indptr) == 0
            if it == 0:
                bad = empty[:len(g_use)] & hard_use & (np.abs(rhs[:len(g_use)]) > ANGLE_TOL)
                if bad.any():
                    names = sorted(set(src_use[bad]) - {""} |
                                   set(_region_names(reduction, np.arange(n), cv, free)))
                    raise ConstraintError(
                        f"constraints {quoted(names)} prescribe angles inside "
                        "a kept region that its shape does not have: move the chain out of "
                        "the region or unmark those faces", names)
                n_hard = int((~empty & is_hard).sum()) + len(tf)
                if tag == "":
                    # more equations than unknowns need not contradict (a closed chain's
                    # last turning angle follows from the others): the regularised solve
                    # finds out, and a miss is raised below with these counts
                    counts["hard_equations"] = n_hard
            keep = ~empty
            # in relative errors r = (alpha - alpha*) / alpha*: C = A diag(alpha*)
            B = (A_f[keep] @ sp.diags(target[fcols])).tocsr()
            bB = rhs[keep]
            soft = ~is_hard[keep]
            ns = int(soft.sum())
            if ns:
                omega = np.minimum(np.r_[w_use, np.ones(len(wheel_v))][keep][soft],
                                   MAX_SOFT_WEIGHT) / mean_angle ** 2
                slack = sp.csr_matrix((-1 / np.sqrt(omega), (np.flatnonzero(soft),
                                                             np.arange(ns))),
                                      shape=(B.shape[0], ns))
                B = sp.hstack([B, slack]).tocsr()
            Tm = sp.csc_matrix((t_vals / t_norm[frow], (fr, frow)), shape=(B.shape[1], len(tf)))
            r0 = Tm @ (g_t[tf] / t_norm)
            # S = B P B^T with P = I - Tm Tm^T: as B B^T - G G^T, G = B Tm (one column per
            # face), which multiplies B's own sparsity instead of the denser B P's (the
            # projection spreads each row over whole faces): half the assembly at 200k
            G = (B @ Tm).tocsr()
            S = (B @ B.T - G @ G.T).tocsr()
            rhs_s = bB - B @ r0
            t3 = time.perf_counter()
            timings[f"assemble{tag}{it or ''}"] = t3 - t2
            lam = np.zeros(S.shape[0])
            if S.shape[0]:
                delta = REGULARISATION * float(S.diagonal().mean())
                # rows in the vertex graph's elimination order (a vertex's vertex and
                # wheel rows together), constraint rows last, like a separator
                row_v = np.r_[iv, np.full(len(g_use) - k0, -1), wheel_v][keep]
                kind = np.r_[np.zeros(k0), np.zeros(len(g_use) - k0), np.ones(len(wheel_v))]
                key = np.where(row_v >= 0, 2.0 * pos[np.maximum(row_v, 0)] + kind[keep],
                               2.0 * n + np.arange(len(row_v)))
                fac = factor_positive_definite(S + delta * sp.eye(S.shape[0]),
                                               ordering=np.argsort(key, kind="stable"))
                t4 = time.perf_counter()
                timings[f"factor{tag}{it or ''}"] = t4 - t3
                # proximal-point refinement towards delta = 0: two steps reach the rounding
                # floor (1e-14 relative) on consistent systems; stop when a step no longer
                # halves the residual (the floor, or what contradictory rows cannot meet)
                # or when the rows hold 1000 times tighter than ANGLE_TOL: res is exactly
                # the angle rows' miss C r - d in radians, nothing is gained below that
                lam = fac.solve(rhs_s)
                last = np.inf
                steps = 0
                for steps in range(REFINEMENT_STEPS):
                    res = rhs_s - S @ lam
                    now = float(np.abs(res).max())
                    if now > 0.5 * last or now <= 1e-3 * ANGLE_TOL:
                        break
                    lam, last = lam + fac.solve(res), now
                timings[f"solve{tag}{it or ''}"] = time.perf_counter() - t4
                counts[f"refinement_steps{tag}{it or ''}"] = steps
            r = r0 + B.T @ lam - Tm @ (G.T @ lam)
            x = target.copy()
            x[fcols] = target[fcols] * (1 + r[:len(fcols)])
            if not np.isfinite(x).all():
                names = sorted(set(src))
                raise ConstraintError(f"the angle solve with constraints {quoted(names)} gave "
                                      "NaN or infinite angles: they ask for a degenerate "
                                      "flattening; remove or soften one of them", names)
        return x

    # Branches. A row between nearby edges takes the branch nearest to the rescaled targets.
    # Along a longer path the targets' direction difference is off by the curvature the path
    # passes (measured on camelhead: 177 degrees against 26 in the flattening), so those rows
    # take the branch nearest to a flattening without them: one more factorization.
    active = np.ones(kc, dtype=bool)
    x = target
    if long_path.any():
        x = least_norm(~long_path, branches(target), 1, "_branch")
    g_con = branches(x)
    x = least_norm(active, g_con, iterations, "")
    g_lin = np.r_[np.full(k0, 2 * np.pi), g_con]
    # residuals of the final angles
    res_lin = np.abs(A_lin @ x - g_lin)
    res_t = np.abs(x.reshape(M, 3).sum(axis=1) - np.pi)
    base = float(max(res_lin[:k0].max(initial=0.0), res_t.max(initial=0.0)))
    row_res = res_lin[k0:]
    log_sin = np.log(np.maximum(np.sin(x), 1e-300))
    s_fin = np.bincount(wrow[cv[cw]], weights=log_sin[c_next] - log_sin[c_prev],
                        minlength=len(wheel_v))
    bad_rows = np.flatnonzero(hard & (row_res > ANGLE_TOL))
    if bad_rows.size or base > ANGLE_TOL:
        touched = np.zeros(3 * M, dtype=bool)
        touched[np.isin(cv, iv[res_lin[:k0] > ANGLE_TOL])] = True
        touched[np.repeat(res_t > ANGLE_TOL, 3)] = True
        near = np.array([touched[A_lin[k0 + i].indices].any() for i in range(kc)],
                        dtype=bool)
        raise _angle_contradiction(src, hard, near, bad_rows,
                                   float(max(row_res[hard].max(initial=0.0), base)), counts,
                                   iv[res_lin[:k0] > ANGLE_TOL])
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
    timings["angles"] = time.perf_counter() - t0
    return AngleSolution(angles, target.reshape(M, 3), free.reshape(M, 3), counts, base,
                         float(row_res[hard].max(initial=0.0)),
                         float(np.abs(s_fin).max(initial=0.0)), src, row_res, warnings,
                         timings)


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
    from .constrained import ConstrainedQuadratic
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
    free = np.ones(work.n, dtype=bool)
    free[b] = False
    plain = ConstrainedQuadratic(H, free, ordering=order, pinned=b)
    z = plain.unconstrained(zc=zc)
    timings["rebuild"] = time.perf_counter() - t1
    if rows is not None:
        local: list[str] = []
        problem = ConstrainedLSCM(work, free, b, zc, rows, n_real, m_real, n_user_pins)
        z = solve_constrained(problem, H, z, local, timings, plain.factor)
        warnings += [s.replace("by LSCM", "by ABF") for s in local]
    UV = np.column_stack([z.real, z.imag])[:n_real]
    flipped = report_flips(UV, geom.F, warnings, "ABF")
    info = SolveInfo("ABF", time.perf_counter() - t0, b, warnings, timings, [], flipped)
    return (UV, info, sol) if return_angles else (UV, info)
