"""Headless batch unwrap: mesh and .blend files in, UVs + JSON report + layout picture out.

Usage::

    python -m constrained_unwrap.batch INPUT... --out DIR [--method arap|lscm|abf]
        [--baseline xatlas] [--seams auto] [--placement pack|in_place] [--margin M]
        [--constraints FILE.json] [--enforce [--steps N]]
    blender -b --python tools/blender_batch.py -- INPUT... --out DIR ...

For every input ``path/NAME.EXT`` (``.obj``, ``.ply``, ``.off`` or ``.blend``; folders are
searched recursively, in sorted order) it writes

- ``DIR/NAME.obj`` for mesh inputs: the input's ``v`` lines in their order, one ``vt`` per face
  corner and ``f v/vt`` lines in the input's face order; or ``DIR/NAME.blend`` for .blend
  inputs, with the UVs in the active UV map of every mesh object;
- ``DIR/NAME.json``: per object ``name, status, problems, warnings, islands, method, time_s,
  metrics, constraints, error`` (and ``baseline`` with ``--baseline xatlas``). ``status`` is
  ``ok`` (written, no flip, every hard constraint within tolerance), ``degraded`` (written;
  ``problems`` lists what is wrong: flips, degenerate triangles, spill, a constraint out of
  tolerance) or ``failed`` (nothing written; ``error`` names the problem). ``constraints``
  lists ``{name, type, residual, satisfied, hard, note}`` per constraint, measured on the UVs
  as written (empty without constraints, null when the object failed). Numbers that are not
  finite are written as null (JSON has no infinity);
- ``DIR/NAME.png``: the UV layout (triangle edges, fill shaded by conformal distortion,
  flipped triangles red).

With ``--baseline xatlas`` xatlas parameterizes the same islands (see :func:`xatlas_baseline`)
and its UVs go to a UV map ``xatlas_baseline`` (.blend) or ``DIR/NAME.xatlas.obj``.

Constraints: ``--constraints FILE.json`` (format in :mod:`constraints.io`) holds vertex and
face indices of the input mesh; the one file applies to every mesh input, and to every mesh
object of a .blend input in place of the constraints stored on its mesh. Without the option,
the constraints stored on a .blend's meshes (marked in Blender) are used. A constraints file
that does not fit an input (bad JSON, unknown type, index out of range, an angle between
non-lines, a chain that is not a path of mesh edges) fails that input with its message.

Enforce (``--enforce``, paper ch. 7): instead of unwrapping, the constraints (stored, or
``--constraints``) are applied to the UVs the input already has (``.obj`` ``vt`` or the
.blend's active UV map): lines and circles by the isometric curve flow, kept shapes and
regions by Procrustes fits, the rest of each island following by ARAP (``enforce``).
Islands without constraints keep their UVs; ``--steps N`` takes N gradual steps. The JSON
then also holds ``before``: the metrics and residuals of the input layout.

One progress line per object (status, worst constraint residual, then its problems and
warnings). Exit status: 0 every object ok; 1 any object failed (its JSON still written, with
``error``; its UVs never written); 2 bad arguments, including a --constraints file that is
missing, unreadable or malformed (nothing is run) or that does not fit an input (an index out
of range, a chain that is not a path of mesh edges: that input fails, the others run); 3 all
written but some degraded. Precedence 2 > 1 > 3 > 0. Ctrl-C stops with status 130.
"""
from __future__ import annotations

import sys

from .cli import (EXIT_DEGRADED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK,  # noqa: F401
                  EXIT_USAGE, INPUT_EXTENSIONS, argv_after_dashes, build_parser,
                  collect_inputs, exit_status, parse_arguments, progress_line)
from .files import PNG_SIZE, write_reports  # noqa: F401
from .jobs import BASELINE_UV_NAME, process_blend, process_mesh_file  # noqa: F401
from .report import METRIC_KEYS, ObjectReport  # noqa: F401
from .report import metrics_subset as _metrics_subset  # noqa: F401
from .report import residuals_json as _residuals_json  # noqa: F401


def main(argv: list[str] | None = None) -> int:
    """Run the batch; returns the exit status (module docstring: 0 ok, 1 failed, 2 bad
    arguments or constraints, 3 degraded, 130 interrupted)."""
    try:
        return _run(argv)
    except KeyboardInterrupt:
        print("interrupted: outputs of the input in progress may be missing", file=sys.stderr)
        return EXIT_INTERRUPTED


def _run(argv: list[str] | None) -> int:
    from pathlib import Path
    from ..unwrap import UnwrapSettings
    args, inputs = parse_arguments(argv_after_dashes(sys.argv[1:]) if argv is None else argv)
    out_dir = Path(args.out)
    settings = UnwrapSettings(method=args.method, placement=args.placement, margin=args.margin)
    reports_all = []
    for path in inputs:
        if path.suffix.lower() == ".blend":
            reports = process_blend(path, out_dir, settings, args)
        else:
            reports = [process_mesh_file(path, out_dir, settings, args)]
        write_reports(path, out_dir, reports, args.baseline is not None)
        for r in reports:
            print(progress_line(r), flush=True)
        reports_all.extend(reports)
    return exit_status(reports_all)
