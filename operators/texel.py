"""Texel density (``uv.cu_texel_density_get`` / ``uv.cu_texel_density_set``) and trims
(``uv.cu_fit_to_trim``, ``uv.cu_trim_add``, ``uv.cu_trim_remove``) on the current layout."""
from __future__ import annotations

import bpy
import numpy as np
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


def trim_owner(context):
    """Whose trim list the panel, Add Trim and Remove Trim work on: the active object's
    active material (``Material.cu_trims``), else the scene's (``Scene.cu_texel``)."""
    ob = getattr(context, "active_object", None)
    material = getattr(ob, "active_material", None) if ob is not None else None
    if material is not None and hasattr(material, "cu_trims"):
        return material.cu_trims, f"material '{material.name}'"
    return _props(context), "the scene"


def _rect_of(item) -> tuple:
    return (item.u_min, item.v_min, item.u_max, item.v_max)


def material_rects(ob, index: int, materials: list[int], scene_trims) -> list[tuple]:
    """Trim ``index`` for each island from the list of its material (``materials``: slot
    index per island), the scene's list for a material without trims (files made before
    trims were per material keep working). UnwrapError naming the list without that trim."""
    out = []
    for slot in materials:
        material = ob.material_slots[slot].material if slot < len(ob.material_slots) else None
        own = getattr(material, "cu_trims", None)
        if own is not None and len(own.trims):
            trims, where = own.trims, f"material '{material.name}'"
        else:
            trims, where = (scene_trims.trims if scene_trims is not None else ()), "the scene"
        if not 0 <= index < len(trims):
            raise UnwrapError(f"there is no trim {index} in the trim list of {where}")
        out.append(_rect_of(trims[index]))
    return out


class UV_OT_cu_fit_to_trim(bpy.types.Operator):
    """Fit each selected island into a trim (a rectangle of UV space), laid along the strip"""
    bl_idname = "uv.cu_fit_to_trim"
    bl_label = "Fit to Trim"
    bl_options = {'REGISTER', 'UNDO'}

    trim: IntProperty(name="Trim", default=-1, min=-1,
                      description="Index in the trim list of each island's material (the "
                                  "scene's list for a material without trims); -1 uses the "
                                  "rectangle below")
    rect: FloatVectorProperty(name="Rectangle", size=4, default=(0.0, 0.0, 1.0, 0.25),
                              description="u min, v min, u max, v max of the trim")
    scale_mode: EnumProperty(name="Size", items=TRIM_SCALE_ITEMS, default="FIT")
    density: FloatProperty(name="Density", default=512.0,
                           description="Texel density for Size = Texel Density, px per unit")
    texture_size: IntProperty(name="Texture Size", default=1024, min=1, soft_max=16384)

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def _fit(self, context, ob):
        """TrimSolution of one object (Object-Mode data)."""
        from .. import trims
        arrays = _arrays(ob)
        locked = trims.locked_islands(arrays, None, ob.data)
        rects = None
        if self.trim >= 0:
            material = np.zeros(len(ob.data.polygons), dtype=np.int64)
            ob.data.polygons.foreach_get("material_index", material)
            rects = material_rects(ob, self.trim, trims.island_materials(arrays, None, material),
                                   _props(context))
        return trims.fit_arrays(arrays, tuple(self.rect), scale_mode=self.scale_mode,
                                density=self.density, texture_size=self.texture_size,
                                locked=locked, island_rects=rects)

    def execute(self, context):
        from .. import trims
        if self.trim < 0:
            try:
                trims.check_rect(self.rect)
            except UnwrapError as err:
                self.report({'ERROR'}, str(err))
                return {'CANCELLED'}
        solutions = solve_in_object_mode(
            self, context, lambda objects: per_object(objects, lambda ob: self._fit(context, ob)),
            trims.write_solution, "no faces selected: select the islands to fit")
        if solutions is None:
            return {'CANCELLED'}
        warnings = [w for _, s in solutions for w in s.warnings]
        if warnings:
            self.report({'WARNING'}, "; ".join(warnings[:3]))
        n = sum(len(s.scales) for _, s in solutions)
        which = (f"trim {self.trim} of each island's material" if self.trim >= 0 else
                 "trim ({:g}, {:g}) - ({:g}, {:g})".format(*self.rect))
        self.report({'INFO'}, f"{n} island{'s' if n != 1 else ''} fitted to {which}")
        return {'FINISHED'}


class UV_OT_cu_trim_add(bpy.types.Operator):
    """Add a trim (a UV rectangle) to the active material's trim list (the scene's without
    an active material)"""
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
        owner, _ = trim_owner(context)
        item = owner.trims.add()
        item.name = self.name
        item.u_min, item.v_min, item.u_max, item.v_max = u0, v0, u1, v1
        owner.active_trim = len(owner.trims) - 1
        return {'FINISHED'}


class UV_OT_cu_trim_remove(bpy.types.Operator):
    """Remove the active trim from the active material's trim list (the scene's without an
    active material)"""
    bl_idname = "uv.cu_trim_remove"
    bl_label = "Remove Trim"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        owner, _ = trim_owner(context)
        return owner is not None and 0 <= owner.active_trim < len(owner.trims)

    def execute(self, context):
        owner, _ = trim_owner(context)
        owner.trims.remove(owner.active_trim)
        owner.active_trim = min(owner.active_trim, len(owner.trims) - 1)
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
