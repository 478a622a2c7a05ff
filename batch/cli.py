"""The batch command line: arguments, input files, progress lines and the exit status."""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

from ..bridge import meshio
from ..pipeline import residual_summary
from ..solvers.errors import UnwrapError

INPUT_EXTENSIONS = meshio.MESH_EXTENSIONS + (".blend",)
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_DEGRADED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def build_parser() -> argparse.ArgumentParser:
    from ..solvers.methods import METHODS
    p = argparse.ArgumentParser(
        prog="python -m constrained_unwrap.batch",
        description="Unwrap meshes (.obj/.ply/.off) and .blend files headlessly; write UVs, "
                    "a JSON report and a PNG of the layout per input.")
    p.add_argument("inputs", nargs="*", metavar="INPUT",
                   help="mesh or .blend files, or folders searched recursively")
    p.add_argument("--manifest", metavar="FILE.json|csv", default=None,
                   help="inputs with their own method, constraints, placement and output "
                        "name (instead of INPUT paths; see batch.manifest)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    default = next(iter(METHODS))
    p.add_argument("--method", default=default, type=str.upper, choices=sorted(METHODS),
                   help=f"unwrap method (default {default}; case-insensitive)")
    p.add_argument("--baseline", choices=["xatlas"], default=None,
                   help="also parameterize the same islands with xatlas and report its metrics")
    p.add_argument("--seams", choices=["auto"], default=None,
                   help="auto: derive seams with Blender's Smart UV Project for closed parts "
                        "that have no seams (otherwise such objects fail)")
    p.add_argument("--placement", default="PACK", type=str.upper, choices=["PACK", "IN_PLACE"],
                   help="PACK (into 0-1, default) or IN_PLACE (fit onto the existing UVs)")
    p.add_argument("--margin", type=_margin, default=0.001,
                   help="PACK margin in UV units, 0 <= M < 0.25 (default 0.001)")
    p.add_argument("--constraints", metavar="FILE.json", default=None,
                   help='constraints as JSON, {"constraints": [{"type": "line", "vertices": '
                        '[...]}, ...]} with vertex/face indices of the input mesh (types: '
                        'line, circle, keep_shape, keep_region, angle, rectangle, pin). The '
                        "one file applies to EVERY mesh input, and to every mesh object of a "
                        ".blend instead of its stored constraints. Without this option the "
                        "constraints stored on a .blend's meshes are used.")
    p.add_argument("--enforce", action="store_true",
                   help="enforce the constraints on the existing UVs (.obj vt or the "
                        ".blend's UV map) instead of unwrapping (paper ch. 7)")
    p.add_argument("--steps", type=int, default=None, metavar="N",
                   help="with --enforce: gradual steps (default 1)")
    _add_run_options(p)
    from .surface import add_arguments
    add_arguments(p)
    return p


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """How the inputs run: worker processes or a Dask cluster, limits, resume, trust."""
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes (default: the number of cores; a single input "
                        "without --timeout/--max-memory runs in this process); 0: every "
                        "input in this process, one after another, not isolated")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="seconds one input may take in its worker before it is stopped "
                        "and fails")
    p.add_argument("--max-memory", type=int, default=None, metavar="MB",
                   help="address-space limit of each worker; an input that needs more fails")
    p.add_argument("--resume", action="store_true",
                   help="skip inputs whose report DIR/NAME.json is newer than the input and "
                        "its constraints file and has no failed object")
    p.add_argument("--dask", default=None, metavar="tcp://HOST:PORT|local:N",
                   help="send the inputs to a Dask scheduler, or start a local cluster of N "
                        "worker processes (needs dask.distributed: pip install "
                        "constrained_unwrap[dask]); DIR must be a folder every worker sees")
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines on stderr (one per island while it is solved); "
                        "the result line of each object is still printed")
    p.add_argument("--no-png", action="store_true",
                   help="do not draw DIR/NAME.png (for small assets the 1024-pixel picture "
                        "takes longer than the solve)")
    p.add_argument("--chunk", type=_chunk, default=None, metavar="K/N",
                   help="run only the K-th of N equal slices of the (sorted) inputs, and "
                        "write DIR/summary-K-of-N.json/csv (a farm's tasks, farm/)")
    p.add_argument("--ok-degraded", action="store_true",
                   help="exit 0 instead of 3 when everything was written but some is "
                        "degraded (for farms that fail a task on any other exit status)")
    p.add_argument("--trust-scripts", action="store_true",
                   help="let .blend inputs run their embedded Python (registered text "
                        "blocks, drivers); by default they are opened with scripts disabled")


