"""Viewport overlay: each constraint's edges (and regions) in its own colour.

Drawn on the UVs of the active UV map in the UV editor and on the mesh in the 3D viewport,
for every mesh object in Edit Mode, when the scene's ``constrained_unwrap.show_overlay`` is
on. Nothing is drawn in background mode (there is no GPU context); registering there is
harmless. Geometry is cached per mesh and rebuilt after each depsgraph update, so a redraw
that follows no edit costs only the GPU submission.
"""
from __future__ import annotations

import numpy as np

import bpy

from . import compat
from .bridge import constraint_storage as storage

_handles: list[tuple] = []
_cache: dict[str, list] = {}
# Blender 4.2 only: members read in Object Mode, (mesh name, attribute) -> (n,) bool
_object_mode_masks: dict[tuple, np.ndarray] = {}
LINE_WIDTH = 3.0
REGION_ALPHA = 0.25


def _invalidate(*_args):
    _cache.clear()


def remember_masks(mesh) -> None:
    """Keep the members of every constraint attribute of `mesh`, read in Object Mode.

    Blender 4.2 keeps boolean attributes in the edit mesh without a Python layer and shows no
    attribute data while editing, so the overlay draws what the operators (which write and
    read constraints in Object Mode) last saw. 4.3+ reads the edit mesh itself.
    """
    for item in mesh.constrained_unwrap.constraints:
        domain = storage.DOMAINS[item.type] or "EDGE"
        for name in storage.owned_attributes(item):
            mask = storage.read_mask(mesh, name, domain)
            if mask is not None:
                _object_mode_masks[(mesh.name, name)] = mask


def _member_mask(bm_seq, bool_layers, name: str, mesh_name: str):
    """(n,) bool members of attribute `name` for the BMesh elements `bm_seq`, or None.

    Blender 4.3+ exposes boolean attributes as BMesh layers; on 4.2 the masks kept by
    `remember_masks` are used while the element count still matches (a topology edit since
    the last operator draws nothing for that constraint until the next one).
    """
    if bool_layers is None:
        mask = _object_mode_masks.get((mesh_name, name))
        return mask if mask is not None and len(mask) == len(bm_seq) else None
    layer = bool_layers.get(name)
    if layer is None:
        return None
    return np.fromiter((el[layer] for el in bm_seq), dtype=bool, count=len(bm_seq))


def _edit_mesh_geometry(ob):
    """Per constraint ``(colour, uv_segments (k,2,2), segments (k,2,3), uv_tris, tris)``
    from the Edit-Mode BMesh (mesh attributes have no data while editing)."""
    import bmesh
    me = ob.data
    bm = bmesh.from_edit_mesh(me)
    bm.edges.ensure_lookup_table()
    bm.faces.ensure_lookup_table()
    uv_layer = bm.loops.layers.uv.active
    bool_edges = compat.bmesh_bool_layers(bm.edges.layers)
    bool_faces = compat.bmesh_bool_layers(bm.faces.layers)
    out = []
    for item in me.constrained_unwrap.constraints:
        if not item.enabled:
            continue
        uv_seg, seg, uv_tri, tri = [], [], [], []
        names = storage.owned_attributes(item)
        domain = storage.DOMAINS[item.type]
        if domain == "FACE":
            mask = _member_mask(bm.faces, bool_faces, item.attribute, me.name)
            for i in (np.flatnonzero(mask) if mask is not None else []):
                loops = bm.faces[i].loops
                for k in range(1, len(loops) - 1):
                    trio = (loops[0], loops[k], loops[k + 1])
                    tri.append([tuple(lp.vert.co) for lp in trio])
                    if uv_layer is not None:
                        uv_tri.append([tuple(lp[uv_layer].uv) for lp in trio])
        elif domain == "EDGE" or item.type == "rectangle":
            for name in names:
                mask = _member_mask(bm.edges, bool_edges, name, me.name)
                for i in (np.flatnonzero(mask) if mask is not None else []):
                    e = bm.edges[i]
                    seg.append([tuple(e.verts[0].co), tuple(e.verts[1].co)])
                    if uv_layer is not None:
                        for lp in e.link_loops:
                            if not lp.face.hide:
                                uv_seg.append([tuple(lp[uv_layer].uv),
                                               tuple(lp.link_loop_next[uv_layer].uv)])
        out.append((tuple(item.color), np.array(uv_seg, float).reshape(-1, 2, 2),
                    np.array(seg, float).reshape(-1, 2, 3),
                    np.array(uv_tri, float).reshape(-1, 3, 2),
                    np.array(tri, float).reshape(-1, 3, 3)))
    return out


