"""PACK through Blender's own packer (``bpy.ops.uv.pack_islands``) with the user's options,
and the status measured again on the UVs it leaves.

Called by the unwrap operator after the solution is written (the shelf packer of
``solvers.placement`` has already placed the islands at one texel density). Only the islands
PACK placed are packed: exactly their faces are selected for the call, in face select mode (in
vertex mode a face of an island kept by its pins whose vertices all belong to packed faces
would be selected too, and moved). What each island brings to the call:

* kept by its pins (``IslandSolution.packed`` False): selected too, every corner pinned, and
  ``pin_method='LOCKED'``: an obstacle that stays exactly where it is, the others packed
  around it (Blender's packer ignores unselected islands, so without this packed islands
  could land on it).
* a fixed direction (``IslandSolution.locked``): pinned with ``pin_method='ROTATION'``, so
  Blender moves and scales it but never turns it. ``pin_method`` is one setting per call:
  with obstacles it must be ``LOCKED``, and then the call packs without rotation (noted).
* a hard exact-mode constraint (ch. 6.2.2: UV lengths = 3D lengths x ``scale``), or a texel
  density asked for: Blender's scale would change that, so the islands are brought to their
  size first and the call packs with ``scale=False``. An exact island goes back to its
  solved scale; with a density every other island gets it (``texel.exact_scale``), without
  one the other islands share one factor (``free_factor``: the UV area the shelf packer's
  layout covered). When they do not fit in the unit square at that size the result says so
  (degraded); an exact or density-held island is never shrunk silently.

The face selection, the UV pins and the UV sync-selection setting are restored afterwards,
byte for byte (a pin attribute created for the call is removed again). Then the stored UVs
are read back and checked again (``constraints.verify`` through ``pipeline.verify_islands``),
so status, problems and residuals describe the UVs as written: an exact-mode island is
measured against its true scale (placement factor 1), any other against the placement
factor its corners show.
"""
from __future__ import annotations

import numpy as np

import bpy

from .. import compat

# texel density after the pack must be this close to the one asked for (float32 storage
# moves it by ~1e-7; the limit is the 1 %)
DENSITY_TOLERANCE = 0.01
# a corner counts as outside the unit square beyond this (float32 rounding of 1.0)
_OUTSIDE = 4 * 2.0 ** -24


def has_exact(constraints) -> bool:
    """True when a constraint of an island asks for absolute UV lengths (hard, mode exact)."""
    return any(c.enabled and c.hard and c.mode == "exact" and c.type not in ("angle", "pin")
               for c in constraints or ())


def _save(mesh):
    """Selection flags of vertices, edges and faces and the pin state of the active map."""
    from ..bridge import mesh_data
    state = {}
    for name in ("vertices", "edges", "polygons"):
        seq = getattr(mesh, name)
        flags = np.zeros(len(seq), dtype=bool)
        seq.foreach_get("select", flags)
        state[name] = flags
    layer = mesh_data.active_uv_layer(mesh)
    state["pin_attr"] = mesh.attributes.get(f".pn.{layer.name}") is not None
    state["pins"] = compat.read_uv_pins(mesh, layer)
    return state


def _restore(mesh, state) -> None:
    from ..bridge import mesh_data
    for name in ("vertices", "edges", "polygons"):
        getattr(mesh, name).foreach_set("select", state[name])
    layer = mesh_data.active_uv_layer(mesh)
    if state["pin_attr"]:
        compat.write_uv_pins(mesh, layer, state["pins"])
    else:
        attr = mesh.attributes.get(f".pn.{layer.name}")
        if attr is not None:
            mesh.attributes.remove(attr)
    mesh.update()


def _island_density_scale(UV, F, area3d: float) -> float:
    """UV units per 3D unit of an island layout UV (n,2) with triangles F: sqrt(A_uv / A_3d)."""
    from .. import texel
    return float(np.sqrt(texel.uv_area(UV, F) / area3d)) if area3d > 0 else 0.0


def _island_areas(solution, uv: np.ndarray):
    """(UV areas (k,), exact (k,) bool) of a solution's packed islands on the corner UVs uv."""
    from .. import texel
    areas, exact = [], []
    for isl, (island, cons, _) in zip(solution.islands, solution.checks):
        if isl.packed:
            V = np.zeros((len(island.V), 2))
            V[island.corner_vertex] = uv[island.corners]
            areas.append(texel.uv_area(V, island.F))
            exact.append(has_exact(cons))
    return np.array(areas, dtype=np.float64), np.array(exact, dtype=bool)


