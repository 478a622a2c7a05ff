"""Run one generated case through the product and judge the result independently.

``run_case`` wires a case the way the product does (``bridge.islands.build_islands`` or the
triangle arrays as one island, ``constraints.io.parse_constraints``,
``constraints.chains.resolve``, ``solvers.methods.solve_island``; or, route "blender", a bpy
Mesh through ``unwrap.solve_mesh`` with PACK placement) and classifies it:

- ok: the product claims success (``claimed_ok``) and the oracle agrees;
- degraded: the product says it is not ok (a residual not satisfied, flips reported, a
  warning about flips);
- named error: an ``UnwrapError`` whose message names the constraint, vertex, face, edge,
  island or file;
- failures: crash (any other exception), NaN (non-finite UVs or residuals), hang (over the
  time limit, in CPU time), silent wrong (claimed ok, but the oracle finds a flipped or
  degenerate triangle, a boundary that crosses itself, or a hard constraint out of
  tolerance; or the input is invalid by the product's rules and yet "ok"), unnamed error (an UnwrapError that names nothing), mutated input (an array or
  document passed in changed), nondeterministic (a second run gives other UV bytes).

The oracle shares nothing with the product's residual code: it maps the *mesh-level* input
(the constraint document) onto each island through the island's vertex and face maps and
measures the UVs itself (SVD line fits, a geometric circle fit, PCA plane projections and
least-squares similarities, signed areas against each triangle's 3D area).

Mode exact after placement: PACK scales each island by a factor of its own (every island to
the same texel density, then all into the unit square), so a placed island's exact chains are
their 3D lengths times `scale` times that factor (README, "Trust"), which the oracle does not
know. On a placed island without pins it requires the exact chains to agree on one factor
(to the length tolerance); absolute exact lengths it judges where nothing is placed (the
array routes) and on pinned islands, which placement never moves.

Tolerances: the product's own bound, a relative error of 1e-6 (a thousandth of a texel on a
1k texture for a chain spanning it; hard constraints are met by direct solves to 1e-10 or
better) and 1e-4 degrees for angles (1e-6 rad rounded up). A triangle counts as flipped or
degenerate when its signed UV area is <= 1e-8 times its 3D area times the island's squared
length scale (UV edge length over 3D edge length, summed over all edges): a 1e-4 shrink of
its side lengths relative to the island, far beyond any
distortion these small, mildly bent meshes ask for, and exactly zero for the collapse that
a huge soft weight causes.
"""
from __future__ import annotations

import copy
import os
import re
import signal
import tempfile
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

LENGTH_TOL = 1e-6
ANGLE_TOL_DEG = 1e-4
DEGENERATE_AREA = 1e-8

FAILURES = ("crash", "NaN", "hang", "silent wrong", "unnamed error", "mutated input",
            "nondeterministic")
OUTCOMES = ("ok", "degraded", "named error") + FAILURES


class Hang(BaseException):
    """The case ran over its time limit. A BaseException (like KeyboardInterrupt), so that
    a broad ``except Exception`` inside the product cannot swallow it and carry on."""


