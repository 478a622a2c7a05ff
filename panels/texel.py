"""Sidebar panel "Texel & Trims" (tab "Constrained"): texel density read-out and set, the
active material's trim list (the scene's without one) and Fit to Trim."""
from __future__ import annotations

import bpy
from bpy.props import (CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from ..operators import texel as ops


class CU_TrimItem(bpy.types.PropertyGroup):
    """One trim: a rectangle of UV space (``name`` is the trim's)."""
    u_min: FloatProperty(name="U Min", default=0.0)
    v_min: FloatProperty(name="V Min", default=0.0)
    u_max: FloatProperty(name="U Max", default=1.0)
    v_max: FloatProperty(name="V Max", default=0.25)


class CU_TrimList(bpy.types.PropertyGroup):
    """A material's trims (``Material.cu_trims``): Fit to Trim takes an island's trim from
    the list of the material on most of its faces."""
    trims: CollectionProperty(type=CU_TrimItem, description="Trims of this material's trim "
                                                            "sheet")
    active_trim: IntProperty(name="Active Trim", default=-1)


class CU_TexelSettings(bpy.types.PropertyGroup):
    density: FloatProperty(name="Density", default=512.0, min=0.0, soft_max=8192.0,
                           description="Texel density wanted, pixels per 3D unit")
    texture_size: IntProperty(name="Texture Size", default=1024, min=1, soft_max=16384,
                              description="Width (= height) of the texture in pixels")
    mode: EnumProperty(name="Mode", items=ops.DENSITY_MODE_ITEMS, default="ISLAND")
    readout: StringProperty(name="Texel Density", default="",
                            description="Texel density of the selection, last measured")
    trims: CollectionProperty(type=CU_TrimItem, description="Trims of this scene's trim sheet "
                                                            "(used for materials without trims)")
    active_trim: IntProperty(name="Active Trim", default=-1)
    trim_scale: EnumProperty(name="Size", items=ops.TRIM_SCALE_ITEMS, default="FIT")


class CU_UL_trims(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "name", text="", emboss=False)
        row.label(text=f"({item.u_min:.3g}, {item.v_min:.3g}) - "
                       f"({item.u_max:.3g}, {item.v_max:.3g})")


class _TexelPanel:
    bl_label = "Texel & Trims"
    bl_region_type = 'UI'
    bl_category = "Constrained"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        props = context.scene.cu_texel
        col = layout.column(align=True)
        col.prop(props, "texture_size")
        row = col.row(align=True)
        op = row.operator(ops.UV_OT_cu_texel_density_get.bl_idname, text="Get")
        op.texture_size = props.texture_size
        if props.readout:
            col.label(text=props.readout)
        col.prop(props, "density")
        col.prop(props, "mode")
        op = col.operator(ops.UV_OT_cu_texel_density_set.bl_idname, text="Set")
        op.density, op.texture_size, op.mode = props.density, props.texture_size, props.mode
        owner, where = ops.trim_owner(context)
        layout.label(text=f"Trims of {where}")
        if owner is not props and not len(owner.trims) and len(props.trims):
            layout.label(text=f"none: Fit to Trim uses the scene's {len(props.trims)}")
        layout.template_list("CU_UL_trims", "", owner, "trims", owner, "active_trim", rows=3)
        row = layout.row(align=True)
        row.operator(ops.UV_OT_cu_trim_add.bl_idname, icon='ADD', text="")
        row.operator(ops.UV_OT_cu_trim_remove.bl_idname, icon='REMOVE', text="")
        if 0 <= owner.active_trim < len(owner.trims):
            item = owner.trims[owner.active_trim]
            grid = layout.column(align=True)
            for name in ("u_min", "v_min", "u_max", "v_max"):
                grid.prop(item, name)
            layout.prop(props, "trim_scale")
            op = layout.operator(ops.UV_OT_cu_fit_to_trim.bl_idname)
            op.trim, op.scale_mode = owner.active_trim, props.trim_scale
            op.density, op.texture_size = props.density, props.texture_size


class IMAGE_PT_cu_texel(_TexelPanel, bpy.types.Panel):
    bl_space_type = 'IMAGE_EDITOR'


class VIEW3D_PT_cu_texel(_TexelPanel, bpy.types.Panel):
    bl_space_type = 'VIEW_3D'


classes = (CU_TrimItem, CU_TrimList, CU_TexelSettings, CU_UL_trims, IMAGE_PT_cu_texel, VIEW3D_PT_cu_texel)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.cu_texel = PointerProperty(type=CU_TexelSettings)
    bpy.types.Material.cu_trims = PointerProperty(type=CU_TrimList)


def unregister():
    del bpy.types.Material.cu_trims
    del bpy.types.Scene.cu_texel
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
