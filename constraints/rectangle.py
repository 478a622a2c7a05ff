"""Rectangle constraints marked from one closed loop: the loop split into its four sides
(pure numpy; the mark operator calls it with the mesh's positions and UVs)."""
from __future__ import annotations

import numpy as np

from ..solvers.errors import ConstraintError

# A loop vertex is a rectangle corner candidate when the chain turns there by more than this.
_MIN_CORNER_TURN_DEGREES = 20.0


def split_rectangle(loop: np.ndarray, positions: np.ndarray, vertex_uv: np.ndarray | None,
                    name: str, corners=None) -> list[np.ndarray]:
    """Split a closed vertex loop into four sides at its corners, labelled by UV position.

    Parameters
    ----------
    loop : (k,) int mesh vertices of a closed loop (first not repeated)
    positions : (nv,3) float64 vertex positions; corners are the four vertices where the loop
        turns most sharply in 3D
    vertex_uv : (nv,2) float64 current UV of every vertex (mean of its corners), or None: the
        loop is then taken as counter-clockwise (an island boundary in polygon orientation)
        and bottom is the side that starts at the first corner along it
    name : the rectangle's name, for messages
    corners : four mesh vertices of the loop to use as corners instead of the sharpest turns

    Returns
    -------
    four (k_i,) int paths bottom, right, top, left: counter-clockwise in UV, each starting at
    the previous one's last vertex; bottom is the side of lowest mean V.
    """
    loop = np.asarray(loop, dtype=np.int64)
    if len(loop) < 4:
        raise ConstraintError(f"rectangle '{name}' needs a loop of at least 4 edges")
    if vertex_uv is not None:
        uv = vertex_uv[loop]
        signed = 0.5 * np.sum(uv[:, 0] * np.roll(uv[:, 1], -1) - np.roll(uv[:, 0], -1) * uv[:, 1])
        if signed < 0:                  # walk counter-clockwise in UV
            loop = loop[::-1]
    if corners is None:
        turn = turning_angles(loop, positions)
        at = np.sort(np.argsort(-turn, kind="stable")[:4])
        if turn[at].min() < _MIN_CORNER_TURN_DEGREES:
            raise ConstraintError(
                f"rectangle '{name}': the selected loop has fewer than four corners (turns "
                f"above {_MIN_CORNER_TURN_DEGREES:g}°): select a loop with four corners or "
                "mark from four constraints")
    else:
        corners = np.unique(np.asarray(corners, dtype=np.int64))
        at = np.sort(np.flatnonzero(np.isin(loop, corners)))
        if len(corners) != 4 or len(at) != 4:
            raise ConstraintError(
                f"rectangle '{name}': {len(at)} of the {len(corners)} corner vertices are on "
                "the loop; give exactly four vertices of the loop as corners")
    closed = np.concatenate([loop, loop])
    k = len(loop)
    sides = [closed[at[s]: (at[(s + 1) % 4] + (k if s == 3 else 0)) + 1]
             for s in range(4)]
    if vertex_uv is None:
        return sides
    mean_v = [vertex_uv[side, 1].mean() for side in sides]
    first = int(np.argmin(mean_v))
    return sides[first:] + sides[:first]


