"""The Constrained Unwrap operator (``uv.constrained_unwrap``)."""
from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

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
# PACK at a set texel density (Blender's packer): the operator's and the sidebar's
PACK_DENSITY_OPTIONS = ("texel_density", "texture_size")


def method_items():
    return [(key, info.label, info.description) for key, info in METHODS.items()]


def format_report(n_islands: int, time_s: float, conformal_mean: float, flipped: int) -> str:
    return (f"{n_islands} island{'s' if n_islands != 1 else ''}, {time_s:.3f} s, conformal "
            f"mean {conformal_mean:.4f}, flips {flipped}")


def per_object(objects, work):
    """(solutions, errors) of ``work(ob)`` on every object with selected faces: each
    object's UnwrapError is collected with its name, so one refusal writes nothing
    (`solve_in_object_mode`'s ``solve`` for the preset and texel operators)."""
    solutions, errors = [], []
    for ob in objects:
        if not compat.selected_faces(ob.data).any():
            continue
        try:
            solutions.append((ob, work(ob)))
        except UnwrapError as err:
            errors.append(f"{ob.name}: {err}")
    return solutions, errors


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


# Scripts (and tests) may watch a running unwrap: each listener is called as
# ``listener(fraction, text)`` at every step (before each island's solve, placement and the
# check); one returning True cancels it there, before anything is written.
progress_listeners: list = []


class Progress:
    """Blender's progress for one unwrap: the window manager's progress indicator (0..1000)
    and the status bar naming the object, island and phase; ``__call__`` also asks the
    listeners whether to cancel."""

    def __init__(self, context):
        self.wm, self.workspace = context.window_manager, getattr(context, "workspace", None)
        if self.wm is not None:
            self.wm.progress_begin(0, 1000)

    def __call__(self, fraction: float, text: str) -> bool:
        if self.wm is not None:
            self.wm.progress_update(int(1000 * min(max(fraction, 0.0), 1.0)))
        if self.workspace is not None:
            self.workspace.status_text_set(f"Constrained Unwrap {100 * fraction:.0f}%: {text}"
                                           " (Esc to cancel)")
        return any([listener(fraction, text) for listener in list(progress_listeners)])

    def end(self) -> None:
        if self.wm is not None:
            self.wm.progress_end()
        if self.workspace is not None:
            self.workspace.status_text_set(None)


def _object_progress(progress, k: int, n: int, ob):
    """The per-island callback of object k of n for ``unwrap.solve_mesh``."""
    if progress is None:
        return None
    return lambda done, total, phase: progress((k + done / total) / n, f"{ob.name}: {phase}")


def _seams(mesh) -> np.ndarray:
    flags = np.zeros(len(mesh.edges), dtype=bool)
    mesh.edges.foreach_get("use_seam", flags)
    return flags


def add_auto_seams(objects) -> dict:
    """Seams from Smart UV Project on the closed, seamless parts of the objects' meshes
    (``batch.blender.auto_seams``, Object Mode); returns {object: its seams before} for the
    objects that got seams, for ``restore_seams``."""
    from ..batch.blender import auto_seams
    saved = {}
    for ob in objects:
        before = _seams(ob.data)
        if auto_seams(ob):
            saved[ob] = before
    return saved


def restore_seams(saved: dict) -> None:
    for ob, flags in saved.items():
        ob.data.edges.foreach_set("use_seam", flags)


def with_auto_seams(objects, enabled: bool, solve):
    """``solve()`` -> (solutions, errors), after adding automatic seams when ``enabled``; the
    seams are taken back when anything failed or was cancelled (nothing is written then), and
    named in the solutions' warnings when kept."""
    saved = add_auto_seams(objects) if enabled else {}
    try:
        solutions, errors = solve()
    except BaseException:
        restore_seams(saved)
        raise
    if errors or not solutions:
        restore_seams(saved)
    _note_seams(solutions, saved)
    return solutions, errors


def _note_seams(solutions, saved: dict) -> None:
    """Name the kept automatic seams in the solutions' warnings."""
    for ob, solution in solutions:
        if ob in saved:
            added = int((_seams(ob.data) & ~saved[ob]).sum())
            solution.warnings.append(f"{ob.name}: automatic seams: {added} seam edges added "
                                     "on closed parts (Smart UV Project)")


def unwrap_objects(objects, settings, progress=None):
    """Solve every object, return ``(solutions, errors)``; writes nothing.

    Objects without selected faces are skipped (as Blender's own unwrap does). ``errors`` is a
    list of ``"object: message"`` strings. ``progress(fraction, text) -> bool`` is called
    between islands; True raises ``unwrap.UnwrapCancelled`` (nothing solved is kept).
    """
    from ..unwrap import UnwrapCancelled, solve_mesh
    solutions, errors = [], []
    chosen = [ob for ob in objects if compat.selected_faces(ob.data).any()]
    for k, ob in enumerate(chosen):
        try:
            solutions.append((ob, solve_mesh(ob.data, settings,
                                             progress=_object_progress(progress, k,
                                                                       len(chosen), ob))))
        except UnwrapCancelled:
            raise
        except UnwrapError as err:
            errors.append(f"{ob.name}: {err}")
    return solutions, errors


