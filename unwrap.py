"""Unwrap orchestration shared by the operator and the batch command.

``solve_mesh`` reads an Object-Mode mesh, splits the selection into islands, solves each
island and places it; it writes nothing (``solve_arrays`` does the same on mesh arrays; the
steps it shares with ``enforce`` are in ``pipeline``). ``write_solution`` then writes exactly
the selected loops into the active UV map. Keeping the two apart is what lets a multi-object
operator solve everything first and leave every UV map untouched when anything fails.

Pins: UV-pinned loops of an island become fixed vertices (``b``/``bc``); pin constraints
(batch ``--constraints``, the Python API) are fixed vertices too. An island with any pin is
where its pins say and is never moved by placement. With exactly one pin the solver adds a
second pin on the boundary (farthest by geodesic distance, at its geodesic distance along
+u), so the pinned vertex stays put and the island keeps world-unit scale; this is reported
as a warning because only two pins fix rotation and scale.

Status: after placement the UVs are rounded to float32 exactly as they will be stored and
measured by `constraints.verify` — flips, degenerate triangles, spill, torn vertices and every
constraint (Blender pins included) from its definition. ``MeshSolution.status`` is "ok" or
"degraded" with ``problems`` naming each island's faults; a failure raises and writes nothing.

Progress and cancel: ``progress(done, total, phase)`` is called before each island's solve
(phase "solving island i of n"), before placement and before the check; it returning True
raises ``UnwrapCancelled`` there, between islands, so a cancelled unwrap has written nothing
(the operator shows these in Blender's progress and status bar, the batch on stderr).

Constraints: the mesh's stored constraints (``bridge.constraint_storage``), or the list passed
in, are resolved onto the islands (``constraints.chains.resolve``) and handed to each island's
solve; their residuals come back in ``MeshSolution.residuals``. Placement never rotates an
island whose constraints fix a direction in UV space (a line locked to U, V or an angle, an
axis-aligned rectangle): it is packed and fitted in place by scale and translation only.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import pipeline
from .bridge.islands import build_islands
from .pipeline import pin_constraints, placement_scale, verify_islands  # noqa: F401 (API)
from .solvers.errors import MeshError, UnwrapError
from .solvers.mesh import cross2
from .solve import solve_island
from .solvers.methods import METHODS, SolveInfo

PLACEMENTS = ("PACK", "IN_PLACE")
# PACK margins accepted: 0 <= margin < MAX_MARGIN (a quarter of the tile leaves room to pack)
MAX_MARGIN = 0.25

# IN_PLACE falls back to PACK when the previous UVs of an island span no area: the smallest
# principal variance below this fraction of the largest means collinear (float32 data).
_DEGENERATE_SPREAD = 1e-10


class UnwrapCancelled(UnwrapError):
    """The ``progress`` callback asked to stop; nothing has been written."""


def _report(progress, done: int, total: int, phase: str) -> None:
    """Call ``progress``; raise UnwrapCancelled when it returns True."""
    if progress is not None and progress(done, total, phase):
        raise UnwrapCancelled(f"cancelled while {phase}: UVs left unchanged")


@dataclass
class UnwrapSettings:
    method: str = "ARAP"          # key of solvers.methods.METHODS (the first: the default)
    placement: str = "PACK"       # "PACK" | "IN_PLACE"
    margin: float = 0.001         # PACK margin in UV units
    use_pins: bool = True         # Blender UV pins -> fixed vertices


@dataclass
class IslandSolution:
    V: np.ndarray                 # (n,3) island vertices
    F: np.ndarray                 # (m,3) island triangles
    UV: np.ndarray                # (n,2) after placement
    face_index: np.ndarray        # (m,) polygon index of each island triangle
    info: SolveInfo
    area3d: float = 0.0           # 3D surface area (for packing and area-weighted means)
    packed: bool = False          # placed by PACK (not kept by its pins, not fitted in place)
    locked: bool = False          # its constraints fix a direction: a packer must not turn it


@dataclass
class MeshSolution:
    loop_uv: np.ndarray           # (n_loops,2) float64: new UVs for masked loops, old elsewhere
    loop_mask: np.ndarray         # (n_loops,) bool: loops that get written
    islands: list[IslandSolution]
    metrics: dict                 # solvers.metrics.distortion over all islands
    time_s: float
    warnings: list[str] = field(default_factory=list)
    # {name, type, residual, satisfied, hard, note} per island-level constraint, in island
    # order, measured on the stored float32 UVs after placement (constraints.verify)
    residuals: list[dict] = field(default_factory=list)
    status: str = "ok"            # "ok" | "degraded" (constraints.verify)
    problems: list[str] = field(default_factory=list)
    # [(island, constraints, placement scale)] as measured: a later placement step (Blender's
    # packer) measures the written UVs again with them (pipeline.verify_islands)
    checks: list = field(default_factory=list, repr=False)


def _check_settings(settings: UnwrapSettings) -> None:
    if settings.method not in METHODS:
        raise UnwrapError(f"unknown method {settings.method!r}; available: {', '.join(METHODS)}")
    if settings.placement not in PLACEMENTS:
        raise UnwrapError(f"unknown placement {settings.placement!r}; use PACK or IN_PLACE")
    if not 0.0 <= settings.margin < MAX_MARGIN:
        raise UnwrapError(f"margin {settings.margin} out of range: use 0 <= margin < "
                          f"{MAX_MARGIN}")


def _degenerate(points: np.ndarray) -> bool:
    """True when 2D points are all coincident or collinear (no area to fit onto)."""
    if len(points) < 3 or not np.isfinite(points).all():
        return True
    eig = np.linalg.eigvalsh(np.cov(points.T))
    return not (eig[1] > 0 and eig[0] > _DEGENERATE_SPREAD * eig[1])


def _check_positions(arrays, mask: np.ndarray) -> None:
    """MeshError naming the first vertex of a selected face with a NaN or infinite
    coordinate (nothing downstream can use it)."""
    used = np.repeat(mask, arrays.face_sizes)
    verts = np.unique(arrays.corner_verts[used])
    bad = verts[~np.isfinite(arrays.positions[verts]).all(axis=1)]
    if len(bad):
        raise MeshError(f"vertex {int(bad[0])} has a NaN or infinite coordinate"
                        + (f" (and {len(bad) - 1} more)" if len(bad) > 1 else "")
                        + ": fix or delete it before unwrapping")


def _has_pin(constraints) -> bool:
    return any(c.type == "pin" and c.enabled for c in constraints or ())


def _fixes_orientation(constraints) -> bool:
    """True when an island's constraints fix a direction in UV space (placement keeps it)."""
    return any((c.type == "line" and c.direction != "FREE")
               or (c.type == "rectangle" and c.axis_aligned) for c in constraints or ())


