"""Generated meshes and constraint sets for the property tests and ``make fuzz``.

Everything here builds *inputs*: small discs (noisy bent grids, Delaunay triangulations of
random points in a disc, fans, grids with holes, quad and n-gon meshes), mesh pathologies,
constraint documents (the batch JSON, parsed by ``constraints.io.parse_constraints``) and
constraint pathologies. The topology helpers (edges, boundary loops, shortest paths, face
balls) are written here from scratch so that the generated constraints do not depend on the
code under test.

Each builder takes a *draw*: an object with ``int(lo, hi)`` (inclusive), ``float(lo, hi)``,
``choice(seq)``, ``bool(p)`` and a numpy ``rng`` for bulk noise. ``NumpyDraw`` (seeded numpy
generator, used by ``tools/fuzz.py``) and ``HypothesisDraw`` (hypothesis ``draw``, so the
structural choices shrink) implement it, so the property tests and the fuzz run share every
generator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

METHODS = ("ARAP", "LSCM", "ABF")


# ---------------------------------------------------------------------------------- draws
class NumpyDraw:
    """Draws from a seeded numpy generator (reproducible from the seed alone)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def int(self, lo: int, hi: int) -> int:
        return int(self.rng.integers(lo, hi + 1))

    def float(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def choice(self, seq):
        return seq[int(self.rng.integers(len(seq)))]

    def bool(self, p: float = 0.5) -> bool:
        return bool(self.rng.random() < p)


class HypothesisDraw:
    """Draws through hypothesis (``data.draw`` or a composite's ``draw``), so that sizes,
    kinds and counts shrink; bulk noise comes from one drawn seed."""

    def __init__(self, draw):
        from hypothesis import strategies as st
        self._draw, self._st = draw, st
        self.rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))

    def int(self, lo: int, hi: int) -> int:
        return self._draw(self._st.integers(lo, hi))

    def float(self, lo: float, hi: float) -> float:
        return self._draw(self._st.floats(lo, hi, allow_nan=False, allow_infinity=False))

    def choice(self, seq):
        return self._draw(self._st.sampled_from(list(seq)))

    def bool(self, p: float = 0.5) -> bool:
        # hypothesis shrinks booleans towards False: False is the "simpler" branch
        return self._draw(self._st.integers(0, 999)) < int(1000 * p)


# ------------------------------------------------------------------------ mesh container
@dataclass
class Mesh:
    """A polygon mesh as the batch reads it: positions and polygons (corner lists).

    V : (n,3) float64
    face_sizes : (P,) int64 corners per polygon
    corner_verts : (L,) int64 vertex of each corner, polygons one after the other
    recipe : how it was made (for reports)
    """
    V: np.ndarray
    face_sizes: np.ndarray
    corner_verts: np.ndarray
    recipe: str = ""

    @staticmethod
    def from_triangles(V, F, recipe: str = "") -> "Mesh":
        F = np.asarray(F, dtype=np.int64).reshape(-1, 3)
        return Mesh(np.asarray(V, dtype=np.float64), np.full(len(F), 3, dtype=np.int64),
                    F.ravel().copy(), recipe)

    @staticmethod
    def from_polygons(V, polys, recipe: str = "") -> "Mesh":
        sizes = np.array([len(p) for p in polys], dtype=np.int64)
        corners = np.array([v for p in polys for v in p], dtype=np.int64)
        return Mesh(np.asarray(V, dtype=np.float64), sizes, corners, recipe)

    @property
    def is_triangles(self) -> bool:
        return bool(len(self.face_sizes)) and bool((self.face_sizes == 3).all())

    @property
    def F(self) -> np.ndarray:
        """(P,3) triangles; only for triangle meshes."""
        return self.corner_verts.reshape(-1, 3)

    def polygons(self) -> list[np.ndarray]:
        starts = np.cumsum(self.face_sizes) - self.face_sizes
        return [self.corner_verts[s:s + k] for s, k in zip(starts, self.face_sizes)]

    def fan_triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """(T,3) fan triangles of every polygon and (T,) polygon of each (topology only)."""
        tris, owner = [], []
        for p, poly in enumerate(self.polygons()):
            for k in range(1, len(poly) - 1):
                tris.append((poly[0], poly[k], poly[k + 1]))
                owner.append(p)
        return np.array(tris, dtype=np.int64).reshape(-1, 3), np.array(owner, dtype=np.int64)


# --------------------------------------------------------------------- topology helpers
def polygon_edges(mesh: Mesh) -> np.ndarray:
    """(E,2) unique undirected edges (sorted pairs) of the polygons."""
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    nxt = np.arange(len(mesh.corner_verts)) + 1
    nxt[starts + mesh.face_sizes - 1] = starts
    a, b = mesh.corner_verts, mesh.corner_verts[nxt]
    return np.unique(np.column_stack([np.minimum(a, b), np.maximum(a, b)]), axis=0)


def corner_edges(mesh: Mesh) -> tuple[np.ndarray, int]:
    """Edge index of each corner (corner -> next corner of its polygon) and the edge count,
    as Blender stores them (``corner_edges``)."""
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    nxt = np.arange(len(mesh.corner_verts)) + 1
    nxt[starts + mesh.face_sizes - 1] = starts
    a, b = mesh.corner_verts, mesh.corner_verts[nxt]
    key = np.minimum(a, b) * (len(mesh.V) + 1) + np.maximum(a, b)
    uniq, inverse = np.unique(key, return_inverse=True)
    return inverse.astype(np.int64), len(uniq)


def boundary_loops(mesh: Mesh) -> list[np.ndarray]:
    """Boundary loops of a manifold polygon mesh, each in the direction of its polygons'
    corners (faces on the left for counter-clockwise faces), longest (3D) first."""
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    nxt = np.arange(len(mesh.corner_verts)) + 1
    nxt[starts + mesh.face_sizes - 1] = starts
    a, b = mesh.corner_verts, mesh.corner_verts[nxt]
    directed = set(zip(a.tolist(), b.tolist()))
    succ = {u: v for u, v in zip(a.tolist(), b.tolist()) if (v, u) not in directed}
    loops, seen = [], set()
    for start in sorted(succ):
        if start in seen:
            continue
        loop, v = [start], succ[start]
        seen.add(start)
        while v != start and v not in seen and v in succ:
            loop.append(v)
            seen.add(v)
            v = succ[v]
        loops.append(np.array(loop, dtype=np.int64))
    V = mesh.V

    def length(loop):
        P = V[loop]
        return float(np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1).sum())
    return sorted(loops, key=length, reverse=True)


def edge_graph(mesh: Mesh):
    """Symmetric CSR matrix of 3D edge lengths (scipy), for shortest paths."""
    import scipy.sparse as sp
    E = polygon_edges(mesh)
    w = np.linalg.norm(mesh.V[E[:, 0]] - mesh.V[E[:, 1]], axis=1)
    w = np.where(w > 0, w, 1e-12)
    n = len(mesh.V)
    return sp.coo_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                         shape=(n, n)).tocsr()


