"""LSCM with constraints (paper ch. 4.2) on real meshes: residuals, contradictions, no NaN."""
import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.lscm import lscm
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.metrics import distortion

from meshgen import Walker, real_mesh


@pytest.fixture(scope="module")
def camel():
    V, F = real_mesh("camelhead.off")
    return V, F, Walker(V, F)


def _solve(V, F, cons, **kw):
    UV, info = solve_island("LSCM", V, F, constraints=cons, **kw)
    assert np.isfinite(UV).all()
    return UV, info, distortion(V, F, UV)


def _res(info):
    return {r.name: r for r in info.residuals}


@pytest.mark.slow
def test_interior_line_is_straight(camel):
    V, F, w = camel
    path = w.chord(18)
    assert len(path) - 1 >= 30
    UV, info, m = _solve(V, F, [Constraint("line", "spine", vertices=path)])
    r = _res(info)["spine"]
    assert r.residual <= 1e-8 and r.satisfied
    # measured: 6 flipped triangles near the ends of the straightened geodesic (reported)
    assert m["flipped"] <= 10
    assert any("flipped" in s for s in info.warnings) == (m["flipped"] > 0)


@pytest.mark.slow
def test_interior_line_on_lion_kkt_agrees_with_schur():
    V, F = real_mesh("lion.off")
    w = Walker(V, F)
    cons = [Constraint("line", "L", vertices=w.chord(22, turn=0.25))]
    assert len(cons[0].vertices) - 1 >= 30
    UV1, info1 = solve_island("LSCM", V, F, constraints=cons)                       # Schur complement
    UV2, info2 = solve_island("LSCM", V, F, constraints=cons, schur_max_rows=0)     # KKT, SuperLU
    assert info1.residuals[0].residual <= 1e-8 and info2.residuals[0].residual <= 1e-8
    np.testing.assert_allclose(UV1, UV2, atol=1e-8 * np.ptp(UV1))


@pytest.mark.slow
def test_two_chains_made_perpendicular(camel):
    V, F, w = camel
    a, b = w.chord(18), w.chord(12, turn=0.25)
    b = b[~np.isin(b, a)]                          # share no vertex
    b = b[: np.flatnonzero(np.diff(b) != 0).size + 1]
    cons = [Constraint("line", "a", vertices=a), Constraint("line", "b", vertices=b[:8]),
            Constraint("angle", "perp", a="a", b="b", degrees=90)]
    UV, info, m = _solve(V, F, cons)
    r = _res(info)
    assert abs(r["perp"].residual) <= 1e-6
    assert r["a"].residual <= 1e-8 and r["b"].residual <= 1e-8


@pytest.mark.slow
def test_kept_region_is_a_similarity(camel):
    V, F, w = camel
    faces, _ = w.disc(4)
    UV, info, m = _solve(V, F, [Constraint("keep_region", "patch", faces=faces)])
    assert _res(info)["patch"].residual <= 1e-8
    assert m["flipped"] == 0
    assert any("from planar" in s for s in info.warnings)


@pytest.mark.slow
def test_interior_circle_is_round(camel):
    V, F, w = camel
    _, loop = w.disc(5)
    UV, info, m = _solve(V, F, [Constraint("circle", "eye", vertices=loop)])
    assert _res(info)["eye"].residual <= 1e-8
    assert m["flipped"] == 0


@pytest.mark.slow
def test_keep_shape_closed_loop(camel):
    V, F, w = camel
    _, loop = w.disc(5)
    UV, info, m = _solve(V, F, [Constraint("keep_shape", "s", vertices=np.r_[loop, loop[:1]])])
    assert _res(info)["s"].residual <= 1e-8
    assert m["flipped"] == 0


