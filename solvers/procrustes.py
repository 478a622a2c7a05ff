"""Orthogonal Procrustes alignment (paper ch. 7.1): curves, point sets, 3D shapes onto UVs.

Problem. Given source points P and target points Q (k,d), find the rotation R (det +1, no
reflection), optionally a scale s > 0, and a translation t minimising

    sum_ij (s R p_i + t - q_i)^T M_ij (s R p_j + t - q_j)

for a symmetric positive semidefinite weight M: a diagonal of per-point weights, or a
curve's mass matrix (below). With centres m_P = 1^T M P / 1^T M 1 (and m_Q alike) the
optimal translation is t = m_Q - s R m_P, the cross-covariance C = (Q - m_Q)^T M (P - m_P)
has the SVD C = U S V^T and R = U diag(1, .., 1, det(U V^T)) V^T (Gower & Dijksterhuis 2004);
the sign on the last axis excludes reflections. The optimal scale is
s = tr(R^T C) / tr((P - m_P)^T M (P - m_P)).

The centre of a curve (ch. 7.1). The paper asks for the mean of a possibly concave curve
"not computed simply as the average of the vertices" and the formula is lost in the text, so
we derive it. The curve flow (curve_flow.py) is isometric, so old and new polylines share the
arc-length parameter sigma, and the natural objective is the continuous one

    int_0^L |s R gamma(sigma) + t - gamma_ref(sigma)|^2 dsigma

with gamma, gamma_ref linear on each edge. Integrating the products of the hat functions
gives the quadratic form above with M the curve's (1D finite element) mass matrix:
M_ii = (l_{i-1} + l_i) / 3, M_{i,i+1} = l_i / 6 (edge i from vertex i to i+1, length l_i;
end vertices of an open curve only have one edge). Its row sums are the dual lengths
(l_{i-1} + l_i) / 2, so the optimal centre is the centroid of the polyline as a uniform wire,

    m = (1 / L) sum_i l_i (p_i + p_{i+1}) / 2,

the length-weighted centroid of the edge midpoints. The vertex average equals it only for
uniform sampling; on a concave curve sampled densely along one part (a seam that runs through
fine and coarse regions) the vertex average is pulled towards the dense part, and fitting about
it rotates the whole curve around the wrong point.

Kept shapes and regions: the 3D shape is projected onto its best-fit plane
(`planar.plane_fit` / `project`, normal along the surface so the projection keeps
the layout's counter-clockwise orientation) and fitted onto the current UVs.
"""
from __future__ import annotations

import numpy as np

from .errors import ConstraintError


def curve_mass(P: np.ndarray, closed: bool = False, lengths: np.ndarray | None = None):
    """Mass matrix of a polyline (piecewise-linear functions on it, L2 inner product).

    Parameters
    ----------
    P : (k,d) float64 vertices in order (closed: first vertex not repeated)
    closed : the last vertex connects back to the first
    lengths : (e,) float64 edge lengths to use instead of those of P (e = k closed, k-1 open)

    Returns
    -------
    M : (k,k) scipy.sparse.csr_matrix, symmetric positive semidefinite; M.sum(axis=1) are the
        dual lengths (l_{i-1} + l_i) / 2
    """
    import scipy.sparse as sp
    P = np.asarray(P, dtype=np.float64)
    k = len(P)
    a = np.arange(k) if closed else np.arange(k - 1)
    b = (a + 1) % k
    l = np.linalg.norm(P[b] - P[a], axis=1) if lengths is None else np.asarray(lengths, float)
    rows = np.concatenate([a, b, a, b])
    cols = np.concatenate([a, b, b, a])
    vals = np.concatenate([l / 3, l / 3, l / 6, l / 6])
    return sp.csr_matrix((vals, (rows, cols)), shape=(k, k))


