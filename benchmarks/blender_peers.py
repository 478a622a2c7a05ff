"""Peers measured in the same run: Blender's own unwrap methods (through bpy) and xatlas."""
from __future__ import annotations

import numpy as np

from timing import Clock


def mesh_object(V, F, name: str):
    """A new mesh object from triangle arrays, linked, active and selected."""
    import bpy
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(V))
    me.vertices.foreach_set("co", np.asarray(V, dtype=np.float32).ravel())
    m = len(F)
    me.loops.add(3 * m)
    me.loops.foreach_set("vertex_index", np.asarray(F, dtype=np.int32).ravel())
    me.polygons.add(m)
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * m, 3, dtype=np.int32))
    me.update(calc_edges=True)
    obj = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def remove_object(obj):
    import bpy
    me = obj.data
    bpy.data.objects.remove(obj)
    bpy.data.meshes.remove(me)


def blender_unwrap(V, F, method: str):
    """Run ``bpy.ops.uv.unwrap(method=...)`` on the whole mesh; returns (UV per vertex,
    wall s, CPU s) of the operator call.

    The meshes here are single discs without seams, so every vertex has one UV and the
    per-loop result maps back to vertices.
    """
    import bpy
    obj = mesh_object(V, F, "peer")
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    with Clock() as clock:
        bpy.ops.uv.unwrap(method=method, margin=0.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    me = obj.data
    luv = np.empty(len(me.loops) * 2)
    me.uv_layers.active.uv.foreach_get("vector", luv)
    lv = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("vertex_index", lv)
    UV = np.zeros((len(V), 2))
    UV[lv] = luv.reshape(-1, 2)
    remove_object(obj)
    return UV, clock.wall, clock.cpu


def xatlas_unwrap(V, F):
    """xatlas.parametrize on the triangles: returns (V', F', UV', chart label per face,
    wall s, CPU s).

    xatlas cuts its own charts, so its output has duplicated vertices along chart seams.
    """
    import xatlas
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    with Clock() as clock:
        vmap, idx, uv = xatlas.parametrize(np.asarray(V, np.float32), np.asarray(F, np.uint32))
    idx = idx.astype(np.int64)
    E = np.concatenate([idx[:, [0, 1]], idx[:, [1, 2]]])
    A = coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(uv),) * 2)
    _, comp = connected_components(A, directed=False)
    return (np.asarray(V)[vmap], idx, uv.astype(np.float64), comp[idx[:, 0]], clock.wall,
            clock.cpu)
