"""Independent check of a layout as it is stored: status ``ok`` or ``degraded``, pure numpy.

A solver's own residuals measure the rows it was given, before placement, in float64: a row
built wrongly, a placement that moves a pinned island or a rounding to float32 would all pass
unseen. This module measures what the artist gets — the float32 UVs as written, after
placement — from the constraint *definitions* and the 3D mesh alone. It never reads the rows
of `constraints.reduce`, their flat targets or the solver's report; every target it needs
(a chain's best-fit plane, a region's projection, a rectangle's aspect) it derives again.

What makes an island ``degraded`` (each listed in `IslandCheck.problems`):

- flipped triangles (signed UV area < 0 for a counter-clockwise face) and degenerate ones
  (flat at float32 resolution: UV height below the rounding of the stored coordinates);
- the boundary crossing itself (spill);
- a vertex whose face corners were written to different UVs (a torn island);
- a hard constraint out of tolerance; soft constraints are measured and listed, never a
  problem (they are allowed to lose to the energy).

Tolerances. A hard constraint solved exactly in double precision measures below 1e-10
(`residuals.TOLERANCE` = 1e-6 leaves four orders of margin, a thousandth of a texel on a 1k
texture). Storing float32 adds at most 2^-24 |u| to each coordinate, so a chain of UV length
l measured on coordinates up to U moves by up to sqrt(2) 2^-24 U per vertex; the fitted line
or circle can tilt or shift by a few times that: `8 * 2^-24 * U / l` is added to the
relative tolerance (radians for directions and corners; degrees for angle constraints).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import Constraint, Residual
from .rectangle import is_multi_chain, rectangle_frame
from .residuals import (TOLERANCE, TOLERANCE_DEGREES, fitted_direction, procrustes, roundness,
                        straightness)
from .residuals import _poly_length as _length, _z

STATUSES = ("ok", "degraded", "failed")
# float32 unit roundoff: a stored coordinate u carries an error up to F32 * |u|
F32 = 2.0 ** -24
# rounding allowance per unit of U / l (see the module docstring)
ROUNDING_FACTOR = 8.0
# a triangle is degenerate when its UV height is below this many float32 roundings of U
DEGENERATE_HEIGHTS = 4.0
# A triangle whose UV image is this many times longer than wide, relative to its 3D shape
# (sigma1 / sigma2 of the 3D -> UV Jacobian), shows its texture as a smear along one line:
# not flat in float32, so not `degenerate`, but broken all the same. Distortion refinement
# from a crushed start leaves such slivers (aspect up to 1e6 measured) with no flip.
CRUSHED_ASPECT = 1e4
_DIRECTION = {"U": 0.0, "V": np.pi / 2}
_MAX_LISTED = 5


@dataclass
class IslandCheck:
    """What `check_island` measured on one island.

    flipped, degenerate, crushed : triangle counts (crushed: squashed more than
    `CRUSHED_ASPECT` to one against their 3D shape); spill : the UV boundary crosses itself;
    torn : vertices whose corners carry different UVs; residuals : one Residual per
    constraint (hard and soft), `satisfied` against the float32 tolerance;
    problems : one sentence per thing wrong (empty when the island is ok).
    """
    flipped: int = 0
    degenerate: int = 0
    crushed: int = 0
    spill: bool = False
    torn: int = 0
    residuals: list[Residual] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def status(self) -> str:
        return "degraded" if self.problems else "ok"


def _undirected(err: float, period: float = np.pi) -> float:
    e = err % period
    return float(min(e, period - e))


def plane_projection(P: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(k,) complex: points P (k,3) projected onto their least-squares plane, in a
    right-handed frame whose normal points along `up` (so counter-clockwise faces stay
    counter-clockwise)."""
    c = P - P.mean(axis=0)
    _, _, Vt = np.linalg.svd(c, full_matrices=False)
    e1, n = Vt[0], Vt[2]
    if float(n @ up) < 0:
        n = -n
    e2 = np.cross(n, e1)
    return c @ e1 + 1j * (c @ e2)


def _up(V, F, verts) -> np.ndarray:
    touching = np.isin(F, verts).any(axis=1)
    T = V[F[touching]]
    return np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]).sum(axis=0)


def _chain(c: Constraint) -> tuple[np.ndarray, bool]:
    """(k,) vertex path and whether it is closed (a repeated first vertex is dropped)."""
    v = np.asarray(c.vertices, dtype=np.int64)
    if c.type == "circle":
        return (v[:-1] if len(v) > 3 and v[0] == v[-1] else v), True
    if len(v) > 2 and v[0] == v[-1]:
        return v[:-1], True
    return v, False


