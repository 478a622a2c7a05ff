"""Isometric curvature flow (paper ch. 7.1, Crane et al. 2013) and Procrustes alignment."""
import numpy as np
import pytest

from constrained_unwrap.constraints.residuals import roundness, straightness
from constrained_unwrap.solvers.curve_flow import (curve_flow, rebuild, signed_area,
                                                    turning_angles)
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.procrustes import (align_curve, apply, curve_centre,
                                                   curve_mass, fit_shape, procrustes)


def wavy_chain(k=40, seed=0):
    """Open chain with irregular sampling and turning angles up to ~1 rad."""
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(0, 3, k))
    return np.column_stack([x, 0.5 * np.sin(3 * x) + 0.1 * rng.standard_normal(k)])


def blob(k=50, seed=1, clockwise=False):
    """Closed star-shaped, non-convex loop with irregular sampling."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2 * np.pi, k))
    r = 1 + 0.35 * np.sin(3 * t) + 0.1 * np.cos(7 * t)
    P = np.column_stack([r * np.cos(t), r * np.sin(t)])
    return P[::-1].copy() if clockwise else P


def z(P):
    return P[:, 0] + 1j * P[:, 1]


# ------------------------------------------------------------------------------ the flow
@pytest.mark.parametrize("steps,tau", [(1, None), (5, None), (8, 10.0)])
def test_open_flow_keeps_lengths_and_straightens(steps, tau):
    P = wavy_chain()
    l0, phi0, _ = turning_angles(P)
    assert np.abs(phi0).max() > 0.5
    out = curve_flow(P, closed=False, steps=steps, tau=tau)
    assert out.shape == (steps, len(P), 2)
    for Q in out:
        l, _, _ = turning_angles(Q)
        np.testing.assert_allclose(l, l0, rtol=0, atol=1e-9 * l0.max())
    _, phi, _ = turning_angles(out[-1])
    # the gradual schedule ends exactly on the target; the flow proper gets within
    # (1 + tau)^-steps = 11^-8 ~ 5e-9 of it relative to the initial angles
    assert np.abs(phi).max() <= 1e-6
    assert straightness(z(out[-1])) <= 1e-6


def test_flow_angles_decay_by_the_backward_euler_factor():
    P = wavy_chain()
    _, phi0, _ = turning_angles(P)
    out = curve_flow(P, steps=3, tau=2.0)
    for s, Q in enumerate(out, start=1):
        _, phi, _ = turning_angles(Q)
        np.testing.assert_allclose(phi, phi0 / 3.0 ** s, atol=1e-12)


@pytest.mark.parametrize("steps,tau", [(1, None), (4, None), (14, 3.0)])
def test_closed_flow_keeps_lengths_closes_and_rounds(steps, tau):
    P = blob()
    l0, phi0, _ = turning_angles(P, closed=True)
    assert roundness(z(P)) > 0.2
    out = curve_flow(P, closed=True, steps=steps, tau=tau)
    prev = np.inf
    for Q in out:
        # closed=True measures the closing edge too: the loop closes with its own length
        l, phi, _ = turning_angles(Q, closed=True)
        np.testing.assert_allclose(l, l0, rtol=0, atol=1e-9 * l0.max())
        assert abs(phi.sum() - 2 * np.pi) < 1e-9
        r = roundness(z(Q))
        assert r <= prev + 1e-12          # the flow rounds monotonically
        prev = r
    Q = out[-1]
    # equal radii about the circumcentre of three well-spread vertices
    a, b, c = z(Q)[[0, len(Q) // 3, 2 * len(Q) // 3]]
    centre = circumcentre(a, b, c)
    radii = np.abs(z(Q) - centre)
    assert np.ptp(radii) / radii.mean() <= 1e-6
    assert roundness(z(Q)) <= 1e-6


def circumcentre(a, b, c):
    d = 2 * np.imag(np.conj(b - a) * (c - a))
    return a + 1j * ((b - a) * abs(c - a) ** 2 - (c - a) * abs(b - a) ** 2) / d


def test_clockwise_loop_stays_clockwise():
    P = blob(clockwise=True)
    assert signed_area(P) < 0
    Q = curve_flow(P, closed=True, steps=2)
    assert signed_area(Q[0]) < 0 and signed_area(Q[1]) < 0
    assert roundness(z(Q[1])) <= 1e-6


def test_satisfied_curves_stay_put():
    t = np.linspace(0, 1, 12) ** 2                   # straight, uneven spacing
    P = np.column_stack([0.3 + 2 * t, -1 + t])
    np.testing.assert_allclose(curve_flow(P, steps=3)[-1], P, atol=1e-12)
    alpha = np.sort(np.random.default_rng(3).uniform(0, 2 * np.pi, 17))
    C = np.column_stack([2 + 0.7 * np.cos(alpha), 0.7 * np.sin(alpha)])   # inscribed
    np.testing.assert_allclose(curve_flow(C, closed=True)[-1], C, atol=1e-12)


def test_rebuild_inverts_turning_angles():
    for P, closed in [(wavy_chain(), False), (blob(), True)]:
        l, phi, theta0 = turning_angles(P, closed)
        np.testing.assert_allclose(rebuild(l, phi, closed, theta0) + P[0], P, atol=1e-12)


def test_unreachable_and_degenerate_curves_raise():
    # a loop whose longest edge is half its length has no round isometric shape
    with pytest.raises(ConstraintError, match="longest edge"):
        curve_flow(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), closed=True,
                   orientation=1, name="c")
    with pytest.raises(ConstraintError, match="longest edge"):
        curve_flow(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 1e-9]]), closed=True)
    # a thin loop just inside the bound is fine
    Q = curve_flow(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1e-3], [1.0, 1e-3]]), closed=True)
    assert np.isfinite(Q).all() and roundness(z(Q[-1])) <= 1e-6
    with pytest.raises(ConstraintError, match="zero length"):
        curve_flow(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 1.0]]))
    with pytest.raises(ConstraintError, match="too few"):
        curve_flow(np.array([[0.0, 0.0], [1.0, 0.0]]), closed=True, orientation=1)


# ------------------------------------------------------------------------------ Procrustes
def rotation(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def test_procrustes_recovers_rotation_translation_and_scale():
    rng = np.random.default_rng(5)
    P = rng.standard_normal((30, 2))
    R0, t0 = rotation(2.4), np.array([3.0, -1.5])
    for scale, s0 in [(False, 1.0), (True, 0.37)]:
        Q = s0 * P @ R0.T + t0
        for weights in [None, rng.uniform(0.1, 2, 30), curve_mass(P, closed=True)]:
            R, s, t = procrustes(P, Q, weights, scale=scale)
            np.testing.assert_allclose(R, R0, atol=1e-12)
            np.testing.assert_allclose(s, s0, atol=1e-12)
            np.testing.assert_allclose(t, t0, atol=1e-12)


def test_procrustes_never_reflects():
    P = np.random.default_rng(6).standard_normal((20, 2))
    R, _, _ = procrustes(P, P * [1, -1])
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def l_shape(dense=60):
    """Concave L: a short leg sampled by 2 vertices, a long leg by `dense`."""
    a = np.column_stack([np.zeros(2), [1.0, 0.0]])                      # (0,1) -> (0,0)
    b = np.column_stack([np.linspace(0, 3, dense)[1:], np.zeros(dense - 1)])
    return np.vstack([a, b])


def test_curve_centre_is_the_wire_centroid_of_a_concave_curve():
    P = l_shape()
    # legs of length 1 and 3 with midpoints (0, 0.5) and (1.5, 0)
    expected = (1 * np.array([0, 0.5]) + 3 * np.array([1.5, 0])) / 4
    np.testing.assert_allclose(curve_centre(P), expected, atol=1e-14)
    np.testing.assert_allclose(curve_mass(P).sum(axis=1).A1 @ P / 4, expected, atol=1e-14)
    # the vertex average is pulled towards the densely sampled leg
    assert np.linalg.norm(P.mean(axis=0) - expected) > 0.05
    # resampling does not move the wire centroid
    np.testing.assert_allclose(curve_centre(l_shape(7)), expected, atol=1e-14)


def test_curve_mass_is_the_l2_product_over_arc_length():
    P = wavy_chain(15)
    A = np.random.default_rng(7).standard_normal((15, 2))     # any piecewise-linear field
    quad = float(np.einsum("ij,ij->", A, curve_mass(P) @ A))
    l = np.linalg.norm(np.diff(P, axis=0), axis=1)
    mid = (A[:-1] + A[1:]) / 2
    # Simpson's rule is exact for the quadratic |a(s)|^2 on each edge
    simpson = (l / 6 * ((A[:-1] ** 2).sum(1) + 4 * (mid ** 2).sum(1) + (A[1:] ** 2).sum(1))).sum()
    assert quad == pytest.approx(simpson, rel=1e-13)


def test_align_curve_is_the_optimal_continuous_fit():
    P = l_shape(25)
    rng = np.random.default_rng(8)
    noisy = P @ rotation(0.8).T + [2, 1] + 0.05 * rng.standard_normal(P.shape)
    A = align_curve(noisy, P)
    M = curve_mass(P)
    cost = lambda X: float(np.einsum("ij,ij->", X - P, M @ (X - P)))
    best = cost(A)
    c = curve_centre(P)
    for da in (1e-4, -1e-4):
        assert cost((A - c) @ rotation(da).T + c) > best
    for dt in ([1e-4, 0], [0, -1e-4]):
        assert cost(A + dt) > best
    # exact data comes back exactly
    np.testing.assert_allclose(align_curve(P @ rotation(-1.1).T + [5, 5], P), P, atol=1e-12)


def test_fit_shape_recovers_a_planar_3d_shape_on_the_layout():
    rng = np.random.default_rng(9)
    S = rng.standard_normal((12, 2))
    # embed in a tilted plane, then lay it out rotated, scaled and moved
    frame = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    frame *= np.sign(np.linalg.det(frame))
    X = np.column_stack([S, np.zeros(12)]) @ frame.T + [1, 2, 3]
    up = frame[:, 2]
    UV = 0.5 * S @ rotation(1.3).T + [0.2, 0.4]
    np.testing.assert_allclose(fit_shape(X, UV, up=up), UV, atol=1e-12)
    exact = fit_shape(X, UV, up=up, scale=False)
    d = lambda Y: np.linalg.norm(Y[:, None] - Y[None], axis=2)
    np.testing.assert_allclose(d(exact), d(S), atol=1e-12)       # 3D size kept
    # seen from the other side the shape is mirrored: no rotation can fit it
    assert np.abs(fit_shape(X, UV, up=-up) - UV).max() > 0.1
    R, s, t = procrustes(S, UV, scale=True)
    np.testing.assert_allclose(apply(S, R, s, t), UV, atol=1e-12)
