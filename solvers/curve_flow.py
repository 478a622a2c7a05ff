"""Isometric discrete curvature flow of polylines (paper ch. 7.1, after Crane et al. 2013).

Representation. A polyline is its edge lengths l_i and turning angles phi_i (the signed angle
from one edge to the next at vertex i, the integrated curvature: kappa_i = phi_i / m_i with
the dual length m_i = (l_{i-1} + l_i) / 2, ch. 7.1). The curve is rebuilt by integrating:
tangent angles theta_i = theta_0 + sum_{j <= i} phi_j, edge vectors l_i exp(i theta_i),
positions by cumulative sums. The flow changes only the angles, so every edge keeps its length
by construction (to rounding, ~1e-16 relative), as in Crane et al.'s curvature-space flow.

Energy and flow. E(phi) = 1/2 sum_i m_i (kappa_i - kappa*_i)^2 = 1/2 sum_i (phi_i - phi*_i)^2 / m_i
with the target curvature phi*:
- an open chain: phi* = 0, E is the discrete Willmore energy int kappa^2 ds of ch. 7.1 and its
  minimiser the straight line;
- a closed loop: phi* the turning angles of the cyclic polygon with the same edge lengths
  (`planar.cyclic_polygon`): the round shape. (The Willmore energy itself, with
  phi* = 0 and the closure constraints, is minimised by a round polygon only for equal edge
  lengths; with unequal lengths its minimiser is not inscribed in a circle, so we flow
  towards the unique inscribed one instead.)
The L2 gradient flow on curvature is d(phi - phi*)/dt = -(phi - phi*). Backward Euler with step
tau, phi <- phi* + (phi - phi*) / (1 + tau), is unconditionally stable: arbitrarily large steps
never develop kinks (the instability of position-based curve flows that ch. 7.1 warns about).

Constraints (closed loops). The rebuilt loop must close: total turning 2 pi (times the
orientation +-1) and sum_i l_i exp(i theta_i) = 0. Like Crane et al. we project the curvature
change onto the constraint set in the flow's own metric (min sum (phi - phi_pred)^2 / m_i),
but to convergence by Gauss-Newton (3 x 3 normal equations per iteration) rather than to first
order, so the loop closes exactly and lengths stay exact; no least-squares position fit that
would stretch edges. The cyclic polygon satisfies the constraints exactly, so the final step
needs no projection.

Steps. `steps=S` without `tau` takes the schedule tau_s = 1 / (S - s) (s = 1..S), whose
iterates are at phi0 + (s/S)(phi* - phi0) before projection: S gradual steps, the last one
(tau infinite) exactly at the target. With `tau` given, S steps of that size follow the flow
itself (the remaining curvature error shrinks by (1 + tau)^-S).

Every returned curve is aligned to the input by the continuous Procrustes fit of
`procrustes.align_curve` (the length-weighted centre of ch. 7.1).
"""
from __future__ import annotations

import numpy as np

from .errors import ConstraintError
from .procrustes import align_curve

# Gauss-Newton projection onto closed curves: stop when the closure gap is below this
# fraction of the curve length (a few ulps of the coordinates), give up after MAX_NEWTON.
CLOSURE_TOLERANCE = 1e-14
MAX_NEWTON = 50


def _as_complex(P) -> np.ndarray:
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2:
        raise ValueError(f"curve must have shape (k,2), got {P.shape}")
    if not np.isfinite(P).all():
        raise ConstraintError("curve has non-finite coordinates")
    return P[:, 0] + 1j * P[:, 1]


def turning_angles(P: np.ndarray, closed: bool = False, name: str = "curve"):
    """Intrinsic description of a polyline.

    Parameters
    ----------
    P : (k,2) float64 vertices in order (closed: first vertex not repeated)
    closed : whether the last vertex joins the first
    name : used in error messages

    Returns
    -------
    lengths : (e,) float64 edge lengths, e = k (closed) or k-1 (open)
    phi : (k,) turning angle at each vertex for a closed curve (phi_i between edge i-1 and
        edge i), (k-2,) at the interior vertices of an open one; radians in (-pi, pi]
    theta0 : direction of edge 0, radians

    Raises
    ------
    ConstraintError for a zero-length edge (its direction, hence the curvature, is undefined).
    """
    z = _as_complex(P)
    d = (np.roll(z, -1) - z) if closed else np.diff(z)
    lengths = np.abs(d)
    scale = max(lengths.max(initial=0.0), 1e-300)
    if (lengths <= 1e-14 * scale).any():
        raise ConstraintError(f"'{name}': {int((lengths <= 1e-14 * scale).sum())} edges have "
                              "zero length in UV: the curve's direction is undefined there",
                              [name])
    u = d / lengths
    phi = np.angle(u / np.roll(u, 1)) if closed else np.angle(u[1:] / u[:-1])
    return lengths, phi, float(np.angle(u[0]))