def turning_angles(loop: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(k,) float64 degrees the closed 3D polyline through `loop` turns at each vertex."""
    p = np.asarray(positions, dtype=np.float64)[loop]
    d_in = p - np.roll(p, 1, axis=0)
    d_out = np.roll(p, -1, axis=0) - p
    cos = np.einsum("ij,ij->i", d_in, d_out) / (
        np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# ---------------------------------------------------------------- sides of several chains
# Ch. 8.4: a side made of several chains gets its length from the chains' 3D lengths plus the
# Euclidean distances between the endpoints of adjacent chains, times a conservative safety
# factor: a gap's chord is shorter than the missing stretch of side on a curved surface, and a
# rectangle too small would push trimmed-away boundary outside it.
SIDE_GAP_SAFETY = 1.25


def is_multi_chain(c) -> bool:
    """True when a (validated) rectangle has a side of several chains, or sides that do not
    meet at corners: its sides are then four lists of chains (`side_chains`)."""
    return bool(c.sides) and isinstance(c.sides[0], list)


def side_chains(c) -> list[list[np.ndarray]]:
    """Four lists of (k,) int chains, bottom, right, top, left, of any validated rectangle."""
    if is_multi_chain(c):
        return [[np.asarray(ch, dtype=np.int64) for ch in side] for side in c.sides]
    return [[np.asarray(s, dtype=np.int64)] for s in c.sides]


def side_paths(c) -> list[np.ndarray]:
    """Four (k,) int arrays: each side's chains joined in order (a vertex shared by two
    consecutive chains once), for straightness and corner measurements."""
    out = []
    for side in side_chains(c):
        verts = [side[0]] + [ch[1:] if ch[0] == prev[-1] else ch
                             for prev, ch in zip(side, side[1:])]
        out.append(np.concatenate(verts))
    return out


def _arc(V, chain) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(V[chain], axis=0), axis=1))])


def rectangle_frame(V, sides, size=()) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Target UV of every labelled vertex of a rectangle whose sides are lists of chains
    (ch. 8.4), the rectangle [0, W] x [0, H] axis-aligned, bottom along +U.

    Along a side the vertices keep their 3D arc-length spacing; between adjacent chains of a
    side the gap is their endpoints' distance times `SIDE_GAP_SAFETY`; where two sides do not
    meet (a trimmed corner) the chord between the last vertex of one and the first of the next
    times `SIDE_GAP_SAFETY` is split equally between the two legs of the corner (each
    chord / sqrt 2: the legs of a corner cut at 45 degrees). Each side's estimate is then scaled
    to W (bottom, top) or H (right, left), the means of the opposite sides' estimates as for
    sides of one chain, or `size`.

    Parameters
    ----------
    V : (n,3) float64 positions
    sides : four lists of (k_i,) int chains, bottom, right, top, left, counter-clockwise
    size : () or (width, height)

    Returns
    -------
    vertices : (k,) int labelled vertices (a shared corner once)
    uv : (k,2) float64 their targets
    (W, H) : the rectangle
    """
    V = np.asarray(V, dtype=np.float64)
    sides = [[np.asarray(ch, dtype=np.int64) for ch in side] for side in sides]
    corner = []                 # leg length at the corner after side k (from side k's end)
    for k in range(4):
        p, q = sides[k][-1][-1], sides[(k + 1) % 4][0][0]
        corner.append(0.0 if p == q else
                      SIDE_GAP_SAFETY * float(np.linalg.norm(V[q] - V[p])) / np.sqrt(2.0))
    along, estimate = [], []
    for k, side in enumerate(sides):
        t, pos = corner[k - 1], []
        for j, ch in enumerate(side):
            if j:
                t += SIDE_GAP_SAFETY * float(np.linalg.norm(V[ch[0]] - V[side[j - 1][-1]]))
            pos.append(t + _arc(V, ch))
            t = pos[-1][-1]
        along.append(pos)
        estimate.append(t + corner[k])
    if len(size):
        W, H = map(float, size)
    else:
        W, H = (estimate[0] + estimate[2]) / 2, (estimate[1] + estimate[3]) / 2
    start = np.array([[0.0, 0.0], [W, 0.0], [W, H], [0.0, H]])
    step = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    target = {}
    for k, side in enumerate(sides):
        length = W if k % 2 == 0 else H
        for ch, pos in zip(side, along[k]):
            s = pos * (length / estimate[k]) if estimate[k] > 0 else pos
            for v, uv in zip(ch, start[k] + s[:, None] * step[k]):
                target.setdefault(int(v), uv)
    verts = np.array(list(target), dtype=np.int64)
    return verts, np.array([target[int(v)] for v in verts]).reshape(-1, 2), (W, H)


