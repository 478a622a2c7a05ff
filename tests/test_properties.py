"""Property-based tests over generated meshes and constraint sets (hypothesis).

Families (``tests/fuzz_strategies.py``): valid discs (noisy bent grids, Delaunay discs, fans,
grids with holes, quad / n-gon meshes) with random constraint sets, mesh pathologies and
constraint pathologies. Every case runs through the product the way the batch and the Python
API wire it and is judged by the independent oracle of ``tests/fuzz_oracle.py``:

- no crash (only ``UnwrapError`` and its subclasses may leave the product), no NaN / inf in
  a result, no hang (10 s of CPU time per case);
- "ok implies right": when the product claims ok (``fuzz_oracle.claimed_ok``) the oracle
  finds 0 flipped or degenerate triangles and every hard constraint within 1e-6 (relative)
  or 1e-4 degrees;
- arrays and documents passed in are not changed, and a second run gives byte-equal UVs;
- every error message names the constraint, vertex, face, edge, island or file.

Valid families are tested per method, pathologies per kind, so that a known bug (marked
xfail, strict) takes as little coverage with it as possible.

The default profile ("ci") is derandomised and does not shrink, so ``make test`` is
reproducible and bounded in time (a few hundred examples). ``CU_FUZZ_PROFILE=dev`` draws new
examples and shrinks failures to a minimal one. ``make fuzz`` runs thousands of cases of the
same generators (``tools/fuzz.py``).
"""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings

from fuzz_oracle import FAILURES, run_case
from fuzz_strategies import (CONSTRAINT_PATHOLOGIES, MESH_PATHOLOGIES, METHODS,
                             VALID_FAMILIES, cases)

ARRAY_ROUTES = ("direct", "islands", "obj")

_HEALTH = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
settings.register_profile("ci", derandomize=True, deadline=None, database=None,
                          phases=[Phase.explicit, Phase.generate],
                          suppress_health_check=_HEALTH)
settings.register_profile("dev", deadline=None, suppress_health_check=_HEALTH,
                          max_examples=200)
_PROFILE_NAME = os.environ.get("CU_FUZZ_PROFILE", "ci")
PROFILE = settings.get_profile(_PROFILE_NAME)
# ci: 18 valid (family or route, method) x 30 + 41 pathology kinds x 8 = 868 examples,
# about 45 s of CPU time
VALID_EXAMPLES = 30 if _PROFILE_NAME == "ci" else PROFILE.max_examples
PATHOLOGY_EXAMPLES = 8 if _PROFILE_NAME == "ci" else PROFILE.max_examples // 4
# CPU seconds per case: the generated cases solve in well under a second (0.05 s typical)
TIMEOUT_S = 10.0
# A result must not be any of these; an error must also name what is wrong.
NOT_ALLOWED = set(FAILURES)

# What fails today, and why (to be fixed elsewhere). Strict: a fix turns the xfail into a
# failure that asks for the mark to go.
KNOWN_VALID: dict = {}
KNOWN_BLENDER: dict = {}
KNOWN_MESH = {
}
KNOWN_CONSTRAINT: dict = {}


def _explain(case, out) -> str:
    return (f"{out.outcome}: {out.detail} {out.where}\ncase: "
            f"{json.dumps(case.describe(), default=str)[:3000]}")


def _params(keys, known, slow=()):
    """Parameters `keys`, the `known` failures as strict xfails, the `slow` ones marked."""
    def marks(k):
        return ([pytest.mark.xfail(strict=True, reason=known[k])] if k in known else []) + \
            ([pytest.mark.slow] if k in slow else [])
    return [pytest.param(*k if isinstance(k, tuple) else (k,), marks=marks(k))
            if marks(k) else k for k in keys]


def _check(strategy, examples: int):
    @settings(PROFILE, max_examples=examples)
    @given(strategy)
    def check(case):
        out = run_case(case, timeout=TIMEOUT_S, check_determinism=True)
        assert out.outcome not in NOT_ALLOWED, _explain(case, out)
    check()


@pytest.mark.slow
@pytest.mark.parametrize("family, method", _params(
    [(f, m) for f in VALID_FAMILIES for m in METHODS], KNOWN_VALID))
def test_valid_discs_with_random_constraints(family, method):
    """Generated discs and constraint sets through the array API and the file reader: ok
    (and right), degraded, or a named error; never a crash, NaN, hang, silent wrong
    result, changed input or nondeterminism."""
    _check(cases(family, method=method, routes=ARRAY_ROUTES), VALID_EXAMPLES)