def _target_length(V, F, c: Constraint) -> float:
    """The UV length an exact constraint asks for, before the `scale` factor: the 3D length
    of a line or circle, the projected length of a kept shape, a rectangle's perimeter."""
    if c.type == "rectangle":
        w, h = _rectangle_size(V, c)
        return 2 * (w + h)
    path, closed = _chain(c)
    if c.type == "keep_shape":
        return _length(plane_projection(V[path], _up(V, F, path)), closed)
    P = V[path]
    D = np.diff(np.vstack([P, P[:1]]) if closed else P, axis=0)
    return float(np.linalg.norm(D, axis=1).sum())


def _rectangle_size(V, c: Constraint) -> tuple[float, float]:
    if len(c.size):
        return float(c.size[0]), float(c.size[1])
    L = [float(np.linalg.norm(np.diff(V[np.asarray(s, dtype=np.int64)], axis=0),
                              axis=1).sum()) for s in c.sides]
    return (L[0] + L[2]) / 2, (L[1] + L[3]) / 2


def _rounding(UV, idx, length: float) -> float:
    """The float32 allowance 8 * 2^-24 * U / l for the vertices `idx` of UV length l."""
    U = float(np.abs(UV[np.asarray(idx, dtype=np.int64)]).max(initial=0.0))
    return ROUNDING_FACTOR * F32 * max(U, 1e-30) / length if length > 0 else np.inf


def _measure_line(UV, c: Constraint) -> tuple[float, float, str]:
    z = _z(UV, c.vertices)
    length = _length(z)
    r, note = straightness(z), ""
    theta = (_DIRECTION.get(c.direction) if c.direction != "ANGLE"
             else np.radians(c.direction_degrees))
    if theta is not None and length > 0:
        err = _undirected(np.angle(fitted_direction(z)) - theta)
        note = f"direction off by {np.degrees(err):.3g} deg"
        r = max(r, err)
    return r, _rounding(UV, c.vertices, length), note


def _measure_rectangle(V, UV, c: Constraint) -> tuple[float, float, str]:
    """Sides straight, corners square, aspect as asked, bottom along U when axis aligned;
    sides of several chains: their vertices where the frame puts them, up to a similarity."""
    if is_multi_chain(c):
        return _measure_frame(V, UV, c)
    zs = [_z(UV, s) for s in c.sides]
    dirs = [fitted_direction(z) for z in zs]
    corner = max(_undirected(np.angle(dirs[(k + 1) % 4] / dirs[k]) - np.pi / 2)
                 for k in range(4))
    r = max(max(straightness(z) for z in zs), corner)
    notes = [f"worst corner off by {np.degrees(corner):.3g} deg"]
    w, h = _rectangle_size(V, c)
    # chord lengths between the corners: a rectangle's width and height in UV
    width = (abs(zs[0][-1] - zs[0][0]) + abs(zs[2][-1] - zs[2][0])) / 2
    height = (abs(zs[1][-1] - zs[1][0]) + abs(zs[3][-1] - zs[3][0])) / 2
    if width > 0 and height > 0:
        aspect = abs((width / height) / (w / h) - 1)
        notes.append(f"aspect {width / height:.6g} for {w / h:.6g}")
        r = max(r, aspect)
    if c.axis_aligned:
        err = _undirected(np.angle(dirs[0]), np.pi / 2)
        notes.append(f"axis error {np.degrees(err):.3g} deg")
        r = max(r, err)
    total = sum(_length(z) for z in zs)
    verts = np.concatenate([np.asarray(s, dtype=np.int64) for s in c.sides])
    # the shortest side sets the rounding of its direction
    shortest = min(_length(z) for z in zs)
    return r, _rounding(UV, verts, min(shortest, total)), "; ".join(notes)


def _measure_frame(V, UV, c: Constraint) -> tuple[float, float, str]:
    """A rectangle of chains (ch. 8.4): the Procrustes residual of its labelled vertices
    against `rectangle_frame` (straight sides, square corners, gaps and aspect at once)."""
    verts, target, _ = rectangle_frame(V, c.sides, c.size)
    z = _z(UV, verts)
    r = procrustes(z, target[:, 0] + 1j * target[:, 1])
    size = float(np.abs(z - z.mean()).max()) * 2
    return r, _rounding(UV, verts, size), "frame of several chains per side"


def _measure_region(V, F, UV, c: Constraint) -> tuple[float, float, str, float]:
    """Procrustes of the region's UVs against its own best-fit-plane projection."""
    faces = np.asarray(c.faces, dtype=np.int64)
    verts = np.unique(F[faces])
    target = plane_projection(V[verts], _up(V, F[faces], verts))
    z = _z(UV, verts)
    zc, tc = z - z.mean(), target - target.mean()
    a = np.vdot(tc, zc) / np.vdot(tc, tc).real
    size = 2 * float(np.abs(zc).max())
    r = float(np.abs(zc - a * tc).max() / size) if size > 0 else np.inf
    return r, _rounding(UV, verts, size), "", float(abs(a))


