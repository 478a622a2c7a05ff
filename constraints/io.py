"""Constraints from JSON (the batch command's ``--constraints FILE.json``); pure, no bpy.

The format (issue 3, item 9), vertex indices and face indices of the input mesh::

    {"constraints": [
        {"type": "line", "vertices": [3, 4, 5, ...], "direction": "U"},
        {"type": "circle", "vertices": [...]},
        {"type": "keep_shape", "vertices": [...]},
        {"type": "keep_region", "faces": [...]},
        {"type": "angle", "a": 0, "b": 1, "degrees": 90},
        {"type": "rectangle", "sides": [[...], [...], [...], [...]]},
        {"type": "pin", "vertex": 12, "uv": [0.5, 0.5]}
    ]}

Every entry may carry ``name`` (default ``"<type> <index>"``, e.g. ``"line 0"``), ``enabled``
(default true), ``mode`` (``"similar"``, the default, or ``"exact"``), ``scale`` (mode exact:
lengths are the 3D lengths times this, default 1; ARAP, paper ch. 6.2.2) and ``weight`` (a
weight given makes the constraint soft with that weight; without one it is hard).
Type-specific options: ``direction`` of a line (``"FREE"``, ``"U"``, ``"V"``, ``"ANGLE"``
with ``direction_degrees``, or a number of degrees from the U axis); ``axis_aligned`` and
``size`` (``[width, height]`` in 3D units; default the means of opposite sides, ch. 8.4) of a
rectangle. ``a`` and ``b`` of an angle index this list and must be lines; they become the
lines' names. A circle's vertices form a closed loop (the first vertex is not repeated;
a repeated first vertex at the end is accepted and dropped). A keep_shape chain is closed
when its last vertex repeats its first. Rectangle sides are bottom, right, top, left, each
starting at the previous one's last vertex, the left side ending where the bottom starts.

Chains are checked here only for what the JSON alone can tell (indices, lengths, repeats);
whether consecutive vertices share a mesh edge is checked by ``constraints.chains.resolve``,
which names the constraint the same way.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..solvers.errors import ConstraintError
from .model import DIRECTIONS, MODES, TYPES, Constraint

_COMMON_KEYS = {"type", "name", "enabled", "mode", "weight", "scale"}
_TYPE_KEYS = {
    "line": {"vertices", "direction", "direction_degrees"},
    "circle": {"vertices"},
    "keep_shape": {"vertices"},
    "keep_region": {"faces"},
    "angle": {"a", "b", "degrees"},
    "rectangle": {"sides", "axis_aligned", "size"},
    "pin": {"vertex", "uv"},
}
# Fewest vertices of a chain that can carry the constraint: a line needs an inner vertex to
# straighten (three; constraints.chains asks the same), a circle a polygon (three), a shape
# something beyond a single edge (three).
_MIN_VERTICES = {"line": 3, "circle": 3, "keep_shape": 3}
_PLURAL = {"vertex": "vertices", "face": "faces"}


def load_constraints_json(path: str | Path) -> dict:
    """Read and JSON-decode a constraints file.

    Returns the decoded document (checked by :func:`parse_constraints`). Raises
    ConstraintError when the file cannot be read or is not valid JSON.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConstraintError(f"cannot read constraints file {path}: "
                              f"{exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConstraintError(f"constraints file {path} is not UTF-8 text") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConstraintError(f"constraints file {path} is not valid JSON: {exc.msg} "
                              f"(line {exc.lineno}, column {exc.colno})") from None


def check_document(doc) -> list[dict]:
    """The list of constraint entries of a decoded document, checked for shape only.

    Checks what does not depend on a mesh (types, keys, value kinds, angle references),
    so that a bad file can be reported before any mesh is read.

    Raises
    ------
    ConstraintError naming the entry (index and name) and the problem.
    """
    if not isinstance(doc, dict) or "constraints" not in doc:
        raise ConstraintError('constraints file: expected an object {"constraints": [...]}')
    extra = set(doc) - {"constraints"}
    if extra:
        raise ConstraintError(f"constraints file: unknown top-level key(s) {_keys(extra)}; "
                              'only "constraints" is allowed')
    entries = doc["constraints"]
    if not isinstance(entries, list):
        raise ConstraintError('constraints file: "constraints" must be a list')
    for index, entry in enumerate(entries):
        _check_entry_shape(index, entry, entries)
    return entries


