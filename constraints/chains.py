"""Mesh-level constraints -> ordered island-level chains, regions and pins (pure numpy).

A chain is marked as a set of mesh edges (Blender storage) or as an ordered vertex list
(batch JSON). `resolve` checks it is one simple path or loop on the mesh, then maps it into
every island it touches: a chain crossing a seam becomes one piece per island (noted), a chain
that leaves the selected faces is an error.

Island-level representation (what `constraints.reduce` consumes):

- line: `vertices` an open island-vertex path;
- circle: `vertices` a loop, first vertex not repeated;
- keep_shape: `vertices` a path; a closed loop repeats its first vertex at the end (the only
  way a chain type that may be open or closed says which it is; the batch JSON uses the same
  convention);
- keep_region: `faces` island triangle indices;
- rectangle: `sides` four island-vertex paths, each starting at the previous one's end;
- angle: `a`, `b` names of island-level lines;
- pin: `vertex` an island vertex.

A piece of a split chain is named "<name> [k/N]" so reports stay unambiguous; an angle whose
lines were split relates the pieces that share an island.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..solvers.errors import ConstraintError
from .model import CHAIN_TYPES, RECTANGLE_SIDES, Constraint
from .rectangle import is_multi_chain
from .validate import validate_constraints


@dataclass
class IslandTopology:
    """What `resolve` needs of one island.

    F : (m,3) int64 island triangles (island-vertex indices)
    mesh_vertex : (n,) int64 mesh vertex index of every island vertex
    face_index : (m,) int64 mesh polygon index of every island triangle
    """
    F: np.ndarray
    mesh_vertex: np.ndarray
    face_index: np.ndarray


def order_chain(edges: np.ndarray, name: str) -> tuple[np.ndarray, bool]:
    """Order an unordered edge set into one simple path or loop.

    Parameters
    ----------
    edges : (k,2) int vertex pairs (any order, any direction)
    name : the constraint's name, for messages

    Returns
    -------
    vertices : (k+1,) int64 for a path, (k,) for a loop (first vertex not repeated)
    closed : bool

    Raises
    ------
    ConstraintError naming the constraint for no edges, a branch (a vertex on more than two
    chain edges) or a gap (the edges form several pieces).
    """
    E = np.unique(np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1), axis=0)
    E = E[E[:, 0] != E[:, 1]]
    if len(E) == 0:
        raise ConstraintError(f"constraint '{name}' has no edges", [name])
    verts, inv = np.unique(E, return_inverse=True)
    inv = inv.reshape(-1, 2)
    deg = np.bincount(inv.ravel(), minlength=len(verts))
    if (deg > 2).any():
        raise ConstraintError(f"constraint '{name}' branches at vertex "
                              f"{int(verts[np.argmax(deg > 2)])}: mark a single chain",
                              [name])
    ends = np.flatnonzero(deg == 1)
    closed = len(ends) == 0
    # walk the chain with an adjacency list of at most two neighbours per vertex
    nbr = np.full((len(verts), 2), -1, dtype=np.int64)
    fill = np.zeros(len(verts), dtype=np.int64)
    for a, b in inv:
        nbr[a, fill[a]] = b
        fill[a] += 1
        nbr[b, fill[b]] = a
        fill[b] += 1
    start = 0 if closed else ends[0]
    order = [start]
    prev, cur = -1, start
    while True:
        nxt = nbr[cur, 0] if nbr[cur, 0] != prev else nbr[cur, 1]
        if nxt < 0 or nxt == start:
            break
        order.append(nxt)
        prev, cur = cur, nxt
    if len(order) != len(verts):
        pieces = len(ends) // 2 if not closed else 2
        raise ConstraintError(f"constraint '{name}' has a gap: its edges form "
                              f"{max(pieces, 2)} separate pieces; mark one connected chain",
                              [name])
    return verts[np.asarray(order)], closed


def _mesh_chain(c: Constraint) -> tuple[np.ndarray, bool]:
    """Ordered mesh-vertex chain of a chain constraint (edges or vertices given)."""
    if len(c.vertices):
        # validated: distinct vertices, except that a loop may repeat its first at the end
        v = np.asarray(c.vertices, dtype=np.int64)
        closed = c.type == "circle"
        if len(v) > 2 and v[0] == v[-1]:
            v, closed = v[:-1], True
        return v, closed
    return order_chain(c.edges, c.name)


def _check_kind(c: Constraint, closed: bool, n: int) -> None:
    if c.type == "line" and closed:
        raise ConstraintError(f"line '{c.name}' is a closed loop: a loop cannot be straight "
                              "(mark it as a circle or keep shape)", [c.name])
    if c.type == "circle" and not closed:
        raise ConstraintError(f"circle '{c.name}' is an open chain: mark a closed loop",
                              [c.name])
    if c.type == "circle" and n < 3:
        raise ConstraintError(f"circle '{c.name}' needs at least 3 edges", [c.name])
    if c.type == "line" and n < 3:
        raise ConstraintError(f"line '{c.name}' needs at least 2 edges to be straightened",
                              [c.name])


class _IslandEdges:
    """Lookup of island edges by their mesh-vertex pair, for all islands at once."""

    def __init__(self, islands: list[IslandTopology]):
        keys, rows = [], []
        self.n_mesh = 1 + max(int(t.mesh_vertex.max()) for t in islands) if islands else 1
        for k, t in enumerate(islands):
            F = np.asarray(t.F, dtype=np.int64)
            H = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
            M = np.asarray(t.mesh_vertex, dtype=np.int64)[H]
            keys.append(np.minimum(M[:, 0], M[:, 1]) * self.n_mesh + np.maximum(M[:, 0], M[:, 1]))
            rows.append(np.column_stack([np.full(len(H), k), H]))
        self.keys = np.concatenate(keys) if keys else np.zeros(0, dtype=np.int64)
        self.rows = np.concatenate(rows) if rows else np.zeros((0, 3), dtype=np.int64)
        self.present = np.zeros(self.n_mesh, dtype=bool)
        for t in islands:
            self.present[np.asarray(t.mesh_vertex, dtype=np.int64)] = True

    def has_vertex(self, v: np.ndarray) -> np.ndarray:
        """(k,) bool: mesh vertex v_t is a vertex of some island."""
        v = np.asarray(v, dtype=np.int64)
        inside = (v >= 0) & (v < self.n_mesh)
        out = np.zeros(len(v), dtype=bool)
        out[inside] = self.present[v[inside]]
        return out

    def find(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """For each mesh edge (a_t, b_t): (r,3) rows (island, island vertex of a, of b)."""
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
        # a vertex in no island joins no island edge (and must not wrap the int64 key)
        known = np.maximum(a, b) < self.n_mesh
        q = np.where(known, np.minimum(a, b) * self.n_mesh + np.maximum(a, b), -1)
        # both halfedges of an interior edge match; np.unique keeps one row per direction
        return [np.unique(self.rows[self.keys == qk], axis=0) if qk >= 0 else
                np.zeros((0, 3), dtype=np.int64) for qk in q]


def _pieces_per_island(c: Constraint, chain: np.ndarray, closed: bool,
                       islands: list[IslandTopology], lookup: _IslandEdges,
                       label: str = "", sides: tuple = ()):
    """Island-vertex paths of a mesh chain, per island: {island: [path, ...]}, or None when
    no edge of the chain is in the islands and the chain lies outside them.

    label : how messages name the chain ("line 'x'"); default "constraint '<name>'"
    sides : (name, number of edges) per part of the chain (a rectangle's sides), so that a
        message can say which side a bad pair is on

    Raises ConstraintError for consecutive vertices that are both in the islands but share no
    island edge (a chain given vertex by vertex that skips along the mesh, or an edge of no
    unwrapped face), and for a chain partly outside the islands.
    """
    label = label or f"constraint '{c.name}'"
    a = chain if closed else chain[:-1]
    b = np.roll(chain, -1) if closed else chain[1:]
    found = lookup.find(a, b)
    missing = np.array([len(h) == 0 for h in found], dtype=bool)
    # both ends unwrapped but no edge between them: not an edge path, whatever the selection
    jump = np.flatnonzero(missing & lookup.has_vertex(a) & lookup.has_vertex(b))
    if len(jump):
        t = int(jump[0])
        where = ""
        if sides:
            bounds = np.cumsum([n for _, n in sides])
            where = f" side {sides[int(np.searchsorted(bounds, t, side='right'))][0]}:"
        raise ConstraintError(f"{label}:{where} vertices {int(a[t])} and {int(b[t])} are not "
                              "joined by an edge of the unwrapped faces: consecutive vertices "
                              "of a chain must share an edge (list every vertex along the "
                              "path)", [c.name])
    if missing.all():
        return None
    if missing.any():
        t = int(np.argmax(missing))
        raise ConstraintError(f"{label} leaves the selected faces (edge "
                              f"{int(a[t])}-{int(b[t])} is not in any selected face): select "
                              "every face along the chain", [c.name])
    result: dict[int, list] = {}
    for k in np.unique(np.concatenate([h[:, 0] for h in found])):
        M = islands[k].mesh_vertex
        edges = []
        for t, h in enumerate(found):
            for row in h[h[:, 0] == k]:
                u, v = int(row[1]), int(row[2])
                edges.append((u, v) if M[u] == a[t] else (v, u))
        result[int(k)] = _island_paths(np.array(edges, dtype=np.int64), len(M), c.name)
    return result


def _island_paths(E: np.ndarray, n: int, name: str) -> list[tuple[np.ndarray, bool]]:
    """The connected pieces of a chain's island edges, each a simple path or loop.

    E : (k,2) int64 island-vertex edges, each directed along the mesh chain
    n : island vertex count

    Returns (path, closed) per piece, the path running in the mesh chain's direction.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    _, lab = connected_components(coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])),
                                             shape=(n, n)), directed=False)
    paths = []
    for comp in np.unique(lab[E[:, 0]]):
        sub = E[lab[E[:, 0]] == comp]
        path, sub_closed = order_chain(sub, name)
        # keep the mesh chain's direction: orient the path along its first edge
        if not sub_closed and len(path) > 1:
            first = [tuple(e) for e in sub]
            if (int(path[0]), int(path[1])) not in first:
                path = path[::-1]
        elif sub_closed:
            if (int(path[0]), int(path[1])) not in {tuple(e) for e in sub}:
                path = np.roll(path[::-1], 1)
        paths.append((path, sub_closed))
    return paths


