"""A fitted surface in Blender (paper ch. 8.4): NURBS surface, trimmed preview mesh, trim curves.

Blender's surfaces cannot be trimmed, so three objects together show the result:

- the untrimmed NURBS surface (curve type SURFACE, endpoint knots, order = degree + 1, unit
  weights): exactly the fitted clamped uniform B-spline surface;
- the preview mesh: the patch's own topology, every vertex moved onto the surface at its
  parameter, with a float point attribute ``deviation`` (distance of the original vertex to
  the surface point) shown by a colour-ramp material (blue 0 .. red the max deviation);
  this is the trimmed result inside Blender;
- the trim curves (the outer loop, one more per hole): 2D poly splines in parameter space
  (the rectangle [0, W] x [0, H]) and 3D poly splines on the surface.

Blender's NURBS Python API has no call that sets the V point count of a surface spline, so
the surface is built as one row of control points per spline and joined into one surface by
``curve.make_segment`` in Edit Mode (the way the UI builds surfaces).
"""
from __future__ import annotations

import bpy
import numpy as np

from ..compat import enable_material_nodes

DEVIATION_ATTRIBUTE = "deviation"


def _link(ob, collection=None):
    (collection or bpy.context.scene.collection).objects.link(ob)
    return ob


def nurbs_surface(name: str, control: np.ndarray, degree: int, resolution: int = 4,
                  collection=None):
    """A SURFACE object of one NURBS spline with the (nu, nv, 3) control net.

    control[i, j] is Blender's point (u = i, v = j); `evaluated_parameters` gives the
    parameters of Blender's evaluated mesh.
    """
    nu, nv, _ = control.shape
    cu = bpy.data.curves.new(name, "SURFACE")
    cu.dimensions = "3D"
    # one spline per row of constant first parameter; make_segment joins them last row
    # first, so they are given in reverse and Blender's point (u, v) is then control[u, v]
    for i in reversed(range(nu)):
        sp = cu.splines.new("NURBS")
        sp.points.add(nv - 1)
        sp.points.foreach_set("co", np.column_stack(
            [control[i], np.ones(nv)]).astype(np.float32).ravel())
        sp.points.foreach_set("select", np.ones(nv, dtype=bool))
    ob = _link(bpy.data.objects.new(name, cu), collection)
    if nu > 1:
        _join_rows(ob)
    sp = cu.splines[0]
    co = np.zeros(4 * len(sp.points))
    sp.points.foreach_get("co", co)
    if (sp.point_count_u, sp.point_count_v) != (nu, nv) or not np.allclose(
            co.reshape(nv, nu, 4)[..., :3].transpose(1, 0, 2), control, rtol=1e-6,
            atol=1e-6 * float(np.abs(control).max())):
        raise RuntimeError(f"the surface '{name}' was joined in an unexpected point order")
    sp.order_u = sp.order_v = degree + 1
    sp.use_endpoint_u = sp.use_endpoint_v = True
    sp.resolution_u = sp.resolution_v = resolution
    return ob


def _join_rows(ob) -> None:
    """Join the row splines of a SURFACE object into one surface (Edit Mode make segment)."""
    view_layer = bpy.context.view_layer
    active, mode = view_layer.objects.active, bpy.context.mode
    if mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    selected = [o for o in view_layer.objects if o.select_get()]
    for o in selected:
        o.select_set(False)
    view_layer.objects.active = ob
    ob.select_set(True)
    try:
        bpy.ops.object.mode_set(mode="EDIT")
        bpy.ops.curve.select_all(action="SELECT")
        bpy.ops.curve.make_segment()
        bpy.ops.object.mode_set(mode="OBJECT")
    finally:
        ob.select_set(False)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active
    if len(ob.data.splines) != 1:
        raise RuntimeError(f"joining the rows of '{ob.name}' left {len(ob.data.splines)} "
                           "splines instead of one surface")


