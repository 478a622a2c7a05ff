"""Generated test meshes and loaders for the real meshes in tests/meshes (used by several test
files and by the benchmarks)."""
from __future__ import annotations

import gzip
import os
import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np

# Real public meshes, gzip-compressed, with their origin and licence in tests/meshes/README.md.
REAL_MESHES = Path(__file__).resolve().parent / "meshes"


def grid(nx: int, ny: int, jitter: float = 0.0, seed: int = 0):
    """Triangulated unit-square grid in the plane z=0, (nx+1)*(ny+1) vertices, CCW faces."""
    x, y = np.meshgrid(np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1))
    P = np.column_stack([x.ravel(), y.ravel()])
    if jitter:
        rng = np.random.default_rng(seed)
        inner = (P[:, 0] > 0) & (P[:, 0] < 1) & (P[:, 1] > 0) & (P[:, 1] < 1)
        P[inner] += rng.uniform(-jitter, jitter, (inner.sum(), 2)) / max(nx, ny)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    F = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return np.column_stack([P, np.zeros(len(P))]), F


def disc(rings: int = 12, seed: int = 0):
    """Irregular flat disc: concentric rings of vertices, Delaunay-like triangulation."""
    from scipy.spatial import Delaunay
    pts = [np.zeros((1, 2))]
    rng = np.random.default_rng(seed)
    for r in range(1, rings + 1):
        k = 6 * r
        t = np.linspace(0, 2 * np.pi, k, endpoint=False) + rng.uniform(0, 0.3)
        rad = r / rings * (1 + (0.02 * rng.standard_normal(k) if r < rings else 0))
        pts.append(np.column_stack([rad * np.cos(t), rad * np.sin(t)]))
    P = np.concatenate(pts)
    F = Delaunay(P).simplices
    P3 = np.column_stack([P, np.zeros(len(P))])
    return P3, orient_up(P3, F)


def orient_up(V, F):
    """Make planar faces counter-clockwise seen from +z."""
    e1, e2 = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
    flip = (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) < 0
    F = F.copy()
    F[flip] = F[flip][:, [0, 2, 1]]
    return F


def cylinder_patch(nu: int = 20, nv: int = 10, angle: float = 2.5, radius: float = 1.0,
                   height: float = 1.5, jitter: float = 0.3, seed: int = 0):
    """A discretely developable patch: a prism over a polygon inscribed in a circle.

    Columns of vertices lie on rulings of the cylinder at irregular angles; vertices move
    along their ruling by a random jitter. Every triangle spans two neighbouring rulings, so
    it lies in their plane and the mesh has zero angle defect: it unrolls isometrically.

    Returns V (n,3), F (m,3) and the exact flat pre-image P (n,2) (arc replaced by chords).
    """
    rng = np.random.default_rng(seed)
    V2, F = grid(nu, nv)
    steps = 1 + jitter * rng.uniform(-1, 1, nu)
    theta = np.concatenate([[0], np.cumsum(steps)]) / steps.sum() * angle
    col = np.rint(V2[:, 0] * nu).astype(int)
    row = np.rint(V2[:, 1] * nv).astype(int)
    dz = height / nv
    z = row * dz + np.where((row > 0) & (row < nv), jitter * dz * rng.uniform(-1, 1, len(row)), 0)
    V = np.column_stack([radius * np.cos(theta[col]), radius * np.sin(theta[col]), z])
    chord = 2 * radius * np.sin(np.diff(theta) / 2)
    s = np.concatenate([[0], np.cumsum(chord)])[col]
    return V, F, np.column_stack([s, z])


def mesh_path(name: str) -> Path:
    """Path of the real mesh ``name`` (e.g. "lion.off") as a plain file.

    The repository holds ``tests/meshes/NAME.gz``; it is decompressed once into a per-user
    temporary folder (written to a temporary name, then renamed, so parallel test processes
    never read half a file) and reused while its size matches the archive's.
    """
    archive = REAL_MESHES / f"{name}.gz"
    if not archive.is_file():
        raise FileNotFoundError(f"{archive} is missing: the real test meshes live in the "
                                "repository (tests/meshes)")
    cache = Path(tempfile.gettempdir()) / f"constrained_unwrap_meshes_{os.getuid()}"
    cache.mkdir(exist_ok=True)
    target = cache / name
    with open(archive, "rb") as fh:        # gzip's trailer holds the size modulo 2**32
        fh.seek(-4, os.SEEK_END)
        size = struct.unpack("<I", fh.read(4))[0]
    if not (target.is_file() and target.stat().st_size % 2**32 == size):
        fd, tmp = tempfile.mkstemp(dir=cache, prefix=name)
        with os.fdopen(fd, "wb") as out, gzip.open(archive, "rb") as src:
            shutil.copyfileobj(src, out)
        os.replace(tmp, target)
    return target


