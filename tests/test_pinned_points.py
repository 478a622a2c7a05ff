"""Two vertices of one hard chain or region pinned to the same UV point: a named error from
every method (`constraints.compile.check_pinned_points`), not a folded map reported as
degraded. Before the check, lion's 48-edge line with both ends pinned to (0.5, 0.5) came back
from ARAP with 230 flipped triangles and every row satisfied."""
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.constraints.compile import PIN_COINCIDENCE, compile_island
from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.errors import ConstraintError

from meshgen import grid, real_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from straighten import interior_chain  # noqa: E402


def _pins(verts, uvs):
    return [Constraint("pin", f"pin{k}", vertex=int(v), uv=tuple(uv))
            for k, (v, uv) in enumerate(zip(verts, uvs))]


@pytest.fixture(scope="module")
def lion_line():
    V, F = real_mesh("lion.off")
    return V, F, interior_chain(V, F)


@pytest.mark.parametrize("method", ["LSCM", "ARAP", "ABF"])
def test_a_line_with_both_ends_on_one_point_is_refused_by_every_method(lion_line, method):
    V, F, chain = lion_line
    cons = [Constraint("line", "chain", vertices=chain)]
    cons += _pins([chain[0], chain[-1]], [(0.5, 0.5), (0.5, 0.5)])
    with pytest.raises(ConstraintError, match="pinned to the same UV point") as err:
        solve_island(method, V, F, constraints=cons)
    assert err.value.names[0] == "chain" and set(err.value.names[1:]) == {"pin0", "pin1"}
    lo, hi = sorted((int(chain[0]), int(chain[-1])))
    assert f"vertices {lo} and {hi} pinned" in str(err.value)


def test_pins_a_float32_step_apart_are_one_point_and_a_little_more_is_not(lion_line):
    """The tolerance is PIN_COINCIDENCE relative to max(1, |uv|): pins one float32 step
    apart (what a written layout cannot tell apart) are refused; pins 10x the tolerance apart
    are two points, and the line between them is compiled."""
    V, F, chain = lion_line
    u = np.float32(2.0)
    step = float(np.spacing(u))
    line = Constraint("line", "chain", vertices=chain)
    same = _pins([chain[0], chain[-1]], [(float(u), 0.25), (float(u) + step, 0.25)])
    with pytest.raises(ConstraintError, match="pinned to the same UV point"):
        compile_island(V, F, [line] + same)
    apart = 10 * PIN_COINCIDENCE * 2.0
    rows = compile_island(V, F, [line] + _pins([chain[0], chain[-1]],
                                                [(2.0, 0.25), (2.0 + apart, 0.25)]))
    assert len(rows.fixed) == 2


def test_a_pin_on_the_line_and_one_off_it_at_the_same_point_are_allowed():
    """Only vertices of the same constraint count: a pin on the line and one at the same UV
    on a vertex the line does not pass through are left to the solver (they touch, they do
    not fold the line)."""
    V, F = grid(6, 6)
    row = np.arange(7) + 7 * 3
    line = Constraint("line", "row", vertices=row)
    cons = [line] + _pins([row[0], 0], [(0.0, 0.0), (0.0, 0.0)])
    rows = compile_island(V, F, cons)
    assert len(rows.fixed) == 2


@pytest.mark.parametrize("method", ["LSCM", "ARAP"])
def test_a_kept_region_with_two_vertices_on_one_point_is_refused(method):
    V, F = grid(6, 6)
    region = Constraint("keep_region", "patch", faces=np.arange(10))
    a, b = (int(v) for v in np.unique(F[:10])[[0, -1]])
    cons = [region] + _pins([a, b], [(1.0, 2.0), (1.0, 2.0)])
    with pytest.raises(ConstraintError, match="keep region 'patch' has vertices") as err:
        solve_island(method, V, F, constraints=cons)
    assert err.value.names[0] == "patch" and set(err.value.names[1:]) == {"pin0", "pin1"}


def test_the_same_vertex_pinned_twice_to_one_point_is_not_a_fold():
    V, F = grid(4, 4)
    row = np.arange(5) + 5 * 2
    cons = [Constraint("line", "row", vertices=row)]
    cons += _pins([row[0], row[0]], [(0.0, 0.0), (0.0, 0.0)])
    compile_island(V, F, cons)