@pytest.mark.blender
@pytest.mark.slow
@pytest.mark.parametrize("method", _params(METHODS, KNOWN_BLENDER))
def test_valid_discs_through_solve_mesh(method):
    """The same through a bpy Mesh, ``unwrap.solve_mesh`` and PACK placement (the
    operator's and the batch's path): the placed UVs are judged."""
    _check(cases(None, method=method, routes=("blender",)), VALID_EXAMPLES)


@pytest.mark.parametrize("kind", _params(MESH_PATHOLOGIES, KNOWN_MESH))
def test_mesh_pathologies(kind):
    """Each class of broken mesh gives a named error (or, where it is still a valid input,
    a right result), with the input untouched."""
    _check(cases("mesh_pathology", kind=kind), PATHOLOGY_EXAMPLES)


@pytest.mark.parametrize("kind", _params(CONSTRAINT_PATHOLOGIES, KNOWN_CONSTRAINT,
                                         slow={"many_lines"}))
def test_constraint_pathologies(kind):
    """Each class of broken constraint input (JSON document, file text or Python API) gives
    a named error naming the constraint (or a right result), with the input untouched."""
    _check(cases("constraint_pathology", kind=kind), PATHOLOGY_EXAMPLES)


def test_oracle_catches_a_flip_a_bent_line_and_a_moved_pin():
    """The oracle is not blind: a layout that is right passes, and each kind of damage the
    product could hide (a bent line, a moved pin, a folded triangle, a collapsed one) is
    reported (a check that cannot fail proves nothing)."""
    import numpy as np
    from fuzz_oracle import IslandResult, oracle_problems
    from meshgen import grid
    V, F = grid(6, 4)                           # flat, counter-clockwise, row 0 = vertices 0..6
    UV = 2.0 * V[:, :2] + 0.25                  # a similarity of the plane: right

    def problems(uv, entries):
        return oracle_problems(IslandResult(V, F, np.arange(len(V)), np.arange(len(F)), uv,
                                            None, []), entries)
    entries = [{"type": "line", "vertices": [0, 1, 2, 3]},
               {"type": "pin", "vertex": 0, "uv": UV[0].tolist()},
               {"type": "keep_region", "faces": [0, 1, 24, 25]}]
    assert problems(UV, entries[:3]) == []
    bent = UV.copy()
    bent[1, 1] += 1e-4
    assert any("line 0: not straight" in p for p in problems(bent, entries[:1]))
    moved = [{"type": "pin", "vertex": 0, "uv": (UV[0] + 1e-4).tolist()}]
    assert any("pin" in p for p in problems(UV, moved))
    folded = UV.copy()
    a, b, c = F[0]
    folded[a] = UV[b] + UV[c] - UV[a]           # reflect a corner across its opposite edge
    assert any("flipped" in p for p in problems(folded, []))
    pinched = UV.copy()
    pinched[a] = 0.5 * (UV[b] + UV[c])          # one triangle of zero area
    assert any("1 flipped or degenerate" in p for p in problems(pinched, []))
    squashed = UV * np.array([1.0, 1e-9])       # the island squashed towards a line
    assert any("flipped or degenerate" in p for p in problems(squashed, []))
    skewed = UV @ np.array([[1.0, 0.0], [0.3, 1.0]])
    assert any("region not kept" in p for p in problems(skewed, entries[2:3]))
    # mode exact: absolute lengths where nothing is placed; after placement only one factor
    # shared by the island's exact chains (placement scales each island by its own)
    exact = [{"type": "line", "vertices": [0, 1, 2, 3], "mode": "exact", "scale": 2.0},
             {"type": "line", "vertices": [7, 8, 9, 10], "mode": "exact", "scale": 2.0}]

    def placed(uv, entries):
        return oracle_problems(IslandResult(V, F, np.arange(len(V)), np.arange(len(F)), uv,
                                            None, [], placed=True), entries)
    assert problems(UV, exact) == [] and placed(0.3 * UV, exact) == []
    assert any("line 0: mode exact, length ratio 0.3 " in p for p in problems(0.3 * UV, exact))
    apart = UV.copy()
    apart[7:11, 0] = 1.1 * (apart[7:11, 0] - apart[7, 0]) + apart[7, 0]    # line 1 only
    assert any("line 1: mode exact, length ratio" in p and "other exact chains" in p
               for p in placed(0.3 * apart, exact))
    # a strip wound 1.25 times around a centre: every triangle counter-clockwise, yet the
    # layout overlaps itself, which only the boundary test sees
    Vs, Fs = grid(24, 1)
    angle, radius = 2.5 * np.pi * Vs[:, 0], 1.3 - 0.3 * Vs[:, 1]
    spiral = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    found = oracle_problems(IslandResult(Vs, Fs, np.arange(len(Vs)), np.arange(len(Fs)),
                                         spiral, None, []), [])
    assert len(found) == 1 and "boundary: overlaps itself" in found[0]


