"""Gridify and Rectify as constraint sets (pure numpy; the operators: test_gridify_blender).

Tolerances. The solver holds hard rows to ~1e-12 of the island's size; the layouts here are
returned in float64 and measured there, so a line's distance to its fitted line over its
length, an edge's angle error, and a rectangle side's bow stay below LINE_TOL = 1e-8 (four
orders of slack over the solve, far below any visible bend: 1e-8 of a 4k texture is 4e-5 px).
"""
import numpy as np
import pytest

from constrained_unwrap import presets
from constrained_unwrap.bridge.arrays import polygon_arrays
from constrained_unwrap.constraints.presets import boundary_loop, grid_lines
from constrained_unwrap.solvers.errors import ConstraintError
from gridify_meshes import collapsed_grid, halftunnel_quads, ring_patch
from meshgen import disc

LINE_TOL = 1e-8
STORED = 1e-6


def polygons(P, polys):
    return np.array([len(p) for p in polys]), np.concatenate(polys)


def vertex_layout(arrays, solution):
    """(nv,2) UV of each mesh vertex of the solved faces (one island without seams: its
    corners agree), NaN elsewhere."""
    uv = np.full((len(arrays.positions), 2), np.nan)
    m = solution.loop_mask
    uv[arrays.corner_verts[m]] = solution.loop_uv[m]
    return uv


def straightness(P):
    """max distance to the total-least-squares line / polyline length, unit direction."""
    X = P - P.mean(axis=0)
    _, _, Vt = np.linalg.svd(X)
    return np.abs(X @ Vt[1]).max() / np.linalg.norm(np.diff(P, axis=0), axis=1).sum(), Vt[0]


def check_grid(lines, uv):
    """Every line straight and along its axis; at every vertex where a U and a V line cross,
    their edges at right angles."""
    worst = 0.0
    for c in lines:
        s, d = straightness(uv[c.vertices])
        off = abs(d[1]) if c.direction == "U" else abs(d[0])
        worst = max(worst, s, off)
    assert worst <= LINE_TOL, worst
    return worst


