"""The same constraints give the same layout, whatever way they are written down.

On lion.off, with a boundary line, an interior line, a circle, a kept region and a hard
angle between the two lines, every method (ARAP, LSCM, ABF) must give the same layout up to
a similarity for: every chain reversed, the circle's loop started elsewhere, the vertices
and faces relabelled (and each face's corners rotated), the mesh moved rigidly and scaled,
and the constraints split over two calls of `resolve`. The layouts are compared by the best
similarity z' ~ a z + b (complex least squares): max |a z + b - z'| / diameter(z').

Bounds. A direct solve in double precision reproduces a layout to ~1e-12 of its size, so
1e-9 is the bound wherever the method is a chain of direct solves. LSCM and ABF (whose
positions come from a constrained LSCM rebuild) choose the directions of the free lines by a
quasi-Newton descent with the exact gradient (`solvers/line_rows.py`), converged to the
stationarity test, not by comparisons (which resolve a smooth minimum's argument only to
~sqrt(eps)): measured 1e-13 to 1.2e-11, so their bound is 1e-9 too. ARAP's iterative parts start from the same
iterate in every variant and differ only in the order of their arithmetic: the refinement
is a fixed sequence of line searches, and overlap prevention solves each round by conjugate
gradients preconditioned with the unweighted factor, where L^-1 L_w - I has rank at most
twice the stiffened triangles, so the residual falls from above its 1e-5 tolerance to
rounding within a step or two and a stop one step earlier or later (a near-tie of the
stopping test) moves the iterate by about that rounding. ARAP's bound is 1e-9 as well.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from constrained_unwrap.constraints.chains import IslandTopology, resolve
from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solvers.mesh import MeshGeometry, cross2
from constrained_unwrap.solve import solve_island

from meshgen import Walker, real_mesh

METHODS = ["ARAP", "LSCM", "ABF"]
BOUND = {"ARAP": 1e-9, "LSCM": 1e-9, "ABF": 1e-9}
SCALE = 3.7


@lru_cache(maxsize=None)
def _case():
    """lion.off and the members of its constraints (mesh vertex / face indices)."""
    V, F = real_mesh("lion.off")
    geom = MeshGeometry(V, F)
    walker = Walker(V, F)
    ring_faces, ring = walker.disc(3)
    members = {"boundary": geom.boundary_loops[geom.outer_loop][:8],
               "interior": walker.chord(6, 0.3), "ring": ring,
               "kept": walker.disc(1)[0]}
    return V, F, members


def _constraints(m: dict) -> list[Constraint]:
    """The constraint set: 60 degrees is near the lines' angle in the free layout, so every
    method holds all five without a flip."""
    return [Constraint("line", "boundary", vertices=m["boundary"]),
            Constraint("line", "interior", vertices=m["interior"]),
            Constraint("circle", "ring", vertices=m["ring"]),
            Constraint("keep_region", "kept", faces=m["kept"]),
            Constraint("angle", "pair", a="boundary", b="interior", degrees=60.0)]


def _solve(method, V, F, lists):
    """Resolve each list onto the mesh as one island, concatenate, solve."""
    island = [IslandTopology(F, np.arange(len(V)), np.arange(len(F)))]
    constraints = []
    for cons in lists:
        per_island, notes = resolve(cons, island, len(V), len(F))
        assert notes == []
        constraints += per_island[0]
    return solve_island(method, V, F, constraints=constraints)


@lru_cache(maxsize=None)
def _base(method):
    V, F, m = _case()
    UV, info = _solve(method, V, F, [_constraints(m)])
    return UV, info


def _deviation(UV, UVp) -> float:
    """max |a z + b - z'| / diameter(z') for the best similarity (a, b complex)."""
    z, zp = UV[:, 0] + 1j * UV[:, 1], UVp[:, 0] + 1j * UVp[:, 1]
    A = np.column_stack([z, np.ones_like(z)])
    coef, *_ = np.linalg.lstsq(A, zp, rcond=None)
    return float(np.abs(A @ coef - zp).max() / (2 * np.abs(zp - zp.mean()).max()))


def _reversed(V, F, m):
    m = dict(m, boundary=m["boundary"][::-1], interior=m["interior"][::-1],
             ring=m["ring"][::-1])
    return V, F, [_constraints(m)], None


def _rotated_loop(V, F, m):
    return V, F, [_constraints(dict(m, ring=np.roll(m["ring"], 5)))], None


def _relabelled(V, F, m):
    rng = np.random.default_rng(1)
    old_of_new = rng.permutation(len(V))
    new_of_old = np.argsort(old_of_new)
    face_order = rng.permutation(len(F))
    new_face = np.argsort(face_order)
    # new face j is old face face_order[j], its corners rotated (orientation kept)
    Fn = np.roll(new_of_old[F][face_order], 1, axis=1)
    mn = {k: new_of_old[v] for k, v in m.items() if k != "kept"}
    mn["kept"] = new_face[m["kept"]]
    return V[old_of_new], Fn, [_constraints(mn)], new_of_old


def _moved(V, F, m):
    Q, _ = np.linalg.qr(np.random.default_rng(2).standard_normal((3, 3)))
    Q[:, 0] *= np.sign(np.linalg.det(Q))               # a rotation, not a reflection
    return SCALE * V @ Q.T + [10.0, -4.0, 2.0], F, [_constraints(m)], None


def _huge(V, F, m):
    return 1e300 * V, F, [_constraints(m)], None


def _tiny(V, F, m):
    return 1e-300 * V, F, [_constraints(m)], None


def _split(V, F, m):
    cons = _constraints(m)
    return V, F, [cons[2:4], [cons[0], cons[1], cons[4]]], None


VARIANTS = {"reverse": _reversed, "rotate loop": _rotated_loop, "relabel": _relabelled,
            "rigid motion and scale": _moved, "split resolve": _split,
            "scale 1e300": _huge, "scale 1e-300": _tiny}

@pytest.mark.slow
def test_the_base_layouts_hold_every_constraint_without_flips():
    """The comparisons below are between good layouts, not between two failures."""
    V, F, _ = _case()
    for method in METHODS:
        UV, info = _base(method)
        z = UV[F]
        double_area = cross2(z[:, 1] - z[:, 0], z[:, 2] - z[:, 0])
        assert (double_area > 0).all(), method
        assert [r.name for r in info.residuals] == ["boundary", "interior", "ring", "kept",
                                                    "pair"]
        assert all(r.satisfied for r in info.residuals), (method, info.residuals)


@pytest.mark.parametrize("method, variant", [
    pytest.param(m, v, id=f"{m}-{v}",
                 marks=pytest.mark.slow if m == "LSCM" and v.startswith("scale") else ())
    for m in METHODS for v in VARIANTS])
def test_the_layout_does_not_depend_on_how_the_input_is_written(method, variant):
    V, F, m = _case()
    Vv, Fv, lists, back = VARIANTS[variant](V, F, m)
    UV, info = _solve(method, Vv, Fv, lists)
    if back is not None:
        UV = UV[back]
    base, _ = _base(method)
    assert _deviation(base, UV) <= BOUND[method]
    assert all(r.satisfied for r in info.residuals)


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("exponent", [1000, -1000])
def test_islands_beyond_the_range_of_squares_are_solved_scaled_exactly(method, exponent):
    """Coordinates of 2^1000, whose squares overflow, or 2^-1000, whose squares underflow
    to zero areas: solve_island brings the island to an extent near 1 by a power of two and
    back, so the layout is the one of the unscaled island times the factor, bit for bit (a
    multiplication by a power of two is exact). A pin moves with the factor: a UV pin array
    on the large island, a pin constraint on the small one (a constraint's UV is bounded by
    validate.MAX_UV)."""
    V, F, m = _case()
    V0 = V * np.ldexp(1.0, -int(np.frexp(np.ptp(V, axis=0).max())[1]))   # extent in [0.5, 1)
    t = np.ldexp(1.0, exponent)
    with np.errstate(over="ignore", under="ignore"):
        squares = np.sum(((t * V0)[F[:, 1]] - (t * V0)[F[:, 0]]) ** 2, axis=1)
    assert (squares == (np.inf if exponent > 0 else 0.0)).all()     # why scaling is needed
    island = [IslandTopology(F, np.arange(len(V)), np.arange(len(F)))]
    cons = resolve(_constraints(m), island, len(V), len(F))[0][0]
    vertex = int(m["ring"][0])

    def solve(scale):
        if exponent > 0:
            return solve_island(method, scale * V0, F, b=[vertex], bc=[[0.3 * scale, 0.0]],
                                constraints=cons)
        return solve_island(method, scale * V0, F, constraints=cons + [
            Constraint("pin", "p", vertex=vertex, uv=(0.3 * scale, 0.0))])
    UV0, info0 = solve(1.0)
    UVt, info = solve(t)
    np.testing.assert_array_equal(UVt, t * UV0)
    assert [r.residual for r in info.residuals] == [r.residual for r in info0.residuals]
    assert np.abs(UV0[vertex] - [0.3, 0.0]).max() <= 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("method", ["LSCM", "ABF"])
def test_a_soft_angle_does_not_depend_on_the_direction_of_its_lines(method):
    """Soft lines and a soft angle: the angle's relation is taken modulo pi between the
    lines' middle spans, so reversing a line (with an even number of edges, whose middle
    edge would be another edge backwards) changes nothing."""
    V, F, m = _case()
    assert len(m["interior"]) % 2 == 1                   # an even number of edges

    def soft(members):
        cons = _constraints(members)
        return [Constraint(c.type, c.name, vertices=c.vertices, hard=False, weight=10.0)
                if c.type == "line" else
                Constraint("angle", "pair", a="boundary", b="interior", degrees=60.0,
                           hard=False, weight=10.0) if c.type == "angle" else c
                for c in cons]
    UV0, _ = _solve(method, V, F, [soft(m)])
    UV1, _ = _solve(method, V, F, [soft(dict(m, interior=m["interior"][::-1]))])
    assert _deviation(UV0, UV1) <= BOUND[method]
