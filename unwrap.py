"""Unwrap orchestration shared by the operator and the batch command.

``solve_mesh`` reads an Object-Mode mesh, splits the selection into islands, solves each
island and places it; it writes nothing. ``write_solution`` then writes exactly the selected
loops into the active UV map. Keeping the two apart is what lets a multi-object operator
solve everything first and leave every UV map untouched when anything fails.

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

from .bridge import mesh_data
from .bridge.islands import build_islands
from .solvers.errors import ConstraintError, ConstraintInputError, MeshError, UnwrapError
from .solvers.mesh import cross2
from .solve import solve_island
from .solvers.methods import METHODS, SolveInfo

PLACEMENTS = ("PACK", "IN_PLACE")
# PACK margins accepted: 0 <= margin < MAX_MARGIN (a quarter of the tile leaves room to pack)
MAX_MARGIN = 0.25

# IN_PLACE falls back to PACK when the previous UVs of an island span no area: the smallest
# principal variance below this fraction of the largest means collinear (float32 data).
_DEGENERATE_SPREAD = 1e-10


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


def _check_settings(settings: UnwrapSettings) -> None:
    if settings.method not in METHODS:
        raise UnwrapError(f"unknown method {settings.method!r}; available: {', '.join(METHODS)}")
    if settings.placement not in PLACEMENTS:
        raise UnwrapError(f"unknown placement {settings.placement!r}; use PACK or IN_PLACE")
    if not 0.0 <= settings.margin < MAX_MARGIN:
        raise UnwrapError(f"margin {settings.margin} out of range: use 0 <= margin < "
                          f"{MAX_MARGIN}")


def _area3d(V: np.ndarray, F: np.ndarray) -> float:
    from .solvers.mesh import MeshGeometry
    return float(MeshGeometry(V, F).areas.sum())


def _degenerate(points: np.ndarray) -> bool:
    """True when 2D points are all coincident or collinear (no area to fit onto)."""
    if len(points) < 3 or not np.isfinite(points).all():
        return True
    eig = np.linalg.eigvalsh(np.cov(points.T))
    return not (eig[1] > 0 and eig[0] > _DEGENERATE_SPREAD * eig[1])


def _island_pins(island, pins: np.ndarray, old_uv: np.ndarray, index: int, warnings: list[str]):
    """Pinned island vertices ``b`` and their UVs ``bc`` from the pinned loops of an island."""
    pinned = island.corners[pins[island.corners]]
    if len(pinned) == 0:
        return None, None, pinned
    verts = island.corner_vertex[np.searchsorted(island.corners, pinned)]
    b, first = np.unique(verts, return_index=True)
    bc = old_uv[pinned[first]]
    # several pinned loops of one vertex with different UVs: the first one wins
    if len(b) < len(pinned) and not np.array_equal(old_uv[pinned], bc[np.searchsorted(b, verts)]):
        warnings.append(f"island {index}: pinned loops of one vertex have different UVs; "
                        "the lowest loop's UV is used as the pin")
    return b, bc, pinned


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


def _with_prefix(err: UnwrapError, prefix: str) -> UnwrapError:
    """The same kind of error with ``prefix`` before its message (names kept)."""
    new = type(err)(prefix + str(err))
    if hasattr(err, "names"):
        new.names = err.names
    return new


def solve_mesh(mesh, settings: UnwrapSettings, face_mask: np.ndarray | None = None,
               constraints: list | None = None) -> MeshSolution:
    """Unwrap the masked faces of an Object-Mode mesh. Writes NOTHING.

    Parameters
    ----------
    mesh : bpy.types.Mesh (Object-Mode data; sync Edit-Mode changes first)
    settings : UnwrapSettings
    face_mask : (n_polys,) bool faces to unwrap, default the polygon select flags
    constraints : mesh-level ``constraints.model.Constraint`` list used INSTEAD of the ones
        stored on the mesh (batch ``--constraints``); None reads the stored ones

    Returns
    -------
    MeshSolution

    Raises
    ------
    UnwrapError (MeshError) with a message for the user: empty selection, non-manifold,
    closed island, degenerate or duplicate faces, solver failures (naming the island);
    ConstraintError naming the constraint: a chain that is no longer one path or loop (edges
    deleted or dissolved), a vanished member attribute, contradictory constraints.
    """
    t0 = time.perf_counter()
    _check_settings(settings)
    arrays = mesh_data.read_mesh(mesh)
    n_loops = len(arrays.corner_verts)
    if not np.array_equal(arrays.loop_start, np.cumsum(arrays.face_sizes) - arrays.face_sizes):
        raise MeshError("mesh loops are not stored in polygon order")
    mask = arrays.face_select if face_mask is None else np.asarray(face_mask, dtype=bool)
    if mask.shape != arrays.face_sizes.shape:
        raise UnwrapError(f"face mask has {mask.size} entries for {len(arrays.face_sizes)} faces")
    _check_positions(arrays, mask)
    islands = build_islands(arrays.positions, arrays.face_sizes, arrays.corner_verts,
                            arrays.corner_edges, arrays.seams, mask,
                            arrays.corner_tris, arrays.tri_faces)
    old_uv = (np.zeros((n_loops, 2)) if arrays.uv is None
              else arrays.uv.astype(np.float64))
    pins = arrays.pins if settings.use_pins else np.zeros(n_loops, dtype=bool)
    warnings: list[str] = []
    per_island = _island_constraints(mesh, islands.islands, constraints, warnings)

    solved = []     # (island, UV, info, pinned loops)
    pin_checks = []  # Blender pins of each island, as pin constraints for the check
    for i, isl in enumerate(islands.islands):
        b, bc, pinned = _island_pins(isl, pins, old_uv, i, warnings)
        try:
            UV, info = solve_island(settings.method, isl.V, isl.F, b, bc,
                                    constraints=per_island[i] or None)
        except UnwrapError as err:
            raise _with_prefix(err, f"island {i} (face {int(isl.face_index.min())}): ") from err
        warnings.extend(f"island {i}: {w}" for w in info.warnings)
        solved.append((isl, UV, info, pinned))
        pin_checks.append(pin_constraints(isl, b, bc, {c.name for c in per_island[i]}))
    unplaced = [UV for _, UV, _, _ in solved]

    areas = [_area3d(isl.V, isl.F) for isl in islands.islands]
    # Placement of the islands without pins (pinned ones stay where their pins put them).
    to_pack = []
    for i, (isl, UV, info, pinned) in enumerate(solved):
        if len(pinned) or _has_pin(per_island[i]):
            continue
        if settings.placement == "IN_PLACE":
            dst = old_uv[isl.corners]
            if arrays.uv is None or _degenerate(dst):
                warnings.append(f"island {i}: previous UVs have no area; packed instead of "
                                "kept in place")
                to_pack.append(i)
                continue
            if _fixes_orientation(per_island[i]):
                solved[i] = (isl, _fit_scale_translation(UV, isl.corner_vertex, dst), info,
                             pinned)
                continue
            from .solvers.placement import fit_similarity
            scale, R, t = fit_similarity(UV[isl.corner_vertex], dst)
            solved[i] = (isl, scale * UV @ R.T + t, info, pinned)
        else:
            to_pack.append(i)
    if to_pack:
        locked = [_fixes_orientation(per_island[i]) for i in to_pack]
        packed = _pack([solved[i][1] for i in to_pack], [solved[i][0].F for i in to_pack],
                       [areas[i] for i in to_pack],
                       settings.margin, locked)
        for i, UV in zip(to_pack, packed):
            isl, _, info, pinned = solved[i]
            solved[i] = (isl, UV, info, pinned)

    loop_uv = old_uv.copy()
    loop_mask = islands.corner_island >= 0
    results = []
    for (isl, UV, info, pinned), area in zip(solved, areas):
        loop_uv[isl.corners] = UV[isl.corner_vertex]
        # pinned loops keep their stored UV bit for bit
        loop_uv[pinned] = old_uv[pinned]
        results.append(IslandSolution(isl.V, isl.F, UV, isl.face_index, info, area))
    metrics = _metrics(results)
    checks = [(isl, list(per_island[i]) + pin_checks[i],
               placement_scale(unplaced[i], solved[i][1]))
              for i, isl in enumerate(islands.islands)]
    status, problems, residuals = verify_islands(loop_uv, checks)
    return MeshSolution(loop_uv, loop_mask, results, metrics, time.perf_counter() - t0, warnings,
                        residuals, status, problems)


def pin_constraints(island, b, bc, taken=frozenset()) -> list:
    """Blender UV pins ``b`` (island vertices), ``bc`` (their UVs) as pin constraints named
    "UV pin <mesh vertex>" (primed when the name is taken): the constraint form the check
    and the enforce solver take."""
    if b is None:
        return []
    from .constraints.model import Constraint
    out = []
    for v, p in zip(b, bc):
        name = f"UV pin {int(island.vert_index[v])}"
        while name in taken:
            name += "'"
        out.append(Constraint("pin", name, vertex=int(v), uv=(float(p[0]), float(p[1]))))
    return out


def placement_scale(before: np.ndarray, after: np.ndarray) -> float:
    """The factor a similarity placement multiplied a layout by: |after - mean| / |before -
    mean| (exact for a similarity; 1 for an island that was not moved)."""
    a = np.linalg.norm(after - after.mean(axis=0))
    b = np.linalg.norm(before - before.mean(axis=0))
    return float(a / b) if b > 0 else 1.0


def verify_islands(loop_uv: np.ndarray, checks: list) -> tuple[str, list[str], list[dict]]:
    """Measure islands as they will be stored (float32) with `constraints.verify`.

    Parameters
    ----------
    loop_uv : (L,2) float64 UVs about to be written (rounded to float32 here, as Blender does)
    checks : [(island, constraints, placement scale)] with island.V, F, corners,
        corner_vertex, face_index (bridge.islands.Island or enforce's UV islands)

    Returns
    -------
    status ("ok" | "degraded"), problems (one line per fault, naming the island), residual
    dicts {name, type, residual, satisfied, hard, note} in island order.
    """
    from .constraints.verify import check_island
    stored = loop_uv.astype(np.float32).astype(np.float64)
    problems, residuals = [], []
    for i, (isl, cons, scale) in enumerate(checks):
        check = check_island(isl.V, isl.F, stored[isl.corners], isl.corner_vertex, cons, scale)
        where = f"island {i} (face {int(isl.face_index.min())})"
        problems.extend(f"{where}: {p}" for p in check.problems)
        hard = {c.name: c.hard for c in cons}
        residuals.extend({"name": r.name, "type": r.type, "residual": float(r.residual),
                          "satisfied": bool(r.satisfied), "hard": bool(hard[r.name]),
                          "note": r.note} for r in check.residuals)
    return ("degraded" if problems else "ok"), problems, residuals


def _island_constraints(mesh, islands, constraints, warnings: list[str]) -> list[list]:
    """Island-level constraint lists (one per island) of the stored or given constraints."""
    notes: list[str] = []
    if constraints is None:
        from .bridge.constraint_storage import read_constraints
        constraints, notes = read_constraints(mesh)
    if not constraints:
        warnings.extend(notes)
        return [[] for _ in islands]
    from .constraints.chains import IslandTopology, resolve
    topologies = [IslandTopology(F=isl.F, mesh_vertex=isl.vert_index,
                                 face_index=isl.face_index) for isl in islands]
    try:
        # the mesh's counts: an index beyond the mesh is an error, not "outside the selection"
        per_island, resolve_notes = resolve(list(constraints), topologies,
                                            len(mesh.vertices), len(mesh.polygons))
    except ConstraintError as err:
        # a constraint that does not fit this mesh is bad input, not a failed solve
        raise ConstraintInputError(str(err), err.names) from err
    warnings.extend(notes + resolve_notes)
    return per_island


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


def _metrics(results: list[IslandSolution]) -> dict:
    """solvers.metrics.distortion over all islands, labelled per face."""
    from .solvers.metrics import distortion
    offsets = np.cumsum([0] + [len(r.V) for r in results])
    V = np.vstack([r.V for r in results])
    F = np.vstack([r.F + o for r, o in zip(results, offsets)])
    UV = np.vstack([r.UV for r in results])
    labels = np.concatenate([np.full(len(r.F), k) for k, r in enumerate(results)])
    return distortion(V, F, UV, labels)


def write_solution(mesh, solution: MeshSolution) -> None:
    """Write ``solution.loop_uv`` for exactly the masked loops into the active UV map.

    Creates 'UVMap' if the mesh has none. Unmasked loops are written back with their own
    float32 bytes, so they are byte-identical; selection and pins are not touched.
    """
    if len(solution.loop_mask) != len(mesh.loops):
        raise UnwrapError("solution does not match the mesh (loop count changed)")
    layer = mesh_data.ensure_uv_layer(mesh)
    current = mesh_data.read_uv(mesh, layer)
    current[solution.loop_mask] = solution.loop_uv[solution.loop_mask].astype(np.float32)
    mesh_data.write_uv(mesh, current, layer)