def _measure(V, F, UV, c: Constraint, lines: dict) -> tuple[float, float, str, float | None]:
    """(residual, float32 allowance, note, UV/target length ratio or None) of constraint c."""
    if c.type == "line":
        return (*_measure_line(UV, c), None)
    if c.type == "circle":
        path, _ = _chain(c)
        z = _z(UV, path)
        return roundness(z), _rounding(UV, path, _length(z, True) / (2 * np.pi)), "", None
    if c.type == "keep_shape":
        path, closed = _chain(c)
        z = _z(UV, path)
        target = plane_projection(V[path], _up(V, F, path))
        return procrustes(z, target), _rounding(UV, path, _length(z, closed)), "", None
    if c.type == "keep_region":
        return _measure_region(V, F, UV, c)
    if c.type == "rectangle":
        return (*_measure_rectangle(V, UV, c), None)
    if c.type == "angle":
        za, zb = _z(UV, lines[c.a].vertices), _z(UV, lines[c.b].vertices)
        err = np.degrees(_undirected(np.angle(fitted_direction(zb) / fitted_direction(za))
                                     - np.radians(c.degrees)))
        allowance = np.degrees(max(_rounding(UV, lines[c.a].vertices, _length(za)),
                                   _rounding(UV, lines[c.b].vertices, _length(zb))))
        return float(err), allowance, "", None
    if c.type == "pin":
        size = float(np.ptp(UV, axis=0).max()) or 1.0
        dist = float(np.linalg.norm(UV[c.vertex] - np.asarray(c.uv, dtype=np.float64)))
        return dist / size, _rounding(UV, [c.vertex], size), "", None
    raise ValueError(f"unknown constraint type {c.type!r}")


def _exact_ratio(V, F, UV, c: Constraint, region_ratio) -> float | None:
    """UV length / (3D target length * scale) of a hard exact constraint, else None."""
    if not (c.hard and c.mode == "exact") or c.type in ("angle", "pin"):
        return None
    if c.type == "keep_region":
        return region_ratio / c.scale
    if c.type == "rectangle" and is_multi_chain(c):
        return None                 # the frame is fixed at its 3D size, `_measure_frame`
    if c.type == "rectangle":
        uv_len = sum(_length(_z(UV, s)) for s in c.sides)
    else:
        path, closed = _chain(c)
        uv_len = _length(_z(UV, path), closed)
    return uv_len / (c.scale * _target_length(V, F, c))


def constraint_checks(V, F, UV, constraints: list[Constraint],
                      placement_scale: float = 1.0) -> list[Residual]:
    """One Residual per enabled constraint of an island, measured on UV as given.

    Parameters
    ----------
    V : (n,3) float64 island vertices, F : (m,3) int island triangles
    UV : (n,2) float64 the layout (the stored float32 values, widened)
    constraints : island-level constraints (island-vertex paths, island faces)
    placement_scale : the factor placement multiplied the solved layout by; an exact
        constraint's UV lengths must be its 3D lengths * `scale` * this factor
    """
    lines = {c.name: c for c in constraints if c.type == "line"}
    out = []
    for c in constraints:
        if not c.enabled:
            continue
        r, allowance, note, region_ratio = _measure(V, F, UV, c, lines)
        ratio = _exact_ratio(V, F, UV, c, region_ratio)
        if ratio is not None:
            ratio /= placement_scale
            note = (note + "; " if note else "") + f"length ratio {ratio:.7g}"
            r = max(r, abs(ratio - 1))
        r = float(r) if np.isfinite(r) else float("inf")
        tol = (TOLERANCE_DEGREES if c.type == "angle" else TOLERANCE) + allowance
        out.append(Residual(c.name, c.type, r, bool(r <= tol), note))
    return out


def triangle_checks(UV: np.ndarray, F: np.ndarray) -> tuple[int, int]:
    """(flipped, degenerate) triangle counts of a layout.

    Degenerate: UV height (2 area / longest edge) at or below DEGENERATE_HEIGHTS float32
    roundings of the island's largest coordinate — flat as stored, whatever its sign.
    Flipped: signed area < 0 and not degenerate.
    """
    T = UV[np.asarray(F, dtype=np.int64)]
    e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]
    signed = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    edges = np.stack([e1, e2, T[:, 2] - T[:, 1]], axis=1)
    longest = np.linalg.norm(edges, axis=2).max(axis=1)
    U = max(float(np.abs(UV).max(initial=0.0)), 1e-30)
    with np.errstate(divide="ignore", invalid="ignore"):
        height = np.where(longest > 0, np.abs(signed) / longest, 0.0)
    degenerate = ~(height > DEGENERATE_HEIGHTS * F32 * U)
    flipped = (signed < 0) & ~degenerate
    return int(flipped.sum()), int(degenerate.sum())


