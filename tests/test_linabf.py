"""LinABF (paper ch. 5): flat meshes, constraint rows in angle space and in UV, kept regions,
several boundary loops, Blender's ANGLE_BASED, and bad input."""
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solvers.errors import ConstraintError, MeshError
from constrained_unwrap.solvers.linabf import flatten_angles, linabf
from constrained_unwrap.solvers.mesh import MeshGeometry, cross2
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.metrics import distortion

from meshgen import Walker, grid, real_mesh

# Tolerances. A hard angle row is an equation of the least-norm solve, which is refined to
# the rounding floor: about 1e-13 rad on these meshes (cond ~1e3 times 1e-16), so 1e-8 leaves
# five orders of margin. UV rows of the rebuild (collinearity, similarity) are equations of
# its KKT/Schur solve: 1e-14..1e-12 measured, asserted at the project's 1e-6 (straightness) and
# 1e-8 (regions, circles).
ANGLE_ROW_TOL = 1e-8
STRAIGHT_TOL = 1e-6


def _uv_angles(UV, F):
    """(m,3) corner angles of the UV triangles."""
    W = UV[:, 0] + 1j * UV[:, 1]
    T = W[F]
    return np.abs(np.angle((np.roll(T, -1, axis=1) - T) / (np.roll(T, 1, axis=1) - T)))


def _rows(sol, name):
    return sol.row_residuals[sol.row_sources == name]


def _res(info):
    return {r.name: r for r in info.residuals}


@pytest.fixture(scope="module", params=[pytest.param(name, marks=pytest.mark.slow)
                                        for name in ("camelhead.off", "face.obj")])
def real(request):
    V, F = real_mesh(request.param)
    return request.param, V, F, Walker(V, F)


@pytest.fixture(scope="module")
def camel():
    V, F = real_mesh("camelhead.off")
    return V, F, Walker(V, F)


# ----------------------------------------------------------------------------- flat meshes
def _holed_grid():
    """Jittered flat grid with a square hole in the middle (two boundary loops)."""
    V, F = grid(14, 14, jitter=0.3, seed=3)
    c = V[F].mean(axis=1)
    keep = ~((np.abs(c[:, 0] - 0.5) < 0.15) & (np.abs(c[:, 1] - 0.5) < 0.15))
    F = F[keep]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


@pytest.mark.parametrize("holed", [False, True])
def test_flat_mesh_reproduces_its_angles(holed):
    # A planar triangulation already satisfies every row (triangle sums pi, vertex sums 2 pi,
    # the sine law), so the right-hand side is zero and the least-norm change is exactly
    # zero; the hole's virtual fan is flat too (a convex hole seen from its centroid). The
    # angles come back to rounding (1e-12), and the LSCM rebuild from exact angles is a
    # similarity of the plane: UV angles to 1e-9 (a solve at cond ~1e4 on 1e-16 data).
    V, F = _holed_grid() if holed else grid(12, 12, jitter=0.3, seed=3)
    geom = MeshGeometry(V, F)
    assert len(geom.boundary_loops) == (2 if holed else 1)
    UV, info, sol = linabf(V, F, return_angles=True)
    M = len(F)
    np.testing.assert_allclose(sol.angles[:M], geom.angles, atol=1e-12)
    assert sol.base_residual <= 1e-12 and sol.sine_residual <= 1e-12
    np.testing.assert_allclose(_uv_angles(UV, F), geom.angles, atol=1e-9)
    m = distortion(V, F, UV)
    assert abs(m["conformal_mean"] - 1) <= 1e-9 and m["flipped"] == 0


# ----------------------------------------------------------------------------- real meshes
def test_unconstrained_rows_hold_and_rebuild_follows_the_angles(real):
    name, V, F, w = real
    UV, info, sol = linabf(V, F, return_angles=True)
    assert sol.base_residual <= ANGLE_ROW_TOL
    assert sol.counts["unknowns"] == 3 * len(F)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and not m["boundary_overlap"]
    # the LSCM rebuild absorbs the linearised sine law's inconsistency: measured mean
    # corner change 7.4e-4 rad (camelhead, max 0.08 at its 0.01 rad slivers) and 4.7e-5
    # (face, max 4e-3) against the flattened angles
    d = np.abs(_uv_angles(UV, F) - sol.angles)
    print(name, "mean |uv angle - flattened|", d.mean(), "max", d.max())
    assert d.mean() <= 5e-3