@contextmanager
def time_limit(seconds: float, wall_factor: float = 5.0):
    """Raise Hang in the main thread after ``seconds`` of CPU time (SIGPROF), or after
    ``wall_factor`` times as long in wall time (SIGALRM) for a case that waits.

    CPU time, not wall time, so that a loaded machine (other jobs on the two cores) does not
    turn slow cases into hangs; numpy and scipy calls return to the interpreter between
    their steps, where the signal is taken.
    """
    if not seconds:
        yield
        return

    def on_signal(signum, frame):
        raise Hang(f"over {seconds:g} s of CPU time" if signum == signal.SIGPROF else
                   f"over {wall_factor * seconds:g} s of wall time")
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGPROF, signal.SIGALRM)}
    signal.setitimer(signal.ITIMER_PROF, seconds)
    signal.setitimer(signal.ITIMER_REAL, wall_factor * seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, handler in old.items():
            signal.signal(s, handler)


# -------------------------------------------------------------------- the product's claim
def claimed_ok(res, b=None, bc=None) -> bool:
    """What the product claims about one island's result: True when it says "ok".

    Through ``unwrap.solve_mesh`` (route "blender") that is the solution's own status for the
    island; at the array level it is the product's status check (``constraints.verify``) on
    the solver's UVs as they would be stored (float32), with the array pins ``b``/``bc`` as
    pin constraints — the claim an artist or a script gets. The oracle below judges it.
    """
    if res.claimed is not None:
        return res.claimed
    from constrained_unwrap.constraints.model import Constraint
    from constrained_unwrap.constraints.verify import check_island
    pins = [] if b is None else [
        Constraint(type="pin", name=f"array pin {int(v)}", vertex=int(v),
                   uv=(float(p[0]), float(p[1]))) for v, p in zip(b, np.asarray(bc))]
    stored = np.asarray(res.UV, dtype=np.float32).astype(np.float64)
    return check_island(res.V, res.F, stored, np.arange(len(res.V)),
                        list(res.constraints) + pins).status == "ok"


# ------------------------------------------------------------------------------- oracle
def signed_areas(UV: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,) signed UV areas (counter-clockwise positive)."""
    a, b, c = UV[F[:, 0]], UV[F[:, 1]], UV[F[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                  - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def bad_triangles(V: np.ndarray, F: np.ndarray, UV: np.ndarray) -> np.ndarray:
    """Triangles flipped or degenerate in UV relative to their 3D area and the island's
    scale (the orientation of the island's faces is counter-clockwise in UV)."""
    A3 = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                              axis=1)
    Auv = signed_areas(UV, F)
    # the island's area scale from its edge lengths, so that a layout squashed as a whole
    # (towards a line) is degenerate too, not only single triangles
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    l3 = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).sum()
    luv = np.linalg.norm(UV[E[:, 0]] - UV[E[:, 1]], axis=1).sum()
    scale = (luv / l3) ** 2 if l3 > 0 else 0.0
    return np.flatnonzero(Auv <= DEGENERATE_AREA * scale * A3)


def boundary_crossings(F: np.ndarray, UV: np.ndarray) -> int:
    """Pairs of boundary edges that cross each other in UV (a boundary that overlaps itself:
    the layout spills over itself even where no triangle is flipped). Edges sharing a vertex
    are not compared; touching within 1e-12 of the squared layout size does not count."""
    H = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    n = int(F.max()) + 1
    key = H[:, 0] * n + H[:, 1]
    twin = H[:, 1] * n + H[:, 0]
    B = H[~np.isin(key, twin)]
    if len(B) > 3000:
        raise ValueError("boundary too long for the pairwise crossing test")
    a, b = UV[B[:, 0]], UV[B[:, 1]]
    eps = 1e-12 * float(np.ptp(UV, axis=0).max()) ** 2

    def orient(p, q, r):            # (k,k) orientation of r relative to the segment p->q
        return ((q[:, None, 0] - p[:, None, 0]) * (r[None, :, 1] - p[:, None, 1])
                - (q[:, None, 1] - p[:, None, 1]) * (r[None, :, 0] - p[:, None, 0]))
    o1, o2 = orient(a, b, a), orient(a, b, b)          # [i, j]: edge j's ends against edge i
    cross = ((o1 > eps) & (o2 < -eps)) | ((o1 < -eps) & (o2 > eps))
    both = cross & cross.T
    share = (B[:, None, 0] == B[None, :, 0]) | (B[:, None, 0] == B[None, :, 1]) | \
        (B[:, None, 1] == B[None, :, 0]) | (B[:, None, 1] == B[None, :, 1])
    return int(np.triu(both & ~share, 1).sum())


def _polyline_length(P: np.ndarray, closed: bool = False) -> float:
    Q = np.vstack([P, P[:1]]) if closed else P
    return float(np.linalg.norm(np.diff(Q, axis=0), axis=1).sum())


