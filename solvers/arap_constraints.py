"""Constraints in ARAP (paper ch. 6.2): rows for the initialisation and the global phase.

Initialisation (6.2.1). Every relation between two edge directions becomes one row of the
rotation-field problem (`rotation_field.InitRow`): consecutive edges of a line at turning
angle 0, of a circle or kept shape at their target turning angles, a rectangle's corners and
opposite sides, the angle between two lines (modulo pi: lines are undirected). Kept regions
prescribe the field turns across their inner dual edges (the turns of their flat target).
The field then decides the alignment of every feature.

Global phase (6.2.2). The shape of each feature is then fixed up to what its mode leaves
free, by rows linear in z (`constrained.ConstrainedQuadratic`):

- a hard line: its vertices on one straight line with the direction the field gave it
  (real rows Im(e^{-i psi}(z_v - z_0)) = 0; the positions along it stay free, `similar`),
  or (`exact`) each vertex at its 3D arc length times `scale` along that direction;
- circles, kept shapes, rectangles, regions: the similarity rows of the reduction
  (`constraints.reduce`; their rotation and scale stay free in the global phase, which only
  lowers the energy), plus for `exact` one anchor row fixing one edge to its target length
  times `scale` in the direction the field gave it: with the similarity rows every length
  is then exact;
- direction locks: the field is turned so the first locked feature points the right way,
  and every hard lock is a row (a real row Im(e^{-i theta}(z_j - z_i)) = 0 on the locked
  edge; hard lines carry their direction in their own rows);
- soft constraints: weighted penalties w mu |C z|^2 (mu = mean diagonal of the Laplacian).

Angles between hard lines are exact: the lines' directions are taken from the field, then
tied by the angles (`assemble.line_directions` groups them), so they hold to rounding.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import ConstraintError
from .rotation_field import InitRow, _DualGraph, _wrap


def _chain_edges(path, closed):
    path = np.asarray(path, dtype=np.int64)
    nxt = np.roll(path, -1) if closed else path[1:]
    return (path if closed else path[:-1]), nxt


def init_rows(reduction) -> list[InitRow]:
    """Rows of the initialisation for every low-level relation and hard line."""
    rows = []
    for e in reduction.relations:
        rows.append(InitRow(e.i, e.j, e.k, e.l, e.angle,
                            modulo_pi=False, source=e.source))
    flippable = set(reduction.flippable)
    for r in flippable:
        rows[r].modulo_pi = True
    paths = {}
    for name, path, _ in reduction.collinear:
        paths[name] = path
        a, b = _chain_edges(path, False)
        for t in range(len(a) - 1):
            rows.append(InitRow(a[t], b[t], a[t + 1], b[t + 1], 0.0, source=name))
    for name, la, lb, ang in reduction.links:
        pa, pb = paths[la], paths[lb]
        ia, ib = (len(pa) - 1) // 2, (len(pb) - 1) // 2
        rows.append(InitRow(pa[ia], pa[ia + 1], pb[ib], pb[ib + 1], ang, modulo_pi=True,
                            source=name))
    return rows


def region_turns(geom, reduction, dual: _DualGraph):
    """(dual edge ids, turns) inside kept regions: both faces in the same region get the
    relative rotation of their flat targets.

    A face's rotation is that of the closest similarity from its local frame to its target,
    a / |a| with a = dz/dw of that map (`MeshGeometry.complex_derivatives`): all three
    edges weigh in, so it does not depend on which corner the face lists first (the target,
    a projection, is not similar to the face, and one edge's rotation would)."""
    if not reduction.triangles:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    rot = np.zeros(geom.m, dtype=np.complex128)
    src = np.full(geom.m, "", dtype=object)
    for tri in reduction.triangles:
        if not tri.hard:
            continue
        rot[tri.face] = target_rotation(geom, tri.face, tri.target)
        src[tri.face] = tri.source
    both = (src[dual.f] != "") & (src[dual.f] == src[dual.g])
    ids = np.flatnonzero(both)
    return ids, np.angle(rot[dual.g[ids]] / rot[dual.f[ids]])


def target_rotation(geom, face: int, target) -> complex:
    """Unit rotation of the closest similarity from the face's local frame to its target
    corners (3, 2): a / |a| with a = dz/dw of that map (`MeshGeometry.complex_derivatives`)."""
    t = target[:, 0] + 1j * target[:, 1]
    a = np.sum(t * -1j * np.conj(geom.flat_edges[face])) / (2 * geom.double_areas[face])
    return complex(a / abs(a))


def edge_direction(dual: _DualGraph, r, a: int, b: int) -> float:
    """UV direction (radians) of the directed edge a -> b under the field r, measured
    halfway between its two faces (`_DualGraph.measure`, as the initialisation rows are)."""
    phi = dual.direction(r, a, b)
    if phi is None:
        raise ConstraintError(f"({a}, {b}) is not an edge of the island", [])
    return phi


def _mean_direction(angles) -> float:
    """Mean of undirected directions (modulo pi) by the doubled-angle average."""
    return float(np.angle(np.exp(2j * np.asarray(angles)).sum()) / 2)


def line_field_directions(dual, r, reduction):
    """Direction (radians) of each hard line under the field, tied by the hard angles and
    locks (`assemble.line_directions`), oriented along each chain (first -> last vertex)."""
    from .assemble import line_directions
    offsets, group_of, free_groups = line_directions(reduction)
    own = {}
    for name, path, _ in reduction.collinear:
        a, b = _chain_edges(path, False)
        own[name] = _mean_direction([edge_direction(dual, r, x, y) for x, y in zip(a, b)])
    out = {}
    for g in set(group_of.values()):
        names = [n for n in group_of if group_of[n] == g]
        base = 0.0
        if g in free_groups:
            base = _mean_direction([own[n] - offsets[n] for n in names])
        for n in names:
            psi = base + offsets[n]
            # orient along the chain: the branch (psi or psi + pi) nearest the field's own
            path = dict((nm, p) for nm, p, _ in reduction.collinear)[n]
            first = edge_direction(dual, r, path[0], path[1])
            if np.cos(psi - first) < 0:
                psi += np.pi
            out[n] = psi
    return out


def lock_rotation(dual, r, reduction) -> complex:
    """Unit rotation to apply to the whole field so the first direction lock holds
    (modulo pi), 1 without locks. A hard line's direction is its edges' mean direction."""
    if not reduction.locks:
        return 1.0 + 0j
    name, i, j, theta = reduction.locks[0]
    lines = {nm: path for nm, path, _ in reduction.collinear}
    if name in lines:
        a, b = _chain_edges(lines[name], False)
        now = _mean_direction([edge_direction(dual, r, x, y) for x, y in zip(a, b)])
    else:
        now = edge_direction(dual, r, i, j)
    turn = (theta - now + np.pi / 2) % np.pi - np.pi / 2
    return complex(np.exp(1j * turn))


def choose_branches(dual, r, reduction):
    """Relations that hold modulo pi (angles between undirected lines): the branch nearer
    the field's directions."""
    rel = list(reduction.relations)
    for t in reduction.flippable:
        e = rel[t]
        now = edge_direction(dual, r, e.k, e.l) - edge_direction(dual, r, e.i, e.j)
        if np.cos(now - e.angle) < 0:
            rel[t] = replace(e, angle=e.angle + np.pi)
    return replace(reduction, relations=rel)


def region_anchors(reduction, geom):
    """Per hard exact region, one (i, j, target edge vector, face, `target_rotation` of the
    face) per edge-connected component of its triangles (triangles sharing only a vertex
    move independently)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    by_src = {}
    for tri in reduction.triangles:
        by_src.setdefault(tri.source, []).append(tri)
    out = {}
    for name, tris in by_src.items():
        faces = np.array([t.face for t in tris])
        Fr = geom.F[faces]
        e = np.sort(np.stack([Fr[:, [0, 1]], Fr[:, [1, 2]], Fr[:, [2, 0]]], axis=1), axis=2)
        key = (e[..., 0].astype(np.int64) * geom.n + e[..., 1]).ravel()
        owner = np.repeat(np.arange(len(faces)), 3)
        order = np.argsort(key, kind="stable")
        same = key[order][1:] == key[order][:-1]
        a, b = owner[order][:-1][same], owner[order][1:][same]
        A = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(len(faces),) * 2)
        _, label = connected_components(A, directed=False)
        anchors = []
        for comp in np.unique(label):
            t = tris[int(np.flatnonzero(label == comp)[0])]
            w = t.target[:, 0] + 1j * t.target[:, 1]
            f = geom.F[t.face]
            anchors.append((int(f[0]), int(f[1]), complex(w[1] - w[0]), int(t.face),
                            target_rotation(geom, t.face, t.target)))
        out[name] = anchors
    return out


class GlobalRows:
    """Global-phase rows of one island, built once from the initial field (ch. 6.2.2).

    Attributes: C (k,N) sparse complex hard rows, d (k,) their right-hand sides, W (N,kr)
    real rows with right-hand side 0, sources (k + kr,), penalty (N,N) sparse Hermitian of
    the soft rows (or None), directions (line name -> radians).
    """

    def __init__(self, geom, V, reduction, r, mu):
        import scipy.sparse as sp
        from .constrained import soft_penalty
        from .assemble import collinear_rows, constraint_rows
        dual = _DualGraph(geom)
        reduction = choose_branches(dual, r, reduction)
        exact = reduction.exact
        n = geom.n
        C, src, hard, weight = constraint_rows(reduction, n, geom.F)
        self.penalty = None
        if (~hard).any():
            self.penalty = soft_penalty(C[~hard], weight[~hard], mu)
        extra_rows, extra_d, extra_src = [], [], []

        def add_row(cols, vals, rhs, source):
            row = np.zeros(n, dtype=np.complex128)
            norm = np.sqrt(np.sum(np.abs(vals) ** 2))
            for c_, v_ in zip(cols, vals):
                row[c_] += v_ / norm
            extra_rows.append(sp.csr_matrix(row))
            extra_d.append(rhs / norm)
            extra_src.append(source)

        self.directions = line_field_directions(dual, r, reduction) if reduction.collinear \
            else {}
        similar_lines = replace(reduction, collinear=[
            (nm, p, th) for nm, p, th in reduction.collinear if nm not in exact])
        for name, path, _ in reduction.collinear:
            if name not in exact:
                continue
            arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(V[path], axis=0),
                                                                  axis=1))])
            u = np.exp(1j * self.directions[name]) * reduction.scale[name]
            for v, s in zip(path[1:], arc[1:]):
                add_row([v, path[0]], [1.0, -1.0], s * u, name)
        for name, i, j, length in reduction.anchors:
            phi = edge_direction(dual, r, i, j)
            add_row([j, i], [1.0, -1.0], reduction.scale[name] * length * np.exp(1j * phi),
                    name)
        for name, anchors in region_anchors(reduction, geom).items():
            if not (reduction.hard[name] and name in exact):
                continue
            for i, j, tvec, face, rot in anchors:
                # the field turns the region's target by r / rot (the same on all of its
                # faces: their relative turns are the target's), so the target edge goes there
                uv = r[face] * np.conj(rot) * tvec
                add_row([j, i], [1.0, -1.0], reduction.scale[name] * abs(tvec) * uv / abs(uv),
                        name)
        # sparse columns (two entries each): a dense (N, kr) block is 0.6 GB at 200k
        # vertices and a 183-edge line, copied by every system built on these rows
        Wl = collinear_rows(similar_lines, self.directions, n, sparse=True)
        wsrc = [nm for nm, p, _ in similar_lines.collinear for _ in p[1:]]
        lock_cols = []
        lines = {nm for nm, _, _ in reduction.collinear}
        # Every hard lock, the first included, is a row: turning the field for the first
        # lock only starts the iterations there, and neither the global phase (rotation
        # free) nor the local phase keeps a rectangle's direction without a row.
        for name, i, j, theta in reduction.locks:
            if name in lines or not reduction.hard[name]:
                continue           # hard lines carry their direction in their own rows
            q = 1j * np.exp(1j * theta) / np.sqrt(2)
            lock_cols.append(sp.csc_matrix((np.array([q, -q]), ([j, i], [0, 0])),
                                           shape=(n, 1)))
            wsrc.append(name)
        if lock_cols:
            Wl = sp.hstack([Wl] + lock_cols, format="csc")
        Ch = C[hard]
        self.C = sp.vstack([Ch] + extra_rows).tocsr() if extra_rows else Ch.tocsr()
        self.d = np.concatenate([np.zeros(Ch.shape[0], dtype=np.complex128),
                                 np.asarray(extra_d, dtype=np.complex128)])
        self.W = Wl
        self.sources = np.array(list(src[hard]) + extra_src + wsrc, dtype=object)
        self.reduction = reduction
