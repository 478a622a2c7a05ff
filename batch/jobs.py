"""One batch input at a time: a mesh file solved from its arrays, or every mesh object of a
.blend solved on its Blender mesh; reports filled, outputs written on success only."""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ..bridge import meshio
from ..solvers.errors import ConstraintInputError, UnwrapError
from . import files
from .baselines import xatlas_baseline
from .report import ObjectReport, fail, fill
from .surface import fit_input, write_outputs

BASELINE_UV_NAME = "xatlas_baseline"


def process_mesh_file(path: Path, out_dir: Path, settings, args) -> ObjectReport:
    """Unwrap (or --enforce) one .obj/.ply/.off; writes DIR/NAME.obj (and .xatlas.obj) on
    success only."""
    name = path.stem
    report = ObjectReport(name=name, method=settings.method)
    try:
        poly = meshio.read_mesh(path)
    except UnwrapError as exc:
        report.error = str(exc)
        return report
    uv = None
    if args.enforce:
        report.method = "ENFORCE"
        uv = files.file_uvs(path, poly, report)
        if uv is None:
            return report
    t0 = time.perf_counter()
    try:
        constraints = file_constraints(len(poly.V), len(poly.face_sizes), args)
        arrays = _file_arrays(name, poly, uv, args.seams == "auto")
        solution = _solve(arrays, settings, args, constraints, None, name)
        fitted = fit_input(arrays, constraints, None, args)
    except UnwrapError as exc:
        fail(report, exc)
        return report
    baseline_uv, baseline_s = _fill(report, solution, arrays, args)
    from ..pipeline import written_uv
    corner_uv = written_uv(solution, arrays.uv)
    report.time_s = time.perf_counter() - t0 - baseline_s
    files.write_mesh_outputs(out_dir, name, poly, settings.method, corner_uv, baseline_uv)
    if fitted is not None:
        write_outputs(out_dir, name, poly.V, poly.face_sizes, poly.corner_verts, fitted, report)
    return report


def _file_arrays(name: str, poly: meshio.PolyMesh, uv, seams_auto: bool):
    """The arrays of a mesh file: built from its polygons, or through a Blender mesh for
    ``--seams auto`` and polygons with more than four corners (``batch.blender``)."""
    from ..bridge.arrays import needs_blender, polygon_arrays
    if seams_auto or needs_blender(poly.face_sizes):
        from .blender import mesh_arrays
        return mesh_arrays(name, poly, uv, seams_auto)
    return polygon_arrays(poly.V, poly.face_sizes, poly.corner_verts, uv)


def progress_printer(name: str, quiet: bool = False, stream=None):
    """The ``unwrap`` progress callback of the batch: one line per island on stderr, the
    object's name, the island and the seconds since this object started; None when quiet."""
    if quiet:
        return None
    import sys
    t0 = time.perf_counter()

    def show(done: int, total: int, phase: str) -> bool:
        if phase.startswith("solving island"):
            print(f"{name}: {phase}, {time.perf_counter() - t0:.2f} s elapsed",
                  file=stream or sys.stderr, flush=True)
        return False
    return show


def _solve(arrays, settings, args, constraints, mesh, name: str = ""):
    """``unwrap.solve_arrays`` or, with --enforce, ``enforce.enforce_arrays`` on all faces
    (constraints None: the ones stored on ``mesh``); unwraps print their islands' progress
    on stderr unless --quiet."""
    face_mask = np.ones(len(arrays.face_sizes), dtype=bool)
    if args.enforce:
        from ..enforce import EnforceSettings, enforce_arrays
        return enforce_arrays(arrays, EnforceSettings(steps=args.steps), face_mask,
                              constraints, mesh)
    from ..unwrap import solve_arrays
    return solve_arrays(arrays, settings, face_mask, constraints, mesh,
                        progress_printer(name, getattr(args, "quiet", False)))


def _fill(report: ObjectReport, solution, arrays, args):
    """Fill the report of a solved object and run the baseline; returns the baseline's
    corner UVs (L,2) or None, and the seconds it took (our time excludes them)."""
    fill(report, solution, args.enforce)
    if args.baseline != "xatlas":
        return None, 0.0
    t0 = time.perf_counter()
    try:
        baseline_uv, report.baseline = xatlas_baseline(arrays, solution)
    except UnwrapError as exc:
        baseline_uv = None
        report.baseline = {"method": "xatlas", "time_s": None, "metrics": None,
                           "error": str(exc)}
    return baseline_uv, time.perf_counter() - t0