def rebuild(lengths: np.ndarray, phi: np.ndarray, closed: bool = False,
            theta0: float = 0.0) -> np.ndarray:
    """(k,2) positions from edge lengths and turning angles (inverse of `turning_angles`),
    vertex 0 at the origin, edge 0 along theta0. A closed curve's phi[0] (at vertex 0) does
    not enter: the last edge is whatever closes the loop."""
    theta = theta0 + np.concatenate([[0.0], np.cumsum(phi[1:] if closed else phi)])
    d = lengths * np.exp(1j * theta)
    z = np.concatenate([[0.0], np.cumsum(d[:-1] if closed else d)])
    return np.column_stack([z.real, z.imag])


def dual_lengths(lengths: np.ndarray, closed: bool) -> np.ndarray:
    """(k,) (closed) or (k-2,) (open) dual lengths (l_{i-1} + l_i) / 2 of the vertices that
    carry a turning angle."""
    if closed:
        return (np.roll(lengths, 1) + lengths) / 2
    return (lengths[:-1] + lengths[1:]) / 2


def target_turning(lengths: np.ndarray, closed: bool, orientation: int = 1,
                   name: str = "curve") -> np.ndarray:
    """Target turning angles phi*: 0 for an open chain; for a closed loop those of the cyclic
    polygon with these edge lengths, turning left (orientation +1) or right (-1).

    Raises
    ------
    ConstraintError for a loop that has no inscribed polygon with these edge lengths: fewer
    than 3 edges, or the longest edge at least half the loop's length (it cannot be reached
    isometrically).
    """
    if not closed:
        return np.zeros(max(len(lengths) - 1, 0))
    from .planar import cyclic_polygon
    if len(lengths) < 3:
        raise ConstraintError(f"circle '{name}' has {len(lengths)} edges; a loop needs at "
                              "least 3", [name])
    if lengths.max() >= lengths.sum() - lengths.max():
        raise ConstraintError(
            f"circle '{name}' cannot be made round keeping its edge lengths: its longest "
            f"edge ({lengths.max():.4g}) is at least half the loop's length "
            f"({lengths.sum():.4g}); subdivide that edge", [name])
    alpha, _, _ = cyclic_polygon(lengths)
    # turning at vertex i (between edge i-1 and edge i): half the two central angles
    return orientation * (np.roll(alpha, 1) + alpha) / 2


def _closure(lengths, phi, orientation):
    """Constraint values (3,) and Jacobian (3,k) of a closed curve's turning angles:
    [sum phi - 2 pi o, Re, Im of sum_i l_i exp(i theta_i)], theta_0 = 0."""
    theta = np.concatenate([[0.0], np.cumsum(phi[1:])])
    d = lengths * np.exp(1j * theta)
    g = np.array([phi.sum() - 2 * np.pi * orientation, d.sum().real, d.sum().imag])
    # d/dphi_j of sum_i d_i = i sum_{i >= j} d_i for j >= 1 (phi_0 does not enter)
    tail = 1j * np.cumsum(d[::-1])[::-1]
    tail[0] = 0.0
    J = np.vstack([np.ones(len(phi)), tail.real, tail.imag])
    return g, J


