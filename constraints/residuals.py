"""How well each high-level constraint holds on a UV layout, pure numpy.

Every residual is dimensionless (normalised by the constraint's size in UV) except angles,
which are in degrees:

- line: max distance to the fitted (total least squares) line / chain length; a line locked
  to a direction also counts its direction error in radians;
- circle: max |r - r_mean| / r_mean about the least-squares (Kasa) circle;
- angle: |angle between the two lines' fitted directions - target| in degrees (lines are
  undirected, so modulo 180);
- keep_shape: max distance between the chain and the best similarity image of its flat
  target (complex Procrustes, no reflection) / chain length;
- keep_region: max over its triangles of |dz/dw_bar| / |dz/dw|, the map from the flat target
  triangle to UV (0 for a similarity; the conformal part of the Jacobian);
- rectangle: the worst of its sides' straightness and its corners' errors in radians
  (relative and radian errors are comparable: both are distance per length);
- pin: distance to the pinned position / size of the island's UV bounding box.

`satisfied`: residual <= TOLERANCE (TOLERANCE_DEGREES for angles). Why 1e-6: a hard
constraint is met by a direct solve in double precision, measured at 1e-10 or below on the
shared meshes; a relative error of 1e-6 is a thousandth of a texel on a 1024 texture for a
chain spanning it, invisible, while any genuine failure (a soft constraint losing to the
energy, a degenerate solve) is orders of magnitude larger. 1e-4 degrees is the same bound
for an angle (1e-6 rad is 6e-5 degrees, rounded up).
"""
from __future__ import annotations

import numpy as np

from ..solvers.mesh import cross2
from ..solvers.planar import fitted_direction  # noqa: F401
from .model import Constraint, Residual
from .rectangle import is_multi_chain, side_paths

TOLERANCE = 1e-6
TOLERANCE_DEGREES = 1e-4


def _z(UV, idx) -> np.ndarray:
    P = UV[np.asarray(idx, dtype=np.int64)]
    return P[:, 0] + 1j * P[:, 1]


def _poly_length(z, closed=False) -> float:
    d = np.diff(np.concatenate([z, z[:1]]) if closed else z)
    return float(np.abs(d).sum())



def straightness(z: np.ndarray) -> float:
    """Max distance of the points to their fitted line / polyline length."""
    length = _poly_length(z)
    if length == 0:
        return float("inf")
    d = fitted_direction(z)
    dist = np.abs(np.imag(np.conj(d) * (z - z.mean())))
    return float(dist.max() / length)


def roundness(z: np.ndarray) -> float:
    """max |r - r_mean| / r_mean about the algebraic least-squares circle."""
    x, y = z.real, z.imag
    A = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    centre = sol[0] / 2 + 1j * sol[1] / 2
    r = np.abs(z - centre)
    rbar = r.mean()
    if not np.isfinite(rbar) or rbar == 0:
        return float("inf")
    return float(np.abs(r - rbar).max() / rbar)


def _undirected_angle_error(actual: float, target: float) -> float:
    """|actual - target| modulo pi, in [0, pi/2] (radians)."""
    e = (actual - target) % np.pi
    return float(min(e, np.pi - e))


def procrustes(z: np.ndarray, target: np.ndarray) -> float:
    """Max distance of z to the best similarity image a*target + b / chain length of z."""
    zc, tc = z - z.mean(), target - target.mean()
    a = np.vdot(tc, zc) / np.vdot(tc, tc).real
    length = _poly_length(z)
    if length == 0:
        return float("inf")
    return float(np.abs(zc - a * tc).max() / length)


