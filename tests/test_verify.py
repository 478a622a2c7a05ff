"""constraints.verify: the independent check of stored UVs (status ok / degraded).

Every case has a control: the same measurement on a layout that is right must pass, and a
perturbation just above the derived tolerance must be caught. Tolerances come from the module:
1e-6 relative (TOLERANCE) plus the float32 allowance 8 * 2^-24 * U / l.
"""
import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.constraints.verify import (F32, ROUNDING_FACTOR, check_island,
                                                   constraint_checks, triangle_checks)

from meshgen import grid

NX, NY = 10, 6


def flat_grid():
    V, F = grid(NX, NY)
    V[:, 0] *= 2.0
    return V, F


def vid(i, j):
    return j * (NX + 1) + i


def check(V, F, UV, constraints=(), scale=1.0):
    """check_island with one corner per vertex and the UVs rounded to float32 as stored."""
    stored = np.asarray(UV, dtype=np.float32).astype(np.float64)
    return check_island(V, F, stored, np.arange(len(V)), list(constraints), scale)


def by_name(result):
    return {r.name: r for r in result.residuals}


def line(name, verts, **kw):
    return Constraint(type="line", name=name, vertices=np.asarray(verts), **kw)


ROW = [vid(i, 3) for i in range(NX + 1)]
COLUMN = [vid(4, j) for j in range(NY + 1)]


def test_an_isometric_layout_is_ok():
    V, F = flat_grid()
    result = check(V, F, V[:, :2], [line("row", ROW), line("col", COLUMN)])
    assert result.status == "ok" and result.problems == []
    assert result.flipped == result.degenerate == result.torn == 0 and not result.spill
    assert all(r.satisfied and r.residual <= 1e-6 for r in result.residuals)


def test_flipped_degenerate_and_torn_are_problems():
    V, F = flat_grid()
    UV = V[:, :2].copy()
    inner = vid(5, 3)
    UV[inner] += [0.5, 0.0]                     # across its neighbours: some triangles fold
    flipped, _ = triangle_checks(UV, F)
    assert flipped > 0
    result = check(V, F, UV)
    assert result.status == "degraded" and result.flipped == flipped
    assert f"{flipped} flipped triangles" in result.problems[0]
    # a triangle collapsed onto a segment: degenerate, not counted as flipped
    UV = V[:, :2].copy()
    a, b, c = F[0]
    UV[c] = (UV[a] + UV[b]) / 2
    result = check(V, F, UV)
    assert result.degenerate >= 1 and "degenerate" in " ".join(result.problems)
    # two corners of one vertex written to different UVs: the island is torn
    UV = V[:, :2].astype(np.float32).astype(np.float64)
    corners = np.concatenate([np.arange(len(V)), [inner]])
    corner_uv = np.vstack([UV, UV[inner] + 0.01])
    result = check_island(V, F, corner_uv, corners)
    assert result.torn == 1 and result.status == "degraded"


def test_spill_is_a_problem():
    # a strip wound 1.1 times round a slow spiral: its far end crosses its start, no triangle
    # flipped (rows run inwards, so the winding is counter-clockwise like the grid)
    V, F = grid(60, 1)
    t = V[:, 0] * 2.2 * np.pi
    r = 1.3 - 0.3 * V[:, 1] + 0.02 * t
    UV = np.column_stack([r * np.cos(t), r * np.sin(t)])
    result = check(V, F, UV)
    assert result.flipped == 0 and result.spill and result.status == "degraded"
    short = np.column_stack([r * np.cos(t / 2), r * np.sin(t / 2)])
    assert not check(V, F, short).spill


def test_straightness_tolerance_is_the_float32_allowance():
    V, F = flat_grid()
    # far from the origin float32 rounds coarsely: |u| ~ 1000 gives 6e-5 absolute steps
    UV = V[:, :2] + [1000.0, 1000.0]
    result = by_name(check(V, F, UV, [line("row", ROW)]))["row"]
    length = 2.0
    allowance = ROUNDING_FACTOR * F32 * 1002.0 / length
    assert result.residual > 1e-6 or result.residual <= allowance      # rounding is visible
    assert result.satisfied
    # a bend well above the allowance is caught
    UV[vid(5, 3), 1] += 20 * allowance * length
    assert not by_name(check(V, F, UV, [line("row", ROW)]))["row"].satisfied


def test_direction_locks_and_angles_are_measured_in_uv_axes():
    V, F = flat_grid()
    cons = [line("row", ROW, direction="U"), line("col", COLUMN, direction="V"),
            Constraint(type="angle", name="perp", a="row", b="col", degrees=90.0)]
    assert check(V, F, V[:, :2], cons).status == "ok"
    # the whole layout turned by 0.01 degrees: still perpendicular, but no longer along U / V
    th = np.radians(0.01)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    result = check(V, F, V[:, :2] @ R.T, cons)
    res = by_name(result)
    assert not res["row"].satisfied and not res["col"].satisfied and res["perp"].satisfied
    assert "direction off by 0.01 deg" in res["row"].note
    assert result.status == "degraded" and "line 'row'" in result.problems[0]
    # a shear makes the angle 90.5 degrees
    S = np.array([[1.0, np.tan(np.radians(0.5))], [0.0, 1.0]])
    res = by_name(check(V, F, V[:, :2] @ S.T, cons[2:] + [line("row", ROW),
                                                             line("col", COLUMN)]))
    # float32 rounding moves a direction of a unit-length chain by ~1e-7 rad (6e-6 degrees)
    assert res["perp"].residual == pytest.approx(0.5, abs=1e-4) and not res["perp"].satisfied


