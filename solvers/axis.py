"""Unfold along one axis: ARAP (paper ch. 6) with one UV coordinate of every vertex held.

The ARAP energy sum_f A_f ||J_f - s R_f||^2 of the map z = u + iv splits, per face, into
2 A_f (|dz/dw - s r_f|^2 + |dz/dw_bar|^2) (ch. 4.1, 6.1.1; r_f the face's rotation as a unit
complex number). With one coordinate fixed the global step is a real linear least-squares
problem in the other coordinate only: for z = z_kept + e x (e = 1 when u is free, i when v is
free) and M = [D; D_bar] the two derivative operators,
    Re(M^H W M) x = -Re(conj(e) M^H W (M z_kept - c)),   c = [s r; 0], W = diag(A, A).
The local step takes r_f = a_f / |a_f| (a_f = dz/dw, the closest rotation of J_f) and the
scale s = sum A_f |a_f| / sum A_f that fits them best (the kept coordinate fixes the size).
The free coordinate is defined up to a constant: one vertex holds its value during the solve
and the result is shifted back to the input's mean.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import UnwrapError
from .linalg import factor_positive_definite
from .mesh import MeshGeometry

AXES = ("U", "V")


def unfold_axis(V, F, UV, keep: str, iterations: int = 200, tolerance: float = 1e-10):
    """The layout `UV` with coordinate `keep` ("U" or "V") unchanged and the other one
    relaxed by ARAP.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int64 one island
    UV : (n,2) float64 its current layout (the start and the kept coordinate)
    keep : "U" keeps column 0, "V" keeps column 1
    iterations : local/global rounds at most; tolerance : stop when the energy changes by
        less than this fraction

    Returns
    -------
    (n,2) float64 : column `keep` is `UV`'s, bit for bit; the other the relaxed coordinate
    int : rounds run
    """
    if keep not in AXES:
        raise UnwrapError(f"unknown axis {keep!r}: use U or V")
    UV = np.asarray(UV, dtype=np.float64)
    geom = MeshGeometry(V, F)
    kept = 0 if keep == "U" else 1
    e = 1j if kept == 0 else 1.0                      # the free coordinate's direction
    z_kept = UV[:, 0] + 0j if kept == 0 else 1j * UV[:, 1]
    x = UV[:, 1 - kept].copy()
    D, Db = geom._derivative_operators
    M = sp.vstack([D, Db]).tocsr()
    w = np.concatenate([geom.areas, geom.areas])
    H = (M.conj().T @ sp.diags(w) @ M).real.tocsc()
    free = np.arange(1, geom.n)                        # vertex 0 holds its value
    factor = factor_positive_definite(H[free][:, free].tocsc())
    h0 = H[free][:, [0]].toarray().ravel()            # the held vertex's column
    base = M @ z_kept
    energy, rounds = np.inf, 0
    for rounds in range(1, iterations + 1):
        z = z_kept + e * x
        a = D @ z
        mag = np.abs(a)
        r = np.where(mag > 0, a / np.where(mag > 0, mag, 1.0), 1.0)
        s = float(np.sum(geom.areas * mag) / np.sum(geom.areas))
        c = np.concatenate([s * r, np.zeros(geom.m)])
        res = M @ z - c
        new_energy = float(np.sum(w * np.abs(res) ** 2))
        # relative change, floored at 1e-12 of the energy of a unit-size misfit (an
        # isometric island ends near zero energy)
        if abs(energy - new_energy) <= tolerance * max(new_energy, 1e-12 * s * s * w.sum()):
            break
        energy = new_energy
        rhs = -(np.conj(e) * (M.conj().T @ (w * (base - c)))).real
        rhs = rhs[free] - h0 * x[0]
        x[free] = factor.solve(rhs)
    out = UV.copy()
    out[:, 1 - kept] = x - x.mean() + UV[:, 1 - kept].mean()
    return out, rounds
