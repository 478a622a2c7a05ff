"""ARAP with constraints on real meshes (paper ch. 6.2, 8.4).

Every satisfiable case must hold its constraints to 1e-6 (the rows are solved directly, so the
residuals are rounding: 1e-16 to 1e-12 measured), end with no flipped triangle and no
boundary self-overlap, and cost at most `ENERGY_FACTOR` times the unconstrained ARAP energy.

ENERGY_FACTOR: the constrained energy (iterations only, before the distortion refinement, so
both maps are ARAP minimisers under the same weights) measured 0.99-1.35 for single features
and the paper's combinations on lion, camelhead, face, halftunnel and the cut bust, and up to
3.0 for a rectangle over the whole boundary of the cut bust (a slit opened into a rectangle
must stretch the faces along the slit). A constraint adds rows, so the minimum can only rise;
the few ratios below 1 come from overlap prevention, which stiffens different triangles with
and without the rows. The factor is a regression bound on that measurement: 1.6 for
features, 3.5 for whole-boundary rectangles.
"""
import numpy as np
import pytest

from constrained_unwrap.solve import solve_island
from constrained_unwrap.constraints.compile import compile_island
from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.solvers.arap import arap
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.metrics import distortion

from meshgen import Walker, cut_open, real_mesh, seam_path

RESIDUAL_TOL = 1e-6
ENERGY_FACTOR = 1.6
RECTANGLE_ENERGY_FACTOR = 3.5


def boundary_parts(V, F, k=4, frac=0.8):
    """k consecutive chains of the outer boundary loop covering `frac` of it."""
    loop = MeshGeometry(V, F).boundary_loops[0]
    cuts = np.linspace(0, int(frac * len(loop)), k + 1).astype(int)
    closed = np.r_[loop, loop[0]]
    return [closed[cuts[i]:cuts[i + 1] + 1] for i in range(k)]


def hop_disc(w, vertex, k):
    """Faces within k edge hops of `vertex`."""
    h = w._dijkstra(w.hops, directed=False, indices=vertex, unweighted=True)
    return np.flatnonzero((h[w.F] <= k).all(axis=1))


def make_case(label, V, F, w):
    parts = boundary_parts(V, F)
    faces, ring = w.disc(4)
    chord = w.chord(12)
    return {
        "line": [C("line", "L", vertices=chord)],
        "line U": [C("line", "L", vertices=chord, direction="U")],
        "boundary line": [C("line", "B", vertices=parts[0])],
        "circle": [C("circle", "O", vertices=ring)],
        "circle exact": [C("circle", "O", vertices=ring, mode="exact")],
        "region": [C("keep_region", "R", faces=faces)],
        "region exact": [C("keep_region", "R", faces=faces, mode="exact")],
        "kept + straight": [C("keep_shape", "K", vertices=parts[0]),
                            C("line", "S", vertices=parts[2])],
        "kept + circle": [C("keep_shape", "K", vertices=parts[0]),
                          C("circle", "O", vertices=ring)],
        "perpendicular boundary lines": [C("line", "a", vertices=parts[0]),
                                         C("line", "b", vertices=parts[1]),
                                         C("angle", "p", a="a", b="b", degrees=90)],
        "several regions": [C("keep_region", f"R{i}", faces=hop_disc(w, v, 2))
                            for i, v in enumerate([w.centre, chord[0], chord[-1]])],
        "rectangle": [C("rectangle", "Q", sides=boundary_parts(V, F, 4, 1.0))],
    }[label]


def _cut(name):
    V, F = real_mesh(name)
    return cut_open(V, F, seam_path(V, F))


_MESHES = {}


def mesh(name):
    if name not in _MESHES:
        V, F = _cut(name) if name in ("decimated-max.obj", "nefertiti.obj") else real_mesh(name)
        UV, info = arap(V, F, refine=False)
        _MESHES[name] = (V, F, Walker(V, F), info.energy)
    return _MESHES[name]


ALL = ["line", "line U", "boundary line", "circle", "circle exact", "region", "region exact",
       "kept + straight", "kept + circle", "perpendicular boundary lines", "several regions",
       "rectangle"]
