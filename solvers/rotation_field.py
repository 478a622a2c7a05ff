"""Rotation-field initialisation for ARAP (paper ch. 6.1.3; Crane et al. 2010).

Every face gets a frame rotation theta_T such that laying the faces flat with those rotations
nearly closes every vertex fan. Crossing an interior edge e from face f to its neighbour g,
isometric unfolding turns the frame by delta_e (the edge's angle in f's flat coordinates minus
its angle in g's); around an interior vertex these turns add up to its angle defect K_v, so
unfolding alone cannot close the fan. Extra turns omega_e on the dual edges cancel it:

    minimise |omega|^2  subject to  d0^T (delta + omega) = 0  at every interior vertex,

the least-norm solution omega = -d0 (d0^T d0)^{-1} d0^T delta, d0^T d0 being the
combinatorial Laplacian of the interior vertices (one sparse factorization). The frames are then
propagated over a breadth-first spanning tree of faces; because omega removes every vertex's
holonomy, the result does not depend on the tree. Holes are closed by virtual fans first
(`MeshGeometry.filled_holes`), so their centre vertices carry the holonomy constraint of each
inner loop and the field closes around holes too.
"""
from __future__ import annotations

from functools import cached_property

import numpy as np

from .linalg import factor_positive_definite
from .mesh import MeshGeometry


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _halfedge_angles(geom: MeshGeometry) -> np.ndarray:
    """(3m,) direction of each halfedge (block k: corner k+1 -> corner k+2 of every face) in
    its face's flat frame: the angle of the flat edge E_k = w_{k+2} - w_{k+1}."""
    return np.angle(geom.flat_edges.T.ravel())


def dual_edges(geom: MeshGeometry):
    """Interior edges as dual edges.

    Returns
    -------
    f, g : (k,) faces on the left and right of each interior edge: f holds the halfedge
        tail -> head, g the opposite one
    tail, head : (k,) vertices of the edge in f's orientation
    edge : (k,) undirected edge index
    delta : (k,) frame turn of isometric unfolding from f to g, in (-pi, pi]
    """
    H = geom.halfedges
    _, inverse, counts = geom._undirected
    m = geom.m
    face_of = np.tile(np.arange(m), 3)
    interior = counts[inverse] == 2
    idx = np.flatnonzero(interior)
    order = idx[np.argsort(inverse[idx], kind="stable")]
    first, second = order[0::2], order[1::2]          # the two halfedges of each edge
    ang = _halfedge_angles(geom)
    f, g = face_of[first], face_of[second]
    # the edge runs tail->head in f and head->tail in g, so its direction in g is ang+pi
    delta = _wrap(ang[first] - (ang[second] + np.pi))
    return f, g, H[first, 0], H[first, 1], inverse[first], delta


class InitRow:
    """One constraint of the initialisation (paper ch. 6.2.1): the UV direction of the
    directed edge (k -> l) minus that of (i -> j) equals `angle` (modulo pi if `modulo_pi`,
    for undirected lines). `source` names the high-level constraint."""
    __slots__ = ("i", "j", "k", "l", "angle", "modulo_pi", "source")

    def __init__(self, i, j, k, l, angle, modulo_pi=False, source=""):
        self.i, self.j, self.k, self.l = int(i), int(j), int(k), int(l)
        self.angle, self.modulo_pi, self.source = float(angle), bool(modulo_pi), source