def solve_mesh(mesh, settings: UnwrapSettings, face_mask: np.ndarray | None = None,
               constraints: list | None = None, progress=None) -> MeshSolution:
    """Unwrap the masked faces of an Object-Mode mesh. Writes NOTHING.

    Parameters
    ----------
    mesh : bpy.types.Mesh (Object-Mode data; sync Edit-Mode changes first)
    settings : UnwrapSettings
    face_mask : (n_polys,) bool faces to unwrap, default the polygon select flags
    constraints : mesh-level ``constraints.model.Constraint`` list used INSTEAD of the ones
        stored on the mesh (batch ``--constraints``); None reads the stored ones
    progress : optional ``progress(done, total, phase) -> bool``; True cancels (module doc)

    Returns
    -------
    MeshSolution

    Raises
    ------
    UnwrapError (MeshError) with a message for the user: empty selection, non-manifold,
    closed island, degenerate or duplicate faces, solver failures (naming the island);
    ConstraintError naming the constraint: a chain that is no longer one path or loop (edges
    deleted or dissolved), a vanished member attribute, contradictory constraints.
    UnwrapCancelled when ``progress`` returned True.
    """
    t0 = time.perf_counter()
    _check_settings(settings)
    from .bridge import mesh_data
    arrays = mesh_data.read_mesh(mesh)
    solution = solve_arrays(arrays, settings, face_mask, constraints, mesh, progress)
    solution.time_s = time.perf_counter() - t0
    return solution


def solve_arrays(arrays, settings: UnwrapSettings, face_mask: np.ndarray | None = None,
                 constraints: list | None = None, mesh=None, progress=None) -> MeshSolution:
    """``solve_mesh`` on ``bridge.mesh_data.MeshArrays`` (the batch's mesh files come this way,
    without a Blender mesh). Writes nothing.

    constraints : mesh-level constraints; None reads the ones stored on ``mesh`` (none when
    ``mesh`` is None). Raises what ``solve_mesh`` raises.
    """
    steps = solve_steps(arrays, settings, face_mask, constraints, mesh)
    while True:
        try:
            done, total, phase = next(steps)
        except StopIteration as stop:
            return stop.value
        _report(progress, done, total, phase)