def unwrap_properties() -> dict:
    """The unwrap settings as Blender properties: the operator's options and the scene's
    sidebar settings are the same (one definition for both)."""
    return {
        "method": EnumProperty(name="Method", items=method_items(),
                               description="Parameterization method"),
        "placement": EnumProperty(name="Placement", items=PLACEMENT_ITEMS, default="PACK",
                                  description="Where the unwrapped islands go"),
        "margin": FloatProperty(name="Margin", default=0.001, min=0.0, max=0.2, precision=4,
                                description="Space between packed islands, in UV units"),
        "use_pins": BoolProperty(name="Use Pins", default=True,
                                 description="Pinned UVs stay fixed and shape the unwrap"),
        "auto_seams": BoolProperty(name="Automatic Seams", default=False,
                                   description="Closed parts without any seam get seams from "
                                               "Smart UV Project first (as the batch's --seams "
                                               "auto); they are kept only when the unwrap "
                                               "succeeds"),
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
        "texel_density": FloatProperty(name="Texel Density", default=0.0, soft_min=0.0,
                                       soft_max=8192.0, max=1e9,
                                       description="Blender's packer: every island at this "
                                                   "density, pixels per 3D unit, packed "
                                                   "without rescaling (0: fit the 0-1 square)"),
        "texture_size": IntProperty(name="Texture Size", default=1024, min=1, soft_max=16384,
                                    description="Width (= height) of the texture in pixels, "
                                                "for Texel Density"),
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
        layout.prop(settings, "texel_density")
        if settings.texel_density > 0:
            layout.prop(settings, "texture_size")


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
        layout.prop(self, "auto_seams")

    def _settings(self):
        """UnwrapSettings of the options; TexelDensityError for a negative Texel Density
        (0 is off), before anything is solved or written."""
        from ..unwrap import UnwrapSettings
        if self.placement == 'PACK' and self.packer == 'BLENDER' and self.texel_density != 0:
            from ..texel import check_density
            check_density(self.texel_density, self.texture_size)
        return UnwrapSettings(method=self.method, placement=self.placement,
                              margin=self.margin, use_pins=self.use_pins)

    def execute(self, context):
        import time
        from ..unwrap import UnwrapCancelled, write_solution
        t0 = time.perf_counter()
        try:
            settings = self._settings()
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            _store_report(context, f"Error: {err}")
            return {'CANCELLED'}
        progress = Progress(context)
        try:
            solutions = solve_in_object_mode(
                self, context,
                lambda objects: with_auto_seams(objects, self.auto_seams,
                                                lambda: unwrap_objects(objects, settings,
                                                                       progress)),
                write_solution, "no faces selected: select the faces to unwrap")
        except UnwrapCancelled as err:
            return self._cancelled(context, str(err))
        finally:
            progress.end()
        if solutions is None:
            return {'CANCELLED'}
        return self._finish(context, solutions, time.perf_counter() - t0)

    def invoke(self, context, event):
        """Interactive runs go step by step from a timer so that Esc can stop them between
        islands; without a window (background, scripts) the unwrap runs in one go."""
        if context.window is None or bpy.app.background:
            return self.execute(context)
        import time
        try:
            self._job = ModalUnwrap(context, self._settings(), self.auto_seams)
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            _store_report(context, f"Error: {err}")
            return {'CANCELLED'}
        self._t0 = time.perf_counter()
        self._progress = Progress(context)
        self._progress(*(self._job.upcoming() or (1.0, "writing")))
        self._timer = context.window_manager.event_timer_add(0.01, window=context.window)
        context.window_manager.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        import time
        if event.type == 'ESC':
            self._end_modal(context)
            self._job.close()
            return self._cancelled(context, "cancelled: UVs left unchanged")
        if event.type in _NAVIGATION:
            return {'PASS_THROUGH'}
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'}
        try:
            step = self._job.step()
            if step is not None and self._progress(*step):      # a listener cancelled
                self._end_modal(context)
                self._job.close()
                return self._cancelled(context, f"cancelled before {step[1]}: UVs left "
                                                "unchanged")
            if step is not None:
                return {'RUNNING_MODAL'}
            solutions = self._job.write(self, context)
        except UnwrapError as err:
            self._end_modal(context)
            self._job.close()
            self.report({'ERROR'}, str(err))
            _store_report(context, f"Error: {err}")
            return {'CANCELLED'}
        self._end_modal(context)
        if solutions is None:
            return {'CANCELLED'}
        return self._finish(context, solutions, time.perf_counter() - self._t0)

    def _end_modal(self, context):
        context.window_manager.event_timer_remove(self._timer)
        self._progress.end()

    def _cancelled(self, context, message: str):
        self.report({'WARNING'}, message)
        _store_report(context, message)
        return {'CANCELLED'}

    def _finish(self, context, solutions, time_s: float):
        """Blender's packer (PACK with packer BLENDER) on the written islands, measured again
        on the UVs it leaves (``pack.pack_with_blender``), then the report."""
        if self.placement == 'PACK' and self.packer == 'BLENDER':
            from .pack import pack_with_blender
            options = {key: getattr(self, key) for key in BLENDER_PACK_OPTIONS}
            density = ((self.texel_density, self.texture_size) if self.texel_density > 0
                       else None)
            pack_with_blender(context, solutions, dict(options, margin=self.margin), density)
        n_islands = sum(len(s.islands) for _, s in solutions)
        weights = [sum(isl.area3d for isl in s.islands) for _, s in solutions]
        conformal = sum(w * s.metrics["conformal_mean"] for w, (_, s) in zip(weights, solutions))
        conformal /= sum(weights)
        flipped = sum(s.metrics["flipped"] for _, s in solutions)
        return finish_report(self, context, solutions,
                             format_report(n_islands, time_s, conformal, flipped))


# events the interactive unwrap lets through to the editor: looking around while it runs
_NAVIGATION = {'MIDDLEMOUSE', 'WHEELUPMOUSE', 'WHEELDOWNMOUSE', 'TRACKPADPAN', 'TRACKPADZOOM'}


class ModalUnwrap:
    """The objects' unwraps as ``unwrap.solve_steps`` generators, advanced one step (one
    island, placement or the check) at a time; nothing is written until ``write``, so closing
    the job at any step leaves every UV map as it was."""

    def __init__(self, context, settings, auto_seams: bool = False):
        from ..bridge import mesh_data
        from ..unwrap import _check_settings, solve_steps
        _check_settings(settings)
        objects = compat.objects_in_edit_mode(context)
        bpy.ops.object.mode_set(mode='OBJECT')
        self.steps, self.saved_seams = [], {}
        try:
            chosen = [ob for ob in objects if compat.selected_faces(ob.data).any()]
            if not chosen:
                raise UnwrapError("no faces selected: select the faces to unwrap")
            self.saved_seams = add_auto_seams(chosen) if auto_seams else {}
            # read (and split into islands) in Object Mode, where the mesh data is current
            self.steps = [(ob, solve_steps(mesh_data.read_mesh(ob.data), settings, None,
                                           None, ob.data)) for ob in chosen]
            self.pending = [self._advance(k) for k in range(len(self.steps))]
        except BaseException:
            restore_seams(self.saved_seams)
            raise
        finally:
            bpy.ops.object.mode_set(mode='EDIT')
        self.k, self.solutions = 0, []

    def _advance(self, k: int):
        """The next (done, total, phase) of object k, or its MeshSolution when it is solved;
        a solver error names the object."""
        ob, gen = self.steps[k]
        try:
            return next(gen)
        except StopIteration as stop:
            return stop.value
        except UnwrapError as err:
            raise type(err)(f"{ob.name}: {err}") from err

    def _collect(self) -> None:
        """Move the objects whose generators have finished to ``solutions``."""
        while self.k < len(self.steps) and not isinstance(self.pending[self.k], tuple):
            self.solutions.append((self.steps[self.k][0], self.pending[self.k]))
            self.k += 1

    def upcoming(self):
        """(fraction, text) of the step the next ``step`` runs; None when all are solved."""
        self._collect()
        if self.k == len(self.steps):
            return None
        done, total, phase = self.pending[self.k]
        return ((self.k + done / total) / len(self.steps),
                f"{self.steps[self.k][0].name}: {phase}")

    def step(self):
        """Run one step (an island's solve, a placement or a check); returns ``upcoming()``."""
        self._collect()
        if self.k < len(self.steps):
            self.pending[self.k] = self._advance(self.k)
        return self.upcoming()

    def write(self, op, context):
        """Write every solution (Object Mode, back to Edit Mode); the automatic seams, added
        when the job started, are kept and named in the warnings."""
        from ..unwrap import write_solution
        saved, self.saved_seams = self.saved_seams, {}
        return solve_in_object_mode(op, context, lambda objects: self._with_seam_notes(saved),
                                    write_solution, "no faces selected")

    def _with_seam_notes(self, saved: dict):
        _note_seams(self.solutions, saved)
        return self.solutions, []

    def close(self) -> None:
        """Abandon the job (Esc, an error): generators closed, automatic seams taken back
        (the mesh is in Edit Mode: seams are restored through Object Mode)."""
        for _, gen in self.steps:
            gen.close()
        if self.saved_seams:
            bpy.ops.object.mode_set(mode='OBJECT')
            try:
                restore_seams(self.saved_seams)
            finally:
                bpy.ops.object.mode_set(mode='EDIT')
            self.saved_seams = {}


def menu_func(self, context):
    self.layout.separator()
    self.layout.operator(UV_OT_constrained_unwrap.bl_idname)


classes = (UV_OT_constrained_unwrap,)
_menus = ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs_unwrap")


def register():
    registration.register(classes, _menus, menu_func)


def unregister():
    registration.unregister(classes, _menus, menu_func)
