"""One island from high-level constraints to a checked layout: compile, then solve.

    island (V, F, pins) + constraints
      -> constraints.validate            every field in range, named
      -> solvers.methods.normalising_scale   extreme extents solved scaled by a power of two
      -> constraints.compile             rows and facts, once (paper ch. 3, 4.2)
      -> solvers.methods.METHODS[m]      LSCM ch. 4, LinABF ch. 5, ARAP ch. 6 on the rows
      -> constraints.residuals           how each constraint holds on the result

The deformation of an existing layout (ch. 7) goes the same way: `constraints.targets`
compiles the enforceable constraints into fixed vertices and their positions, the
deformation (`solvers.deform`) moves the island after them (`enforce_constraints`,
`handle_deformer`).

`unwrap`, `enforce` and the batch call these per island; tests and scripts use them for one
island given as arrays.
"""
from __future__ import annotations

import time
from dataclasses import replace
from functools import partial

import numpy as np

from .constraints.compile import compile_island
from .constraints.residuals import constraint_residuals
from .constraints.targets import constraint_targets
from .constraints.validate import MAX_UV, SIZE_RANGE, validate_constraints
from .solvers.errors import ConstraintError, MeshError, UnwrapError
from .solvers.mesh import MeshGeometry, as_layout, as_mesh
from .solvers.methods import METHODS, normalising_scale


def solve_island(method: str, V, F, b=None, bc=None, constraints=None, **options):
    """Unwrap one island with its constraints.

    Parameters
    ----------
    method : key of `solvers.methods.METHODS`
    V : (n,3) float64 island vertex positions
    F : (m,3) int triangles indexing V (one connected, manifold piece with a boundary)
    b : (k,) int pinned vertex indices, or None to let the solver choose
    bc : (k,2) float64 UV positions of the pins
    constraints : island-level `constraints.model.Constraint` list of this island (from
        `constraints.chains.resolve`), or None
    options : passed to the method (`lscm.lscm`, `linabf.linabf`, `arap.arap`)

    Returns
    -------
    What the method returns: (UV (n,2) float64, info) — LinABF with ``return_angles`` adds
    its angle solution — with ``info.residuals`` one `Residual` per constraint, measured on
    the result, and a warning per hard constraint that does not hold.

    Raises
    ------
    UnwrapError (MeshError) when the island cannot be unwrapped, with a message for the user;
    ConstraintError (an UnwrapError) for contradictory or over-determined hard constraints,
    naming them.
    """
    if method not in METHODS:
        raise UnwrapError(f"unknown method {method!r}; available: {', '.join(METHODS)}")
    if constraints is not None:
        constraints = validate_constraints(constraints)    # a list of Constraint, named
    V, F = as_mesh(V, F)
    s = normalising_scale(V)
    if s != 1.0:
        V, bc, constraints = scaled_input(s, V, b, bc, constraints)
    geom = MeshGeometry(V, F)       # one per island: the compiler's and the solver's
    rows = compile_island(V, F, constraints, geom) if constraints else None
    out = METHODS[method].function(V, F, b, bc, rows=rows, geom=geom, **options)
    UV, info = out[0], out[1]
    if rows is not None:
        info.residuals = constraint_residuals(
            UV, F, constraints, rows, V=V if METHODS[method].keeps_lengths else None)
        hard = rows.hard
        info.warnings += [f"{r.type} '{r.name}' not satisfied: residual {r.residual:.3g}"
                          for r in info.residuals if not r.satisfied and hard[r.name]]
    if s != 1.0:
        out = (UV / s,) + tuple(out[1:])
    return out


