"""The steps the unwrap and the enforce orchestrations share (arrays in, arrays out).

``unwrap`` (solve from the 3D surface) and ``enforce`` (constraints on an existing layout,
paper ch. 7) run the same outer flow on ``bridge.mesh_data.MeshArrays``: check the face mask,
split the selection into islands (``bridge.islands``), resolve the mesh-level constraints onto
the islands (``constraints.chains.resolve``), turn Blender UV pins into fixed vertices and pin
constraints, solve each island (their own step), scatter the island UVs back to the mesh
corners, measure the result as it will be stored (``constraints.verify``) and write it. Every
step except writing works on arrays; bpy is imported only to read constraints stored on a mesh
and to write a UV map.
"""
from __future__ import annotations

import numpy as np

from .solvers.errors import ConstraintError, ConstraintInputError, UnwrapError


def face_mask_of(arrays, face_mask) -> np.ndarray:
    """(P,) bool faces to work on: ``face_mask``, or the mesh's selected faces when None.

    Raises UnwrapError when the mask does not have one entry per face.
    """
    mask = arrays.face_select if face_mask is None else np.asarray(face_mask, dtype=bool)
    if mask.shape != arrays.face_sizes.shape:
        raise UnwrapError(f"face mask has {mask.size} entries for "
                          f"{len(arrays.face_sizes)} faces")
    return mask


def with_prefix(err: UnwrapError, prefix: str) -> UnwrapError:
    """The same kind of error with ``prefix`` before its message (names kept)."""
    new = type(err)(prefix + str(err))
    if hasattr(err, "names"):
        new.names = err.names
    return new


def island_error(err: UnwrapError, index: int, island) -> UnwrapError:
    """``err`` naming the island it happened on: "island 2 (face 17): ..."."""
    return with_prefix(err, f"island {index} (face {int(island.face_index.min())}): ")


def island_constraints(islands, constraints, n_vertices: int, n_faces: int,
                       warnings: list[str], mesh=None) -> list[list]:
    """Island-level constraint lists, one per island, of the mesh-level ``constraints``.

    Parameters
    ----------
    islands : islands with F, vert_index, face_index (``bridge.islands.Island``)
    constraints : mesh-level ``constraints.model.Constraint`` list, or None for the ones
        stored on ``mesh`` (``bridge.constraint_storage``; none when ``mesh`` is None)
    n_vertices, n_faces : the mesh's counts, so that an index beyond the mesh is an error
        naming the constraint, not a constraint "outside the selected faces" skipped
    warnings : storage and resolve notes are appended here

    Raises ConstraintInputError when a constraint does not fit the mesh (a chain that is not
    one path or loop, an index out of range): bad input, not a failed solve.
    """
    notes: list[str] = []
    if constraints is None and mesh is not None:
        from .bridge.constraint_storage import read_constraints
        constraints, notes = read_constraints(mesh)
    warnings.extend(notes)
    if not constraints:
        return [[] for _ in islands]
    from .constraints.chains import IslandTopology, resolve
    topologies = [IslandTopology(F=isl.F, mesh_vertex=isl.vert_index,
                                 face_index=isl.face_index) for isl in islands]
    try:
        per_island, resolve_notes = resolve(list(constraints), topologies, n_vertices, n_faces)
    except ConstraintError as err:
        raise ConstraintInputError(str(err), err.names) from err
    warnings.extend(resolve_notes)
    return per_island


def island_pins(island, pins: np.ndarray, loop_uv: np.ndarray, index: int,
                warnings: list[str]):
    """Fixed vertices of an island from its Blender UV-pinned corners.

    Parameters
    ----------
    island : with corners (k,), corner_vertex (k,)
    pins : (L,) bool pinned corners of the mesh; loop_uv : (L,2) their stored UVs
    index : the island's number (for the warning)

    Returns
    -------
    b : (p,) int64 pinned island vertices (None without pins); bc : (p,2) their UVs (the
    lowest pinned corner of a vertex gives its UV); pinned : (q,) int64 pinned corners.
    """
    pinned = island.corners[pins[island.corners]]
    if len(pinned) == 0:
        return None, None, pinned
    verts = island.corner_vertex[np.searchsorted(island.corners, pinned)]
    b, first = np.unique(verts, return_index=True)
    bc = loop_uv[pinned[first]]
    # several pinned loops of one vertex with different UVs: the first one wins
    if len(b) < len(pinned) and not np.array_equal(loop_uv[pinned],
                                                   bc[np.searchsorted(b, verts)]):
        warnings.append(f"island {index}: pinned loops of one vertex have different UVs; "
                        "the lowest loop's UV is used as the pin")
    return b, bc, pinned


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