def crushed_triangles(V, F, UV) -> int:
    """Triangles neither flipped nor flat whose 3D -> UV Jacobian has sigma1 / |sigma2| above
    `CRUSHED_ASPECT` (flipped and degenerate ones are counted by `triangle_checks`).

    The aspect is scale-free, so J is taken up to the positive factor 1 / det of the 3D
    edge matrix (its adjugate instead of its inverse) on coordinates divided by their size:
    no inverse to overflow on tiny or huge meshes.
    """
    from ..solvers.metrics import singular_values
    from ..solvers.mesh import MeshGeometry
    V = np.asarray(V, dtype=np.float64)
    UV = np.asarray(UV, dtype=np.float64)
    W = MeshGeometry(V / max(float(np.abs(V).max(initial=0.0)), 1e-300), F).local_coordinates
    T = UV[np.asarray(F, dtype=np.int64)] / max(float(np.abs(UV).max(initial=0.0)), 1e-300)
    dU = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]], axis=2)     # columns: uv edges
    adj = np.empty((len(W), 2, 2))                                     # adj of [w1 w2]
    adj[:, 0, 0], adj[:, 0, 1] = W[:, 2].imag, -W[:, 2].real
    adj[:, 1, 0], adj[:, 1, 1] = -W[:, 1].imag, W[:, 1].real
    s = singular_values(dU @ adj)
    with np.errstate(invalid="ignore"):
        crushed = (s[:, 1] > 0) & (s[:, 0] > CRUSHED_ASPECT * s[:, 1])
    return int(crushed.sum())


def _names(items: list[str]) -> str:
    more = len(items) - _MAX_LISTED
    return ", ".join(items[:_MAX_LISTED]) + (f" and {more} more" if more > 0 else "")


def check_island(V, F, corner_uv, corner_vertex, constraints: list[Constraint] | None = None,
                 placement_scale: float = 1.0) -> IslandCheck:
    """Measure one island as stored.

    Parameters
    ----------
    V : (n,3) float64 island vertices, F : (m,3) int island triangles (counter-clockwise)
    corner_uv : (k,2) the island's face-corner UVs as written (float32 values)
    corner_vertex : (k,) int island vertex of each corner
    constraints : island-level constraints, or None
    placement_scale : see `constraint_checks`

    Returns
    -------
    IslandCheck (status "ok" when nothing is wrong)
    """
    from ..solvers.metrics import boundary_self_intersects
    from ..solvers.mesh import MeshGeometry
    corner_uv = np.asarray(corner_uv, dtype=np.float64)
    corner_vertex = np.asarray(corner_vertex, dtype=np.int64)
    check = IslandCheck()
    if not np.isfinite(corner_uv).all():
        check.problems.append(f"{int((~np.isfinite(corner_uv)).any(axis=1).sum())} UVs are "
                              "not finite numbers")
        return check
    UV = np.zeros((len(V), 2))
    UV[corner_vertex] = corner_uv
    spread = np.abs(corner_uv - UV[corner_vertex]).max(axis=1)
    U = max(float(np.abs(corner_uv).max(initial=0.0)), 1e-30)
    check.torn = int(len(np.unique(corner_vertex[spread > 2 * F32 * U])))
    if check.torn:
        check.problems.append(f"{check.torn} vertices have corners written to different UVs")
    check.flipped, check.degenerate = triangle_checks(UV, F)
    if check.flipped:
        check.problems.append(f"{check.flipped} flipped triangles")
    if check.degenerate:
        check.problems.append(f"{check.degenerate} degenerate (zero-area) triangles")
    check.crushed = crushed_triangles(V, F, UV)
    if check.crushed:
        check.problems.append(f"{check.crushed} triangles crushed more than "
                              f"{CRUSHED_ASPECT:.0e} to one (their texture smears)")
    check.spill = bool(boundary_self_intersects(UV, MeshGeometry(V, F).boundary_halfedges))
    if check.spill:
        check.problems.append("the island's boundary overlaps itself")
    check.residuals = constraint_checks(V, F, UV, constraints or [], placement_scale)
    hard = {c.name for c in constraints or () if c.hard}
    missed = [f"{r.type} '{r.name}' (residual {r.residual:.2g})" for r in check.residuals
              if r.name in hard and not r.satisfied]
    if missed:
        check.problems.append(f"not within tolerance: {_names(missed)}")
    return check