def shortest_path(graph, a: int, b: int) -> np.ndarray:
    """Vertex path a -> b of least 3D length (scipy.sparse.csgraph.dijkstra)."""
    from scipy.sparse.csgraph import dijkstra
    _, pred = dijkstra(graph, directed=False, indices=a, return_predecessors=True)
    if pred[b] < 0 and a != b:
        return np.array([a], dtype=np.int64)
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    return np.array(path[::-1], dtype=np.int64)


def face_ball(mesh: Mesh, start: int, radius: int) -> np.ndarray:
    """Polygons within ``radius`` edge-steps of polygon ``start`` (BFS across shared edges)."""
    polys = mesh.polygons()
    by_edge: dict = {}
    for p, poly in enumerate(polys):
        for u, v in zip(poly, np.roll(poly, -1)):
            by_edge.setdefault((min(u, v), max(u, v)), []).append(p)
    ball, frontier = {start}, [start]
    for _ in range(radius):
        nxt = []
        for p in frontier:
            poly = polys[p]
            for u, v in zip(poly, np.roll(poly, -1)):
                for q in by_edge[(min(u, v), max(u, v))]:
                    if q not in ball:
                        ball.add(q)
                        nxt.append(q)
        frontier = nxt
    return np.array(sorted(ball), dtype=np.int64)


def vertex_link(mesh: Mesh, v: int) -> np.ndarray | None:
    """The loop of neighbours around an interior vertex (counter-clockwise for CCW faces),
    or None when ``v`` is on the boundary or not a manifold fan."""
    succ = {}
    for poly in mesh.polygons():
        poly = list(poly)
        if v not in poly:
            continue
        k = poly.index(v)
        ring = poly[k + 1:] + poly[:k]          # the polygon's other corners, in order
        for u, w in zip(ring[:-1], ring[1:]):
            succ[u] = w
    if not succ:
        return None
    start = next(iter(succ))
    loop, u = [start], succ[start]
    while u != start:
        if u not in succ or len(loop) > len(succ):
            return None
        loop.append(u)
        u = succ[u]
    return np.array(loop, dtype=np.int64) if len(loop) == len(succ) >= 3 else None


def ball_boundary(mesh: Mesh, faces: np.ndarray) -> np.ndarray | None:
    """The boundary loop of a set of polygons when it is one simple loop, else None."""
    sub = Mesh(mesh.V, mesh.face_sizes[faces],
               np.concatenate([mesh.polygons()[p] for p in faces]))
    loops = boundary_loops(sub)
    if len(loops) != 1:
        return None
    loop = loops[0]
    E = polygon_edges(sub)
    deg = np.bincount(np.concatenate([loop, np.roll(loop, -1)]), minlength=len(mesh.V))
    if len(np.unique(loop)) != len(loop) or (deg[loop] != 2).any() or len(E) == 0:
        return None
    return loop


# ---------------------------------------------------------------------------- geometry
def _bend(d, P: np.ndarray) -> tuple[np.ndarray, str]:
    """Lift planar points (n,2), roughly in [-1,1]^2, onto a random smooth surface, then a
    random rigid motion and uniform scale."""
    x, y = P[:, 0], P[:, 1]
    kind = d.choice(("flat", "saddle", "dome", "roll", "wave"))
    amp = d.float(0.05, 0.6)
    if kind == "flat":
        X = np.column_stack([x, y, np.zeros_like(x)])
    elif kind == "saddle":
        X = np.column_stack([x, y, amp * (x * x - y * y)])
    elif kind == "dome":
        X = np.column_stack([x, y, amp * (2.0 - x * x - y * y)])
    elif kind == "roll":
        # roll about the y axis: developable, up to 2.5 rad of turn over the width
        R = 1.0 / d.float(0.2, 1.25)
        X = np.column_stack([R * np.sin(x / R), y, R * (1 - np.cos(x / R))])
    else:
        f = d.float(1.0, 3.0)
        X = np.column_stack([x, y, amp * 0.5 * np.sin(f * x) * np.sin(f * y)])
    q = d.rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, a, b, c = q
    R = np.array([[1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)],
                  [2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)],
                  [2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)]])
    scale = 10.0 ** d.float(-1.0, 1.0)
    return scale * X @ R.T + d.rng.uniform(-5, 5, 3), f"{kind}({amp:.2f})*{scale:.3g}"