# ---------------------------------------------------------------------------------------
# Smallest reproducers of what the fuzz run found, one per kind, as fixed inputs (the
# generated tests above may or may not meet them in their few hundred examples).

def _grid_case(name, method, nx, ny, doc=None, b=None, bc=None, bend=False):
    import numpy as np
    from fuzz_strategies import Case, Mesh
    from meshgen import grid
    V, F = grid(nx, ny)
    if bend:
        V[:, 2] = 0.3 * np.sin(np.pi * V[:, 0]) * np.sin(np.pi * V[:, 1])
    return Case(name, method, "direct", Mesh.from_triangles(V, F, f"grid({nx}, {ny})"),
                doc=doc, b=b, bc=bc)


def _exact_line(method):
    # row 2 of a flat 6x4 grid, exact with scale 3: the line must come out 3x its 3D length
    row = [2 * 7 + i for i in range(7)]
    return _grid_case("exact line", method, 6, 4, {"constraints": [
        {"type": "line", "vertices": row, "mode": "exact", "scale": 3.0}]})


def _mirrored_pins(method):
    # three array pins in mirrored order: no flip-free layout exists with them, the boundary
    # must cross itself
    import numpy as np
    return _grid_case("mirrored pins", method, 3, 3, b=np.array([0, 3, 12]),
                      bc=np.array([[0.0, 0.0], [1.0, 0.0], [0.0, -1.0]]))


def _huge_weight(method):
    # a soft line of weight 1e30 across a bent grid
    return _grid_case("huge weight", method, 6, 4, {"constraints": [
        {"type": "line", "vertices": [0, 8, 16, 24, 32], "weight": 1e30}]}, bend=True)


def _non_edge(method):
    # consecutive chain vertices 0-9 and 9-15 share no edge of the 3x3 grid
    return _grid_case("non-edge chain", method, 3, 3, {"constraints": [
        {"type": "line", "vertices": [0, 9, 15]}]})


def _json_pins(method):
    # two pins from a constraints file, through solve_mesh with PACK placement
    import numpy as np
    case = _grid_case("json pins", method, 6, 4, {"constraints": [
        {"type": "pin", "vertex": 0, "uv": [0.1, 0.1]},
        {"type": "pin", "vertex": 6, "uv": [0.9, 0.1]}]})
    case.route = "blender"
    return case


def _far_region(method):
    # a keep_region on polygon 10**6 of a 24-polygon grid, through the Python API and
    # solve_mesh: an index beyond the mesh must be a named error, not "outside the selection"
    from constrained_unwrap.constraints.model import Constraint
    case = _grid_case("far region", method, 6, 4)
    case.route, case.invalid, case.kind = "blender", True, "api_bad_values"
    case.api = [Constraint("keep_region", "far", faces=np.array([10 ** 6]))]
    return case


FINDINGS = {
    ("exact line", "ARAP"): (_exact_line, None),
    # mode exact is documented as reported unsupported by the conformal methods: degraded
    ("exact line", "LSCM"): (_exact_line, None),
    ("exact line", "ABF"): (_exact_line, None),
    ("mirrored pins", "ARAP"): (_mirrored_pins, None),
    ("mirrored pins", "LSCM"): (_mirrored_pins, None),
    ("mirrored pins", "ABF"): (_mirrored_pins, None),
    # 8 zero-area triangles, residuals 'satisfied', flipped 0, but the overlap warning says so
    ("huge weight", "ARAP"): (_huge_weight, None),
    ("huge weight", "LSCM"): (_huge_weight, None),
    ("huge weight", "ABF"): (_huge_weight, None),
    ("json pins", "ARAP"): (_json_pins, None),
    ("non-edge chain", "ARAP"): (_non_edge, None),
    ("far region", "ARAP"): (_far_region, None),
}


@pytest.mark.parametrize("finding, method", _params(
    list(FINDINGS), {k: v[1] for k, v in FINDINGS.items() if v[1]}))
def test_fuzz_findings(finding, method):
    """Each finding of the fuzz run, smallest input: right, degraded or a named error."""
    case = FINDINGS[(finding, method)][0](method)
    out = run_case(case, timeout=TIMEOUT_S, check_determinism=True)
    assert out.outcome not in NOT_ALLOWED, _explain(case, out)
