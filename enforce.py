"""Enforce constraints on the current UVs of a mesh, and drag UV handles (paper ch. 7).

Mesh-level orchestration shared by the Enforce Constraints operator, the handles operator,
Python and the batch command (``--enforce``). Like ``unwrap``, solving writes nothing:
``solve_mesh`` returns an ``EnforceSolution`` and ``write_solution`` writes exactly the loops
of the islands that changed, so a failure anywhere leaves every UV map as it was.

Islands here are *UV islands* of the selected faces: faces joined across an edge that is not
a seam and whose two corners carry the same UVs at both ends (within ``UV_WELD``, float32
data). An existing layout may be split where no seam is marked (a packed atlas, an imported
file); treating such a split as joined would weld two distant pieces of the layout.

Per island: its vertices take the UV of their corners; the mesh's constraints (stored, or the
list passed in) are resolved onto the islands (``constraints.chains.resolve``); Blender UV
pins become pin constraints at their stored UV (they stay put, bit for bit when written).
Islands with no enforceable constraint are left untouched (their loops are not written); an
island whose constraints are all of the reported-only kinds (angle, rectangle) gets a
warning. Then ``solve.enforce_constraints`` (curve flow, Procrustes fits, ARAP with
those vertices fixed). The solution carries metrics and residuals before and after.

Handles (``HandleSession``): the selected UV corners of the selected faces are the handles;
each island that holds one gets a ``solve.handle_deformer`` (its other constraints
and pins held, one factorization reused for every update). ``update`` gives the corner UVs
of a transform for the interactive preview, ``finish`` the converged solution (the one-shot
``solvers.deform.deform`` with the same targets), ``original`` the stored UVs for cancel.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import pipeline
from .solvers.errors import ConstraintError, MeshError, UnwrapError
from .solvers.mesh import cross2

# Two corners of one edge are UV-joined when their UVs agree to this (UV units): welded UVs
# are bit-identical in Blender; this only absorbs float32 round trips of tools that rewrote
# them (one ulp at 1.0 is 6e-8).
UV_WELD = 1e-6


@dataclass
class EnforceSettings:
    steps: int = 1                # gradual steps (ch. 7.1)
    use_pins: bool = True         # Blender UV pins stay fixed


@dataclass
class EnforcedIsland:
    V: np.ndarray                 # (n,3) island vertices
    F: np.ndarray                 # (m,3) island triangles
    UV: np.ndarray                # (n,2) after
    UV_before: np.ndarray         # (n,2) the layout it started from
    face_index: np.ndarray        # (m,) polygon of each triangle
    info: object                  # solvers.deform.DeformInfo
    area3d: float = 0.0


@dataclass
class EnforceSolution:
    loop_uv: np.ndarray           # (n_loops,2) float64: new UVs for masked loops, old elsewhere
    loop_mask: np.ndarray         # (n_loops,) bool: loops that get written
    islands: list[EnforcedIsland]
    metrics: dict                 # solvers.metrics.distortion of the changed islands, after
    metrics_before: dict          # the same, before
    time_s: float
    warnings: list[str] = field(default_factory=list)
    residuals: list[dict] = field(default_factory=list)          # after, per constraint
    residuals_before: list[dict] = field(default_factory=list)   # before, same order
    status: str = "ok"            # "ok" | "degraded", measured as stored (constraints.verify)
    problems: list[str] = field(default_factory=list)


def _corner_next(face_sizes: np.ndarray) -> np.ndarray:
    loop_start = np.cumsum(face_sizes) - face_sizes
    nxt = np.arange(int(face_sizes.sum())) + 1
    nxt[loop_start + face_sizes - 1] = loop_start
    return nxt


def uv_cut_edges(arrays, face_mask: np.ndarray, weld: float = UV_WELD) -> np.ndarray:
    """(E,) bool edges that separate UV islands: seams, and edges whose two corners (of
    selected faces) do not carry the same UVs at both ends."""
    cut = np.asarray(arrays.seams, dtype=bool).copy()
    if arrays.uv is None:
        return cut
    sizes = arrays.face_sizes
    nxt = _corner_next(sizes)
    corner_face = np.repeat(np.arange(len(sizes)), sizes)
    corners = np.flatnonzero(np.asarray(face_mask, dtype=bool)[corner_face])
    edge = arrays.corner_edges[corners]
    order = np.argsort(edge, kind="stable")
    se = edge[order]
    pair = np.flatnonzero(se[1:] == se[:-1])
    ua, ub = corners[order[pair]], corners[order[pair + 1]]
    uv = arrays.uv.astype(np.float64)
    # ua runs u->v and ub v->u on a consistently oriented pair (opposite orientation is a
    # MeshError of build_islands); compare the UVs at u and at v
    same_dir = arrays.corner_verts[ua] == arrays.corner_verts[ub]
    at_u = np.where(same_dir[:, None], uv[ub], uv[nxt[ub]])
    at_v = np.where(same_dir[:, None], uv[nxt[ub]], uv[ub])
    differ = (np.abs(uv[ua] - at_u).max(axis=1) > weld) | \
        (np.abs(uv[nxt[ua]] - at_v).max(axis=1) > weld)
    cut[se[pair][differ]] = True
    return cut


def uv_islands(arrays, face_mask: np.ndarray):
    """``bridge.islands.IslandSet`` of the UV islands of the masked faces (module docstring).

    Raises MeshError when the mesh has no UV map (nothing to enforce on) and for the mesh
    problems ``build_islands`` names.
    """
    from .bridge.islands import build_islands
    if arrays.uv is None:
        raise MeshError("the mesh has no UV map: unwrap it first, then enforce constraints "
                        "on the layout")
    return build_islands(arrays.positions, arrays.face_sizes, arrays.corner_verts,
                         arrays.corner_edges, uv_cut_edges(arrays, face_mask), face_mask,
                         arrays.corner_tris, arrays.tri_faces)


def island_uv(island, loop_uv: np.ndarray) -> np.ndarray:
    """(n,2) float64 UV of each island vertex (its corners agree within UV_WELD)."""
    UV = np.zeros((len(island.V), 2))
    # the first corner of each vertex (corners ascend, so reversed assignment keeps it)
    UV[island.corner_vertex[::-1]] = loop_uv[island.corners[::-1]]
    return UV


def _prepare(arrays, face_mask, constraints, mesh, use_pins: bool):
    """Islands, loop UVs, pins and per-island constraint lists (shared by both paths)."""
    n_loops = len(arrays.corner_verts)
    mask = pipeline.face_mask_of(arrays, face_mask)
    islands = uv_islands(arrays, mask).islands
    loop_uv = arrays.uv.astype(np.float64)
    pins = arrays.pins if use_pins else np.zeros(n_loops, dtype=bool)
    warnings: list[str] = []
    per_island = pipeline.island_constraints(islands, constraints, len(arrays.positions),
                                             len(arrays.face_sizes), warnings, mesh)
    return islands, loop_uv, pins, per_island, warnings


def _pin_constraints(island, pins, loop_uv, taken: set):
    """Pin constraints at the stored UV of the island's pinned vertices (the first pinned
    corner of a vertex gives its UV, as in the unwrap), and the pinned corners."""
    b, bc, pinned = pipeline.island_pins(island, pins, loop_uv, 0, [])
    return pipeline.pin_constraints(island, b, bc, taken), pinned


def _check_layout(i, isl, UV):
    from .solvers.deform import DEGENERATE_AREA
    t = UV[isl.F]
    area = np.abs(cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum()
    scale = float(np.ptp(UV, axis=0).max()) if len(UV) else 0.0
    if not (np.isfinite(UV).all() and area > DEGENERATE_AREA * max(scale, 1e-300) ** 2):
        raise MeshError(f"island {i} (face {int(isl.face_index.min())}) has no UV area: "
                        "unwrap it first")


def enforce_arrays(arrays, settings: EnforceSettings, face_mask=None, constraints=None,
                   mesh=None) -> EnforceSolution:
    """``solve_mesh`` on ``bridge.mesh_data.MeshArrays`` (no bpy unless constraints is None,
    which reads the ones stored on ``mesh``). Writes nothing."""
    t0 = time.perf_counter()
    if settings.steps < 1:
        raise UnwrapError(f"steps must be at least 1, got {settings.steps}")
    islands, loop_uv, pins, per_island, warnings = _prepare(arrays, face_mask, constraints,
                                                            mesh, settings.use_pins)
    done, mask = [], np.zeros(len(loop_uv), dtype=bool)
    new_uv = loop_uv.copy()
    residuals_before, checks = [], []
    for i, isl in enumerate(islands):
        cons = list(per_island[i])
        if not _enforceable(i, cons, warnings):
            continue
        UV = island_uv(isl, loop_uv)
        pin_cons, pinned = _pin_constraints(isl, pins, loop_uv, {c.name for c in cons})
        cons += pin_cons
        out, info, before = _enforce_island(i, isl, UV, cons, settings.steps)
        warnings.extend(f"island {i}: {w}" for w in info.warnings)
        residuals_before += pipeline.residual_dicts(before)
        checks.append((isl, cons, 1.0))         # enforce never moves an island afterwards
        pipeline.scatter(new_uv, loop_uv, isl, out, pinned)
        mask[isl.corners] = True
        done.append(EnforcedIsland(isl.V, isl.F, out, UV, isl.face_index, info,
                                   pipeline.area3d(isl)))
    if not done:
        if any(per_island):
            raise ConstraintError("no line, circle, kept shape, kept region or pin on the "
                                  "selected islands to enforce")
        raise ConstraintError("the selected islands have no constraints: mark lines, "
                              "circles, kept shapes or regions first")
    status, problems, residuals = pipeline.verify_islands(new_uv, checks)
    return EnforceSolution(new_uv, mask, done, pipeline.metrics(done, "UV"),
                           pipeline.metrics(done, "UV_before"), time.perf_counter() - t0,
                           warnings, residuals, residuals_before, status, problems)


def _enforceable(index: int, constraints: list, warnings: list[str]) -> bool:
    """True when an island has an enabled constraint the enforce solver applies; a warning
    when all of its constraints are of the reported-only kinds (angle, rectangle)."""
    from .constraints.targets import _ORDER as ENFORCED
    kinds = {c.type for c in constraints if c.enabled}
    if not kinds:
        return False
    if not kinds & set(ENFORCED):
        warnings.append(f"island {index}: its constraints ({', '.join(sorted(kinds))}) are "
                        "not enforced on an existing layout; left as it is")
        return False
    return True


def _enforce_island(index: int, island, UV: np.ndarray, constraints: list, steps: int):
    """The per-island enforce solve (``solve.enforce_constraints``) and the
    residuals of the layout it started from; its errors name the island.

    Returns (UV after (n,2), DeformInfo, residuals before)."""
    from .solve import enforce_constraints
    try:
        _check_layout(index, island, UV)
        out, info = enforce_constraints(island.V, island.F, UV, constraints, steps=steps)
    except UnwrapError as err:
        raise pipeline.island_error(err, index, island) from err
    return out, info, info.residuals_before


def solve_mesh(mesh, settings: EnforceSettings | None = None, face_mask=None,
               constraints=None) -> EnforceSolution:
    """Enforce the constraints on the current UVs of the masked faces of an Object-Mode
    mesh. Writes NOTHING.

    mesh : bpy.types.Mesh (Object-Mode data); settings : EnforceSettings (default: 1 step,
    pins used); face_mask : (n_polys,) bool, default the selected faces; constraints :
    mesh-level constraints used instead of the stored ones (batch ``--constraints``).

    Raises UnwrapError (MeshError, ConstraintError) with the user's message: no UV map, no
    UV area, no constraint on the selection, unreachable targets, every vertex constrained.
    """
    from .bridge import mesh_data
    return enforce_arrays(mesh_data.read_mesh(mesh), settings or EnforceSettings(),
                          face_mask, constraints, mesh)


def write_solution(mesh, solution) -> None:
    """Write the masked loops of a solution (``pipeline.write_solution``: the rest of the map
    keeps its bytes)."""
    pipeline.write_solution(mesh, solution)


def enforce_mesh(mesh, steps: int = 1, use_pins: bool = True, face_mask=None,
                 constraints=None) -> EnforceSolution:
    """Python entry point: solve and write (Object Mode). Returns the solution."""
    solution = solve_mesh(mesh, EnforceSettings(steps, use_pins), face_mask, constraints)
    write_solution(mesh, solution)
    return solution


# -------------------------------------------------------------------------------- handles
def _uv_rows(UV: np.ndarray) -> np.ndarray:
    """(n,) complex128 view of (n,2) float64 UVs (a contiguous copy first if needed): each
    row one 16-byte item, so gathering and scattering rows copies them bit for bit."""
    UV = np.ascontiguousarray(UV, dtype=np.float64)
    return UV.view(np.complex128).reshape(len(UV))


class HandleSession:
    """Interactive handles on the selected faces of one mesh (module docstring).

    Parameters
    ----------
    arrays : ``bridge.mesh_data.MeshArrays`` of the mesh (with its UV map)
    handle_corners : (n_loops,) bool the selected UV corners (the handles)
    face_mask : (n_polys,) bool faces shown (default the selected faces)
    constraints : mesh-level constraints, or None for the ones stored on ``mesh``
    mesh : the bpy mesh (only to read stored constraints)
    use_pins : Blender UV pins stay fixed
    iterations : rounds per interactive update

    Raises ConstraintError for no handle, every vertex of an island a handle or
    constrained, and the constraint problems of ``enforce_constraints``.
    """

    def __init__(self, arrays, handle_corners, face_mask=None, constraints=None, mesh=None,
                 use_pins: bool = True, iterations: int = 3):
        from .solve import handle_deformer
        islands, loop_uv, pins, per_island, warnings = _prepare(arrays, face_mask,
                                                                constraints, mesh, use_pins)
        handle_corners = np.asarray(handle_corners, dtype=bool)
        if handle_corners.shape != (len(loop_uv),):
            raise UnwrapError(f"handle mask has {handle_corners.size} entries for "
                              f"{len(loop_uv)} corners")
        self.original = arrays.uv.copy()          # (L,2) float32 as stored, for cancel
        self.loop_uv = loop_uv
        self._notes = list(warnings)               # resolve notes (not per island)
        self.warnings = warnings
        self.parts = []                            # (island index, island, deformer, pinned)
        self._checked = {}                         # island index -> constraints to verify
        for i, isl in enumerate(islands):
            hv = np.unique(isl.corner_vertex[handle_corners[isl.corners]])
            if len(hv) == 0:
                continue
            UV = island_uv(isl, loop_uv)
            cons = list(per_island[i])
            pin_cons, pinned = _pin_constraints(isl, pins, loop_uv, {c.name for c in cons})
            try:
                _check_layout(i, isl, UV)
                d = handle_deformer(isl.V, isl.F, UV, hv, cons + pin_cons, iterations)
            except UnwrapError as err:
                raise pipeline.island_error(err, i, isl) from err
            self.warnings += [f"island {i}: {w}" for w in d.warnings]
            self.parts.append((i, isl, d, pinned))
            self._checked[i] = cons + pin_cons
        if not self.parts:
            raise ConstraintError("no UV selected on the selected faces: select the UVs to "
                                  "drag (they are the handles)")
        mask = np.zeros(len(loop_uv), dtype=bool)
        for _, isl, _, _ in self.parts:
            mask[isl.corners] = True
        self.loop_mask = mask
        # one pivot for all islands: the centre of every handle, as Blender's transform
        hs = np.vstack([d.UV0[d.handles] for _, _, d, _ in self.parts])
        self.pivot = hs.mean(axis=0)
        for _, _, d, _ in self.parts:
            d.pivot = self.pivot

    @property
    def n_vertices(self) -> int:
        return sum(len(d.UV0) for _, _, d, _ in self.parts)

    def _scatter(self, layouts) -> np.ndarray:
        # pinned vertices that are not handles are prescribed at their stored UV exactly
        # (Deformer sets z_fixed = target), so they come back bit for bit when written.
        # Rows move as one complex128 item each: the same bytes, and numpy gathers and
        # scatters single items much faster than the rows of an (n,2) array.
        out = self.loop_uv.copy()
        rows = _uv_rows(out)
        for (_, isl, _, _), UV in zip(self.parts, layouts):
            rows[isl.corners] = _uv_rows(UV)[isl.corner_vertex]
        return out

    def update(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0)) -> np.ndarray:
        """(n_loops,2) float64 corner UVs of one interactive frame (masked loops change)."""
        return self._scatter([d.update(offset, angle, scale) for _, _, d, _ in self.parts])

    def update_offsets(self, offsets) -> np.ndarray:
        """Like ``update`` with one (2,) offset added to every handle."""
        return self._scatter([d.update_offsets(offsets) for _, _, d, _ in self.parts])

    def finish(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0)):
        """The converged result (``HandleDeformer.finish`` per island) as an
        ``EnforceSolution`` to write."""
        t0 = time.perf_counter()
        done = []
        for i, isl, d, _ in self.parts:
            out, info = d.finish(offset, angle, scale)
            done.append(EnforcedIsland(isl.V, isl.F, out, d.UV0, isl.face_index, info))
        warnings = self._notes + [f"island {i}: {w}" for (i, _, _, _), r in
                                  zip(self.parts, done) for w in r.info.warnings]
        loop_uv = self._scatter([r.UV for r in done])
        status, problems, residuals = pipeline.verify_islands(
            loop_uv, [(isl, self._checked[i], 1.0) for i, isl, _, _ in self.parts])
        return EnforceSolution(loop_uv, self.loop_mask.copy(), done,
                               pipeline.metrics(done, "UV"), pipeline.metrics(done, "UV_before"),
                               time.perf_counter() - t0,
                               warnings, residuals, [], status, problems)
