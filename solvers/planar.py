"""Planar geometry shared by the constraint compiler and the solvers (paper ch. 3).

Cyclic polygons (the target of a circle), best-fit planes and projections onto them (the
flat targets of kept shapes and regions), face normals. Pure numpy, no mesh topology.
"""
from __future__ import annotations

import numpy as np


def cyclic_polygon(lengths) -> tuple[np.ndarray, float, bool]:
    """Central angles of the cyclic polygon with the given side lengths (unique, Pinelis 2005).

    With circumradius R a side of length l subtends 2 asin(l / 2R). If the centre lies inside
    the polygon, sum_i 2 asin(l_i / 2R) = 2 pi; otherwise the longest side subtends the
    reflex angle 2 pi - 2 asin(l_max / 2R) and sum_{i != max} asin(l_i / 2R) =
    asin(l_max / 2R). The centre is inside iff the first sum is >= 2 pi at R = l_max / 2.
    Both equations are monotone in R and solved by bracketing (brentq).

    Parameters
    ----------
    lengths : (N,) float64 positive side lengths, N >= 3, each shorter than the sum of the
        others

    Returns
    -------
    alpha : (N,) float64 central angle of each side (positive, sum 2 pi)
    R : circumradius
    centre_inside : bool
    """
    from scipy.optimize import brentq
    l = np.asarray(lengths, dtype=np.float64)
    if len(l) < 3:
        raise ValueError("a cyclic polygon needs at least 3 sides")
    big = int(np.argmax(l))
    lmax = l[big]
    if not (l > 0).all() or lmax >= l.sum() - lmax:
        raise ValueError("side lengths violate the polygon inequality")
    rmin = lmax / 2
    half = lambda R: np.arcsin(np.clip(l / (2 * R), -1.0, 1.0))
    inside = 2 * half(rmin).sum() >= 2 * np.pi
    # Upper bracket: for large R, sum 2 asin(l/2R) ~ L / R and the outside-case function
    # ~ (L - 2 lmax) / 2R; R = L covers both with room (L / R = 1 < 2 pi).
    hi = l.sum()
    if inside:
        R = brentq(lambda R: 2 * half(R).sum() - 2 * np.pi, rmin, hi, xtol=1e-15 * hi,
                   rtol=1e-15, maxiter=200)
        alpha = 2 * half(R)
    else:
        others = np.arange(len(l)) != big
        g = lambda R: half(R)[others].sum() - half(R)[big]
        R = brentq(g, rmin, hi * 1e3, xtol=1e-15 * hi, rtol=1e-15, maxiter=200)
        alpha = 2 * half(R)
        alpha[big] = 2 * np.pi - alpha[big]
    return alpha, float(R), bool(inside)


def plane_fit(P: np.ndarray, up: np.ndarray | None = None):
    """Best-fit plane by PCA (paper ch. 3): eigenvectors of the covariance of the points.

    Parameters
    ----------
    P : (k,3) float64 points
    up : (3,) float64 optional direction the normal should agree with (surface normal)

    Returns
    -------
    centroid : (3,), frame : (3,3) rows e1, e2, n (right-handed: e1 x e2 = n),
    distance : (k,) float64 signed distance of each point to the plane
    """
    c = P.mean(axis=0)
    X = P - c
    w, E = np.linalg.eigh(X.T @ X)          # ascending: the normal is the last column's
    n = E[:, 0]                              # eigenvector of the smallest eigenvalue
    if up is not None and np.dot(n, up) < 0:
        n = -n
    e1 = E[:, 2]
    e2 = np.cross(n, e1)
    return c, np.stack([e1, e2, n]), X @ n


def project(P: np.ndarray, centroid, frame) -> np.ndarray:
    """(k,) complex128 coordinates x + iy of points P in the plane (centroid, frame)."""
    X = P - centroid
    return X @ frame[0] + 1j * (X @ frame[1])


def face_normals(V, F) -> np.ndarray:
    """(m,3) area-weighted normals (cross product of two edges)."""
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def fitted_direction(z: np.ndarray) -> complex:
    """Unit direction of the total-least-squares line through points z (complex)."""
    c = z - z.mean()
    # principal axis of the 2x2 covariance, via the complex square: arg(sum c^2) / 2
    s = np.sum(c * c)
    if s == 0:
        return complex(1.0)
    d = np.exp(0.5j * np.angle(s))
    # orient along the chain (first -> last) so directions of different lines compare
    return d if np.real(np.conj(d) * (z[-1] - z[0])) >= 0 else -d
