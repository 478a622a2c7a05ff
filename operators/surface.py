"""UV > Fit Trimmed Surface (``uv.cu_fit_trimmed_surface``), paper ch. 8.4.

Fits a clamped B-spline surface to the selected patch (one island with one rectangle
constraint) at its ARAP parameters and adds the surface, the trimmed preview mesh (with its
``deviation`` attribute) and the trim curves next to the object. The mesh and its UVs are
never written.
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty

from . import registration
from ..solvers.errors import UnwrapError


def format_surface_report(pf) -> str:
    f = pf.fit
    nu, nv = f.surface.grid
    return (f"{f.status}: control grid {nu} x {nv} (degree {f.surface.degree}), RMS deviation "
            f"{f.rms:.4g} ({f.rms / f.diagonal:.2e} of the diagonal), max {f.max:.4g} "
            f"({f.max / f.diagonal:.2e}), trimmed area {pf.trimmed_area:.6g}")


class UV_OT_cu_fit_trimmed_surface(bpy.types.Operator):
    """Fit a trimmed B-spline surface to the selected patch, whose four sides are marked by a
    rectangle constraint (the patch's own mesh and UVs stay unchanged)"""
    bl_idname = "uv.cu_fit_trimmed_surface"
    bl_label = "Fit Trimmed Surface"
    bl_options = {'REGISTER', 'UNDO'}

    degree: IntProperty(name="Degree", default=3, min=1, max=7,
                        description="Polynomial degree in both directions (3: bicubic)")
    auto_grid: BoolProperty(name="Automatic Grid", default=True,
                            description="Choose the smallest control grid that reaches the "
                                        "tolerance")
    grid_u: IntProperty(name="Control Points U", default=8, min=2, max=200)
    grid_v: IntProperty(name="Control Points V", default=8, min=2, max=200)
    smoothing: FloatProperty(name="Smoothing", default=1e-8, min=0.0, max=1.0, precision=9,
                             description="Thin-plate weight: keeps the control net smooth "
                                         "where the trimmed-away corners have no data")
    tolerance: FloatProperty(name="Tolerance", default=1e-3, min=1e-7, max=0.5, precision=6,
                             description="Max deviation the automatic grid aims at, relative "
                                         "to the patch's bounding-box diagonal")
    corrections: IntProperty(name="Parameter Corrections", default=0, min=0, max=20,
                             description="Rounds of moving each vertex's parameter to its "
                                         "foot point on the surface and refitting")

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "degree")
        layout.prop(self, "auto_grid")
        if self.auto_grid:
            layout.prop(self, "tolerance")
        else:
            layout.prop(self, "grid_u")
            layout.prop(self, "grid_v")
        layout.prop(self, "smoothing")
        layout.prop(self, "corrections")

    def execute(self, context):
        from ..bridge import mesh_data
        from ..bridge.surface_object import add_surface_objects
        from ..surface import SurfaceSettings, fit_arrays
        ob = context.active_object
        settings = SurfaceSettings(degree=self.degree, smoothing=self.smoothing,
                                   tolerance=self.tolerance, corrections=self.corrections,
                                   grid=None if self.auto_grid else (self.grid_u, self.grid_v))
        bpy.ops.object.mode_set(mode='OBJECT')        # the edit mesh to the mesh data
        try:
            pf, _ = fit_arrays(mesh_data.read_mesh(ob.data), settings, mesh=ob.data)
            add_surface_objects(ob.name, pf, ob.matrix_world.copy(), ob.users_collection[0])
        except UnwrapError as err:
            self.report({'ERROR'}, f"{ob.name}: {err}")
            return {'CANCELLED'}
        finally:
            context.view_layer.objects.active = ob
            ob.select_set(True)
            bpy.ops.object.mode_set(mode='EDIT')
        for w in pf.warnings:
            self.report({'WARNING'}, w)
        self.report({'WARNING'} if pf.status != "ok" else {'INFO'}, format_surface_report(pf))
        return {'FINISHED'}


def menu_func(self, context):
    self.layout.operator(UV_OT_cu_fit_trimmed_surface.bl_idname)


classes = (UV_OT_cu_fit_trimmed_surface,)
_menus = ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs_unwrap")


def register():
    registration.register(classes, _menus, menu_func)


def unregister():
    registration.unregister(classes, _menus, menu_func)
