"""bpy Mesh <-> numpy arrays (bulk ``foreach_get``/``foreach_set``, Object-Mode data).

``read_mesh`` fills a ``bridge.arrays.MeshArrays``, the record every solve reads.

Edit-Mode changes reach ``bpy.types.Mesh`` only after ``obj.update_from_editmode()`` or a
mode switch; callers take care of that.
"""
from __future__ import annotations

import numpy as np

from .. import compat
from .arrays import MeshArrays


def _get(collection, attr: str, n: int, dtype, width: int = 1) -> np.ndarray:
    buf = np.zeros(n * width, dtype=dtype)
    collection.foreach_get(attr, buf)
    return buf.reshape(n, width) if width > 1 else buf


def active_uv_layer(mesh):
    """The active UV map, or None (reading never creates one)."""
    return mesh.uv_layers.active if len(mesh.uv_layers) else None


def ensure_uv_layer(mesh):
    """The active UV map, creating 'UVMap' when the mesh has none."""
    layer = active_uv_layer(mesh)
    if layer is None:
        layer = mesh.uv_layers.new(name="UVMap")
        mesh.uv_layers.active = layer
    return layer


def read_uv(mesh, layer=None) -> np.ndarray | None:
    """(L,2) float32 UVs of ``layer`` (default: active map), None when there is no map."""
    layer = layer or active_uv_layer(mesh)
    if layer is None:
        return None
    return _get(layer.uv, "vector", len(mesh.loops), np.float32, 2)


def write_uv(mesh, uv: np.ndarray, layer=None) -> None:
    """Write (L,2) UVs (cast to float32) into ``layer`` (default: active map, created if missing)."""
    layer = layer or ensure_uv_layer(mesh)
    buf = np.ascontiguousarray(uv, dtype=np.float32).reshape(-1)
    if len(buf) != 2 * len(mesh.loops):
        raise ValueError(f"write_uv: {len(buf) // 2} UVs for {len(mesh.loops)} loops")
    layer.uv.foreach_set("vector", buf)
    mesh.update()


def read_mesh(mesh) -> MeshArrays:
    """All arrays the unwrap needs from an Object-Mode mesh."""
    nv, ne, nl, npoly = len(mesh.vertices), len(mesh.edges), len(mesh.loops), len(mesh.polygons)
    mesh.calc_loop_triangles()
    nt = len(mesh.loop_triangles)
    layer = active_uv_layer(mesh)
    return MeshArrays(
        positions=_get(mesh.vertices, "co", nv, np.float32, 3).astype(np.float64),
        face_sizes=_get(mesh.polygons, "loop_total", npoly, np.int32).astype(np.int64),
        loop_start=_get(mesh.polygons, "loop_start", npoly, np.int32).astype(np.int64),
        corner_verts=_get(mesh.loops, "vertex_index", nl, np.int32).astype(np.int64),
        corner_edges=_get(mesh.loops, "edge_index", nl, np.int32).astype(np.int64),
        seams=_get(mesh.edges, "use_seam", ne, bool),
        face_select=compat.selected_faces(mesh),
        corner_tris=_get(mesh.loop_triangles, "loops", nt, np.int32, 3).astype(np.int64),
        tri_faces=_get(mesh.loop_triangles, "polygon_index", nt, np.int32).astype(np.int64),
        uv=read_uv(mesh, layer),
        pins=compat.read_uv_pins(mesh, layer),
    )
