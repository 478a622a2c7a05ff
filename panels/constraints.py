"""UV editor sidebar (tab "Constrained"): the active mesh's constraints and their residuals."""
from __future__ import annotations

import bpy

from ..bridge import constraint_storage as storage
from ..operators import constraints as ops

_ICONS = {"line": 'IPO_LINEAR', "circle": 'MESH_CIRCLE', "keep_shape": 'CURVE_BEZCURVE',
          "keep_region": 'FACESEL', "angle": 'DRIVER_ROTATIONAL_DIFFERENCE',
          "rectangle": 'MESH_PLANE', "pin": 'PINNED'}


class CU_UL_constraints(bpy.types.UIList):
    """The mesh's constraints: colour, name (double-click to rename), type, enabled, hard."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname,
                  index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "color", text="", emboss=True)
        row.prop(item, "name", text="", emboss=False, icon=_ICONS.get(item.type, 'DOT'))
        # an entry whose members are gone (an undone mark): shown, skipped by the unwrap
        attrs = data.id_data.attributes
        orphan = storage.DOMAINS[item.type] and any(
            attrs.get(name) is None for name in storage.owned_attributes(item))
        row.label(text=storage.TYPE_LABELS[item.type], icon='ERROR' if orphan else 'NONE')
        row.prop(item, "hard", text="", icon='LOCKED' if item.hard else 'UNLOCKED',
                 emboss=False)
        row.prop(item, "enabled", text="")


class _ConstraintsPanel:
    """The constraint list and tools; shown in the UV editor and the 3D viewport sidebars."""
    bl_label = "Constraints"
    bl_region_type = 'UI'
    bl_category = "Constrained"

    @classmethod
    def poll(cls, context):
        ob = context.active_object
        return ob is not None and ob.type == 'MESH'

    def draw(self, context):
        layout = self.layout
        store = context.active_object.data.constrained_unwrap
        settings = getattr(context.scene, "constrained_unwrap", None)
        if settings is not None:
            layout.prop(settings, "show_overlay")
        col = layout.column(align=True)
        for cls in ops.MARK_OPERATORS:
            col.operator(cls.bl_idname)
        row = layout.row()
        row.template_list("CU_UL_constraints", "", store, "constraints", store, "active_index",
                          rows=4)
        side = row.column(align=True)
        side.operator(ops.UV_OT_cu_select_members.bl_idname, text="", icon='RESTRICT_SELECT_OFF')
        side.operator(ops.UV_OT_cu_remove.bl_idname, text="", icon='REMOVE')
        side.operator(ops.UV_OT_cu_clear_all.bl_idname, text="", icon='TRASH')
        if 0 <= store.active_index < len(store.constraints):
            item = store.constraints[store.active_index]
            box = layout.box()
            box.prop(item, "mode")
            if item.mode == 'exact' and item.type not in ("angle", "pin"):
                box.prop(item, "scale")
            row = box.row()
            row.prop(item, "hard")
            sub = row.row()
            sub.enabled = not item.hard
            sub.prop(item, "weight")
            if item.type == "line":
                box.prop(item, "direction")
                if item.direction == 'ANGLE':
                    box.prop(item, "direction_degrees")
            elif item.type == "angle":
                box.prop(item, "degrees")
            elif item.type == "rectangle":
                box.prop(item, "axis_aligned")
                box.prop(item, "use_size")
                if item.use_size:
                    box.prop(item, "size")
                box.operator("uv.cu_fit_trimmed_surface")
            elif item.type == "pin":
                box.prop(item, "uv")
        if settings is not None and len(settings.last_residuals):
            box = layout.box()
            box.label(text="Last unwrap")
            for res in settings.last_residuals:
                row = box.row()
                row.label(text=res.name, icon='CHECKMARK' if res.satisfied else 'ERROR')
                row.label(text=f"{res.residual:.2e}")


class IMAGE_PT_cu_constraints(_ConstraintsPanel, bpy.types.Panel):
    bl_space_type = 'IMAGE_EDITOR'


class VIEW3D_PT_cu_constraints(_ConstraintsPanel, bpy.types.Panel):
    bl_space_type = 'VIEW_3D'


classes = (CU_UL_constraints, IMAGE_PT_cu_constraints, VIEW3D_PT_cu_constraints)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