def solve_steps(arrays, settings: UnwrapSettings, face_mask: np.ndarray | None = None,
                constraints: list | None = None, mesh=None):
    """``solve_arrays`` as a generator: yields ``(done, total, phase)`` before each island's
    solve, before placement and before the check, and returns the MeshSolution
    (``StopIteration.value``). Closing it between steps abandons the unwrap with nothing
    written: the Blender operator runs it step by step so that Esc can stop it."""
    t0 = time.perf_counter()
    _check_settings(settings)
    if not np.array_equal(arrays.loop_start, np.cumsum(arrays.face_sizes) - arrays.face_sizes):
        raise MeshError("mesh loops are not stored in polygon order")
    mask = pipeline.face_mask_of(arrays, face_mask)
    _check_positions(arrays, mask)
    islands = build_islands(arrays.positions, arrays.face_sizes, arrays.corner_verts,
                            arrays.corner_edges, arrays.seams, mask,
                            arrays.corner_tris, arrays.tri_faces)
    n_loops = len(arrays.corner_verts)
    old_uv = (np.zeros((n_loops, 2)) if arrays.uv is None
              else arrays.uv.astype(np.float64))
    pins = arrays.pins if settings.use_pins else np.zeros(n_loops, dtype=bool)
    warnings: list[str] = []
    per_island = pipeline.island_constraints(islands.islands, constraints,
                                             len(arrays.positions), len(arrays.face_sizes),
                                             warnings, mesh)
    solved = yield from _solve_islands(settings.method, islands.islands, per_island, pins,
                                       old_uv, warnings)
    total = len(islands.islands) + 2
    yield total - 2, total, "placing islands"
    unplaced = [s.UV for s in solved]
    areas = [pipeline.area3d(isl) for isl in islands.islands]
    # islands with pins stay where their pins put them; the others are placed
    stay = [len(s.pinned) > 0 or _has_pin(c) for s, c in zip(solved, per_island)]
    locked = [_fixes_orientation(c) for c in per_island]
    packed_ids: set[int] = set()
    placed = _place(settings, islands.islands, unplaced, stay, locked,
                    None if arrays.uv is None else old_uv, areas, warnings, packed_ids)

    loop_uv = old_uv.copy()
    results = []
    for i, (isl, s, UV, area) in enumerate(zip(islands.islands, solved, placed, areas)):
        pipeline.scatter(loop_uv, old_uv, isl, UV, s.pinned)
        results.append(IslandSolution(isl.V, isl.F, UV, isl.face_index, s.info, area,
                                      i in packed_ids, locked[i]))
    checks = [(isl, list(per_island[i]) + solved[i].pin_checks,
               placement_scale(unplaced[i], placed[i]))
              for i, isl in enumerate(islands.islands)]
    yield total - 1, total, "checking the result"
    status, problems, residuals = verify_islands(loop_uv, checks)
    return MeshSolution(loop_uv, islands.corner_island >= 0, results,
                        pipeline.metrics(results), time.perf_counter() - t0, warnings,
                        residuals, status, problems, checks)


@dataclass
class _Solved:
    UV: np.ndarray                # (n,2) the solver's layout, before placement
    info: SolveInfo
    pinned: np.ndarray            # (q,) pinned corners of the island
    pin_checks: list              # its Blender pins as pin constraints, for the check


def _solve_islands(method: str, islands, per_island, pins, old_uv, warnings):
    """Solve every island with its Blender pins (fixed vertices) and constraints; a
    generator yielding ``(done, total, phase)`` before each, returning the list of _Solved."""
    out = []
    for i, isl in enumerate(islands):
        yield (i, len(islands) + 2,
               f"solving island {i + 1} of {len(islands)} ({len(isl.F)} triangles)")
        b, bc, pinned = pipeline.island_pins(isl, pins, old_uv, i, warnings)
        UV, info = _solve_island(method, i, isl, b, bc, per_island[i])
        warnings.extend(f"island {i}: {w}" for w in info.warnings)
        taken = {c.name for c in per_island[i]}
        out.append(_Solved(UV, info, pinned, pin_constraints(isl, b, bc, taken)))
    return out


def _solve_island(method: str, index: int, island, b, bc, constraints):
    """The per-island solve (``solve.solve_island``); its errors name the island.

    Returns (UV (n,2), SolveInfo)."""
    try:
        return solve_island(method, island.V, island.F, b, bc,
                            constraints=constraints or None)
    except UnwrapError as err:
        raise pipeline.island_error(err, index, island) from err


