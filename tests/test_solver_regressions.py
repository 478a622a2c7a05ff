"""Regressions of the solvers found by trying them as a new user would.

Every case here reproduced a wrong result, a hang or a silent success before its fix. The
bounds: hard rows are solved directly, so their residuals are rounding (1e-15 to 1e-13
measured); 1e-9 is the solvers' own consistency bound (`CONSISTENCY_TOL`), far below the
1e-6 at which a residual counts as satisfied.
"""
import re
import time

import numpy as np
import pytest

from constrained_unwrap.constraints.compile import compile_island
from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.mesh import cross2
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.methods import METHODS
from constrained_unwrap.solvers.metrics import distortion

from meshgen import grid

TOL = 1e-9


def curved_grid(nx=12, ny=8):
    """grid(nx, ny) bent into z = 0.3 sin(x) + 0.2 y^2 over [0,3] x [0,2] (doubly curved,
    not developable), its vertex index table and its four sides bottom, right, top, left
    (counter-clockwise, each starting where the previous ends)."""
    V, F = grid(nx, ny)
    x, y = 3 * V[:, 0], 2 * V[:, 1]
    V = np.column_stack([x, y, 0.3 * np.sin(x) + 0.2 * y ** 2])
    idx = np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)
    sides = [idx[0, :], idx[:, -1], idx[-1, ::-1], idx[::-1, 0]]
    return V, F, idx, sides


def _direction(UV, path):
    """Fitted direction (radians) of the UV points of a path, by total least squares."""
    z = UV[path, 0] + 1j * UV[path, 1]
    c = z - z.mean()
    return float(np.angle(np.sum(c * c)) / 2)


def _residuals(info):
    return {r.name: r for r in info.residuals}


# ------------------------------------------------------------------ rectangles and locks
@pytest.mark.parametrize("method", list(METHODS))
def test_axis_aligned_rectangle_on_a_curved_grid(method):
    """ARAP turned the field for the lock only: the island ended 1.5 degrees off U, residual
    0.026, 'not satisfied' (LSCM and ABF held it to 4e-15)."""
    V, F, _, sides = curved_grid()
    cons = [C("rectangle", "R", sides=sides, axis_aligned=True)]
    UV, info = solve_island(method, V, F, constraints=cons)
    r = _residuals(info)["R"]
    assert r.satisfied and r.residual <= TOL, r.residual
    assert abs(np.sin(_direction(UV, sides[0]))) <= TOL
    assert abs(np.cos(_direction(UV, sides[1]))) <= TOL
    assert distortion(V, F, UV)["flipped"] == 0


@pytest.mark.parametrize("method", list(METHODS))
def test_axis_aligned_rectangle_and_a_locked_interior_line(method):
    """A diagonal locked at 45 degrees inside an axis-aligned rectangle is satisfiable.
    LSCM and ABF applied the rectangle's lock as a final rotation of the island, which
    turned the locked line away (residual 0.039, 'not satisfied')."""
    V, F, idx, sides = curved_grid()
    diagonal = np.array([idx[i, i] for i in range(1, 8)])
    cons = [C("rectangle", "R", sides=sides, axis_aligned=True),
            C("line", "D", vertices=diagonal, direction="ANGLE", direction_degrees=45)]
    UV, info = solve_island(method, V, F, constraints=cons)
    res = _residuals(info)
    assert res["R"].residual <= TOL and res["D"].residual <= TOL, (res["R"], res["D"])
    assert abs(np.sin(_direction(UV, sides[0]))) <= TOL
    assert abs(np.sin(_direction(UV, diagonal) - np.pi / 4)) <= TOL


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("variant", ["lock", "angle"])
def test_axis_aligned_rectangle_against_a_45_degree_side(method, variant):
    """A line on the rectangle's bottom side at 45 degrees (locked, or by an angle to a
    line locked to U) contradicts the axis alignment: every method exited with a layout
    before; now a ConstraintError naming the rectangle and the line (and the angle)."""
    V, F, idx, sides = curved_grid()
    cons = [C("rectangle", "R", sides=sides, axis_aligned=True)]
    if variant == "lock":
        cons.append(C("line", "D", vertices=idx[0, 2:9], direction="ANGLE",
                      direction_degrees=45))
        named = {"R", "D"}
    else:
        cons += [C("line", "D", vertices=idx[0, 2:9]),
                 C("line", "T", vertices=idx[4, 2:9], direction="U"),
                 C("angle", "A", a="D", b="T", degrees=45)]
        named = {"R", "D", "A"}
    with pytest.raises(ConstraintError) as err:
        solve_island(method, V, F, constraints=cons)
    assert named <= set(err.value.names), err.value.names
    for name in named:
        assert f"'{name}'" in str(err.value)


