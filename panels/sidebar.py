"""UV editor sidebar panel (tab "Constrained") and the scene settings it shows."""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, FloatProperty,
                       PointerProperty, StringProperty)

from ..operators.unwrap import (BLENDER_PACK_OPTIONS, PACK_DENSITY_OPTIONS,
                                UV_OT_constrained_unwrap, draw_packer, unwrap_properties)


class CU_ResidualItem(bpy.types.PropertyGroup):
    """How well one constraint held in the last unwrap (``name`` is the constraint's)."""
    type: StringProperty(name="Type")
    residual: FloatProperty(name="Residual", precision=9)
    satisfied: BoolProperty(name="Satisfied")


class ConstrainedUnwrapSettings(bpy.types.PropertyGroup):
    __annotations__ = unwrap_properties()
    last_report: StringProperty(name="Last Report", default="",
                                description="Result of the last Constrained Unwrap")
    last_residuals: CollectionProperty(type=CU_ResidualItem,
                                       description="Per-constraint residuals of the last unwrap")
    last_status: StringProperty(name="Last Status", default="",
                                description="ok, degraded or failed: the last result measured "
                                            "on the UVs as written")
    last_problems: StringProperty(name="Last Problems", default="",
                                  description="What made the last result degraded, one per line")
    last_backend: StringProperty(name="Last Solver", default="",
                                 description="Sparse factorization backends of the last "
                                             "result (cholmod, superlu)")
    show_overlay: BoolProperty(name="Show Constraints", default=True,
                               description="Draw each constraint in its colour in the UV "
                                           "editor and the 3D viewport (Edit Mode)")


class _UnwrapPanel:
    """Unwrap settings, the Unwrap button and the last report (UV editor and 3D viewport)."""
    bl_label = "Constrained Unwrap"
    bl_region_type = 'UI'
    bl_category = "Constrained"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.constrained_unwrap
        col = layout.column()
        col.prop(settings, "method")
        col.prop(settings, "placement")
        if settings.placement == 'PACK':
            col.prop(settings, "margin")
            draw_packer(col, settings)
        col.prop(settings, "use_pins")
        col.prop(settings, "auto_seams")
        op = col.operator(UV_OT_constrained_unwrap.bl_idname, text="Unwrap")
        op.method = settings.method
        op.placement = settings.placement
        op.margin = settings.margin
        op.use_pins = settings.use_pins
        op.auto_seams = settings.auto_seams
        op.packer = settings.packer
        for key in BLENDER_PACK_OPTIONS + PACK_DENSITY_OPTIONS:
            setattr(op, key, getattr(settings, key))
        # keep the layout, change it (ch. 7): steps and pins in the redo panel
        row = col.row(align=True)
        row.operator("uv.cu_enforce", text="Enforce")
        if getattr(context.space_data, "type", None) == 'IMAGE_EDITOR':
            row.operator("uv.cu_arap_handles", text="Handles")
        if settings.last_report:
            box = layout.box()
            icon = {"ok": 'CHECKMARK', "degraded": 'ERROR', "failed": 'CANCEL'}.get(
                settings.last_status, 'NONE')
            box.label(text=settings.last_status.capitalize() or "Result", icon=icon)
            for line in settings.last_report.split("; "):
                box.label(text=line)
            for line in settings.last_problems.splitlines()[:8]:
                box.label(text=line, icon='DOT')
            if settings.last_backend:
                box.label(text=f"Sparse solver: {settings.last_backend}")


class IMAGE_PT_constrained_unwrap(_UnwrapPanel, bpy.types.Panel):
    bl_space_type = 'IMAGE_EDITOR'


class VIEW3D_PT_constrained_unwrap(_UnwrapPanel, bpy.types.Panel):
    bl_space_type = 'VIEW_3D'


classes = (CU_ResidualItem, ConstrainedUnwrapSettings, IMAGE_PT_constrained_unwrap,
           VIEW3D_PT_constrained_unwrap)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.constrained_unwrap = PointerProperty(type=ConstrainedUnwrapSettings)


def unregister():
    del bpy.types.Scene.constrained_unwrap
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