def _principal(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction of the total-least-squares line through P (SVD) and P centred."""
    C = P - P.mean(axis=0)
    return np.linalg.svd(C, full_matrices=False)[2][0], C


def line_error(P: np.ndarray) -> float:
    """Max distance of P (k,2) to its TLS line / polyline length."""
    length = _polyline_length(P)
    if not length > 0:
        return np.inf
    d, C = _principal(P)
    return float(np.abs(C @ np.array([-d[1], d[0]])).max() / length)


def direction_error_deg(P: np.ndarray, target_deg: float) -> float:
    """Angle between P's fitted line and the direction target_deg, modulo 180, in degrees."""
    d, _ = _principal(P)
    e = (np.degrees(np.arctan2(d[1], d[0])) - target_deg) % 180.0
    return float(min(e, 180.0 - e))


def circle_error(P: np.ndarray) -> float:
    """max |r_i - r| / r for the geometric least-squares circle (algebraic start, then
    Gauss-Newton on the distances)."""
    A = np.column_stack([2 * P, np.ones(len(P))])
    sol = np.linalg.lstsq(A, (P * P).sum(axis=1), rcond=None)[0]
    c = sol[:2]
    for _ in range(8):
        D = P - c
        r = np.linalg.norm(D, axis=1)
        if not (r > 0).all():
            return np.inf
        J = np.column_stack([-D / r[:, None], np.ones(len(P))])    # d(r_i - R)/d(c, R)
        step = np.linalg.lstsq(J, -(r - r.mean()), rcond=None)[0]
        c = c + step[:2]
    r = np.linalg.norm(P - c, axis=1)
    R = r.mean()
    return float(np.abs(r - R).max() / R) if R > 0 else np.inf


def _plane_projection(X: np.ndarray) -> np.ndarray:
    """(k,) complex coordinates of 3D points in their PCA best-fit plane."""
    C = X - X.mean(axis=0)
    E = np.linalg.svd(C, full_matrices=False)[2]
    return C @ E[0] + 1j * (C @ E[1])


def similarity_error(z: np.ndarray, w: np.ndarray, size: float) -> float:
    """Least-squares similarity (or mirrored similarity) from w to z: max miss / size. The
    mirror is allowed because the projection's handedness is not fixed here; a mirrored
    region flips its triangles, which the flip check reports."""
    best = np.inf
    for ww in (w, np.conj(w)):
        wc, zc = ww - ww.mean(), z - z.mean()
        a = np.vdot(wc, zc) / max(np.vdot(wc, wc).real, 1e-300)
        best = min(best, float(np.abs(zc - a * wc).max()))
    return best / size if size > 0 else np.inf


def _degrees_of(entry: dict) -> float | None:
    direction = entry.get("direction", "FREE")
    if isinstance(direction, (int, float)) and not isinstance(direction, bool):
        return float(direction)
    direction = str(direction).upper()
    if direction == "U":
        return 0.0
    if direction == "V":
        return 90.0
    if direction == "ANGLE":
        return float(entry.get("direction_degrees", 0.0))
    return None


@dataclass
class IslandResult:
    """One solved island and how it maps back to the mesh."""
    V: np.ndarray
    F: np.ndarray
    mesh_vertex: np.ndarray
    face_index: np.ndarray
    UV: np.ndarray
    info: object
    constraints: list
    claimed: bool | None = None      # the product's own status, where it gives one
    placed: bool = False             # UVs after PACK placement (route "blender")


def _island_index(res: IslandResult, verts) -> np.ndarray | None:
    """Island vertices of mesh vertices ``verts``; None when one is not in the island or
    is split in it (then the constraint is not checked on this island)."""
    verts = np.asarray(verts)
    if verts.dtype.kind not in "iu":
        return None
    lookup: dict = {}
    for i, m in enumerate(res.mesh_vertex.tolist()):
        lookup[m] = -1 if m in lookup else i
    idx = np.array([lookup.get(int(v), -2) for v in verts.ravel()], dtype=np.int64)
    return None if (idx < 0).any() else idx


def _hard(entry: dict) -> bool:
    return isinstance(entry, dict) and "weight" not in entry and entry.get("enabled", True)


def _check_chain(res: IslandResult, e: dict, name: str, exact: list | None = None
                 ) -> tuple[list[str], np.ndarray | None]:
    """A hard line / circle / keep_shape: its problems and, for a line, its UV points.

    exact : where given, a mode exact line or circle appends (name, UV length / target
        length) to it instead of requiring the ratio 1 (a placed island, see the module)."""
    t, UV = e["type"], res.UV
    verts = list(e.get("vertices", []))
    closed = t == "circle" or (t == "keep_shape" and len(verts) > 2 and verts[0] == verts[-1])
    if t == "keep_shape" and closed:
        verts = verts[:-1]
    idx = _island_index(res, verts)
    if idx is None or len(idx) < 3:
        return [], None
    P, problems = UV[idx], []
    if t == "line":
        err = line_error(P)
        if not err <= LENGTH_TOL:
            problems.append(f"{name}: not straight (TLS distance / length {err:.3g})")
        target = _degrees_of(e)
        if target is not None:
            derr = direction_error_deg(P, target)
            if not derr <= ANGLE_TOL_DEG:
                problems.append(f"{name}: direction off by {derr:.3g} deg")
    elif t == "circle":
        err = circle_error(P)
        if not err <= LENGTH_TOL:
            problems.append(f"{name}: not round (radial deviation / radius {err:.3g})")
    else:
        w = _plane_projection(res.V[idx])
        err = similarity_error(P[:, 0] + 1j * P[:, 1], w, _polyline_length(P, closed))
        if not err <= LENGTH_TOL:
            problems.append(f"{name}: shape not kept (similarity miss / length {err:.3g})")
    if t in ("line", "circle") and e.get("mode") == "exact":
        want = float(e.get("scale", 1.0)) * _polyline_length(res.V[idx], closed)
        ratio = _polyline_length(P, closed) / want if want > 0 else np.inf
        if exact is not None:
            exact.append((name, ratio))
        elif not abs(ratio - 1) <= LENGTH_TOL:
            problems.append(f"{name}: mode exact, length ratio {ratio:.6g} (want 1)")
    return problems, (P if t == "line" else None)


def _check_region(res: IslandResult, e: dict, name: str) -> list[str]:
    faces = np.flatnonzero(np.isin(res.face_index, np.asarray(e.get("faces", []))))
    if len(faces) == 0:
        return []
    verts = np.unique(res.F[faces])
    z = res.UV[verts, 0] + 1j * res.UV[verts, 1]
    err = similarity_error(z, _plane_projection(res.V[verts]),
                           float(np.abs(z - z.mean()).max() * 2))
    return [] if err <= LENGTH_TOL else [
        f"{name}: region not kept (similarity miss / size {err:.3g})"]


def _check_pin(res: IslandResult, e: dict, name: str, size: float) -> list[str]:
    idx = _island_index(res, [e.get("vertex")])
    if idx is None:
        return []
    miss = float(np.linalg.norm(res.UV[idx[0]] - np.asarray(e["uv"], dtype=float)))
    return [] if miss <= LENGTH_TOL * max(size, 1e-300) else [
        f"{name}: pin at {res.UV[idx[0]].round(6).tolist()}, asked {list(e['uv'])} "
        f"(miss / island size {miss / size:.3g})"]


def _check_rectangle(res: IslandResult, e: dict, name: str) -> list[str]:
    sides = [_island_index(res, s) for s in e.get("sides", [])]
    if len(sides) != 4 or any(s is None or len(s) < 2 for s in sides):
        return []
    P, problems = [res.UV[s] for s in sides], []
    for label, Q in zip(("bottom", "right", "top", "left"), P):
        if len(Q) >= 3:
            err = line_error(Q)
            if not err <= LENGTH_TOL:
                problems.append(f"{name}: side {label} not straight ({err:.3g})")
    dirs = [Q[-1] - Q[0] for Q in P]
    for k in range(4):
        u, v = dirs[k], dirs[(k + 1) % 4]
        ang = np.degrees(np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v))
        if not abs(abs(ang) - 90.0) <= ANGLE_TOL_DEG:
            problems.append(f"{name}: corner {k + 1} is {abs(ang):.6g} deg")
    if e.get("axis_aligned"):
        derr = direction_error_deg(P[0], 0.0)
        if not derr <= ANGLE_TOL_DEG:
            problems.append(f"{name}: axis aligned, bottom off by {derr:.3g} deg")
    return problems


