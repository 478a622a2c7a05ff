"""One batch input as a task: what a worker needs to run it (picklable), the function every
engine calls (``run_task``: in this process, a pool worker or a Dask worker), its staged and
atomically published outputs, and the summary entry it returns.
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import time
from pathlib import Path
from types import SimpleNamespace

STAGING_PREFIX = ".partial-"


@dataclasses.dataclass(frozen=True)
class Task:
    """One input file and everything its run depends on (plain values: it is pickled to
    worker processes and Dask workers).

    constraints_error: a manifest row's constraints file that is missing or malformed; the
    input then fails with this message (bad input, exit status 2) without being read.
    """
    input: str
    output: str
    method: str
    placement: str = "PACK"
    margin: float = 0.001
    constraints: str | None = None
    constraints_doc: dict | None = None
    constraints_error: str | None = None
    baseline: str | None = None
    seams: str | None = None
    enforce: bool = False
    steps: int = 1
    trust_scripts: bool = False
    picture: bool = True
    # every other command-line option, as parsed: an option added to the command line
    # reaches the per-input step without changes here
    options: dict = dataclasses.field(default_factory=dict)

    def args(self) -> SimpleNamespace:
        """The option namespace ``jobs.process_mesh_file`` and ``jobs.process_blend`` read:
        the command line's, with this input's own values."""
        return SimpleNamespace(**{**self.options, **dict(
            method=self.method, placement=self.placement, margin=self.margin,
            constraints=self.constraints, constraints_doc=self.constraints_doc,
            baseline=self.baseline, seams=self.seams, enforce=self.enforce, steps=self.steps,
            trust_scripts=self.trust_scripts)})


def run_task(task: Task, out_dir: str) -> dict:
    """Run one input: solve it, write its outputs into a staging folder inside ``out_dir``,
    then move each into place by rename (atomic on one file system). Returns its summary
    entry (``summary_entry``) with ``objects`` (the JSON of each object) and ``lines`` (the
    progress lines)."""
    from .. import batch as package  # the package's names, so that they can be replaced
    from ..unwrap import UnwrapSettings
    out = Path(out_dir)
    path = Path(task.input)
    stage = out / f"{STAGING_PREFIX}{task.output}"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    t0 = time.perf_counter()
    try:
        if task.constraints_error is not None:
            reports = [_bad_constraints_report(path, task)]
        else:
            settings = UnwrapSettings(method=task.method, placement=task.placement,
                                      margin=task.margin)
            if path.suffix.lower() == ".blend":
                reports = package.process_blend(path, stage, settings, task.args())
            else:
                reports = [package.process_mesh_file(path, stage, settings, task.args())]
        package.write_reports(path, stage, reports, task.baseline is not None, task.picture)
        published = publish(stage, path.stem, out, task.output)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    entry = summary_entry(task, [r.to_json(task.baseline is not None) for r in reports],
                          published, time.perf_counter() - t0)
    entry["bad_input"] = any(r.bad_input for r in reports)
    entry["lines"] = [package.progress_line(r) for r in reports]
    return entry


def _bad_constraints_report(path: Path, task: Task):
    from .report import ObjectReport
    return ObjectReport(name=path.stem, method=task.method, error=task.constraints_error,
                        bad_input=True)


def publish(stage: Path, stem: str, out: Path, output: str) -> list[str]:
    """Rename every staged file ``STEM<suffix>`` (``.obj``, ``.xatlas.obj``, ``.blend``,
    ``.png``, ``.json``; with --fit-surface ``.surface.obj``, ``.igs``, ``.step``, per object
    of a .blend ``.OBJECT.surface.obj``...) to ``OUT/OUTPUT<suffix>``, returning the
    published paths. The JSON report goes last, so an input whose report is in place has
    all its other files in place too (``--resume``)."""
    report = f"{stem}.json"
    staged = sorted((f.name for f in stage.iterdir()
                     if f.is_file() and f.name.startswith(f"{stem}.")),
                    key=lambda n: (n == report, n))
    published = []
    for name in staged:
        dst = out / f"{output}{name[len(stem):]}"
        os.replace(stage / name, dst)
        published.append(str(dst))
    return published


def summary_entry(task: Task, objects: list[dict], published: list[str],
                  time_s: float) -> dict:
    """``{input, name, output, status, time_s, method, metrics, error, objects}``: the worst status
    of the file's objects, its UV output (null when nothing was written), the metrics of its
    one object or, for several, the worst of each over them (flips summed)."""
    statuses = [o["status"] for o in objects] or ["failed"]
    status = next(s for s in ("failed", "degraded", "ok") if s in statuses)
    uv_output = next((p for p in published if p.endswith((".blend", ".obj"))
                      and not p.endswith(".xatlas.obj")), None)
    errors = [f"{o['name']}: {o['error']}" if len(objects) > 1 else o["error"]
              for o in objects if o.get("error")]
    return {"input": task.input, "name": task.output, "output": uv_output, "status": status,
            "time_s": time_s,
            "method": objects[0]["method"] if objects else task.method,
            "metrics": worst_metrics([o["metrics"] for o in objects if o.get("metrics")]),
            "error": "; ".join(errors) or None, "objects": objects}


def worst_metrics(metrics: list[dict]) -> dict | None:
    if not metrics:
        return None
    if len(metrics) == 1:
        return dict(metrics[0])
    out = {}
    for key in metrics[0]:
        values = [m[key] for m in metrics]
        if key == "flipped":
            out[key] = sum(values)
        elif key == "boundary_overlap":
            out[key] = any(values)
        else:
            finite = [v for v in values if v is not None]
            # null (a collapsed triangle somewhere) is the worst value there is
            out[key] = None if len(finite) < len(values) else max(finite)
    return out


def failed_entry(task: Task, error: str, time_s: float = 0.0) -> dict:
    """The entry of an input whose run ended without a result (its worker died, it timed
    out, ran out of memory or raised): nothing of it is published."""
    from .report import ObjectReport
    obj = ObjectReport(name=Path(task.input).stem, method=task.method, error=error,
                       time_s=time_s).to_json(task.baseline is not None)
    entry = summary_entry(task, [obj], [], time_s)
    # unreported: the caller writes its DIR/NAME.json, since no worker did
    entry.update(bad_input=False, unreported=True, lines=[f"{obj['name']}: FAILED: {error}"])
    return entry


def clean_staging(out_dir: str, task: Task) -> None:
    """Remove what a worker that died left in its staging folder."""
    shutil.rmtree(Path(out_dir) / f"{STAGING_PREFIX}{task.output}", ignore_errors=True)