def curve_centre(P: np.ndarray, closed: bool = False) -> np.ndarray:
    """(d,) length-weighted centroid of a polyline: sum_i l_i (p_i + p_{i+1}) / 2 / L.

    P : (k,d) float64 vertices in order; closed : last vertex joins the first.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.roll(P, -1, axis=0) if closed else P[1:]
    A = P if closed else P[:-1]
    l = np.linalg.norm(Q - A, axis=1)
    if l.sum() == 0:
        return P.mean(axis=0)
    return (l[:, None] * (A + Q) / 2).sum(axis=0) / l.sum()


def _weigh(M, X):
    """M X for M a (k,) weight vector or a (k,k) matrix (dense or sparse)."""
    if M is None:
        return X
    if np.ndim(M) == 1:
        return np.asarray(M)[:, None] * X
    return np.asarray(M @ X)


def procrustes(P: np.ndarray, Q: np.ndarray, weights=None, scale: bool = False,
               centre: tuple | None = None):
    """Rigid (or similarity) transform that best maps P onto Q, without reflection.

    Parameters
    ----------
    P, Q : (k,d) float64 corresponding points (source, target)
    weights : None (uniform), (k,) per-point weights, or (k,k) symmetric positive
        semidefinite matrix such as `curve_mass` (the continuous fit of two curves)
    scale : also fit a uniform scale s > 0
    centre : optional (p0, q0), each (d,): the transform must map p0 exactly onto q0
        (rotation and scale about that point); default the weighted centres

    Returns
    -------
    R : (d,d) float64 rotation (det +1)
    s : float scale (1.0 unless `scale`)
    t : (d,) float64 translation; the fitted points are s * P @ R.T + t

    Raises
    ------
    ConstraintError when P has no extent (all points equal the centre) so the rotation is
    undefined, or the weights sum to zero.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if P.shape != Q.shape or P.ndim != 2:
        raise ValueError(f"point sets must have equal shapes (k,d), got {P.shape}, {Q.shape}")
    ones = np.ones((len(P), 1))
    w1 = _weigh(weights, ones)[:, 0]
    total = w1.sum()
    if centre is None:
        if not total > 0:
            raise ConstraintError("Procrustes fit: the weights sum to zero")
        mP, mQ = w1 @ P / total, w1 @ Q / total
    else:
        mP, mQ = (np.asarray(c, dtype=np.float64) for c in centre)
    X, Y = P - mP, Q - mQ
    MX = _weigh(weights, X)
    C = Y.T @ MX                                    # (d,d) cross-covariance
    sxx = float(np.einsum("ij,ij->", X, MX))
    if not sxx > 0:
        raise ConstraintError("Procrustes fit: the source points have no extent")
    U, _, Vt = np.linalg.svd(C)
    D = np.ones(len(C))
    D[-1] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = (U * D) @ Vt
    s = float(np.trace(R.T @ C) / sxx) if scale else 1.0
    if scale and not s > 0:
        raise ConstraintError("Procrustes fit: the best scale is not positive (the target "
                              "is the source's mirror image or a point)")
    return R, s, mQ - s * (R @ mP)


def apply(P: np.ndarray, R: np.ndarray, s: float, t: np.ndarray) -> np.ndarray:
    """(k,d) s * R p + t for every row p of P."""
    return s * np.asarray(P) @ R.T + t


def align_curve(P_new: np.ndarray, P_ref: np.ndarray, closed: bool = False,
                scale: bool = False) -> np.ndarray:
    """P_new moved rigidly (or by a similarity) onto P_ref by the continuous curve fit.

    The weight is the mass matrix of the reference polyline, so the centre is its
    length-weighted centroid (module docstring). For isometric curves both polylines have the
    same edge lengths and the fit is the exact L2 fit over arc length.

    P_new, P_ref : (k,d) float64 corresponding vertices. Returns (k,d) float64.
    """
    M = curve_mass(P_ref, closed)
    return apply(P_new, *procrustes(P_new, P_ref, M, scale))


def planar_shape(X: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """(k,2) float64: points X (k,3) projected onto their best-fit plane (PCA, ch. 3).

    up : (3,) the surface normal direction the plane's normal should agree with, so the
    projected shape has the layout's orientation (counter-clockwise where the surface is).
    """
    from .planar import plane_fit, project
    centroid, frame, _ = plane_fit(np.asarray(X, dtype=np.float64), up)
    q = project(X, centroid, frame)
    return np.column_stack([q.real, q.imag])


def fit_shape(X: np.ndarray, UV: np.ndarray, weights=None, up: np.ndarray | None = None,
              scale: bool = True) -> np.ndarray:
    """The 3D shape X projected onto its best-fit plane and fitted onto the current UVs.

    Parameters
    ----------
    X : (k,3) float64 3D positions of the kept curve or region vertices
    UV : (k,2) float64 their current UVs
    weights : as in `procrustes` (a curve's `curve_mass`, a region's vertex areas)
    up : (3,) surface normal direction (orientation of the projection)
    scale : fit a scale too (mode "similar"); False keeps the 3D size (mode "exact")

    Returns
    -------
    (k,2) float64 the fitted positions: a rigid (or similar) image of the planar shape.
    """
    S = planar_shape(X, up)
    return apply(S, *procrustes(S, UV, weights, scale))
