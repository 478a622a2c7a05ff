"""Tensor-product B-spline surfaces fitted to a parameterized patch (paper ch. 8.4), numpy/scipy.

The paper reduces the fitting of a trimmed free-form patch to regression once the patch has
a parameterization in a rectangle whose sides carry the labelled boundary (the rectangle
constraint, `constraints.rectangle.rectangle_frame`): the untrimmed 4-sided surface is the
image of that rectangle, the patch's free boundary its trim curve.

Surface: S(s, t) = sum_ij N_i(s) M_j(t) P_ij on [0,1]^2 (the rectangle normalised), clamped
uniform knots (the first and last knot repeated degree + 1 times), so that it is exactly a
NURBS surface with endpoint knots and unit weights (Blender's, IGES entity 128's).

Fit: least squares on the points at their parameters plus a thin-plate term,

    min_P  (1/m) sum_k |S(s_k, t_k) - X_k|^2 + lam * int_[0,1]^2 |S_ss|^2 + 2|S_st|^2 + |S_tt|^2,

with `lam` dimensionless (both terms are squared lengths). The smoothing keeps control
points sane where the trimmed-away corners have no data. Optional parameter correction:
each point's parameter moved to its foot point on the surface (Newton on |S - X|^2, clamped
to the rectangle), then refitted; the deviation is reported after each round.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import UnwrapError


class SurfaceFitError(UnwrapError):
    """A surface fit that cannot be made from its input (bad degree, grid, parameters)."""


# Default thin-plate weight. The energy is in squared lengths on the unit parameter square,
# so a strongly bent surface has a large one: on a random bicubic 6 x 5 net of size 3 x 2
# (tests/test_bspline.py) the fit's bias at the true grid is 4.6e-5 of the diagonal at 1e-8,
# 4.4e-4 at 1e-7 and 3.8e-3 at 1e-6; 1e-8 stays well below the default tolerance while still
# making the system definite where a trimmed corner has no data.
DEFAULT_SMOOTHING = 1e-8
DEFAULT_TOLERANCE = 1e-3          # of the bounding-box diagonal
DEFAULT_DEGREE = 3


# ------------------------------------------------------------------------ 1D B-splines
def clamped_knots(n: int, degree: int) -> np.ndarray:
    """(n + degree + 1,) clamped uniform knots on [0, 1] for n control points."""
    inner = np.linspace(0.0, 1.0, n - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def _span(x: np.ndarray, knots: np.ndarray, degree: int) -> np.ndarray:
    """Index i of the knot span [t_i, t_i+1) holding each x (the last span holds x = 1)."""
    n = len(knots) - degree - 1
    i = np.searchsorted(knots, x, side="right") - 1
    return np.clip(i, degree, n - 1)


def basis(x, knots: np.ndarray, degree: int, derivative: int = 0):
    """Values (or a derivative) of the degree + 1 non-zero basis functions at each x.

    Cox-de Boor recursion (The NURBS Book, A2.2), vectorised over the points; derivatives by
    N'_{i,p} = p N_{i,p-1} / (t_{i+p} - t_i) - p N_{i+1,p-1} / (t_{i+p+1} - t_{i+1}).

    Parameters
    ----------
    x : (m,) float64 in [0, 1]
    knots : clamped knots; degree : int >= 1; derivative : 0, 1 or 2

    Returns
    -------
    first : (m,) int the index of the first non-zero function at each x
    values : (m, degree + 1) float64
    """
    x = np.clip(np.asarray(x, dtype=np.float64), knots[0], knots[-1])
    i = _span(x, knots, degree)
    p = degree - derivative
    N = np.ones((len(x), 1))
    for q in range(1, p + 1):          # order-q functions i-q .. i
        new = np.zeros((len(x), q + 1))
        for r in range(q):
            j = i - q + 1 + r
            lo, hi = knots[j], knots[j + q]
            a = np.where(hi > lo, (x - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0)
            new[:, r] += (1.0 - a) * N[:, r]      # N_{j,q-1} feeds N_{j-1,q} and N_{j,q}
            new[:, r + 1] += a * N[:, r]
        N = new
    for q in range(p + 1, degree + 1):  # raise to degree by the derivative formula
        new = np.zeros((len(x), q + 1))
        for r in range(q):
            j = i - q + 1 + r
            d = knots[j + q] - knots[j]
            c = np.where(d > 0, q / np.where(d > 0, d, 1.0), 0.0)
            new[:, r] -= c * N[:, r]
            new[:, r + 1] += c * N[:, r]
        N = new
    return i - degree, N


def basis_matrix(x, knots: np.ndarray, degree: int, derivative: int = 0) -> sp.csr_matrix:
    """(m, n) sparse matrix of the n basis functions (or a derivative) at the points x."""
    first, N = basis(x, knots, degree, derivative)
    n = len(knots) - degree - 1
    rows = np.repeat(np.arange(len(first)), degree + 1)
    cols = (first[:, None] + np.arange(degree + 1)).ravel()
    return sp.csr_matrix((N.ravel(), (rows, cols)), shape=(len(first), n))


def gram(knots: np.ndarray, degree: int, derivative: int) -> np.ndarray:
    """(n, n) Gram matrix int_0^1 N_i^(d) N_j^(d) dx, exact by Gauss-Legendre per knot span."""
    g, w = np.polynomial.legendre.leggauss(degree + 1)
    spans = np.unique(knots)
    a, b = spans[:-1], spans[1:]
    x = ((b - a)[:, None] * (g + 1) / 2 + a[:, None]).ravel()
    wx = ((b - a)[:, None] * w / 2).ravel()
    B = basis_matrix(x, knots, degree, derivative)
    return (B.T @ sp.diags(wx) @ B).toarray()


# ------------------------------------------------------------------------ surfaces
@dataclass
class BSplineSurface:
    """control : (nu, nv, 3) control points P_ij; knots_u, knots_v clamped on [0, 1]."""
    control: np.ndarray
    knots_u: np.ndarray
    knots_v: np.ndarray
    degree: int

    @property
    def grid(self) -> tuple[int, int]:
        return self.control.shape[0], self.control.shape[1]

    def evaluate(self, s, t, du: int = 0, dv: int = 0) -> np.ndarray:
        """(m, 3) S (or a partial derivative) at parameters s, t in [0, 1]."""
        Bu = basis_matrix(s, self.knots_u, self.degree, du)
        Bv = basis_matrix(t, self.knots_v, self.degree, dv)
        nu, nv = self.grid
        out = np.empty((len(np.atleast_1d(s)), 3))
        P = self.control.reshape(nu, nv * 3)
        tmp = (Bu @ P).reshape(-1, nv, 3)             # (m, nv, 3) rows along v
        Bv = Bv.toarray()
        for c in range(3):
            out[:, c] = np.einsum("mj,mj->m", tmp[:, :, c], Bv)
        return out


def _design(s, t, ku, kv, degree) -> sp.csr_matrix:
    """(m, nu * nv) rows N_i(s_k) M_j(t_k), column i * nv + j."""
    fu, Nu = basis(s, ku, degree)
    fv, Nv = basis(t, kv, degree)
    nu, nv = len(ku) - degree - 1, len(kv) - degree - 1
    p1 = degree + 1
    cols = ((fu[:, None] + np.arange(p1))[:, :, None] * nv
            + (fv[:, None] + np.arange(p1))[:, None, :])
    vals = Nu[:, :, None] * Nv[:, None, :]
    rows = np.repeat(np.arange(len(fu)), p1 * p1)
    return sp.csr_matrix((vals.ravel(), (rows, cols.ravel())), shape=(len(fu), nu * nv))


def thin_plate(ku, kv, degree) -> sp.csr_matrix:
    """(nu nv, nu nv) matrix E with P^T E P = int |S_ss|^2 + 2|S_st|^2 + |S_tt|^2 on [0,1]^2
    (per coordinate), from the 1D Gram matrices G_d = int N^(d) N^(d)."""
    G = [sp.csr_matrix(gram(ku, degree, d)) for d in range(3)]      # banded: sparse kron
    H = [sp.csr_matrix(gram(kv, degree, d)) for d in range(3)]
    return sp.csr_matrix(sp.kron(G[2], H[0]) + 2 * sp.kron(G[1], H[1]) + sp.kron(G[0], H[2]))


def max_grid(st: np.ndarray) -> tuple[int, int, int]:
    """(max nu, max nv, max nu * nv) the data supports: at most as many control points in a
    direction as distinct parameter values along it (Schoenberg-Whitney in 1D), and at most
    as many control points as data points."""
    du = len(np.unique(np.round(st[:, 0], 12)))
    dv = len(np.unique(np.round(st[:, 1], 12)))
    return du, dv, len(st)


def check_grid(grid, st, degree: int) -> tuple[int, int]:
    """The (nu, nv) grid, checked against the degree and the data (`max_grid`)."""
    nu, nv = (int(g) for g in grid)
    if min(nu, nv) < degree + 1:
        raise SurfaceFitError(f"control grid {nu} x {nv}: degree {degree} needs at least "
                              f"{degree + 1} control points in each direction")
    mu, mv, mm = max_grid(st)
    if nu > mu or nv > mv or nu * nv > mm:
        raise SurfaceFitError(
            f"control grid {nu} x {nv} is larger than the data supports: at most {mu} in U, "
            f"{mv} in V (distinct parameter values) and {mm} control points in all (one per "
            "vertex); choose a smaller grid or let it be chosen from the tolerance")
    return nu, nv


def least_squares(X, st, grid, degree: int, smoothing: float) -> BSplineSurface:
    """The surface of `grid` control points minimising the fit energy (module doc).

    X : (m, 3) points; st : (m, 2) their parameters in [0, 1]^2
    """
    nu, nv = grid
    ku, kv = clamped_knots(nu, degree), clamped_knots(nv, degree)
    A = _design(st[:, 0], st[:, 1], ku, kv, degree)
    m = len(X)
    M = (A.T @ A) / m + smoothing * thin_plate(ku, kv, degree)
    # a tiny Tikhonov share keeps the system definite when smoothing = 0 and a control point
    # has no data (its value then does not change the fit)
    M = M + sp.identity(M.shape[0]) * (1e-12 * M.diagonal().max())
    P = spla.spsolve(M.tocsc(), (A.T @ X) / m)
    return BSplineSurface(np.asarray(P).reshape(nu, nv, 3), ku, kv, degree)


def project(surface: BSplineSurface, X, st, iterations: int = 8) -> np.ndarray:
    """(m, 2) foot-point parameters: Newton on |S(s,t) - X|^2 from `st`, clamped to [0,1]^2
    (Gauss-Newton steps, each accepted only where it lowers the distance: never worse, never
    NaN on a surface that folds)."""
    st = np.array(st, dtype=np.float64)
    d = np.linalg.norm(surface.evaluate(st[:, 0], st[:, 1]) - X, axis=1)
    for _ in range(iterations):
        S = surface.evaluate(st[:, 0], st[:, 1])
        Su = surface.evaluate(st[:, 0], st[:, 1], du=1)
        Sv = surface.evaluate(st[:, 0], st[:, 1], dv=1)
        r = X - S
        a, b, c = (Su * Su).sum(1), (Su * Sv).sum(1), (Sv * Sv).sum(1)
        gu, gv = (Su * r).sum(1), (Sv * r).sum(1)
        det = a * c - b * b
        ok = det > 1e-14 * np.maximum(a * c, 1e-300)
        det = np.where(ok, det, 1.0)
        step = np.column_stack([(c * gu - b * gv) / det, (a * gv - b * gu) / det])
        trial = np.clip(st + np.where(ok[:, None], step, 0.0), 0.0, 1.0)
        dn = np.linalg.norm(surface.evaluate(trial[:, 0], trial[:, 1]) - X, axis=1)
        better = np.isfinite(dn) & (dn < d)
        st[better], d[better] = trial[better], dn[better]
    return st


@dataclass
class SurfaceFit:
    """The fitted surface and how well it fits.

    surface : BSplineSurface; st : (m, 2) final parameters of the points in [0, 1]^2
    deviation : (m,) |S(st_k) - X_k|; rms, max : of deviation; diagonal : of the points'
    bounding box; rounds : (rms, max) after the first fit and after each correction round;
    status : "ok", or "degraded" when the tolerance was not reached; notes : why
    """
    surface: BSplineSurface
    st: np.ndarray
    deviation: np.ndarray
    rms: float
    max: float
    diagonal: float
    smoothing: float
    rounds: list = field(default_factory=list)
    status: str = "ok"
    notes: list = field(default_factory=list)


def _deviation(surface, X, st) -> np.ndarray:
    return np.linalg.norm(surface.evaluate(st[:, 0], st[:, 1]) - X, axis=1)


def _auto_grid(X, st, degree, smoothing, target, aspect):
    """Grow the grid (nu : nv ~ aspect) from the smallest the degree allows until the max
    deviation reaches `target` or the data's limit; returns (surface, reached)."""
    mu, mv, mm = max_grid(st)
    k = degree + 1
    surf = None
    while True:
        nu = min(mu, max(degree + 1, int(round(k * np.sqrt(aspect)))))
        nv = min(mv, max(degree + 1, int(round(k / np.sqrt(aspect)))))
        if nu * nv > mm or (surf is not None and (nu, nv) == surf.grid):
            return surf, False
        surf = least_squares(X, st, (nu, nv), degree, smoothing)
        if _deviation(surf, X, st).max() <= target:
            return surf, True
        k += max(1, k // 4)


def fit_surface(X, uv, domain, degree: int = DEFAULT_DEGREE, grid=None,
                smoothing: float = DEFAULT_SMOOTHING, tolerance: float = DEFAULT_TOLERANCE,
                corrections: int = 0) -> SurfaceFit:
    """Fit a clamped B-spline surface to points at their parameters in a rectangle.

    Parameters
    ----------
    X : (m, 3) float64 the patch's vertices
    uv : (m, 2) float64 their parameters in the rectangle [0, W] x [0, H] (the ARAP layout
        with the rectangle constraint, ch. 8.4)
    domain : (W, H) the rectangle
    degree : >= 1 (3: bicubic)
    grid : (nu, nv) control points, or None: the smallest grid (nu : nv ~ W : H) whose max
        deviation is <= tolerance * diagonal
    smoothing : thin-plate weight >= 0 (module doc)
    tolerance : relative to the bounding-box diagonal of X
    corrections : parameter correction rounds (foot points, then refit)

    Raises SurfaceFitError for degree < 1, a grid too small for the degree or larger than the
    data supports (the message gives the maximum), parameters outside the rectangle or not
    finite, fewer than 4 points.
    """
    X = np.asarray(X, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64)
    if not (isinstance(degree, (int, np.integer)) and degree >= 1):
        raise SurfaceFitError(f"degree must be an integer >= 1, got {degree!r}")
    if X.ndim != 2 or X.shape[1] != 3 or uv.shape != (len(X), 2) or len(X) < 4:
        raise SurfaceFitError(f"need (m, 3) points and (m, 2) parameters with m >= 4, got "
                              f"{X.shape} and {uv.shape}")
    W, H = map(float, domain)
    if not (np.isfinite(X).all() and np.isfinite(uv).all() and W > 0 and H > 0):
        raise SurfaceFitError("points, parameters and the rectangle must be finite (and the "
                              "rectangle of positive size)")
    slack = 1e-9 * max(W, H)
    if (uv < -slack).any() or (uv[:, 0] > W + slack).any() or (uv[:, 1] > H + slack).any():
        raise SurfaceFitError(f"{int(((uv < -slack) | (uv > [W + slack, H + slack])).any(1).sum())}"
                              f" parameters lie outside the rectangle [0, {W:.6g}] x "
                              f"[0, {H:.6g}]; the boundary must stay inside it")
    if not (np.isfinite(smoothing) and smoothing >= 0):
        raise SurfaceFitError(f"smoothing must be a finite number >= 0, got {smoothing!r}")
    st = np.clip(uv / [W, H], 0.0, 1.0)
    diagonal = float(np.linalg.norm(np.ptp(X, axis=0)))
    target = tolerance * diagonal
    notes, reached = [], True
    if grid is None:
        surf, reached = _auto_grid(X, st, degree, smoothing, target, W / H)
        if not reached:
            notes.append(f"tolerance {tolerance:g} of the diagonal not reached with the "
                         f"largest grid the data supports, {surf.grid[0]} x {surf.grid[1]}")
    else:
        surf = least_squares(X, st, check_grid(grid, st, degree), degree, smoothing)
    d = _deviation(surf, X, st)
    rounds = [(float(np.sqrt(np.mean(d ** 2))), float(d.max()))]
    for _ in range(int(corrections)):
        st = project(surf, X, st)
        surf = least_squares(X, st, surf.grid, degree, smoothing)
        d = _deviation(surf, X, st)
        rounds.append((float(np.sqrt(np.mean(d ** 2))), float(d.max())))
    status = "ok" if d.max() <= target and reached else "degraded"
    if status == "degraded" and reached:
        notes.append(f"max deviation {d.max() / diagonal:.3g} of the diagonal is above the "
                     f"tolerance {tolerance:g}")
    return SurfaceFit(surf, st, d, rounds[-1][0], rounds[-1][1], diagonal, float(smoothing),
                      rounds, status, notes)