def _place_chain(c: Constraint, islands: list[IslandTopology], lookup: _IslandEdges
                 ) -> tuple[list[tuple[int, Constraint]], list[str]]:
    """A line, circle or keep_shape mapped into the islands it touches.

    Returns
    -------
    placed : (island, island-level copy) per kept piece: `vertices` an island path (a closed
        keep_shape repeats its first vertex), `edges` empty; a piece of a chain split at a
        seam is named "<name> [k/N]"
    notes : chain outside the selection, split at a seam, single-edge pieces skipped
    """
    chain, closed = _mesh_chain(c)
    _check_kind(c, closed, len(chain) + (1 if closed else 0))
    pieces = _pieces_per_island(c, chain, closed, islands, lookup, f"{c.type} '{c.name}'")
    if pieces is None:
        return [], [f"{c.type} '{c.name}' is outside the selected faces: skipped"]
    notes = []
    flat = [(k, p, cl) for k, ps in sorted(pieces.items()) for p, cl in ps]
    if len(flat) > 1:
        notes.append(f"{c.type} '{c.name}' crosses a seam: split into {len(flat)} "
                     f"pieces in {len(pieces)} island(s)")
    placed = []
    for j, (k, path, cl) in enumerate(flat):
        name = c.name if len(flat) == 1 else f"{c.name} [{j + 1}/{len(flat)}]"
        if c.type == "circle" and not cl:
            raise ConstraintError(f"circle '{c.name}' is cut open by a seam: a circle "
                                  "must lie in one island", [c.name])
        # a single edge is straight and keeps its shape under any similarity
        if c.type in ("line", "keep_shape") and not cl and len(path) < 3:
            notes.append(f"{c.type} '{name}' has a single edge in island {k}: skipped")
            continue
        verts = np.concatenate([path, path[:1]]) if (c.type == "keep_shape" and cl) else path
        placed.append((k, replace(c, name=name, vertices=verts,
                                  edges=np.zeros((0, 2), dtype=np.int64))))
    return placed, notes


