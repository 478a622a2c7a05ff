"""constraints.validate: every bad value, from JSON or from the Python API, is a ConstraintError
naming the constraint and the field (never a TypeError, IndexError, OverflowError,
RecursionError, ValueError or LinAlgError from deeper down); bad mesh arrays are MeshErrors."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from constrained_unwrap.constraints.chains import IslandTopology, resolve
from constrained_unwrap.constraints.io import load_constraints_json, parse_constraints
from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.constraints.validate import validate_constraint
from constrained_unwrap.solvers.errors import ConstraintError, MeshError
from constrained_unwrap.solve import solve_island

from meshgen import grid

V, F = grid(4, 4)                                   # 25 vertices, 32 triangles
IDX = np.arange(25).reshape(5, 5)
ISLANDS = [IslandTopology(F, np.arange(len(V)), np.arange(len(F)))]
ROW = [int(v) for v in IDX[2, 1:4]]                 # an interior row: a valid line
SIDES = [IDX[0, :].tolist(), IDX[:, 4].tolist(), IDX[4, ::-1].tolist(), IDX[::-1, 0].tolist()]
HUGE = 10 ** 5000                                   # beyond what Python turns into a string

# (type, field, value, fragment of the message): one bad field on an otherwise valid
# constraint named "bad"
BAD = [
    ("line", "vertices", None, "must be a list of integer indices, got None"),
    ("line", "vertices", {"a": 1}, "must be a list of integer indices, got a dict"),
    ("line", "vertices", [[0, 1], [2]], "found a list of 2"),
    ("line", "vertices", "11 12 13", "must be a list of integer indices, got '11 12 13'"),
    ("line", "vertices", [11, 12.0, 13], "found 12.0"),
    ("line", "vertices", np.array([11.0, 12.0, 13.0]), "found 11.0"),
    ("line", "vertices", [11, True, 13], "found True"),
    ("line", "vertices", [11, 12, 2 ** 70], f"vertex index {2 ** 70} out of range"),
    ("line", "vertices", [11, 12, HUGE], "vertex index an integer of about 5001 digits out"),
    ("line", "vertices", [11, 12, -1], "vertex index -1 out of range"),
    ("line", "vertices", [11, 12, 11], "visits vertex 11 more than once"),
    ("line", "vertices", [], "has 0 vertices (edges not given); at least 3 are needed"),
    ("line", "vertices", [11], "has 1 vertices; at least 3 are needed"),
    ("line", "edges", [[11, 12]], "has 1 edges; at least 2 are needed"),
    ("line", "edges", [[11, 12], [12]], "must be a list of [i, j] integer pairs"),
    ("line", "edges", [[11, 12], [12, 12]], "has an edge from vertex 12 to itself"),
    ("circle", "vertices", [6, 7, 12, 6, 11], "visits vertex 6 more than once"),
    ("line", "weight", "2", "must be a finite number in [0, 1e+12], got '2'"),
    ("line", "weight", 10 ** 400, "must be a finite number in [0, 1e+12]"),
    ("line", "weight", 1e30, "must be a finite number in [0, 1e+12], got 1e+30"),
    ("line", "weight", -1.0, "got -1.0"),
    ("line", "weight", float("nan"), "got nan"),
    ("line", "scale", "1", "must be a finite number in [1e-06, 1e+06], got '1'"),
    ("line", "scale", 10 ** 400, "must be a finite number in [1e-06, 1e+06]"),
    ("line", "scale", 0.0, "got 0.0"),
    ("line", "direction_degrees", float("nan"), "in [-360, 360], got nan"),
    ("line", "direction_degrees", 1e300, "in [-360, 360], got 1e+300"),
    ("line", "direction", "DIAGONAL", "unknown direction 'DIAGONAL'; use FREE, U, V"),
    ("line", "mode", None, "unknown mode None; use similar or exact"),
    ("line", "hard", "yes", 'must be true or false'),
    ("angle", "degrees", "90", "must be a finite number in [-360, 360], got '90'"),
    ("angle", "degrees", 10 ** 400, "must be a finite number in [-360, 360]"),
    ("angle", "degrees", float("inf"), "got inf"),
    ("rectangle", "sides", SIDES[:3], "must be four vertex lists (bottom, right, top, left), "
                                      "got 3 sides"),
    ("rectangle", "sides", SIDES + [[0, 1]], "got 5 sides"),
    ("rectangle", "sides", [], "got 0 sides"),
    ("rectangle", "side right", [SIDES[0], [4], SIDES[2], SIDES[3]], "has 1 vertices"),
    ("rectangle", "size", [2.0], "must be two finite numbers [width, height]"),
    ("rectangle", "size", [1e9, 1e-9], "width / height ratio of 1e+18; at most 1e+06"),
    ("rectangle", "size", [1.0, float("nan")], "got nan"),
    ("keep_region", "faces", [], "is empty: a keep_region needs at least one face"),
    ("keep_region", "faces", [3, 3], "lists face 3 more than once"),
    ("keep_region", "faces", [3, 32], "face index 32 out of range"),
    ("keep_region", "faces", [3, -2], "face index -2 out of range"),
    ("pin", "uv", (0.5, 0.5, 0.5), "must be two finite numbers [u, v], got a "),
    ("pin", "uv", (0.5, float("inf")), "got inf"),
    ("pin", "uv", (0.5, 1e300), "got 1e+300"),
    ("pin", "vertex", None, "must be an integer vertex index, got None"),
    ("pin", "vertex", 2 ** 70, f"vertex index {2 ** 70} out of range"),
    ("pin", "vertex", 25, "vertex index 25 out of range"),
]
VALID = {"line": dict(vertices=ROW), "circle": dict(vertices=[6, 7, 12, 11]),
         "keep_region": dict(faces=[3, 4]), "pin": dict(vertex=12, uv=(0.5, 0.5)),
         "rectangle": dict(sides=SIDES), "angle": dict(a="l1", b="l2", degrees=90.0)}
LINES = [Constraint("line", "l1", vertices=np.array(ROW)),
         Constraint("line", "l2", vertices=IDX[1:4, 3])]


def _bad_constraint(ctype, field, value):
    kwargs = dict(VALID[ctype])
    if field == "side right":
        kwargs["sides"] = value
    else:
        kwargs[field] = value
    if field == "edges":
        kwargs.pop("vertices")
    if field == "hard":
        kwargs["weight"] = 1.0
    c = Constraint(ctype, "bad", **kwargs)
    return [c, *LINES] if ctype == "angle" else [c]


def _check(err, field):
    message = str(err.value)
    assert "'bad'" in message and field in message, message
    assert err.value.names == ("bad",)


@pytest.mark.parametrize("ctype, field, value, fragment", BAD,
                         ids=[f"{t}-{f}-{m[:30]}" for t, f, _, m in BAD])
def test_a_bad_field_is_named_by_resolve(ctype, field, value, fragment):
    with pytest.raises(ConstraintError) as err:
        resolve(_bad_constraint(ctype, field, value), ISLANDS, len(V), len(F))
    assert fragment in str(err.value)
    _check(err, field)


@pytest.mark.parametrize("method", ["ARAP", "LSCM", "ABF"])
@pytest.mark.parametrize("ctype, field, value, fragment", BAD,
                         ids=[f"{t}-{f}-{m[:30]}" for t, f, _, m in BAD])
def test_a_bad_field_is_named_by_every_solver(method, ctype, field, value, fragment):
    """The same constraint handed straight to a solver (island-level indices)."""
    with pytest.raises(ConstraintError) as err:
        solve_island(method, V, F, constraints=_bad_constraint(ctype, field, value))
    assert fragment.replace("the mesh has", "the island has") in str(err.value) or \
        fragment in str(err.value)
    _check(err, field)


def test_the_valid_base_constraints_pass():
    """Control: the constraints BAD spoils one field of are valid as they stand."""
    for ctype in VALID:
        cons = _bad_constraint(ctype, "enabled", True)
        per, notes = resolve(cons, ISLANDS, len(V), len(F))
        assert len(per[0]) == len(cons) and notes == []
        UV, info = solve_island("LSCM", V, F, constraints=per[0])
        assert np.isfinite(UV).all()


def _json_value(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


JSON_BAD = [b for b in BAD if b[1] not in ("edges", "hard", "side right")]


@pytest.mark.parametrize("ctype, field, value, fragment", JSON_BAD,
                         ids=[f"{t}-{f}-{m[:30]}" for t, f, _, m in JSON_BAD])
def test_a_bad_field_is_named_by_the_json_reader(ctype, field, value, fragment):
    entry = {"type": ctype, "name": "bad",
             **{k: _json_value(v) for k, v in VALID[ctype].items()}}
    entries = [entry]
    if ctype == "angle":
        entry.update(a=1, b=2)
        entries += [{"type": "line", "vertices": ROW},
                    {"type": "line", "vertices": IDX[1:4, 3].tolist()}]
    if field == "direction_degrees":
        entry["direction"] = "ANGLE"
    entry[field] = _json_value(value)
    with pytest.raises(ConstraintError) as err:
        parse_constraints({"constraints": entries}, len(V), len(F))
    assert fragment in str(err.value)
    message = str(err.value)
    assert message.startswith("constraint 0 ('bad'): ") and field in message


def test_json_files_with_huge_integers_and_deep_nesting(tmp_path):
    """A 5000-digit index (Python refuses to convert it) and a 100 000-deep list (json.loads
    recurses per level) are named like any other bad value."""
    path = tmp_path / "c.json"
    path.write_text('{"constraints": [{"type": "line", "name": "bad", "vertices": [11, 12, '
                    + "7" * 5000 + "]}]}")
    with pytest.raises(ConstraintError, match="vertex index an integer of 5000 digits out of"):
        parse_constraints(load_constraints_json(path), len(V), len(F))
    path.write_text('{"constraints": [{"type": "line", "name": "bad", "vertices": '
                    + "[" * 100000 + "]" * 100000 + "}]}")
    with pytest.raises(ConstraintError, match=r"constraint 0: vertices is nested more than 32 "
                                              r"levels deep \(line 1, column 91\)"):
        load_constraints_json(path)
    path.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(ConstraintError, match="the document is nested more than 32 levels"):
        load_constraints_json(path)
    # control: an ordinary file with a long name string and nested sides loads
    doc = {"constraints": [{"type": "rectangle", "name": "[" * 50, "sides": SIDES}]}
    path.write_text(json.dumps(doc))
    assert parse_constraints(load_constraints_json(path), len(V), len(F))[0].name == "[" * 50


@pytest.mark.parametrize("Vbad, Fbad, fragment", [
    (None, F, "vertex array must have shape (n,3)"),
    ([["a", "b", "c"]] * 25, F, "vertex positions must be an (n,3) array of numbers"),
    ([[0, 0, 0], [1, 0]] + [[0, 0, 0]] * 23, F, "vertex positions must be an (n,3) array"),
    (np.where(np.arange(25)[:, None] == 7, np.nan, V), F, "NaN"),
    (V, np.where(F == 12, -3, F), "face 5 refers to vertex -3, which does not exist"),
    (V, np.where(F == 12, 25, F), "face 5 refers to vertex 25, which does not exist (the mesh "
                                  "has 25 vertices, 0..24)"),
    (V, F.astype(float), "face indices must be integers below 2**63, got float64"),
    (V, [[0, 1, 2 ** 70]] + F.tolist()[1:], "face indices must be integers below 2**63"),
    (V, [[0, 1]] + F.tolist()[1:], "faces must be an (m,3) array of vertex indices"),
])
@pytest.mark.parametrize("method", ["ARAP", "LSCM", "ABF"])
def test_bad_mesh_arrays_are_mesh_errors(method, Vbad, Fbad, fragment):
    with pytest.raises(MeshError) as err:
        solve_island(method, Vbad, Fbad)
    assert fragment in str(err.value)


def test_validate_normalises_the_fields():
    c = validate_constraint(Constraint("rectangle", "r", sides=[tuple(s) for s in SIDES],
                                       size=[np.float32(2), 1], weight=np.int64(3),
                                       hard=np.bool_(False)))
    assert all(s.dtype == np.int64 for s in c.sides) and c.size == (2.0, 1.0)
    assert type(c.weight) is float and c.hard is False


def test_the_compile_step_names_the_bad_field():
    """Solvers take compiled rows only; the one way to rows, `compile_island`, validates."""
    from constrained_unwrap.constraints.compile import compile_island
    with pytest.raises(ConstraintError, match="line 'bad': vertices must be a list of integer "
                                              "indices, got None"):
        compile_island(V, F, [Constraint("line", "bad", vertices=None)])


@pytest.mark.parametrize("constraints, fragment", [
    (Constraint("line", "bad", vertices=ROW), "constraints must be a list of Constraint, got "
                                              "a Constraint"),
    ([{"type": "line"}], "expected a Constraint, got a dict"),
    ([Constraint("line", "", vertices=ROW)], '"name" must be a non-empty string'),
    ([Constraint("straight", "bad", vertices=ROW)], "'bad': unknown type 'straight'"),
    ([Constraint("line", "bad", vertices=ROW), Constraint("line", "bad", vertices=ROW)],
     "constraint names must be unique: 'bad'"),
])
def test_the_constraint_list_itself_is_checked(constraints, fragment):
    with pytest.raises(ConstraintError, match=re.escape(fragment)):
        solve_island("LSCM", V, F, constraints=constraints)
    with pytest.raises(ConstraintError, match=re.escape(fragment)):
        resolve(constraints, ISLANDS)


def test_a_json_chain_given_as_edges_is_named():
    doc = {"constraints": [{"type": "line", "name": "bad", "edges": [[11, 12], [12, 13]]}]}
    with pytest.raises(ConstraintError, match=r"constraint 0 \('bad'\): unknown key\(s\) "
                                              r"'edges' for a line"):
        parse_constraints(doc, len(V), len(F))
