"""Reduction of high-level constraints to low-level relations (paper ch. 3), hand-checkable."""
import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.constraints.reduce import (
    cyclic_polygon, plane_fit, loop_orientation, reduce_island, keep_shape_relations)
from constrained_unwrap.constraints.residuals import procrustes
from constrained_unwrap.solvers.lscm import constraint_rows
from constrained_unwrap.solvers.mesh import MeshGeometry, cross2

from meshgen import grid


def _walk(relations, z0, z1):
    """Positions along a chain from its first edge and the consecutive relations."""
    z = [z0, z1]
    e = z1 - z0
    for r in relations:
        e = r.scale * np.exp(1j * r.angle) * e
        z.append(z[-1] + e)
    return np.array(z)


def _cell_loop(nx=4):
    V, F = grid(nx, nx)
    idx = np.arange((nx + 1) ** 2).reshape(nx + 1, nx + 1)
    # counter-clockwise square of side 2 cells around the grid centre
    loop = [idx[1, 1], idx[1, 2], idx[1, 3], idx[2, 3], idx[3, 3], idx[3, 2], idx[3, 1],
            idx[2, 1]]
    return V, F, np.array(loop)


def test_square_loop_gives_right_angle_corners():
    V, F, loop = _cell_loop()
    red = reduce_island(V, F, [Constraint("keep_shape", "sq", vertices=np.r_[loop, loop[:1]])])
    turn = np.degrees([r.angle for r in red.relations])
    # relation t turns from edge t to edge t+1 at vertex loop[t+1]: corners at odd t
    np.testing.assert_allclose(turn, [0, 90, 0, 90, 0, 90, 0, 90], atol=1e-12)
    np.testing.assert_allclose([r.scale for r in red.relations], 1.0, atol=1e-12)
    assert red.planarity["sq"] < 1e-15
    # the four corners of a one-cell square marked circle: 90 degrees each, left turns
    sq = loop[[0, 2, 4, 6]]
    V2, F2 = grid(2, 2)
    cell = np.array([0, 1, 4, 3])
    red = reduce_island(V2, F2, [Constraint("circle", "c", vertices=cell)])
    np.testing.assert_allclose(np.degrees([r.angle for r in red.relations]), 90, atol=1e-12)
    assert len(sq) == 4


def test_regular_polygon():
    for N in (3, 5, 12, 40):
        alpha, R, inside = cyclic_polygon(np.full(N, 0.7))
        np.testing.assert_allclose(alpha, 2 * np.pi / N, atol=1e-13)
        assert inside
        assert abs(R - 0.7 / (2 * np.sin(np.pi / N))) <= 1e-13


@pytest.mark.parametrize("lengths", [[1.0, 2.0, 1.5, 0.3, 2.2], [1.0, 1.0, 1.9],
                                     [2.0, 0.5, 0.6, 0.7, 0.5]])
def test_cyclic_polygon_with_unequal_sides_closes(lengths):
    l = np.array(lengths)
    alpha, R, inside = cyclic_polygon(l)
    assert abs(alpha.sum() - 2 * np.pi) <= 1e-13
    z = R * np.exp(1j * np.concatenate([[0], np.cumsum(alpha)]))
    np.testing.assert_allclose(np.abs(np.diff(z)), l, rtol=1e-12)
    assert abs(z[-1] - z[0]) <= 1e-12 * l.sum()
    # [1, 1, 1.9] is an obtuse triangle: its circumcentre lies outside
    assert inside == (lengths != [1.0, 1.0, 1.9] and lengths != [2.0, 0.5, 0.6, 0.7, 0.5])


def test_cyclic_polygon_rejects_impossible_lengths():
    with pytest.raises(ValueError, match="polygon inequality"):
        cyclic_polygon([1.0, 1.0, 2.5])


def _tilted(P2):
    Q, _ = np.linalg.qr(np.random.default_rng(1).standard_normal((3, 3)))
    return np.column_stack([P2, np.zeros(len(P2))]) @ Q.T + [0.3, -1.0, 2.0], Q[:, 2]


