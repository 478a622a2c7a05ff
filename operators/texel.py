"""Texel density (``uv.cu_texel_density_get`` / ``uv.cu_texel_density_set``) and trims
(``uv.cu_fit_to_trim``, ``uv.cu_trim_add``, ``uv.cu_trim_remove``) on the current layout."""
from __future__ import annotations

import bpy
from bpy.props import EnumProperty, FloatProperty, FloatVectorProperty, IntProperty

from . import registration
from .unwrap import per_object, solve_in_object_mode
from .. import compat
from ..solvers.errors import UnwrapError

DENSITY_MODE_ITEMS = [
    ("ISLAND", "Each Island", "Every selected island gets the density"),
    ("SELECTION", "Selection", "One factor for the whole selection: it gets the density as a "
                               "whole, relative island sizes are kept"),
]
TRIM_SCALE_ITEMS = [
    ("FIT", "Fit", "The largest size that fits in the trim"),
    ("HEIGHT", "Strip Height", "Across the strip the island fills the trim's height"),
    ("DENSITY", "Texel Density", "At the texel density given (an error when it does not fit)"),
]


def _props(context):
    return getattr(context.scene, "cu_texel", None)


def _arrays(ob):
    from ..bridge import mesh_data
    return mesh_data.read_mesh(ob.data)


def density_readout(objects, texture_size: int) -> str:
    """'512.0 px/unit (islands 498.2 - 530.1)' over the selected faces of ``objects``
    (Object-Mode data); raises UnwrapError like ``texel.measure_arrays``."""
    from .. import texel
    per, a_uv, a_3d = [], 0.0, 0.0
    for ob in objects:
        if not compat.selected_faces(ob.data).any():
            continue
        m = texel.measure_arrays(_arrays(ob), texture_size)
        per += m["islands"]
        # selection density from the per-island ones: A_uv N^2 / A_3d summed by 3D area
        a_uv += m["a_uv"]
        a_3d += m["a_3d"]
    if not per:
        raise UnwrapError("no faces selected: select the islands to measure")
    whole = texel.density(a_uv, a_3d, texture_size)
    return f"{whole:.1f} px/unit (islands {min(per):.1f} - {max(per):.1f})"


class UV_OT_cu_texel_density_get(bpy.types.Operator):
    """Measure the texel density of the selected islands (pixels per 3D unit) for the sidebar"""
    bl_idname = "uv.cu_texel_density_get"
    bl_label = "Get Texel Density"
    bl_options = {'REGISTER', 'UNDO'}

    texture_size: IntProperty(name="Texture Size", default=1024, min=1, soft_max=16384,
                              description="Width (= height) of the texture in pixels")

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def execute(self, context):
        objects = compat.objects_in_edit_mode(context)
        bpy.ops.object.mode_set(mode='OBJECT')
        try:
            text = density_readout(objects, self.texture_size)
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        finally:
            bpy.ops.object.mode_set(mode='EDIT')
        props = _props(context)
        if props is not None:
            props.readout = text
        self.report({'INFO'}, text)
        return {'FINISHED'}


class UV_OT_cu_texel_density_set(bpy.types.Operator):
    """Scale the selected islands so that their texel density is the one given"""
    bl_idname = "uv.cu_texel_density_set"
    bl_label = "Set Texel Density"
    bl_options = {'REGISTER', 'UNDO'}

    density: FloatProperty(name="Density", default=512.0, soft_min=1.0, soft_max=8192.0,
                           description="Texel density wanted, pixels per 3D unit")
    texture_size: IntProperty(name="Texture Size", default=1024, min=1, soft_max=16384,
                              description="Width (= height) of the texture in pixels")
    mode: EnumProperty(name="Mode", items=DENSITY_MODE_ITEMS, default="ISLAND")

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def execute(self, context):
        from .. import texel

        def work(ob):
            return texel.set_density_arrays(_arrays(ob), self.density, self.texture_size,
                                            mode=self.mode)
        solutions = solve_in_object_mode(
            self, context, lambda objects: per_object(objects, work), texel.write_solution,
            "no faces selected: select the islands to scale")
        if solutions is None:
            return {'CANCELLED'}
        before = [d for _, s in solutions for d in s.before]
        text = (f"{len(before)} island{'s' if len(before) != 1 else ''} set to "
                f"{self.density:g} px/unit (before {min(before):.1f} - {max(before):.1f})")
        props = _props(context)
        if props is not None:
            props.readout = f"{self.density:.1f} px/unit (set)"
        self.report({'INFO'}, text)
        return {'FINISHED'}


