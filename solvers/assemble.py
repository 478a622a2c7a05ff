"""Matrices of compiled constraint rows (paper ch. 4.2), shared by LSCM, LinABF and ARAP.

`constraint_rows` assembles the complex-linear rows (edge relations, similar triangles) as a
sparse matrix; `collinear_rows` and `lock_rows` the real rows of hard lines and direction
locks as dense columns W with Re(W^H z) = 0; `line_directions` groups the hard lines by the
hard angles that tie them and fixes each group's direction where a lock gives it.
"""
from __future__ import annotations

import numpy as np

from .rows import MAX_SOFT_WEIGHT


def constraint_rows(reduction, n: int, geom_F):
    """Sparse complex rows C (k,n) with C z = 0 for every low-level row, each of unit norm.

    Returns (C, sources (k,) of constraint names, hard (k,) bool, weight (k,) capped at
    `constrained.MAX_SOFT_WEIGHT`).
    EdgeRelation: z_l - z_k - q (z_j - z_i) with q = scale e^{i angle}; SimilarTriangle:
    sum_k z_k e_k with e_k the target edge opposite corner k (Cauchy-Riemann, ch. 4.2).
    """
    import scipy.sparse as sp
    rows, cols, vals, src, hard, weight = [], [], [], [], [], []
    for r, rel in enumerate(reduction.relations):
        q = rel.scale * np.exp(1j * rel.angle)
        norm = np.sqrt(2 + 2 * abs(q) ** 2)
        rows += [r] * 4
        cols += [rel.l, rel.k, rel.j, rel.i]
        vals += [1 / norm, -1 / norm, -q / norm, q / norm]
        src.append(rel.source); hard.append(rel.hard); weight.append(rel.weight)
    k0 = len(reduction.relations)
    for t, tri in enumerate(reduction.triangles):
        w = tri.target[:, 0] + 1j * tri.target[:, 1]
        e = np.roll(w, -2) - np.roll(w, -1)
        e = e / np.linalg.norm(e)
        rows += [k0 + t] * 3
        cols += list(geom_F[tri.face])
        vals += list(e)
        src.append(tri.source); hard.append(tri.hard); weight.append(tri.weight)
    k = k0 + len(reduction.triangles)
    C = sp.csr_matrix((np.asarray(vals, dtype=np.complex128), (rows, cols)), shape=(k, n))
    weight = np.minimum(np.array(weight, dtype=np.float64), MAX_SOFT_WEIGHT)
    return C, np.array(src, dtype=object), np.array(hard, dtype=bool), weight


def row_vertices(reduction, geom_F) -> np.ndarray:
    """(k,) int sorted: every vertex a row of `reduction` (`rows.IslandRows`) can touch —
    its relations (soft ones included), similar triangles' faces (geom_F), hard lines and
    direction locks: the columns of `constraint_rows`, `collinear_rows` and `lock_rows`
    and of the relations `lscm` adds between locks."""
    F = np.asarray(geom_F)
    parts = [np.array([[e.i, e.j, e.k, e.l] for e in reduction.relations],
                      dtype=np.int64).reshape(-1),
             F[np.array([t.face for t in reduction.triangles], dtype=np.int64)].reshape(-1),
             np.array([v for _, i, j, _ in reduction.locks for v in (i, j)], dtype=np.int64)]
    parts += [np.asarray(path, dtype=np.int64) for _, path, _ in reduction.collinear]
    return np.unique(np.concatenate(parts))


