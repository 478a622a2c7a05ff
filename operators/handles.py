"""ARAP handles (``uv.cu_arap_handles``): drag selected UVs, the island follows (paper ch. 7.2).

Three layers, so everything but the window can be driven by tests:

- ``TransformState``: Blender-like transform input. G / R / S choose move, rotate, scale (a
  new mode starts from the current mouse position, as in Blender); X / Y lock the axis (again:
  unlock); digits, ``.``, ``-`` and Backspace type a value (move: UV units along the locked
  axis, U when none; rotate: degrees; scale: factor); mouse move updates; Enter / left click
  confirm; Esc / right click cancel. Mouse positions are in UV units (the operator converts
  region pixels with ``View2D.region_to_view``).
- ``HandleDrag``: the Edit-Mode side. It reads the mesh once (islands, handles = the selected
  UV corners of the shown faces, constraints, pins) into an ``enforce.HandleSession``, keeps
  the BMesh UV data of the affected corners, writes each frame there, restores the stored
  float32 UVs on cancel (byte-identical), and on confirm writes the converged solution.
- The modal operator: events -> state -> drag; the header says what it is doing. The final
  transform is stored in the operator's properties, and ``execute`` (redo panel, scripts)
  applies that transform without interaction through the same ``HandleSession.finish``.
"""
from __future__ import annotations

import math
from collections import deque
from itertools import repeat
from operator import setitem

import numpy as np

import bpy
from bpy.props import BoolProperty, FloatProperty, FloatVectorProperty, IntProperty

from . import registration
from .unwrap import _store_report, format_residuals
from ..solvers.errors import UnwrapError

_MODES = {"G": "Move", "R": "Rotate", "S": "Scale"}
_DIGITS = {"ZERO": "0", "ONE": "1", "TWO": "2", "THREE": "3", "FOUR": "4", "FIVE": "5",
           "SIX": "6", "SEVEN": "7", "EIGHT": "8", "NINE": "9", "PERIOD": ".", "MINUS": "-"}
_DIGITS.update({f"NUMPAD_{k}": v for k, v in list(_DIGITS.items())[:10]})
_DIGITS.update({"NUMPAD_PERIOD": ".", "NUMPAD_MINUS": "-"})