class _DualGraph:
    """Faces as nodes, interior edges as dual edges; lookups the constraint rows need (their
    halfedge tables are built at the first lookup: a free island makes none)."""

    def __init__(self, geom: MeshGeometry):
        import scipy.sparse as sp
        self.geom = geom
        self.f, self.g, self.tail, self.head, _, self.delta = dual_edges(geom)
        k = len(self.f)
        ids = np.arange(1, k + 1, dtype=np.float64)     # edge id + 1: never an explicit 0
        self.adj = sp.csr_matrix((np.concatenate([ids, -ids]),
                                  (np.concatenate([self.f, self.g]),
                                   np.concatenate([self.g, self.f]))), shape=(geom.m,) * 2)

    @cached_property
    def vertex_faces(self):
        """(n, m) csr incidence of vertices and faces (each row's faces ascending)."""
        import scipy.sparse as sp
        F = self.geom.F
        m = len(F)
        inc = sp.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))),
                            shape=(self.geom.n, m))
        inc.sort_indices()
        return inc

    @cached_property
    def hkey(self) -> np.ndarray:
        """(3m,) int64 tail * n + head of every halfedge."""
        H = self.geom.halfedges
        return H[:, 0].astype(np.int64) * self.geom.n + H[:, 1]

    @cached_property
    def horder(self) -> np.ndarray:
        return np.argsort(self.hkey)

    @cached_property
    def hface(self) -> np.ndarray:
        return np.tile(np.arange(self.geom.m), 3)

    @cached_property
    def hangle(self) -> np.ndarray:
        return _halfedge_angles(self.geom)

    def halfedge(self, a: int, b: int):
        """(face, local angle of a -> b in that face) for the face holding a -> b, or the
        one holding b -> a (angle + pi) on the boundary; None if (a, b) is not an edge."""
        n = self.geom.n
        for key, extra in ((a * n + b, 0.0), (b * n + a, np.pi)):
            pos = np.searchsorted(self.hkey, key, sorter=self.horder)
            if pos < len(self.horder) and self.hkey[self.horder[pos]] == key:
                h = self.horder[pos]
                return int(self.hface[h]), float(self.hangle[h] + extra)
        return None

    def measure(self, a: int, b: int):
        """How the field measures the directed edge a -> b (ch. 6.2.1, Fig. 6.3).

        The two faces of an interior edge see its direction differently by exactly the
        edge's extra turn omega_e (theta_g + angle in g = theta_f + angle in f + omega_e),
        so a measurement in one of them depends on which way the edge is traversed. The
        direction is taken halfway, in f's frame turned by omega_e / 2: the same value
        from either face, so a chain reversed or relabelled gives the same rows.

        Returns (face, local angle of a -> b there, dual edge id or -1 on the boundary,
        sign: +1 when face is the edge's f, -1 when it is its g): the direction is
        theta_face + angle + sign * omega_e / 2. None if (a, b) is not an edge.
        """
        h = self.halfedge(a, b)
        if h is None:
            return None
        other = self.halfedge(b, a)
        if other[0] == h[0]:
            return h[0], h[1], -1, 0.0
        e = int(abs(self.adj[h[0], other[0]])) - 1
        return h[0], h[1], e, (1.0 if self.f[e] == h[0] else -1.0)

    def direction(self, r: np.ndarray, a: int, b: int) -> float:
        """UV direction (radians) of the directed edge a -> b under the field r (m,) complex
        unit, as `measure` defines it; None if (a, b) is not an edge."""
        got = self.measure(a, b)
        if got is None:
            return None
        face, angle, e, sign = got
        if e < 0:
            return float(np.angle(r[face]) + angle)
        omega = _wrap(np.angle(r[self.g[e]] / r[self.f[e]]) - self.delta[e])
        return float(np.angle(r[face]) + angle + sign * omega / 2)

    def path(self, f1: int, f2: int, around: int | None = None):
        """Signed dual edges (ids, signs +1 when crossed f -> g) of a shortest path of faces
        from f1 to f2; restricted to the faces around vertex `around` when given (two edges
        sharing that vertex: the split vertex equation of ch. 6.2.1)."""
        from scipy.sparse.csgraph import breadth_first_order
        if f1 == f2:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        A = self.adj
        if around is not None:
            # the incidence row, not a scan of every face per row (a 183-edge line has a
            # row per vertex: 255 scans of 400k faces took 5 s at 200k vertices)
            inc = self.vertex_faces
            faces = inc.indices[inc.indptr[around]:inc.indptr[around + 1]].astype(np.int64)
            A = A[faces][:, faces]
            local = {int(x): t for t, x in enumerate(faces)}
            s, t = local[f1], local[f2]
        else:
            faces, s, t = None, f1, f2
        _, pred = breadth_first_order(abs(A), s, directed=True, return_predecessors=True)
        if pred[t] < 0:
            return None
        ids, signs, u = [], [], t
        while u != s:
            p = pred[u]
            e = A[p, u]
            ids.append(int(abs(e)) - 1)
            signs.append(1.0 if e > 0 else -1.0)
            u = p
        return np.array(ids[::-1], dtype=np.int64), np.array(signs[::-1])


