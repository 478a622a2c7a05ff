"""Gridify and Rectify: an unwrap with a constraint set built from the selection's topology
(``constraints.presets``), solved by the ordinary unwrap (``unwrap.solve_arrays``) together
with the mesh's stored constraints. Writes nothing; ``unwrap.write_solution`` writes.

Gridify: the selected quads' edge loops become straight lines locked to U and V, the rest
relaxes under ARAP (paper ch. 6). Rectify: the selection's boundary becomes an axis-aligned
rectangle (ch. 8.4) with corners at its four sharpest turns or at given vertices. Unfold
along one axis: the current layout's U (or V) kept, the other coordinate relaxed by ARAP
(``solvers.axis``).
Default placement is IN_PLACE when the mesh has UVs (islands whose directions are locked are
fitted by scale and translation only), else PACK.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import pipeline
from .constraints.model import Constraint
from .constraints.presets import boundary_loop, grid_lines
from .constraints.rectangle import split_rectangle
from .solvers.errors import ConstraintError, ConstraintInputError
from .unwrap import MeshSolution, UnwrapSettings, solve_arrays


# Grid lines that contradict the others are dropped one at a time, at most this many.
MAX_DROPPED_LINES = 8


def default_settings(arrays) -> UnwrapSettings:
    """ARAP, in place when the mesh has a UV map (packed otherwise)."""
    return UnwrapSettings(method="ARAP",
                          placement="PACK" if arrays.uv is None else "IN_PLACE")


def gridify_arrays(arrays, settings: UnwrapSettings | None = None, face_mask=None,
                   constraints=()) -> MeshSolution:
    """Unwrap the masked faces of ``bridge.mesh_data.MeshArrays`` with their quads' edge
    loops straight along U and V, plus mesh-level ``constraints``. Writes nothing.

    Raises ConstraintError when the mask holds no quad (before any solve), and what
    ``unwrap.solve_arrays`` raises. The lines' notes are added to the warnings.
    """
    mask = pipeline.face_mask_of(arrays, face_mask)
    lines, notes = grid_lines(arrays.face_sizes, arrays.corner_verts, mask, arrays.uv)
    settings = settings or default_settings(arrays)
    for _ in range(MAX_DROPPED_LINES + 1):
        try:
            solution = solve_arrays(arrays, settings, mask, list(constraints) + lines)
            break
        except ConstraintError as err:
            # lines that contradict each other (an irregular quad layout: around poles the
            # loops do not close into a grid) are left free, one by one; other errors stand
            ours = {c.name for c in lines}
            bad = [n for n in err.names if n in ours]
            if not bad or isinstance(err, ConstraintInputError):
                raise
            lines = [c for c in lines if c.name != bad[0]]
            notes.append(f"line '{bad[0]}' left free: it contradicts the other grid lines")
    else:
        raise ConstraintError(f"gridify: more than {MAX_DROPPED_LINES} grid lines contradict "
                              "each other: select a more regular quad region")
    solution.warnings[:0] = notes
    return solution


def rectangle_of(arrays, face_mask, corners=None, name: str = "Rectify") -> Constraint:
    """The axis-aligned rectangle constraint on the boundary of the masked faces (one island
    without holes). corners : four mesh vertices on it, or None for its sharpest turns.
    Raises ConstraintError for a boundary that is not one loop or has fewer than four
    corners."""
    loop = boundary_loop(arrays.face_sizes, arrays.corner_verts, face_mask)
    sides = split_rectangle(loop, arrays.positions, None, name, corners)
    return Constraint(type="rectangle", name=name, sides=sides, axis_aligned=True)


def rectify_arrays(arrays, settings: UnwrapSettings | None = None, face_mask=None,
                   corners=None, constraints=()) -> MeshSolution:
    """Unwrap the masked faces with their boundary an axis-aligned rectangle (``rectangle_of``),
    plus mesh-level ``constraints``. Writes nothing; raises before any solve for bad
    corners."""
    mask = pipeline.face_mask_of(arrays, face_mask)
    rect = rectangle_of(arrays, mask, corners)
    if any(c.name == rect.name for c in constraints):
        raise ConstraintError(f"a stored constraint is named '{rect.name}': rename it")
    return solve_arrays(arrays, settings or default_settings(arrays), mask,
                        list(constraints) + [rect])


def _stored(mesh):
    from .bridge.constraint_storage import read_constraints
    return read_constraints(mesh)


def gridify_mesh(mesh, settings: UnwrapSettings | None = None, face_mask=None) -> MeshSolution:
    """``gridify_arrays`` on an Object-Mode mesh with its stored constraints (default mask:
    the selected faces). Writes nothing."""
    from .bridge import mesh_data
    stored, notes = _stored(mesh)
    solution = gridify_arrays(mesh_data.read_mesh(mesh), settings, face_mask, stored)
    solution.warnings += notes
    return solution


def rectify_mesh(mesh, settings: UnwrapSettings | None = None, face_mask=None,
                 corners=None) -> MeshSolution:
    """``rectify_arrays`` on an Object-Mode mesh with its stored constraints. Writes
    nothing."""
    from .bridge import mesh_data
    stored, notes = _stored(mesh)
    solution = rectify_arrays(mesh_data.read_mesh(mesh), settings, face_mask, corners, stored)
    solution.warnings += notes
    return solution


# ------------------------------------------------------------------- unfold along one axis
@dataclass
class AxisIsland:
    V: np.ndarray                 # (n,3) island vertices
    F: np.ndarray                 # (m,3) island triangles
    UV: np.ndarray                # (n,2) after
    UV_before: np.ndarray         # (n,2) before
    face_index: np.ndarray        # (m,) polygon of each triangle
    rounds: int                   # local/global rounds run
    info: object = None           # no factorization backend record (finish_report reads it)


@dataclass
class AxisSolution:
    loop_uv: np.ndarray           # (L,2) float64
    loop_mask: np.ndarray         # (L,) bool loops written
    islands: list
    metrics: dict                 # solvers.metrics.distortion over the islands, after
    metrics_before: dict
    warnings: list = field(default_factory=list)
    residuals: list = field(default_factory=list)
    status: str = "ok"
    problems: list = field(default_factory=list)


def unfold_axis_arrays(arrays, keep: str, face_mask=None) -> AxisSolution:
    """Keep coordinate `keep` ("U" or "V") of the current layout of the masked faces and
    relax the other by ARAP (``solvers.axis.unfold_axis``), island by island (the UV
    islands of the current map). Writes nothing. The kept coordinate of every corner is its
    stored float32 value, so it is unchanged when written.

    Raises UnwrapError for an unknown axis (before anything else) and MeshError for a mesh
    without a UV map or an island without UV area (``enforce``'s checks).
    """
    from .enforce import _check_layout, island_uv, uv_islands
    from .solvers.axis import AXES, unfold_axis
    from .solvers.errors import UnwrapError
    if keep not in AXES:
        raise UnwrapError(f"unknown axis {keep!r}: use U or V")
    mask = pipeline.face_mask_of(arrays, face_mask)
    islands = uv_islands(arrays, mask).islands
    if not islands:
        raise UnwrapError("no faces selected: select the faces to unfold")
    loop_uv = arrays.uv.astype(np.float64)
    out = loop_uv.copy()
    written = np.zeros(len(loop_uv), dtype=bool)
    done = []
    kept = AXES.index(keep)
    for i, isl in enumerate(islands):
        UV = island_uv(isl, loop_uv)
        try:
            _check_layout(i, isl, UV)
            after, rounds = unfold_axis(isl.V, isl.F, UV, keep)
        except UnwrapError as err:
            raise pipeline.island_error(err, i, isl) from err
        out[isl.corners, 1 - kept] = after[isl.corner_vertex, 1 - kept]
        written[isl.corners] = True
        done.append(AxisIsland(isl.V, isl.F, after, UV, isl.face_index, rounds))
    flips = pipeline.metrics(done, "UV")
    status, problems = "ok", []
    if flips["flipped"]:
        status = "degraded"
        problems.append(f"{flips['flipped']} flipped triangles: the kept coordinate folds "
                        "the island (unfold the other axis first or unwrap)")
    return AxisSolution(out, written, done, flips, pipeline.metrics(done, "UV_before"),
                        status=status, problems=problems)


def unfold_axis_mesh(mesh, keep: str, face_mask=None) -> AxisSolution:
    """``unfold_axis_arrays`` on an Object-Mode mesh. Writes nothing."""
    from .bridge import mesh_data
    return unfold_axis_arrays(mesh_data.read_mesh(mesh), keep, face_mask)