def _geometry(ob):
    key = ob.data.name
    if key not in _cache:
        _cache[key] = _edit_mesh_geometry(ob)
    return _cache[key]


def _objects(context):
    if not getattr(getattr(context.scene, "constrained_unwrap", None), "show_overlay", False):
        return []
    return [ob for ob in getattr(context, "objects_in_mode_unique_data", None) or []
            if ob.type == 'MESH' and storage.is_registered()
            and len(ob.data.constrained_unwrap.constraints)]


def _draw(points, colour, kind, alpha=1.0):
    import gpu
    from gpu_extras.batch import batch_for_shader
    if not len(points):
        return
    if kind == 'LINES':
        shader = gpu.shader.from_builtin('POLYLINE_UNIFORM_COLOR')
        shader.bind()
        region = bpy.context.region
        shader.uniform_float("viewportSize", (region.width, region.height))
        shader.uniform_float("lineWidth", LINE_WIDTH)
    else:
        shader = gpu.shader.from_builtin('UNIFORM_COLOR')
        shader.bind()
    shader.uniform_float("color", (*colour, alpha))
    batch = batch_for_shader(shader, kind, {"pos": points.astype(np.float32)})
    batch.draw(shader)


def draw_uv_editor():
    if bpy.app.background:
        return
    import gpu
    context = bpy.context
    gpu.state.blend_set('ALPHA')
    for ob in _objects(context):
        for colour, uv_seg, _, uv_tri, _ in _geometry(ob):
            _draw(uv_tri.reshape(-1, 2), colour, 'TRIS', REGION_ALPHA)
            _draw(uv_seg.reshape(-1, 2), colour, 'LINES')
    gpu.state.blend_set('NONE')


def draw_viewport():
    if bpy.app.background:
        return
    import gpu
    context = bpy.context
    gpu.state.blend_set('ALPHA')
    gpu.state.depth_test_set('LESS_EQUAL')
    for ob in _objects(context):
        M = np.array(ob.matrix_world)
        for colour, _, seg, _, tri in _geometry(ob):
            for pts, kind, alpha in ((tri.reshape(-1, 3), 'TRIS', REGION_ALPHA),
                                     (seg.reshape(-1, 3), 'LINES', 1.0)):
                world = pts @ M[:3, :3].T + M[:3, 3]
                _draw(world, colour, kind, alpha)
    gpu.state.depth_test_set('NONE')
    gpu.state.blend_set('NONE')


def register():
    _handles.append((bpy.types.SpaceImageEditor, bpy.types.SpaceImageEditor.draw_handler_add(
        draw_uv_editor, (), 'WINDOW', 'POST_VIEW')))
    _handles.append((bpy.types.SpaceView3D, bpy.types.SpaceView3D.draw_handler_add(
        draw_viewport, (), 'WINDOW', 'POST_VIEW')))
    bpy.app.handlers.depsgraph_update_post.append(_invalidate)
    bpy.app.handlers.load_post.append(_invalidate)


def unregister():
    for handlers in (bpy.app.handlers.load_post, bpy.app.handlers.depsgraph_update_post):
        if _invalidate in handlers:
            handlers.remove(_invalidate)
    while _handles:
        space, handle = _handles.pop()
        space.draw_handler_remove(handle, 'WINDOW')
    _cache.clear()