def _check_angle(e: dict, name: str, lines: dict) -> list[str]:
    if e.get("a") not in lines or e.get("b") not in lines:
        return []
    da, _ = _principal(lines[e["a"]])
    db, _ = _principal(lines[e["b"]])
    rel = np.degrees(np.arctan2(da[0] * db[1] - da[1] * db[0], da @ db))
    err = (rel - float(e["degrees"])) % 180.0
    err = min(err, 180.0 - err)
    return [] if err <= ANGLE_TOL_DEG else [f"{name}: angle off by {err:.3g} deg"]


def _normalised(res: IslandResult, entries: list, bc):
    """The island, its UVs and every pin target times one power of two (exact) that brings
    the larger of the 3D and UV extents near 1. Every measure here is a ratio and invariant
    under it, but the squares of coordinates of 1e150 overflow (and of 1e-200 underflow)."""
    extent = max([float(np.max(np.ptp(0.25 * X, axis=0))) for X in (res.V, res.UV)
                  if len(X) and np.isfinite(X).all()] or [0.0])
    if extent == 0.0 or 2.0 ** -64 <= 4.0 * extent <= 2.0 ** 64:
        return res, entries, bc
    s = float(np.ldexp(1.0, -(int(np.frexp(extent)[1]) + 2)))
    res = IslandResult(s * res.V, res.F, res.mesh_vertex, res.face_index, s * res.UV,
                       res.info, res.constraints, res.claimed, res.placed)
    entries = [dict(e, uv=[s * float(x) for x in e["uv"]])
               if e.get("type") == "pin" and _usable_uv(e.get("uv")) else e for e in entries]
    return res, entries, (None if bc is None else s * np.asarray(bc, dtype=float))


