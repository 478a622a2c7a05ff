"""Rectangles whose sides are several boundary chains (paper ch. 8.4): the frame, the solve
in every method, the JSON form and bad input.

Bounds: the labelled vertices are fixed rows, held to rounding (1e-15 measured at unit size);
1e-9 is the solvers' consistency bound, far below the 1e-6 at which a residual counts as
satisfied.
"""
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.constraints.io import parse_constraints
from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.constraints.rectangle import SIDE_GAP_SAFETY, rectangle_frame
from constrained_unwrap.constraints.reduce import rectangle_size
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.methods import METHODS
from constrained_unwrap.solvers.metrics import distortion

sys.path.insert(0, str(Path(__file__).parent))
from meshgen import trimmed_patch  # noqa: E402

TOL = 1e-9


def _length(V, chain):
    return float(np.linalg.norm(np.diff(V[chain], axis=0), axis=1).sum())


def test_sides_of_one_chain_get_the_means_of_opposite_sides():
    """Sides that meet at their corners: the frame is the rectangle of `rectangle_size`."""
    V, F, _, sides = trimmed_patch(trim=9.0, notch=0.0)
    assert all(len(s) == 1 for s in sides)
    _, uv, (W, H) = rectangle_frame(V, sides)
    w, h = rectangle_size(V, C("rectangle", "R", sides=[s[0] for s in sides]))
    assert abs(W - w) <= 1e-12 * w and abs(H - h) <= 1e-12 * h
    assert np.allclose(uv.min(axis=0), 0, atol=1e-12) and np.allclose(uv.max(axis=0), [W, H])


def test_side_length_estimate_from_chains_gaps_and_trimmed_corner():
    """Bottom of two chains: their 3D lengths plus the endpoint gap times the safety factor;
    the trimmed corner's chord times the safety factor split into two legs of chord/sqrt 2."""
    V, F, _, sides = trimmed_patch()
    (b1, b2), (r,), (t,), (l,) = sides
    gap = np.linalg.norm(V[b2[0]] - V[b1[-1]])
    leg = SIDE_GAP_SAFETY * np.linalg.norm(V[t[0]] - V[r[-1]]) / np.sqrt(2)
    bottom = _length(V, b1) + _length(V, b2) + SIDE_GAP_SAFETY * gap
    top, right, left = _length(V, t) + leg, _length(V, r) + leg, _length(V, l)
    verts, uv, (W, H) = rectangle_frame(V, sides)
    assert abs(W - (bottom + top) / 2) <= 1e-12 * W
    assert abs(H - (right + left) / 2) <= 1e-12 * H
    at = dict(zip(verts.tolist(), map(tuple, uv)))
    # the top chain starts one leg (scaled to W) in from the right edge, on v = H
    assert np.allclose(at[int(t[0])], (W - leg * W / top, H), atol=1e-12)
    assert np.allclose(at[int(b1[0])], (0, 0)) and np.allclose(at[int(l[-1])], (0, 0))


@pytest.mark.parametrize("method", list(METHODS))
def test_chains_on_the_rectangle_and_the_trimmed_boundary_free(method):
    """Every labelled vertex on its side's line (u = 0, u = W, v = 0 or v = H) at its frame
    place, no flipped triangle, the unlabelled boundary (notch, trimmed corner) off the
    sides and inside the rectangle."""
    V, F, _, sides = trimmed_patch()
    UV, info = solve_island(method, V, F, constraints=[C("rectangle", "R", sides=sides)])
    verts, uv, (W, H) = rectangle_frame(V, sides)
    assert np.abs(UV[verts] - uv).max() <= TOL * max(W, H)
    r = {x.name: x for x in info.residuals}["R"]
    assert r.satisfied and r.residual <= TOL
    assert distortion(V, F, UV)["flipped"] == 0
    free = np.setdiff1d(np.arange(len(V)), verts)
    assert (UV[free] >= -TOL).all() and (UV[free, 0] <= W + TOL).all() \
        and (UV[free, 1] <= H + TOL).all()