def project_closed(lengths: np.ndarray, phi_pred: np.ndarray, phi_start: np.ndarray,
                   orientation: int, name: str = "curve") -> np.ndarray:
    """Closest closed curve to phi_pred in the flow metric sum (phi - phi_pred)^2 / m_i.

    Gauss-Newton (SQP) from phi_start (a closed curve, so the iteration starts feasible):
    phi <- phi_pred - M J^T (J M J^T)^{-1} (g(phi) + J (phi_pred - phi)), M = diag(m).

    Raises ConstraintError when it does not converge (a step too large to stay closed).
    """
    m = dual_lengths(lengths, True)
    L = lengths.sum()
    phi = np.array(phi_start, dtype=np.float64)
    for _ in range(MAX_NEWTON):
        g, J = _closure(lengths, phi, orientation)
        MJt = m[:, None] * J.T
        lam = np.linalg.solve(J @ MJt, g + J @ (phi_pred - phi))
        new = phi_pred - MJt @ lam
        step = np.abs(new - phi).max()
        phi = new
        g, _ = _closure(lengths, phi, orientation)
        if abs(g[0]) <= 1e-13 and np.hypot(g[1], g[2]) <= CLOSURE_TOLERANCE * L and \
                step <= 1e-12:
            return phi
    g, _ = _closure(lengths, phi, orientation)
    if abs(g[0]) <= 1e-12 and np.hypot(g[1], g[2]) <= 1e-12 * L and np.isfinite(phi).all():
        return phi
    raise ConstraintError(f"circle '{name}': the flow step could not be kept closed; use "
                          "fewer gradual steps", [name])


def signed_area(P: np.ndarray) -> float:
    """Signed area of a closed polygon (k,2) (positive counter-clockwise)."""
    x, y = np.asarray(P, dtype=np.float64).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def curve_flow(P: np.ndarray, closed: bool = False, steps: int = 1, tau: float | None = None,
               orientation: int | None = None, name: str = "curve") -> np.ndarray:
    """Flow a polyline isometrically towards straight (open) or round (closed).

    Parameters
    ----------
    P : (k,2) float64 vertices in order (closed: first vertex not repeated)
    closed : loop (flows to the cyclic polygon of its edge lengths) or open chain (to a line)
    steps : number of steps; without `tau` they are gradual and the last one reaches the
        target exactly (module docstring)
    tau : backward Euler step size of the flow; None for the gradual schedule
    orientation : +1 counter-clockwise, -1 clockwise target loop; default the sign of the
        loop's signed area
    name : constraint name for error messages

    Returns
    -------
    (steps, k, 2) float64: the curve after each step, each aligned to P by the continuous
    Procrustes fit (rigid, length-weighted centre). Every edge keeps its length.

    Raises
    ------
    ConstraintError for zero-length edges, a loop of fewer than 3 edges, a loop whose longest
    edge is at least half its length, a loop with no orientation (zero signed area and none
    given), or a step that cannot be kept closed.
    """
    if steps < 1:
        raise ValueError("steps must be at least 1")
    if tau is not None and not tau > 0:
        raise ValueError("tau must be positive")
    P = np.asarray(P, dtype=np.float64)
    if len(P) < (3 if closed else 2):
        raise ConstraintError(f"'{name}' has {len(P)} vertices; too few for a "
                              f"{'loop' if closed else 'chain'}", [name])
    lengths, phi0, theta0 = turning_angles(P, closed, name)
    if closed and orientation is None:
        a = signed_area(P)
        if a == 0:
            raise ConstraintError(f"circle '{name}' encloses no area in UV: its orientation "
                                  "is undefined", [name])
        orientation = 1 if a > 0 else -1
    target = target_turning(lengths, closed, orientation or 1, name)
    if closed and not np.isclose(phi0.sum(), 2 * np.pi * orientation, atol=1e-6):
        # the loop winds the other way or crosses itself: it is not a feasible start for the
        # projection, so go to the target directly (exact, closed by construction)
        feasible = None
    else:
        feasible = phi0
    out = np.empty((steps, len(P), 2))
    phi = phi0.copy()
    for s in range(1, steps + 1):
        last = tau is None and s == steps
        if last:
            phi = target.copy()
        else:
            t = tau if tau is not None else 1.0 / (steps - s)
            pred = target + (phi - target) / (1.0 + t)
            if closed:
                phi = project_closed(lengths, pred, feasible, orientation, name) \
                    if feasible is not None else target.copy()
                feasible = phi
            else:
                phi = pred
        Q = rebuild(lengths, phi, closed, theta0)
        out[s - 1] = align_curve(Q, P, closed)
    return out
