"""The batch command line: arguments, input files, progress lines and the exit status."""
from __future__ import annotations

import argparse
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
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="mesh or .blend files, or folders searched recursively")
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
    from .surface import add_arguments
    add_arguments(p)
    return p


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
    files = collect_inputs(args.inputs, parser)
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
    return args, files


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