def test_json_sides_as_lists_of_chains():
    """Nested lists become chains; one chain per side meeting at corners is the plain form."""
    V, F, _, sides = trimmed_patch()
    doc = {"constraints": [{"type": "rectangle",
                            "sides": [[c.tolist() for c in s] for s in sides]}]}
    c = parse_constraints(doc, len(V), len(F))[0]
    assert [[list(ch) for ch in s] for s in c.sides] == [[list(ch) for ch in s] for s in sides]
    plain = {"constraints": [{"type": "rectangle",
                              "sides": [[[0, 1, 2]], [[2, 3]], [[3, 4, 5]], [[5, 6, 0]]]}]}
    c = parse_constraints(plain, 10, 4)[0]
    assert [s.tolist() for s in c.sides] == [[0, 1, 2], [2, 3], [3, 4, 5], [5, 6, 0]]


def test_bad_chains_are_named():
    V, F, xy, sides = trimmed_patch()
    (b1, b2), (r,), (t,), (l,) = sides
    inner = np.flatnonzero(np.isclose(xy[:, 1], 1.0) & (xy[:, 0] > 0.1) & (xy[:, 0] < 1.2))
    inner = inner[np.argsort(xy[inner, 0])]
    cases = [
        ([[b1, b2], [r], [inner], [l]], "side top chain 1: edge"),
        ([[b1, b2], [r], [t[:-1][::-1]], [l]], "side top chain 1 runs clockwise"),
        ([[b1, b1], [r], [t], [l]], "more than once"),
        ([[b1, b2], [r], [t]], "must be four vertex lists"),
        ([[b1, b2], [r], [t], [l[:1]]], "side left chain 1 has 1 vertices"),
    ]
    for bad, message in cases:
        with pytest.raises(ConstraintError, match=re.escape(message)):
            solve_island("ARAP", V, F, constraints=[C("rectangle", "R", sides=bad)])
    with pytest.raises(ConstraintError, match="must be hard"):
        solve_island("ARAP", V, F, constraints=[C("rectangle", "R", sides=sides, hard=False)])


def test_resolve_maps_chains_into_the_island_and_verify_reports_the_frame():
    """The patch as the second island of a mesh (its vertices after 3 unrelated ones): every
    chain maps to its island path in its own order; the independent check measures the
    frame (Procrustes of the labelled vertices) at rounding on the solved layout."""
    from constrained_unwrap.constraints.chains import IslandTopology, resolve
    from constrained_unwrap.constraints.verify import constraint_checks
    V, F, _, sides = trimmed_patch()
    shift = 3
    mesh_sides = [[ch + shift for ch in s] for s in sides]
    island = IslandTopology(F, np.arange(len(V)) + shift, np.arange(len(F)))
    per, notes = resolve([C("rectangle", "R", sides=mesh_sides)], [island])
    got = per[0][0].sides
    assert [[ch.tolist() for ch in s] for s in got] == [[ch.tolist() for ch in s] for s in sides]
    UV, _ = solve_island("ARAP", V, F, constraints=per[0])
    checks = {r.name: r for r in constraint_checks(V, F, UV, per[0])}
    assert checks["R"].satisfied and checks["R"].residual <= TOL


def test_a_chain_around_a_corner_triangle_is_refused():
    """A bottom chain that turns up the right side by one edge puts all three corners of the
    corner triangle on the bottom line: named, with the way out."""
    V, F, _, sides = trimmed_patch(notch=0.0)         # the trimmed corner: several chains
    (b,), (r,), (t,), (l,) = sides
    bad = [[np.r_[b, r[1]]], [r[1:]], [t], [l]]
    with pytest.raises(ConstraintError, match="collapses or turns it over; leave one of its"):
        solve_island("ARAP", V, F, constraints=[C("rectangle", "R", sides=bad)])


def test_mode_exact_scales_the_frame():
    V, F, _, sides = trimmed_patch()
    UV, _ = solve_island("ARAP", V, F, constraints=[
        C("rectangle", "R", sides=sides, mode="exact", scale=2.0)])
    verts, uv, (W, H) = rectangle_frame(V, sides)
    assert np.abs(UV[verts] - 2.0 * uv).max() <= TOL * max(W, H)
