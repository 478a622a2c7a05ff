"""What the batch reports about one object: ``ObjectReport`` and its JSON values."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..solvers.errors import ConstraintInputError, UnwrapError
from ..solvers.info import joined_backends

METRIC_KEYS = ("conformal_mean", "conformal_max", "area_distortion_mean",
               "symmetric_dirichlet_mean", "flipped", "boundary_overlap")


@dataclass
class ObjectReport:
    """What the JSON says about one unwrapped (or failed) object."""
    name: str
    method: str
    islands: int = 0
    time_s: float = 0.0
    metrics: dict | None = None
    error: str | None = None
    # "ok" | "degraded" | "failed"; problems: what makes it degraded
    status: str = "failed"
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    # the error is in the input (a constraints file that does not fit): exit status 2
    bad_input: bool = False
    baseline: dict | None = None
    # {name, type, residual, satisfied} per constraint; None when the object failed.
    constraints: list | None = None
    # Layout for the picture: (V, F, UV) of all islands, not written to JSON.
    layout: tuple | None = field(default=None, repr=False)
    # --enforce: {"metrics", "constraints"} of the input layout
    before: dict | None = None
    # sparse factorization backends that ran ('cholmod', 'superlu', 'cholmod+superlu')
    backend: str | None = None
    # --fit-surface: {degree, control_grid, smoothing, rms_deviation, max_deviation, diagonal,
    # trimmed_area, ...} (`surface.PatchFit.summary`)
    surface: dict | None = None

    def to_json(self, with_baseline: bool) -> dict:
        out = {"name": self.name, "status": self.status, "problems": list(self.problems),
               "warnings": list(self.warnings), "islands": self.islands,
               "method": self.method, "time_s": self.time_s, "metrics": self.metrics,
               "constraints": self.constraints, "error": self.error,
               "backend": self.backend}
        if with_baseline:
            out["baseline"] = self.baseline
        if self.before is not None:
            out["before"] = self.before
        if self.surface is not None:
            out["surface"] = self.surface
        return out


def fail(report: ObjectReport, exc: UnwrapError) -> None:
    """Mark the object failed with the error's message (bad input: exit status 2)."""
    report.error = str(exc)
    report.status = "failed"
    report.bad_input = isinstance(exc, ConstraintInputError)


def fill(report: ObjectReport, solution, enforcing: bool) -> None:
    """Status, problems, warnings, islands, residuals, metrics and the layout of a solved
    object (``unwrap.MeshSolution`` or ``enforce.EnforceSolution``)."""
    if enforcing:
        report.before = {"metrics": metrics_subset(solution.metrics_before),
                         "constraints": residuals_json(solution.residuals_before)}
    report.islands = len(solution.islands)
    report.status, report.problems = solution.status, list(solution.problems)
    report.warnings = list(solution.warnings)
    report.constraints = residuals_json(solution.residuals)
    report.metrics = metrics_subset(solution.metrics)
    report.layout = solution_layout(solution)
    report.backend = joined_backends(isl.info for isl in solution.islands)


def residuals_json(residuals) -> list[dict]:
    """MeshSolution.residuals as JSON values; a non-finite residual becomes null (JSON has
    no NaN), and then counts as not satisfied."""
    out = []
    for c in residuals:
        value = float(c["residual"])
        finite = bool(np.isfinite(value))
        out.append({"name": str(c["name"]), "type": str(c["type"]),
                    "residual": value if finite else None,
                    "satisfied": bool(c["satisfied"]) and finite,
                    "hard": bool(c.get("hard", True)), "note": str(c.get("note", ""))})
    return out


def metrics_subset(metrics: dict) -> dict:
    """The reported metrics as JSON values; a non-finite distortion (a collapsed triangle)
    becomes null, since JSON has no infinity."""
    out = {}
    for key in METRIC_KEYS:
        value = metrics[key]
        if key == "flipped":
            out[key] = int(value)
        elif key == "boundary_overlap":
            out[key] = bool(value)
        else:
            out[key] = float(value) if np.isfinite(value) else None
    return out


def solution_layout(solution) -> tuple:
    """(V, F, UV) of all islands concatenated, for the picture."""
    Vs, Fs, UVs = [], [], []
    offset = 0
    for isl in solution.islands:
        Vs.append(isl.V)
        UVs.append(isl.UV)
        Fs.append(isl.F + offset)
        offset += isl.V.shape[0]
    return np.concatenate(Vs), np.concatenate(Fs), np.concatenate(UVs)