# ------------------------------------------------------------------ many lines
def _line_grid():
    """Every row and column of the 11 x 9 vertex grid (99 vertices) as a hard line: 20
    lines, each vertex on two of them."""
    V, F, idx, _ = curved_grid(10, 8)
    lines = [idx[r, :] for r in range(idx.shape[0])] + [idx[:, c] for c in range(idx.shape[1])]
    return V, F, [C("line", f"L{i}", vertices=p) for i, p in enumerate(lines)]


@pytest.mark.parametrize("method", ["LSCM", "ABF"])
def test_twenty_lines_solve_in_seconds(method):
    """The per-line direction search (a grid plus golden section per line, an eigh each)
    took over 60 s for LSCM and 24 s for ABF: a hang. This guards against it coming back,
    not a speed measurement (the joint descent takes 0.7 / 0.2 s; speed lives in the
    benchmarks): CPU seconds of this process, all BLAS threads counted, under a quarter of
    the old time."""
    V, F, cons = _line_grid()
    t = time.process_time()
    UV, info = solve_island(method, V, F, constraints=cons)
    elapsed = time.process_time() - t
    assert elapsed < 15.0, elapsed
    assert max(r.residual for r in info.residuals) <= TOL
    assert distortion(V, F, UV)["flipped"] == 0


def test_joint_directions_are_a_stationary_minimum():
    """The directions of `LineRows.best_directions` on a random reduced problem with three
    free groups, fixed rows and rows through pinned vertices: the exact gradient vanishes
    there (to 1e-9 of the energy rise per radian), the gradient agrees with central
    differences, and no direction on a 12^3 grid has a lower energy rise."""
    from constrained_unwrap.solvers.line_rows import LineRows
    rng = np.random.default_rng(1)
    n, K = 30, 12
    A = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    H = A.conj().T @ A + n * np.eye(n)
    W = rng.standard_normal((n, K)) + 1j * rng.standard_normal((n, K))
    z0 = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    group = np.array([0] * 4 + [1] * 4 + [-1] * 2 + [2] * 2)
    p = np.where(group >= 0, rng.standard_normal(K) + 1j * rng.standard_normal(K), 0)
    rows = LineRows(lambda X: np.linalg.solve(H, X), W, z0, rng.standard_normal(K), group, p)
    psi = {0: 0.3, 1: -1.1, 2: 2.0}
    _, grad = rows.gradient(psi, [0, 1, 2])
    h = 1e-6
    numeric = [(rows.evaluate({**psi, g: psi[g] + h})[2] -
                rows.evaluate({**psi, g: psi[g] - h})[2]) / (2 * h) for g in (0, 1, 2)]
    np.testing.assert_allclose(grad, numeric, rtol=1e-6)
    best = rows.best_directions([0, 1, 2])
    F, grad = rows.gradient(best, [0, 1, 2])
    assert np.abs(grad).max() <= 1e-9 * F
    t = np.linspace(0, np.pi, 12, endpoint=False)
    others = [rows.evaluate({0: a, 1: b, 2: c})[2] for a in t for b in t for c in t]
    assert F <= min(others)


