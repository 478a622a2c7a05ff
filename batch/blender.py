"""The batch's Blender side (bpy): a Blender mesh of a mesh file, seams derived by Smart UV
Project (``--seams auto``), the UV maps of a .blend's meshes.

A mesh file goes through a Blender mesh only for what Blender does and this package does not
reproduce: ``--seams auto`` and the triangulation of polygons with more than four corners
(``bridge.arrays.needs_blender``); everything else is solved from its arrays.
"""
from __future__ import annotations

import numpy as np

from ..bridge import meshio
from ..solvers.errors import UnwrapError


def mesh_arrays(name: str, poly: meshio.PolyMesh, uv: np.ndarray | None, seams_auto: bool):
    """``bridge.arrays.MeshArrays`` of a mesh file as Blender holds it (its triangulation,
    its edges; seams derived when ``seams_auto``), through a temporary Blender mesh that is
    removed again.

    uv : (L,2) corner UVs written to the mesh's UV map first, or None for no UV map.
    """
    import bpy
    from ..bridge import mesh_data
    mesh, obj = mesh_object_from_arrays(name, poly)
    try:
        if uv is not None:
            mesh_data.write_uv(mesh, uv)
        if seams_auto:
            auto_seams(obj)
        return mesh_data.read_mesh(mesh)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)


def mesh_object_from_arrays(name: str, poly: meshio.PolyMesh):
    """A bpy mesh + object (linked to the scene) with the file's vertex and face order.

    Raises UnwrapError when Blender did not keep the corner order (it must, or the written
    UVs would not line up with the input's faces).
    """
    import bpy
    if bpy.context.scene is None:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(poly.V.tolist(), [], poly.faces())
    mesh.update()
    n_loops = len(mesh.loops)
    loop_verts = np.empty(n_loops, dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loop_verts)
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    if (len(mesh.vertices) != poly.V.shape[0] or not np.array_equal(sizes, poly.face_sizes)
            or not np.array_equal(loop_verts, poly.corner_verts)):
        bpy.data.meshes.remove(mesh)
        raise UnwrapError(f"{name}: Blender changed the face corner order on import")
    mesh.polygons.foreach_set("select", np.ones(len(mesh.polygons), dtype=bool))
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return mesh, obj


def auto_seams(obj) -> bool:
    """Derive seams with Blender's Smart UV Project where a closed part has none.

    Only connected parts without boundary and without any seam get seams (without seams no
    disc-like island exists there); parts that already have a boundary or seams are left
    exactly as they are. Smart UV Project and Seams from Islands run on a temporary copy of
    the mesh, so the user's UVs and selection are untouched; only the seams of the closed
    parts are copied back.

    Returns True when seams were added.
    """
    import bpy
    mesh = obj.data
    closed_faces = _closed_seamless_faces(mesh)
    if not closed_faces.any():
        return False
    n_edge = len(mesh.edges)
    edge_verts = np.empty(2 * n_edge, dtype=np.int32)
    mesh.edges.foreach_get("vertices", edge_verts)
    work = mesh.copy()
    tmp_obj = bpy.data.objects.new("constrained_unwrap_seams_tmp", work)
    scene = bpy.context.scene
    scene.collection.objects.link(tmp_obj)
    view_layer = bpy.context.view_layer
    prev_active = view_layer.objects.active
    prev_selected = [o for o in view_layer.objects if o.select_get()]
    try:
        for o in prev_selected:
            o.select_set(False)
        view_layer.objects.active = tmp_obj
        tmp_obj.select_set(True)
        layer = work.uv_layers.new(name="constrained_unwrap_seams_tmp", do_init=False)
        work.uv_layers.active = layer
        bpy.ops.object.mode_set(mode="EDIT")
        # with UV sync selection off, Seams from Islands works on the UV selection, which
        # the new map does not have: it would add no seam (Blender 5.0 defaults to sync on,
        # but it is the user's setting), so sync is on for the two operators
        tool = scene.tool_settings
        prev_sync = tool.use_uv_select_sync
        tool.use_uv_select_sync = True
        try:
            bpy.ops.mesh.select_mode(type="FACE")
            bpy.ops.mesh.select_all(action="SELECT")
            bpy.ops.uv.smart_project()
            bpy.ops.uv.seams_from_islands(mark_seams=True, mark_sharp=False)
        finally:
            tool.use_uv_select_sync = prev_sync
            bpy.ops.object.mode_set(mode="OBJECT")
        work_verts = np.empty(2 * len(work.edges), dtype=np.int32)
        work.edges.foreach_get("vertices", work_verts)
        if not np.array_equal(work_verts, edge_verts):
            raise UnwrapError("--seams auto: Blender reordered the edges of the mesh copy")
        derived = np.empty(n_edge, dtype=bool)
        work.edges.foreach_get("use_seam", derived)
    finally:
        scene.collection.objects.unlink(tmp_obj)
        bpy.data.objects.remove(tmp_obj)
        bpy.data.meshes.remove(work)
        for o in prev_selected:
            o.select_set(True)
        view_layer.objects.active = prev_active
    # Only edges of the closed parts take the derived seams.
    sizes = np.empty(len(mesh.polygons), dtype=np.int64)
    mesh.polygons.foreach_get("loop_total", sizes)
    corner_edges = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("edge_index", corner_edges)
    in_closed = np.zeros(n_edge, dtype=bool)
    in_closed[corner_edges[np.repeat(closed_faces, sizes)]] = True
    seams = np.empty(n_edge, dtype=bool)
    mesh.edges.foreach_get("use_seam", seams)
    seams |= derived & in_closed
    mesh.edges.foreach_set("use_seam", seams)
    mesh.update()
    return True


def _closed_seamless_faces(mesh) -> np.ndarray:
    """(n_polys,) bool: faces of connected parts that have no boundary edge and no seam."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n_poly, n_edge = len(mesh.polygons), len(mesh.edges)
    sizes = np.empty(n_poly, dtype=np.int64)
    mesh.polygons.foreach_get("loop_total", sizes)
    corner_edges = np.empty(len(mesh.loops), dtype=np.int64)
    mesh.loops.foreach_get("edge_index", corner_edges)
    seam = np.empty(n_edge, dtype=bool)
    mesh.edges.foreach_get("use_seam", seam)
    corner_face = np.repeat(np.arange(n_poly), sizes)
    uses = np.bincount(corner_edges, minlength=n_edge)
    # Faces are connected through shared edges: link every corner to the first face of its
    # edge, which yields the same components as linking all pairs.
    first_face = np.full(n_edge, -1, dtype=np.int64)
    first_face[corner_edges[::-1]] = corner_face[::-1]
    graph = coo_matrix((np.ones(len(corner_face), dtype=np.int8),
                        (corner_face, first_face[corner_edges])), shape=(n_poly, n_poly))
    _, label = connected_components(graph, directed=False)
    n_comp = label.max() + 1 if n_poly else 0
    opened = np.zeros(n_comp, dtype=bool)
    open_corner = (uses[corner_edges] == 1) | seam[corner_edges]
    opened[label[corner_face[open_corner]]] = True
    return ~opened[label]


def write_named_uv_map(mesh, name: str, loop_uv: np.ndarray) -> None:
    """Write loop UVs into the UV map ``name`` (created), keeping the active map active."""
    active = mesh.uv_layers.active
    layer = mesh.uv_layers.get(name) or mesh.uv_layers.new(name=name, do_init=False)
    layer.data.foreach_set("uv", np.ascontiguousarray(loop_uv, dtype=np.float32).ravel())
    if active is not None:
        mesh.uv_layers.active = mesh.uv_layers[active.name]
