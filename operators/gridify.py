"""Gridify and Rectify operators (``uv.cu_gridify``, ``uv.cu_rectify``): an unwrap of the
selected faces with a constraint set built from their topology (``presets``), next to the
mesh's stored constraints; Unfold Along Axis (``uv.cu_unfold_axis``): one coordinate of the
current layout kept, the other relaxed. Nothing is written when any object fails."""
from __future__ import annotations

import time

import numpy as np

import bpy
from bpy.props import EnumProperty, FloatProperty

from . import registration
from .unwrap import PLACEMENT_ITEMS, finish_report, per_object, solve_in_object_mode
from .. import compat

CORNER_ITEMS = [
    ("AUTO", "Automatic", "The four boundary vertices where the boundary turns most in 3D"),
    ("SELECTED", "Selected UVs", "The four boundary vertices selected in the UV editor"),
]


def _selected_vertices(mesh) -> np.ndarray:
    """Mesh vertices of the UV-selected corners of the selected faces (in the 3D view every
    vertex of a selected face is selected, so corners are picked in the UV editor)."""
    sizes = np.zeros(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    cv = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", cv)
    on = np.repeat(compat.selected_faces(mesh), sizes) & compat.read_uv_vertex_selection(
        mesh, mesh.uv_layers.active)
    return np.unique(cv[on])


def _run(op, context, solve_objects, write, what: str, label: str):
    """Solve in Object Mode, write, and report islands, time and flips under ``label``."""
    t0 = time.perf_counter()
    solutions = solve_in_object_mode(op, context, solve_objects, write,
                                     f"no faces selected: select the faces to {what}")
    if solutions is None:
        return {'CANCELLED'}
    n = sum(len(s.islands) for _, s in solutions)
    flips = sum(s.metrics["flipped"] for _, s in solutions)
    return finish_report(op, context, solutions,
                         f"{label}: {n} island{'s' if n != 1 else ''}, "
                         f"{time.perf_counter() - t0:.3f} s, flips {flips}")


class _PresetUnwrap:
    bl_options = {'REGISTER', 'UNDO'}

    placement: EnumProperty(name="Placement", items=PLACEMENT_ITEMS, default="IN_PLACE",
                            description="Where the result goes (In Place needs a UV map; "
                                        "without one the islands are packed)")
    margin: FloatProperty(name="Margin", default=0.001, min=0.0, max=0.2, precision=4)

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    # subclasses define solve(mesh, settings) -> MeshSolution and `what` for the report

    def _settings(self, mesh):
        from ..unwrap import UnwrapSettings
        placement = self.placement
        if placement == "IN_PLACE" and not mesh.uv_layers:
            placement = "PACK"
        return UnwrapSettings(method="ARAP", placement=placement, margin=self.margin)

    def _solve_objects(self, objects):
        return per_object(objects, lambda ob: self.solve(ob.data, self._settings(ob.data)))

    def execute(self, context):
        from ..unwrap import write_solution
        return _run(self, context, self._solve_objects, write_solution, self.what,
                    self.bl_label)


class UV_OT_cu_gridify(_PresetUnwrap, bpy.types.Operator):
    """Unwrap the selected faces with their quads' edge loops straight along U and V (the
    quads keep their lengths; triangles, n-gons and poles are allowed, their edges free)"""
    bl_idname = "uv.cu_gridify"
    bl_label = "Gridify"
    what = "gridify"

    def solve(self, mesh, settings):
        from ..presets import gridify_mesh
        return gridify_mesh(mesh, settings)


class UV_OT_cu_rectify(_PresetUnwrap, bpy.types.Operator):
    """Unwrap the selected island with its boundary an axis-aligned rectangle"""
    bl_idname = "uv.cu_rectify"
    bl_label = "Rectify"
    what = "rectify"

    corners: EnumProperty(name="Corners", items=CORNER_ITEMS, default="AUTO")

    def solve(self, mesh, settings):
        from ..presets import rectify_mesh
        corners = _selected_vertices(mesh) if self.corners == "SELECTED" else None
        return rectify_mesh(mesh, settings, corners=corners)


AXIS_ITEMS = [
    ("U", "U", "Keep every U coordinate, relax V"),
    ("V", "V", "Keep every V coordinate, relax U"),
]


class UV_OT_cu_unfold_axis(bpy.types.Operator):
    """Keep one coordinate of the current UV layout of the selected faces and relax the
    other (ARAP along one axis)"""
    bl_idname = "uv.cu_unfold_axis"
    bl_label = "Unfold Along Axis"
    bl_options = {'REGISTER', 'UNDO'}

    axis: EnumProperty(name="Keep", items=AXIS_ITEMS, default="U",
                       description="The coordinate kept as it is")

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def _solve_objects(self, objects):
        from ..presets import unfold_axis_mesh
        return per_object(objects, lambda ob: unfold_axis_mesh(ob.data, self.axis))

    def execute(self, context):
        from ..pipeline import write_solution
        return _run(self, context, self._solve_objects, write_solution, "unfold",
                    f"Unfold keeping {self.axis}")


classes = (UV_OT_cu_gridify, UV_OT_cu_rectify, UV_OT_cu_unfold_axis)
MENU_IDS = tuple(cls.bl_idname for cls in classes)


def register():
    registration.register(classes, (), None)


def unregister():
    registration.unregister(classes, (), None)
