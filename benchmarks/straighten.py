"""Straight chain: our constrained LSCM against the post-hoc way artists do it today.

Today an artist who needs a straight UV line unwraps (Blender's Unwrap, CONFORMAL or
ANGLE_BASED), selects the chain's UVs and runs UV > Align > Straighten
(``bpy.ops.uv.align(axis='ALIGN_S')``), which moves the chain's inner vertices onto the
segment between its ends and leaves every other vertex where it was: the triangles next to
the chain absorb the whole correction. Ours solves LSCM with the chain as a hard line
constraint, so the correction spreads over the island.

Per mesh one interior chain (a shortest path between two interior vertices, at least 30
edges, touching no boundary vertex; see :func:`interior_chain`) and these methods:

- ``Blender CONFORMAL + Straighten``, ``Blender ANGLE_BASED + Straighten``: the post-hoc way;
- ``ours LSCM + Straighten``: our unconstrained LSCM, then the same Straighten (separates the
  base unwrap's quality from the effect of post-snapping);
- ``ours LSCM + line``: the constrained solve.

Reported: straightness (max distance of the chain's UVs to their fitted line / the chain's UV
length; ours in float64 before any float32 write, Blender's as stored: float32 is its native
precision), conformal mean, area distortion mean and flips over the whole mesh, and the
conformal mean over the chain's 2-ring (faces with a vertex at most one edge away from the
chain), where the post-snap damage concentrates. All metrics are
``solvers.metrics.distortion``.

Run: ``.venv/bin/python benchmarks/straighten.py [MESH ...]`` (default camelhead.off,
face.obj, lion.off); prints a Markdown table and writes ``bench_out/straighten.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_MESHES = ["camelhead.off", "face.obj", "lion.off"]
BLENDER_METHODS = ("CONFORMAL", "ANGLE_BASED")
MIN_EDGES = 30
COLUMNS = ("mesh", "method", "straightness", "conformal_mean", "local_conformal_mean",
           "area_distortion_mean", "flipped")


# ----------------------------------------------------------------------------------------------
# the chain and its neighbourhood (pure)


def _edges(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges (e,2) and how many triangles use each (e,)."""
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    E, count = np.unique(E, axis=0, return_counts=True)
    return E, count


def interior_chain(V: np.ndarray, F: np.ndarray, min_edges: int = MIN_EDGES) -> np.ndarray:
    """An interior vertex chain of at least ``min_edges`` edges: a shortest path.

    The deep part of the mesh is the set of vertices at least a third of the maximal
    edge-hop distance from the boundary. From the deepest vertex c, a is the deep vertex
    farthest from c (edge-length Dijkstra), b the deep vertex farthest from a; the chain is
    the shortest path a -> b (scipy.sparse.csgraph). Deterministic for a given mesh.

    V : (n,3) float64, F : (m,3) int triangles of a disc.
    Returns (k,) int64 vertex indices, k - 1 >= min_edges, no boundary vertex.
    Raises ValueError when the mesh has no such chain.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    n = len(V)
    E, count = _edges(F)
    length = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    G = coo_matrix((np.concatenate([length, length]),
                    (np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]]))),
                   shape=(n, n)).tocsr()
    boundary = np.unique(E[count == 1])
    if len(boundary) == 0:
        raise ValueError("mesh has no boundary: interior_chain needs a disc")
    depth = dijkstra(G, unweighted=True, indices=boundary, min_only=True)
    deep = np.flatnonzero(depth >= max(2.0, depth[np.isfinite(depth)].max() / 3))
    c = int(np.argmax(depth))
    from_c = dijkstra(G, indices=c)
    a = int(deep[np.argmax(from_c[deep])])
    from_a, pred = dijkstra(G, indices=a, return_predecessors=True)
    b = int(deep[np.argmax(from_a[deep])])
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    chain = np.array(path[::-1], dtype=np.int64)
    if len(chain) - 1 < min_edges:
        raise ValueError(f"longest interior chain has {len(chain) - 1} edges < {min_edges}")
    if np.any(depth[chain] < 1):
        raise ValueError("the shortest path touches the boundary")
    return chain


def ring_faces(F: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """(m,) bool the chain's 2-ring: faces with a vertex at most one edge from the chain."""
    n = int(F.max()) + 1
    on = np.zeros(n, dtype=bool)
    on[chain] = True
    one_ring = on.copy()
    one_ring[F[on[F].any(axis=1)].ravel()] = True
    return one_ring[F].any(axis=1)


