"""ARAP deformation of an existing layout and constraint enforcement on it (paper ch. 7)."""
from dataclasses import replace

import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solve import enforce_constraints
from constrained_unwrap.solvers.deform import DEFORM_OVERLAP, Deformer, deform, flipped_faces
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.lscm import lscm
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.metrics import distortion

from meshgen import grid, lion_layout, real_mesh


def jittered_grid(n=20):
    V, F = grid(n, n, jitter=0.3, seed=2)
    return V, F, V[:, :2].copy()


def rotate(P, a, about=(0.0, 0.0)):
    c = np.asarray(about)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (P - c) @ R.T + c


@pytest.fixture(scope="module")
def lion():
    return lion_layout()


# ------------------------------------------------------------------------------ Deformer
def test_handles_at_their_positions_leave_the_layout_unchanged(lion):
    V, F, UV, chain, _ = lion
    for Fm, UVm in [(jittered_grid()[1], jittered_grid()[2]), (F, UV)]:
        handles = np.arange(0, len(UVm), 97)
        d = Deformer(UVm, Fm, handles)
        np.testing.assert_allclose(d.update(UVm[d.fixed], iterations=5), UVm, rtol=0,
                                   atol=1e-10)
        out, energies = d.solve(UVm[d.fixed])
        np.testing.assert_allclose(out, UVm, rtol=0, atol=1e-10)
        assert abs(energies[-1]) <= 1e-20


def test_fixed_vertices_are_exact_and_energy_never_increases():
    V, F, UV = jittered_grid()
    b = np.r_[np.arange(21), [440]]                 # bottom row and one top vertex
    d = Deformer(UV, F, b)
    T = UV[d.fixed].copy()
    T[-1] += [0.4, -0.3]
    for _ in range(3):
        out = d.update(T, iterations=2)
        np.testing.assert_array_less(np.abs(out[d.fixed] - T), 1e-12)
    out, energies = d.solve(T, iterations=40, tolerance=0.0, warm=False)
    np.testing.assert_array_less(np.abs(out[d.fixed] - T), 1e-12)
    e = np.array(energies)
    assert e[0] > 1e-3
    assert (np.diff(e) <= 1e-12 * e[0]).all()
    assert np.isfinite(out).all()


def test_rigid_handle_motion_moves_the_layout_rigidly():
    V, F, UV = jittered_grid(12)
    b = np.array([0, 12, 168])                       # three corners
    d = Deformer(UV, F, b)
    moved = rotate(UV, 0.6, about=(0.5, 0.5)) + [2.0, -1.0]
    out, energies = d.solve(moved[d.fixed], iterations=500, tolerance=0.0)
    assert energies[-1] <= 1e-16
    np.testing.assert_allclose(out, moved, atol=1e-8)


def test_interactive_updates_reuse_one_factor():
    V, F, UV = jittered_grid()
    d = Deformer(UV, F, [0, 220])
    factor = d._factor
    T = UV[d.fixed].copy()
    for k in range(5):
        T[1] += 0.02
        d.update(T)
        assert d._factor is factor
    # a cold solve from the rest layout gives the same result however the handles got there
    a, _ = d.solve(T, tolerance=1e-14, iterations=500, warm=False)
    b, _ = Deformer(UV, F, [0, 220]).solve(T, tolerance=1e-14, iterations=500)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_bad_handle_sets_raise_clear_errors():
    V, F, UV = jittered_grid(4)
    with pytest.raises(ConstraintError, match="every vertex is fixed"):
        Deformer(UV, F, np.arange(len(UV)))
    with pytest.raises(ConstraintError, match="no vertex is fixed"):
        Deformer(UV, F, [])
    d = Deformer(UV, F, [0, 5])
    with pytest.raises(ConstraintError, match="NaN"):
        d.update([[0, 0], [np.nan, 1]])
    # two separate pieces, handles on one only
    F2 = np.vstack([F, F + len(UV)])
    with pytest.raises(ConstraintError, match="no fixed vertex"):
        Deformer(np.vstack([UV, UV + 2]), F2, [0])


def test_deform_prevents_new_flips():
    V, F, UV = jittered_grid(16)
    b = np.r_[np.arange(17), [288 - 8]]
    bc = UV[b].copy()
    bc[-1] += [0.0, -0.9]                              # push the top middle deep down
    plain, info0 = deform(UV, F, b, bc, overlap=replace(DEFORM_OVERLAP, rounds=0))
    assert info0.new_flips > 0
    out, info = deform(UV, F, b, bc)
    assert info.new_flips == 0 and flipped_faces(out, F, UV).sum() == 0
    np.testing.assert_array_less(np.abs(out[b] - bc), 1e-12)


# ------------------------------------------------------------------------------ enforce
def residuals(info):
    return {r.name: r.residual for r in info.residuals}


@pytest.mark.slow
@pytest.mark.parametrize("steps", [1, 3])
def test_enforce_line_and_circle_on_lion(lion, steps):
    V, F, UV, chain, loop = lion
    before = UV.copy()
    cons = [Constraint("line", "seam", vertices=chain),
            Constraint("circle", "rim", vertices=loop)]
    out, info = enforce_constraints(V, F, UV, cons, steps=steps)
    np.testing.assert_array_equal(UV, before)              # input untouched
    assert np.isfinite(out).all()
    res = residuals(info)
    assert res["seam"] <= 1e-6 and res["rim"] <= 1e-6
    assert info.new_flips == 0 and distortion(V, F, out)["flipped"] == 0
    # both curves kept their UV edge lengths (isometric flow)
    for path, closed in [(chain, False), (loop, True)]:
        nxt = np.roll(path, -1) if closed else path[1:]
        cur = path if closed else path[:-1]
        np.testing.assert_allclose(np.linalg.norm(out[nxt] - out[cur], axis=1),
                                   np.linalg.norm(UV[nxt] - UV[cur], axis=1), atol=1e-12)