def _ccw(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Triangles made counter-clockwise in the plane of P (n,2)."""
    e1, e2 = P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]
    F = F.copy()
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[cw] = F[cw][:, [0, 2, 1]]
    return F


def _grid_points(d, nx: int, ny: int, jitter: float) -> np.ndarray:
    x, y = np.meshgrid(np.linspace(-1, 1, nx + 1), np.linspace(-1, 1, ny + 1))
    P = np.column_stack([x.ravel(), y.ravel()]) * np.array([1.0, ny / nx])
    inner = (np.abs(x.ravel()) < 1) & (np.abs(y.ravel()) < 1)
    P[inner] += d.rng.uniform(-jitter, jitter, (int(inner.sum()), 2)) / max(nx, ny)
    return P


def _grid_cells(nx: int, ny: int):
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    a, b = idx[:-1, :-1], idx[:-1, 1:]
    c, e = idx[1:, 1:], idx[1:, :-1]
    return a, b, c, e          # (ny,nx) corners of each cell, counter-clockwise


def _cell_triangles(d, a, b, c, e, keep) -> np.ndarray:
    """Two triangles per kept cell; each cell's diagonal drawn at random (corners of
    grids then include boundary "ears", vertices with a single triangle)."""
    diag = d.rng.random(a.shape) < 0.5
    t1 = np.where(diag[..., None], np.stack([a, b, c], -1), np.stack([a, b, e], -1))
    t2 = np.where(diag[..., None], np.stack([a, c, e], -1), np.stack([b, c, e], -1))
    return np.concatenate([t1[keep], t2[keep]])


def _compact(V, F):
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def noisy_grid(d) -> Mesh:
    """A jittered triangulated grid (16-400 vertices) bent onto a random surface."""
    nx = d.int(3, 19)
    ny = d.int(3, max(3, min(19, 400 // (nx + 1) - 1)))
    jitter = d.float(0.0, 0.35)
    P = _grid_points(d, nx, ny, jitter)
    a, b, c, e = _grid_cells(nx, ny)
    F = _cell_triangles(d, a, b, c, e, np.ones(a.shape, dtype=bool))
    V, bend = _bend(d, P)
    return Mesh.from_triangles(V, F, f"grid {nx}x{ny} jitter {jitter:.2f} {bend}")


def delaunay_disc(d) -> Mesh:
    """Delaunay triangulation of random points in a disc (boundary on the circle)."""
    from scipy.spatial import Delaunay
    k = d.int(8, 40)
    n = d.int(5, 300)
    t = np.sort(d.rng.uniform(0, 2 * np.pi, k)) if d.bool(0.3) else \
        np.linspace(0, 2 * np.pi, k, endpoint=False) + d.float(0, 1)
    # keep boundary points apart so that no boundary edge is tiny
    t = t[np.r_[True, np.diff(t) > 0.3 / k]]
    rim = np.column_stack([np.cos(t), np.sin(t)])
    r = 0.9 * np.sqrt(d.rng.uniform(0, 1, n))
    phi = d.rng.uniform(0, 2 * np.pi, n)
    inner = np.column_stack([r * np.cos(phi), r * np.sin(phi)])
    P = np.concatenate([rim, inner])
    F = _ccw(P, Delaunay(P).simplices)
    # drop slivers: Delaunay of random points can make near-zero-area triangles
    e1, e2 = P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    longest = np.max([np.sum((P[F[:, i]] - P[F[:, j]]) ** 2, axis=1)
                      for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
    if (area < 1e-3 * longest).any():
        # a random set with a sliver: fall back to well-spaced rings (still Delaunay)
        return fan(d, rings=d.int(2, 6))
    V, bend = _bend(d, P)
    return Mesh.from_triangles(V, F, f"delaunay {len(t)} rim + {n} inner {bend}")


def fan(d, rings: int | None = None) -> Mesh:
    """A triangle fan around a centre vertex (rings = 1) or concentric rings of it."""
    from scipy.spatial import Delaunay
    rings = d.int(1, 6) if rings is None else rings
    k0 = d.int(5, 12)
    pts = [np.zeros((1, 2))]
    for r in range(1, rings + 1):
        k = k0 * r
        t = np.linspace(0, 2 * np.pi, k, endpoint=False) + d.float(0, 0.5)
        rad = r / rings * (1 + (0.03 * d.rng.standard_normal(k) if r < rings else 0))
        pts.append(np.column_stack([rad * np.cos(t), rad * np.sin(t)]))
    P = np.concatenate(pts)
    if rings == 1:
        F = np.column_stack([np.zeros(k0, dtype=np.int64), 1 + np.arange(k0),
                             1 + (np.arange(k0) + 1) % k0])
    else:
        F = Delaunay(P).simplices
    F = _ccw(P, F)
    V, bend = _bend(d, P)
    return Mesh.from_triangles(V, F, f"fan {rings} ring(s) of {k0}k {bend}")


def holed_grid(d) -> Mesh:
    """A grid with one or two rectangular blocks of cells removed (inner boundary loops)."""
    nx, ny = d.int(6, 19), d.int(6, 19)
    ny = min(ny, 400 // (nx + 1) - 1)
    P = _grid_points(d, nx, ny, d.float(0.0, 0.3))
    a, b, c, e = _grid_cells(nx, ny)
    keep = np.ones(a.shape, dtype=bool)
    blocks = []
    i0 = 1
    for _ in range(d.int(1, 2)):
        # a block of cells at least one cell away from the border and from the other block
        if i0 + 1 > nx - 2:
            break
        w = d.int(1, max(1, min(4, nx - 2 - i0)))
        i = d.int(i0, nx - 1 - w)
        h = d.int(1, max(1, ny - 3))
        j = d.int(1, ny - 1 - h)
        keep[j:j + h, i:i + w] = False
        blocks.append((i, j, w, h))
        i0 = i + w + 1
    F = _cell_triangles(d, a, b, c, e, keep)
    V, bend = _bend(d, P)
    V, F = _compact(V, F)
    return Mesh.from_triangles(V, F, f"grid {nx}x{ny} minus blocks {blocks} {bend}")


def polygon_mesh(d) -> Mesh:
    """Quads and n-gons: a quad grid with some cells merged into hexagons and some split into
    triangles, or a polar mesh (a central n-gon, rings of quads)."""
    if d.bool(0.35):
        k, rings = d.int(5, 12), d.int(1, 5)
        pts = [np.zeros((0, 2))]
        for r in range(1, rings + 1):
            t = np.linspace(0, 2 * np.pi, k, endpoint=False) + 0.15 * r
            pts.append(r / rings * np.column_stack([np.cos(t), np.sin(t)]))
        P = np.concatenate(pts)
        polys = [list(range(k))]
        for r in range(rings - 1):
            lo, hi = r * k, (r + 1) * k
            for s in range(k):
                polys.append([lo + s, hi + s, hi + (s + 1) % k, lo + (s + 1) % k])
        V, bend = _bend(d, P)
        return Mesh.from_polygons(V, polys, f"polar {k}-gon + {rings - 1} quad rings {bend}")
    nx = d.int(3, 15)
    ny = d.int(2, max(2, min(15, 400 // (nx + 1) - 1)))
    P = _grid_points(d, nx, ny, d.float(0.0, 0.25))
    a, b, c, e = _grid_cells(nx, ny)
    polys = []
    merged = np.zeros((ny, nx), dtype=bool)
    for j in range(ny):
        for i in range(nx):
            if merged[j, i]:
                continue
            if i + 1 < nx and d.bool(0.2):
                merged[j, i + 1] = True
                polys.append([a[j, i], b[j, i], b[j, i + 1], c[j, i + 1], c[j, i], e[j, i]])
            elif d.bool(0.15):
                polys += [[a[j, i], b[j, i], c[j, i]], [a[j, i], c[j, i], e[j, i]]]
            else:
                polys.append([a[j, i], b[j, i], c[j, i], e[j, i]])
    V, bend = _bend(d, P)
    return Mesh.from_polygons(V, [[int(v) for v in p] for p in polys],
                              f"quad grid {nx}x{ny} with hexagons {bend}")


VALID_MESHES = {"grid": noisy_grid, "delaunay": delaunay_disc, "fan": fan,
                "holes": holed_grid, "polygons": polygon_mesh}


# ---------------------------------------------------------------------- constraint sets
@dataclass
class Topology:
    """What the constraint generators need of a mesh, computed once."""
    mesh: Mesh
    loops: list            # boundary loops, longest first (faces on the left)
    graph: object          # edge-length CSR matrix
    interior: np.ndarray   # vertices on no boundary loop

    @staticmethod
    def of(mesh: Mesh) -> "Topology":
        loops = boundary_loops(mesh)
        on_bnd = np.zeros(len(mesh.V), dtype=bool)
        for loop in loops:
            on_bnd[loop] = True
        used = np.zeros(len(mesh.V), dtype=bool)
        used[mesh.corner_verts] = True
        return Topology(mesh, loops, edge_graph(mesh), np.flatnonzero(used & ~on_bnd))


def _oriented(d, chain: np.ndarray) -> list[int]:
    """The chain in a random one of its two orientations."""
    return [int(v) for v in (chain[::-1] if d.bool() else chain)]


def _rotated_loop(d, loop: np.ndarray) -> np.ndarray:
    """A loop in a random orientation starting at a random vertex."""
    loop = loop[::-1] if d.bool() else loop
    return np.roll(loop, -d.int(0, len(loop) - 1))


def _path_chain(d, topo: Topology) -> list[int] | None:
    """A shortest path of >= 3 vertices between two random vertices."""
    used = np.unique(topo.mesh.corner_verts)
    for _ in range(6):
        a, b = int(d.choice(used)), int(d.choice(used))
        path = shortest_path(topo.graph, a, b)
        if len(path) >= 3:
            return _oriented(d, path)
    return None


def _boundary_run(d, topo: Topology) -> list[int] | None:
    loop = topo.loops[d.int(0, len(topo.loops) - 1)] if d.bool(0.25) else topo.loops[0]
    if len(loop) < 4:
        return None
    loop = _rotated_loop(d, loop)
    k = d.int(3, len(loop) - 1)
    return [int(v) for v in loop[:k]]


def _interior_loop(d, topo: Topology) -> list[int] | None:
    """A vertex link or the boundary of a BFS ball of faces, as a simple loop."""
    mesh = topo.mesh
    for _ in range(4):
        if d.bool(0.5) and len(topo.interior):
            loop = vertex_link(mesh, int(d.choice(topo.interior)))
        else:
            ball = face_ball(mesh, d.int(0, len(mesh.face_sizes) - 1), d.int(1, 3))
            loop = ball_boundary(mesh, ball)
        if loop is not None and len(loop) >= 3:
            return [int(v) for v in _rotated_loop(d, loop)]
    return None


def _soft_or_mode(d, entry: dict, chain_like: bool) -> dict:
    """Optionally make a constraint soft (weights from tiny to huge) or mode exact."""
    if d.bool(0.2):
        entry["weight"] = d.choice((1e-3, 1.0, 10.0, 1e6, 1e6, 1e30))
    elif chain_like and d.bool(0.08):
        entry["mode"] = "exact"
        entry["scale"] = d.choice((1.0, 0.5, 3.0))
    return entry


def _rectangle(d, loop: np.ndarray) -> dict | None:
    if len(loop) < 4:
        return None
    loop = _rotated_loop(d, loop)
    cuts = sorted(int(x) for x in d.rng.choice(np.arange(1, len(loop)), 3, replace=False))
    bounds = [0] + cuts + [len(loop)]
    ring = np.concatenate([loop, loop[:1]])
    sides = [[int(v) for v in ring[bounds[k]:bounds[k + 1] + 1]] for k in range(4)]
    entry = {"type": "rectangle", "sides": sides}
    if d.bool(0.4):
        entry["axis_aligned"] = True
    if d.bool(0.25):
        entry["size"] = [d.float(0.2, 3.0), d.float(0.2, 3.0)]
    return entry


CONSTRAINT_KINDS = ("path_line", "boundary_line", "boundary_shape", "loop_circle",
                    "loop_shape", "interior_circle", "region", "rectangle", "angle", "pin")


def _one_constraint(d, topo: Topology, kind: str, entries: list) -> dict | None:
    mesh = topo.mesh
    if kind in ("path_line", "boundary_line"):
        chain = _path_chain(d, topo) if kind == "path_line" else _boundary_run(d, topo)
        if chain is None:
            return None
        entry = {"type": "line", "vertices": chain}
        r = d.int(0, 9)
        if r == 0:
            entry["direction"] = "U"
        elif r == 1:
            entry["direction"] = "V"
        elif r == 2:
            entry["direction"] = d.choice((45.0, -30.0, 137.5))
        return _soft_or_mode(d, entry, True)
    if kind == "boundary_shape":
        chain = _boundary_run(d, topo)
        return None if chain is None else _soft_or_mode(
            d, {"type": "keep_shape", "vertices": chain}, True)
    if kind in ("loop_circle", "loop_shape"):
        loop = topo.loops[d.int(0, len(topo.loops) - 1)]
        if len(loop) < 3:
            return None
        loop = [int(v) for v in _rotated_loop(d, loop)]
        if kind == "loop_circle":
            return _soft_or_mode(d, {"type": "circle", "vertices": loop}, True)
        return _soft_or_mode(d, {"type": "keep_shape", "vertices": loop + loop[:1]}, True)
    if kind == "interior_circle":
        loop = _interior_loop(d, topo)
        return None if loop is None else _soft_or_mode(
            d, {"type": "circle", "vertices": loop}, True)
    if kind == "region":
        faces = face_ball(mesh, d.int(0, len(mesh.face_sizes) - 1), d.int(0, 3))
        return _soft_or_mode(d, {"type": "keep_region", "faces": [int(f) for f in faces]},
                             True)
    if kind == "rectangle":
        loop = topo.loops[0] if d.bool(0.8) else _interior_loop(d, topo)
        entry = None if loop is None else _rectangle(d, np.asarray(loop))
        return None if entry is None else _soft_or_mode(d, entry, True)
    if kind == "angle":
        lines = [i for i, e in enumerate(entries) if e["type"] == "line"]
        if len(lines) < 2:
            return None
        a, b = (int(x) for x in d.rng.choice(lines, 2, replace=False))
        entry = {"type": "angle", "a": a, "b": b,
                 "degrees": d.choice((0.0, 90.0, 90.0, 45.0, d.float(-180, 180)))}
        return _soft_or_mode(d, entry, False)
    if kind == "pin":
        used = np.unique(mesh.corner_verts)
        return {"type": "pin", "vertex": int(d.choice(used)),
                "uv": [d.float(-1.0, 2.0), d.float(-1.0, 2.0)]}
    raise ValueError(kind)


def random_constraints(d, mesh: Mesh, max_count: int = 4) -> dict:
    """A constraints document of 0..max_count valid-looking constraints on ``mesh``: random
    shortest-path lines (either orientation, free or locked direction), boundary runs as
    lines and shapes, whole boundary loops as circles and closed shapes (either orientation,
    any start), interior loops as circles, face balls as regions, rectangles from four
    splits of a loop, angles between two of the lines, pins; some soft (weights 1e-3 ..
    1e30), some mode exact. They may contradict each other: that is for the solver to say.
    """
    topo = Topology.of(mesh)
    entries: list[dict] = []
    for _ in range(d.int(0, max_count)):
        kind = d.choice(CONSTRAINT_KINDS)
        entry = _one_constraint(d, topo, kind, entries)
        if entry is not None:
            entries.append(entry)
    return {"constraints": entries}


# --------------------------------------------------------------------- mesh pathologies
def _small_disc(d) -> Mesh:
    return noisy_grid(d) if d.bool(0.6) else fan(d, rings=d.int(1, 3))


def _closed_mesh(d) -> Mesh:
    if d.bool(0.5):
        V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
        F = [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]]
        return Mesh.from_triangles(V, F, "tetrahedron")
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    return Mesh.from_triangles(V, F, "octahedron")


def _torus_minus_face(d) -> Mesh:
    """A genus-1 surface with one boundary loop (a handle): a torus grid minus one face."""
    nu, nv = d.int(5, 12), d.int(4, 8)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    u, v = 2 * np.pi * i.ravel() / nu, 2 * np.pi * j.ravel() / nv
    V = np.column_stack([(2 + np.cos(v)) * np.cos(u), (2 + np.cos(v)) * np.sin(u), np.sin(v)])
    idx = lambda a, b: (a % nu) * nv + (b % nv)
    F = []
    for a in range(nu):
        for b in range(nv):
            F += [[idx(a, b), idx(a + 1, b), idx(a + 1, b + 1)],
                  [idx(a, b), idx(a + 1, b + 1), idx(a, b + 1)]]
    F.pop(d.int(0, len(F) - 1))
    return Mesh.from_triangles(V, F, f"torus {nu}x{nv} minus one face (handle)")


def _bowtie(d) -> Mesh:
    """Two fans sharing one vertex (a bow-tie / non-manifold vertex)."""
    one = fan(d, rings=1)
    V1, F1 = one.V, one.F
    # the second fan is the first reflected through its rim vertex 1, which both share
    V2 = 2 * V1[1] - V1
    map2 = np.arange(len(V1)) + len(V1)
    map2[1] = 1
    V, F = _compact(np.concatenate([V1, V2]), np.concatenate([F1, map2[F1]]))
    return Mesh.from_triangles(V, F, "two fans sharing one vertex (bow-tie)")


MESH_PATHOLOGIES = ("nan_coord", "inf_coord", "huge_coord", "tiny_scale", "duplicate_face",
                    "zero_area", "repeated_corner", "non_manifold_edge", "bowtie", "flipped",
                    "isolated_vertex", "closed", "handle", "out_of_range", "negative_index",
                    "empty", "obj_garbage", "obj_huge_index", "tube")


def mesh_pathology(d, kind: str | None = None) -> tuple[Mesh | None, str, str | None]:
    """A broken mesh: (mesh or None, kind, OBJ text for the file-reading kinds); ``kind``
    one of MESH_PATHOLOGIES, default drawn."""
    kind = d.choice(MESH_PATHOLOGIES) if kind is None else kind
    if kind == "closed":
        return _closed_mesh(d), kind, None
    if kind == "handle":
        return _torus_minus_face(d), kind, None
    if kind == "bowtie":
        return _bowtie(d), kind, None
    if kind == "tube":
        # a grid rolled into a cylinder: valid (two boundary loops), seamless
        nx, ny = d.int(4, 16), d.int(2, 8)
        i, j = np.meshgrid(np.arange(nx), np.arange(ny + 1), indexing="ij")
        t = 2 * np.pi * i.ravel() / nx
        V = np.column_stack([np.cos(t), np.sin(t), j.ravel() / ny * d.float(0.3, 3)])
        idx = lambda a, b: (a % nx) * (ny + 1) + b
        F = [f for a in range(nx) for b in range(ny) for f in
             ([idx(a, b), idx(a + 1, b), idx(a + 1, b + 1)],
              [idx(a, b), idx(a + 1, b + 1), idx(a, b + 1)])]
        return Mesh.from_triangles(V, F, f"tube {nx}x{ny}"), kind, None
    if kind == "empty":
        return Mesh(np.zeros((d.int(0, 3), 3)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                    "no faces"), kind, None
    if kind == "obj_garbage":
        raw = d.rng.integers(0, 256, d.int(0, 200)).astype(np.uint8).tobytes()
        text = d.choice(("", raw.decode("latin-1"), "v 0 0 0\nv 1 0 0\nf 1 2\n",
                         "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", "v 1 2\nf 1 1 1\n",
                         "f 1 2 3\n"))
        return None, kind, text
    if kind == "obj_huge_index":
        text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 %d\n" % d.choice((2 ** 63, 10 ** 30, -(2 ** 70)))
        return None, kind, text
    base = _small_disc(d)
    V, F = base.V.copy(), base.F.copy()
    n, m = len(V), len(F)
    v = d.int(0, n - 1)
    if kind == "nan_coord":
        V[v, d.int(0, 2)] = np.nan
    elif kind == "inf_coord":
        V[v, d.int(0, 2)] = d.choice((np.inf, -np.inf))
    elif kind == "huge_coord":
        V = V * d.choice((1e150, 1e200, 1e300))
    elif kind == "tiny_scale":
        V = V * d.choice((1e-150, 1e-200, 1e-300))
    elif kind == "duplicate_face":
        f = F[d.int(0, m - 1)]
        F = np.concatenate([F, [np.roll(f, d.int(0, 2))]])
    elif kind == "zero_area":
        f = F[d.int(0, m - 1)]
        if d.bool():
            V[f[0]] = V[f[1]]                       # coincident vertices
        else:
            V[f[2]] = 0.5 * (V[f[0]] + V[f[1]])     # collinear corners
    elif kind == "repeated_corner":
        f = d.int(0, m - 1)
        F[f, 2] = F[f, 1]
    elif kind == "non_manifold_edge":
        e = polygon_edges(base)
        # an interior edge: shared by two faces; a third face on it makes it non-manifold
        E2 = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, counts = np.unique(E2, axis=0, return_counts=True)
        a, b = uniq[counts == 2][d.int(0, int((counts == 2).sum()) - 1)] if (counts == 2).any() \
            else e[0]
        V = np.concatenate([V, [0.5 * (V[a] + V[b]) + np.array([0.0, 0.0, 0.3])]])
        F = np.concatenate([F, [[a, b, n]]])
    elif kind == "flipped":
        rows = d.rng.choice(m, d.int(1, max(1, m // 3)), replace=False)
        F[rows] = F[rows][:, [0, 2, 1]]
    elif kind == "isolated_vertex":
        V = np.concatenate([V, d.rng.uniform(-1, 1, (d.int(1, 3), 3))])
    elif kind == "out_of_range":
        F[d.int(0, m - 1), d.int(0, 2)] = n + d.int(0, 5)
    elif kind == "negative_index":
        F[d.int(0, m - 1), d.int(0, 2)] = -d.int(1, 3)
    return Mesh.from_triangles(V, F, f"{kind} of {base.recipe}"), kind, None


# ---------------------------------------------------------------- constraint pathologies
CONSTRAINT_PATHOLOGIES = (
    "out_of_range", "non_integer", "duplicate_index", "non_edge", "short_chain",
    "loop_line", "open_circle", "contradict_pins_exact", "contradict_rect_line",
    "contradict_angles", "bad_number", "bad_rectangle", "bad_region", "bad_pin",
    "duplicate_pin", "bad_angle", "bad_document", "bad_json_text", "bad_direction",
    "many_lines", "api_bad_values", "api_branch", "coincident_pins")

_BAD_NUMBERS = (float("nan"), float("inf"), -1.0, 0.0, "1", None, True, 10 ** 400, 1e308, [1.0])


def _grid_line(nx: int, row: int, i0: int, i1: int) -> list[int]:
    return [row * (nx + 1) + i for i in range(i0, i1)]


@dataclass
class _Bad:
    """What the constraint-pathology builders share: the draw, the mesh's topology, a valid
    chain to spoil, and the index the first bad entry will have in the document."""
    d: object
    topo: Topology
    chain: list
    k: int

    @property
    def n(self) -> int:
        return len(self.topo.mesh.V)


def _bad_out_of_range(b: _Bad) -> list[dict]:
    c = list(b.chain)
    c[b.d.int(0, len(c) - 1)] = b.d.choice((b.n, b.n + 7, -1, -b.n - 1, 2 ** 63, 10 ** 100))
    return [{"type": b.d.choice(("line", "keep_shape")), "vertices": c}]


def _bad_non_integer(b: _Bad) -> list[dict]:
    c = list(b.chain)
    c[b.d.int(0, len(c) - 1)] = b.d.choice((1.5, "3", None, [1], {"k": 1}, float("nan")))
    return [{"type": "line", "vertices": c}]


def _bad_duplicate_index(b: _Bad) -> list[dict]:
    chain = b.chain
    return [{"type": "line", "vertices": chain + [chain[0]] if b.d.bool() else
             chain[:1] + chain}]


def _bad_non_edge(b: _Bad) -> list[dict]:
    # consecutive vertices that share no edge: every other vertex of a path
    loop = b.topo.loops[0]
    path = shortest_path(b.topo.graph, int(loop[0]), int(loop[len(loop) // 2]))
    skip = [int(v) for v in path[::2]]
    if len(skip) < 3:
        skip = [int(path[0]), int(path[-1]), int(path[len(path) // 2])]
    return [{"type": b.d.choice(("line", "keep_shape")), "vertices": skip}]


def _bad_short_chain(b: _Bad) -> list[dict]:
    return [{"type": b.d.choice(("line", "circle", "keep_shape")),
             "vertices": b.d.choice(([], b.chain[:1], b.chain[:2]))}]


def _bad_loop_line(b: _Bad) -> list[dict]:
    loop = [int(v) for v in b.topo.loops[0]]
    return [{"type": "line", "vertices": loop + loop[:1]}]


def _bad_open_circle(b: _Bad) -> list[dict]:
    return [{"type": "circle", "vertices": _boundary_run(b.d, b.topo) or b.chain}]


def _bad_pins_exact(b: _Bad) -> list[dict]:
    # the chain's ends pinned farther apart than its exact length allows
    P = b.topo.mesh.V[b.chain]
    length = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
    return [{"type": "line", "vertices": b.chain, "mode": "exact", "scale": 1.0},
            {"type": "pin", "vertex": b.chain[0], "uv": [0.0, 0.0]},
            {"type": "pin", "vertex": b.chain[-1], "uv": [3.0 * length + 1.0, 0.0]}]


def _bad_coincident_pins(b: _Bad) -> list[dict]:
    # a hard line's two ends pinned to one UV point: the line would fold onto it
    uv = [b.d.float(-1.0, 2.0), b.d.float(-1.0, 2.0)]
    return [{"type": "line", "vertices": b.chain},
            {"type": "pin", "vertex": b.chain[0], "uv": uv},
            {"type": "pin", "vertex": b.chain[-1], "uv": list(uv)}]


def _bad_rect_line(b: _Bad) -> list[dict]:
    # an axis-aligned rectangle and a 45 degree line along its bottom side
    rect = _rectangle(b.d, b.topo.loops[0])
    if rect is None:
        return [{"type": "circle", "vertices": b.chain}]
    rect["axis_aligned"] = True
    side = rect["sides"][0]
    if len(side) < 3:
        side = side + rect["sides"][1][1:2]
    return [rect, {"type": "line", "vertices": side, "direction": 45.0}]


def _bad_angles(b: _Bad) -> list[dict]:
    other = _path_chain(b.d, b.topo) or b.chain
    return [{"type": "line", "vertices": b.chain}, {"type": "line", "vertices": other},
            {"type": "angle", "a": b.k, "b": b.k + 1, "degrees": 90.0},
            {"type": "angle", "a": b.k, "b": b.k + 1, "degrees": 0.0}]


def _bad_number(b: _Bad) -> list[dict]:
    key = b.d.choice(("weight", "scale", "degrees", "direction_degrees", "direction"))
    value = b.d.choice(_BAD_NUMBERS)
    if key == "degrees":
        return [{"type": "line", "vertices": b.chain},
                {"type": "line", "vertices": _path_chain(b.d, b.topo) or b.chain[::-1]},
                {"type": "angle", "a": b.k, "b": b.k + 1, "degrees": value}]
    if key == "direction_degrees":
        return [{"type": "line", "vertices": b.chain, "direction": "ANGLE",
                 "direction_degrees": value}]
    if key == "direction":
        return [{"type": "line", "vertices": b.chain,
                 "direction": b.d.choice((1e300, float("nan"), "DIAGONAL", None, -1e20))}]
    return [{"type": "line", "vertices": b.chain, key: value}]


def _bad_rectangle(b: _Bad) -> list[dict]:
    rect = _rectangle(b.d, b.topo.loops[0]) or {"type": "rectangle", "sides": [b.chain] * 4}
    r = b.d.int(0, 4)
    if r == 0:
        rect["sides"] = rect["sides"][:3]
    elif r == 1:
        rect["sides"] = rect["sides"] + [rect["sides"][0]]
    elif r == 2:
        rect["sides"] = []
    elif r == 3:
        rect["size"] = b.d.choice(([1.0], [1e9, 1e-9], [float("nan"), 1.0], [0, 1], "2x1"))
    else:
        rect["sides"][b.d.int(0, 3)] = []
    return [rect]


def _bad_region(b: _Bad) -> list[dict]:
    nf = len(b.topo.mesh.face_sizes)
    return [{"type": "keep_region",
             "faces": b.d.choice(([], [nf], [-1], [0, 0], [0.5], list(range(nf + 2))))}]


def _bad_pin(b: _Bad) -> list[dict]:
    return [{"type": "pin", "vertex": b.d.choice((0, b.n, -1, 1.5)),
             "uv": b.d.choice(([0.5, 0.5, 0.5], [float("nan"), 0.0], [0.5], "0.5,0.5",
                               [1e308, -1e308], [0.5, 0.5]))}]


def _bad_duplicate_pin(b: _Bad) -> list[dict]:
    v = int(b.d.choice(np.unique(b.topo.mesh.corner_verts)))
    return [{"type": "pin", "vertex": v, "uv": [0.0, 0.0]},
            {"type": "pin", "vertex": v, "uv": [1.0, 0.5]}]


def _bad_angle(b: _Bad) -> list[dict]:
    r = b.d.int(0, 2)
    return [{"type": "line", "vertices": b.chain},
            {"type": "pin", "vertex": b.chain[0], "uv": [0.0, 0.0]},
            {"type": "angle", "a": b.k, "b": (b.k, b.k + 1, b.k + 5)[r], "degrees": 30.0}]


def _bad_direction(b: _Bad) -> list[dict]:
    return [{"type": "line", "vertices": b.chain,
             "direction": b.d.choice(("ANGLE", "diagonal", 0, 1e300, -720.0, "u"))}]


def _many_lines(b: _Bad) -> list[dict]:
    # shortest paths across the island between opposite boundary vertices: many lines on
    # one island (a matter of time, not of validity)
    loop = b.topo.loops[0]
    lines = [[int(v) for v in shortest_path(b.topo.graph, int(p), int(q))]
             for p, q in zip(loop[::3], loop[len(loop) // 2::3])]
    return [{"type": "line", "vertices": p} for p in lines if len(p) >= 3][:b.d.int(6, 20)]


def _bad_document(b: _Bad) -> dict:
    chain = b.chain
    return b.d.choice((
        [], {"constraints": {}}, {"constraints": [1, 2]}, {"other": []},
        {"constraints": [], "extra": 1}, {"constraints": [{"type": "line"}]},
        {"constraints": [{"type": "straight", "vertices": chain}]},
        {"constraints": [{"type": "line", "vertices": chain, "colour": 1}]},
        {"constraints": [{"type": "line", "vertices": chain, "name": ""}]},
        {"constraints": [{"type": "line", "vertices": chain, "name": "x"},
                         {"type": "line", "vertices": chain[::-1], "name": "x"}]}))


def _bad_json_text(b: _Bad) -> str:
    return b.d.choice((
        "[" * 100000 + "]" * 100000, '{"constraints": [', "NaN",
        '{"constraints": [{"type": "line", "vertices": [0, 1, Infinity]}]}', "\udcff",
        '{"constraints": [{"type": "pin", "vertex": 0, "uv": [NaN, 0]}]}', ""))


_BAD_ENTRIES = {
    "out_of_range": _bad_out_of_range, "non_integer": _bad_non_integer,
    "duplicate_index": _bad_duplicate_index, "non_edge": _bad_non_edge,
    "short_chain": _bad_short_chain, "loop_line": _bad_loop_line,
    "open_circle": _bad_open_circle, "contradict_pins_exact": _bad_pins_exact,
    "contradict_rect_line": _bad_rect_line, "contradict_angles": _bad_angles,
    "bad_number": _bad_number, "bad_rectangle": _bad_rectangle, "bad_region": _bad_region,
    "bad_pin": _bad_pin, "duplicate_pin": _bad_duplicate_pin, "bad_angle": _bad_angle,
    "bad_direction": _bad_direction, "many_lines": _many_lines,
    "coincident_pins": _bad_coincident_pins}


def constraint_pathology(d, mesh: Mesh, kind: str | None = None
                         ) -> tuple[dict | None, list | None, str | None, str]:
    """A broken constraint input for ``mesh``: (JSON doc, Python-API constraint list, or a
    constraints file's text), with its kind (one of CONSTRAINT_PATHOLOGIES, default drawn).
    A few valid constraints may come along."""
    topo = Topology.of(mesh)
    valid = random_constraints(d, mesh, max_count=2)["constraints"] if d.bool(0.4) else []
    chain = _path_chain(d, topo) or [int(v) for v in topo.loops[0][:3]]
    kind = d.choice(CONSTRAINT_PATHOLOGIES) if kind is None else kind
    b = _Bad(d, topo, chain, len(valid))
    if kind == "bad_document":
        return _bad_document(b), None, None, kind
    if kind == "bad_json_text":
        return None, None, _bad_json_text(b), kind
    if kind in ("api_bad_values", "api_branch"):
        return None, _api_pathology(d, topo, chain, kind), None, kind
    return {"constraints": valid + _BAD_ENTRIES[kind](b)}, None, None, kind


def _api_pathology(d, topo: Topology, chain: list[int], kind: str) -> list:
    """Constraint objects built directly (the Python API), with values the JSON reader
    would refuse: the same checks must hold at the array API."""
    from constrained_unwrap.constraints.model import Constraint
    n = len(topo.mesh.V)
    if kind == "api_branch":
        hub = chain[1]
        nbrs = np.flatnonzero(topo.graph[hub].toarray().ravel())
        E = np.array([[hub, int(w)] for w in nbrs[:3]], dtype=np.int64)
        return [Constraint("line", "branchy", edges=E)]
    r = d.int(0, 9)
    c = Constraint("line", "bad", vertices=np.array(chain, dtype=np.int64))
    if r == 0:
        c.vertices = np.array(chain, dtype=float) + 0.5
    elif r == 1:
        c.vertices = np.array(chain[:-1] + [n + 3], dtype=np.int64)
    elif r == 2:
        # weight 0 is valid (the constraint is off); the range is [0, 1e12]
        c.hard, c.weight = False, d.choice((float("nan"), -1.0, 1e13, float("inf")))
    elif r == 3:
        c.scale, c.mode = d.choice((float("nan"), -2.0, 0.0, float("inf"))), "exact"
    elif r == 4:
        c.direction, c.direction_degrees = "ANGLE", d.choice((float("nan"), float("inf")))
    elif r == 5:
        c = Constraint("pin", "bad pin", vertex=chain[0],
                       uv=d.choice(((0.5, 0.5, 0.5), (float("nan"), 0.0), (0.5,))))
    elif r == 6:
        c = Constraint("rectangle", "bad rect",
                       sides=[np.array(chain[:2]), np.array(chain[1:3]), np.array(chain[2:])])
    elif r == 7:
        c = Constraint("keep_region", "bad region",
                       faces=d.choice((np.zeros(0, np.int64), np.array([10 ** 6]),
                                       np.array([-1]))))
    elif r == 8:
        c = Constraint("circle", "bad circle", vertices=np.array(chain, dtype=np.int64),
                       mode=d.choice(("weird", "EXACT")))
    else:
        c = Constraint("line", "bad dir", vertices=np.array(chain, dtype=np.int64),
                       direction=d.choice(("DIAGONAL", "u", "")))
    return [c]


# ------------------------------------------------------------------------------- cases
@dataclass
class Case:
    """One generated input, everything a run needs.

    family : the table row it counts in
    method : ARAP / LSCM / ABF
    route : "direct" (``solve_island`` on the triangle arrays: the Python API), "islands"
        (``bridge.islands.build_islands`` on the polygons, as the batch does), "obj" (an
        OBJ file read by ``bridge.meshio.read_mesh``, then islands) or "blender" (a bpy Mesh
        through ``unwrap.solve_mesh``, placement PACK: the operator's and batch's path)
    mesh : the polygon mesh (None when only ``obj_text`` is given)
    doc : a constraints document (dict) for ``constraints.io.parse_constraints``
    api : mesh-level ``Constraint`` objects given directly (the Python API)
    json_text : a constraints file's text, read by ``constraints.io.load_constraints_json``
    obj_text : an OBJ file's text (route obj)
    b, bc : array-API pins (route direct)
    kind : what was generated (mesh kind, pathology kind)
    invalid : the input is invalid by the product's own rules (README, constraints.io), so
        the only right answer is a named error; an "ok" result is a silent acceptance
    """
    family: str
    method: str
    route: str
    mesh: Mesh | None = None
    doc: dict | None = None
    api: list | None = None
    json_text: str | None = None
    obj_text: str | None = None
    b: np.ndarray | None = None
    bc: np.ndarray | None = None
    kind: str = ""
    invalid: bool = False

    def size(self) -> int:
        """Vertices plus 10 per constraint: how "small" a reproducer is."""
        n = len(self.mesh.V) if self.mesh is not None else 0
        k = len(self.doc.get("constraints", [])) if isinstance(self.doc, dict) and \
            isinstance(self.doc.get("constraints"), list) else 0
        return n + 10 * (k + len(self.api or ()))

    def describe(self) -> dict:
        """A JSON-able description (with the constraint document) for reports."""
        def clean(x):
            if isinstance(x, float) and not math.isfinite(x):
                return repr(x)
            if isinstance(x, int) and not isinstance(x, bool) and abs(x) > 2 ** 63:
                return f"int({x:.3e})" if abs(x) < 10 ** 300 else "int(10**400+)"
            if isinstance(x, dict):
                return {str(k): clean(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [clean(v) for v in x]
            if isinstance(x, np.ndarray):
                return clean(x.tolist())
            return x if x is None or isinstance(x, (bool, int, float, str)) else repr(x)
        out = {"family": self.family, "method": self.method, "route": self.route,
               "kind": self.kind, "invalid": self.invalid, "mesh": self.mesh.recipe if self.mesh is not None else None,
               "vertices": len(self.mesh.V) if self.mesh is not None else None,
               "faces": len(self.mesh.face_sizes) if self.mesh is not None else None}
        if self.doc is not None:
            out["doc"] = clean(self.doc)
        if self.api is not None:
            out["api"] = [clean({k: getattr(c, k) for k in ("type", "name", "vertices",
                                                             "edges", "faces", "sides", "uv",
                                                             "vertex", "weight", "hard",
                                                             "scale", "mode", "direction",
                                                             "direction_degrees")})
                          for c in self.api]
        if self.json_text is not None:
            out["json_text"] = self.json_text[:120] + ("..." if len(self.json_text) > 120
                                                       else "")
        if self.obj_text is not None:
            out["obj_text"] = self.obj_text[:200]
        if self.b is not None:
            out["b"], out["bc"] = clean(self.b), clean(self.bc)
        return out


VALID_FAMILIES = tuple(VALID_MESHES)
FAMILIES = VALID_FAMILIES + ("mesh_pathology", "constraint_pathology")


ROUTES = ("direct", "islands", "obj", "blender")


def _route(d, mesh: Mesh, routes=ROUTES) -> str:
    """A route for a valid mesh among ``routes`` ("direct" needs triangles)."""
    usable = [r for r in routes if r != "direct" or mesh.is_triangles]
    return d.choice(usable)


_ALWAYS_INVALID_MESH = {"nan_coord", "inf_coord", "duplicate_face", "zero_area",
                        "repeated_corner", "non_manifold_edge", "flipped", "closed", "handle",
                        "out_of_range", "negative_index", "empty", "obj_garbage",
                        "obj_huge_index"}
_ALWAYS_INVALID_CONSTRAINT = {
    "out_of_range", "non_integer", "duplicate_index", "non_edge", "short_chain", "loop_line",
    "open_circle", "contradict_pins_exact", "contradict_rect_line", "contradict_angles",
    "bad_rectangle", "bad_region", "duplicate_pin", "bad_angle", "bad_document",
    "bad_json_text", "api_bad_values", "api_branch", "coincident_pins"}


def _usable_number(x, positive: bool = False, bound: float = 1e6) -> bool:
    """A value the solver can use: a finite real (not bool), |x| <= bound, > 0 if asked."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        x = float(x)
    except OverflowError:
        return False
    return math.isfinite(x) and abs(x) <= bound and (x > 0 or not positive)


def _invalid(case: Case) -> bool:
    """Whether a pathology case's input is invalid by the product's rules (see Case)."""
    kind = case.kind
    if case.family == "mesh_pathology":
        return kind in _ALWAYS_INVALID_MESH or (
            kind in ("bowtie", "isolated_vertex") and case.route == "direct")
    if case.family != "constraint_pathology":
        return False
    if kind in _ALWAYS_INVALID_CONSTRAINT:
        return True
    entries = case.doc["constraints"] if case.doc else []
    bad = entries[-1] if entries else {}
    if kind == "bad_number":
        line = next(e for e in reversed(entries) if e["type"] in ("line", "angle"))
        if line["type"] == "angle":
            return not _usable_number(line["degrees"])
        if "weight" in line:
            # the documented range (constraints.validate): a finite number in [0, 1e12]
            w = line["weight"]
            return not (_usable_number(w, bound=1e12) and w >= 0)
        if "scale" in line:
            # the documented range: a finite number in [1e-6, 1e6]
            s = line["scale"]
            return not (_usable_number(s, positive=True, bound=1e6) and s >= 1e-6)
        if "direction_degrees" in line:
            return not _usable_number(line["direction_degrees"])
        return not (_usable_number(line.get("direction")) or
                    line.get("direction") in ("U", "V", "FREE"))
    if kind == "bad_pin":
        return not (bad.get("vertex") == 0 and bad.get("uv") == [0.5, 0.5])
    if kind == "bad_direction":
        return not (_usable_number(bad.get("direction")) or
                    str(bad.get("direction")).upper() in ("U", "V", "FREE"))
    return False


def build_case(family: str, d, method: str | None = None, kind: str | None = None,
               routes=ROUTES) -> Case:
    """A case of ``family`` from the draw ``d`` (see the module docstring); ``method`` and
    the pathology ``kind`` are drawn unless given, the route among ``routes``."""
    method = d.choice(METHODS) if method is None else method
    if family in VALID_MESHES:
        mesh = VALID_MESHES[family](d)
        route = _route(d, mesh, routes)
        case = Case(family, method, route, mesh, doc=random_constraints(d, mesh),
                    kind=mesh.recipe.split()[0])
        if route == "direct" and d.bool(0.12):
            b = np.unique(d.rng.choice(len(mesh.V), d.int(1, 3), replace=False))
            case.b, case.bc = b.astype(np.int64), d.rng.uniform(-1, 1, (len(b), 2))
        return case
    if family == "mesh_pathology":
        mesh, kind, obj_text = mesh_pathology(d, kind)
        if obj_text is not None:
            return Case(family, method, "obj", None, obj_text=obj_text, kind=kind,
                        invalid=True)
        # an OBJ file's negative face index is a valid relative reference (counted back from
        # the vertices read so far), not this pathology: array routes only
        routes = ("direct", "islands") if kind == "negative_index" else ("direct", "islands",
                                                                         "obj")
        route = d.choice(routes) if len(mesh.face_sizes) else "islands"
        doc = None
        if d.bool(0.3) and len(mesh.face_sizes) and kind not in ("empty",):
            try:
                doc = random_constraints(d, mesh, max_count=1)
            except (IndexError, ValueError, KeyError):
                doc = None                  # the broken topology has no valid chain to offer
        case = Case(family, method, route, mesh, doc=doc, kind=kind)
        case.invalid = _invalid(case)
        return case
    if family == "constraint_pathology":
        mesh = d.choice((noisy_grid, delaunay_disc, polygon_mesh))(d)
        doc, api, text, kind = constraint_pathology(d, mesh, kind)
        case = Case(family, method, _route(d, mesh, routes), mesh, doc=doc, api=api,
                    json_text=text, kind=kind)
        case.invalid = _invalid(case)
        return case
    raise ValueError(f"unknown family {family!r}")


def cases(family: str | None = None, method: str | None = None, kind: str | None = None,
          routes=ROUTES):
    """Hypothesis strategy of cases of one family (or any valid one), one method, one
    pathology kind, some routes."""
    from hypothesis import strategies as st

    @st.composite
    def strategy(draw):
        fam = family if family is not None else draw(st.sampled_from(VALID_FAMILIES))
        return build_case(fam, HypothesisDraw(draw), method, kind, routes)
    return strategy()