def region_deviation(UV, F, faces, targets) -> float:
    """max over faces of |dz/dw_bar| / |dz/dw| for the map from the target triangles to UV."""
    Z = _z(UV, np.asarray(F)[faces].ravel()).reshape(-1, 3)
    W = targets[:, :, 0] + 1j * targets[:, :, 1]
    e = np.roll(W, -2, axis=1) - np.roll(W, -1, axis=1)       # e_k = w_{k+2} - w_{k+1}
    # (i / 4A) sum z_k e_k is dz/dw_bar; with conj(e) it is dz/dw (up to the same factor)
    dbar = np.abs(np.sum(Z * e, axis=1))
    d = np.abs(np.sum(Z * np.conj(e), axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d > 0, dbar / d, np.inf)
    return float(ratio.max())


def target_length(V, c: Constraint, reduction) -> float:
    """Length the chain of an exact constraint must have in UV: its 3D length (line,
    circle), its projected length (keep_shape) or the target perimeter (rectangle), times
    the constraint's `scale`."""
    from .reduce import rectangle_size
    if c.type == "keep_shape":
        q = reduction.targets[c.name]
        v = np.asarray(c.vertices)
        closed = len(v) > 2 and v[0] == v[-1]
        return c.scale * _poly_length(q, closed)
    if c.type == "rectangle":
        w, h = rectangle_size(V, c)
        return c.scale * 2 * (w + h)
    P = V[np.asarray(c.vertices, dtype=np.int64)]
    closed = c.type == "circle"
    D = np.diff(np.vstack([P, P[:1]]) if closed else P, axis=0)
    return c.scale * float(np.linalg.norm(D, axis=1).sum())


def _uv_length(UV, c: Constraint) -> float:
    if c.type == "rectangle":
        return float(sum(_poly_length(_z(UV, s)) for s in c.sides))
    v = np.asarray(c.vertices)
    closed = c.type == "circle"
    if c.type == "keep_shape" and len(v) > 2 and v[0] == v[-1]:
        v, closed = v[:-1], True
    return _poly_length(_z(UV, v), closed)


def region_scale(UV, F, V, c: Constraint, reduction) -> float:
    """sqrt(UV area / target area) of a kept region (1 when its size is exact)."""
    mine = [t for t in reduction.triangles if t.source == c.name]
    T = np.stack([t.target for t in mine])
    P = UV[F[np.array([t.face for t in mine])]]

    def area(X):
        return np.abs(cross2(X[:, 1] - X[:, 0], X[:, 2] - X[:, 0])).sum() / 2
    return float(np.sqrt(area(P) / area(T)))


def constraint_residuals(UV: np.ndarray, F: np.ndarray, constraints: list[Constraint],
                         reduction, V=None) -> list[Residual]:
    """One Residual per high-level constraint of an island.

    Parameters
    ----------
    UV : (n,2) float64 the layout
    F : (m,3) int64 island triangles
    constraints : island-level constraints (as passed to the solver)
    reduction : the `constraints.reduce.Reduction` of those constraints (flat targets, locks)
    V : (n,3) float64 island vertices; when given, hard constraints in mode exact also count
        their relative length error |UV length / (scale * target length) - 1| (regions:
        the square root of the area ratio), noted as "scale"
    """
    UV = np.asarray(UV, dtype=np.float64)
    lines = {c.name: c for c in constraints if c.type == "line"}
    locks = {name: theta for name, _, _, theta in reduction.locks}
    out = []
    for c in constraints:
        note = ""
        if c.type == "line":
            z = _z(UV, c.vertices)
            r = straightness(z)
            if c.name in locks:
                err = _undirected_angle_error(np.angle(fitted_direction(z)), locks[c.name])
                note = f"direction error {np.degrees(err):.3g} deg"
                r = max(r, err)
        elif c.type == "circle":
            r = roundness(_z(UV, c.vertices))
        elif c.type == "angle":
            da = fitted_direction(_z(UV, lines[c.a].vertices))
            db = fitted_direction(_z(UV, lines[c.b].vertices))
            r = np.degrees(_undirected_angle_error(np.angle(db / da), np.radians(c.degrees)))
        elif c.type == "keep_shape":
            v = np.asarray(c.vertices)
            closed = len(v) > 2 and v[0] == v[-1]
            r = procrustes(_z(UV, v[:-1] if closed else v), reduction.targets[c.name])
        elif c.type == "keep_region":
            mine = [t for t in reduction.triangles if t.source == c.name]
            r = region_deviation(UV, F, np.array([t.face for t in mine]),
                                 np.stack([t.target for t in mine]))
        elif c.type == "rectangle":
            zs = [_z(UV, s) for s in side_paths(c)]
            dirs = [fitted_direction(z) for z in zs]
            corner = max(_undirected_angle_error(np.angle(dirs[(k + 1) % 4] / dirs[k]),
                                                 np.pi / 2) for k in range(4))
            r = max(max(straightness(z) for z in zs), corner)
            if c.name in locks:
                r = max(r, _undirected_angle_error(np.angle(dirs[0]), locks[c.name]))
        elif c.type == "pin":
            size = float(np.ptp(UV, axis=0).max()) or 1.0
            r = float(np.linalg.norm(UV[c.vertex] - np.asarray(c.uv)) / size)
        else:
            continue
        if V is not None and c.mode == "exact" and c.hard and c.type in (
                "line", "circle", "keep_shape", "rectangle", "keep_region") and not (
                c.type == "rectangle" and is_multi_chain(c)):    # a fixed frame: 3D size
            if c.type == "keep_region":
                ratio = region_scale(UV, F, V, c, reduction) / c.scale
            else:
                ratio = _uv_length(UV, c) / target_length(V, c, reduction)
            note = (note + "; " if note else "") + f"scale {ratio:.6g}"
            r = max(r, abs(ratio - 1))
        r = float(r) if np.isfinite(r) else float("inf")
        tol = TOLERANCE_DEGREES if c.type == "angle" else TOLERANCE
        out.append(Residual(c.name, c.type, r, bool(r <= tol), note))
    return out
