"""The Enforce Constraints operator (``uv.cu_enforce``): constraints on the current layout."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, IntProperty

from . import registration
from .unwrap import finish_report, solve_in_object_mode
from .. import compat
from ..solvers.errors import UnwrapError


def format_enforce_report(n_islands: int, time_s: float, before: dict, after: dict) -> str:
    """'2 islands enforced, 0.123 s, conformal mean 1.0312 -> 1.0425, flips 0 -> 0'."""
    return (f"{n_islands} island{'s' if n_islands != 1 else ''} enforced, {time_s:.3f} s, "
            f"conformal mean {before['conformal_mean']:.4f} -> {after['conformal_mean']:.4f}, "
            f"flips {before['flipped']} -> {after['flipped']}")


def enforce_objects(objects, settings):
    """Solve every edited object with selected faces; ``(solutions, errors)``, writes
    nothing (errors are ``"object: message"``)."""
    from ..enforce import solve_mesh
    solutions, errors = [], []
    for ob in objects:
        if not compat.selected_faces(ob.data).any():
            continue
        try:
            solutions.append((ob, solve_mesh(ob.data, settings)))
        except UnwrapError as err:
            errors.append(f"{ob.name}: {err}")
    return solutions, errors


class UV_OT_cu_enforce(bpy.types.Operator):
    """Enforce the marked constraints on the current UVs of the selected islands, the rest following by ARAP"""
    bl_idname = "uv.cu_enforce"
    bl_label = "Enforce Constraints"
    bl_options = {'REGISTER', 'UNDO'}

    steps: IntProperty(name="Steps", default=1, min=1, soft_max=20,
                       description="Gradual steps of the curve flow and shape fits; more "
                                   "steps let the island follow large changes smoothly")
    use_pins: BoolProperty(name="Use Pins", default=True,
                           description="Pinned UVs stay where they are")

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def execute(self, context):
        import time
        from ..enforce import EnforceSettings, write_solution
        t0 = time.perf_counter()
        settings = EnforceSettings(steps=self.steps, use_pins=self.use_pins)
        solutions = solve_in_object_mode(
            self, context, lambda objects: enforce_objects(objects, settings), write_solution,
            "no faces selected: select the islands to enforce on")
        if solutions is None:
            return {'CANCELLED'}
        n = sum(len(s.islands) for _, s in solutions)
        weights = [sum(isl.area3d for isl in s.islands) for _, s in solutions]
        mean = {}
        for key in ("metrics_before", "metrics"):
            mean[key] = {
                "conformal_mean": sum(w * getattr(s, key)["conformal_mean"]
                                      for w, (_, s) in zip(weights, solutions)) / sum(weights),
                "flipped": sum(int(getattr(s, key)["flipped"]) for _, s in solutions)}
        return finish_report(self, context, solutions,
                             format_enforce_report(n, time.perf_counter() - t0,
                                                   mean["metrics_before"], mean["metrics"]))


def menu_func(self, context):
    self.layout.operator(UV_OT_cu_enforce.bl_idname)


classes = (UV_OT_cu_enforce,)
_menus = ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs")


def register():
    registration.register(classes, _menus, menu_func)


def unregister():
    registration.unregister(classes, _menus, menu_func)