def _interior_chord(name, w):
    # chords through calm parts of the surface: a straight line across face.obj's nose
    # asks for turning angles the linearisation can only meet with negative angles
    return w.chord(18) if name == "camelhead.off" else w.chord(10, turn=0.1)


@pytest.mark.parametrize("where", ["interior", "boundary"])
def test_line_holds_in_angles_and_in_uv(real, where):
    name, V, F, w = real
    path = _interior_chord(name, w) if where == "interior" else w.geom.boundary_loops[0][:40]
    assert len(path) - 1 >= 13
    cons = [Constraint("line", "L", vertices=path)]
    UV, info, sol = solve_island("ABF", V, F, constraints=cons, return_angles=True)
    rows = _rows(sol, "L")
    assert len(rows) == len(path) - 2                 # one turning-angle row per inner vertex
    assert rows.max() <= ANGLE_ROW_TOL
    assert sol.base_residual <= ANGLE_ROW_TOL
    r = _res(info)["L"]
    assert r.residual <= STRAIGHT_TOL and r.satisfied
    m = distortion(V, F, UV)
    assert m["flipped"] == 0
    # ch. 5.3: the angle solve does not control lengths along the chain; the report says so
    assert any("lengths along the chains 'L'" in s and "5.3" in s for s in info.warnings)
    assert any("hard equations" in s for s in info.warnings)


def _line_pair(w):
    """Line a (a chord through the centre) and line b, the first 8 vertices of a shorter
    chord (stopping before it meets a). Their unconstrained ABF layout has them at 86.9
    degrees; measured on camelhead: asking 90 changes the flattening mildly (conformal
    mean 1.0826, lines alone 1.084). Larger changes are a limitation of the linearisation:
    the least-norm change piles up at the lines' ends, and from 117 to 90 degrees (the same
    chord at turn 0.15) corners pass through zero (reported as clamped angles)."""
    a = w.chord(18)
    b = w.chord(6, turn=0.5)
    hit = np.flatnonzero(np.isin(b, a))
    b = b[:hit[0] - 1 if len(hit) else len(b)][:8]
    return a, b


def test_perpendicular_pair(camel):
    V, F, w = camel
    a, b = _line_pair(w)
    assert len(b) == 8
    cons = [Constraint("line", "a", vertices=a), Constraint("line", "b", vertices=b),
            Constraint("angle", "perp", a="a", b="b", degrees=90)]
    UV, info, sol = solve_island("ABF", V, F, constraints=cons, return_angles=True)
    for n in ("a", "b", "perp"):
        assert _rows(sol, n).max() <= ANGLE_ROW_TOL
    r = _res(info)
    assert abs(r["perp"].residual) <= 1e-6              # degrees
    assert r["a"].residual <= STRAIGHT_TOL and r["b"].residual <= STRAIGHT_TOL
    da, db = UV[a[-1]] - UV[a[0]], UV[b[-1]] - UV[b[0]]
    assert abs(da @ db) <= 1e-6 * np.linalg.norm(da) * np.linalg.norm(db)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and m["conformal_mean"] < 1.1


def test_kept_region_is_a_similarity(camel):
    V, F, w = camel
    faces, _ = w.disc(4)
    UV, info, sol = solve_island("ABF", V, F, constraints=[Constraint("keep_region", "patch", faces=faces)],
                           return_angles=True)
    # the region's corners left the unknowns: they are exactly its flat target's angles ...
    assert not sol.free[faces].any()
    assert sol.counts["unknowns"] == 3 * (len(F) - len(faces))
    np.testing.assert_array_equal(sol.angles[faces], sol.targets[faces])
    # ... the free angles around each interior vertex make up the rest of 2 pi (ch. 5.2)
    interior = np.ones(len(V), dtype=bool)
    interior[w.geom.boundary_vertices] = False
    sums = np.bincount(F.ravel(), weights=sol.angles[:len(F)].ravel(), minlength=len(V))
    assert np.abs(sums[interior] - 2 * np.pi).max() <= ANGLE_ROW_TOL
    # ... and in UV the region maps by a similarity (residual: max deviation per triangle)
    assert _res(info)["patch"].residual <= 1e-8
    np.testing.assert_allclose(_uv_angles(UV, F)[faces], sol.angles[faces], atol=1e-8)
    assert distortion(V, F, UV)["flipped"] == 0


