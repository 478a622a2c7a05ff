"""The run summary (``DIR/summary.json``, ``DIR/summary.csv``) and ``--resume``: which inputs
already have their results."""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from .report import METRIC_KEYS
from .tasks import Task

ENTRY_KEYS = ("input", "output", "status", "time_s", "method", "metrics", "error", "report",
              "resumed")


def resumable(task: Task, out_dir: Path) -> dict | None:
    """The entry of an input that ``--resume`` skips: its report is newer than the input and
    the constraints file, and none of its objects failed; None when it must run."""
    report = out_dir / f"{task.output}.json"
    try:
        stamp = report.stat().st_mtime
        doc = json.loads(report.read_text(encoding="utf-8"))
        newer = stamp > Path(task.input).stat().st_mtime and (
            task.constraints is None or stamp > Path(task.constraints).stat().st_mtime)
    except (OSError, ValueError):
        return None
    objects = doc.get("objects") if isinstance(doc, dict) else None
    if not newer or not objects or any(o.get("status") not in ("ok", "degraded")
                                       for o in objects):
        return None
    from .tasks import summary_entry
    outputs = [str(out_dir / f"{task.output}{s}") for s in (".blend", ".obj")
               if (out_dir / f"{task.output}{s}").exists()]
    entry = summary_entry(task, objects, outputs[:1], sum(o.get("time_s") or 0.0
                                                          for o in objects))
    entry.update(bad_input=False, resumed=True,
                 lines=[f"{o['name']}: skipped (--resume): {o['status']}" for o in objects])
    return entry


def summary_doc(entries: list[dict], out_dir: Path, engine: str, exit_code: int) -> dict:
    """``{"inputs": [entry, ...], "counts": {...}, "engine", "exit_status"}``; an entry is
    ``{input, output, status, time_s, method, metrics, error, report, resumed}``."""
    rows = []
    for e in entries:
        row = {k: e.get(k) for k in ENTRY_KEYS}
        row["report"] = str(out_dir / f"{e['name']}.json")
        row["resumed"] = bool(e.get("resumed"))
        rows.append(row)
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "degraded", "failed")}
    counts["resumed"] = sum(r["resumed"] for r in rows)
    return {"inputs": rows, "counts": counts, "engine": engine, "exit_status": exit_code}


def write_summary(doc: dict, out_dir: Path, name: str = "summary") -> None:
    """DIR/NAME.json and DIR/NAME.csv (one row per input, a column per metric), each
    written to a temporary file and renamed into place."""
    _atomic_write(out_dir / f"{name}.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    head = ["input", "output", "status", "time_s", "method", "error", "resumed"]
    writer.writerow(head + list(METRIC_KEYS))
    for r in doc["inputs"]:
        m = r["metrics"] or {}
        writer.writerow([("" if r[k] is None else r[k]) for k in head]
                        + [("" if m.get(k) is None else m[k]) for k in METRIC_KEYS])
    _atomic_write(out_dir / f"{name}.csv", buf.getvalue())


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_failed_report(entry: dict, out_dir: Path, output: str) -> None:
    """DIR/NAME.json for an input that ended without a report of its own (its worker died
    or timed out), so that every input has one; written atomically."""
    doc = {"input": entry["input"], "objects": entry["objects"]}
    _atomic_write(out_dir / f"{output}.json", json.dumps(doc, indent=2, allow_nan=False) + "\n")
