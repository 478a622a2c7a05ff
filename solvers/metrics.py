"""Distortion metrics of a UV map (paper ch. 3.2 on singular values).

Per triangle, the Jacobian J of the map from the flattened 3D triangle to its UV image has
singular values sigma1 >= sigma2 (sigma2 signed: negative when the triangle is flipped).
Before measuring, each island's UVs are scaled so that its UV area equals its 3D area, so a
global scale of the layout is not counted as distortion.
"""
from __future__ import annotations

import numpy as np

from .mesh import MeshGeometry


def jacobians(V, F, UV) -> np.ndarray:
    """(m,2,2) float64 Jacobians of the 3D->UV map per triangle (paper ch. 1)."""
    geom = MeshGeometry(V, F)
    W = geom.local_coordinates
    UV = np.asarray(UV, dtype=np.float64)
    T = UV[geom.F]                                   # (m,3,2)
    dU = np.stack([T[:, 1] - T[:, 0], T[:, 2] - T[:, 0]], axis=2)   # columns: uv edges
    dX = np.empty((geom.m, 2, 2))
    dX[:, 0, 0], dX[:, 1, 0] = W[:, 1].real, W[:, 1].imag
    dX[:, 0, 1], dX[:, 1, 1] = W[:, 2].real, W[:, 2].imag
    return dU @ np.linalg.inv(dX)


def singular_values(J: np.ndarray) -> np.ndarray:
    """(m,2) float64 singular values of 2x2 matrices, closed form; sigma2 carries det's sign.

    With J = [[a, b], [c, d]]: sigma1,2 = (|(a+d, c-b)| +- |(a-d, c+b)|) / 2, and the
    difference is negative exactly when det J < 0 (orientation reversed).
    """
    a, b, c, d = J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1]
    p = np.hypot(a + d, c - b)
    q = np.hypot(a - d, c + b)
    return np.column_stack([(p + q) / 2, (p - q) / 2])


def _segments_intersect(P, Q, R, S) -> np.ndarray:
    """Proper or touching intersection of segments PQ and RS, vectorised (k,2) arrays."""
    def orient(A, B, C):
        return (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (B[:, 1] - A[:, 1]) * (C[:, 0] - A[:, 0])
    d1, d2 = orient(R, S, P), orient(R, S, Q)
    d3, d4 = orient(P, Q, R), orient(P, Q, S)
    return (np.sign(d1) * np.sign(d2) <= 0) & (np.sign(d3) * np.sign(d4) <= 0) & \
        ~((d1 == 0) & (d2 == 0) & (d3 == 0) & (d4 == 0) &
          ((np.maximum(P[:, 0], Q[:, 0]) < np.minimum(R[:, 0], S[:, 0])) |
           (np.maximum(R[:, 0], S[:, 0]) < np.minimum(P[:, 0], Q[:, 0]))))


def boundary_self_intersects(UV, boundary_edges) -> bool:
    """True if two boundary segments that share no vertex intersect in UV.

    Sweep on x: segments sorted by their left end; each is tested only against segments whose
    x-range overlaps it (binary search), then by an exact orientation test.
    """
    UV = np.asarray(UV, dtype=np.float64)
    E = np.asarray(boundary_edges, dtype=np.int64)
    if len(E) < 3:
        return False
    P, Q = UV[E[:, 0]], UV[E[:, 1]]
    xmin, xmax = np.minimum(P[:, 0], Q[:, 0]), np.maximum(P[:, 0], Q[:, 0])
    ymin, ymax = np.minimum(P[:, 1], Q[:, 1]), np.maximum(P[:, 1], Q[:, 1])
    order = np.argsort(xmin, kind="stable")
    xs = xmin[order]
    stop = np.searchsorted(xs, xmax[order], side="right")
    start = np.arange(len(E)) + 1
    counts = np.maximum(stop - start, 0)
    chunk = 2_000_000  # candidate pairs per batch keeps memory bounded on big islands
    idx = np.arange(len(E))
    bounds = np.concatenate([[0], np.cumsum(counts)])
    lo = 0
    while lo < len(E):
        hi = int(np.searchsorted(bounds, bounds[lo] + chunk, side="right")) - 1
        hi = max(hi, lo + 1)
        rng = idx[lo:hi]
        c = counts[rng]
        i = np.repeat(rng, c)
        offs = np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)
        j = start[i] + offs
        si, sj = order[i], order[j]
        keep = (ymin[si] <= ymax[sj]) & (ymin[sj] <= ymax[si])
        ei, ej = E[si[keep]], E[sj[keep]]
        share = (ei[:, :1] == ej).any(axis=1) | (ei[:, 1:] == ej).any(axis=1)
        ei, ej = ei[~share], ej[~share]
        if len(ei) and _segments_intersect(UV[ei[:, 0]], UV[ei[:, 1]],
                                           UV[ej[:, 0]], UV[ej[:, 1]]).any():
            return True
        lo = hi
    return False


