"""Every sparse factorization in the project goes through here (paper ch. 8.2).

Factor once, solve many times: a `Factor` keeps the numeric factorization so later solvers
(ARAP iterations, both UV coordinates, geodesic sweeps) reuse it with back-substitution only.

Choice of solver (the measurements are in the README, "Sparse solver: chosen by
measurement"): LSCM is solved as an n x n complex Hermitian system, about half the cost of
the equivalent 2n x 2n real one. SuperLU ships with scipy (no extra wheel for four platforms
and two Python versions) and is within 1.5x of CHOLMOD up to 400k vertices, so it is the one
backend. For symmetric (Hermitian) positive definite matrices we use the minimum degree
ordering on A^T + A with diagonal pivots (`SymmetricMode`, no threshold pivoting), which is a
Cholesky factorization in LU clothing: stable for SPD/HPD, and it keeps the symmetric
ordering's fill (COLAMD's is 55 % higher).
"""
from __future__ import annotations

import numpy as np

from .errors import MeshError


class Factor:
    """A sparse LU factorization of a square matrix with ``solve(b)`` for one or many columns."""

    def __init__(self, lu, n: int, dtype):
        self._lu = lu
        self.n = n
        self.dtype = dtype

    @property
    def nnz(self) -> int:
        """Non-zeros in the factors (a measure of fill and memory)."""
        return int(self._lu.L.nnz + self._lu.U.nnz)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve A x = b. b : (n,) or (n,k); real b is promoted for a complex factor."""
        b = np.asarray(b)
        if np.iscomplexobj(b) and not np.issubdtype(self.dtype, np.complexfloating):
            if b.ndim == 1:
                # both parts as one two-column solve: one pass over the factors (measured
                # 0.07 s against 0.096 s for two solves at 200k vertices)
                x = self._lu.solve(np.column_stack([b.real, b.imag]))
                return x[:, 0] + 1j * x[:, 1]
            return self._lu.solve(np.ascontiguousarray(b.real)) + \
                1j * self._lu.solve(np.ascontiguousarray(b.imag))
        x = self._lu.solve(np.ascontiguousarray(b, dtype=self.dtype))
        if not np.isfinite(x).all():
            bad = np.flatnonzero(~np.isfinite(x).reshape(len(x), -1).all(axis=1))
            raise MeshError(
                f"linear solve produced non-finite values ({len(bad)} of {self.n} unknowns, "
                f"first unknown {int(bad[0])}; for an island's vertex system that is its "
                "vertex): the system is numerically singular. Dissolve near-degenerate "
                "triangles (Mesh > Clean Up > Degenerate Dissolve), or make one of the hard "
                "constraints that meet there soft (give it a weight)")
        return x


def factor_positive_definite(A, ordering=None) -> Factor:
    """Factorize a sparse symmetric (or Hermitian) positive definite matrix.

    Parameters
    ----------
    A : (n,n) scipy.sparse matrix, real symmetric or complex Hermitian, positive definite
    ordering : (n,) int elimination order to use instead of SuperLU's minimum degree on
        A^T + A (`ordering[k]` is eliminated k-th), or None (the default ordering). For
        several matrices on one mesh graph an order computed once saves SuperLU's ordering
        phase, which is a third of the time on a 400k x 400k LinABF system (measured).

    Raises
    ------
    MeshError if the matrix is singular (e.g. an island with too few pins) or not finite.
    """
    if ordering is None:
        return _superlu(A, pivot_threshold=0.0)
    import scipy.sparse as sp
    p = np.asarray(ordering, dtype=np.int64)
    A = sp.csr_matrix(A)
    if p.shape != (A.shape[0],):
        raise ValueError(f"ordering has shape {p.shape}, matrix is {A.shape}")
    return _PermutedFactor(_superlu(A[p][:, p], pivot_threshold=0.0, permc_spec="NATURAL"), p)


class _PermutedFactor(Factor):
    """Factor of P A P^T; solves A x = b by permuting b and x."""

    def __init__(self, inner: Factor, p: np.ndarray):
        super().__init__(inner._lu, inner.n, inner.dtype)
        self._p = p

    def solve(self, b: np.ndarray) -> np.ndarray:
        b = np.asarray(b)
        y = super().solve(b[self._p])
        x = np.empty_like(y)
        x[self._p] = y
        return x


def factor_general(A) -> Factor:
    """Factorize a sparse square matrix that may be indefinite (a KKT system).

    SuperLU in symmetric mode with threshold pivoting: the minimum degree ordering on
    A^T + A keeps the symmetric structure's fill, and a pivot threshold of 0.1 keeps the
    diagonal unless it is ten times smaller than its column's largest entry, which is what a
    quasi-definite saddle-point matrix [[H, C^H], [C, -delta I]] needs. Measured: without
    symmetric mode (COLAMD-style free pivoting) a face.obj KKT system took 450 s instead of
    0.5 s, from fill.

    Raises
    ------
    MeshError if the matrix is exactly singular or not finite.
    """
    return _superlu(A, pivot_threshold=0.1)


def _superlu(A, pivot_threshold: float, permc_spec: str = "MMD_AT_PLUS_A") -> Factor:
    """SuperLU with the minimum degree ordering on A^T + A (or `permc_spec`) in symmetric
    mode; diagonal pivots unless one is `pivot_threshold` times smaller than its column's
    largest entry."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    A = sp.csc_matrix(A)
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"matrix must be square, got {A.shape}")
    if not np.isfinite(A.data).all():
        coo = A.tocoo()
        k = int(np.flatnonzero(~np.isfinite(coo.data))[0])
        raise MeshError(
            f"the system matrix has NaN or infinite entries ({int((~np.isfinite(A.data)).sum())}"
            f", first in row {int(coo.row[k])}, column {int(coo.col[k])}; for an island's "
            "vertex system those are its vertices): a vertex position or a constraint value "
            "is not finite, or a triangle there has zero area. Fix or delete that vertex, "
            "dissolve degenerate triangles (Mesh > Clean Up > Degenerate Dissolve) and check "
            "the constraint values")
    A.sort_indices()
    try:
        lu = spla.splu(A, permc_spec=permc_spec, diag_pivot_thresh=pivot_threshold,
                       options={"SymmetricMode": True})
    except RuntimeError as exc:  # SuperLU reports exact singularity this way
        raise MeshError(
            f"the island's linear system is singular (SuperLU: {exc}): the pins and hard "
            "constraints leave the layout free to move or collapse it. Pin at least two "
            "vertices at different UVs (or none, and let the solver choose), and dissolve "
            "degenerate triangles (Mesh > Clean Up > Degenerate Dissolve)") from None
    return Factor(lu, A.shape[0], A.dtype)