def _place(settings: UnwrapSettings, islands, uvs: list, stay: list[bool],
           locked: list[bool], previous: np.ndarray | None, areas: list[float],
           warnings: list[str], packed_ids: set | None = None) -> list[np.ndarray]:
    """Placed layouts: islands that ``stay`` unchanged, the others fitted onto their
    ``previous`` corner UVs (IN_PLACE; scale and translation only when ``locked``) or packed
    into the unit square (PACK, and IN_PLACE islands whose previous UVs span no area; their
    indices are added to ``packed_ids``)."""
    placed = list(uvs)
    to_pack = []
    for i, isl in enumerate(islands):
        if stay[i]:
            continue
        if settings.placement != "IN_PLACE":
            to_pack.append(i)
            continue
        dst = None if previous is None else previous[isl.corners]
        if dst is None or _degenerate(dst):
            warnings.append(f"island {i}: previous UVs have no area; packed instead of "
                            "kept in place")
            to_pack.append(i)
        elif locked[i]:
            placed[i] = _fit_scale_translation(uvs[i], isl.corner_vertex, dst)
        else:
            from .solvers.placement import fit_similarity
            scale, R, t = fit_similarity(uvs[i][isl.corner_vertex], dst)
            placed[i] = scale * uvs[i] @ R.T + t
    if packed_ids is not None:
        packed_ids.update(to_pack)
    if to_pack:
        packed = _pack([uvs[i] for i in to_pack], [islands[i].F for i in to_pack],
                       [areas[i] for i in to_pack], settings.margin,
                       [locked[i] for i in to_pack])
        for i, UV in zip(to_pack, packed):
            placed[i] = UV
    return placed


def _fit_scale_translation(UV: np.ndarray, corner_vertex: np.ndarray,
                           dst: np.ndarray) -> np.ndarray:
    """``s UV + t`` fitted to the previous corner UVs ``dst`` by least squares (no rotation),
    for islands whose constraints fix directions. Falls back to s = 1 when the fit is not
    positive (previous UVs mirrored or unrelated)."""
    src = UV[corner_vertex]
    S, D = src - src.mean(axis=0), dst - dst.mean(axis=0)
    var = float(np.sum(S * S))
    scale = float(np.sum(S * D)) / var if var > 0 else 1.0
    if not scale > 0:
        scale = 1.0
    return scale * (UV - src.mean(axis=0)) + dst.mean(axis=0)


def _pack(uvs, faces, areas3d, margin: float, locked: list[bool]) -> list[np.ndarray]:
    """``solvers.placement.pack_islands``, except that ``locked`` islands keep their rotation.

    pack_islands turns every island to its minimum-area rectangle. A locked island is packed
    as a stand-in square (its bounding box's longer side, two triangles, with a 3D area that
    gives it the island's texel density): a square's minimum-area rectangle is itself, so the
    stand-in is only moved and scaled (or turned by a multiple of 90°, which a square does
    not show); the island is then placed in the stand-in's square, unrotated.
    """
    from .solvers.placement import pack_islands
    proxies, proxy_faces, proxy_areas, boxes = [], [], [], []
    square_F = np.array([[0, 1, 2], [0, 2, 3]])
    for UV, F, a3, lock in zip(uvs, faces, areas3d, locked):
        if not lock:
            proxies.append(UV)
            proxy_faces.append(F)
            proxy_areas.append(a3)
            boxes.append(None)
            continue
        lo, hi = UV.min(axis=0), UV.max(axis=0)
        side = float((hi - lo).max())
        t = UV[F]
        a_uv = 0.5 * float(np.abs(cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum())
        if not (side > 0 and a_uv > 0):
            raise UnwrapError("an island with locked directions has zero UV area: cannot pack")
        proxies.append(lo + side * np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]))
        proxy_faces.append(square_F)
        # same density: scale sqrt(a3 / a_uv) for the island = sqrt(a3' / side²) for the square
        proxy_areas.append(a3 * side * side / a_uv)
        boxes.append((lo, side))
    packed = pack_islands(proxies, proxy_faces, proxy_areas, margin)
    out = []
    for UV, P, box in zip(uvs, packed, boxes):
        if box is None:
            out.append(P)
            continue
        lo, side = box
        p_lo, p_side = P.min(axis=0), float((P.max(axis=0) - P.min(axis=0)).max())
        out.append(p_lo + (UV - lo) * (p_side / side))
    return out


def write_solution(mesh, solution: MeshSolution) -> None:
    """Write ``solution.loop_uv`` for exactly the masked loops into the active UV map
    (``pipeline.write_solution``: unmasked loops keep their bytes)."""
    pipeline.write_solution(mesh, solution)