def free_factor(solutions, written: list[np.ndarray]) -> float:
    """The one factor for the islands without exact scale when exact islands are packed
    without Blender's rescaling and no density is set: the layout then covers as much UV area
    as the largest shelf-packed layout did (which fitted in the square), exact islands at
    their true size (``scale`` of ``checks`` undone) taking their share first; 1 when the
    exact islands alone already cover that much (the result then says they do not fit)."""
    budget, exact_area, free_area = 0.0, 0.0, 0.0
    for (_, s), uv in zip(solutions, written):
        areas, exact = _island_areas(s, uv)
        budget = max(budget, float(areas.sum()))
        scales = [c[2] for isl, c in zip(s.islands, s.checks) if isl.packed]
        exact_area += float(sum(a / k ** 2 for a, k, e in zip(areas, scales, exact) if e))
        free_area += float(areas[~exact].sum())
    if not (free_area > 0 and budget > exact_area):
        return 1.0
    return float(np.sqrt((budget - exact_area) / free_area))


def _presize(mesh, solution, target: float | None, k_free: float = 1.0) -> list[bool]:
    """Scale the packed islands to the size they must keep through a ``scale=False`` pack
    (module docstring), about their bounding-box centres; writes the UVs (Object Mode).
    ``target`` is UV units per 3D unit (a texel density) or None, then the islands without
    exact scale are scaled by ``k_free``. Returns, per island, whether it is held at an
    exact-mode scale."""
    from ..bridge import mesh_data
    uv = mesh_data.read_uv(mesh).astype(np.float64)
    exact = []
    for isl, (island, cons, scale) in zip(solution.islands, solution.checks):
        exact.append(isl.packed and has_exact(cons))
        if not isl.packed:
            continue
        C = uv[island.corners]
        if exact[-1]:
            k = 1.0 / scale                     # undo the shelf packer's factor
        elif target is not None:
            V = np.zeros((len(island.V), 2))
            V[island.corner_vertex] = C
            now = _island_density_scale(V, island.F, isl.area3d)
            k = target / now if now > 0 else 1.0
        else:
            k = k_free
        centre = 0.5 * (C.min(axis=0) + C.max(axis=0))
        uv[island.corners] = centre + k * (C - centre)
    mesh_data.write_uv(mesh, uv)
    return exact


def _prepare(mesh, solution, obstacles: bool) -> np.ndarray:
    """Pin the islands kept by their pins (all corners) and, without obstacles, the locked
    islands' corners (Object Mode); the (P,) bool faces to select for the call."""
    from ..bridge import mesh_data
    faces = np.zeros(len(mesh.polygons), dtype=bool)
    pinned = np.zeros(len(mesh.polygons), dtype=bool)
    for isl in solution.islands:
        if not isl.packed and obstacles:
            faces[isl.face_index] = pinned[isl.face_index] = True
        elif isl.packed:
            faces[isl.face_index] = True
            if isl.locked and not obstacles:
                pinned[isl.face_index] = True
    if pinned.any():
        sizes = np.zeros(len(mesh.polygons), dtype=np.int64)
        mesh.polygons.foreach_get("loop_total", sizes)
        layer = mesh_data.active_uv_layer(mesh)
        pins = compat.read_uv_pins(mesh, layer) | np.repeat(pinned, sizes)
        compat.write_uv_pins(mesh, layer, pins)
        mesh.update()
    return faces


def _select_faces(mesh, faces: np.ndarray) -> None:
    """Exactly ``faces`` selected in the Edit-Mode mesh (face select mode is set by the
    caller: in vertex mode a face whose vertices all belong to selected faces would be
    selected too, and Blender would pack it)."""
    import bmesh
    bm = bmesh.from_edit_mesh(mesh)
    for face in bm.faces:
        face.select_set(False)
    bm.faces.ensure_lookup_table()
    for i in np.flatnonzero(faces):
        bm.faces[int(i)].select_set(True)
    bm.select_flush_mode()
    bmesh.update_edit_mesh(mesh)


def call_options(solutions, options: dict, keep_scale: bool) -> tuple[dict, list[str]]:
    """The ``pack_islands`` keyword arguments for these solutions (module docstring) and the
    notes on what had to give way."""
    obstacles = any(not isl.packed for _, s in solutions for isl in s.islands)
    locked = any(isl.packed and isl.locked for _, s in solutions for isl in s.islands)
    out = dict(options, pin=True, pin_method='LOCKED' if obstacles else 'ROTATION')
    notes = []
    if keep_scale:
        out["scale"] = False
    if obstacles and locked and out.get("rotate", True):
        out["rotate"] = False
        notes.append("Blender's packer: packed without rotation (islands kept by their pins "
                     "are locked obstacles, so islands with locked directions cannot be "
                     "pinned against turning)")
    return compat.pack_islands_options(**out), notes