def file_constraints(n_vertices: int, n_faces: int, args) -> list | None:
    """The --constraints file's constraints for a mesh of these counts, or None without the
    option.

    Raises ConstraintInputError when the file does not fit the mesh (an index out of range,
    an angle between constraints that are not lines).
    """
    if args.constraints_doc is None:
        return None
    from ..constraints.io import parse_constraints
    try:
        return parse_constraints(args.constraints_doc, n_vertices, n_faces)
    except UnwrapError as exc:
        raise ConstraintInputError(f"--constraints {args.constraints}: {exc}",
                                   getattr(exc, "names", ())) from exc


# ----------------------------------------------------------------------------- .blend files
def process_blend(path: Path, out_dir: Path, settings, args) -> list[ObjectReport]:
    """Unwrap every mesh object of a .blend; saves DIR/NAME.blend when any object succeeded."""
    from ..bridge import constraint_storage
    # Stored constraints live in a PropertyGroup on the Mesh: headless (bpy as a module, the
    # add-on not enabled) it must be registered for this file, or they would be silently
    # ignored; unregistered again afterwards so the caller's Blender is left as it was.
    if constraint_storage.is_registered():
        return _process_blend(path, out_dir, settings, args)
    constraint_storage.register()
    try:
        return _process_blend(path, out_dir, settings, args)
    finally:
        constraint_storage.unregister()


def _process_blend(path: Path, out_dir: Path, settings, args) -> list[ObjectReport]:
    import bpy
    try:
        # use_scripts=False whatever the preferences say: a .blend from anywhere must not
        # run its registered text blocks or Python drivers (--trust-scripts allows them)
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False,
                                 use_scripts=bool(getattr(args, "trust_scripts", False)))
    except RuntimeError as exc:
        # Blender reports an unreadable file as RuntimeError("Error: ... ").
        msg = str(exc).strip().replace("Error: ", "", 1)
        return [ObjectReport(name=path.stem, method=settings.method,
                             error=f"{path}: cannot open .blend: {msg}")]
    objects = sorted((o for o in bpy.data.objects if o.type == "MESH"), key=lambda o: o.name)
    if not objects:
        return [ObjectReport(name=path.stem, method=settings.method,
                             error=f"{path}: the file has no mesh objects")]
    reports = []
    done_meshes: dict[str, str] = {}
    for obj in objects:
        report = ObjectReport(name=obj.name, method=settings.method)
        if obj.data.name in done_meshes:
            # Linked duplicates share one mesh: it is unwrapped once, reported per object.
            first = next(r for r in reports if r.name == done_meshes[obj.data.name])
            reports.append(dataclasses.replace(first, name=obj.name, layout=None))
            continue
        done_meshes[obj.data.name] = obj.name
        unwrap_object(obj, settings, args, report, out_dir, path.stem)
        reports.append(report)
    if any(r.error is None for r in reports):
        bpy.ops.wm.save_as_mainfile(filepath=str((out_dir / f"{path.stem}.blend").resolve()),
                                    copy=True, compress=True)
    return reports


def _file_name(name: str) -> str:
    """An object's name as one plain file name: separators, drive colons and leading dots
    replaced, so a name from a .blend cannot leave the output folder."""
    import re
    plain = re.sub(r"[\\/:\x00-\x1f]", "_", name).lstrip(".")
    return plain or "_"


def unwrap_object(obj, settings, args, report: ObjectReport, out_dir: Path,
                  stem: str) -> None:
    """Solve and write the UVs of one mesh object of a .blend (all faces), the baseline's
    into the UV map ``xatlas_baseline``; fills ``report``. Nothing is written to the mesh
    when the object failed. Surface outputs (--fit-surface) go into ``out_dir`` (the
    input's staging folder) as STEM.OBJECT.*, the object's name made a plain file name."""
    from ..bridge import mesh_data
    from ..pipeline import write_solution
    from .blender import auto_seams, write_named_uv_map
    mesh = obj.data
    if args.enforce:
        report.method = "ENFORCE"
    t0 = time.perf_counter()
    try:
        constraints = file_constraints(len(mesh.vertices), len(mesh.polygons), args)
        if args.seams == "auto":
            auto_seams(obj)
        arrays = mesh_data.read_mesh(mesh)
        # constraints=None: the ones stored on the mesh
        solution = _solve(arrays, settings, args, constraints, mesh, obj.name)
        fitted = fit_input(arrays, constraints, mesh, args)
    except UnwrapError as exc:
        fail(report, exc)
        return
    baseline_uv, baseline_s = _fill(report, solution, arrays, args)
    write_solution(mesh, solution)
    if fitted is not None:
        write_outputs(out_dir, f"{stem}.{_file_name(obj.name)}", arrays.positions,
                      arrays.face_sizes,
                      arrays.corner_verts, fitted, report)
    report.time_s = time.perf_counter() - t0 - baseline_s
    if baseline_uv is not None:
        write_named_uv_map(mesh, BASELINE_UV_NAME, baseline_uv)