def parse_constraints(doc, n_vertices: int, n_faces: int) -> list[Constraint]:
    """Mesh-level constraints from a decoded constraints document.

    Parameters
    ----------
    doc : the decoded JSON (a dict with a "constraints" list), see the module docstring
    n_vertices : number of vertices of the mesh the indices refer to
    n_faces : number of polygons of that mesh (for keep_region)

    Returns
    -------
    list[Constraint] in the file's order; chains in ``vertices`` (ordered mesh vertex
    indices, closed loops without the repeated first vertex), regions in ``faces``,
    rectangle ``sides`` as four (k_i,) int arrays, angle ``a``/``b`` as line names.

    Raises
    ------
    ConstraintError naming the entry: unknown type or key, a value of the wrong kind, an
    index out of range, a chain too short or repeating a vertex, rectangle sides that do
    not join, an angle whose a/b is not a line, duplicate names.
    """
    entries = check_document(doc)
    names = [_name(i, e) for i, e in enumerate(entries)]
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise ConstraintError(f"constraints {seen[name]} and {i} are both named {name!r}; "
                                  "names must be unique")
        seen[name] = i
    out = []
    for index, entry in enumerate(entries):
        out.append(_build(index, entry, names, n_vertices, n_faces))
    return out


# ----------------------------------------------------------------------------------------------
# shape checks (no mesh needed)


def _keys(keys) -> str:
    return ", ".join(repr(k) for k in sorted(keys))


def _label(index: int, entry) -> str:
    if isinstance(entry, dict) and isinstance(entry.get("name"), str) and entry["name"].strip():
        return f"constraint {index} ({entry['name']!r})"
    return f"constraint {index}"


def _name(index: int, entry: dict) -> str:
    return entry["name"] if "name" in entry else f"{entry['type']} {index}"


def _is_int(value) -> bool:
    # JSON true/false decode to bool, a subclass of int: not an index.
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _check_entry_shape(index: int, entry, entries: list) -> None:
    label = _label(index, entry)
    if not isinstance(entry, dict):
        raise ConstraintError(f"{label}: expected an object, got {type(entry).__name__}")
    ctype = entry.get("type")
    if ctype is None:
        raise ConstraintError(f"{label}: missing \"type\" (one of {', '.join(TYPES)})")
    if ctype not in TYPES:
        raise ConstraintError(f"{label}: unknown type {ctype!r}; use one of {', '.join(TYPES)}")
    allowed = _COMMON_KEYS | _TYPE_KEYS[ctype]
    extra = set(entry) - allowed
    if extra:
        raise ConstraintError(f"{label}: unknown key(s) {_keys(extra)} for a {ctype}; "
                              f"allowed: {_keys(allowed)}")
    if "name" in entry and not (isinstance(entry["name"], str) and entry["name"].strip()):
        raise ConstraintError(f"{label}: \"name\" must be a non-empty string")
    if "enabled" in entry and not isinstance(entry["enabled"], bool):
        raise ConstraintError(f"{label}: \"enabled\" must be true or false")
    if "mode" in entry and entry["mode"] not in MODES:
        raise ConstraintError(f"{label}: unknown mode {entry['mode']!r}; use "
                              f"{' or '.join(MODES)}")
    if "scale" in entry and not (_is_number(entry["scale"]) and entry["scale"] > 0):
        raise ConstraintError(f"{label}: \"scale\" must be a finite number > 0, got "
                              f"{entry['scale']!r}")
    if "weight" in entry and not (_is_number(entry["weight"]) and entry["weight"] > 0):
        raise ConstraintError(f"{label}: \"weight\" must be a finite number > 0, got "
                              f"{entry['weight']!r}")
    required = {"line": ("vertices",), "circle": ("vertices",), "keep_shape": ("vertices",),
                "keep_region": ("faces",), "angle": ("a", "b", "degrees"),
                "rectangle": ("sides",), "pin": ("vertex", "uv")}[ctype]
    missing = [k for k in required if k not in entry]
    if missing:
        article = "an" if ctype[0] in "aeiou" else "a"
        raise ConstraintError(f"{label}: {article} {ctype} needs {_keys(missing)}")
    if ctype in ("line", "circle", "keep_shape"):
        _check_index_list(label, "vertices", entry["vertices"])
    elif ctype == "keep_region":
        _check_index_list(label, "faces", entry["faces"])
        if not entry["faces"]:
            raise ConstraintError(f"{label}: a keep_region needs at least one face")
    elif ctype == "rectangle":
        sides = entry["sides"]
        if not (isinstance(sides, list) and len(sides) == 4):
            raise ConstraintError(f"{label}: \"sides\" must be a list of four vertex lists "
                                  "(bottom, right, top, left)")
        for side_name, side in zip(("bottom", "right", "top", "left"), sides):
            _check_index_list(label, f"side {side_name}", side)
        if "axis_aligned" in entry and not isinstance(entry["axis_aligned"], bool):
            raise ConstraintError(f"{label}: \"axis_aligned\" must be true or false")
        size = entry.get("size", [])
        if not (isinstance(size, list) and len(size) in (0, 2)
                and all(_is_number(x) and x > 0 for x in size)):
            raise ConstraintError(f"{label}: \"size\" must be [width, height], two finite "
                                  "numbers > 0 (3D units), or left out for the means of "
                                  "opposite sides")
    elif ctype == "pin":
        if not _is_int(entry["vertex"]):
            raise ConstraintError(f"{label}: \"vertex\" must be an integer vertex index")
        uv = entry["uv"]
        if not (isinstance(uv, list) and len(uv) == 2 and all(_is_number(x) for x in uv)):
            raise ConstraintError(f"{label}: \"uv\" must be two finite numbers [u, v]")
    elif ctype == "angle":
        if not _is_number(entry["degrees"]):
            raise ConstraintError(f"{label}: \"degrees\" must be a finite number")
        for key in ("a", "b"):
            ref = entry[key]
            if not _is_int(ref):
                raise ConstraintError(f"{label}: \"{key}\" must be the index of a line "
                                      "constraint in this list")
            if not 0 <= ref < len(entries):
                raise ConstraintError(f"{label}: \"{key}\" = {ref} is out of range: the file "
                                      f"has {len(entries)} constraints (indices 0.."
                                      f"{len(entries) - 1})")
            target = entries[ref]
            if not (isinstance(target, dict) and target.get("type") == "line"):
                kind = target.get("type") if isinstance(target, dict) else None
                raise ConstraintError(f"{label}: \"{key}\" = {ref} is a {kind}, not a line; "
                                      "an angle relates two line constraints")
        if entry["a"] == entry["b"]:
            raise ConstraintError(f"{label}: \"a\" and \"b\" are the same line ({entry['a']}); "
                                  "an angle relates two different lines")
    if ctype == "line":
        _check_direction(label, entry)