def _place_region(c: Constraint, islands: list[IslandTopology], lookup: _IslandEdges
                  ) -> tuple[list[tuple[int, Constraint]], list[str]]:
    """A keep_region's mesh polygons -> island triangle indices, one copy per island touched
    (`faces` (k,) int island triangles); notes as `_place_chain`."""
    faces = np.asarray(c.faces, dtype=np.int64)
    hits = {k: np.flatnonzero(np.isin(t.face_index, faces)) for k, t in enumerate(islands)}
    hits = {k: h for k, h in hits.items() if len(h)}
    covered = np.isin(faces, np.concatenate([t.face_index for t in islands])) \
        if islands else np.zeros(len(faces), dtype=bool)
    if not covered.any():
        return [], [f"keep region '{c.name}' is outside the selected faces: skipped"]
    if not covered.all():
        raise ConstraintError(f"keep region '{c.name}' leaves the selected faces "
                              f"({int((~covered).sum())} of its faces are not "
                              "selected)", [c.name])
    notes = []
    if len(hits) > 1:
        notes.append(f"keep region '{c.name}' crosses a seam: split into "
                     f"{len(hits)} islands")
    placed = []
    for j, (k, h) in enumerate(sorted(hits.items())):
        name = c.name if len(hits) == 1 else f"{c.name} [{j + 1}/{len(hits)}]"
        placed.append((k, replace(c, name=name, faces=h)))
    return placed, notes