def scaled_input(s: float, V: np.ndarray, b, bc, constraints):
    """(s V, s bc, constraints with pin UVs and rectangle sizes times s): everything
    measured in 3D or UV units, so the solve of the scaled input is the scaled layout.

    Raises
    ------
    ConstraintError naming a pin (or rectangle) whose scaled UV (size) leaves the range
    `validate` allows: a pin a million island sizes away cannot be resolved in float64
    (16 digits leave 1e-10 of the island), a size 1e9 times the island is not its shape.
    MeshError for UV pins (``bc``) that far away.
    """
    extent = f"the island is {float(np.max(np.ptp(0.25 * V, axis=0))) * 4:.3g} across"
    if bc is not None:
        bc = np.asarray(bc, dtype=np.float64) * s
        far = np.flatnonzero(np.abs(bc.reshape(-1, 2)).max(axis=1) > MAX_UV)
        if len(far):
            k = int(far[0])
            where = f" on vertex {int(np.ravel(b)[k])}" if b is not None and \
                np.size(b) > k else ""
            raise MeshError(f"UV pin{where} at {tuple(map(float, bc.reshape(-1, 2)[k] / s))} "
                            f"is more than {MAX_UV:.0e} island sizes away from it ({extent}): "
                            "pin nearer, or scale the mesh to a size near its UV layout")
    out = []
    for c in constraints or ():
        if c.type == "pin":
            c = replace(c, uv=(s * c.uv[0], s * c.uv[1]))
            bad = max(map(abs, c.uv)) > MAX_UV
        elif c.type == "rectangle" and len(c.size):
            c = replace(c, size=(s * c.size[0], s * c.size[1]))
            bad = not all(SIZE_RANGE[0] <= x <= SIZE_RANGE[1] for x in c.size)
        else:
            bad = False
        if bad:
            field = "uv" if c.type == "pin" else "size"
            raise ConstraintError(f"{c.type} {c.name!r}: its {field} is out of proportion to "
                                  f"the island ({extent}, beyond the range where float64 "
                                  "resolves it): scale the mesh to a size near its UV layout",
                                  [c.name])
        out.append(c)
    return s * V, bc, (out if constraints is not None else None)


def enforce_constraints(V, F, UV, constraints, steps: int = 1, iterations: int = 50,
                        tolerance: float = 1e-8, overlap=None):
    """Enforce constraints on an existing layout by deforming it (paper ch. 7).

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int the island
    UV : (n,2) float64 its current layout
    constraints : island-level `constraints.model.Constraint` list (`constraints.chains`);
        lines, circles, keep_shape, keep_region and pins are enforced, angle and rectangle
        constraints only reported; mode exact: 3D size times `scale` (`constraints.targets`)
    steps : gradual steps; each moves the constrained vertices a step further (curve flow
        steps, linear interpolation for fitted shapes) and deforms the island
    iterations, tolerance : local/global rounds per step (`solvers.deform.Deformer.solve`)
    overlap : `arap_core.OverlapSettings` of the overlap prevention after the last step
        (default `solvers.deform.DEFORM_OVERLAP`; rounds=0 disables it)

    Returns
    -------
    UV : (n,2) float64 the new layout
    info : DeformInfo with one residual per constraint (`constraints.residuals`, exact
        constraints with their length error) after, and before in `residuals_before`

    Raises
    ------
    ConstraintError for constraints that cannot be reduced or reached (a loop whose longest
    edge is at least half its length, zero-length chain edges, an exact loop whose 3D edge
    lengths have no inscribed polygon), constraints that share vertices and disagree,
    nothing to enforce, or every vertex constrained; MeshError for a bad mesh or layout.
    """
    from .solvers.deform import DEFORM_OVERLAP, deform_steps, everything_fixed
    t0 = time.perf_counter()
    V, F, UV = as_layout(V, F, UV)
    tg = constraint_targets(V, F, UV, constraints, steps)
    timings = {"targets": time.perf_counter() - t0}
    if len(tg.b) == len(V):
        raise everything_fixed("constrained")
    out, info = deform_steps(UV, F, tg.b, tg.steps, V, iterations, tolerance,
                             DEFORM_OVERLAP if overlap is None else overlap)
    info.method, info.time_s = "Enforce", time.perf_counter() - t0
    info.timings = {**timings, **info.timings}
    info.warnings = list(tg.warnings) + info.warnings
    info.residuals = constraint_residuals(out, F, tg.active, tg.reduction, V)
    info.residuals_before = constraint_residuals(UV, F, tg.active, tg.reduction, V)
    return out, info


def handle_deformer(V, F, UV, handles, constraints=(), iterations: int = 3):
    """Interactive ARAP handles on one island (ch. 7.2) with its enforceable constraints
    placed once (`constraints.targets`) and held: a `solvers.deform.HandleDeformer` whose
    `finish` also measures the constraints' residuals.

    V : (n,3), F : (m,3), UV : (n,2) the island and its layout; handles : (h,) int the
    vertices the user drags; constraints : island-level constraints; iterations : rounds per
    interactive update.
    """
    from .solvers.deform import HandleDeformer
    V, F, UV = as_layout(V, F, UV)
    tg = constraint_targets(V, F, UV, constraints, require=False)
    measure = partial(constraint_residuals, F=F, constraints=tg.active,
                      reduction=tg.reduction, V=V) if tg.active else None
    return HandleDeformer(V, F, UV, handles, tg, iterations, measure)