CASES = ([("lion.off", c) for c in ALL]
         # camelhead's rectangle and perpendicular boundary lines, halftunnel's kept +
         # straight: overlap prevention leaves flips next to the constrained vertices
         # (841, 1, 2) and the refinement starts from the constrained conformal map
         # (reported; SD then 14-16 on camelhead instead of ~2, 1.34 on halftunnel)
         + [("camelhead.off", c) for c in ALL]
         + [("face.obj", c) for c in ("line", "region exact", "kept + straight", "rectangle")]
         + [("halftunnel.off", c) for c in ("line", "circle", "kept + straight",
                                            "kept + circle", "rectangle")]
         + [("decimated-max.obj", c) for c in ("line", "circle exact", "kept + straight",
                                               "kept + circle", "rectangle")]
         + [("nefertiti.obj", c) for c in ("line", "kept + straight")])
# lion, halftunnel and the decimated bust run in about a second per case; the larger meshes
# and lion's regions are slow
CASES = [pytest.param(*c, marks=pytest.mark.slow)
         if c[0] in ("camelhead.off", "face.obj", "nefertiti.obj") or (c[1].startswith("region")
         and c[0] == "lion.off") else c for c in CASES]


@pytest.mark.parametrize("name,label", CASES)
def test_constraints_hold_without_flips(name, label):
    V, F, w, e0 = mesh(name)
    cons = make_case(label, V, F, w)
    UV, info = solve_island("ARAP", V, F, constraints=cons)
    assert np.isfinite(UV).all()
    for r in info.residuals:
        assert r.satisfied and abs(r.residual) <= RESIDUAL_TOL, (r.name, r.residual)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and info.flipped == 0
    # halftunnel: ARAP's near-isometric unrolling of the tunnel overlaps itself with or
    # without constraints (LSCM, which shrinks it, does not); the spill must be reported
    if name != "halftunnel.off":
        assert not info.spill
    assert any("overlaps itself" in s for s in info.warnings) == info.spill
    _, plain = solve_island("ARAP", V, F, constraints=cons, refine=False)
    factor = RECTANGLE_ENERGY_FACTOR if label == "rectangle" else ENERGY_FACTOR
    assert plain.energy <= factor * e0, plain.energy / e0
    if label == "line U":
        P = UV[cons[0].vertices]
        assert np.ptp(P[:, 1]) <= RESIDUAL_TOL * np.ptp(P[:, 0])


def test_exact_lengths_are_kept():
    """mode exact with a user scale: a kept circle's perimeter is its 3D perimeter times the
    scale, to rounding."""
    V, F, w, _ = mesh("lion.off")
    _, ring = w.disc(4)
    closed = np.r_[ring, ring[:1]]
    L3 = np.linalg.norm(np.diff(V[closed], axis=0), axis=1).sum()
    for scale in (1.0, 1.5):
        UV, info = solve_island("ARAP", V, F, constraints=[C("circle", "O", vertices=ring, mode="exact",
                                             scale=scale)], refine=False)
        L2 = np.linalg.norm(np.diff(UV[closed], axis=0), axis=1).sum()
        # a chord polygon inscribed in the circle whose arc is the 3D length: the perimeter
        # is below the arc by O(h^2), so compare with the residual report's own length
        res = {r.name: r for r in info.residuals}["O"]
        assert res.satisfied and res.residual <= RESIDUAL_TOL
        assert abs(L2 / (scale * L3) - 1) <= 0.01, L2 / (scale * L3)


def test_energy_never_increases_with_constraints():
    V, F, w, _ = mesh("camelhead.off")
    parts = boundary_parts(V, F)
    cons = [C("keep_shape", "K", vertices=parts[0]), C("line", "S", vertices=parts[2])]
    UV, info = solve_island("ARAP", V, F, constraints=cons, iterations=10, tolerance=0, refine=False)
    e = np.array(info.energies)
    assert info.iterations == 10 and len(e) == 11
    # each phase minimises E exactly (direct solves): a rise above rounding is a bug
    assert (np.diff(e) <= 1e-12 * e[0]).all(), np.diff(e).max()