def _check_index_list(label: str, what: str, value) -> None:
    if not (isinstance(value, list) and all(_is_int(x) for x in value)):
        raise ConstraintError(f"{label}: {what} must be a list of integer indices")


def _check_direction(label: str, entry: dict) -> None:
    direction = entry.get("direction", "FREE")
    if _is_number(direction):
        if "direction_degrees" in entry:
            raise ConstraintError(f"{label}: give the angle either as \"direction\": <degrees> "
                                  "or as \"direction_degrees\", not both")
        return
    if not (isinstance(direction, str) and direction.upper() in DIRECTIONS):
        raise ConstraintError(f"{label}: unknown direction {direction!r}; use "
                              f"{', '.join(DIRECTIONS)} or a number of degrees")
    if "direction_degrees" in entry:
        if direction.upper() != "ANGLE":
            raise ConstraintError(f"{label}: \"direction_degrees\" needs \"direction\": "
                                  "\"ANGLE\"")
        if not _is_number(entry["direction_degrees"]):
            raise ConstraintError(f"{label}: \"direction_degrees\" must be a finite number")
    elif direction.upper() == "ANGLE":
        raise ConstraintError(f"{label}: \"direction\": \"ANGLE\" needs \"direction_degrees\"")


# ----------------------------------------------------------------------------------------------
# building (with the mesh's sizes)


def _indices(label: str, what: str, values: list, bound: int, kind: str) -> np.ndarray:
    def out_of_range(index) -> ConstraintError:
        return ConstraintError(f"{label}: {what} has {kind} index {index} out of range (the "
                               f"mesh has {bound} {_PLURAL[kind]}, indices 0..{bound - 1})")
    try:
        arr = np.asarray(values, dtype=np.int64).reshape(-1)
    except OverflowError:
        # JSON integers are unbounded; one beyond int64 is out of range for any mesh
        raise out_of_range(next(x for x in values if abs(x) >= 2 ** 63)) from None
    bad = np.flatnonzero((arr < 0) | (arr >= bound))
    if len(bad):
        raise out_of_range(int(arr[bad[0]]))
    return arr