def real_mesh(name: str):
    """(V, F) of a real mesh of tests/meshes, triangulated."""
    path = mesh_path(name)
    from constrained_unwrap.bridge.islands import triangulate
    from constrained_unwrap.bridge.meshio import read_mesh
    mesh = read_mesh(path)
    return mesh.V, triangulate(mesh.V, mesh.face_sizes, mesh.corner_verts)[0]


def cut_open(V, F, seam):
    """The island of a closed triangle mesh cut along the vertex path `seam` (a slit: the
    path's inner vertices split in two), by the add-on's own seam splitting."""
    from constrained_unwrap.bridge.islands import build_islands
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    start = F.ravel()
    end = F[:, [1, 2, 0]].ravel()
    key = np.minimum(start, end) * n + np.maximum(start, end)
    ukey, corner_edges = np.unique(key, return_inverse=True)
    seam = np.asarray(seam, dtype=np.int64)
    cut_keys = np.minimum(seam[:-1], seam[1:]) * n + np.maximum(seam[:-1], seam[1:])
    islands = build_islands(V, np.full(len(F), 3), start, corner_edges.ravel(),
                            np.isin(ukey, cut_keys), np.ones(len(F), dtype=bool))
    assert len(islands.islands) == 1
    isl = islands.islands[0]
    return isl.V, isl.F