def test_pca_plane_of_a_tilted_planar_curve():
    t = np.linspace(0, 3, 25)
    P, normal = _tilted(np.column_stack([t, np.sin(2 * t)]))
    c, frame, dist = plane_fit(P, up=normal)
    np.testing.assert_allclose(frame[2], normal, atol=1e-12)
    assert np.abs(dist).max() <= 1e-12
    np.testing.assert_allclose(frame @ frame.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(frame) > 0


def test_planar_curve_is_reproduced_exactly():
    t = np.linspace(0, 3, 25)
    P2 = np.column_stack([t, np.sin(2 * t) + 0.1 * t ** 2])
    P, normal = _tilted(P2)
    # a fan of triangles from a far point so the chain's vertices belong to a mesh
    V = np.vstack([P, P.mean(0) + 5 * normal])
    F = np.column_stack([np.arange(24), np.arange(1, 25), np.full(24, 25)])
    c = Constraint("keep_shape", "curve", vertices=np.arange(25))
    rel, q, planarity = keep_shape_relations(V, F, c, closed=False)
    z = _walk(rel, 0j, 1 + 0j)
    target = P2[:, 0] + 1j * P2[:, 1]
    assert procrustes(z, target) <= 1e-12 or procrustes(z, np.conj(target)) <= 1e-12
    assert procrustes(z, q) <= 1e-12
    assert planarity <= 1e-12


def test_line_relations_are_straight_with_length_ratios():
    V, F = grid(6, 6)
    path = np.arange(0, 7) * 7 + 3                    # a column of the grid, 6 edges
    V = V.copy()
    V[path[2], 2] = 0.05                              # bend it out of the plane a bit
    # a hard line is a collinearity row set, positions along it free
    hard = reduce_island(V, F, [Constraint("line", "L", vertices=path)])
    assert not hard.relations and [n for n, _, _ in hard.collinear] == ["L"]
    np.testing.assert_array_equal(hard.collinear[0][1], path)
    # a soft line keeps the ch. 3 relations: turning angle 0, length ratios
    red = reduce_island(V, F, [Constraint("line", "L", vertices=path, hard=False)])
    assert len(red.relations) == 5
    assert all(r.angle == 0 for r in red.relations)
    l = np.linalg.norm(np.diff(V[path], axis=0), axis=1)
    np.testing.assert_allclose([r.scale for r in red.relations], l[1:] / l[:-1], rtol=1e-14)


def test_inner_boundary_loop_is_conjugate():
    # annulus: a 6x6 grid without its central 2x2 cells
    V, F = grid(6, 6)
    c = (V[F].mean(axis=1) - 0.5)
    keep = np.abs(c[:, :2]).max(axis=1) > 1 / 6
    F = F[keep]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    V, F = V[used], remap[F]
    geom = MeshGeometry(V, F)
    outer, inner = geom.boundary_loops[geom.outer_loop], geom.boundary_loops[1 - geom.outer_loop]
    assert loop_orientation(V, F, outer) == 1
    assert loop_orientation(V, F, inner) == -1
    assert loop_orientation(V, F, inner[::-1]) == 1
    red = reduce_island(V, F, [Constraint("circle", "hole", vertices=inner)])
    # 8 equal edges of the hole: turning angles -45 degrees (clockwise in the surface)
    np.testing.assert_allclose(np.degrees([r.angle for r in red.relations]), -45, atol=1e-12)


def test_rectangle_rows_vanish_on_a_rectangle():
    V, F = grid(4, 2)
    idx = np.arange(15).reshape(3, 5)
    bottom, right = idx[0, :], idx[:, 4]
    top, left = idx[2, ::-1], idx[::-1, 0]
    V = V * [2.0, 1.0, 1.0]
    c = Constraint("rectangle", "r", sides=[bottom, right, top, left])
    red = reduce_island(V, F, [c])
    C, *_ = constraint_rows(red, len(V), F)
    z = V[:, 0] + 1j * V[:, 1]
    assert np.abs(C @ z).max() <= 1e-14
    # 4 lines (3+1+3+1 relations) + 4 corners + 2 parallels
    assert C.shape[0] == 8 + 4 + 2


def test_angle_relation_between_lines_sharing_no_vertex():
    V, F = grid(6, 6)
    a = np.arange(1, 6) + 7 * 1                      # row 1, columns 1..5
    b = np.arange(1, 6) * 7 + 4                      # column 4, rows 1..5
    cons = [Constraint("line", "a", vertices=a), Constraint("line", "b", vertices=b[2:]),
            Constraint("angle", "perp", a="a", b="b", degrees=90)]
    # between hard lines the angle ties their directions (the solver rotates them together)
    assert reduce_island(V, F, cons).links == [("perp", "a", "b", pytest.approx(np.pi / 2))]
    # a soft angle is the ch. 4.2 relation between one edge of each line
    cons[2] = Constraint("angle", "perp", a="a", b="b", degrees=90, hard=False)
    red = reduce_island(V, F, cons)
    rel = red.relations[red.flippable[0]]
    assert {rel.i, rel.j}.isdisjoint({rel.k, rel.l})
    assert rel.angle == pytest.approx(np.pi / 2)
    z = V[:, 0] + 1j * V[:, 1]
    q = (z[rel.l] - z[rel.k]) / (z[rel.j] - z[rel.i])
    assert abs(q - rel.scale * np.exp(1j * rel.angle)) <= 1e-14


@pytest.mark.parametrize("method", ["LSCM", "ARAP", "ABF"])
def test_a_line_through_two_edges_of_one_triangle_is_refused_by_every_method(method):
    """Straightening two edges of one triangle collapses it: every method names the line
    instead of returning a degenerate map."""
    from constrained_unwrap.solvers.errors import ConstraintError
    from constrained_unwrap.solve import solve_island
    V, F = grid(4, 4)
    f = F[5]
    for path, message in [(f, "runs along two edges of triangle"),
                          (np.r_[f, f[:1]], "more than once")]:
        with pytest.raises(ConstraintError, match=message) as err:
            solve_island(method, V, F, constraints=[Constraint("line", "tri", vertices=path)])
        assert list(err.value.names) == ["tri"]


def _annulus():
    """A 6x6 grid without its central 2x2 cells: one outer loop, one hole."""
    V, F = grid(6, 6)
    c = (V[F].mean(axis=1) - 0.5)
    F = F[np.abs(c[:, :2]).max(axis=1) > 1 / 6]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def test_loop_orientation_follows_the_traversal_direction():
    """Reversing any loop flips the sign: outer boundary, hole, interior loop (both ways)."""
    V, F = _annulus()
    geom = MeshGeometry(V, F)
    outer, hole = geom.boundary_loops[geom.outer_loop], geom.boundary_loops[1 - geom.outer_loop]
    # the ring of vertices at Chebyshev distance 2 cells from the centre: around the hole
    ring_xy = [(1, 1), (2, 1), (3, 1), (4, 1), (5, 1), (5, 2), (5, 3), (5, 4), (5, 5), (4, 5),
               (3, 5), (2, 5), (1, 5), (1, 4), (1, 3), (1, 2)]              # counter-clockwise
    xy = np.rint(V[:, :2] * 6).astype(int)
    index = {tuple(p): k for k, p in enumerate(xy)}
    ring = np.array([index[p] for p in ring_xy])
    # surface on the left: outer +1, hole -1; the ring encloses the hole side on its left
    for loop, sign in [(outer, 1), (hole, -1), (ring, 1)]:
        assert loop_orientation(V, F, loop) == sign
        assert loop_orientation(V, F, loop[::-1]) == -sign
        assert loop_orientation(V, F, np.roll(loop[::-1], 3)) == -sign


def _bad_triangles(UV, F):
    """Triangles whose UV signed area is not positive (flipped or degenerate)."""
    z = UV[F]
    a = cross2(z[:, 1] - z[:, 0], z[:, 2] - z[:, 0])
    return int((a <= 0).sum())


def _circle_case(mesh, which):
    from meshgen import Walker, real_mesh
    V, F = real_mesh(mesh)
    geom = MeshGeometry(V, F)
    if which == "outer":
        return V, F, geom.boundary_loops[geom.outer_loop]
    if which == "hole":
        return V, F, geom.boundary_loops[-1]          # the shortest: not the outer one
    # bigger interior rings flip a few triangles next to them under LSCM / ABF whichever way
    # they run (a solver limit, not the loop's orientation); 4 rings is flip-free for all
    return V, F, Walker(V, F).disc(4)[1]


@pytest.mark.parametrize("method", ["LSCM", "ARAP", "ABF"])
@pytest.mark.parametrize("mesh, which", [("lion.off", "outer"), ("halftunnel.off", "hole"),
                                         ("lion.off", "interior")])
@pytest.mark.parametrize("reverse", [False, True])
def test_a_circle_holds_without_flips_in_both_loop_directions(method, mesh, which, reverse):
    """A loop marked circle is round and flip-free whichever way its vertices run: the
    whole outer boundary of lion (run clockwise it used to turn the layout inside out), a
    hole of halftunnel, an interior ring of lion."""
    from constrained_unwrap.solve import solve_island
    V, F, loop = _circle_case(mesh, which)
    loop = loop[::-1] if reverse else loop
    UV, info = solve_island(method, V, F, constraints=[Constraint("circle", "C",
                                                                  vertices=loop)])
    assert _bad_triangles(UV, F) == 0
    (res,) = info.residuals
    assert res.residual < 1e-6 and res.satisfied


def _rectangle_through_an_ear(n=4, corner_at_ear=False):
    """A rectangle on the boundary of an n x n grid. Its right side starts one vertex before
    the grid's corner, so it runs along both boundary edges of the corner triangle; with
    `corner_at_ear` the rectangle's corner is the grid's corner (a right angle there)."""
    V, F = grid(n, n)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    if corner_at_ear:
        sides = [idx[0, :], idx[:, n], idx[n, ::-1], idx[::-1, 0]]
    else:
        sides = [idx[0, :n], np.r_[idx[0, n - 1:], idx[1:, n]], idx[n, ::-1], idx[::-1, 0]]
    return V, F, Constraint("rectangle", "R", sides=sides)


def _circle_around_an_outside_ear(inside=False):
    """An L-shaped loop on a 6x6 grid whose reflex corner (3,3) has the triangle
    (2,3), (3,3), (3,4) outside the loop with two loop edges: a round loop puts that
    triangle's corners in the other order. With `inside`, the loop around one grid cell,
    both of whose triangles are inscribed (fine)."""
    V, F = grid(6, 6)
    idx = np.arange(49).reshape(7, 7)                      # idx[y, x]
    pts = [(2, 3), (2, 2), (2, 1), (3, 1), (4, 1), (5, 1), (5, 2), (5, 3), (5, 4), (4, 4),
           (3, 4), (3, 3)]
    if inside:
        pts = [(2, 2), (3, 2), (3, 3), (2, 3)]
    return V, F, Constraint("circle", "C", vertices=np.array([idx[y, x] for x, y in pts]))


def _shape_with_an_ear(h=0.3):
    """A closed keep_shape loop around an 8-vertex square with a lifted mid-edge vertex: the
    best-fit plane is z = 0 (the lifts cancel), so the projected loop puts the ear triangle
    (0, 1, 2) on one straight line. h = 0 with vertex 1 pulled out keeps the ear a triangle."""
    P = np.array([(0, 0, 0), (1, 0, h), (2, 0, 0), (2, 1, -h), (2, 2, 0), (1, 2, h), (0, 2, 0),
                  (0, 1, -h), (1, 1, 0)], dtype=np.float64)
    if h == 0:
        P[1] = (1, -0.4, 0)
    F = np.array([(0, 1, 2), (0, 2, 8), (2, 3, 8), (3, 4, 8), (4, 5, 8), (5, 6, 8), (6, 7, 8),
                  (7, 0, 8)])
    return P, F, Constraint("keep_shape", "S", vertices=np.r_[np.arange(8), 0])


@pytest.mark.parametrize("method", ["LSCM", "ARAP", "ABF"])
@pytest.mark.parametrize("case, message", [
    (_rectangle_through_an_ear, "rectangle 'R' side right runs along two edges of triangle 3 "
                                "(vertices 3, 4, 9)"),
    (_circle_around_an_outside_ear, "circle 'C' has all three corners of triangle 20 "
                                    "(vertices 23, 24, 31) on it with the triangle outside"),
    (_shape_with_an_ear, "keep shape 'S' runs along two edges of triangle 0 (vertices 0, 1, 2)"),
])
def test_a_target_that_collapses_or_turns_over_a_triangle_is_refused(method, case, message):
    """Every method used to return zero-area or turned-over triangles here and report the
    constraint satisfied; now each names the constraint, the triangle and the edge to split."""
    from constrained_unwrap.solvers.errors import ConstraintError
    from constrained_unwrap.solve import solve_island
    V, F, con = case()
    with pytest.raises(ConstraintError, match="subdivide its edge") as err:
        solve_island(method, V, F, constraints=[con])
    assert str(err.value).startswith(message)
    assert err.value.names == (con.name,)


@pytest.mark.parametrize("method", ["LSCM", "ARAP", "ABF"])
@pytest.mark.parametrize("case", [lambda: _rectangle_through_an_ear(corner_at_ear=True),
                                  lambda: _circle_around_an_outside_ear(inside=True),
                                  lambda: _shape_with_an_ear(h=0.0)])
def test_targets_with_every_corner_of_a_triangle_on_them_but_no_collapse_are_kept(method, case):
    """Controls: a rectangle corner on a corner triangle (a right angle), a triangle inscribed
    in a circle, an ear of a kept planar shape: solved, held, no degenerate triangle."""
    from constrained_unwrap.solve import solve_island
    V, F, con = case()
    chain = np.concatenate(con.sides) if con.sides else con.vertices
    assert np.isin(F, chain).all(axis=1).sum() >= 1          # a triangle with every corner on it
    UV, info = solve_island(method, V, F, constraints=[con])
    z = UV[F]
    double_area = cross2(z[:, 1] - z[:, 0], z[:, 2] - z[:, 0])
    longest = max(np.ptp(UV, axis=0))
    # the flattest control triangle is a right angle or an inscribed one: far from zero
    assert double_area.min() > 1e-3 * longest ** 2
    assert all(r.satisfied for r in info.residuals)


@pytest.mark.parametrize("n_a, n_b", [(5, 6), (6, 5), (4, 4)])
def test_a_soft_angle_relates_the_same_edges_whichever_way_its_lines_run(n_a, n_b):
    """The relation of a soft angle is taken modulo pi; reversing a line must give the same
    pair of middle edges (read backwards), also for an even number of edges, where a fixed
    middle index picks another edge in each direction."""
    V, F = grid(6, 6)
    V = V.copy()
    a = np.arange(n_a) + 7 * 1                       # row 1
    b = np.arange(n_b) * 7 + 5                       # column 5
    V[a[n_a // 2], 0] += 0.02                        # no ties between the middle edges
    rels = []
    for pa, pb in [(a, b), (a[::-1], b), (a, b[::-1]), (a[::-1], b[::-1])]:
        cons = [Constraint("line", "a", vertices=pa), Constraint("line", "b", vertices=pb),
                Constraint("angle", "ab", a="a", b="b", degrees=90, hard=False)]
        red = reduce_island(V, F, cons)
        rels.append(red.relations[red.flippable[0]])
    edges = {(frozenset((r.i, r.j)), frozenset((r.k, r.l)), round(r.scale, 12)) for r in rels}
    assert len(edges) == 1
    r = rels[0]
    assert abs(r.j - r.i) == 1 and abs(r.l - r.k) == 7              # edges of the lines
    middle = (n_a - 1) / 2                                          # edge index at the centre
    assert abs(min(r.i, r.j) - a[0] - (middle - 0.5)) <= 0.5