def pack_with_blender(context, solutions, options: dict, density=None) -> None:
    """Re-pack the PACK-placed islands of ``solutions`` [(object, MeshSolution)] with
    ``bpy.ops.uv.pack_islands`` and ``options`` (module docstring), then measure each
    solution again on its written UVs (``status``, ``problems``, ``residuals`` replaced).
    ``density`` : None or (pixels per 3D unit, texture size) every free packed island is
    held at. Call in Edit Mode; returns in Edit Mode with selection, pins and sync selection
    as they were."""
    from .. import texel
    from ..bridge import mesh_data
    target = None if density is None else texel.exact_scale(*density)
    keep_scale = target is not None or any(
        isl.packed and has_exact(c[1]) for _, s in solutions
        for isl, c in zip(s.islands, s.checks))
    bpy.ops.object.mode_set(mode='OBJECT')
    written = [mesh_data.read_uv(ob.data).astype(np.float64) for ob, _ in solutions]
    saved = [(ob.data, _save(ob.data)) for ob, _ in solutions]
    tools = context.scene.tool_settings
    sync, select_mode = tools.use_uv_select_sync, tuple(tools.mesh_select_mode)
    kwargs, notes = call_options(solutions, options, keep_scale)
    obstacles = kwargs.get("pin_method") == 'LOCKED'
    try:
        k_free = free_factor(solutions, written) if target is None else 1.0
        exact = ([_presize(ob.data, s, target, k_free) for ob, s in solutions] if keep_scale
                 else [[False] * len(s.islands) for _, s in solutions])
        todo = [_prepare(ob.data, s, obstacles) for ob, s in solutions]
        bpy.ops.object.mode_set(mode='EDIT')
        tools.mesh_select_mode = (False, False, True)
        for (ob, _), faces in zip(solutions, todo):
            _select_faces(ob.data, faces)
        if any(faces.any() for faces in todo):
            tools.use_uv_select_sync = True    # every selected face's UVs take part
            bpy.ops.uv.pack_islands(**kwargs)
    finally:
        tools.use_uv_select_sync = sync
        tools.mesh_select_mode = select_mode
        bpy.ops.object.mode_set(mode='OBJECT')
        for mesh, state in saved:
            _restore(mesh, state)
    try:
        for (ob, s), before, held in zip(solutions, written, exact):
            s.warnings.extend(notes)
            remeasure(s, before, mesh_data.read_uv(ob.data).astype(np.float64), held,
                      density, keep_scale)
    finally:
        bpy.ops.object.mode_set(mode='EDIT')


def remeasure(solution, before: np.ndarray, after: np.ndarray, exact: list[bool],
              density=None, in_square: bool = False) -> None:
    """Measure ``solution`` again on the corner UVs ``after`` (L,2) a step moved from
    ``before`` (L,2, the UVs the solution wrote) and replace its status, problems,
    residuals, checks and written UVs.

    exact : per island, held at its exact-mode scale (checked against placement factor 1)
    density : None or (pixels per 3D unit, texture size): each free packed island must be
        within DENSITY_TOLERANCE of it
    in_square : packed corners must lie in the unit square (``scale=False`` packs may not)
    """
    from .. import pipeline, texel
    checks, extra, outside = [], [], 0
    for i, (isl, (island, cons, scale)) in enumerate(zip(solution.islands, solution.checks)):
        where = f"island {i} (face {int(island.face_index.min())})"
        C = after[island.corners]
        if isl.packed and not exact[i]:
            scale *= pipeline.placement_scale(before[island.corners], C)
        elif exact[i]:
            scale = 1.0
        checks.append((island, cons, scale))
        if not isl.packed:
            continue
        outside += int(((C < -_OUTSIDE) | (C > 1 + _OUTSIDE)).any(axis=1).sum())
        if density is not None and not exact[i]:
            V = np.zeros((len(island.V), 2))
            V[island.corner_vertex] = C
            got = texel.density(texel.uv_area(V, island.F), isl.area3d, density[1])
            if abs(got / density[0] - 1) > DENSITY_TOLERANCE:
                extra.append(f"{where}: texel density {got:.4g} px/unit after packing, "
                             f"not the {density[0]:g} asked for")
    if in_square and outside:
        lo, hi = after[solution.loop_mask].min(axis=0), after[solution.loop_mask].max(axis=0)
        size = "their set texel density" if density is not None else "their exact scale"
        extra.append(f"{outside} packed UVs lie outside the 0-1 square: the islands do not "
                     f"fit at {size} (layout spans ({lo[0]:.3g}, {lo[1]:.3g}) - "
                     f"({hi[0]:.3g}, {hi[1]:.3g})); lower the density or pack fewer islands")
    status, problems, residuals = pipeline.verify_islands(after, checks)
    solution.problems = problems + extra
    solution.status = "degraded" if solution.problems else status
    solution.residuals, solution.checks = residuals, checks
    solution.loop_uv = np.where(solution.loop_mask[:, None], after, solution.loop_uv)