# ------------------------------------------------------------------ soft weights and pins
@pytest.fixture(scope="module")
def lion_line():
    from meshgen import Walker, real_mesh
    V, F = real_mesh("lion.off")
    return V, F, Walker(V, F).chord(12)


@pytest.mark.slow
@pytest.mark.parametrize("method", list(METHODS))
def test_soft_line_weights_never_collapse(method, lion_line):
    """A soft line of weight 1e30 drowned the energy in the penalty's rounding: 39 / 49 /
    802 flipped triangles (LSCM / ABF / ARAP), zero-area faces, infinite distortion, and
    'satisfied'. Now weights above 1e12 are refused at the edge (constraints.validate, a named
    error) and the solver caps the rest at MAX_SOFT_WEIGHT (reported): every weight gives
    a finite, flip-free layout whose every triangle keeps a positive area (at least 1e-6 of
    the mean; 7.5e-5 measured), the residual falls strictly with the weight up to the cap,
    and any heavier weight gives exactly the cap's layout (a very stiff soft line)."""
    from constrained_unwrap.solvers.constrained import MAX_SOFT_WEIGHT
    V, F, path = lion_line
    with pytest.raises(ConstraintError, match=r"line 'S': \"weight\" must be a finite number "
                                              r"in \[0, 1e\+12\], got 1e\+30"):
        solve_island(method, V, F, constraints=[C("line", "S", vertices=path, hard=False,
                                                  weight=1e30)])
    residuals = []
    layouts = []
    weights = (0.0, 1.0, 1e3, MAX_SOFT_WEIGHT, 1e12)
    for weight in weights:
        cons = [C("line", "S", vertices=path, hard=False, weight=weight)]
        UV, info = solve_island(method, V, F, constraints=cons)
        assert np.isfinite(UV).all()
        P = UV[F]
        area = cross2(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]) / 2
        assert area.min() > 1e-6 * np.abs(area).mean(), (weight, area.min())
        m = distortion(V, F, UV)
        assert m["flipped"] == 0 and np.isfinite(m["conformal_mean"])
        residuals.append(_residuals(info)["S"].residual)
        capped = [s for s in info.warnings if "'S'" in s and "used as" in s]
        assert bool(capped) == (weight > MAX_SOFT_WEIGHT), info.warnings
        layouts.append(UV)
    assert all(a > b for a, b in zip(residuals[:4], residuals[1:4])), residuals
    np.testing.assert_array_equal(layouts[3], layouts[4])


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("weight", [float("nan"), -1.0, float("inf")])
def test_bad_soft_weights_are_named(method, weight):
    """A NaN weight reached the factorization and was reported as 'system matrix has
    non-finite entries (degenerate triangles)', blaming the mesh."""
    V, F, idx, _ = curved_grid(6, 4)
    cons = [C("line", "S", vertices=idx[2, 1:6], hard=False, weight=weight)]
    with pytest.raises(ConstraintError) as err:
        solve_island(method, V, F, constraints=cons)
    assert err.value.names == ("S",)
    msg = str(err.value)
    assert "'S'" in msg and "weight" in msg and "triangle" not in msg


@pytest.mark.parametrize("method", list(METHODS))
def test_one_vertex_pinned_to_two_uvs_is_named(method):
    """b=[0, 0, 6] with two UVs for vertex 0 kept the first one silently."""
    from constrained_unwrap.solvers.errors import UnwrapError
    V, F, _, _ = curved_grid(6, 4)
    with pytest.raises(UnwrapError) as err:
        solve_island(method, V, F, b=[0, 0, 6], bc=[[0, 0], [0.5, 0.5], [1, 0]])
    assert "vertex 0 " in str(err.value) and "(0.5, 0.5)" in str(err.value)
    cons = [C("pin", "p", vertex=6, uv=(0.9, 0.0))]
    with pytest.raises(ConstraintError) as err:
        solve_island(method, V, F, b=[0, 6], bc=[[0, 0], [1, 0]], constraints=cons)
    assert err.value.names == ("p",) and "vertex 6 " in str(err.value)
    # the same UV twice is one pin, held exactly
    UV, _ = solve_island(method, V, F, b=[0, 0, 6], bc=[[0, 0], [0, 0], [1, 0]])
    np.testing.assert_array_equal(UV[[0, 6]], [[0, 0], [1, 0]])