def evaluated_parameters(ob) -> np.ndarray:
    """(k, 2) parameters (s, t) in [0, 1]^2 of the vertices of the surface's evaluated mesh,
    in its vertex order: Blender samples each non-cyclic NURBS direction at resolution *
    points parameters evenly spaced over the knot range, ends included, the first direction
    outer (measured: point to point with `solvers.bspline.BSplineSurface.evaluate`)."""
    sp = ob.data.splines[0]
    s = np.linspace(0.0, 1.0, sp.resolution_u * sp.point_count_u)
    t = np.linspace(0.0, 1.0, sp.resolution_v * sp.point_count_v)
    S, T = np.meshgrid(s, t, indexing="ij")
    return np.column_stack([S.ravel(), T.ravel()])


def evaluated_points(ob) -> np.ndarray:
    """(k, 3) vertices of the object's evaluated mesh (Blender's own surface evaluation)."""
    deps = bpy.context.evaluated_depsgraph_get()
    ev = ob.evaluated_get(deps)
    me = ev.to_mesh()
    try:
        P = np.zeros(3 * len(me.vertices), dtype=np.float64)
        me.vertices.foreach_get("co", P)
    finally:
        ev.to_mesh_clear()
    return P.reshape(-1, 3)


def _deviation_material(name: str, vmax: float):
    """A material colouring the ``deviation`` attribute blue (0) to red (vmax)."""
    mat = bpy.data.materials.new(name)
    enable_material_nodes(mat)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = DEVIATION_ATTRIBUTE
    scale = nodes.new("ShaderNodeMapRange")
    scale.inputs["From Max"].default_value = vmax if vmax > 0 else 1.0
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.05, 0.15, 0.9, 1.0)
    ramp.color_ramp.elements[1].color = (0.9, 0.05, 0.05, 1.0)
    mid = ramp.color_ramp.elements.new(0.5)
    mid.color = (0.1, 0.85, 0.2, 1.0)
    links.new(attr.outputs["Fac"], scale.inputs["Value"])
    links.new(scale.outputs["Result"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def preview_mesh(name: str, P: np.ndarray, F: np.ndarray, deviation: np.ndarray,
                 collection=None):
    """The trimmed preview: points P (n,3) with faces F, float attribute ``deviation``."""
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(map(float, p)) for p in P], [], [tuple(map(int, f)) for f in F])
    me.update()
    att = me.attributes.new(DEVIATION_ATTRIBUTE, "FLOAT", "POINT")
    att.data.foreach_set("value", np.asarray(deviation, dtype=np.float32))
    me.materials.append(_deviation_material(f"{name} deviation", float(np.max(deviation))))
    return _link(bpy.data.objects.new(name, me), collection)


def poly_curve(name: str, loops, dimensions: str = "3D", collection=None):
    """A curve of closed poly splines, one through each (k, 2 or 3) point array."""
    cu = bpy.data.curves.new(name, "CURVE")
    cu.dimensions = dimensions
    for points in loops:
        sp = cu.splines.new("POLY")
        sp.points.add(len(points) - 1)
        P = np.zeros((len(points), 4))
        P[:, :points.shape[1]] = points
        P[:, 3] = 1.0
        sp.points.foreach_set("co", P.astype(np.float32).ravel())
        sp.use_cyclic_u = True
    return _link(bpy.data.objects.new(name, cu), collection)


def add_surface_objects(name: str, patch_fit, matrix_world=None, collection=None) -> dict:
    """The four objects of a `surface.PatchFit`: surface, preview, trim 2D and trim 3D.

    matrix_world : the patch object's matrix, so the results sit on it in the scene.
    """
    f = patch_fit.fit
    W, H = patch_fit.domain
    obs = {"surface": nurbs_surface(f"{name} surface", f.surface.control, f.surface.degree,
                                    collection=collection),
           "preview": preview_mesh(f"{name} trimmed", patch_fit.preview, patch_fit.F,
                                   f.deviation, collection),
           "trim_2d": poly_curve(f"{name} trim (parameters)",
                                 [f.st[lp] * [W, H] for lp in patch_fit.loops()], "2D",
                                 collection),
           "trim_3d": poly_curve(f"{name} trim", [patch_fit.preview[lp]
                                                  for lp in patch_fit.loops()],
                                 collection=collection)}
    if matrix_world is not None:
        for key in ("surface", "preview", "trim_3d"):
            obs[key].matrix_world = matrix_world
    return obs