class TransformState:
    """Transform input of the handles (module docstring); no bpy.

    pivot : (2,) the handles' centre (UV); mouse : (2,) the mouse position at the start (UV)
    release_confirm : releasing the left button confirms (a drag started by the tool, as
        Blender's transform does for its tools)
    """

    def __init__(self, pivot, mouse, mode: str = "G", release_confirm: bool = False):
        self.release_confirm = release_confirm
        self.pivot = np.asarray(pivot, dtype=np.float64)
        self.mode = mode
        self.axis = None
        self.typed = ""
        self.start = np.asarray(mouse, dtype=np.float64)
        self.mouse = self.start.copy()

    # -------------------------------------------------------------- input
    def event(self, type: str, value: str, mouse=None):
        """Feed one event; returns "UPDATE", "CONFIRM", "CANCEL" or None (ignored)."""
        if mouse is not None:
            mouse = np.asarray(mouse, dtype=np.float64)
        if type == "MOUSEMOVE":
            if mouse is None:
                return None
            self.mouse = mouse
            return "UPDATE"
        if type == "LEFTMOUSE" and value == "RELEASE" and self.release_confirm:
            return "CONFIRM"
        if value != "PRESS":
            return None
        if type in ("RET", "NUMPAD_ENTER", "LEFTMOUSE"):
            return "CONFIRM"
        if type in ("ESC", "RIGHTMOUSE"):
            return "CANCEL"
        if type in _MODES:
            if type != self.mode:
                self.mode, self.axis, self.typed = type, None, ""
                self.start = self.mouse.copy()
            return "UPDATE"
        if type in ("X", "Y"):
            self.axis = None if self.axis == type else type
            return "UPDATE"
        if type in _DIGITS:
            ch = _DIGITS[type]
            if ch == "-":
                self.typed = self.typed[1:] if self.typed.startswith("-") else "-" + self.typed
            elif not (ch == "." and "." in self.typed):
                self.typed += ch
            return "UPDATE"
        if type == "BACK_SPACE" and self.typed:
            self.typed = self.typed[:-1]
            return "UPDATE"
        return None

    def _typed_value(self):
        try:
            return float(self.typed) if self.typed not in ("", "-", ".", "-.") else None
        except ValueError:
            return None

    # -------------------------------------------------------------- output
    def transform(self):
        """(offset (2,), angle radians, scale (2,)) of the current input."""
        offset, angle, scale = np.zeros(2), 0.0, np.ones(2)
        typed = self._typed_value()
        if self.mode == "G":
            if typed is not None:
                offset = np.array([0.0, typed]) if self.axis == "Y" else np.array([typed, 0.0])
            else:
                offset = self.mouse - self.start
                if self.axis == "X":
                    offset[1] = 0.0
                elif self.axis == "Y":
                    offset[0] = 0.0
        elif self.mode == "R":
            if typed is not None:
                angle = math.radians(typed)
            else:
                a, b = self.start - self.pivot, self.mouse - self.pivot
                if np.hypot(*a) > 0 and np.hypot(*b) > 0:
                    angle = math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)
        else:
            if typed is not None:
                s = typed
            else:
                r0 = float(np.hypot(*(self.start - self.pivot)))
                s = float(np.hypot(*(self.mouse - self.pivot))) / r0 if r0 > 0 else 1.0
            scale = np.array([s, 1.0]) if self.axis == "X" else \
                np.array([1.0, s]) if self.axis == "Y" else np.array([s, s])
        return offset, angle, scale

    def header(self) -> str:
        offset, angle, scale = self.transform()
        if self.mode == "G":
            what = f"Move  du {offset[0]:.4f}  dv {offset[1]:.4f}"
        elif self.mode == "R":
            what = f"Rotate  {math.degrees(angle):.2f}°"
        else:
            what = f"Scale  {scale[0]:.4f} x {scale[1]:.4f}"
        if self.axis:
            what += f"  along {'U' if self.axis == 'X' else 'V'}"
        if self.typed:
            what += f"  [{self.typed}]"
        return (f"ARAP Handles: {what}  |  G move, R rotate, S scale, X/Y axis, type a "
                "value, Enter/LMB confirm, Esc/RMB cancel")


# ------------------------------------------------------------------------------ mesh side
def selected_uv_corners(mesh, sync: bool) -> np.ndarray:
    """(L,) bool selected UV corners of Object-Mode data: the UV vertex selection (4.x
    ``.vs.<map>``, 5.0 ``.uv_select_vert``), or with sync selection the corners of selected
    mesh vertices."""
    from .. import compat
    corner_verts = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    if sync:
        vsel = np.zeros(len(mesh.vertices), dtype=bool)
        mesh.vertices.foreach_get("select", vsel)
        return vsel[corner_verts]
    return compat.read_uv_vertex_selection(mesh, mesh.uv_layers.active)


def shown_faces(mesh, sync: bool) -> np.ndarray:
    """(P,) bool faces the UV editor shows: the selected ones, or all visible with sync."""
    n = len(mesh.polygons)
    flags = np.zeros(n, dtype=bool)
    mesh.polygons.foreach_get("hide" if sync else "select", flags)
    return ~flags if sync else flags