class UV_OT_cu_fit_to_trim(bpy.types.Operator):
    """Fit each selected island into a trim (a rectangle of UV space), laid along the strip"""
    bl_idname = "uv.cu_fit_to_trim"
    bl_label = "Fit to Trim"
    bl_options = {'REGISTER', 'UNDO'}

    trim: IntProperty(name="Trim", default=-1, min=-1,
                      description="Index in the scene's trim list; -1 uses the rectangle below")
    rect: FloatVectorProperty(name="Rectangle", size=4, default=(0.0, 0.0, 1.0, 0.25),
                              description="u min, v min, u max, v max of the trim")
    scale_mode: EnumProperty(name="Size", items=TRIM_SCALE_ITEMS, default="FIT")
    density: FloatProperty(name="Density", default=512.0,
                           description="Texel density for Size = Texel Density, px per unit")
    texture_size: IntProperty(name="Texture Size", default=1024, min=1, soft_max=16384)

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def _rect(self, context):
        if self.trim < 0:
            return tuple(self.rect)
        props = _props(context)
        if props is None or self.trim >= len(props.trims):
            raise UnwrapError(f"there is no trim {self.trim} in the scene's trim list")
        t = props.trims[self.trim]
        return (t.u_min, t.v_min, t.u_max, t.v_max)

    def execute(self, context):
        from .. import trims
        try:
            rect = trims.check_rect(self._rect(context))
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}

        def work(ob):
            arrays = _arrays(ob)
            locked = trims.locked_islands(arrays, None, ob.data)
            return trims.fit_arrays(arrays, rect, scale_mode=self.scale_mode,
                                    density=self.density, texture_size=self.texture_size,
                                    locked=locked)
        solutions = solve_in_object_mode(
            self, context, lambda objects: per_object(objects, work), trims.write_solution,
            "no faces selected: select the islands to fit")
        if solutions is None:
            return {'CANCELLED'}
        warnings = [w for _, s in solutions for w in s.warnings]
        if warnings:
            self.report({'WARNING'}, "; ".join(warnings[:3]))
        n = sum(len(s.scales) for _, s in solutions)
        self.report({'INFO'}, f"{n} island{'s' if n != 1 else ''} fitted to trim "
                              f"({rect[0]:g}, {rect[1]:g}) - ({rect[2]:g}, {rect[3]:g})")
        return {'FINISHED'}


class UV_OT_cu_trim_add(bpy.types.Operator):
    """Add a trim (a UV rectangle) to the scene's trim list"""
    bl_idname = "uv.cu_trim_add"
    bl_label = "Add Trim"
    bl_options = {'REGISTER', 'UNDO'}

    name: bpy.props.StringProperty(name="Name", default="Trim")
    rect: FloatVectorProperty(name="Rectangle", size=4, default=(0.0, 0.0, 1.0, 0.25),
                              description="u min, v min, u max, v max of the trim")

    def execute(self, context):
        from ..trims import check_rect
        try:
            u0, v0, u1, v1 = check_rect(self.rect)
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        props = _props(context)
        item = props.trims.add()
        item.name = self.name
        item.u_min, item.v_min, item.u_max, item.v_max = u0, v0, u1, v1
        props.active_trim = len(props.trims) - 1
        return {'FINISHED'}


class UV_OT_cu_trim_remove(bpy.types.Operator):
    """Remove the active trim from the scene's trim list"""
    bl_idname = "uv.cu_trim_remove"
    bl_label = "Remove Trim"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        props = _props(context)
        return props is not None and 0 <= props.active_trim < len(props.trims)

    def execute(self, context):
        props = _props(context)
        props.trims.remove(props.active_trim)
        props.active_trim = min(props.active_trim, len(props.trims) - 1)
        return {'FINISHED'}


def menu_func(self, context):
    self.layout.operator(UV_OT_cu_texel_density_set.bl_idname)
    self.layout.operator(UV_OT_cu_fit_to_trim.bl_idname)


classes = (UV_OT_cu_texel_density_get, UV_OT_cu_texel_density_set, UV_OT_cu_fit_to_trim,
           UV_OT_cu_trim_add, UV_OT_cu_trim_remove)
_menus = ("IMAGE_MT_uvs",)


def register():
    registration.register(classes, _menus, menu_func)


def unregister():
    registration.unregister(classes, _menus, menu_func)