def _chunk(text: str) -> tuple[int, int]:
    """K/N with 1 <= K <= N."""
    k, _, n = text.partition("/")
    if not (k.isdigit() and n.isdigit() and 1 <= int(k) <= int(n)):
        raise argparse.ArgumentTypeError(f"expected K/N with 1 <= K <= N, got {text!r}")
    return int(k), int(n)


def chunk_slice(n_items: int, chunk: tuple[int, int]) -> slice:
    """The K-th of N slices of n_items, sizes differing by at most one, in order."""
    k, n = chunk
    return slice((k - 1) * n_items // n, k * n_items // n)


def _margin(text: str) -> float:
    """The PACK margin: the range `unwrap.UnwrapSettings` accepts, checked as an argument."""
    from ..unwrap import MAX_MARGIN
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= value < MAX_MARGIN:
        raise argparse.ArgumentTypeError(f"must be a number with 0 <= M < {MAX_MARGIN}, got "
                                         f"{text!r}")
    return value


def parse_arguments(argv: list[str]) -> tuple[argparse.Namespace, list[Path]]:
    """The checked arguments (``constraints_doc`` holds the --constraints document, the
    output folder exists) and the input files; parser.error (exit 2) on misuse."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if bool(args.inputs) == bool(args.manifest):
        parser.error("give INPUT paths or --manifest FILE, not both" if args.inputs
                     else "no inputs: give INPUT paths or --manifest FILE")
    files = collect_inputs(args.inputs, parser) if args.inputs else []
    _check_run_options(args, parser)
    if args.enforce and (args.baseline or args.seams):
        parser.error("--enforce keeps the existing layout: it does not combine with "
                     "--baseline or --seams")
    if args.steps is not None and not args.enforce:
        parser.error("--steps applies to --enforce only")
    args.steps = 1 if args.steps is None else args.steps
    if args.steps < 1:
        parser.error(f"--steps must be at least 1, got {args.steps}")
    from .surface import check_arguments
    check_arguments(args, parser)
    args.constraints_doc = _read_constraints_file(args, parser)
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        parser.error(f"cannot create output folder {out_dir}: {exc.strerror or exc}")
    _check_writable(out_dir, parser)
    return args, files


def _check_run_options(args, parser) -> None:
    if args.jobs is not None and args.jobs < 0:
        parser.error(f"--jobs must be 0 or more, got {args.jobs}")
    if args.timeout is not None and not args.timeout > 0:
        parser.error(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.max_memory is not None and args.max_memory < 64:
        parser.error(f"--max-memory must be at least 64 MB, got {args.max_memory}")
    if args.dask is not None:
        if args.jobs is not None:
            parser.error("--dask and --jobs do not combine: the cluster's workers run the "
                         "inputs")
        if args.dask.startswith("local:"):
            n = args.dask[len("local:"):]
            if not n.isdigit() or int(n) < 1:
                parser.error(f"--dask local:N needs N >= 1 worker processes, got {args.dask!r}")
        elif "://" not in args.dask:
            parser.error(f"--dask expects tcp://HOST:PORT or local:N, got {args.dask!r}")


def _check_writable(out_dir: Path, parser) -> None:
    """A file can be created in the output folder (permissions alone do not say so: a
    read-only file system, or root)."""
    try:
        fd, name = tempfile.mkstemp(dir=out_dir, prefix=".write-test-")
    except OSError as exc:
        parser.error(f"output folder {out_dir} is not writable: {exc.strerror or exc}")
    os.close(fd)
    os.unlink(name)


def collect_inputs(paths: list[str], parser: argparse.ArgumentParser) -> list[Path]:
    """Expand folders (recursively, sorted) and check every file; parser.error on misuse."""
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            found = sorted(p for p in path.rglob("*")
                           if p.is_file() and p.suffix.lower() in INPUT_EXTENSIONS)
            if not found:
                parser.error(f"folder {raw} holds no {'/'.join(INPUT_EXTENSIONS)} files")
            files.extend(found)
        elif path.is_file():
            if path.suffix.lower() not in INPUT_EXTENSIONS:
                parser.error(f"{raw}: unsupported extension {path.suffix!r} "
                             f"(supported: {', '.join(INPUT_EXTENSIONS)})")
            files.append(path)
        else:
            parser.error(f"input not found: {raw}")
    # Outputs are named after the input's stem, so two inputs may not share one.
    seen: dict[str, Path] = {}
    for f in files:
        if f.stem in seen:
            parser.error(f"inputs {seen[f.stem]} and {f} would both write {f.stem}.*")
        seen[f.stem] = f
    return files


def argv_after_dashes(argv: list[str]) -> list[str]:
    # Under `blender -b --python script -- args`, Blender leaves its own arguments in argv.
    return argv[argv.index("--") + 1:] if "--" in argv else argv


def _read_constraints_file(args, parser) -> dict | None:
    """The --constraints document, read and shape-checked once; a missing, unreadable or
    malformed file is a usage error (exit 2) before anything runs."""
    if args.constraints is None:
        return None
    if not Path(args.constraints).is_file():
        parser.error(f"constraints file not found: {args.constraints}")
    from ..constraints.io import check_document, load_constraints_json
    try:
        doc = load_constraints_json(args.constraints)
        check_document(doc)
    except UnwrapError as exc:
        parser.error(f"--constraints {args.constraints}: {exc}")
    return doc


def entries_exit_status(entries: list[dict]) -> int:
    """``exit_status`` of a run's summary entries (each object of each input counts)."""
    if any(e.get("bad_input") for e in entries):
        return EXIT_USAGE
    statuses = {o["status"] for e in entries for o in e.get("objects") or [e]}
    if "failed" in statuses:
        return EXIT_FAILED
    if "degraded" in statuses:
        return EXIT_DEGRADED
    return EXIT_OK


def exit_status(reports: list) -> int:
    """2 if an input's constraints did not fit it, else 1 if any object failed, else 3 if
    any is degraded, else 0."""
    if any(r.bad_input for r in reports):
        return EXIT_USAGE
    if any(r.status == "failed" for r in reports):
        return EXIT_FAILED
    if any(r.status == "degraded" for r in reports):
        return EXIT_DEGRADED
    return EXIT_OK


def progress_line(r) -> str:
    """One object's line: status, islands, time, distortion, constraint residuals, the
    xatlas baseline, then its problems and warnings on lines of their own."""
    if r.error is not None:
        return f"{r.name}: FAILED: {r.error}"
    m = r.metrics
    line = (f"{r.name}: {r.status}, {r.islands} island{'s' if r.islands != 1 else ''}, "
            f"{r.time_s:.3f} s, conformal mean {_fmt(m['conformal_mean'], '.4f')}, "
            f"flips {m['flipped']}")
    line += residual_summary(r.constraints or [])
    if r.baseline is not None:
        b = r.baseline
        if b.get("error"):
            line += f" | xatlas FAILED: {b['error']}"
        else:
            line += (f" | xatlas {b['time_s']:.3f} s, conformal mean "
                     f"{_fmt(b['metrics']['conformal_mean'], '.4f')}, "
                     f"flips {b['metrics']['flipped']}")
    line += "".join(f"\n  problem: {p}" for p in r.problems)
    line += "".join(f"\n  warning: {w}" for w in r.warnings)
    return line


def _fmt(value, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)