@pytest.mark.slow
def test_satisfied_constraints_stay_satisfied(lion):
    V, F, UV, chain, loop = lion
    line = Constraint("line", "seam", vertices=chain)
    straight, _ = enforce_constraints(V, F, UV, [line])
    # enforcing what already holds changes nothing
    again, info = enforce_constraints(V, F, straight, [line])
    np.testing.assert_allclose(again, straight, rtol=0, atol=1e-10)
    # adding a circle keeps the line exactly where it was
    both, info = enforce_constraints(V, F, straight, [line, Constraint("circle", "rim",
                                                                       vertices=loop)])
    np.testing.assert_allclose(both[chain], straight[chain], rtol=0, atol=1e-12)
    assert residuals(info)["seam"] <= 1e-6 and residuals(info)["rim"] <= 1e-6


@pytest.mark.slow
def test_enforce_kept_region_shape_and_pin():
    V, F = real_mesh("lion.off")
    UV, _ = lscm(V, F)
    geom = MeshGeometry(V, F)
    # vertex 2522: the centre of the flattest 6 %-radius patch of lion (3.5 % from planar),
    # found by scanning every 97th vertex; most of lion is too curved to project without folds
    near = np.linalg.norm(V - V[2522], axis=1) < 0.06 * np.ptp(V, axis=0).max()
    region = np.flatnonzero(near[F].all(axis=1))
    loop = geom.boundary_loops[geom.outer_loop]
    far = int(np.setdiff1d(np.arange(len(V)), np.r_[F[region].ravel(), loop])[0])
    target = UV[far] + [0.01, 0.0]
    cons = [Constraint("keep_region", "patch", faces=region, mode="exact"),
            Constraint("keep_shape", "outline", vertices=np.r_[loop, loop[:1]]),
            Constraint("pin", "p", vertex=far, uv=tuple(target))]
    out, info = enforce_constraints(V, F, UV, cons)
    res = residuals(info)
    assert res["patch"] <= 1e-6 and res["outline"] <= 1e-6 and res["p"] <= 1e-12
    np.testing.assert_allclose(out[far], target, atol=1e-12)
    # mode exact: the region keeps its 3D edge lengths (it is nearly planar here)
    e = geom.edges[np.isin(geom.edges, F[region]).all(axis=1)]
    ratio = np.linalg.norm(out[e[:, 0]] - out[e[:, 1]], axis=1) / \
        np.linalg.norm(V[e[:, 0]] - V[e[:, 1]], axis=1)
    assert abs(np.median(ratio) - 1) < 0.02
    assert np.isfinite(out).all()


def test_shared_vertices_are_fitted_through_or_rejected():
    V, F, UV = jittered_grid(10)
    row = np.arange(11) + 11 * 5                    # a horizontal grid line, jittered
    pin = Constraint("pin", "p", vertex=int(row[0]), uv=(0.0, 0.4))
    out, info = enforce_constraints(V, F, UV, [Constraint("line", "l", vertices=row), pin])
    assert residuals(info)["l"] <= 1e-6
    np.testing.assert_allclose(out[row[0]], [0.0, 0.4], atol=1e-14)
    # a line pinned at both ends further apart than its length cannot be reached
    pins = [Constraint("pin", "a", vertex=int(row[0]), uv=(0.0, 0.5)),
            Constraint("pin", "b", vertex=int(row[-1]), uv=(5.0, 0.5))]
    with pytest.raises(ConstraintError, match="'l' shares 2 vertices"):
        enforce_constraints(V, F, UV, [Constraint("line", "l", vertices=row), *pins])


def test_enforce_bad_input():
    V, F, UV = jittered_grid(4)
    # a loop around one triangle whose UVs are collinear cannot be made round isometrically
    tri = F[0]
    UVc = UV.copy()
    UVc[tri[1]] = (UVc[tri[0]] + UVc[tri[2]]) / 2
    with pytest.raises(ConstraintError, match="longest edge"):
        enforce_constraints(V, F, UVc, [Constraint("circle", "c", vertices=tri)])
    with pytest.raises(ConstraintError, match="nothing|no line"):
        enforce_constraints(V, F, UV, [])
    # every vertex constrained: nothing is left to deform (bad input)
    with pytest.raises(ConstraintError, match="every vertex of the island is constrained"):
        enforce_constraints(V, F, UV, [Constraint("keep_region", "all",
                                                  faces=np.arange(len(F)))])


def test_line_locked_to_a_direction_is_turned_to_it():
    V, F, UV = jittered_grid(10)
    col = np.arange(11) * 11 + 4                     # a vertical grid line, jittered
    line = Constraint("line", "l", vertices=col, direction="U")
    out, info = enforce_constraints(V, F, UV, [line], steps=2)
    assert residuals(info)["l"] <= 1e-6               # straightness and direction error
    d = out[col[-1]] - out[col[0]]
    assert abs(d[1]) <= 1e-9 * abs(d[0])
    assert info.new_flips == 0