def _usable_uv(uv) -> bool:
    try:
        return len(uv) == 2 and all(np.isfinite(float(x)) for x in uv)
    except (TypeError, ValueError, OverflowError):
        return False


def oracle_problems(res: IslandResult, entries: list, b=None, bc=None) -> list[str]:
    """What is wrong with one island's UVs: flipped/degenerate triangles, a boundary that
    crosses itself, and hard constraints (mesh-level ``entries``, the JSON form) out of
    tolerance; ``b``, ``bc`` array-API pins. Empty when right.
    """
    res, entries, bc = _normalised(res, entries, bc)
    UV, V, F = res.UV, res.V, res.F
    problems = []
    bad = bad_triangles(V, F, UV)
    if len(bad):
        problems.append(f"triangles: {len(bad)} flipped or degenerate (first: island "
                        f"triangle {int(bad[0])}, mesh face {int(res.face_index[bad[0]])})")
    crossings = boundary_crossings(F, UV) if len(F) else 0
    if crossings:
        problems.append(f"boundary: overlaps itself in UV ({crossings} pairs of boundary "
                        "edges cross)")
    size = float(np.ptp(UV, axis=0).max()) if len(UV) else 0.0
    lines = {}
    pinned = (b is not None and len(b) > 0) or any(
        _hard(e) and e.get("type") == "pin" and _island_index(res, [e.get("vertex")]) is not None
        for e in entries)
    exact = [] if res.placed and not pinned else None
    for k, e in enumerate(entries):
        if not _hard(e):
            continue
        name, t = e.get("name", f"{e.get('type')} {k}"), e.get("type")
        if t in ("line", "circle", "keep_shape"):
            found, points = _check_chain(res, e, name, exact)
            problems += found
            if points is not None:
                lines[k] = points
        elif t == "keep_region":
            problems += _check_region(res, e, name)
        elif t == "pin":
            problems += _check_pin(res, e, name, size)
        elif t == "rectangle":
            problems += _check_rectangle(res, e, name)
    problems += [p for k, e in enumerate(entries) if _hard(e) and e.get("type") == "angle"
                 for p in _check_angle(e, e.get("name", f"angle {k}"), lines)]
    if exact:
        factor = float(np.median([r for _, r in exact]))
        problems += [f"{name}: mode exact, length ratio {r:.6g} where the island's other exact "
                     f"chains have {factor:.6g} (placement scales them alike)"
                     for name, r in exact if not abs(r / factor - 1) <= LENGTH_TOL]
    if b is not None and len(b):
        for v, target in zip(np.asarray(b), np.asarray(bc)):
            miss = float(np.linalg.norm(UV[v] - target))
            if not miss <= LENGTH_TOL * max(size, 1e-300):
                problems.append(f"array pin {int(v)} missed by {miss:.3g}")
    return problems