def seam_path(V, F):
    """A shortest edge path between two far-apart vertices (double sweep): a seam that opens
    a closed genus-0 mesh into a disc."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = sp.coo_matrix((w, (E[:, 0], E[:, 1])), (len(V), len(V))).tocsr()
    a = int(np.argmax(dijkstra(G, directed=False, indices=0)))
    d, pred = dijkstra(G, directed=False, indices=a, return_predecessors=True)
    b = int(np.argmax(d))
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    return np.array(path[::-1])


class Walker:
    """Vertex paths and rings on a mesh by graph shortest paths (scipy.sparse.csgraph)."""

    def __init__(self, V, F):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import dijkstra
        from constrained_unwrap.solvers.mesh import MeshGeometry
        self.V, self.F = V, F
        self.geom = MeshGeometry(V, F)
        E, n = self.geom.edges, self.geom.n
        self._dijkstra = dijkstra
        self.hops = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), (n, n)).tocsr()
        w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
        self.lengths = sp.coo_matrix((w, (E[:, 0], E[:, 1])), (n, n)).tocsr()
        to_bnd = dijkstra(self.hops, directed=False, indices=self.geom.boundary_vertices,
                          min_only=True, unweighted=True)
        self.centre = int(np.argmax(to_bnd))          # the vertex deepest inside

    def ring(self, k):
        h = self._dijkstra(self.hops, directed=False, indices=self.centre, unweighted=True)
        return np.flatnonzero(h == k), h

    def path(self, a, b):
        _, pred = self._dijkstra(self.lengths, directed=False, indices=a,
                                 return_predecessors=True)
        p = [b]
        while p[-1] != a:
            p.append(pred[p[-1]])
        return np.array(p[::-1])

    def chord(self, k, turn=0.0):
        """Geodesic-ish path between two vertices of the k-ring, across the centre; `turn`
        rotates the chord's start along the ring (as a fraction of its vertices)."""
        ring, _ = self.ring(k)
        a = ring[int(turn * len(ring)) % len(ring)]
        b = ring[np.argmax(np.linalg.norm(self.V[ring] - self.V[a], axis=1))]
        return self.path(a, b)

    def disc(self, k):
        """Faces of the k-ring disc around the centre and its boundary loop."""
        _, h = self.ring(k)
        faces = np.flatnonzero((h[self.F] <= k).all(axis=1))
        Fr = self.F[faces]
        H = np.concatenate([Fr[:, [0, 1]], Fr[:, [1, 2]], Fr[:, [2, 0]]])
        n = len(self.V)
        key = np.minimum(H[:, 0], H[:, 1]) * n + np.maximum(H[:, 0], H[:, 1])
        u, cnt = np.unique(key, return_counts=True)
        from constrained_unwrap.constraints.chains import order_chain
        loop, closed = order_chain(np.column_stack([u[cnt == 1] // n, u[cnt == 1] % n]), "d")
        assert closed
        return faces, loop


def lion_layout():
    """lion.off with our LSCM layout as its existing UVs, an interior chain (the one the
    Straighten benchmark uses) and its outer boundary loop: the enforce/deform test case."""
    import sys
    from constrained_unwrap.solvers.lscm import lscm
    from constrained_unwrap.solvers.mesh import MeshGeometry
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from straighten import interior_chain
    V, F = real_mesh("lion.off")
    UV, _ = lscm(V, F)
    geom = MeshGeometry(V, F)
    return V, F, UV, interior_chain(V, F), geom.boundary_loops[geom.outer_loop]


def stored_uv(ob):
    """(L,2) float32 UVs of a Blender object as stored in its Mesh (leaves Edit Mode to read
    them, then returns to it)."""
    import bpy
    from constrained_unwrap.bridge import mesh_data
    was_edit = bpy.context.mode == 'EDIT_MESH'
    if was_edit:
        bpy.ops.object.mode_set(mode='OBJECT')
    uv = mesh_data.read_uv(ob.data).copy()
    if was_edit:
        bpy.ops.object.mode_set(mode='EDIT')
    return uv


def trimmed_patch(nx: int = 12, ny: int = 8, trim: float = 1.55, notch: float = 0.1,
                  height=None, hole: float = 0.0):
    """A doubly curved grid patch over [0,3] x [0,2] (z = 0.3 sin x + 0.2 y^2 unless `height`
    (x, y) -> z is given) with its top-right corner trimmed away (faces whose centroid has
    x/3 + y/2 > trim; whole grid cells), when notch > 0 a notch cut into the middle of the
    bottom side (|x/3 - 1/2| < notch, y/2 < 1.5/ny) and when hole > 0 a hole of the cells
    with |x/3 - 0.35| < hole and |y/2 - 0.5| < hole.

    Returns V (n,3), F (m,3) (unused vertices dropped), xy (n,2) the grid coordinates and
    sides: four lists of boundary chains bottom, right, top, left, each chain
    counter-clockwise (the runs of the grid square's sides that are still boundary edges).
    """
    V, F = grid(nx, ny)
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    # whole grid cells (both triangles) are cut, so the trimmed boundary is a monotone
    # staircase without bow-tie vertices
    c = (V[F].min(axis=1) + V[F].max(axis=1)) / 2
    cut = c[:, 0] + c[:, 1] > trim
    if notch > 0:
        cut |= (np.abs(c[:, 0] - 0.5) < notch) & (c[:, 1] < 1.5 / ny)
    if hole > 0:
        cut |= (np.abs(c[:, 0] - 0.35) < hole) & (np.abs(c[:, 1] - 0.5) < hole)
    F = F[~cut]
    half = {(int(f[t]), int(f[(t + 1) % 3])) for f in F for t in range(3)}
    ordered = [idx[0, :], idx[:, -1], idx[-1, ::-1], idx[::-1, 0]]
    used = np.unique(F)
    new = -np.ones(len(V), dtype=np.int64)
    new[used] = np.arange(len(used))
    sides = []
    for path in ordered:
        runs, run = [], []
        for a, b in zip(path[:-1], path[1:]):
            if (int(a), int(b)) in half and (int(b), int(a)) not in half:
                run = run or [int(a)]
                run.append(int(b))
            elif run:
                runs.append(run)
                run = []
        if run:
            runs.append(run)
        sides.append([new[np.array(r)] for r in runs])
    xy = np.column_stack([3 * V[used, 0], 2 * V[used, 1]])
    z = (height or (lambda x, y: 0.3 * np.sin(x) + 0.2 * y ** 2))(xy[:, 0], xy[:, 1])
    return np.column_stack([xy, z]), new[F], xy, sides