def scatter(loop_uv: np.ndarray, stored_uv: np.ndarray, island, UV: np.ndarray,
            pinned: np.ndarray) -> None:
    """Write an island's vertex UVs (n,2) into the corner UVs ``loop_uv`` (L,2), in place;
    pinned corners keep their stored UV bit for bit."""
    loop_uv[island.corners] = UV[island.corner_vertex]
    loop_uv[pinned] = stored_uv[pinned]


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


def residual_dicts(residuals) -> list[dict]:
    """{name, type, residual, satisfied} of ``constraints.residuals`` results."""
    return [{"name": r.name, "type": r.type, "residual": float(r.residual),
             "satisfied": bool(r.satisfied)} for r in residuals]


def area3d(island) -> float:
    """The island's 3D surface area (packing and area-weighted means)."""
    from .solvers.mesh import MeshGeometry
    return float(MeshGeometry(island.V, island.F).areas.sum())


def stacked(islands):
    """(V (N,3), F (M,3), offsets (k,)): the islands' vertices and triangles as one array
    each, island i's vertices starting at offsets[i]."""
    offsets = np.cumsum([0] + [len(r.V) for r in islands])[:-1]
    V = np.vstack([r.V for r in islands])
    F = np.vstack([r.F + o for r, o in zip(islands, offsets)])
    return V, F, offsets


def metrics(islands, which: str = "UV") -> dict:
    """``solvers.metrics.distortion`` over all islands (each with V, F and the layout named
    ``which``), labelled per island."""
    from .solvers.metrics import distortion
    V, F, _ = stacked(islands)
    UV = np.vstack([getattr(r, which) for r in islands])
    labels = np.concatenate([np.full(len(r.F), k) for k, r in enumerate(islands)])
    return distortion(V, F, UV, labels)


def _finite(value) -> bool:
    return value is not None and bool(np.isfinite(value))


def residual_summary(residuals: list[dict]) -> str:
    """Report text of constraint residuals: ", 3 constraints, worst residual 2.1e-09 (Seam
    A)" and the names of the ones not satisfied; "" without constraints.

    residuals : {name, residual, satisfied} per constraint; a residual that is None (JSON
    null) or not finite is the worst.
    """
    if not residuals:
        return ""
    worst = max(residuals, key=lambda r: r["residual"] if _finite(r["residual"]) else np.inf)
    value = worst["residual"]
    shown = "n/a" if value is None else f"{value:.2e}"
    text = (f", {len(residuals)} constraint{'s' if len(residuals) != 1 else ''}, worst "
            f"residual {shown} ({worst['name']})")
    failed = [r["name"] for r in residuals if not r["satisfied"]]
    if failed:
        more = f" and {len(failed) - 5} more" if len(failed) > 5 else ""
        text += f", not satisfied: {', '.join(failed[:5])}{more}"
    return text


def write_solution(mesh, solution) -> None:
    """Write ``solution.loop_uv`` for exactly the masked loops into the active UV map.

    Creates 'UVMap' if the mesh has none. Unmasked loops are written back with their own
    float32 bytes, so they are byte-identical; selection and pins are not touched.
    """
    from .bridge import mesh_data
    if len(solution.loop_mask) != len(mesh.loops):
        raise UnwrapError("solution does not match the mesh (loop count changed)")
    layer = mesh_data.ensure_uv_layer(mesh)
    current = mesh_data.read_uv(mesh, layer)
    current[solution.loop_mask] = solution.loop_uv[solution.loop_mask].astype(np.float32)
    mesh_data.write_uv(mesh, current, layer)


def written_uv(solution, stored_uv: np.ndarray | None) -> np.ndarray:
    """(L,2) float64 corner UVs a mesh holds after ``write_solution``: the masked loops as
    float32, the others as stored (zeros for a mesh without a UV map, as Blender creates
    one)."""
    out = (np.zeros((len(solution.loop_mask), 2), dtype=np.float32) if stored_uv is None
           else np.array(stored_uv, dtype=np.float32))
    out[solution.loop_mask] = solution.loop_uv[solution.loop_mask].astype(np.float32)
    return out.astype(np.float64)
