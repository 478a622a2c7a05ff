"""Headless batch unwrap: mesh and .blend files in, UVs + JSON report + layout picture out.

Usage::

    python -m constrained_unwrap.batch INPUT... --out DIR [--method arap|lscm|abf]
        [--baseline xatlas] [--seams auto] [--placement pack|in_place] [--margin M]
        [--constraints FILE.json] [--enforce [--steps N]]
        [--jobs N | --dask tcp://HOST:PORT|local:N] [--timeout S] [--max-memory MB]
        [--resume] [--chunk K/N] [--no-png] [--ok-degraded] [--trust-scripts]
    python -m constrained_unwrap.batch --manifest FILE.json|csv --out DIR ...
    blender -b --python tools/blender_batch.py -- INPUT... --out DIR ...

Each input is a task (:mod:`batch.tasks`) run in this process, on spawned worker processes
(:mod:`batch.pool`, each input isolated) or on a Dask cluster (:mod:`batch.dask_engine`); its
files are staged and renamed into place; ``DIR/summary.json`` and ``DIR/summary.csv`` list
every input (:mod:`batch.summary`). A manifest gives each input its own options
(:mod:`batch.manifest`). .blend inputs are opened with their scripts disabled unless
``--trust-scripts``.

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

One result line per object on stdout (status, worst constraint residual, then its problems
and warnings); while an unwrap runs, one line per island on stderr with the seconds elapsed
for that object (``--quiet`` leaves these out). Exit status: 0 every object ok; 1 any object failed (its JSON still written, with
``error``; its UVs never written); 2 bad arguments, including a --constraints file that is
missing, unreadable or malformed (nothing is run) or that does not fit an input (an index out
of range, a chain that is not a path of mesh edges: that input fails, the others run); 3 all
written but some degraded. Precedence 2 > 1 > 3 > 0. Ctrl-C stops with status 130.
"""
from __future__ import annotations

import sys

from .cli import (EXIT_DEGRADED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK,  # noqa: F401
                  EXIT_USAGE, INPUT_EXTENSIONS, argv_after_dashes, build_parser,
                  chunk_slice, collect_inputs, entries_exit_status, exit_status, parse_arguments,
                  progress_line)
from .files import PNG_SIZE, write_reports  # noqa: F401
from .jobs import BASELINE_UV_NAME, process_blend, process_mesh_file  # noqa: F401
from .report import METRIC_KEYS, ObjectReport  # noqa: F401
from .report import metrics_subset as _metrics_subset  # noqa: F401
from .report import residuals_json as _residuals_json  # noqa: F401


def main(argv: list[str] | None = None, *, inside_blender: bool = False) -> int:
    """Run the batch; returns the exit status (module docstring: 0 ok, 1 failed, 2 bad
    arguments or constraints, 3 degraded, 130 interrupted). ``inside_blender``: run by
    Blender's own Python (``tools/blender_batch.py``), where inputs run in this process."""
    try:
        return _run(argv, inside_blender)
    except KeyboardInterrupt:
        print("interrupted: outputs of the input in progress may be missing", file=sys.stderr)
        return EXIT_INTERRUPTED


def _run(argv: list[str] | None, inside_blender: bool) -> int:
    from pathlib import Path
    from . import pool
    from .dask_engine import DaskUnavailable, run_dask
    from .manifest import ManifestError, tasks_from_manifest, tasks_from_paths
    from .summary import resumable, summary_doc, write_failed_report, write_summary
    args, inputs = parse_arguments(argv_after_dashes(sys.argv[1:]) if argv is None else argv)
    out_dir = Path(args.out).resolve()
    if args.manifest:
        try:
            task_list = tasks_from_manifest(Path(args.manifest), args, INPUT_EXTENSIONS)
        except ManifestError as exc:
            build_parser().error(str(exc))
    else:
        task_list = tasks_from_paths(inputs, args)
    if args.chunk is not None:
        task_list = task_list[chunk_slice(len(task_list), args.chunk)]
    entries: list = [None] * len(task_list)
    todo = []
    for i, task in enumerate(task_list):
        entries[i] = resumable(task, out_dir) if args.resume else None
        if entries[i] is None:
            todo.append(i)
        else:
            print("\n".join(entries[i]["lines"]), flush=True)

    def emit(k: int, entry: dict) -> None:
        i = todo[k]
        if entry.pop("unreported", False):
            write_failed_report(entry, out_dir, task_list[i].output)
        entries[i] = entry
        for line in entry["lines"]:
            print(line, flush=True)

    run_list = [task_list[i] for i in todo]
    jobs = 0 if args.dask else _jobs(args, len(run_list), inside_blender)
    engine = f"dask {args.dask}" if args.dask else (f"{jobs} worker processes" if jobs
                                                     else "in process")
    if args.dask:
        try:
            run_dask(run_list, str(out_dir), args.dask, emit, args.timeout)
        except DaskUnavailable as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    elif jobs == 0:
        pool.run_in_process(run_list, str(out_dir), emit)
    else:
        pool.run_pool(run_list, str(out_dir), jobs, emit, args.timeout, args.max_memory)
    status = entries_exit_status(entries)
    if status == EXIT_DEGRADED and args.ok_degraded:
        status = EXIT_OK
    name = "summary" if args.chunk is None else "summary-{}-of-{}".format(*args.chunk)
    write_summary(summary_doc(entries, out_dir, engine, status), out_dir, name)
    return status


def _jobs(args, n_inputs: int, inside_blender: bool) -> int:
    """Worker processes to use, 0 for this process: --jobs, else the number of cores, but
    this process for a single input without limits, and always inside Blender (its Python
    has no bpy module to start workers with)."""
    import os
    if inside_blender:
        if args.jobs or args.timeout is not None or args.max_memory is not None:
            build_parser().error("inside Blender the inputs run in Blender's process (no "
                                 "--jobs, --timeout, --max-memory): split them over Blender "
                                 "processes (--chunk K/N) or run python -m "
                                 "constrained_unwrap.batch --jobs N")
        return 0
    if args.jobs == 0 and (args.timeout is not None or args.max_memory is not None):
        build_parser().error("--timeout and --max-memory apply to worker processes: not "
                             "with --jobs 0")
    if args.jobs is not None:
        return args.jobs
    if n_inputs <= 1 and args.timeout is None and args.max_memory is None:
        return 0
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
