"""Constraints from JSON (the batch command's ``--constraints FILE.json``); pure, no bpy.

The format, vertex indices and face indices of the input mesh::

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
starting at the previous one's last vertex, the left side ending where the bottom starts;
or (paper ch. 8.4, a patch whose trimmed-away boundary is free) each side a list of chains,
``"sides": [[[...], [...]], [[...]], ...]``, every chain counter-clockwise along the mesh
boundary, chains of a side in order, sides that need not meet (the boundary between the
chains moves freely inside the rectangle; see ``constraints.rectangle.rectangle_frame``).

The file's structure (keys, types, angle references, direction forms) is checked here; every
value is checked by ``constraints.validate`` — the same checks the Python API gets — with the
allowed ranges in its messages. Whether consecutive vertices share a mesh edge is checked by
``constraints.chains.resolve``, which names the constraint the same way.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..solvers.errors import ConstraintError
from .model import DIRECTIONS, TYPES, Constraint
from .validate import LongInteger, describe, validate_constraint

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
# Deepest nesting a constraints document has: {"constraints": [{"sides": [[...]]}]} is 4.
# A file json.loads cannot decode for its depth is reported at the first level beyond this.
MAX_DEPTH = 32
# Integer literals longer than this are out of range for any mesh; Python refuses to convert
# more than 4300 digits at all, so they are not converted.
_MAX_DIGITS = 30


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) <= _MAX_DIGITS:
        return int(text)
    return LongInteger(text)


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
        return json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise ConstraintError(f"constraints file {path} is not valid JSON: {exc.msg} "
                              f"(line {exc.lineno}, column {exc.colno})") from None
    except RecursionError:
        # json.loads recurses once per nesting level; say where, without recursing
        raise ConstraintError(f"constraints file {path}: {_too_deep(text)}") from None


def _too_deep(text: str) -> str:
    """Where a JSON text nests deeper than MAX_DEPTH ("" if it does not), naming the
    constraint (its index in the list) and the key it is under. A scan without recursion:
    json.loads would recurse once per level and fail with RecursionError."""
    stack: list[str] = []                 # open brackets, at most MAX_DEPTH + 1
    keys: dict[int, str] = {}             # member key of the object at each depth
    entry, in_string, escape, start, last = -1, False, False, 0, ""
    for pos, ch in enumerate(text):
        if in_string:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_string, last = False, text[start + 1:pos]
        elif ch == '"':
            in_string, start = True, pos
        elif ch == ":":
            keys[len(stack)] = last
        elif ch in "[{":
            stack.append(ch)
            in_list = stack[:3] == ["{", "[", "{"] and keys.get(1) == "constraints"
            if len(stack) == 3 and in_list:
                entry, keys[3] = entry + 1, ""
            if len(stack) > MAX_DEPTH:
                line = text.count("\n", 0, pos) + 1
                column = pos - (text.rfind("\n", 0, pos) + 1) + 1
                where = (f"constraint {entry}: {keys.get(3) or 'a value'} is" if in_list
                         else "the document is")
                return (f"{where} nested more than {MAX_DEPTH} levels deep (line {line}, "
                        f"column {column}): constraint values are numbers, names or flat "
                        "lists of indices")
        elif ch in "]}" and stack:
            keys.pop(len(stack), None)
            stack.pop()
    return ""


def check_document(doc) -> list[dict]:
    """The list of constraint entries of a decoded document, checked without a mesh.

    Checks what does not depend on a mesh (types, keys, angle references, and every value
    by `constraints.validate` except index ranges), so that a bad file can be reported
    before any mesh is read.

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
    names = [_name(i, e) for i, e in enumerate(entries)]
    for index, entry in enumerate(entries):
        _build(index, entry, names, None, None)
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
                                  "names must be unique", [name])
        seen[name] = i
    return [_build(index, entry, names, n_vertices, n_faces)
            for index, entry in enumerate(entries)]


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


