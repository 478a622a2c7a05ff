"""Quad meshes for the Gridify and Rectify tests and benchmark (pure numpy)."""
import numpy as np

from meshgen import real_mesh


def join_diagonals(V, F):
    """Polygons of a triangle mesh with every pair of triangles that share an edge longest in
    both joined into a quad (a triangulated quad mesh gets its quads back; the rest stay
    triangles). Returns (face_sizes (P,), corner_verts (L,)) with counter-clockwise quads."""
    F = np.asarray(F, dtype=np.int64)
    length = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)      # edge k = (k, k+1)
    longest = np.argmax(length, axis=1)
    a, b = F[np.arange(len(F)), longest], F[np.arange(len(F)), (longest + 1) % 3]
    key = np.minimum(a, b) * len(V) + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    pair = np.flatnonzero(key[order][1:] == key[order][:-1])
    used = np.zeros(len(F), dtype=bool)
    polys = []
    for p in pair:
        s, t = order[p], order[p + 1]
        if used[s] or used[t]:
            continue
        used[s] = used[t] = True
        k = longest[s]
        opposite = int(np.setdiff1d(F[t], F[s])[0])
        tri = F[s]
        polys.append([tri[k], opposite, tri[(k + 1) % 3], tri[(k + 2) % 3]])
    polys += [list(f) for f in F[~used]]
    return np.array([len(p) for p in polys]), np.concatenate(polys)


def halftunnel_quads():
    """(positions, face_sizes, corner_verts) of tests/meshes/halftunnel.off back as quads."""
    V, F = real_mesh("halftunnel.off")
    return (V,) + join_diagonals(V, F)


def collapsed_grid(nx=12, ny=10):
    """A doubly curved nx x ny quad grid with one interior edge collapsed (a valence-6 pole
    and two triangles) and one quad split into two triangles. Returns (positions (n,3),
    polygons (list of vertex lists))."""
    x, y = np.meshgrid(np.arange(nx + 1.0), np.arange(ny + 1.0))
    P = np.stack([x.ravel(), y.ravel(),
                  0.04 * (x.ravel() - nx / 2) ** 2 + 0.03 * (y.ravel() - ny / 2) ** 2], axis=1)
    vid = lambda i, j: j * (nx + 1) + i  # noqa: E731
    polys = [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
             for j in range(ny) for i in range(nx)]
    a, b = vid(nx // 2 - 1, ny // 2), vid(nx // 2, ny // 2)
    out = []
    for p in polys:
        q = [a if v == b else v for v in p]
        out.append([v for k, v in enumerate(q) if v != q[k - 1]])
    split = out.index([vid(2, 2), vid(3, 2), vid(3, 3), vid(2, 3)])
    q = out.pop(split)
    out += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    used = np.unique(np.concatenate(out))           # vertex b is gone: renumber
    remap = np.full(len(P), -1)
    remap[used] = np.arange(len(used))
    return P[used], [[int(remap[v]) for v in p] for p in out]


def ring_patch(face_sizes, corner_verts, face: int, rings: int) -> np.ndarray:
    """(P,) bool the polygons within `rings` vertex rings of polygon `face` (in a regular
    quad region a (2 rings + 1)-square of quads)."""
    corner_face = np.repeat(np.arange(len(face_sizes)), face_sizes)
    mask = np.zeros(len(face_sizes), dtype=bool)
    mask[face] = True
    for _ in range(rings):
        verts = corner_verts[mask[corner_face]]
        mask[corner_face[np.isin(corner_verts, verts)]] = True
    return mask
