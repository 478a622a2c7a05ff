"""``--fit-surface``: a trimmed B-spline surface per input (paper ch. 8.4), next to its UVs.

For an input NAME the batch writes DIR/NAME.surface.obj (the preview mesh: the input's
vertices in the input's order, those of the patch moved onto the fitted surface, and its
faces, with the surface parameters as UVs), DIR/NAME.igs and, when OpenCascade
(``cadquery-ocp``) imports, DIR/NAME.step; the object's JSON entry gains ``surface``. The
rectangle comes from ``--constraints`` or the constraints stored on a .blend's mesh.
"""
from __future__ import annotations

import argparse

import numpy as np


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The surface options of the batch parser."""
    from ..solvers.bspline import DEFAULT_DEGREE, DEFAULT_SMOOTHING, DEFAULT_TOLERANCE
    p.add_argument("--fit-surface", action="store_true",
                   help="also fit a trimmed B-spline surface to each input (one patch with a "
                        "rectangle constraint) and write NAME.surface.obj, NAME.igs (and "
                        "NAME.step with cadquery-ocp installed)")
    p.add_argument("--degree", type=int, default=None, metavar="D",
                   help=f"with --fit-surface: degree >= 1 (default {DEFAULT_DEGREE})")
    p.add_argument("--control-grid", type=int, nargs=2, default=None, metavar=("NU", "NV"),
                   help="with --fit-surface: control points along U and V (default: the "
                        "smallest grid that reaches --tolerance)")
    p.add_argument("--smoothing", type=float, default=None, metavar="W",
                   help=f"with --fit-surface: thin-plate weight >= 0 (default "
                        f"{DEFAULT_SMOOTHING:g})")
    p.add_argument("--tolerance", type=float, default=None, metavar="T",
                   help=f"with --fit-surface: max deviation / bounding-box diagonal the "
                        f"automatic grid aims at (default {DEFAULT_TOLERANCE:g})")


def check_arguments(args, parser: argparse.ArgumentParser) -> None:
    """parser.error for surface options without --fit-surface or out of range; sets
    ``args.surface_settings`` (a `surface.SurfaceSettings` or None)."""
    from ..surface import SurfaceSettings
    given = [f"--{k.replace('_', '-')}" for k in ("degree", "control_grid", "smoothing",
                                                  "tolerance") if getattr(args, k) is not None]
    args.surface_settings = None
    if not args.fit_surface:
        if given:
            parser.error(f"{', '.join(given)} apply to --fit-surface only")
        return
    if args.enforce:
        parser.error("--fit-surface unwraps the patch: it does not combine with --enforce")
    s = SurfaceSettings()
    if args.degree is not None:
        if args.degree < 1:
            parser.error(f"--degree must be at least 1, got {args.degree}")
        s.degree = args.degree
    if args.control_grid is not None:
        if min(args.control_grid) < 2:
            parser.error(f"--control-grid needs at least 2 points each way, got "
                         f"{args.control_grid}")
        s.grid = tuple(args.control_grid)
    if args.smoothing is not None:
        if not (np.isfinite(args.smoothing) and args.smoothing >= 0):
            parser.error(f"--smoothing must be a number >= 0, got {args.smoothing}")
        s.smoothing = args.smoothing
    if args.tolerance is not None:
        if not (np.isfinite(args.tolerance) and 0 < args.tolerance < 1):
            parser.error(f"--tolerance must be a number in (0, 1), got {args.tolerance}")
        s.tolerance = args.tolerance
    s.method = args.method
    args.surface_settings = s


def fit_input(arrays, constraints, mesh, args):
    """(PatchFit, island) of one input's faces, or None without --fit-surface. Raises
    UnwrapError (SurfaceFitError, ConstraintError) naming what is wrong; writes nothing."""
    if args.surface_settings is None:
        return None
    from ..surface import fit_arrays
    return fit_arrays(arrays, args.surface_settings, np.ones(len(arrays.face_sizes), bool),
                      constraints, mesh)


def write_outputs(out_dir, name: str, positions, face_sizes, corner_verts, fitted,
                  report) -> None:
    """DIR/NAME.surface.obj, DIR/NAME.igs, DIR/NAME.step (with OpenCascade); fills
    ``report.surface``."""
    from ..bridge import meshio
    from ..bridge.iges import write_iges
    from ..bridge.step import occ_available, write_step_from_iges
    from ..surface import mesh_preview
    pf, island = fitted
    f = pf.fit
    P = mesh_preview(positions, island, pf)
    st = np.zeros((len(positions), 2))
    st[np.asarray(island.vert_index)] = f.st
    meshio.write_obj(out_dir / f"{name}.surface.obj", P, face_sizes, corner_verts,
                     st[np.asarray(corner_verts)],
                     header=f"{name}: trimmed surface preview (vertices on the fitted "
                            "surface; UVs its parameters)")
    write_iges(out_dir / f"{name}.igs", f.surface, f.st[pf.trim], pf.preview[pf.trim], name,
               [(f.st[h], pf.preview[h]) for h in pf.holes])
    if occ_available():
        write_step_from_iges(out_dir / f"{name}.igs", out_dir / f"{name}.step")
    report.surface = pf.summary()
    report.warnings += [w for w in pf.warnings if w not in report.warnings]