def _entries_of(case) -> list:
    """The mesh-level constraints as JSON-like dicts (the oracle's input)."""
    if isinstance(case.doc, dict) and isinstance(case.doc.get("constraints"), list):
        return [e for e in case.doc["constraints"] if isinstance(e, dict)]
    out = []
    for c in case.api or ():
        e = {"type": c.type, "name": c.name}
        if not c.hard:
            e["weight"] = c.weight
        if len(c.vertices):
            e["vertices"] = np.asarray(c.vertices).tolist()
        if c.type == "pin":
            e["vertex"], e["uv"] = c.vertex, list(c.uv)
        out.append(e)
    return out


# ------------------------------------------------------------------------------ running
def _obj_text(mesh) -> str:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.V.tolist()]
    lines += ["f " + " ".join(str(v + 1) for v in p) for p in mesh.polygons()]
    return "\n".join(lines) + "\n"


def _islands(case, tmpdir: str):
    """(islands as (V, F, mesh_vertex, face_index), n_vertices, n_faces) of a case."""
    from constrained_unwrap.bridge.islands import build_islands
    from fuzz_strategies import Mesh, corner_edges
    if case.route == "direct":
        V, F = case.mesh.V, case.mesh.F
        return [(V, F, np.arange(len(V)), np.arange(len(F)))], len(V), len(F)
    mesh = case.mesh
    if case.route == "obj":
        from constrained_unwrap.bridge.meshio import read_mesh
        path = os.path.join(tmpdir, "mesh.obj")
        with open(path, "w", encoding="utf-8", errors="surrogateescape") as fh:
            fh.write(case.obj_text if case.obj_text is not None else _obj_text(mesh))
        poly = read_mesh(path)
        mesh = Mesh(poly.V, poly.face_sizes, poly.corner_verts)
    ce, n_edges = corner_edges(mesh)
    isl = build_islands(mesh.V, mesh.face_sizes, mesh.corner_verts, ce,
                        np.zeros(n_edges, dtype=bool), np.ones(len(mesh.face_sizes), dtype=bool))
    return ([(i.V, i.F, i.vert_index, i.face_index) for i in isl.islands], len(mesh.V),
            len(mesh.face_sizes))


