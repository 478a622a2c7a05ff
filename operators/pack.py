"""PACK through Blender's own packer (``bpy.ops.uv.pack_islands``) with the user's options.

Called by the unwrap operator after the solution is written (the shelf packer of
``solvers.placement`` has already placed the islands at one texel density; Blender's packer
then re-packs them, keeping their relative scale, so the density stays uniform). Only the
islands PACK placed are packed: exactly their faces are selected for the call, in face select
mode (in vertex mode a face of an island kept by its pins whose vertices all belong to packed
faces would be selected too, and moved).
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


def _prepare(mesh, solution) -> np.ndarray:
    """Pin the locked islands' corners (Object Mode); the (P,) bool faces to pack."""
    from ..bridge import mesh_data
    faces = np.zeros(len(mesh.polygons), dtype=bool)
    locked = np.zeros(len(mesh.polygons), dtype=bool)
    for isl in solution.islands:
        if isl.packed:
            faces[isl.face_index] = True
            if isl.locked:
                locked[isl.face_index] = True
    if locked.any():
        sizes = np.zeros(len(mesh.polygons), dtype=np.int64)
        mesh.polygons.foreach_get("loop_total", sizes)
        layer = mesh_data.active_uv_layer(mesh)
        pins = compat.read_uv_pins(mesh, layer) | np.repeat(locked, sizes)
        compat.write_uv_pins(mesh, layer, pins)
        mesh.update()
    return faces


def _select_faces(mesh, faces: np.ndarray) -> None:
    """Exactly ``faces`` selected in the Edit-Mode mesh (face select mode is set by the
    caller: in vertex mode a face whose vertices all belong to selected faces would be
    selected too, and Blender would pack it)."""
    import bmesh
    bm = bmesh.from_edit_mesh(mesh)
    for face in bm.faces:
        face.select_set(False)
    bm.faces.ensure_lookup_table()
    for i in np.flatnonzero(faces):
        bm.faces[int(i)].select_set(True)
    bm.select_flush_mode()
    bmesh.update_edit_mesh(mesh)


def pack_with_blender(context, solutions, options: dict) -> None:
    """Re-pack the PACK-placed islands of ``solutions`` [(object, MeshSolution)] with
    ``bpy.ops.uv.pack_islands(**options)`` (module docstring). Call in Edit Mode; returns
    in Edit Mode with selection, pins and sync selection as they were."""
    bpy.ops.object.mode_set(mode='OBJECT')
    saved = [(ob.data, _save(ob.data)) for ob, _ in solutions]
    tools = context.scene.tool_settings
    sync, select_mode = tools.use_uv_select_sync, tuple(tools.mesh_select_mode)
    try:
        todo = [_prepare(ob.data, s) for ob, s in solutions]
        bpy.ops.object.mode_set(mode='EDIT')
        tools.mesh_select_mode = (False, False, True)
        for (ob, _), faces in zip(solutions, todo):
            _select_faces(ob.data, faces)
        if any(faces.any() for faces in todo):
            tools.use_uv_select_sync = True    # every selected face's UVs take part
            bpy.ops.uv.pack_islands(**compat.pack_islands_options(
                pin=True, pin_method='ROTATION', **options))
    finally:
        tools.use_uv_select_sync = sync
        tools.mesh_select_mode = select_mode
        bpy.ops.object.mode_set(mode='OBJECT')
        for mesh, state in saved:
            _restore(mesh, state)
        bpy.ops.object.mode_set(mode='EDIT')