def straightness(UV: np.ndarray, chain: np.ndarray) -> float:
    """Max distance of the chain's UVs to their least-squares line / the chain's UV length.

    Computed in float64 on whatever UV is given (float32 data is measured as stored).
    """
    P = np.asarray(UV, dtype=np.float64)[chain]
    c = P - P.mean(axis=0)
    direction = np.linalg.svd(c, full_matrices=False)[2][0]
    normal = np.array([-direction[1], direction[0]])
    length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    return float(np.abs(c @ normal).max() / length)


def measure(V, F, UV, chain, local) -> dict:
    """The table's numbers for one UV map (per vertex)."""
    from constrained_unwrap.solvers.metrics import distortion
    whole = distortion(V, F, UV)
    Fl = F[local]
    used, Fl = np.unique(Fl, return_inverse=True)
    near = distortion(V[used], Fl.reshape(-1, 3), np.asarray(UV)[used])
    return {"straightness": straightness(UV, chain),
            "conformal_mean": float(whole["conformal_mean"]),
            "local_conformal_mean": float(near["conformal_mean"]),
            "local_conformal_max": float(near["conformal_max"]),
            "area_distortion_mean": float(whole["area_distortion_mean"]),
            "flipped": int(whole["flipped"])}


# ----------------------------------------------------------------------------------------------
# the post-hoc way, in Blender


def _mesh_object(V, F):
    import bpy
    if bpy.context.scene is None:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    sys.path.insert(0, str(HERE))
    from blender_peers import mesh_object
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for o in list(bpy.context.view_layer.objects):
        o.select_set(False)
    return mesh_object(V, F, "straighten")


def _vertex_uv(me, n: int) -> np.ndarray:
    """(n,2) UV per vertex of a seamless disc (every corner of a vertex holds the same UV)."""
    luv = np.empty(2 * len(me.loops), dtype=np.float32)
    me.uv_layers.active.uv.foreach_get("vector", luv)
    lv = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("vertex_index", lv)
    UV = np.zeros((n, 2))
    UV[lv] = luv.reshape(-1, 2)
    return UV


def _select_chain(me, chain: np.ndarray) -> None:
    """Select exactly the chain's vertices and consecutive edges in the mesh, no face.

    Straighten runs with UV sync selection on (see :func:`blender_straighten`), where UV
    operators act on the mesh selection in Blender 4.2 and 5.0 alike, so the selection is
    set through the version-independent mesh flags, not the UV-selection attributes whose
    layout changed in 5.0 (compat.py).
    """
    n_vert, n_edge = len(me.vertices), len(me.edges)
    ev = np.empty(2 * n_edge, dtype=np.int32)
    me.edges.foreach_get("vertices", ev)
    ev = np.sort(ev.reshape(-1, 2), axis=1).astype(np.int64)
    key = ev[:, 0] * n_vert + ev[:, 1]
    pairs = np.sort(np.column_stack([chain[:-1], chain[1:]]), axis=1)
    want = pairs[:, 0] * n_vert + pairs[:, 1]
    order = np.argsort(key)
    pos = np.searchsorted(key[order], want)
    if np.any(pos >= n_edge) or np.any(key[order][np.minimum(pos, n_edge - 1)] != want):
        raise ValueError("chain has consecutive vertices that share no mesh edge")
    edge_sel = np.zeros(n_edge, dtype=bool)
    edge_sel[order[pos]] = True
    vert_sel = np.zeros(n_vert, dtype=bool)
    vert_sel[chain] = True
    me.vertices.foreach_set("select", vert_sel)
    me.edges.foreach_set("select", edge_sel)
    me.polygons.foreach_set("select", np.zeros(len(me.polygons), dtype=bool))