class HandleDrag:
    """One drag on the active Edit-Mode object (module docstring).

    ob : the mesh object in Edit Mode; sync : UV sync selection; iterations : rounds per
    frame. Raises UnwrapError (nothing changed) when the drag cannot start.
    """

    def __init__(self, ob, sync: bool = False, iterations: int = 3, use_pins: bool = True):
        import bmesh
        from ..bridge import mesh_data
        from ..enforce import HandleSession
        self.ob, self.mesh = ob, ob.data
        bpy.ops.object.mode_set(mode='OBJECT')
        try:
            arrays = mesh_data.read_mesh(self.mesh)
            if arrays.uv is None:
                raise UnwrapError("the mesh has no UV map: unwrap it first")
            self.session = HandleSession(arrays, selected_uv_corners(self.mesh, sync),
                                         shown_faces(self.mesh, sync), mesh=self.mesh,
                                         use_pins=use_pins, iterations=iterations)
        finally:
            bpy.ops.object.mode_set(mode='EDIT')
        bm = bmesh.from_edit_mesh(self.mesh)
        layer = bm.loops.layers.uv.active
        loops = [loop for face in bm.faces for loop in face.loops]
        verts = np.fromiter((loop.vert.index for loop in loops), dtype=np.int64,
                            count=len(loops))
        if not np.array_equal(verts, arrays.corner_verts):
            raise UnwrapError("the edit mesh's corners do not match the mesh data")
        self.corners = np.flatnonzero(self.session.loop_mask)
        # the BMesh wrapper must stay alive while its loop UV accessors are used (they point
        # into its data); a mode switch frees it, so a drag ends before any mode switch.
        # The (2,) Vector of a loop's UV wraps the BMesh's own floats: assigning its items
        # writes the edit mesh directly, no accessor looked up per frame.
        self._bm = bm
        self._uv = [loops[int(c)][layer].uv for c in self.corners]
        self.last = None

    @property
    def pivot(self):
        return self.session.pivot

    def write(self, loop_uv) -> None:
        """Write the masked corners of (L,2) UVs into the edit mesh (float32 there, rounded
        to nearest as any float32 assignment).

        BMesh has no bulk setter, so each corner is still assigned, but one axis at a time
        by a C-level ``map`` of item assignment over the corners' UV vectors: only float
        objects are made (not a pair per corner, which the cyclic garbage collector then
        walks), and no Python bytecode or attribute lookup runs per corner."""
        import bmesh
        uv = np.asarray(loop_uv)
        for axis in (0, 1):
            values = uv[self.corners, axis].tolist()
            deque(map(setitem, self._uv, repeat(axis), values), maxlen=0)
        bmesh.update_edit_mesh(self.mesh, loop_triangles=False, destructive=False)

    def update(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0)) -> np.ndarray:
        """One interactive frame: deform, write, return the (L,2) UVs."""
        self.last = (np.asarray(offset, float), float(angle), np.asarray(scale, float))
        uv = self.session.update(offset, angle, scale)
        self.write(uv)
        return uv

    def cancel(self) -> None:
        """Put back the UVs exactly as they were stored (float32 bytes)."""
        self.write(self.session.original)

    def confirm(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0)):
        """Write the converged result of the transform; returns the EnforceSolution."""
        solution = self.session.finish(offset, angle, scale)
        self.write(solution.loop_uv)
        return solution