def test_exact_lengths_that_cannot_close_are_named():
    """A rectangle whose user size contradicts a kept exact side: error naming both, UVs
    never produced; with the constraints soft, a finite compromise."""
    V, F, w, _ = mesh("lion.off")
    sides = boundary_parts(V, F, 4, 1.0)
    bottom = np.linalg.norm(np.diff(V[sides[0]], axis=0), axis=1).sum()
    cons = [C("rectangle", "Q", sides=sides, size=(bottom, bottom), mode="exact"),
            C("line", "E", vertices=sides[0], mode="exact", scale=2.0)]
    with pytest.raises(ConstraintError) as err:
        solve_island("ARAP", V, F, constraints=cons)
    assert "'Q'" in str(err.value) and "'E'" in str(err.value)
    soft = [C("rectangle", "Q", sides=sides, size=(bottom, bottom), mode="exact", hard=False),
            C("line", "E", vertices=sides[0], mode="exact", scale=2.0, hard=False)]
    UV, info = solve_island("ARAP", V, F, constraints=soft)
    assert np.isfinite(UV).all()


def _similarity_deviation(z, zp) -> float:
    """max |a z + b - z'| / diameter(z') for the best similarity (a, b complex)."""
    A = np.column_stack([z, np.ones_like(z)])
    coef, *_ = np.linalg.lstsq(A, zp, rcond=None)
    return float(np.abs(A @ coef - zp).max() / (2 * np.abs(zp - zp.mean()).max()))


def test_field_rows_hold_and_do_not_depend_on_the_chains_direction():
    """An interior line crossing a circle on lion (ch. 6.2.1): the two faces of an interior
    edge measure its direction differently by the edge's extra turn, so the rows measure it
    halfway; then every row holds (the rows are consistent and solved directly: rounding,
    1e-9 of a radian) and reversing both chains gives the same field up to one rotation.
    Measured in the face on the chain's left only, rows missed by 0.04 rad; fixing the
    chains' extra turns at 0 instead (the paper's split equation) leaves fan sectors without
    an unknown where the chains cross, and rows cannot hold there."""
    from constrained_unwrap.solvers.arap import ARAPSolver
    from constrained_unwrap.solvers.arap_constraints import (edge_direction, init_rows,
                                                             region_turns)
    from constrained_unwrap.solvers.rotation_field import _DualGraph, _wrap, rotation_field
    V, F, w, _ = mesh("lion.off")
    _, ring = w.disc(3)
    line = w.chord(6, 0.3)
    assert set(ring) & set(line)                       # they cross
    fields = []
    for rev in (False, True):
        o = slice(None, None, -1) if rev else slice(None)
        cons = [C("line", "L", vertices=line[o]), C("circle", "O", vertices=ring[o])]
        s = ARAPSolver(V, F, rows=compile_island(V, F, cons))
        dual = _DualGraph(s.geom)
        rows = init_rows(s.reduction)
        r = rotation_field(s.geom, rows, region_turns(s.geom, s.reduction, dual))
        for row in rows:
            miss = _wrap(edge_direction(dual, r, row.k, row.l)
                         - edge_direction(dual, r, row.i, row.j) - row.angle)
            assert abs(miss) <= 1e-9, (rev, row.source, miss)
        fields.append(r)
    turn = np.angle(fields[1] / fields[0])
    assert np.abs(_wrap(turn - turn[0])).max() <= 1e-9


def test_kept_region_does_not_depend_on_which_corner_a_face_lists_first():
    """A face's rotation towards its region's target is that of its closest similarity (the
    projected target is not similar to the face, so one edge's rotation depends on which
    corner comes first: 1.7e-6 of the layout): rotating every face's corners changes
    nothing beyond the direct solves' rounding."""
    V, F, w, _ = mesh("lion.off")
    cons = [C("keep_region", "R", faces=w.disc(1)[0])]
    UV0, _ = solve_island("ARAP", V, F, constraints=cons, refine=False)
    UV1, _ = solve_island("ARAP", V, np.roll(F, 1, axis=1), constraints=cons, refine=False)
    z0, z1 = UV0[:, 0] + 1j * UV0[:, 1], UV1[:, 0] + 1j * UV1[:, 1]
    assert _similarity_deviation(z0, z1) <= 1e-9
