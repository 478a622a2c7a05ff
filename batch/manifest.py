"""The batch's inputs as tasks: from the command line's paths, or from a manifest
(``--manifest FILE.json|csv``) that gives each input its own method, constraints file,
placement and output name.

JSON: ``{"inputs": [{"input": PATH, "method": M, "constraints": FILE, "placement": P,
"output": NAME}, ...]}`` (or the bare list); CSV: a header row naming these columns. Only
``input`` is required; the others default to the command line's options. Relative paths are
relative to the manifest's folder. An output name is a plain file name (no folder, no ``..``,
not absolute, no leading dot), so every output stays inside ``--out``.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

from ..solvers.errors import UnwrapError
from .tasks import Task

COLUMNS = ("input", "method", "constraints", "placement", "output")


class ManifestError(ValueError):
    """The manifest cannot be run as written (nothing is run): unreadable, an unknown
    column, a missing input, an unsafe or duplicate output name, a bad method."""


def tasks_from_paths(files: list[Path], args) -> list[Task]:
    """One task per input file, all with the command line's options."""
    return [_task(args, input=str(f.resolve()), output=f.stem, method=args.method,
                  placement=args.placement, constraints=args.constraints,
                  constraints_doc=args.constraints_doc) for f in files]


def _task(args, **fields) -> Task:
    # the input list stays behind: each task is pickled to its worker
    options = {k: v for k, v in vars(args).items() if k != "inputs"}
    return Task(margin=args.margin, baseline=args.baseline, seams=args.seams,
                enforce=args.enforce, steps=args.steps, trust_scripts=args.trust_scripts,
                picture=not args.no_png, options=options, **fields)


def read_rows(path: Path) -> list[dict]:
    """The manifest's rows as dicts of strings (missing fields absent)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"manifest {path}: cannot read: {exc}") from None
    if path.suffix.lower() == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k is not None}
                for r in rows]
        rows = [{k: v for k, v in r.items() if v != ""} for r in rows]
    elif path.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ManifestError(f"manifest {path}: not valid JSON: {exc}") from None
        rows = doc.get("inputs") if isinstance(doc, dict) else doc
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise ManifestError(f'manifest {path}: expected {{"inputs": [{{"input": ...}}, '
                                f'...]}} or a list of such objects')
    else:
        raise ManifestError(f"manifest {path}: unsupported extension {path.suffix!r} "
                            f"(use .json or .csv)")
    if not rows:
        raise ManifestError(f"manifest {path}: no inputs")
    return rows


def tasks_from_manifest(path: Path, args, extensions: tuple) -> list[Task]:
    """One task per manifest row; raises ManifestError (naming the row) when the manifest
    cannot run. A row whose constraints file is missing or malformed still becomes a task:
    that input fails with the message, the others run."""
    from ..solvers.methods import METHODS
    base = path.parent
    tasks, owners = [], {}
    for n, row in enumerate(read_rows(path), start=1):
        where = f"manifest {path} row {n}"
        unknown = sorted(set(row) - set(COLUMNS))
        if unknown:
            raise ManifestError(f"{where}: unknown column(s) {', '.join(unknown)} "
                                f"(columns: {', '.join(COLUMNS)})")
        if not isinstance(row.get("input"), str) or not row["input"]:
            raise ManifestError(f"{where}: no input")
        src = (base / row["input"]).resolve()
        if not src.is_file():
            raise ManifestError(f"{where}: input not found: {row['input']}")
        if src.suffix.lower() not in extensions:
            raise ManifestError(f"{where}: {row['input']}: unsupported extension "
                                f"{src.suffix!r} (supported: {', '.join(extensions)})")
        method = str(row.get("method", args.method)).upper()
        if method not in METHODS:
            raise ManifestError(f"{where}: unknown method {row['method']!r} "
                                f"(one of {', '.join(sorted(METHODS))})")
        placement = str(row.get("placement", args.placement)).upper()
        if placement not in ("PACK", "IN_PLACE"):
            raise ManifestError(f"{where}: placement must be PACK or IN_PLACE, got "
                                f"{row['placement']!r}")
        output = safe_output_name(row.get("output", src.stem), where)
        if output.casefold() in owners:
            raise ManifestError(f"{where}: output name {output!r} is also the output of row "
                                f"{owners[output.casefold()]}")
        owners[output.casefold()] = n
        cons, doc, error = _row_constraints(row, base, args, where)
        tasks.append(_task(args, input=str(src), output=output, method=method,
                           placement=placement, constraints=cons, constraints_doc=doc,
                           constraints_error=error))
    return tasks


def safe_output_name(name, where: str) -> str:
    """A plain file name to write ``--out/NAME.*`` with; ManifestError for anything that
    could leave ``--out`` (folders, ``..``, absolute or drive paths) or be hidden."""
    if not isinstance(name, str) or not name.strip():
        raise ManifestError(f"{where}: empty output name")
    if ("/" in name or "\\" in name or ":" in name or name.startswith(".")
            or "\0" in name or name != name.strip()):
        raise ManifestError(f"{where}: output name {name!r} must be a plain file name (no "
                            f"folders, '..', absolute paths or leading dot): outputs stay "
                            f"inside --out")
    return name


def _row_constraints(row: dict, base: Path, args, where: str):
    """(constraints path, document, error) of a row: its own file, else --constraints."""
    if "constraints" not in row:
        return args.constraints, args.constraints_doc, None
    from ..constraints.io import check_document, load_constraints_json
    cons = (base / row["constraints"]).resolve()
    if not cons.is_file():
        return str(cons), None, f"{where}: constraints file not found: {row['constraints']}"
    try:
        doc = load_constraints_json(str(cons))
        check_document(doc)
    except UnwrapError as exc:
        return str(cons), None, f"{where}: constraints file {row['constraints']}: {exc}"
    return str(cons), doc, None