class UV_OT_cu_arap_handles(bpy.types.Operator):
    """Drag the selected UVs as handles; the island follows by ARAP and keeps its constraints"""
    bl_idname = "uv.cu_arap_handles"
    bl_label = "ARAP Handles"
    bl_options = {'REGISTER', 'UNDO', 'BLOCKING', 'GRAB_CURSOR'}

    offset: FloatVectorProperty(name="Offset", size=2, default=(0.0, 0.0),
                                description="Move of the handles, in UV units")
    angle: FloatProperty(name="Angle", default=0.0, subtype='ANGLE',
                         description="Rotation of the handles about their centre")
    scale: FloatVectorProperty(name="Scale", size=2, default=(1.0, 1.0),
                               description="Scale of the handles about their centre (U, V)")
    iterations: IntProperty(name="Rounds per Update", default=3, min=1, max=20,
                            description="ARAP local/global rounds per interactive update")
    release_confirm: BoolProperty(name="Confirm on Release", default=False,
                                  options={'HIDDEN', 'SKIP_SAVE'},
                                  description="Releasing the mouse button confirms (the "
                                              "ARAP Handles tool's drag)")

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def _sync(self, context) -> bool:
        return bool(context.scene.tool_settings.use_uv_select_sync)

    def _finish(self, context, drag, offset, angle, scale):
        solution = drag.confirm(offset, angle, scale)
        self.offset, self.angle, self.scale = tuple(offset), float(angle), tuple(scale)
        m0, m1 = solution.metrics_before, solution.metrics
        text = (f"ARAP handles: {drag.session.n_vertices} vertices, conformal mean "
                f"{m0['conformal_mean']:.4f} -> {m1['conformal_mean']:.4f}, flips "
                f"{m0['flipped']} -> {m1['flipped']}" + format_residuals(solution.residuals))
        if solution.warnings:
            self.report({'WARNING'}, "; ".join(solution.warnings[:3]))
        self.report({'INFO'}, text)
        _store_report(context, text, solution.residuals)

    def execute(self, context):
        try:
            drag = HandleDrag(context.active_object, self._sync(context), self.iterations)
            self._finish(context, drag, self.offset, self.angle, self.scale)
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        return {'FINISHED'}

    def _mouse(self, context, event):
        region = context.region
        if region is None or not hasattr(region, "view2d"):
            return None
        return np.array(region.view2d.region_to_view(event.mouse_region_x,
                                                     event.mouse_region_y))

    def invoke(self, context, event):
        if context.window is None or context.space_data is None or \
                context.space_data.type != 'IMAGE_EDITOR':
            return self.execute(context)
        try:
            self._drag = HandleDrag(context.active_object, self._sync(context),
                                    self.iterations)
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        mouse = self._mouse(context, event)
        self._state = TransformState(self._drag.pivot,
                                     mouse if mouse is not None else self._drag.pivot,
                                     release_confirm=self.release_confirm)
        context.area.header_text_set(self._state.header())
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        what = self._state.event(event.type, event.value, self._mouse(context, event))
        try:
            if what == "UPDATE":
                self._drag.update(*self._state.transform())
                context.area.header_text_set(self._state.header())
            elif what == "CONFIRM":
                context.area.header_text_set(None)
                self._finish(context, self._drag, *self._state.transform())
                return {'FINISHED'}
            elif what == "CANCEL":
                context.area.header_text_set(None)
                self._drag.cancel()
                return {'CANCELLED'}
        except UnwrapError as err:
            context.area.header_text_set(None)
            self._drag.cancel()
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        return {'RUNNING_MODAL'}


def menu_func(self, context):
    self.layout.operator(UV_OT_cu_arap_handles.bl_idname)


class UV_TL_cu_arap_handles(bpy.types.WorkSpaceTool):
    """The handles as a tool of the UV editor's toolbar: click selects, dragging the
    selection moves it as handles (confirmed on release); G / R / S, X / Y and typed values
    work during the drag as with the operator."""
    bl_space_type = 'IMAGE_EDITOR'
    bl_context_mode = 'UV'
    bl_idname = "constrained_unwrap.arap_handles"
    bl_label = "ARAP Handles"
    bl_description = ("Drag the selected UVs; the island follows by ARAP and keeps its "
                      "constraints")
    bl_icon = "ops.transform.translate"
    bl_keymap = (
        ("uv.cu_arap_handles", {"type": 'LEFTMOUSE', "value": 'CLICK_DRAG'},
         {"properties": [("release_confirm", True)]}),
        ("uv.select", {"type": 'LEFTMOUSE', "value": 'CLICK'},
         {"properties": [("deselect_all", True)]}),
        ("uv.select", {"type": 'LEFTMOUSE', "value": 'CLICK', "shift": True},
         {"properties": [("extend", True)]}),
    )


classes = (UV_OT_cu_arap_handles,)
_menus = ("IMAGE_MT_uvs",)


def register():
    registration.register(classes, _menus, menu_func)
    bpy.utils.register_tool(UV_TL_cu_arap_handles, after={"builtin.transform"},
                            separator=True)


def unregister():
    bpy.utils.unregister_tool(UV_TL_cu_arap_handles)
    registration.unregister(classes, _menus, menu_func)