# ------------------------------------------------------------------ flips in SolveInfo
def _signed_areas(F, UV):
    P = UV[F]
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


@pytest.mark.parametrize("method", ["LSCM", "ABF"])
def test_flips_are_counted_and_named(method):
    """lscm() and linabf() returned no flip count: a pin pulled across the island folds
    one triangle, and the result said nothing. Counted here independently."""
    V, F = grid(6, 6)
    UV, info = solve_island(method, V, F, b=[0, 6, 24], bc=[[0, 0], [1, 0], [0.5, -1.0]])
    bad = np.flatnonzero(_signed_areas(F, UV) <= 0)
    assert info.flipped == len(bad) >= 1
    text = [s for s in info.warnings if "flipped" in s]
    assert len(text) == 1 and f"faces {bad[0]}" in text[0]
    # a flip-free layout reports 0 and no warning
    UV, info = solve_island(method, V, F)
    assert info.flipped == 0 == int((_signed_areas(F, UV) <= 0).sum())
    assert not any("flipped" in s for s in info.warnings)


def test_long_lists_are_capped():
    from constrained_unwrap.solvers.errors import listing
    assert listing(range(3)) == "0, 1, 2"
    assert listing(range(60)) == "0, 1, 2, 3, 4 and 55 more"


# ------------------------------------------------------------------ messages
def test_contradiction_messages_say_what_to_do():
    """'worst row misses by 4.7e-05 of the island size' and lists of 60 names: the message
    names the constraints (five, then 'and 55 more'), says how far off in plain terms and
    what to change; every name stays in `names`."""
    from constrained_unwrap.solvers.errors import collapse, contradiction
    names = [f"L{i}" for i in range(60)]
    err = contradiction(names, 4.7e-5, n_pins=2, exact=True)
    msg = str(err)
    assert "'L0', 'L1', 'L2', 'L3', 'L4' and 55 more" in msg and "'L5'" not in msg
    assert err.names == tuple(names)
    for advice in ("remove one of them", "soft", "unpin", "mode similar", "4.7e-05"):
        assert advice in msg
    assert not re.search(r"\brows?\b", msg)
    msg = str(collapse(["R", "D"]))
    assert "'R', 'D'" in msg and "remove one of them" in msg and not re.search(r"\brows?\b", msg)


@pytest.mark.parametrize("method", list(METHODS))
def test_solver_contradiction_is_plain(method):
    V, F, idx, sides = curved_grid()
    cons = [C("rectangle", "R", sides=sides, axis_aligned=True),
            C("line", "D", vertices=idx[0, 2:9], direction="ANGLE", direction_degrees=45)]
    with pytest.raises(ConstraintError) as err:
        solve_island(method, V, F, constraints=cons)
    msg = str(err.value)
    assert "remove one of them" in msg and not re.search(r"\b(rows?|rad)\b", msg), msg


