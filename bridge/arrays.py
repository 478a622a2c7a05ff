"""The arrays a solve reads from a mesh (``MeshArrays``), and building them from polygon
arrays without Blender (numpy only).

A mesh file (``bridge.meshio.PolyMesh``) becomes ``MeshArrays`` the way Blender would hold it
after ``Mesh.from_pydata``: positions rounded to float32 (Blender stores float32), corners in
file order, one edge per unordered vertex pair, all faces selected, no seams and no pins, and
Blender's triangulation of triangles and quads (``blender_triangles``). Polygons with more
than four corners are triangulated by Blender's polyfill, which is not reproduced here
(``needs_blender``): such a file goes through a Blender mesh.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MeshArrays:
    """Topology and attributes of one mesh.

    positions : (nv,3) float64
    face_sizes : (P,) int64 corners per polygon; loop_start : (P,) int64 first corner
    corner_verts, corner_edges : (L,) int64
    seams : (E,) bool ``use_seam``
    face_select : (P,) bool
    corner_tris : (T,3) int64 Blender's triangulation (``loop_triangles``) as corner indices
    tri_faces : (T,) int64 polygon of each triangle
    uv : (L,2) float32 active UV map as stored, or None when the mesh has no UV map
    pins : (L,) bool UV pins of the active map (all False when none)
    """
    positions: np.ndarray
    face_sizes: np.ndarray
    loop_start: np.ndarray
    corner_verts: np.ndarray
    corner_edges: np.ndarray
    seams: np.ndarray
    face_select: np.ndarray
    corner_tris: np.ndarray
    tri_faces: np.ndarray
    uv: np.ndarray | None
    pins: np.ndarray


def needs_blender(face_sizes: np.ndarray) -> bool:
    """True when a polygon has more than four corners (Blender's polyfill triangulates it)."""
    return bool(len(face_sizes)) and int(np.max(face_sizes)) > 4


def corner_edges(face_sizes: np.ndarray, corner_verts: np.ndarray) -> tuple[np.ndarray, int]:
    """Edge of every corner (corner -> next corner of its polygon), edges numbered by their
    sorted vertex pair; returns ((L,) int64, edge count)."""
    start = np.cumsum(face_sizes) - face_sizes
    nxt = np.arange(len(corner_verts)) + 1
    nxt[start + face_sizes - 1] = start
    a, b = corner_verts, corner_verts[nxt]
    n = np.int64(corner_verts.max() + 1 if len(corner_verts) else 1)
    key = np.minimum(a, b) * n + np.maximum(a, b)
    uniq, inverse = np.unique(key, return_inverse=True)
    return inverse.astype(np.int64).reshape(-1), len(uniq)


def blender_triangles(positions: np.ndarray, face_sizes: np.ndarray,
                      corner_verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Blender's ``loop_triangles`` of a mesh of triangles and quads.

    A quad (corners 0..3) is split along 0-2 into (0,1,2), (0,2,3) unless the two halves
    face opposite ways (the float32 test Blender uses: cross(v1-v0, v2-v0) .
    cross(v3-v0, v2-v0) > 0, a concave or folded quad), then along 1-3 into (0,1,3), (1,2,3).

    Returns (corner_tris (T,3) int64 corner indices, tri_faces (T,) int64), in polygon order.
    Raises ValueError for a polygon with more than four corners (``needs_blender``).
    """
    if needs_blender(face_sizes):
        raise ValueError("blender_triangles: polygons with more than four corners")
    start = np.cumsum(face_sizes) - face_sizes
    faces = np.arange(len(face_sizes))
    tris = np.zeros((len(faces), 2, 3), dtype=np.int64)
    tris[:, 0] = start[:, None] + np.array([0, 1, 2])
    quad = face_sizes == 4
    q = start[quad][:, None] + np.arange(4)
    p = positions.astype(np.float32)[corner_verts[q]]                  # (nq,4,3) float32
    d2 = p[:, 2] - p[:, 0]
    flip = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], d2),
                     np.cross(p[:, 3] - p[:, 0], d2)) > 0
    split = np.where(flip[:, None, None], [[0, 1, 3], [1, 2, 3]], [[0, 1, 2], [0, 2, 3]])
    tris[quad] = q[:, None, :1] + split
    keep = np.ones((len(faces), 2), dtype=bool)
    keep[:, 1] = quad
    return tris[keep], np.repeat(faces, np.where(quad, 2, 1))


def polygon_arrays(positions: np.ndarray, face_sizes: np.ndarray, corner_verts: np.ndarray,
                   uv: np.ndarray | None = None) -> MeshArrays:
    """``MeshArrays`` of a polygon mesh of triangles and quads as Blender would hold it
    (module docstring).

    positions : (nv,3) float; face_sizes : (P,) int; corner_verts : (L,) int in file order;
    uv : (L,2) corner UVs (stored as float32) or None for a mesh without a UV map.
    """
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    corner_verts = np.asarray(corner_verts, dtype=np.int64)
    positions = np.asarray(positions, dtype=np.float64).astype(np.float32).astype(np.float64)
    edges, n_edges = corner_edges(face_sizes, corner_verts)
    tris, tri_faces = blender_triangles(positions, face_sizes, corner_verts)
    n_loops = len(corner_verts)
    return MeshArrays(
        positions=positions, face_sizes=face_sizes,
        loop_start=np.cumsum(face_sizes) - face_sizes, corner_verts=corner_verts,
        corner_edges=edges, seams=np.zeros(n_edges, dtype=bool),
        face_select=np.ones(len(face_sizes), dtype=bool), corner_tris=tris,
        tri_faces=tri_faces,
        uv=None if uv is None else np.asarray(uv, dtype=np.float32).reshape(n_loops, 2),
        pins=np.zeros(n_loops, dtype=bool))