def blender_straighten(V, F, chain, method: str | None = None, UV=None):
    """Unwrap (Blender ``method``, or take ``UV``), then UV > Align > Straighten the chain.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int a seamless disc; chain : (k,) int vertex path
    method : "CONFORMAL" or "ANGLE_BASED" for ``bpy.ops.uv.unwrap``, or None with ``UV``
    UV : (n,2) float64 UVs to straighten instead of unwrapping (written as float32)

    Returns
    -------
    before, after : (n,2) float64 UV per vertex as stored (float32) before and after
        Straighten.
    """
    import bpy
    obj = _mesh_object(V, F)
    me = obj.data
    ts = bpy.context.scene.tool_settings
    prev_sync, prev_mode = ts.use_uv_select_sync, tuple(ts.mesh_select_mode)
    try:
        if UV is None:
            bpy.ops.object.mode_set(mode="EDIT")
            bpy.ops.mesh.select_all(action="SELECT")
            bpy.ops.uv.unwrap(method=method, margin=0.0)
            bpy.ops.object.mode_set(mode="OBJECT")
        else:
            me.uv_layers.new(name="UVMap")
            # Look the layer up again: the struct returned by new() can be stale once the
            # mesh's corner data is reallocated (writing through it crashed Blender 5.0.1).
            layer = me.uv_layers["UVMap"]
            lv = np.empty(len(me.loops), dtype=np.int32)
            me.loops.foreach_get("vertex_index", lv)
            layer.data.foreach_set("uv", np.asarray(UV, np.float32)[lv].ravel())
            # A mesh that was never in Edit Mode has no selection attributes yet, and
            # foreach_set("select") on it crashes bpy 5.0.1; an Edit Mode round trip makes them.
            bpy.ops.object.mode_set(mode="EDIT")
            bpy.ops.object.mode_set(mode="OBJECT")
        before = _vertex_uv(me, len(V))
        _select_chain(me, chain)
        ts.use_uv_select_sync = True
        ts.mesh_select_mode = (True, False, False)
        bpy.ops.object.mode_set(mode="EDIT")
        result = bpy.ops.uv.align(axis="ALIGN_S")
        bpy.ops.object.mode_set(mode="OBJECT")
        if result != {"FINISHED"}:
            raise RuntimeError(f"uv.align(ALIGN_S) returned {result}")
        after = _vertex_uv(me, len(V))
    finally:
        ts.use_uv_select_sync, ts.mesh_select_mode = prev_sync, prev_mode
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(me)
    return before, after


# ----------------------------------------------------------------------------------------------
# ours


def ours_line(V, F, chain):
    """Our LSCM with the chain as one hard line constraint (direction free).

    Returns UV (n,2) float64 and the solver's SolveInfo (``residuals`` per constraint).
    """
    from constrained_unwrap.constraints.model import Constraint
    from constrained_unwrap.solve import solve_island
    line = Constraint(type="line", name="chain", vertices=np.asarray(chain, dtype=np.int64))
    return solve_island("LSCM", V, F, constraints=[line])


def compare(name: str, V, F, methods=BLENDER_METHODS, ours_straightened: bool = True
            ) -> list[dict]:
    """Every method of the module docstring on one mesh; one row dict per method, ours with
    the line last. ``ours_straightened=False`` leaves out "ours LSCM + Straighten" (tests)."""
    from constrained_unwrap.solve import solve_island
    chain = interior_chain(V, F)
    local = ring_faces(F, chain)
    base = {"mesh": name, "chain_edges": len(chain) - 1, "ring_faces": int(local.sum())}
    rows = []
    for method in methods:
        _, after = blender_straighten(V, F, chain, method=method)
        rows.append({**base, "method": f"Blender {method} + Straighten",
                     **measure(V, F, after, chain, local)})
    if ours_straightened:
        UV0, _ = solve_island("LSCM", V, F)
        _, after = blender_straighten(V, F, chain, UV=UV0)
        rows.append({**base, "method": "ours LSCM + Straighten",
                     **measure(V, F, after, chain, local)})
    UV, info = ours_line(V, F, chain)
    row = {**base, "method": "ours LSCM + line", **measure(V, F, UV, chain, local)}
    row["solver_residual"] = float(info.residuals[0].residual)
    row["warnings"] = list(info.warnings)
    rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    head = ("| mesh | chain edges | method | straightness | conformal mean | "
            "local conformal mean (2-ring) | area distortion | flips |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['chain_edges']} | {r['method']} | "
                     f"{r['straightness']:.1e} | {r['conformal_mean']:.4f} | "
                     f"{r['local_conformal_mean']:.4f} | {r['area_distortion_mean']:.4f} | "
                     f"{r['flipped']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("meshes", nargs="*", default=DEFAULT_MESHES,
                   help="file names in tests/meshes, without .gz (default: %(default)s)")
    p.add_argument("--json", default=str(ROOT / "bench_out" / "straighten.json"))
    args = p.parse_args(argv)
    sys.path.insert(0, str(HERE))
    from meshes import REAL_MESHES, load_real
    rows = []
    for name in args.meshes:
        if not (REAL_MESHES / f"{name}.gz").exists():
            print(f"skipping {name}: not in {REAL_MESHES}", file=sys.stderr)
            continue
        V, F = load_real(name)
        rows.extend(compare(Path(name).stem, V, F))
    print(markdown(rows))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
