"""The Constrained Unwrap operator (``uv.constrained_unwrap``)."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty

from . import registration
from .. import compat
from ..pipeline import residual_summary as format_residuals  # noqa: F401 (handles)
from ..solvers.errors import UnwrapError
from ..solvers.methods import METHODS

PLACEMENT_ITEMS = [
    ("PACK", "Pack", "Pack all islands into the 0-1 square at equal texel density"),
    ("IN_PLACE", "In Place", "Fit each island onto its previous UVs (no move, rotation or "
                             "rescale)"),
]


PACKER_ITEMS = [
    ("BLENDER", "Blender", "Blender's packer (Pack Islands) with the options below; islands "
                           "with locked directions are not turned"),
    ("SHELF", "Shelf", "The add-on's own shelf packer (the same as the batch and Python API)"),
]
SHAPE_ITEMS = [
    ("CONCAVE", "Exact Shape (Concave)", "Uses exact geometry"),
    ("CONVEX", "Boundary Shape (Convex)", "Uses convex hull"),
    ("AABB", "Bounding Box", "Uses bounding boxes"),
]
ROTATE_ITEMS = [
    ("ANY", "Any", "Any angle is allowed for rotation"),
    ("CARDINAL", "Cardinal", "Only 90 degree rotations are allowed"),
    ("AXIS_ALIGNED", "Axis-aligned", "Rotated to a minimal rectangle, either vertical or "
                                     "horizontal"),
]
MARGIN_ITEMS = [
    ("SCALED", "Scaled", "Use scale of existing UVs to multiply margin"),
    ("ADD", "Add", "Just add the margin, ignoring any UV scale"),
    ("FRACTION", "Fraction", "Specify a precise fraction of final UV output"),
]
# the packing options passed on to bpy.ops.uv.pack_islands (the property names are its own)
BLENDER_PACK_OPTIONS = ("shape_method", "rotate", "rotate_method", "margin_method")


def method_items():
    return [(key, info.label, info.description) for key, info in METHODS.items()]


def format_report(n_islands: int, time_s: float, conformal_mean: float, flipped: int) -> str:
    return (f"{n_islands} island{'s' if n_islands != 1 else ''}, {time_s:.3f} s, conformal "
            f"mean {conformal_mean:.4f}, flips {flipped}")


def solve_in_object_mode(op, context, solve, write_solution, nothing_selected: str):
    """Run `solve(objects)` -> (solutions, errors) on the Edit-Mode objects from Object Mode
    (leaving Edit Mode writes the edit meshes to their Mesh data; UVs written there are picked
    up again when Edit Mode is re-entered) and write every solution only when no object
    failed. Returns the [(object, solution)] list, or None after reporting the error (nothing
    written). Shared by Constrained Unwrap and Enforce Constraints."""
    objects = compat.objects_in_edit_mode(context)
    bpy.ops.object.mode_set(mode='OBJECT')
    try:
        solutions, errors = solve(objects)
        if not errors and not solutions:
            errors.append(nothing_selected)
        if errors:
            more = f" (and {len(errors) - 1} more objects)" if len(errors) > 1 else ""
            message = errors[0] + more
            op.report({'ERROR'}, message)
            _store_report(context, "Error: " + message)
            return None
        for ob, solution in solutions:
            write_solution(ob.data, solution)
    finally:
        bpy.ops.object.mode_set(mode='EDIT')
    return solutions


def _joined(items: list[str], limit: int = 3) -> str:
    return "; ".join(items[:limit]) + (f" (+{len(items) - limit} more)"
                                       if len(items) > limit else "")


def finish_report(op, context, solutions, text: str) -> set:
    """Report the result: a WARNING naming what is wrong when any object is degraded (flips,
    spill, a constraint out of tolerance, measured on the written UVs), the solvers' warnings,
    then `text` with the residuals; store status and text for the sidebar."""
    residuals = [r for _, s in solutions for r in s.residuals]
    problems = [f"{ob.name}: {p}" if len(solutions) > 1 else p
                for ob, s in solutions for p in getattr(s, "problems", ())]
    status = "degraded" if problems else "ok"
    text = f"{status}: " + text + format_residuals(residuals)
    if problems:
        op.report({'WARNING'}, "Degraded: " + _joined(problems))
    warnings = [w for _, s in solutions for w in s.warnings]
    if warnings:
        op.report({'WARNING'}, _joined(warnings))
    from ..solvers.info import joined_backends
    backend = joined_backends(isl.info for _, s in solutions for isl in s.islands)
    if backend:
        op.report({'INFO'}, f"sparse solver: {backend}")
    op.report({'INFO'}, text)
    _store_report(context, text, residuals, status, problems, backend)
    return {'FINISHED'}


def _store_report(context, text: str, residuals: list[dict] | None = None,
                  status: str = "failed", problems: list[str] | None = None,
                  backend: str = "") -> None:
    props = getattr(context.scene, "constrained_unwrap", None)
    if props is not None:
        props.last_report = text
        props.last_backend = backend
        props.last_status = status
        props.last_problems = "\n".join(problems or ())
        props.last_residuals.clear()
        for r in residuals or ():
            item = props.last_residuals.add()
            item.name, item.type = r["name"], r["type"]
            item.residual, item.satisfied = r["residual"], r["satisfied"]


def unwrap_objects(objects, settings):
    """Solve every object, return ``(solutions, errors)``; writes nothing.

    Objects without selected faces are skipped (as Blender's own unwrap does). ``errors`` is a
    list of ``"object: message"`` strings.
    """
    from ..unwrap import solve_mesh
    solutions, errors = [], []
    for ob in objects:
        if not compat.selected_faces(ob.data).any():
            continue
        try:
            solutions.append((ob, solve_mesh(ob.data, settings)))
        except UnwrapError as err:
            errors.append(f"{ob.name}: {err}")
    return solutions, errors


def unwrap_properties() -> dict:
    """The unwrap settings as Blender properties: the operator's options and the scene's
    sidebar settings are the same four (one definition for both)."""
    return {
        "method": EnumProperty(name="Method", items=method_items(),
                               description="Parameterization method"),
        "placement": EnumProperty(name="Placement", items=PLACEMENT_ITEMS, default="PACK",
                                  description="Where the unwrapped islands go"),
        "margin": FloatProperty(name="Margin", default=0.001, min=0.0, max=0.2, precision=4,
                                description="Space between packed islands, in UV units"),
        "use_pins": BoolProperty(name="Use Pins", default=True,
                                 description="Pinned UVs stay fixed and shape the unwrap"),
        "packer": EnumProperty(name="Packer", items=PACKER_ITEMS, default="BLENDER",
                               description="Which packer places the islands (PACK)"),
        "shape_method": EnumProperty(name="Shape Method", items=SHAPE_ITEMS,
                                     default="CONCAVE"),
        "rotate": BoolProperty(name="Rotate", default=True,
                               description="Rotate islands to pack them better (islands "
                                           "with locked directions are never turned)"),
        "rotate_method": EnumProperty(name="Rotation Method", items=ROTATE_ITEMS,
                                      default="ANY"),
        "margin_method": EnumProperty(name="Margin Method", items=MARGIN_ITEMS,
                                      default="SCALED"),
    }


def draw_packer(layout, settings) -> None:
    """The packer choice and, for Blender's, its options (operator and sidebar)."""
    layout.prop(settings, "packer")
    if settings.packer == 'BLENDER':
        layout.prop(settings, "shape_method")
        layout.prop(settings, "rotate")
        if settings.rotate:
            layout.prop(settings, "rotate_method")
        layout.prop(settings, "margin_method")


class UV_OT_constrained_unwrap(bpy.types.Operator):
    """Unwrap the selected faces with the constrained unwrapper, respecting seams and pins"""
    bl_idname = "uv.constrained_unwrap"
    bl_label = "Constrained Unwrap"
    bl_options = {'REGISTER', 'UNDO'}
    __annotations__ = unwrap_properties()

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "method")
        layout.prop(self, "placement")
        if self.placement == 'PACK':
            layout.prop(self, "margin")
            draw_packer(layout, self)
        layout.prop(self, "use_pins")

    def execute(self, context):
        import time
        from ..unwrap import UnwrapSettings, write_solution
        t0 = time.perf_counter()
        settings = UnwrapSettings(method=self.method, placement=self.placement,
                                  margin=self.margin, use_pins=self.use_pins)
        solutions = solve_in_object_mode(
            self, context, lambda objects: unwrap_objects(objects, settings), write_solution,
            "no faces selected: select the faces to unwrap")
        if solutions is None:
            return {'CANCELLED'}
        if self.placement == 'PACK' and self.packer == 'BLENDER':
            from .pack import pack_with_blender
            options = {key: getattr(self, key) for key in BLENDER_PACK_OPTIONS}
            pack_with_blender(context, solutions, dict(options, margin=self.margin))
        n_islands = sum(len(s.islands) for _, s in solutions)
        weights = [sum(isl.area3d for isl in s.islands) for _, s in solutions]
        conformal = sum(w * s.metrics["conformal_mean"] for w, (_, s) in zip(weights, solutions))
        conformal /= sum(weights)
        flipped = sum(s.metrics["flipped"] for _, s in solutions)
        return finish_report(self, context, solutions,
                             format_report(n_islands, time.perf_counter() - t0, conformal,
                                           flipped))


def menu_func(self, context):
    self.layout.separator()
    self.layout.operator(UV_OT_constrained_unwrap.bl_idname)


classes = (UV_OT_constrained_unwrap,)
_menus = ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs_unwrap")


def register():
    registration.register(classes, _menus, menu_func)


def unregister():
    registration.unregister(classes, _menus, menu_func)