def boundary_halfedges(face_sizes, corner_verts, loop_start=None) -> np.ndarray:
    """(h,2) directed boundary edges (tail, head) in polygon orientation: the polygon edges
    whose undirected edge belongs to one polygon only. loop_start : (P,) first corner of
    each polygon (default: corners stored polygon after polygon)."""
    face_sizes = np.asarray(face_sizes, dtype=np.int64)
    cv = np.asarray(corner_verts, dtype=np.int64)
    start = (np.cumsum(face_sizes) - face_sizes if loop_start is None
             else np.asarray(loop_start, dtype=np.int64))
    tail = np.concatenate([cv[a:a + n] for a, n in zip(start, face_sizes)])
    head = np.concatenate([np.roll(cv[a:a + n], -1) for a, n in zip(start, face_sizes)])
    he = np.column_stack([tail, head])
    _, inverse, counts = np.unique(np.sort(he, axis=1), axis=0, return_inverse=True,
                                   return_counts=True)
    return he[counts[inverse.ravel()] == 1]


def edge_components(edges: np.ndarray) -> list[np.ndarray]:
    """The connected components of an edge set, as (k_i,2) edge arrays."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    verts, local = np.unique(edges, return_inverse=True)
    local = local.reshape(-1, 2)
    n = len(verts)
    _, label = connected_components(coo_matrix(
        (np.ones(len(local)), (local[:, 0], local[:, 1])), shape=(n, n)), directed=False)
    return [edges[label[local[:, 0]] == k] for k in np.unique(label[local[:, 0]])]


def order_side_chains(side_edges, halfedges, name: str, order_chain) -> list:
    """Four sides from four edge sets (bottom, right, top, left), each one or more chains.

    Each connected piece of a side's edges is one chain, oriented counter-clockwise along the
    boundary (`halfedges`, from `boundary_halfedges`); the chains are ordered along the
    boundary loop, which must visit the sides in the order bottom, right, top, left.
    order_chain : `constraints.chains.order_chain` (edges -> (path, closed)).

    Returns four lists of (k,) int chains. Raises ConstraintError naming the rectangle for an
    empty side, a closed or branching piece, a piece not on the boundary, chains on two
    boundary loops or sides out of order.
    """
    from .model import RECTANGLE_SIDES
    nxt = dict(zip(halfedges[:, 0].tolist(), halfedges[:, 1].tolist()))
    loop_of, pos = {}, {}
    for s in halfedges[:, 0].tolist():
        if s in loop_of:
            continue
        v, k = s, 0
        while v not in loop_of:
            loop_of[v], pos[v] = s, k
            v, k = nxt[v], k + 1
    chains = []                  # (loop, position of the first vertex, side, path)
    for k, (label, edges) in enumerate(zip(RECTANGLE_SIDES, side_edges)):
        if len(edges) == 0:
            raise ConstraintError(f"rectangle '{name}': side {label} has no edges: label all "
                                  "four sides (bottom, right, top, left)", [name])
        for piece in edge_components(np.asarray(edges, dtype=np.int64)):
            path, closed = order_chain(piece, f"{name} ({label} side)")
            if closed:
                raise ConstraintError(f"rectangle '{name}': a chain of side {label} is a "
                                      "closed loop", [name])
            a, b = int(path[0]), int(path[1])
            if nxt.get(b) == a:
                path = path[::-1]
            elif nxt.get(a) != b:
                raise ConstraintError(f"rectangle '{name}': side {label} has edge ({a}, {b}) "
                                      "off the boundary; label boundary chains only", [name])
            first = int(path[0])
            chains.append((loop_of[first], pos[first], k, np.asarray(path, dtype=np.int64)))
    if len({c[0] for c in chains}) != 1:
        raise ConstraintError(f"rectangle '{name}': its chains lie on more than one boundary "
                              "loop", [name])
    chains.sort(key=lambda c: c[1])
    labels = [c[2] for c in chains]
    for r in range(len(chains)):
        seq = labels[r:] + labels[:r]
        if seq[0] == 0 and all(x <= y for x, y in zip(seq, seq[1:])):
            ordered = chains[r:] + chains[:r]
            return [[c[3] for c in ordered if c[2] == k] for k in range(4)]
    raise ConstraintError(f"rectangle '{name}': going round the boundary the sides do not "
                          "come in the order bottom, right, top, left", [name])