def test_circle_is_round(camel):
    V, F, w = camel
    _, loop = w.disc(5)
    UV, info, sol = solve_island("ABF", V, F, constraints=[Constraint("circle", "eye", vertices=loop)],
                           return_angles=True)
    # one row per loop vertex (the cyclic polygon's turning angles); the last follows from
    # the others, the regularised solve still meets all of them
    assert len(_rows(sol, "eye")) >= len(loop) - 1
    assert _rows(sol, "eye").max() <= ANGLE_ROW_TOL
    assert _res(info)["eye"].residual <= 1e-8
    assert distortion(V, F, UV)["flipped"] == 0


def test_several_boundary_loops_halftunnel():
    V, F = real_mesh("halftunnel.off")
    geom = MeshGeometry(V, F)
    assert len(geom.boundary_loops) == 3
    UV, info, sol = linabf(V, F, return_angles=True)
    # the holes' virtual fans were flattened with the island (two fan centres, one face per
    # hole edge) and every vertex row, fan centres included, holds
    n_fan = sum(len(l) for l in geom.boundary_loops[1:])
    assert len(sol.angles) == len(F) + n_fan
    assert sol.base_residual <= ANGLE_ROW_TOL
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and not m["boundary_overlap"]
    # the holes stay holes: the outer loop runs counter-clockwise (positive signed area),
    # each inner loop clockwise, none folded to zero. A conformal map shrinks the tunnel's
    # far end exponentially: measured hole areas / island area 4.8e-3 and 2e-5 (Blender's
    # ANGLE_BASED 6.2e-3 and 1e-5, our LSCM 5.9e-3 and 4e-5)
    W = UV[:, 0] + 1j * UV[:, 1]
    area = np.array([0.5 * np.imag(np.conj(W[l]) @ np.roll(W[l], -1))
                     for l in geom.boundary_loops])
    total = 0.5 * np.abs(cross2(UV[F[:, 1]] - UV[F[:, 0]], UV[F[:, 2]] - UV[F[:, 0]])).sum()
    assert area[0] > 0 and (area[1:] < 0).all()
    assert (np.abs(area[1:]) / total > 1e-6).all()


def test_holes_get_a_line_too():
    V, F = real_mesh("halftunnel.off")
    geom = MeshGeometry(V, F)
    loop = geom.boundary_loops[1]
    cons = [Constraint("line", "rim", vertices=loop[:8])]
    UV, info, sol = solve_island("ABF", V, F, constraints=cons, return_angles=True)
    assert _rows(sol, "rim").max() <= ANGLE_ROW_TOL
    assert _res(info)["rim"].residual <= STRAIGHT_TOL
    assert np.isfinite(UV).all()


# ----------------------------------------------------------------------------- Blender
@pytest.mark.blender
@pytest.mark.slow
@pytest.mark.parametrize("name", ["camelhead.off", "face.obj"])
def test_as_conformal_as_blender_angle_based(name):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from blender_peers import blender_unwrap
    import bpy
    V, F = real_mesh(name)
    ours = distortion(V, F, solve_island("ABF", V, F)[0])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    theirs = distortion(V, F, blender_unwrap(V, F, "ANGLE_BASED")[0])
    print(name, "ours", ours["conformal_mean"], "Blender ANGLE_BASED", theirs["conformal_mean"])
    # measured: camelhead 1.07470 vs 1.07402, face 1.029277 vs 1.029279 (ABF++ iterates the
    # nonlinear problem; one linearisation is within 0.1 %); required: within 2 %
    assert ours["conformal_mean"] <= 1.02 * theirs["conformal_mean"]
    assert ours["flipped"] == 0 and not ours["boundary_overlap"]