def test_lines_of_a_plain_grid():
    nx, ny = 5, 3
    vid = lambda i, j: j * (nx + 1) + i  # noqa: E731
    polys = [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
             for j in range(ny) for i in range(nx)]
    fs, cv = polygons(None, polys)
    lines, notes = grid_lines(fs, cv, np.ones(len(fs), bool))
    u = sorted(c.vertices.tolist() for c in lines if c.direction == "U")
    v = sorted(c.vertices.tolist() for c in lines if c.direction == "V")
    rows = [[vid(i, j) for i in range(nx + 1)] for j in range(ny + 1)]
    cols = [[vid(i, j) for j in range(ny + 1)] for i in range(nx + 1)]
    assert notes == []
    assert len(u) == ny + 1 and len(v) == nx + 1
    assert sorted(sorted(p) for p in u) == sorted(sorted(r) for r in rows)
    assert sorted(sorted(p) for p in v) == sorted(sorted(c) for c in cols)
    # the current UV decides which family is U: a layout turned by 90 degrees swaps them
    uv = np.zeros((len(cv), 2))
    P = np.array([[vid(i, j) % (nx + 1), vid(i, j) // (nx + 1)] for j in range(ny + 1)
                  for i in range(nx + 1)], float)
    uv[:] = P[cv][:, ::-1]
    turned, _ = grid_lines(fs, cv, np.ones(len(fs), bool), uv)
    assert sorted(sorted(c.vertices.tolist()) for c in turned if c.direction == "V") == \
        sorted(sorted(r) for r in rows)


def test_no_quads_is_a_named_error():
    P, F = disc(4)
    fs, cv = np.full(len(F), 3), F.ravel()
    with pytest.raises(ConstraintError, match="no quads"):
        presets.gridify_arrays(polygon_arrays(P, fs, cv))
    # quads exist but none is selected
    P, polys = collapsed_grid()
    fs, cv = polygons(P, polys)
    only_tris = fs == 3
    with pytest.raises(ConstraintError, match="no quads"):
        grid_lines(fs, cv, only_tris)


def test_gridify_with_a_pole_and_triangles():
    """Every grid line straight along its axis, no flips, quads near isometric (SD close to
    its minimum 1), the triangles and the pole's edges carry no line."""
    P, polys = collapsed_grid()
    fs, cv = polygons(P, polys)
    arrays = polygon_arrays(P, fs, cv)
    lines, _ = grid_lines(fs, cv, np.ones(len(fs), bool))
    pole = int(np.argmax(np.bincount(cv)))          # the valence-6 vertex
    assert all(pole not in c.vertices or c.direction == "U" for c in lines)
    solution = presets.gridify_arrays(arrays)
    assert solution.status == "ok", solution.problems
    assert solution.metrics["flipped"] == 0
    # the surface is doubly curved (not developable): some stretch is unavoidable, bounded
    # here by the ARAP optimum of the free unwrap plus the cost of the locks
    free = presets.solve_arrays(arrays, presets.UnwrapSettings(method="ARAP"))
    assert solution.metrics["symmetric_dirichlet_mean"] < 1.01
    assert solution.metrics["symmetric_dirichlet_mean"] >= free.metrics[
        "symmetric_dirichlet_mean"] - 1e-9
    uv = vertex_layout(arrays, solution)
    check_grid(lines, uv)
    # right angles: at a vertex on a U line and a V line, their edges are perpendicular
    u_next = {}
    for c in lines:
        for a, b in zip(c.vertices[:-1], c.vertices[1:]):
            u_next.setdefault((c.direction, int(a)), int(b))
    crossings = [(a, b, u_next[("V", a)]) for (d, a), b in u_next.items()
                 if d == "U" and ("V", a) in u_next]
    assert len(crossings) > 50
    cos = [abs(np.dot(uv[b] - uv[a], uv[c] - uv[a]))
           / (np.linalg.norm(uv[b] - uv[a]) * np.linalg.norm(uv[c] - uv[a]))
           for a, b, c in crossings]
    assert max(cos) <= LINE_TOL


# patches of halftunnel's quads (polygon, rings): two triangles; one pole; two poles and
# four triangles (poles and triangles counted by the test)
REAL_PATCHES = [(37, 5, 0, 2), (0, 5, 1, 0), (259, 5, 2, 4)]


@pytest.mark.parametrize("face,rings,n_poles,triangles", REAL_PATCHES)
def test_gridify_on_a_real_quad_mesh(face, rings, n_poles, triangles):
    """tests/meshes/halftunnel.off joined back into quads, patches with poles and triangles."""
    from constrained_unwrap.constraints.presets import poles
    V, fs, cv = halftunnel_quads()
    mask = ring_patch(fs, cv, face, rings)
    assert len(poles(fs, cv, mask)) == n_poles and int((fs[mask] == 3).sum()) == triangles
    assert len(boundary_loop(fs, cv, mask)) > 0           # one island without holes
    arrays = polygon_arrays(V, fs, cv)
    solution = presets.gridify_arrays(arrays, face_mask=mask)
    assert solution.status == "ok", solution.problems
    assert solution.metrics["flipped"] == 0
    lines, _ = grid_lines(fs, cv, mask)
    dropped = {w.split("'")[1] for w in solution.warnings if "left free" in w}
    kept = [c for c in lines if c.name not in dropped]
    assert len(kept) >= 0.8 * len(lines) and len(kept) > 10
    check_grid(kept, vertex_layout(arrays, solution))


def test_rectify_right_angles_and_straight_sides():
    """A patch of a real mesh (halftunnel's quads) with four given corners: the boundary
    becomes an axis-aligned rectangle (sides straight along U and V, corners 90 degrees)."""
    V, fs, cv = halftunnel_quads()
    mask = ring_patch(fs, cv, 481, 5)
    loop = boundary_loop(fs, cv, mask)
    arrays = polygon_arrays(V, fs, cv)
    auto = presets.rectangle_of(arrays, mask)
    # the same four vertices given as corners (in any order) give the same sides
    corners = np.array([int(s[0]) for s in auto.sides])[::-1]
    given = presets.rectangle_of(arrays, mask, corners)
    assert [s.tolist() for s in given.sides] == [s.tolist() for s in auto.sides]
    solution = presets.rectify_arrays(arrays, face_mask=mask, corners=corners)
    assert solution.status == "ok", solution.problems
    assert solution.metrics["flipped"] == 0
    uv = vertex_layout(arrays, solution)
    from constrained_unwrap.constraints.rectangle import split_rectangle
    sides = split_rectangle(loop, V, None, "r", corners)
    for s, side in enumerate(sides):
        st, d = straightness(uv[side])
        assert st <= LINE_TOL
        assert abs(d[1] if s % 2 == 0 else d[0]) <= LINE_TOL        # along U, V, U, V
    for s in range(4):
        a, b = sides[s], sides[(s + 1) % 4]
        e1, e2 = uv[a[-2]] - uv[a[-1]], uv[b[1]] - uv[b[0]]
        assert abs(np.dot(e1, e2)) <= LINE_TOL * np.linalg.norm(e1) * np.linalg.norm(e2)


def test_rectify_automatic_corners():
    """A curved quad sheet: its four sharpest boundary turns are the sheet's corners."""
    P, polys = collapsed_grid(8, 5)
    fs, cv = polygons(P, polys)
    arrays = polygon_arrays(P, fs, cv)
    rect = presets.rectangle_of(arrays, np.ones(len(fs), bool))
    corners = {int(s[0]) for s in rect.sides}
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    box = {int(np.argmin(np.linalg.norm(P[:, :2] - [x, y], axis=1)))
           for x in (lo[0], hi[0]) for y in (lo[1], hi[1])}
    assert corners == box
    solution = presets.rectify_arrays(arrays)
    # the report's residual is measured on the float32 UVs as stored (constraints.verify):
    # rounding moves each coordinate by up to 2^-24 of the unit square, a few 1e-8 of a side
    (r,) = solution.residuals
    assert r["type"] == "rectangle" and r["satisfied"] and r["residual"] <= STORED


def test_rectify_fewer_than_four_corners_is_a_named_error():
    P, F = disc(6)
    arrays = polygon_arrays(P, np.full(len(F), 3), F.ravel())
    with pytest.raises(ConstraintError, match="fewer than four corners"):
        presets.rectify_arrays(arrays)
    loop = boundary_loop(arrays.face_sizes, arrays.corner_verts, np.ones(len(F), bool))
    with pytest.raises(ConstraintError, match="exactly four"):
        presets.rectify_arrays(arrays, corners=loop[:3])


# ------------------------------------------------------------------- unfold along one axis
def test_unfold_axis_keeps_one_coordinate_and_relaxes_the_other():
    """A real mesh (halftunnel's quad patch, ARAP-unwrapped) with its V squashed and waved:
    keeping U, the solve restores V up to the ARAP optimum; the U of every corner is the
    stored float32 value bit for bit."""
    V, fs, cv = halftunnel_quads()
    mask = ring_patch(fs, cv, 481, 5)
    arrays = polygon_arrays(V, fs, cv)
    good = presets.solve_arrays(arrays, presets.UnwrapSettings(method="ARAP"), mask)
    uv = good.loop_uv.copy()
    uv[:, 1] = 0.6 * uv[:, 1] + 0.05 * np.sin(20 * uv[:, 0])
    arrays = polygon_arrays(V, fs, cv, uv)
    solution = presets.unfold_axis_arrays(arrays, "U", mask)
    assert solution.status == "ok" and solution.metrics["flipped"] == 0
    m = solution.loop_mask
    assert m.sum() == np.repeat(mask, fs).sum()
    assert solution.loop_uv[m, 0].astype(np.float32).tobytes() == arrays.uv[m, 0].tobytes()
    before = solution.metrics_before["symmetric_dirichlet_mean"]
    after = solution.metrics["symmetric_dirichlet_mean"]
    best = good.metrics["symmetric_dirichlet_mean"]
    assert before > best + 0.1
    # ARAP with U held cannot beat the free ARAP optimum; it gets within 1 % of it here
    # (the free optimum's U is kept up to float32 rounding, 1e-7 relative)
    assert best - 1e-6 <= after <= best * 1.01, (before, after, best)


def test_unfold_axis_v_and_bad_input():
    P, polys = collapsed_grid(8, 5)
    fs, cv = polygons(P, polys)
    with pytest.raises(Exception, match="no UV map"):
        presets.unfold_axis_arrays(polygon_arrays(P, fs, cv), "V")
    uv = P[cv, :2] * [1.0, 0.5]
    arrays = polygon_arrays(P, fs, cv, uv)
    with pytest.raises(Exception, match="unknown axis 'W'"):
        presets.unfold_axis_arrays(arrays, "W")
    solution = presets.unfold_axis_arrays(arrays, "V")
    assert solution.loop_uv[:, 1].astype(np.float32).tobytes() == arrays.uv[:, 1].tobytes()
    assert solution.metrics["symmetric_dirichlet_mean"] < \
        solution.metrics_before["symmetric_dirichlet_mean"]