def test_angle_contradiction_names_constraints_or_the_stiff_soft_ones():
    """ABF: 'an angle row misses by 0.063 rad; 160 triangle + 63 vertex + 63 wheel ...
    equations'; and 'hard constraints  contradict each other' with no name at all for a
    soft region of weight 1e30 (its stiff rows broke the vertex sums). Hard rows that miss
    are named with what to do; when only the angle sums miss, the hard constraints there,
    else the soft ones there as too stiff, else the triangles (MeshError)."""
    from constrained_unwrap.solvers.errors import MeshError
    from constrained_unwrap.solvers.linabf import _angle_contradiction
    src = np.array(["a", "a", "s", "h"], dtype=object)
    hard = np.array([True, True, False, True])
    counts = {"hard_equations": 402, "unknowns": 576}
    vertices = np.arange(70)
    e = _angle_contradiction(src, hard, np.zeros(4, bool), np.array([1]), 0.063, counts,
                             vertices)
    msg = str(e)
    assert e.names == ("a",) and "3.6 degrees" in msg and "remove one" in msg
    assert "402 equations for 576 unknown angles" in msg
    assert not re.search(r"\b(wheel|rad|row)\b", msg)
    e = _angle_contradiction(src, hard, np.array([False, False, True, True]),
                             np.zeros(0, int), 0.1, counts, vertices)
    assert e.names == ("h",)
    e = _angle_contradiction(src, hard, np.array([False, False, True, False]),
                             np.zeros(0, int), 0.1, counts, vertices)
    assert e.names == ("s",) and "too stiff" in str(e) and "and 65 more" in str(e)
    e = _angle_contradiction(src, hard, np.zeros(4, bool), np.zeros(0, int), 0.1, counts,
                             vertices)
    assert isinstance(e, MeshError) and "vertices 0, 1, 2, 3, 4 and 65 more" in str(e)


def test_stiff_soft_region_is_solved_by_abf():
    """The soft region of weight 1e30 that ABF refused with an empty name list (1e12, the
    largest weight the edge validation accepts, is as stiff for the solver: capped)."""
    from meshgen import Walker
    V, F, _, _ = curved_grid()
    faces, _ = Walker(V, F).disc(2)
    UV, info = solve_island("ABF", V, F, constraints=[
        C("keep_region", "S", faces=faces, hard=False, weight=1e12)])
    assert _residuals(info)["S"].residual <= 1e-6 and info.flipped == 0


@pytest.mark.parametrize("field,value,word", [
    ("scale", float("nan"), "scale"), ("scale", -2.0, "scale"),
    ("degrees", float("inf"), "angle"), ("direction_degrees", float("nan"), "direction"),
    ("uv", (0.5, float("nan")), '"uv"'), ("uv", (0.5, 0.5, 0.0), '"uv"')])
def test_bad_constraint_numbers_are_named(field, value, word):
    """NaN scales, angles, directions and pin positions reached the solve ('produced
    non-finite values: the constraints are contradictory' or the mesh blamed)."""
    V, F, idx, _ = curved_grid(6, 4)
    cons = [C("line", "a", vertices=idx[1, 1:6], direction="ANGLE"),
            C("line", "b", vertices=idx[1:4, 3]),
            C("angle", "t", a="a", b="b"), C("pin", "p", vertex=0, uv=(0.0, 0.0))]
    target = {"scale": 0, "degrees": 2, "direction_degrees": 0, "uv": 3}[field]
    if field == "scale":
        cons[0].mode = "exact"
    setattr(cons[target], field, value)
    for method in METHODS:
        with pytest.raises(ConstraintError) as err:
            solve_island(method, V, F, constraints=cons)
        assert err.value.names == (cons[target].name,)
        assert f"'{cons[target].name}'" in str(err.value) and word in str(err.value)


def test_non_finite_vertex_is_named():
    from constrained_unwrap.solvers.errors import MeshError
    V, F, _, _ = curved_grid(6, 4)
    V[7, 1] = np.nan
    for method in METHODS:
        with pytest.raises(MeshError, match=r"vertices 7 have NaN .*\(vertex 7 is at \(0.0, nan"):
            solve_island(method, V, F)