def test_soft_constraints_are_listed_but_never_a_problem():
    V, F = flat_grid()
    UV = V[:, :2].copy()
    UV[vid(5, 3), 1] += 0.05
    soft = line("row", ROW, hard=False, weight=1.0)
    result = check(V, F, UV, [soft])
    assert not result.residuals[0].satisfied and result.flipped == 0
    assert result.status == "ok"


def test_pins_are_checked_where_they_are_stored():
    V, F = flat_grid()
    pin = Constraint(type="pin", name="p", vertex=vid(0, 0), uv=(0.0, 0.0))
    assert check(V, F, V[:, :2], [pin]).status == "ok"
    result = check(V, F, V[:, :2] + [0.001, 0.0], [pin])
    assert result.status == "degraded" and not result.residuals[0].satisfied
    assert result.residuals[0].residual == pytest.approx(0.001 / 2.0, rel=1e-6)


def test_exact_lengths_count_the_placement_scale():
    V, F = flat_grid()
    exact = line("row", ROW, mode="exact", scale=1.5)
    UV = 1.5 * V[:, :2]
    assert check(V, F, UV, [exact]).status == "ok"
    # packed at half size: right when placement says so, wrong when it does not
    assert check(V, F, 0.5 * UV, [exact], scale=0.5).status == "ok"
    res = check(V, F, 0.5 * UV, [exact]).residuals[0]
    assert not res.satisfied and res.residual == pytest.approx(0.5, rel=1e-6)
    assert "length ratio 0.5" in res.note


def test_circle_shape_region_and_rectangle():
    # a flat disc: its boundary is a regular polygon only if we make it one
    k = 24
    t = 2 * np.pi * np.arange(k) / k
    rim = np.column_stack([np.cos(t), np.sin(t), np.zeros(k)])
    V = np.vstack([[[0.0, 0.0, 0.0]], rim])
    F = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)])
    circle = Constraint(type="circle", name="rim", vertices=np.arange(1, k + 1))
    shape = Constraint(type="keep_shape", name="arc", vertices=np.arange(1, 10))
    region = Constraint(type="keep_region", name="fan", faces=np.arange(k))
    sim = 0.3 * V[:, :2] @ np.array([[0.6, -0.8], [0.8, 0.6]]).T + [0.4, 0.2]
    assert check(V, F, sim, [circle, shape, region]).status == "ok"
    ellipse = V[:, :2] * [1.0, 1.01]
    res = by_name(check(V, F, ellipse, [circle, shape, region]))
    assert not res["rim"].satisfied and not res["arc"].satisfied
    assert not res["fan"].satisfied
    # a mirror image keeps lengths and the circle, but is not the kept shape or region (and
    # every triangle is flipped)
    mirror = V[:, :2] * [1.0, -1.0]
    result = check(V, F, mirror, [circle, shape, region])
    res = by_name(result)
    assert res["rim"].satisfied and not res["arc"].satisfied and not res["fan"].satisfied
    assert result.flipped == k

    # a rectangle: the grid's boundary, with the aspect of the 3D sides
    V, F = flat_grid()
    bottom = [vid(i, 0) for i in range(NX + 1)]
    right = [vid(NX, j) for j in range(NY + 1)]
    top = [vid(i, NY) for i in range(NX, -1, -1)]
    left = [vid(0, j) for j in range(NY, -1, -1)]
    rect = Constraint(type="rectangle", name="rect", sides=[np.array(s) for s in
                                                            (bottom, right, top, left)],
                      axis_aligned=True)
    assert check(V, F, V[:, :2], [rect]).status == "ok"
    res = check(V, F, V[:, :2] * [1.0, 1.001], [rect]).residuals[0]
    assert not res.satisfied and res.residual == pytest.approx(1e-3, rel=1e-2)
    asked = Constraint(type="rectangle", name="rect", sides=rect.sides, size=(4.0, 1.0))
    res = check(V, F, V[:, :2], [asked]).residuals[0]
    assert not res.satisfied and "aspect 2 for 4" in res.note


def test_constraint_checks_use_no_solver_rows():
    """The check needs only the constraint definitions and the mesh: it runs on a layout no
    solver ever saw (a similarity image of the flat grid)."""
    V, F = flat_grid()
    UV = 0.25 * V[:, :2] @ np.array([[0.0, -1.0], [1.0, 0.0]]).T
    res = constraint_checks(V, F, UV, [line("row", ROW), line("col", COLUMN)])
    assert [r.satisfied for r in res] == [True, True]


def test_crushed_triangles_are_problems():
    """A layout squashed 1e5 to one in V is neither flipped nor flat in float32 (heights
    1e-5 of a unit cell against the 4-rounding flatness bound of ~2e-6 here) but every
    triangle's Jacobian has sigma1 / sigma2 = 1e5 > CRUSHED_ASPECT: all are crushed and the
    island is degraded; squashed 1e3 to one (below the bound) nothing is crushed."""
    from constrained_unwrap.constraints.verify import CRUSHED_ASPECT
    V, F = flat_grid()
    for squash, crushed in [(1e-5, len(F)), (1e-3, 0)]:
        assert (1 / squash > CRUSHED_ASPECT) == (crushed > 0)
        UV = V[:, :2] * [1.0, squash]
        result = check(V, F, UV)
        assert result.flipped == result.degenerate == 0
        assert result.crushed == crushed
        assert (result.status == "degraded") == (crushed > 0)
        if crushed:
            assert f"{crushed} triangles crushed" in " ".join(result.problems)