def _place_rectangle(c: Constraint, islands: list[IslandTopology], lookup: _IslandEdges
                     ) -> tuple[list[tuple[int, Constraint]], list[str]]:
    """A rectangle's four mesh-vertex sides -> four island-vertex paths in its one island.

    Validated before: four sides of >= 1 edge, each starting where the previous one ends,
    together one simple loop. The island loop is rotated (and reversed) so that it starts
    and runs like the mesh loop, then cut at the same side lengths.
    """
    if is_multi_chain(c):
        return _place_side_chains(c, islands, lookup)
    sides = c.sides
    loop = np.concatenate([s[:-1] for s in sides])
    side_c = Constraint("keep_shape", c.name, vertices=loop)
    pieces = _pieces_per_island(side_c, loop, True, islands, lookup,
                                f"rectangle '{c.name}'",
                                tuple(zip(RECTANGLE_SIDES, [len(s) - 1 for s in sides])))
    if pieces is None:
        return [], [f"rectangle '{c.name}' is outside the selected faces: skipped"]
    if len(pieces) != 1 or len(pieces[next(iter(pieces))]) != 1 \
            or not pieces[next(iter(pieces))][0][1]:
        raise ConstraintError(f"rectangle '{c.name}' crosses a seam: its four "
                              "sides must lie in one island", [c.name])
    k = next(iter(pieces))
    path = pieces[k][0][0]
    M = islands[k].mesh_vertex
    start = int(np.flatnonzero(M[path] == loop[0])[0])
    path = np.roll(path, -start)
    if M[path[1]] != loop[1]:
        path = np.roll(path[::-1], 1)
    bounds = np.cumsum([0] + [len(s) - 1 for s in sides])
    ring = np.concatenate([path, path[:1]])
    isl_sides = [ring[bounds[j]:bounds[j + 1] + 1] for j in range(4)]
    return [(k, replace(c, sides=isl_sides))], []


def _place_side_chains(c: Constraint, islands: list[IslandTopology], lookup: _IslandEdges
                       ) -> tuple[list[tuple[int, Constraint]], list[str]]:
    """A rectangle whose sides are lists of chains (ch. 8.4): every chain -> one island-vertex
    path in the same one island, in the chain's own order."""
    placed, where = [], set()
    for label, side in zip(RECTANGLE_SIDES, c.sides):
        out = []
        for j, chain in enumerate(side):
            what = f"rectangle '{c.name}' side {label} chain {j + 1}"
            pieces = _pieces_per_island(c, chain, False, islands, lookup, what)
            if pieces is None:
                return [], [f"rectangle '{c.name}' is outside the selected faces: skipped"]
            if len(pieces) != 1 or len(pieces[next(iter(pieces))]) != 1:
                raise ConstraintError(f"{what} crosses a seam: a rectangle's chains must lie "
                                      "in one island", [c.name])
            k = next(iter(pieces))
            path = pieces[k][0][0]
            if islands[k].mesh_vertex[path[0]] != chain[0]:
                path = path[::-1]
            where.add(k)
            out.append(np.asarray(path, dtype=np.int64))
        placed.append(out)
    if len(where) != 1:
        raise ConstraintError(f"rectangle '{c.name}' spans {len(where)} islands: its chains "
                              "must lie in one island", [c.name])
    return [(where.pop(), replace(c, sides=placed))], []


def _place_pin(c: Constraint, islands: list[IslandTopology], lookup: _IslandEdges
               ) -> tuple[list[tuple[int, Constraint]], list[str]]:
    """A pin's mesh vertex -> every island vertex that copies it (a vertex on a seam is in
    several islands, or twice in one), named "<name> [k/N]" within an island."""
    hits = [(k, np.flatnonzero(np.asarray(t.mesh_vertex) == c.vertex))
            for k, t in enumerate(islands)]
    hits = [(k, h) for k, h in hits if len(h)]
    notes = [] if hits else [f"pin '{c.name}' is outside the selected faces: skipped"]
    placed = []
    for k, h in hits:
        for j, v in enumerate(h):
            name = c.name if len(h) == 1 else f"{c.name} [{j + 1}/{len(h)}]"
            placed.append((k, replace(c, name=name, vertex=int(v))))
    return placed, notes