def _solve_blender(case, constraints: list) -> list[IslandResult]:
    """Route "blender": the mesh as a bpy Mesh through ``unwrap.solve_mesh`` (the operator's
    and the batch's path: Blender's triangulation, islands, solves and PACK placement); the
    islands' UVs are the placed ones, i.e. what would be written."""
    import bpy
    from constrained_unwrap.bridge import mesh_data
    from constrained_unwrap.bridge.islands import build_islands
    from constrained_unwrap.unwrap import UnwrapSettings, solve_mesh
    mesh = case.mesh
    me = bpy.data.meshes.new("fuzz")
    try:
        me.from_pydata(mesh.V.tolist(), [], [p.tolist() for p in mesh.polygons()])
        me.update()
        mask = np.ones(len(me.polygons), dtype=bool)
        solution = solve_mesh(me, UnwrapSettings(method=case.method, placement="PACK"),
                              face_mask=mask, constraints=constraints)
        # the same islands again, for their vertex maps (build_islands is deterministic)
        a = mesh_data.read_mesh(me)
        islands = build_islands(a.positions, a.face_sizes, a.corner_verts, a.corner_edges,
                                a.seams, mask, a.corner_tris, a.tri_faces).islands
    finally:
        bpy.data.meshes.remove(me)
    return [IslandResult(i.V, i.F, i.vert_index, i.face_index, s.UV, s.info, [],
                         claimed=not any(p.startswith(f"island {k} (")
                                         for p in solution.problems), placed=True)
            for k, (i, s) in enumerate(zip(islands, solution.islands))]


def solve_case(case) -> list[IslandResult]:
    """Run the product on a case (raises what the product raises)."""
    from constrained_unwrap.constraints.chains import IslandTopology, resolve
    from constrained_unwrap.constraints.io import load_constraints_json, parse_constraints
    from constrained_unwrap.solve import solve_island
    with tempfile.TemporaryDirectory() as tmpdir:
        if case.route == "blender":
            n_vertices, n_faces = len(case.mesh.V), len(case.mesh.face_sizes)
        else:
            islands, n_vertices, n_faces = _islands(case, tmpdir)
        constraints = list(case.api) if case.api is not None else []
        doc = case.doc
        if case.json_text is not None:
            path = os.path.join(tmpdir, "constraints.json")
            with open(path, "w", encoding="utf-8", errors="surrogateescape") as fh:
                fh.write(case.json_text)
            doc = load_constraints_json(path)
        if doc is not None:
            constraints = parse_constraints(doc, n_vertices, n_faces)
    if case.route == "blender":
        return _solve_blender(case, constraints)
    per_island = [[] for _ in islands]
    if constraints:
        topologies = [IslandTopology(F=F, mesh_vertex=mv, face_index=fi)
                      for _, F, mv, fi in islands]
        per_island, _ = resolve(constraints, topologies)
    out = []
    for (V, F, mv, fi), cons in zip(islands, per_island):
        b, bc = (case.b, case.bc) if case.route == "direct" else (None, None)
        UV, info = solve_island(case.method, V, F, b, bc, constraints=cons or None)
        out.append(IslandResult(V, F, mv, fi, UV, info, cons))
    return out


_NAMED = re.compile(r"\b(vertex|vertices|faces?|edges?|triangles?|islands?|constraints?|"
                    r"corners?|polygons?|lines?|circles?|pins?|rectangles?|angles?|"
                    r"keep shape|keep region|side)\b[^.;:]*?(\d+|'[^']+')", re.I)


def message_names_something(message: str, case) -> bool:
    """True when an error message names what is wrong: a constraint by name, or a vertex /
    face / edge / island / constraint by index, or the file it read."""
    if not message.strip():
        return False
    names = [e["name"] if isinstance(e.get("name"), str) else f"{e.get('type')} {k}"
             for k, e in enumerate(_entries_of(case))]
    if any(n and n in message for n in names):
        return True
    if "mesh.obj" in message or "constraints.json" in message or \
            message.startswith("constraints file"):
        return True
    if case.mesh is not None and len(case.mesh.face_sizes) == 0 and "no faces" in message:
        return True                 # nothing to name in an empty mesh
    return bool(_NAMED.search(message))