@pytest.mark.slow
def test_boundary_line_holds_without_collapse(camel):
    # The paper (4.3) reports degenerate results for partially constrained boundaries. With
    # pins on the boundary, measured on camelhead: a straight boundary chain of 40 edges and
    # one of half the boundary hold to 1e-14 without collapse (conformal mean 1.089 and 1.085
    # against 1.074 unconstrained); each folds 1 triangle at a chain end, which the report
    # says ("degenerate layout: 1 flipped triangles"): regression bounds below.
    V, F, w = camel
    bl = w.geom.boundary_loops[0]
    for k, flips in ((40, 1), (len(bl) // 2, 1)):
        UV, info, m = _solve(V, F, [Constraint("line", "edge", vertices=bl[:k])])
        assert _res(info)["edge"].residual <= 1e-8
        assert not any("shrink" in s for s in info.warnings)
        assert m["flipped"] <= flips
        assert (m["flipped"] > 0) == any("flipped" in s for s in info.warnings)
        assert m["conformal_mean"] < 1.1


def test_line_and_circle_on_one_chain_contradict(camel):
    V, F, w = camel
    _, loop = w.disc(5)
    cons = [Constraint("circle", "ring", vertices=loop),
            Constraint("line", "flat", vertices=loop[:6])]
    with pytest.raises(ConstraintError) as err:
        solve_island("LSCM", V, F, constraints=cons)
    assert set(err.value.names) == {"ring", "flat"}
    assert "'ring'" in str(err.value) and "'flat'" in str(err.value)


def test_angles_that_cannot_close_contradict(camel):
    V, F, w = camel
    lines = [w.chord(18, turn=t) for t in (0.0, 0.3, 0.6)]
    cons = [Constraint("line", n, vertices=p[2:12]) for n, p in zip("abc", lines)]
    cons += [Constraint("angle", "ab", a="a", b="b", degrees=60),
             Constraint("angle", "bc", a="b", b="c", degrees=60),
             Constraint("angle", "ac", a="a", b="c", degrees=90)]
    with pytest.raises(ConstraintError) as err:
        solve_island("LSCM", V, F, constraints=cons)
    assert {"ab", "bc", "ac"} <= set(err.value.names)


@pytest.mark.slow
def test_soft_line_is_between_free_and_hard(camel):
    V, F, w = camel
    path = w.chord(18)
    free = _solve(V, F, [Constraint("line", "s", vertices=path, hard=False, weight=0.0)])
    soft = _solve(V, F, [Constraint("line", "s", vertices=path, hard=False, weight=1.0)])
    r0, r1 = _res(free[1])["s"].residual, _res(soft[1])["s"].residual
    assert r1 < r0
    assert not _res(soft[1])["s"].satisfied or r1 <= 1e-6


@pytest.mark.slow
def test_exact_mode_and_direction_lock(camel):
    V, F, w = camel
    path = w.chord(18)
    UV, info, _ = _solve(V, F, [Constraint("line", "u", vertices=path, mode="exact",
                                           direction="V")])
    assert any("exact" in s and "not supported" in s for s in info.warnings)
    r = _res(info)["u"]
    assert r.residual <= 1e-8
    d = UV[path[-1]] - UV[path[0]]
    assert abs(d[0]) <= 1e-8 * abs(d[1])
    # the lock is an exact row, so it holds with two user pins fixing the rotation too
    bl = w.geom.boundary_loops[0]
    UV, info = solve_island("LSCM", V, F, b=[bl[0], bl[len(bl) // 2]], bc=[[0, 0], [1, 0.3]],
                            constraints=[Constraint("line", "u", vertices=path, direction="V")])
    d = UV[path[-1]] - UV[path[0]]
    assert abs(d[0]) <= 1e-8 * abs(d[1])
    np.testing.assert_array_equal(UV[[bl[0], bl[len(bl) // 2]]], [[0, 0], [1, 0.3]])


def _dome(n=12):
    """A doubly curved square patch: a jittered grid lifted onto a dome (not developable)."""
    from meshgen import grid
    V, F = grid(n, n, jitter=0.3, seed=5)
    V[:, 2] = 0.4 * np.sin(np.pi * V[:, 0]) * np.sin(np.pi * V[:, 1])
    return V, F, n


def _sides(n):
    """The grid's boundary as four chains bottom, right, top, left (counter-clockwise)."""
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    return [idx[0, :], idx[:, -1], idx[-1, ::-1], idx[::-1, 0]]


@pytest.mark.parametrize("axis_aligned", [False, True])
def test_rectangle_on_the_boundary(axis_aligned):
    V, F, n = _dome()
    sides = _sides(n)
    cons = [Constraint("rectangle", "rect", sides=sides, axis_aligned=axis_aligned)]
    UV, info, m = _solve(V, F, cons)
    assert _res(info)["rect"].residual <= 1e-8
    assert m["flipped"] == 0
    corners = UV[[s[0] for s in sides]]
    e = np.roll(corners, -1, axis=0) - corners
    # right angles at the corners, opposite sides parallel and equally long
    assert np.abs((e * np.roll(e, -1, axis=0)).sum(axis=1)).max() <= 1e-8 * np.abs(e).max() ** 2
    np.testing.assert_allclose(np.linalg.norm(e[:2], axis=1), np.linalg.norm(e[2:], axis=1),
                               rtol=1e-8)
    if axis_aligned:
        assert min(abs(e[0, 0]), abs(e[0, 1])) <= 1e-8 * np.abs(e[0]).max()


def test_pin_constraints_are_exact_and_conflicting_pins_are_named():
    V, F, n = _dome()
    cons = [Constraint("pin", "p0", vertex=0, uv=(0.1, 0.2)),
            Constraint("pin", "p1", vertex=n, uv=(0.9, 0.25))]
    UV, info, m = _solve(V, F, cons)
    np.testing.assert_array_equal(UV[[0, n]], [[0.1, 0.2], [0.9, 0.25]])
    assert m["flipped"] == 0
    with pytest.raises(ConstraintError, match="pinned twice"):
        solve_island("LSCM", V, F, b=[0], bc=[[0.5, 0.5]], constraints=cons)


# ------------------------------------------------------------------ reweighting rounds
def _objectives(monkeypatch):
    """The objectives `lscm._reweighted` saw (plain solve first, then one per round)."""
    import constrained_unwrap.solvers.lscm as lscm_module
    seen = []
    original = lscm_module._reweighted

    def spy(*args, **kwargs):
        z, warnings, objectives = original(*args, **kwargs)
        seen.append((objectives, z))
        return z, warnings, objectives
    monkeypatch.setattr(lscm_module, "_reweighted", spy)
    return seen


def _weight_changes(monkeypatch):
    """The `lscm._weights_change` values the rounds computed (one before each round
    after the first)."""
    import constrained_unwrap.solvers.lscm as lscm_module
    seen = []
    original = lscm_module._weights_change

    def spy(*args):
        seen.append(original(*args))
        return seen[-1]
    monkeypatch.setattr(lscm_module, "_weights_change", spy)
    return seen


@pytest.mark.parametrize("rounds", [1, 6])
def test_reweighting_stops_after_the_round_that_stops_falling(monkeypatch, camel, rounds):
    """Every round run but the last lowered the best objective by more than
    REWEIGHT_MIN_FALL of it and (from the second) had weights at least REWEIGHT_MIN_CHANGE
    from the last round's; the last one did not fall so, or it was the last allowed, or the
    next round's weights were within REWEIGHT_MIN_CHANGE; the round kept is the best one
    (the final layout's objective is the minimum, to rounding)."""
    from constrained_unwrap.solvers.lscm import (REWEIGHT_MIN_CHANGE, REWEIGHT_MIN_FALL,
                                                  conformal_objective)
    from constrained_unwrap.solvers.mesh import MeshGeometry
    V, F, w = camel
    seen = _objectives(monkeypatch)
    changes = _weight_changes(monkeypatch)
    UV, info, _ = _solve(V, F, [Constraint("line", "spine", vertices=w.chord(18))],
                         reweight_iterations=rounds)
    (objectives, z), = seen
    assert info.reweight_rounds == len(objectives) - 1 >= 1
    best = [min(objectives[:k + 1]) for k in range(len(objectives))]
    for k in range(1, len(objectives) - 1):
        assert objectives[k] < best[k - 1] * (1 - REWEIGHT_MIN_FALL), objectives
    last = len(objectives) - 1
    ran = changes[:last - 1]            # the changes before rounds 2 .. last
    assert all(c >= REWEIGHT_MIN_CHANGE for c in ran), changes
    skipped = len(changes) == last and changes[-1] < REWEIGHT_MIN_CHANGE
    assert last == rounds or skipped or \
        objectives[last] >= best[last - 1] * (1 - REWEIGHT_MIN_FALL)
    q = conformal_objective(MeshGeometry(V, F), UV[:, 0] + 1j * UV[:, 1], len(F))
    assert abs(q - min(objectives)) <= 1e-9 * min(objectives), (q, objectives)


def test_a_round_with_nearly_the_last_weights_would_not_have_paid(monkeypatch, camel):
    """Camelhead with one line: the second round's weights are within
    REWEIGHT_MIN_CHANGE of the first's (measured 0.011), so it is not run; run anyway
    (the rule off) it does not lower the objective by REWEIGHT_MIN_FALL, so the rounds
    keep the same layout either way."""
    import constrained_unwrap.solvers.lscm as lscm_module
    from constrained_unwrap.solvers.lscm import REWEIGHT_MIN_FALL
    V, F, w = camel
    cons = [Constraint("line", "spine", vertices=w.chord(18))]
    seen = _objectives(monkeypatch)
    changes = _weight_changes(monkeypatch)
    UV, info, _ = _solve(V, F, cons)
    assert changes[-1] < lscm_module.REWEIGHT_MIN_CHANGE
    monkeypatch.setattr(lscm_module, "REWEIGHT_MIN_CHANGE", 0.0)
    UV_all, info_all, _ = _solve(V, F, cons)
    (short, _), (full, _) = seen
    assert len(full) > len(short) and full[:len(short)] == pytest.approx(short, rel=1e-12)
    assert min(full[len(short):]) >= min(short) * (1 - REWEIGHT_MIN_FALL), (short, full)
    if min(full) == min(short):
        assert np.abs(UV_all - UV).max() <= 1e-9 * np.ptp(UV)


def test_a_constrained_solve_analyses_each_pattern_once(cholmod_calls, camel):
    """CHOLMOD calls of one constrained LSCM solve with a hard and a soft line: the pins
    factor nothing (shortest paths), H_ff and H_ff + soft penalties are each analysed once
    (two symbolic analyses), and every solve factors both numerically once: the plain
    constrained solve and each reweighting round run."""
    from constrained_unwrap.solvers import linalg
    V, F, w = camel
    calls = cholmod_calls
    cons = [Constraint("line", "hard", vertices=w.chord(10)),
            Constraint("line", "soft", vertices=w.chord(8, 0.3), hard=False, weight=1.0)]
    with linalg.use_backend("cholmod"):
        UV, info, _ = _solve(V, F, cons)
    assert info.backend == "cholmod"
    assert calls["symbolic"] == 2, calls
    assert calls["numeric"] == 2 * (1 + info.reweight_rounds), (calls, info.reweight_rounds)
