"""Benchmark meshes: the real meshes of tests/meshes and face.obj resampled to a ladder of sizes.

Sizes are reached by midpoint subdivision (1 -> 4 triangles) of face.obj followed by Blender's
own Decimate (collapse) modifier down to the target vertex count, so every rung is the same
scanned face at a different resolution. Results are cached in bench_out/meshes/.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from meshgen import REAL_MESHES, mesh_path  # noqa: E402  (the one loader of tests/meshes)

CACHE = ROOT / "bench_out" / "meshes"

REAL = ["lion.off", "camelhead.off", "face.obj", "halftunnel.off"]


def load_real(name: str):
    from constrained_unwrap.bridge.islands import triangulate
    from constrained_unwrap.bridge.meshio import read_mesh
    mesh = read_mesh(mesh_path(name))
    return mesh.V, triangulate(mesh.V, mesh.face_sizes, mesh.corner_verts)[0]


def subdivide(V, F):
    """Midpoint 1-to-4 subdivision (keeps the surface, quadruples the triangles)."""
    n, m = len(V), len(F)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.minimum(E[:, 0], E[:, 1]) * n + np.maximum(E[:, 0], E[:, 1])
    ukey, inv = np.unique(key, return_inverse=True)
    inv = inv.ravel() + n
    mid = (V[ukey // n] + V[ukey % n]) / 2
    a, b, c = inv[:m], inv[m:2 * m], inv[2 * m:]
    F2 = np.concatenate([np.column_stack([F[:, 0], a, c]), np.column_stack([F[:, 1], b, a]),
                         np.column_stack([F[:, 2], c, b]), np.column_stack([a, b, c])])
    return np.vstack([V, mid]), F2


def decimate(V, F, target_vertices: int):
    """Blender's Decimate (collapse) modifier down to about `target_vertices`."""
    import bpy
    from blender_peers import mesh_object, remove_object
    obj = mesh_object(V, F, "decimate")
    mod = obj.modifiers.new("dec", "DECIMATE")
    mod.ratio = min(1.0, target_vertices / len(V))
    mod.use_collapse_triangulate = True
    dg = bpy.context.evaluated_depsgraph_get()
    me = obj.evaluated_get(dg).to_mesh()
    V2 = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", V2)
    me.calc_loop_triangles()
    T = np.empty(len(me.loop_triangles) * 3, dtype=np.int32)
    me.loop_triangles.foreach_get("vertices", T)
    obj.evaluated_get(dg).to_mesh_clear()
    remove_object(obj)
    return V2.reshape(-1, 3), T.reshape(-1, 3).astype(np.int64)


def face_ladder(sizes):
    """{label: (V, F)} for face.obj at about each vertex count in `sizes` (cached)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    out = {}
    for size in sizes:
        path = CACHE / f"face_{size}.npz"
        if path.exists():
            d = np.load(path)
            out[f"face-{size // 1000}k"] = (d["V"], d["F"])
            continue
        V, F = load_real("face.obj")
        while len(V) < size:
            V, F = subdivide(V, F)
        if len(V) > 1.05 * size:
            V, F = decimate(V, F, size)
        np.savez(path, V=V, F=F)
        out[f"face-{size // 1000}k"] = (V, F)
    return out


def bench_cases(real, sizes) -> list:
    """[(label, V, F)]: the real meshes `real` (skipped with a note when absent), then the
    face ladder at `sizes` — the case list every benchmark script runs."""
    cases = []
    for name in real:
        try:
            cases.append((Path(name).stem,) + load_real(name))
        except FileNotFoundError as exc:  # not in tests/meshes: say so, go on with the ladder
            print(f"skipping {name}: {exc}")
    for label, (V, F) in face_ladder(sizes).items():
        cases.append((label, V, F))
    return cases


def jittered_quads(n_vertices: int, seed: int = 0):
    """(P (n,2) points, quads (m,4)): a k x k unit-square grid of about n_vertices, inner
    vertices jittered by up to 0.3 of the spacing (irregular, never flipped)."""
    k = max(2, int(round(np.sqrt(n_vertices))) - 1)
    x, y = np.meshgrid(np.linspace(0, 1, k + 1), np.linspace(0, 1, k + 1))
    P = np.column_stack([x.ravel(), y.ravel()])
    inner = (P > 0).all(axis=1) & (P < 1).all(axis=1)
    P[inner] += np.random.default_rng(seed).uniform(-0.3, 0.3, (inner.sum(), 2)) / k
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)
    quads = np.column_stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(),
                             idx[1:, 1:].ravel(), idx[1:, :-1].ravel()])
    return P, quads


def patch(V, F, n_vertices: int, seed: int = 0):
    """(V, F) a disc-like patch of about n_vertices cut from the mesh (V, F): the faces
    whose vertices all lie within a growing edge-ring distance of a seed vertex, the first
    ring count whose patch has at least n_vertices and passes `check_disc_like` with one
    boundary loop (seeds are tried in a fixed random order). Small islands, where per-call
    costs dominate."""
    from scipy.sparse.csgraph import breadth_first_order
    import scipy.sparse as sp
    from constrained_unwrap.solvers.mesh import MeshGeometry
    from constrained_unwrap.solvers.errors import MeshError
    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    G = sp.csr_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n))
    G = G + G.T
    for start in np.random.default_rng(seed).permutation(n)[:50]:
        order, pred = breadth_first_order(G, int(start), directed=False)
        ring = np.full(n, np.inf)
        ring[start] = 0
        for v in order[1:]:
            ring[v] = ring[pred[v]] + 1
        for r in range(1, 200):
            keep = (ring[F] <= r).all(axis=1)
            used = np.unique(F[keep])
            if len(used) < n_vertices:
                continue
            new = np.full(n, -1)
            new[used] = np.arange(len(used))
            Vp, Fp = V[used], new[F[keep]]
            geom = MeshGeometry(Vp, Fp)
            try:
                geom.check_disc_like()
            except MeshError:
                break
            if len(geom.boundary_loops) == 1:
                return Vp, Fp
            break
    raise ValueError(f"no disc-like patch of {n_vertices} vertices found")