def _where(exc: BaseException) -> str:
    """file:line of the innermost frame in the product (or the last frame)."""
    frames = traceback.extract_tb(exc.__traceback__)
    mine = [f for f in frames if "constrained_unwrap" in f.filename
            or "/wt/" in f.filename and "/tests/" not in f.filename]
    f = (mine or frames)[-1]
    parts = f.filename.replace("\\", "/").split("/")
    tail = "/".join(parts[-2:]) if len(parts) > 1 else f.filename
    return f"{tail}:{f.lineno}"


def _snapshot(case):
    arrays = [a.copy() for a in (case.mesh.V, case.mesh.face_sizes, case.mesh.corner_verts)] \
        if case.mesh is not None else []
    arrays += [a.copy() for a in (case.b, case.bc) if a is not None]
    api = copy.deepcopy(case.api)
    return arrays, copy.deepcopy(case.doc), api


def _unchanged(case, snap) -> bool:
    arrays, doc, api = snap
    now = [case.mesh.V, case.mesh.face_sizes, case.mesh.corner_verts] \
        if case.mesh is not None else []
    now += [a for a in (case.b, case.bc) if a is not None]
    same = all(np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
               for a, b in zip(arrays, now))
    same = same and repr(doc) == repr(case.doc)
    if api is not None:
        same = same and all(repr(vars(a)) == repr(vars(b)) for a, b in zip(api, case.api))
    return same


@dataclass
class Outcome:
    outcome: str
    detail: str = ""
    where: str = ""
    seconds: float = 0.0
    islands: int = 0
    problems: list = field(default_factory=list)


def _classify(case, results: list[IslandResult]) -> Outcome:
    entries = _entries_of(case)
    claimed, problems = True, []
    for res in results:
        if res.UV.shape != (len(res.V), 2) or not np.isfinite(res.UV).all():
            return Outcome("NaN", f"non-finite or misshaped UVs, shape {res.UV.shape}")
        if any(np.isnan(r.residual) for r in getattr(res.info, "residuals", ())):
            return Outcome("NaN", "a residual is NaN")
        b, bc = (case.b, case.bc) if case.route == "direct" else (None, None)
        claimed = claimed and claimed_ok(res, b, bc)
        problems += oracle_problems(res, entries, b, bc)
    if not claimed:
        return Outcome("degraded", problems=problems)
    if case.invalid:
        return Outcome("silent wrong", f"invalid input ({case.kind}) accepted: the result "
                       "claims ok instead of a named error", problems=problems)
    if problems:
        return Outcome("silent wrong", "; ".join(problems[:4]), problems=problems)
    return Outcome("ok")


def run_case(case, timeout: float = 20.0, check_determinism: bool = True) -> Outcome:
    """Run, classify, and check inputs and determinism (see the module docstring)."""
    from constrained_unwrap.solvers.errors import UnwrapError
    snap = _snapshot(case)
    t0 = time.perf_counter()
    try:
        with time_limit(timeout):
            results = solve_case(case)
            first = [r.UV.tobytes() for r in results]
            out = _classify(case, results)
            if check_determinism and out.outcome in ("ok", "degraded", "silent wrong"):
                again = [r.UV.tobytes() for r in solve_case(case)]
                if again != first:
                    out = Outcome("nondeterministic", "a second run gave other UV bytes")
        out.islands = len(results)
    except Hang as exc:
        out = Outcome("hang", str(exc))
    except UnwrapError as exc:
        msg = str(exc)
        out = Outcome("named error" if message_names_something(msg, case) else
                      "unnamed error", f"{type(exc).__name__}: {msg}"[:400], _where(exc))
    except RecursionError as exc:
        out = Outcome("crash", f"RecursionError: {str(exc)[:200]}", _where(exc))
    except Exception as exc:        # noqa: BLE001 -- any other exception is the finding
        out = Outcome("crash", f"{type(exc).__name__}: {exc}"[:400], _where(exc))
    out.seconds = time.perf_counter() - t0
    if out.outcome not in ("hang",) and not _unchanged(case, snap):
        out = Outcome("mutated input", "an input array or the document changed",
                      seconds=out.seconds)
    return out