def line_directions(reduction):
    """Directions of the hard lines, grouped by the hard angles that tie them.

    Returns (direction, group, free): direction (radians) per line name — exact for groups
    with a locked line, relative (the group's first line at 0) for the others, whose common
    rotation the solver then chooses by energy (`line_rows.LineRows`); group id per line
    name; the set of free group ids. Angles that cannot close around a cycle of lines, or locks that
    disagree with the angles, raise ConstraintError naming them.
    """
    from collections import defaultdict, deque
    from .errors import ConstraintError, quoted
    paths = {name: path for name, path, _ in reduction.collinear}
    locked = {name: th for name, _, th in reduction.collinear if th is not None}
    adj = defaultdict(list)
    for name, a, b2, ang in reduction.links:
        adj[a].append((b2, ang, name))
        adj[b2].append((a, -ang, name))
    offset, direction, group_of, free = {}, {}, {}, set()
    for root in paths:
        if root in offset:
            continue
        gid = len(free) + len({g for g in group_of.values()} - free)
        offset[root] = 0.0
        group, used, queue = [root], set(), deque([root])
        while queue:
            u = queue.popleft()
            for v, ang, name in adj[u]:
                used.add(name)
                if v not in offset:
                    offset[v] = offset[u] + ang
                    group.append(v)
                    queue.append(v)
                elif abs(np.sin(offset[v] - offset[u] - ang)) > 1e-9:
                    raise ConstraintError(
                        f"angles {quoted(sorted(used))} cannot all hold: "
                        f"around a cycle of lines they do not add up (modulo 180 degrees); "
                        "change or remove one of them", sorted(used))
        locks = [(locked[g] - offset[g]) for g in group if g in locked]
        base = 0.0
        if locks:
            base = locks[0]
            bad = [g for g in group if g in locked
                   and abs(np.sin(locked[g] - offset[g] - base)) > 1e-9]
            if bad:
                raise ConstraintError(
                    f"locked directions of {quoted(bad)} disagree with the "
                    f"angles tying them to {group[0]!r}: set all but one of these lines' "
                    "direction to Free, or change the angles", sorted(set(bad) | used))
        else:
            free.add(gid)
        for g in group:
            direction[g] = base + offset[g]
            group_of[g] = gid
    return direction, group_of, free


def lock_rows(rows, n: int):
    """Real rows of the hard direction locks that are not hard lines (an axis-aligned
    rectangle's bottom edge): Im(e^{-i theta}(z_j - z_i)) = 0 on the locked edge (i, j),
    i.e. Re(w^H z) = 0 with w = i e^{i theta} (e_j - e_i) / sqrt(2).

    Returns (W (n,k) complex columns of unit norm, k source names, k (i, j, theta)).
    """
    lines = {name for name, _, _ in rows.collinear}
    cols, src, edges = [], [], []
    for name, i, j, theta in rows.locks:
        if name in lines or not rows.hard[name]:
            continue
        q = 1j * np.exp(1j * theta) / np.sqrt(2)
        col = np.zeros(n, dtype=np.complex128)
        col[j], col[i] = q, -q
        cols.append(col)
        src.append(name)
        edges.append((i, j, theta))
    W = np.column_stack(cols) if cols else np.zeros((n, 0), dtype=np.complex128)
    return W, src, edges


def collinear_rows(reduction, directions, n: int, sparse: bool = False):
    """(n,K) complex W with Re(W^H z) = 0 for every hard line: Im(e^{-i psi}(z_j - z_0)) = 0
    for each vertex j of the chain after its first (columns of unit norm); a scipy.sparse
    csc matrix with `sparse` (two entries per column)."""
    if sparse:
        import scipy.sparse as sp
        rows, cols, vals = [], [], []
        k = 0
        for name, path, _ in reduction.collinear:
            path = np.asarray(path, dtype=np.int64)
            q = 1j * np.exp(1j * directions[name]) / np.sqrt(2)
            m = len(path) - 1
            col = k + np.arange(m)
            rows += [path[1:], np.full(m, path[0])]
            cols += [col, col]
            vals += [np.full(m, q), np.full(m, -q)]
            k += m
        cat = (lambda parts, dt: np.concatenate(parts).astype(dt) if parts else
               np.zeros(0, dtype=dt))
        return sp.csc_matrix((cat(vals, np.complex128), (cat(rows, np.int64),
                                                         cat(cols, np.int64))), shape=(n, k))
    cols = []
    for name, path, _ in reduction.collinear:
        q = 1j * np.exp(1j * directions[name]) / np.sqrt(2)
        for v in path[1:]:
            col = np.zeros(n, dtype=np.complex128)
            col[v], col[path[0]] = q, -q
            cols.append(col)
    return np.column_stack(cols) if cols else np.zeros((n, 0), dtype=np.complex128)
