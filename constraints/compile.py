"""Compile an island's high-level constraints into the solvers' rows, once (paper ch. 3, 4.2).

`compile_island` is the one place where constraint types are looked at for solving: it
validates the constraints, reduces them to low-level rows (`reduce.reduce_island`) and records,
by constraint name, every fact a solver needs about them — which are hard, which vertices
each constrains, which chain a direction lock is measured on, which keep exact lengths and
their target lengths. The result, a `solvers.rows.IslandRows`, is all a solver receives.
"""
from __future__ import annotations

import numpy as np

from ..solvers.errors import ConstraintError
from ..solvers.rows import MAX_SOFT_WEIGHT, IslandRows
from .model import Constraint
from .rectangle import is_multi_chain, side_paths
from .reduce import reduce_island, rectangle_size
from .validate import validate_constraints


def compile_island(V, F, constraints: list[Constraint], geom=None) -> IslandRows:
    """The rows of one island's constraints and what the solvers need to know about them.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int64 the island (real faces, no hole fans)
    constraints : island-level constraints (`constraints.chains.resolve`), indices into V, F
    geom : the island's `solvers.mesh.MeshGeometry` if already built (the solver's)

    Returns
    -------
    IslandRows

    Raises
    ------
    ConstraintError naming the constraint: a field `validate` refuses, or a constraint that
    cannot be reduced (`reduce.reduce_island`).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    constraints = validate_constraints(constraints, len(V), len(F))
    red = reduce_island(V, F, constraints, geom)
    check_pinned_points(F, constraints, red.fixed)
    return IslandRows(
        relations=tuple(red.relations), triangles=tuple(red.triangles),
        fixed=tuple(red.fixed), flippable=tuple(red.flippable), locks=tuple(red.locks),
        collinear=tuple(red.collinear), links=tuple(red.links), targets=dict(red.targets),
        planarity=dict(red.planarity),
        names=tuple(c.name for c in constraints),
        hard={c.name: bool(c.hard) for c in constraints},
        weight={c.name: float(c.weight) for c in constraints},
        support={c.name: support(c, F) for c in constraints},
        ties={c.name: (c.a, c.b) for c in constraints if c.type == "angle" and c.hard},
        lock_paths=_lock_paths(constraints),
        exact=frozenset(c.name for c in constraints
                        if c.mode == "exact" and c.type not in ("angle", "pin")),
        scale={c.name: float(c.scale) for c in constraints},
        anchors=tuple(_anchors(V, constraints, red)),
        labels={c.name: f"{c.type} '{c.name}'" for c in constraints},
        notes=_notes(constraints),
        warnings=tuple(_soft_weight_notes(constraints) + list(red.warnings)))


def support(c: Constraint, F) -> np.ndarray:
    """(k,) int64 sorted island vertices a constraint constrains (empty for angles and pins):
    what the collapse check measures and what flip reports call "next to"."""
    if c.type in ("line", "circle", "keep_shape"):
        return np.unique(np.asarray(c.vertices, dtype=np.int64))
    if c.type == "keep_region":
        return np.unique(np.asarray(F)[np.asarray(c.faces, dtype=np.int64)])
    if c.type == "rectangle":
        return np.unique(np.concatenate(side_paths(c)))
    return np.zeros(0, dtype=np.int64)


# UVs are written as float32 (2^-23 relative resolution): two pins closer than a few of its
# steps, relative to max(1, |uv|), are one point in the written layout.
PIN_COINCIDENCE = 4 * float(np.finfo(np.float32).eps)


def check_pinned_points(F, constraints, fixed) -> None:
    """Refuse a hard line, circle, kept shape, rectangle or kept region with two of its
    vertices pinned to one UV point. A straight chain through one point twice folds back on
    itself, a circle or a shape through it (a similarity of its 3D shape, ch. 3) has zero
    size, a region's triangles collapse: the solver would return that folded map, its rows
    satisfied.

    Parameters
    ----------
    F : (m,3) int island triangles
    constraints : the island's validated constraints
    fixed : FixedVertex list (pins, multi-chain rectangles' frame vertices)

    Raises
    ------
    ConstraintError naming the constraint and the pins (or frames) involved.
    """
    if len(fixed) < 2:
        return
    by_vertex = {}
    for p in fixed:
        by_vertex.setdefault(int(p.vertex), []).append(p)
    for c in constraints:
        if not c.hard or c.type in ("angle", "pin"):
            continue
        pins = [p for v in support(c, F).tolist() for p in by_vertex.get(v, ())]
        if len(pins) < 2:
            continue
        uv = np.array([p.uv for p in pins], dtype=np.float64)
        order = np.lexsort((uv[:, 1], uv[:, 0]))
        tol = PIN_COINCIDENCE * max(1.0, float(np.abs(uv).max()))
        # sorted by u: a coincident pair is within tol in u, so only neighbours in that
        # window need comparing (a few pins per chain; the window is almost always one)
        for a in range(len(order)):
            for b in range(a + 1, len(order)):
                i, j = pins[order[a]], pins[order[b]]
                if uv[order[b], 0] - uv[order[a], 0] > tol:
                    break
                if i.vertex != j.vertex and abs(uv[order[b], 1] - uv[order[a], 1]) <= tol:
                    names = list(dict.fromkeys([c.name, i.source, j.source]))
                    raise ConstraintError(
                        f"{c.type.replace('_', ' ')} {c.name!r} has vertices {i.vertex} and "
                        f"{j.vertex} pinned to the same UV point ({i.uv[0]:.6g}, "
                        f"{i.uv[1]:.6g}) (by {', '.join(map(repr, names[1:]))}): it would "
                        "fold onto that point; pin one of them elsewhere or unpin it", names)


def _lock_paths(constraints) -> dict:
    """name -> chain whose fitted direction a lock is measured on: a line's vertices, a
    rectangle's bottom side."""
    out = {}
    for c in constraints:
        if c.type == "line" and c.direction != "FREE":
            out[c.name] = np.asarray(c.vertices, dtype=np.int64)
        elif c.type == "rectangle" and c.axis_aligned and not is_multi_chain(c):
            out[c.name] = np.asarray(c.sides[0], dtype=np.int64)
    return out


def _anchors(V, constraints, red) -> list[tuple]:
    """(name, i, j, length) per hard exact circle, kept shape or rectangle: the edge whose
    3D target length fixes its scale in ARAP's global phase (ch. 6.2.2); with the
    similarity rows every other length then follows."""
    out = []
    for c in constraints:
        if not (c.hard and c.mode == "exact"):
            continue
        if c.type in ("circle", "keep_shape"):
            path = np.asarray(c.vertices, dtype=np.int64)
            if c.type == "keep_shape":
                q = red.targets[c.name]
                out.append((c.name, int(path[0]), int(path[1]), float(abs(q[1] - q[0]))))
            else:
                out.append((c.name, int(path[0]), int(path[1]),
                            float(np.linalg.norm(V[path[1]] - V[path[0]]))))
        elif c.type == "rectangle" and not is_multi_chain(c):   # a frame is fixed: sized
            s0 = np.asarray(c.sides[0], dtype=np.int64)
            L0 = np.linalg.norm(np.diff(V[s0], axis=0), axis=1)
            w, _ = rectangle_size(V, c)
            out.append((c.name, int(s0[0]), int(s0[1]), float(L0[0] * w / L0.sum())))
    return out


def _notes(constraints) -> dict:
    """Messages about what each family of methods does not honour, in constraint order."""
    conformal = [f"{c.type} '{c.name}': mode exact (lengths kept) is not supported by "
                 "LSCM, a conformal method; enforced as similar"
                 for c in constraints if c.mode == "exact" and c.type != "pin"]
    chains = [c.name for c in constraints
              if c.type in ("line", "circle", "keep_shape", "rectangle")]
    isometric = [f"{c.type} '{c.name}': mode exact applies to hard constraints; this soft "
                 "one keeps its shape only" for c in constraints
                 if c.mode == "exact" and c.type not in ("angle", "pin") and not c.hard]
    return {"conformal": tuple(conformal), "angles": tuple(chains),
            "isometric": tuple(isometric)}


def _soft_weight_notes(constraints) -> list[str]:
    """A note per soft weight above `MAX_SOFT_WEIGHT`, which is used instead (the weights
    themselves are checked by `validate`)."""
    return [f"{c.type} '{c.name}': weight {c.weight:.3g} is used as {MAX_SOFT_WEIGHT:.0e}, "
            "the stiffest soft weight the solve stays accurate with; make it hard to hold "
            "it exactly" for c in constraints
            if not c.hard and c.type != "pin" and c.weight > MAX_SOFT_WEIGHT]

