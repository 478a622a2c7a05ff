"""One set of checks for a constraint's fields, for every way constraints come in (pure numpy).

The JSON reader (`constraints.io`), the mesh-level array API (`constraints.chains.resolve`)
and the island-level one (`constraints.reduce.reduce_island`, reached by
`solve.solve_island` and `constraints.compile`) call `validate_constraints`, so a
bad value is a `ConstraintError` naming the constraint and the field, whatever its source,
before any solver code sees it. What a field may hold:

| field | type | allowed |
|---|---|---|
| type | str | one of TYPES |
| name | str | non-empty; unique in one list |
| enabled, hard, axis_aligned | bool | |
| mode | str | "similar" or "exact" |
| weight | number | 0 .. MAX_WEIGHT (soft constraints; 0 ignores it) |
| scale | number | SCALE_RANGE (mode exact: UV length / 3D length) |
| degrees, direction_degrees | number | -MAX_DEGREES .. MAX_DEGREES |
| direction | str | one of DIRECTIONS |
| vertices | integers | a chain: line >= 3 distinct vertices; circle, keep_shape >= 3, |
| | | the first may repeat at the end (a closed loop) |
| edges | (k,2) integers | instead of vertices: line >= 2 edges, circle >= 3, keep_shape >= 2 |
| faces | integers | keep_region: >= 1, distinct |
| sides | 4 integer lists | rectangle: bottom, right, top, left, >= 2 vertices each, |
| | | each starting where the previous ends, one simple loop; or 4 lists |
| | | of chains (>= 2 vertices each, ch. 8.4), a vertex in two only as a joint |
| size | () or 2 numbers | rectangle: each in SIZE_RANGE, longer / shorter <= MAX_ASPECT |
| vertex | integer | pin |
| uv | 2 numbers | pin: each within +-MAX_UV |
| a, b | str | angle: names of two different line constraints |

Indices are Python or numpy integers (not bools, not floats), >= 0 and below the number of
vertices (faces) when it is known; at mesh level without a mesh size only >= 0 is checked
and `resolve` treats vertices in no island as outside the selection.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..solvers.errors import ConstraintError
from .model import CHAIN_TYPES, DIRECTIONS, MODES, RECTANGLE_SIDES, TYPES, Constraint

# A soft constraint's penalty is its weight times the energy's scale; the solvers use weights
# above their stiffest accurate one as that one (noted). Far beyond it a weight is a hard
# constraint given the wrong way, and its square (the penalty's normal equations) leaves the
# range where double precision adds the energy to it at all: 1e12 squared is 1e24, 1e8 times
# the 1e16 that float64 resolves.
MAX_WEIGHT = 1e12
# mode exact: UV length = scale * 3D length; Blender's own property stops at 1e-6. Twelve
# orders of magnitude between the smallest and the largest keep every product of a scale
# with the mesh's lengths far inside float64.
SCALE_RANGE = (1e-6, 1e6)
# An angle beyond a full turn is a typo, and one beyond ~1e15 degrees has no digits left
# below a degree (exp(i * 1e300 rad) is noise).
MAX_DEGREES = 360.0
# Rectangle size in 3D units: the widest range of real meshes (nanometres to a thousand
# kilometres) with room. The aspect bound keeps each side's edges within 1e6 of the other
# side's; relations between them carry the ratio, and a 1e6 : 1 rectangle is already a line.
SIZE_RANGE = (1e-9, 1e9)
MAX_ASPECT = 1e6
# Pinned UV positions: UDIM tiles go to 10; a million tiles away is a typo.
MAX_UV = 1e6
# Python integers are unbounded; indices beyond this are out of range for any mesh (and
# their products with a mesh size must stay inside int64 in edge keys).
_MAX_INDEX = 2 ** 62


def validate_constraints(constraints, n_vertices: int | None = None,
                         n_faces: int | None = None) -> list[Constraint]:
    """Checked, normalised copies of a list of constraints.

    Parameters
    ----------
    constraints : list or tuple of `Constraint`
    n_vertices, n_faces : vertex and face counts the indices refer to (island-level: the
        island's; mesh-level: the mesh's), or None to check only that indices are >= 0

    Returns
    -------
    list[Constraint] with index fields as int64 arrays (edges (k,2)), sides a list of four
    int64 arrays, numbers as float, uv and size as tuples of float

    Raises
    ------
    ConstraintError naming the constraint and the field, with the allowed values.
    """
    if not isinstance(constraints, (list, tuple)):
        raise ConstraintError(f"constraints must be a list of Constraint, got "
                              f"{describe(constraints)}")
    out = [validate_constraint(c, n_vertices, n_faces) for c in constraints]
    names = [c.name for c in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConstraintError(f"constraint names must be unique: {', '.join(map(repr, dup))}",
                              dup)
    return out


def validate_constraint(c, n_vertices: int | None = None, n_faces: int | None = None,
                        label: str | None = None) -> Constraint:
    """Checked, normalised copy of one constraint (see the module's table).

    label : how messages name the constraint; default "<type> '<name>'" (the JSON reader
        passes "constraint <index> ('<name>')")
    """
    if not isinstance(c, Constraint):
        raise ConstraintError(f"expected a Constraint, got {describe(c)}")
    if not (isinstance(c.name, str) and c.name.strip()):
        raise ConstraintError(f"{label or 'constraint'}: \"name\" must be a non-empty string, "
                              f"got {describe(c.name)}")
    if not (isinstance(c.type, str) and c.type in TYPES):
        raise ConstraintError(f"{label or repr(c.name)}: unknown type {describe(c.type)}; use "
                              f"one of {', '.join(TYPES)}", [c.name])
    label = label or f"{c.type} {c.name!r}"
    check = _Checker(label, c.name)
    fields = dict(enabled=check.flag("enabled", c.enabled), hard=check.flag("hard", c.hard),
                  mode=check.choice("mode", c.mode, MODES),
                  weight=check.number("weight", c.weight, 0.0, MAX_WEIGHT),
                  scale=check.number("scale", c.scale, *SCALE_RANGE))
    if c.type in CHAIN_TYPES:
        fields.update(_chain_fields(check, c, n_vertices))
    elif c.type == "keep_region":
        faces = check.indices("faces", c.faces, n_faces, "face")
        if len(faces) == 0:
            raise check.error("faces", "is empty: a keep_region needs at least one face")
        check.distinct("faces", faces, "face", "lists")
        fields["faces"] = faces
    elif c.type == "rectangle":
        fields.update(_rectangle_fields(check, c, n_vertices))
    elif c.type == "pin":
        if not _is_integer(c.vertex):
            raise check.error("vertex", f"must be an integer vertex index, got "
                              f"{describe(c.vertex)}")
        fields["vertex"] = int(check.indices("vertex", [c.vertex], n_vertices, "vertex")[0])
        fields["uv"] = check.pair("uv", c.uv, -MAX_UV, MAX_UV, "[u, v]")
    elif c.type == "angle":
        fields["degrees"] = check.number("degrees", c.degrees, -MAX_DEGREES, MAX_DEGREES)
        for key in ("a", "b"):
            ref = getattr(c, key)
            if not (isinstance(ref, str) and ref.strip()):
                raise check.error(key, f"must name a line constraint, got {describe(ref)}")
        if c.a == c.b:
            raise check.error("a", f"and \"b\" are the same line ({c.a!r}); an angle relates "
                              "two different lines")
    if c.type == "line":
        fields["direction"] = check.choice("direction", c.direction, DIRECTIONS)
        fields["direction_degrees"] = check.number("direction_degrees", c.direction_degrees,
                                                   -MAX_DEGREES, MAX_DEGREES)
    return replace(c, **fields)


# ------------------------------------------------------------------------------ per type
_MIN_VERTICES = {"line": 3, "circle": 3, "keep_shape": 3}
_MIN_EDGES = {"line": 2, "circle": 3, "keep_shape": 2}


def _chain_fields(check: "_Checker", c: Constraint, n_vertices) -> dict:
    """vertices or edges of a line, circle or keep_shape."""
    vertices = check.indices("vertices", c.vertices, n_vertices, "vertex")
    edges = check.indices("edges", c.edges, n_vertices, "vertex", pairs=True)
    if len(vertices) and len(edges):
        raise check.error("vertices", "and edges are both given: give the chain as an ordered "
                          "vertex list or as a set of edges, not both")
    if len(edges):
        if len(edges) < _MIN_EDGES[c.type]:
            raise check.error("edges", f"has {len(edges)} edges; at least "
                              f"{_MIN_EDGES[c.type]} are needed")
        loops = np.flatnonzero(edges[:, 0] == edges[:, 1])
        if len(loops):
            raise check.error("edges", f"has an edge from vertex {int(edges[loops[0], 0])} to "
                              "itself")
        return {"edges": edges, "vertices": np.zeros(0, dtype=np.int64)}
    closing = c.type != "line" and len(vertices) > 1 and vertices[0] == vertices[-1]
    loop = vertices[:-1] if closing else vertices
    if len(loop) < _MIN_VERTICES[c.type]:
        what = "vertices (edges not given)" if len(loop) == 0 else "vertices"
        raise check.error("vertices", f"has {len(loop)} {what}; at least "
                          f"{_MIN_VERTICES[c.type]} are needed")
    check.distinct("vertices", loop, "vertex", "visits",
                   " (a loop repeats only its first vertex, at the end)" if c.type != "line"
                   else ": a line is an open chain (mark a loop as a circle or keep shape)")
    return {"vertices": vertices, "edges": np.zeros((0, 2), dtype=np.int64)}


def _rectangle_fields(check: "_Checker", c: Constraint, n_vertices) -> dict:
    """sides (four joined vertex chains) and size of a rectangle."""
    if not (isinstance(c.sides, (list, tuple)) and len(c.sides) == 4):
        got = f"{len(c.sides)} sides" if isinstance(c.sides, (list, tuple)) else \
            describe(c.sides)
        raise check.error("sides", f"must be four vertex lists (bottom, right, top, left), got "
                          f"{got}")
    if any(_is_chain_list(side) for side in c.sides):
        sides = _side_chain_lists(check, c, n_vertices)
        if not _meets_at_corners(sides):
            return {"sides": sides, "size": _rectangle_size_field(check, c)}
        sides = [side[0] for side in sides]    # one chain per side, corners shared
    else:
        sides = [check.indices(f"side {s}", side, n_vertices, "vertex")
                 for s, side in zip(RECTANGLE_SIDES, c.sides)]
    for s, side in zip(RECTANGLE_SIDES, sides):
        if len(side) < 2:
            raise check.error(f"side {s}", f"has {len(side)} vertices; at least 2 are needed "
                              "(one edge)")
    for k in range(4):
        prev, nxt = sides[k], sides[(k + 1) % 4]
        if prev[-1] != nxt[0]:
            raise check.error(
                f"side {RECTANGLE_SIDES[(k + 1) % 4]}",
                f"starts at vertex {int(nxt[0])}, but side {RECTANGLE_SIDES[k]} ends at vertex "
                f"{int(prev[-1])}; each side must start where the previous one ends (bottom, "
                "right, top, left, back to bottom)")
    loop = np.concatenate([side[:-1] for side in sides])
    uniq, counts = np.unique(loop, return_counts=True)
    if np.any(counts > 1):
        raise check.error("sides", f"visit vertex {int(uniq[counts > 1][0])} more than once; "
                          "the four sides must form one simple loop")
    return {"sides": sides, "size": _rectangle_size_field(check, c)}


def _rectangle_size_field(check: "_Checker", c: Constraint) -> tuple:
    """A rectangle's size: () or (width, height) in `SIZE_RANGE` with a bounded aspect."""
    size = ()
    if not (isinstance(c.size, (list, tuple, np.ndarray)) and len(c.size) == 0):
        size = check.pair("size", c.size, *SIZE_RANGE, "[width, height] in 3D units, or () "
                          "for the means of opposite sides")
        if max(size) > MAX_ASPECT * min(size):
            raise check.error("size", f"{list(size)} has a width / height ratio of "
                              f"{max(size) / min(size):.3g}; at most {MAX_ASPECT:.0e} is "
                              "allowed")
    return size


def _is_chain_list(side) -> bool:
    """True when a side is given as a list of chains (lists of vertex indices)."""
    return (isinstance(side, (list, tuple)) and len(side) > 0
            and all(isinstance(ch, (list, tuple, np.ndarray)) for ch in side))


def _side_chain_lists(check: "_Checker", c: Constraint, n_vertices) -> list[list[np.ndarray]]:
    """Four lists of chains (ch. 8.4): each chain >= 2 vertices; a vertex in two chains only
    as the end of one and the start of the next (counter-clockwise along the boundary)."""
    sides = []
    for s, side in zip(RECTANGLE_SIDES, c.sides):
        chains = side if _is_chain_list(side) else [side]
        sides.append([check.indices(f"side {s} chain {j + 1}", ch, n_vertices, "vertex")
                      for j, ch in enumerate(chains)])
        for j, ch in enumerate(sides[-1]):
            if len(ch) < 2:
                raise check.error(f"side {s} chain {j + 1}", f"has {len(ch)} vertices; at "
                                  "least 2 are needed (one edge)")
    chains = [ch for side in sides for ch in side]
    seen = {}
    for j, ch in enumerate(chains):
        for t, v in enumerate(ch.tolist()):
            joint = (t == 0 and v == chains[j - 1][-1]) or (
                t == len(ch) - 1 and v == chains[(j + 1) % len(chains)][0])
            if v in seen and not joint or v in seen and seen[v] > 1:
                raise check.error("sides", f"visit vertex {v} more than once; a vertex may "
                                  "only join the end of one chain to the start of the next")
            seen[v] = seen.get(v, 0) + 1
    return sides


def _meets_at_corners(sides) -> bool:
    """One chain per side and each side starting where the previous one ends."""
    return all(len(side) == 1 for side in sides) and all(
        sides[k][0][-1] == sides[(k + 1) % 4][0][0] for k in range(4))


# ------------------------------------------------------------------------------ values
class LongInteger(int):
    """An integer literal too long to convert (the JSON reader's stand-in for one): its value
    is 2**64 with the literal's sign, beyond any index or number range, and `digits` says how
    long the literal was."""

    def __new__(cls, text: str):
        self = super().__new__(cls, -2 ** 64 if text.startswith("-") else 2 ** 64)
        self.digits = len(text.lstrip("-"))
        return self


def describe(value) -> str:
    """A short description of any value for a message (never a long or recursive repr)."""
    if isinstance(value, LongInteger):
        return f"an integer of {value.digits} digits"
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (int, np.integer)):
        value = int(value)
        if value.bit_length() > 256:
            # str() of a huge int is slow and, past 4300 digits, refused by Python
            return f"an integer of about {int(value.bit_length() * np.log10(2)) + 1} digits"
        return repr(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        return repr(value if len(value) <= 40 else value[:40] + "...")
    if value is None:
        return "None"
    if isinstance(value, (list, tuple)):
        return f"a {type(value).__name__} of {len(value)}"
    if isinstance(value, np.ndarray):
        return f"an array of {value.dtype} with shape {value.shape}"
    return f"a {type(value).__name__}"


def _is_integer(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


class _Checker:
    """Field checks of one constraint; every error names the constraint and the field."""

    def __init__(self, label: str, name: str):
        self.label, self.name = label, name

    def error(self, field: str, text: str) -> ConstraintError:
        quoted = field if field in ("vertices", "edges", "faces", "sides") or \
            field.startswith("side ") else f'"{field}"'
        return ConstraintError(f"{self.label}: {quoted} {text}", [self.name])

    def flag(self, field: str, value) -> bool:
        if not isinstance(value, (bool, np.bool_)):
            raise self.error(field, f"must be true or false, got {describe(value)}")
        return bool(value)

    def choice(self, field: str, value, allowed) -> str:
        if not (isinstance(value, str) and value in allowed):
            raise ConstraintError(f"{self.label}: unknown {field} {describe(value)}; use "
                                  f"{', '.join(allowed[:-1])} or {allowed[-1]}", [self.name])
        return value

    def number(self, field: str, value, lo: float, hi: float) -> float:
        """A real number in [lo, hi] (ints of any size, floats, numpy scalars; not bools)."""
        ok = isinstance(value, (int, float, np.integer, np.floating)) and \
            not isinstance(value, (bool, np.bool_))
        if ok and isinstance(value, (int, np.integer)):
            ok = abs(int(value)) <= 2 ** 1000            # float() of a huge int overflows
        x = float(value) if ok else float("nan")
        if not (lo <= x <= hi):                         # NaN fails too
            raise self.error(field, f"must be a finite number in [{lo:g}, {hi:g}], got "
                             f"{describe(value)}")
        return x

    def pair(self, field: str, value, lo: float, hi: float, what: str) -> tuple:
        if isinstance(value, np.ndarray) and value.ndim == 1:
            value = value.tolist()
        if not (isinstance(value, (list, tuple)) and len(value) == 2):
            raise self.error(field, f"must be two finite numbers {what}, got {describe(value)}")
        return tuple(self.number(field, x, lo, hi) for x in value)

    def indices(self, field: str, value, bound, kind: str, pairs: bool = False) -> np.ndarray:
        """(k,) int64 indices (or (k,2) with `pairs`) from integers in [0, bound)."""
        shape = "a list of [i, j] integer pairs" if pairs else "a list of integer indices"
        if isinstance(value, np.ndarray):
            if value.size == 0:
                return np.zeros((0, 2) if pairs else 0, dtype=np.int64)
            if np.issubdtype(value.dtype, np.integer):
                if value.ndim != (2 if pairs else 1) or (pairs and value.shape[1] != 2):
                    raise self.error(field, f"must be {shape}, got {describe(value)}")
                if value.dtype.kind == "u" and value.max() >= _MAX_INDEX:
                    raise self.out_of_range(field, int(value.max()), bound, kind)
                return self._in_range(field, value.astype(np.int64), bound, kind)
            value = value.tolist()          # floats, bools, objects: named below
        if not isinstance(value, (list, tuple)):
            raise self.error(field, f"must be {shape}, got {describe(value)}")
        if pairs:
            odd = next((p for p in value if not (isinstance(p, (list, tuple, np.ndarray))
                                                 and len(p) == 2)), None)
            if odd is not None or any(isinstance(p, np.ndarray) and p.ndim != 1
                                      for p in value):
                raise self.error(field, f"must be {shape} (found {describe(odd)})")
            flat = [x for p in value for x in p]
        else:
            flat = list(value)
        bad = [x for x in flat if not _is_integer(x)]
        if bad:
            raise self.error(field, f"must be {shape} (found {describe(bad[0])})")
        big = next((x for x in flat if not -_MAX_INDEX < int(x) < _MAX_INDEX), None)
        if big is not None:
            raise self.out_of_range(field, big, bound, kind)
        arr = np.array(flat, dtype=np.int64)
        return self._in_range(field, arr.reshape(-1, 2) if pairs else arr, bound, kind)

    def _in_range(self, field, arr, bound, kind) -> np.ndarray:
        flat = arr.reshape(-1)
        bad = np.flatnonzero((flat < 0) | (flat >= (bound if bound is not None else _MAX_INDEX)))
        if len(bad):
            raise self.out_of_range(field, int(flat[bad[0]]), bound, kind)
        return arr

    def out_of_range(self, field, index, bound, kind) -> ConstraintError:
        plural = {"vertex": "vertices", "face": "faces"}[kind]
        where = (f"the mesh has {bound} {plural}, indices 0..{bound - 1}" if bound is not None
                 else f"{plural} are numbered from 0")
        return self.error(field, f"has {kind} index {describe(index)} out of range ({where})")

    def distinct(self, field: str, arr, kind: str, verb: str, hint: str = "") -> None:
        uniq, counts = np.unique(arr, return_counts=True)
        if np.any(counts > 1):
            raise self.error(field, f"{verb} {kind} {int(uniq[counts > 1][0])} more than "
                             f"once{hint}")