def test_zero_area_start_names_its_faces():
    """'refinement needs a flip-free start: 160 triangles are flipped or degenerate' reached
    the artist from ARAP (zero-area triangles pass its flip test): ARAP now skips the
    refinement with a note naming the faces and the constraints there; the refinement's
    own error names the faces."""
    from constrained_unwrap.solvers.arap import ARAPSolver
    from constrained_unwrap.solvers.errors import MeshError
    from constrained_unwrap.solvers.refine import laplacian_proxy, refine_symmetric_dirichlet
    V, F, idx, _ = curved_grid(6, 4)
    solver = ARAPSolver(V, F, rows=compile_island(V, F, [C("line", "L", vertices=idx[2, :])]))
    solver.initial_rotations()
    z = V[:, 0] + 1j * V[:, 1]
    z[idx[2, 3]] = z[idx[2, 2]]           # collapses the triangles between the two
    bad = np.flatnonzero(np.isin(F, [idx[2, 2], idx[2, 3]]).sum(axis=1) == 2)
    out, info = solver.refine(z)
    assert out is z and info is None
    note = solver.warnings[-1]
    assert f"{len(bad)} triangles have zero area" in note and "'L'" in note
    assert f"faces {', '.join(map(str, bad))}" in note
    with pytest.raises(MeshError, match=f"faces {', '.join(map(str, bad))} are flipped or "
                                        "have zero area"):
        refine_symmetric_dirichlet(solver.geom, z, laplacian_proxy(solver.geom))


def test_overflowing_island_called_directly_names_a_face():
    """lscm/arap/linabf called without solve_island's rescaling: coordinates of 1e200 make
    every area overflow, and the check names a face instead of 'the system matrix has NaN
    or infinite entries'."""
    from constrained_unwrap.solvers.arap import arap
    from constrained_unwrap.solvers.errors import MeshError
    from constrained_unwrap.solvers.linabf import linabf
    from constrained_unwrap.solvers.lscm import lscm
    V, F, _, _ = curved_grid(6, 4)
    for solver in (lscm, arap, linabf):
        with pytest.raises(MeshError, match=r"face 0 \(vertices 0, 1, 8\) is too large for "
                                            r"float64: its area overflows \(coordinates up "
                                            r"to 6e\+200, 48 such faces\)"):
            solver(2e200 * V, F)


def test_pin_out_of_proportion_to_a_rescaled_island_is_named():
    """An island 1e-300 across with a pin at UV (0.5, 0): rescaled to an extent near 1 the
    pin lies ~1e300 island sizes away, where float64 cannot place the island (it would
    collapse onto one point); the pin is named. The same pin on the island at its real
    size, and the tiny island without it, solve. A 3 x 2 rectangle size on an island 3e300
    across is refused alike (1e-300 of the island)."""
    from constrained_unwrap.solvers.errors import MeshError
    V, F, idx, sides = curved_grid(6, 4)
    pin = [C("pin", "far", vertex=3, uv=(0.5, 0.0))]
    for method in METHODS:
        with pytest.raises(ConstraintError, match=r"pin 'far': its uv is out of proportion to "
                                                  r"the island \(the island is 3e-300 across"):
            solve_island(method, 1e-300 * V, F, constraints=pin)
        with pytest.raises(MeshError, match=r"UV pin on vertex 3 at \(0.5, 0.0\) is more than "
                                            r"1e\+06 island sizes away from it \(the island "
                                            r"is 3e-300 across\)"):
            solve_island(method, 1e-300 * V, F, b=[3], bc=[[0.5, 0.0]])
        with pytest.raises(ConstraintError, match=r"rectangle 'R': its size is out of "
                                                  r"proportion to the island \(the island is "
                                                  r"3e\+300 across"):
            solve_island(method, 1e300 * V, F, constraints=[
                C("rectangle", "R", sides=sides, size=(3.0, 2.0))])
        UV, _ = solve_island(method, V, F, constraints=pin)
        assert abs(UV[3, 0] - 0.5) <= 1e-12 and abs(UV[3, 1]) <= 1e-12
        UV, _ = solve_island(method, 1e-300 * V, F)
        assert np.isfinite(UV).all() and 0 < np.ptp(UV[:, 0]) < 1e-299