def flipped_triangles(F, UV) -> np.ndarray:
    """(m,) bool: triangles whose UV signed area is <= 0 relative to the island's
    orientation (the sign of its total signed area; a mirrored island is not flipped as a
    whole): reversed and zero-area triangles.

    F : (m,3) int, UV : (n,2) float64 of one island.
    """
    # take, not fancy indexing: the same gather in a quarter of the time
    P = np.asarray(UV, dtype=np.float64).take(np.asarray(F), axis=0)
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    sign = -1.0 if np.add.reduce(area) < 0 else 1.0
    return ~(sign * area > 0)


def flip_warning(flipped: np.ndarray, method: str) -> str:
    """Report text for the flipped triangles (mask of `flipped_triangles`), naming the
    first faces."""
    from .errors import listing
    faces = np.flatnonzero(flipped)
    return (f"{len(faces)} triangles are flipped or have zero area in the {method} layout "
            f"(faces {listing(faces.tolist())}): the layout overlaps itself there; move the UV "
            "pins or relax the constraints near them, or mark a seam through them")


def distortion(V, F, UV, island=None) -> dict:
    """Distortion summary of a UV map.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int, UV : (n,2) float64
    island : (m,) int island label per face, or None for one island

    Returns
    -------
    dict with
      conformal_mean, conformal_max : sigma1/|sigma2|, mean weighted by 3D area (1 = conformal)
      area_distortion_mean : area-weighted mean |log(sigma1 |sigma2|)| (0 = equiareal)
      symmetric_dirichlet_mean : area-weighted mean (s1^2 + s2^2 + s1^-2 + s2^-2)/4 (min 1)
      flipped : number of triangles with det J < 0
      boundary_overlap : any island's UV boundary crosses itself
      texel_density : per island UV area / 3D area (unscaled UVs)
      texel_density_spread : max / min of texel_density (1 = uniform)
    """
    geom = MeshGeometry(V, F)
    UV = np.asarray(UV, dtype=np.float64)
    labels = np.zeros(geom.m, dtype=np.int64) if island is None else np.asarray(island)
    ids, lab = np.unique(labels, return_inverse=True)
    J = jacobians(geom.V, geom.F, UV)
    det = np.linalg.det(J)
    area3 = geom.areas
    uv_area = np.abs(det) * area3
    a3 = np.bincount(lab, weights=area3, minlength=len(ids))
    auv = np.bincount(lab, weights=uv_area, minlength=len(ids))
    density = auv / a3
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.sqrt(a3 / auv)[lab]     # inf for an island collapsed to zero UV area
        sv = singular_values(J) * scale[:, None]
    s1, s2 = sv[:, 0], np.abs(sv[:, 1])
    w = area3 / area3.sum()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        conf = np.where(s2 > 0, s1 / s2, np.inf)
        area_d = np.abs(np.log(s1 * s2))
        sd = (s1 ** 2 + s2 ** 2 + s1 ** -2.0 + s2 ** -2.0) / 4
    overlap = False
    for k in range(len(ids)):
        faces = geom.F[lab == k]
        sub = MeshGeometry(geom.V, faces)
        if boundary_self_intersects(UV, sub.boundary_halfedges):
            overlap = True
            break
    return {
        "conformal_mean": float((conf * w).sum()),
        "conformal_max": float(conf.max()),
        "area_distortion_mean": float((area_d * w).sum()),
        "symmetric_dirichlet_mean": float((sd * w).sum()),
        "flipped": int((det < 0).sum()),
        "boundary_overlap": bool(overlap),
        "texel_density": [float(x) for x in density],
        "texel_density_spread": float(density.max() / density.min()) if density.min() > 0
        else float("inf"),
    }