# ----------------------------------------------------------------------------- bad input
def test_degenerate_triangle_is_a_mesh_error(camel):
    V, F, _ = camel
    V = V.copy()
    a, b, c = F[100]
    # c almost on the edge ab: the corner at a is ~1e-8 rad while the area is not zero
    ab = V[b] - V[a]
    n = np.cross(ab, V[c] - V[a])
    up = np.cross(n, ab)
    V[c] = V[a] + 0.5 * ab + 1e-8 * np.linalg.norm(ab) * up / np.linalg.norm(up)
    UV0 = np.zeros((len(V), 2))
    with pytest.raises(MeshError, match="corner angles below"):
        UV0[:] = linabf(V, F)[0]
    assert not UV0.any()                               # nothing was produced
    with pytest.raises(MeshError, match="corner angles below"):
        flatten_angles(MeshGeometry(V, F))


def test_contradictory_angles_name_them_and_count_rows(camel):
    V, F, w = camel
    lines = [w.chord(18, turn=t) for t in (0.0, 0.3)]
    cons = [Constraint("line", n, vertices=p[2:12]) for n, p in zip("ab", lines)]
    cons += [Constraint("angle", "par", a="a", b="b", degrees=0),
             Constraint("angle", "perp", a="a", b="b", degrees=90)]
    with pytest.raises(ConstraintError) as err:
        solve_island("ABF", V, F, constraints=cons)
    assert {"par", "perp"} <= set(err.value.names)
    msg = str(err.value)
    assert "'par'" in msg and "'perp'" in msg
    assert "equations for" in msg and "unknown angles" in msg


@pytest.mark.parametrize("closed", [True, False])
def test_triangle_chain_as_a_line_is_refused(camel, closed):
    V, F, _ = camel
    f = F[5000]
    path = np.r_[f, f[:1]] if closed else f
    with pytest.raises(ConstraintError) as err:
        solve_island("ABF", V, F, constraints=[Constraint("line", "tri", vertices=path)])
    assert list(err.value.names) == ["tri"] and "'tri'" in str(err.value)


def test_soft_contradiction_is_least_squares(camel):
    V, F, w = camel
    lines = [w.chord(18, turn=t) for t in (0.0, 0.3)]
    cons = [Constraint("line", n, vertices=p[2:12]) for n, p in zip("ab", lines)]
    cons += [Constraint("angle", "par", a="a", b="b", degrees=0, hard=False),
             Constraint("angle", "perp", a="a", b="b", degrees=90, hard=False)]
    UV, info, sol = solve_island("ABF", V, F, constraints=cons, return_angles=True)
    assert np.isfinite(UV).all() and np.isfinite(sol.angles).all()
    r = _res(info)
    # the hard lines hold; the two soft angles share the 90 degrees they disagree by
    assert r["a"].residual <= STRAIGHT_TOL and r["b"].residual <= STRAIGHT_TOL
    assert not r["par"].satisfied and not r["perp"].satisfied
    assert abs(r["par"].residual + r["perp"].residual - 90) <= 1e-6
    # in angle space the same: the rows miss by amounts adding up to pi / 2
    assert abs(_rows(sol, "par")[0] + _rows(sol, "perp")[0] - np.pi / 2) <= 1e-9


# ----------------------------------------------------------------------------- numerics
def test_shared_vertex_order_solves_like_the_default(camel):
    # the angle system and the rebuild are factored in one vertex-graph order (ch. 8.2);
    # a permuted factorization of an SPD/HPD matrix solves the same system: agreement to
    # 1e-10 relative (two direct solves at cond ~1e6 on 1e-16 data)
    from constrained_unwrap.solvers.linabf import vertex_order
    from constrained_unwrap.solvers.linalg import factor_positive_definite
    from constrained_unwrap.solvers.lscm import conformal_energy_matrix
    V, F, w = camel
    pos = vertex_order(w.geom)
    np.testing.assert_array_equal(np.sort(pos), np.arange(len(V)))
    H = conformal_energy_matrix(w.geom).tocsr()
    fi = np.arange(2, len(V))
    Hff = H[fi][:, fi]
    rng = np.random.default_rng(0)
    rhs = rng.standard_normal((len(fi), 2)) @ np.array([1, 1j])
    z0 = factor_positive_definite(Hff).solve(rhs)
    z1 = factor_positive_definite(Hff, ordering=np.argsort(pos[fi])).solve(rhs)
    np.testing.assert_allclose(z1, z0, rtol=0, atol=1e-10 * np.abs(z0).max())
    assert np.abs(Hff @ z1 - rhs).max() <= 1e-10 * np.abs(rhs).max()