_PLACE = {"line": _place_chain, "circle": _place_chain, "keep_shape": _place_chain,
          "keep_region": _place_region, "rectangle": _place_rectangle, "pin": _place_pin}


def _check_angle_refs(c: Constraint, by_name: dict[str, Constraint]) -> None:
    """Raise ConstraintError unless angle `c` relates two distinct existing lines."""
    for ref in (c.a, c.b):
        if ref not in by_name:
            raise ConstraintError(f"angle '{c.name}' refers to '{ref}', which does not "
                                  "exist", [c.name, ref])
        if by_name[ref].type != "line":
            raise ConstraintError(f"angle '{c.name}' relates '{ref}', a "
                                  f"{by_name[ref].type}: angles relate two lines",
                                  [c.name, ref])
    if c.a == c.b:
        raise ConstraintError(f"angle '{c.name}' relates line '{c.a}' to itself", [c.name])


def _place_angle(c: Constraint, by_name: dict[str, Constraint],
                 lines: dict[str, dict[int, list[str]]]
                 ) -> tuple[list[tuple[int, Constraint]], list[str]]:
    """An angle between two mesh-level lines -> one copy per island holding a piece of both.

    lines : line name -> {island: [island-level piece names]}; the copy relates the first
        piece of each line in that island
    """
    _check_angle_refs(c, by_name)
    if not (by_name[c.a].enabled and by_name[c.b].enabled):
        return [], [f"angle '{c.name}' relates a disabled line: skipped"]
    pa, pb = lines.get(c.a, {}), lines.get(c.b, {})
    common = sorted(set(pa) & set(pb))
    if not pa or not pb:
        return [], [f"angle '{c.name}': a related line is outside the selected faces: "
                    "skipped"]
    if not common:
        raise ConstraintError(f"angle '{c.name}' relates lines '{c.a}' and '{c.b}' in "
                              "different islands: an angle needs both in one island",
                              [c.name, c.a, c.b])
    placed = []
    for k in common:
        name = c.name if len(common) == 1 else f"{c.name} [island {k}]"
        placed.append((k, replace(c, name=name, a=pa[k][0], b=pb[k][0])))
    return placed, []


def resolve(constraints: list[Constraint], islands: list[IslandTopology],
            n_vertices: int | None = None, n_faces: int | None = None
            ) -> tuple[list[list[Constraint]], list[str]]:
    """Mesh-level constraints -> island-level constraints per island, plus report notes.

    Parameters
    ----------
    constraints : mesh-level constraints (chains as `edges` or `vertices`, regions as
        polygon `faces`, rectangle `sides` as mesh-vertex chains, pins as mesh vertex)
    islands : the islands being unwrapped
    n_vertices, n_faces : the mesh's vertex and polygon counts, when known: indices beyond
        them are errors (without them, indices in no island count as outside the selection)

    Returns
    -------
    per_island : list (one per island) of island-level Constraint copies (see module doc);
        disabled constraints are dropped
    notes : messages for the report (chains split at seams, constraints outside the selection)

    Raises
    ------
    ConstraintError naming the constraint: a field `validate.validate_constraints` refuses
    (kinds, ranges, duplicate names), branches, gaps, consecutive vertices that share no
    edge, a loop marked line, an open chain marked circle, a chain leaving the selected faces,
    an angle between constraints that are not lines or lie in different islands.
    """
    constraints = validate_constraints(constraints, n_vertices, n_faces)
    per_island: list[list[Constraint]] = [[] for _ in islands]
    notes: list[str] = []
    lookup = _IslandEdges(islands)
    # angles relate lines by name, so they are placed after every chain: where each chain
    # ended up, name -> {island: [island-level name, ...]}
    placed: dict[str, dict[int, list[str]]] = {}
    enabled = [c for c in constraints if c.enabled]
    for c in enabled:
        if c.type == "angle":
            continue
        if c.type not in _PLACE:
            raise ConstraintError(f"constraint '{c.name}' has unknown type {c.type!r}",
                                  [c.name])
        copies, more = _PLACE[c.type](c, islands, lookup)
        notes += more
        for k, copy in copies:
            per_island[k].append(copy)
            if c.type in CHAIN_TYPES:
                placed.setdefault(c.name, {}).setdefault(k, []).append(copy.name)
    by_name = {c.name: c for c in constraints}
    for c in enabled:
        if c.type == "angle":
            copies, more = _place_angle(c, by_name, placed)
            notes += more
            for k, copy in copies:
                per_island[k].append(copy)
    return per_island, notes
