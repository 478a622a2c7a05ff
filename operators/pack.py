"""PACK through Blender's own packer (``bpy.ops.uv.pack_islands``) with the user's options.

Called by the unwrap operator after the solution is written (the shelf packer of
``solvers.placement`` has already placed the islands at one texel density; Blender's packer
then re-packs them, keeping their relative scale, so the density stays uniform). Only the
islands PACK placed are packed: islands kept by their pins are deselected for the call.
Islands whose constraints fix a direction (``IslandSolution.locked``) are pinned for the call
with ``pin_method='ROTATION'``, so Blender moves and scales them but never turns them. The
face selection, the UV pins and the UV sync-selection setting are restored afterwards,
byte for byte (a pin attribute created for the call is removed again).
"""
from __future__ import annotations

import numpy as np

import bpy

from .. import compat


def _save(mesh):
    """Selection flags of vertices, edges and faces and the pin state of the active map."""
    from ..bridge import mesh_data
    state = {}
    for name in ("vertices", "edges", "polygons"):
        seq = getattr(mesh, name)
        flags = np.zeros(len(seq), dtype=bool)
        seq.foreach_get("select", flags)
        state[name] = flags
    layer = mesh_data.active_uv_layer(mesh)
    state["pin_attr"] = mesh.attributes.get(f".pn.{layer.name}") is not None
    state["pins"] = compat.read_uv_pins(mesh, layer)
    return state


def _restore(mesh, state) -> None:
    from ..bridge import mesh_data
    for name in ("vertices", "edges", "polygons"):
        getattr(mesh, name).foreach_set("select", state[name])
    layer = mesh_data.active_uv_layer(mesh)
    if state["pin_attr"]:
        compat.write_uv_pins(mesh, layer, state["pins"])
    else:
        attr = mesh.attributes.get(f".pn.{layer.name}")
        if attr is not None:
            mesh.attributes.remove(attr)
    mesh.update()


def _prepare(mesh, solution) -> bool:
    """Select the packed islands' faces only and pin the locked ones; False when none."""
    from ..bridge import mesh_data
    faces = np.zeros(len(mesh.polygons), dtype=bool)
    locked = np.zeros(len(mesh.polygons), dtype=bool)
    for isl in solution.islands:
        if isl.packed:
            faces[isl.face_index] = True
            if isl.locked:
                locked[isl.face_index] = True
    sizes = np.zeros(len(mesh.polygons), dtype=np.int64)
    mesh.polygons.foreach_get("loop_total", sizes)
    corner_verts = np.zeros(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    verts = np.zeros(len(mesh.vertices), dtype=bool)
    verts[corner_verts[np.repeat(faces, sizes)]] = True
    mesh.vertices.foreach_set("select", verts)
    ev = np.zeros(2 * len(mesh.edges), dtype=np.int64)
    mesh.edges.foreach_get("vertices", ev)
    mesh.edges.foreach_set("select", verts[ev[0::2]] & verts[ev[1::2]])
    mesh.polygons.foreach_set("select", faces)
    pins = compat.read_uv_pins(mesh, mesh_data.active_uv_layer(mesh))
    pins |= np.repeat(locked, sizes)
    if locked.any():
        compat.write_uv_pins(mesh, mesh_data.active_uv_layer(mesh), pins)
    mesh.update()
    return bool(faces.any())


def pack_with_blender(context, solutions, options: dict) -> None:
    """Re-pack the PACK-placed islands of ``solutions`` [(object, MeshSolution)] with
    ``bpy.ops.uv.pack_islands(**options)`` (module docstring). Call in Edit Mode; returns
    in Edit Mode with selection, pins and sync selection as they were."""
    bpy.ops.object.mode_set(mode='OBJECT')
    saved = [(ob.data, _save(ob.data)) for ob, _ in solutions]
    tools = context.scene.tool_settings
    sync = tools.use_uv_select_sync
    try:
        todo = [_prepare(ob.data, s) for ob, s in solutions]
        bpy.ops.object.mode_set(mode='EDIT')
        if any(todo):
            tools.use_uv_select_sync = True    # every selected face's UVs take part
            bpy.ops.uv.pack_islands(**compat.pack_islands_options(
                pin=True, pin_method='ROTATION', **options))
    finally:
        tools.use_uv_select_sync = sync
        bpy.ops.object.mode_set(mode='OBJECT')
        for mesh, state in saved:
            _restore(mesh, state)
        bpy.ops.object.mode_set(mode='EDIT')