def rotation_field(geom: MeshGeometry, rows=(), fixed_turns=None,
                   vertex_positions=None) -> np.ndarray:
    """(m,) complex unit numbers exp(i theta_T): per-face frame rotations (ch. 6.1.3, 6.2.1).

    `geom` must be connected; holes should be filled beforehand (see module docstring).

    rows : `InitRow` constraints. The UV direction of an edge of face T with local angle a is
        theta_T + a, and theta_f2 - theta_f1 is the sum of the turns delta_e + omega_e along
        a dual path from f1 to f2, so each row is linear in omega:
        sum_path s_e omega_e = angle - b + a - sum_path s_e delta_e (ch. 6.2.1, Fig. 6.3),
        the right-hand side taken in (-pi, pi] (or (-pi/2, pi/2] modulo pi). Two edges
        sharing a vertex use a path around that vertex: the split vertex equation. Each
        interior edge is measured halfway between its two faces (`_DualGraph.measure`),
        which adds +-omega_e / 2 of its own extra turn: the paper's rows assign the
        constrained edges omega_e = 0, where both faces agree, but where chains cross that
        leaves sectors of a vertex fan without an unknown and the rows cannot hold.
    fixed_turns : (dual edge ids (k,), turns (k,)) prescribed field turns theta_g - theta_f
        (kept regions: the turns of their flat target), removed from the unknowns; vertex
        equations left without unknowns are dropped (ch. 6.2.1, regions).
    vertex_positions : (n,) int position of each vertex in an elimination order of the
        vertex graph (`linabf.vertex_order`) the caller also factors other matrices with,
        or None: without rows and fixed turns the interior graph Laplacian is factored in
        that order instead of ordering it again.

    Raises ConstraintError when a row's edges are not edges of this mesh.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import breadth_first_order

    dual = _DualGraph(geom)
    f, g, tail, head, delta = dual.f, dual.g, dual.tail, dual.head, dual.delta
    k = len(f)
    boundary = np.zeros(geom.n, dtype=bool)
    boundary[geom.boundary_vertices] = True
    interior = np.flatnonzero(~boundary)
    # d0^T restricted to interior vertices: -1 at the tail, +1 at the head of each edge
    rows_d = np.concatenate([tail, head])
    cols = np.concatenate([np.arange(k), np.arange(k)])
    vals = np.concatenate([-np.ones(k), np.ones(k)])
    D = sp.csr_matrix((vals, (rows_d, cols)), shape=(geom.n, k))[interior]
    # Around each interior vertex the unfolding turns add up to its angle defect K_v, up to
    # whole turns (each delta is only known mod 2 pi) and a sign fixed by the orientation
    # convention: take the sign that matches, then cancel exactly K_v, never the whole turns.
    angle_sum = np.bincount(geom.F.ravel(), weights=geom.angles.ravel(), minlength=geom.n)
    K = 2 * np.pi - angle_sum[interior]
    turns = D @ delta
    sign = min((1.0, -1.0), key=lambda s: np.abs(_wrap(turns - s * K)).sum())
    holonomy = sign * K
    omega = np.zeros(k)
    fixed = np.zeros(k, dtype=bool)
    if fixed_turns is not None and len(fixed_turns[0]):
        ids, t = fixed_turns
        fixed[ids] = True
        omega[ids] = _wrap(np.asarray(t) - delta[ids])
    # constraint rows: coefficients over dual edges and right-hand sides
    r_rows, r_cols, r_vals, r_rhs, r_src = [], [], [], [], []
    for row in rows:
        a = dual.measure(row.i, row.j)
        b = dual.measure(row.k, row.l)
        if a is None or b is None:
            from .errors import ConstraintError
            raise ConstraintError(f"constraint '{row.source}' refers to an edge that is not "
                                  "an edge of its island", [row.source])
        shared = {row.i, row.j} & {row.k, row.l}
        around = next(iter(shared)) if shared else None
        p = dual.path(a[0], b[0], around)
        if p is None:
            p = dual.path(a[0], b[0])
        ids, s = p
        target = row.angle - b[1] + a[1] - float((s * delta[ids]).sum())
        # the halfway measurements: + sign_b omega_b / 2 - sign_a omega_a / 2
        half = [(e, sg) for e, sg in ((b[2], b[3] / 2), (a[2], -a[3] / 2)) if e >= 0]
        ids = np.concatenate([ids, np.array([e for e, _ in half], dtype=np.int64)])
        s = np.concatenate([s, [sg for _, sg in half]])
        if len(ids) == 0:
            continue          # both edges in one face, on the boundary: nothing to change
        target = ((target + np.pi / 2) % np.pi - np.pi / 2) if row.modulo_pi else _wrap(target)
        r_rows += [len(r_rhs)] * len(ids)
        r_cols += list(ids)
        r_vals += list(s)
        r_rhs.append(target)
        r_src.append(row.source)
    R = sp.csr_matrix((r_vals, (r_rows, r_cols)), shape=(len(r_rhs), k))
    free = ~fixed
    M = sp.vstack([D, R]).tocsr()
    rhs = np.concatenate([-holonomy, np.asarray(r_rhs, dtype=np.float64)])
    rhs = rhs - M[:, np.flatnonzero(fixed)] @ omega[fixed]
    Mf = M[:, np.flatnonzero(free)]
    live = np.diff(Mf.indptr) > 0
    Mf, rhs = Mf[live], rhs[live]
    if Mf.shape[0]:
        N = (Mf @ Mf.T).tocsc()
        if not len(r_rhs) and not fixed.any():
            # d0^T d0: the graph Laplacian of the interior vertices, boundary grounded
            order = None if vertex_positions is None else \
                np.argsort(vertex_positions[interior[live]], kind="stable")
            y = factor_positive_definite(N, ordering=order).solve(rhs)
        else:
            y = _least_norm(N, rhs)
        omega[free] = Mf.T @ y
    turn = delta + omega
    # propagate frames over a BFS tree of the dual graph (face 0 as root)
    A = dual.adj
    order, pred = breadth_first_order(abs(A), 0, directed=True, return_predecessors=True)
    if len(order) != geom.m:
        raise ValueError("rotation field needs a connected mesh")
    # theta(face) = sum of the turns on its tree path from the root, by pointer jumping:
    # log2(depth) vectorised rounds instead of a Python walk over the tree
    # (a single-face island has no tree edges: scipy returns an empty sparse matrix then)
    eid = (np.asarray(A[pred[order[1:]], order[1:]]).ravel() if len(order) > 1
           else np.zeros(0))
    step = np.zeros(geom.m)
    step[order[1:]] = np.sign(eid) * turn[np.abs(eid).astype(np.int64) - 1]
    anc = np.where(pred < 0, order[0], pred)
    theta = step.copy()
    while (anc != order[0]).any():
        theta = theta + np.where(anc != order[0], theta[anc], 0.0)
        anc = np.where(anc != order[0], anc[anc], anc)
    return np.exp(1j * theta)


def _least_norm(N, rhs):
    """Solve N y = rhs for N = M M^T positive semidefinite: constraint rows may depend on the
    vertex equations (a closed loop's turns add up to what the enclosed vertices fix), so N
    is regularised by a tiny multiple of its mean diagonal and the bias removed by iterative
    refinement (the proximal point iteration; it converges to a solution when the rows are
    consistent and to the least-squares compromise otherwise)."""
    import scipy.sparse as sp
    eps = 1e-10 * float(N.diagonal().mean())
    fac = factor_positive_definite((N + eps * sp.eye(N.shape[0])).tocsc())
    y = fac.solve(rhs)
    for _ in range(30):
        res = rhs - N @ y
        if np.abs(res).max() <= 1e-13 * max(np.abs(rhs).max(), 1.0):
            break
        y = y + fac.solve(res)
    return y