def _is_json_number(value) -> bool:
    # whether it is finite and in range is for constraints.validate to say
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_entry_shape(index: int, entry, entries: list) -> None:
    label = _label(index, entry)
    if not isinstance(entry, dict):
        raise ConstraintError(f"{label}: expected an object, got {type(entry).__name__}")
    ctype = entry.get("type")
    if ctype is None:
        raise ConstraintError(f"{label}: missing \"type\" (one of {', '.join(TYPES)})")
    if ctype not in TYPES:
        raise ConstraintError(f"{label}: unknown type {describe(ctype)}; use one of "
                              f"{', '.join(TYPES)}")
    allowed = _COMMON_KEYS | _TYPE_KEYS[ctype]
    extra = set(entry) - allowed
    if extra:
        raise ConstraintError(f"{label}: unknown key(s) {_keys(extra)} for a {ctype}; "
                              f"allowed: {_keys(allowed)}")
    if "name" in entry and not (isinstance(entry["name"], str) and entry["name"].strip()):
        raise ConstraintError(f"{label}: \"name\" must be a non-empty string")
    required = {"line": ("vertices",), "circle": ("vertices",), "keep_shape": ("vertices",),
                "keep_region": ("faces",), "angle": ("a", "b", "degrees"),
                "rectangle": ("sides",), "pin": ("vertex", "uv")}[ctype]
    missing = [k for k in required if k not in entry]
    if missing:
        article = "an" if ctype[0] in "aeiou" else "a"
        raise ConstraintError(f"{label}: {article} {ctype} needs {_keys(missing)}")
    if ctype == "angle":
        for key in ("a", "b"):
            ref = entry[key]
            if not _is_int(ref):
                raise ConstraintError(f"{label}: \"{key}\" must be the index of a line "
                                      "constraint in this list")
            if not 0 <= ref < len(entries):
                raise ConstraintError(f"{label}: \"{key}\" = {describe(ref)} is out of range: "
                                      f"the file has {len(entries)} constraints (indices 0.."
                                      f"{len(entries) - 1})")
            target = entries[ref]
            if not (isinstance(target, dict) and target.get("type") == "line"):
                kind = target.get("type") if isinstance(target, dict) else None
                what = f"an {kind}" if str(kind)[:1] in "aeiou" else f"a {kind}"
                raise ConstraintError(f"{label}: \"{key}\" = {ref} is {what}, not a line; "
                                      "an angle relates two line constraints")
        if entry["a"] == entry["b"]:
            raise ConstraintError(f"{label}: \"a\" and \"b\" are the same line ({entry['a']}); "
                                  "an angle relates two different lines")
    if ctype == "line":
        _check_direction(label, entry)


def _check_direction(label: str, entry: dict) -> None:
    direction = entry.get("direction", "FREE")
    if _is_json_number(direction):
        if "direction_degrees" in entry:
            raise ConstraintError(f"{label}: give the angle either as \"direction\": <degrees> "
                                  "or as \"direction_degrees\", not both")
        return
    if not (isinstance(direction, str) and direction.upper() in DIRECTIONS):
        raise ConstraintError(f"{label}: unknown direction {describe(direction)}; use "
                              f"{', '.join(DIRECTIONS)} or a number of degrees")
    if "direction_degrees" in entry:
        if direction.upper() != "ANGLE":
            raise ConstraintError(f"{label}: \"direction_degrees\" needs \"direction\": "
                                  "\"ANGLE\"")
    elif direction.upper() == "ANGLE":
        raise ConstraintError(f"{label}: \"direction\": \"ANGLE\" needs \"direction_degrees\"")


# ----------------------------------------------------------------------------------------------
# building (values checked by constraints.validate, with the mesh's sizes when known)


def _build(index: int, entry: dict, names: list[str], n_vertices: int | None,
           n_faces: int | None) -> Constraint:
    """The checked Constraint of one structurally checked entry."""
    ctype = entry["type"]
    c = Constraint(type=ctype, name=names[index], enabled=entry.get("enabled", True),
                   mode=entry.get("mode", "similar"), hard="weight" not in entry,
                   weight=entry.get("weight", 1.0), scale=entry.get("scale", 1.0))
    if ctype in ("line", "circle", "keep_shape"):
        c.vertices = entry["vertices"]
    elif ctype == "keep_region":
        c.faces = entry["faces"]
    elif ctype == "angle":
        c.a, c.b, c.degrees = names[entry["a"]], names[entry["b"]], entry["degrees"]
    elif ctype == "rectangle":
        c.sides = entry["sides"]
        c.axis_aligned = entry.get("axis_aligned", False)
        c.size = entry.get("size", ())
    elif ctype == "pin":
        c.vertex, c.uv = entry["vertex"], entry["uv"]
    if ctype == "line":
        direction = entry.get("direction", "FREE")
        if _is_json_number(direction):
            c.direction, c.direction_degrees = "ANGLE", direction
        else:
            c.direction = direction.upper()
            c.direction_degrees = entry.get("direction_degrees", 0.0)
    c = validate_constraint(c, n_vertices, n_faces, _label(index, entry))
    closed = len(c.vertices) > 1 and c.vertices[0] == c.vertices[-1]
    if ctype == "circle" and closed:
        c.vertices = c.vertices[:-1]                # the closing repeat is optional
    elif ctype == "keep_shape" and closed:
        # A repeated first vertex marks a closed chain; the model takes closed chains as
        # an edge set (vertices hold open chains and loops without the repeat).
        loop = c.vertices[:-1]
        c.edges, c.vertices = np.column_stack([loop, np.roll(loop, -1)]), c.vertices[:0]
    return c