def _chain(label: str, what: str, values: list, n_vertices: int, closed: bool,
           min_vertices: int) -> np.ndarray:
    arr = _indices(label, what, values, n_vertices, "vertex")
    if closed and len(arr) > 1 and arr[0] == arr[-1]:
        arr = arr[:-1]
    if len(arr) < min_vertices:
        raise ConstraintError(f"{label}: {what} has {len(arr)} vertices; at least "
                              f"{min_vertices} are needed")
    uniq, counts = np.unique(arr, return_counts=True)
    if np.any(counts > 1):
        raise ConstraintError(f"{label}: {what} visits vertex {int(uniq[counts > 1][0])} "
                              "more than once")
    return arr


def _build(index: int, entry: dict, names: list[str], n_vertices: int,
           n_faces: int) -> Constraint:
    ctype = entry["type"]
    label = _label(index, entry)
    c = Constraint(type=ctype, name=names[index], enabled=entry.get("enabled", True),
                   mode=entry.get("mode", "similar"))
    if "weight" in entry:
        c.hard = False
        c.weight = float(entry["weight"])
    c.scale = float(entry.get("scale", 1.0))
    if ctype in ("line", "circle"):
        c.vertices = _chain(label, "vertices", entry["vertices"], n_vertices,
                            closed=ctype == "circle", min_vertices=_MIN_VERTICES[ctype])
    elif ctype == "keep_shape":
        raw = entry["vertices"]
        if len(raw) > 2 and raw[0] == raw[-1]:
            # A repeated first vertex marks a closed chain; the model takes closed chains as
            # an edge set (vertices hold open chains and loops without the repeat).
            loop = _chain(label, "vertices", raw, n_vertices, closed=True,
                          min_vertices=_MIN_VERTICES[ctype])
            c.edges = np.column_stack([loop, np.roll(loop, -1)])
        else:
            c.vertices = _chain(label, "vertices", raw, n_vertices, closed=False,
                                min_vertices=_MIN_VERTICES[ctype])
    elif ctype == "keep_region":
        faces = _indices(label, "faces", entry["faces"], n_faces, "face")
        uniq = np.unique(faces)
        if len(uniq) < len(faces):
            raise ConstraintError(f"{label}: faces lists a face more than once")
        c.faces = faces
    elif ctype == "angle":
        c.a = names[entry["a"]]
        c.b = names[entry["b"]]
        c.degrees = float(entry["degrees"])
    elif ctype == "rectangle":
        sides = [_chain(label, f"side {s}", side, n_vertices, closed=False, min_vertices=2)
                 for s, side in zip(("bottom", "right", "top", "left"), entry["sides"])]
        order = ("bottom", "right", "top", "left")
        for k in range(4):
            prev, nxt = sides[k], sides[(k + 1) % 4]
            if prev[-1] != nxt[0]:
                raise ConstraintError(
                    f"{label}: side {order[(k + 1) % 4]} starts at vertex {int(nxt[0])}, but "
                    f"side {order[k]} ends at vertex {int(prev[-1])}; each side must start "
                    "where the previous one ends (bottom, right, top, left, back to bottom)")
        loop = np.concatenate([side[:-1] for side in sides])
        uniq, counts = np.unique(loop, return_counts=True)
        if np.any(counts > 1):
            raise ConstraintError(f"{label}: the sides visit vertex {int(uniq[counts > 1][0])} "
                                  "more than once; the four sides must form one simple loop")
        c.sides = sides
        c.axis_aligned = bool(entry.get("axis_aligned", False))
        c.size = tuple(float(x) for x in entry.get("size", []))
    elif ctype == "pin":
        c.vertex = int(_indices(label, "vertex", [entry["vertex"]], n_vertices, "vertex")[0])
        c.uv = (float(entry["uv"][0]), float(entry["uv"][1]))
    if ctype == "line":
        direction = entry.get("direction", "FREE")
        if _is_number(direction):
            c.direction = "ANGLE"
            c.direction_degrees = float(direction)
        else:
            c.direction = direction.upper()
            c.direction_degrees = float(entry.get("direction_degrees", 0.0))
    return c
