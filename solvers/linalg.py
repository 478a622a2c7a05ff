"""Every sparse factorization in the project goes through here (paper ch. 8.2).

Factor once, solve many times: a `Factor` keeps the numeric factorization so later solvers
(ARAP iterations, both UV coordinates, geodesic sweeps) reuse it with back-substitution only.

One interface, two backends for symmetric (Hermitian) positive definite matrices:

- CHOLMOD's supernodal Cholesky factorization (`cvxopt.cholmod`, lower triangle, AMD
  ordering unless one is given) when cvxopt imports: three to four times less CPU than
  SuperLU on mesh Laplacians (README, "Sparse solver"), real and
  complex Hermitian alike. Its symbolic analysis is kept, so a matrix with the same pattern
  is factored again by the numeric step only (`Factor.refactor`).
- SuperLU (ships with scipy: always there) otherwise, with the minimum degree ordering on
  A^T + A and diagonal pivots (`SymmetricMode`, no threshold pivoting): a Cholesky
  factorization in LU clothing, stable for SPD/HPD, keeping the symmetric ordering's fill
  (COLAMD's is 55 % higher).

LSCM is solved as an n x n complex Hermitian system, about half the cost of the equivalent
2n x 2n real one. Indefinite (KKT) matrices always go to SuperLU (`factor_general`).

The backend is chosen automatically (CHOLMOD if `cvxopt.cholmod` imports), or by the
environment variable ``CU_LINALG=cholmod|superlu``, or in code by `use_backend`; `backend()`
names the one in use. Under the automatic choice, systems below DENSE_BELOW unknowns (a small
island's) are factored dense by LAPACK (`DenseFactor`, recorded as 'dense'): a sparse
factorization's fixed costs exceed the n^3/3 operations there. CHOLMOD failing on a matrix (not positive definite, out of memory)
falls back to SuperLU for that matrix with a note; every factorization is recorded, and the
solvers decorated with `records_backend` report the backends that ran in their
`SolveInfo.backend` and the notes in their warnings.
"""
from __future__ import annotations

import contextlib
import functools
import os
import threading

import numpy as np

from .errors import MeshError, UnwrapError
from .info import SolveInfo

BACKENDS = ("cholmod", "superlu")
ENVIRONMENT_VARIABLE = "CU_LINALG"
# A factorization whose estimated factor takes more than this fraction of the memory the
# system reports available is refused: swapping makes a solve hours long instead of failing.
MEMORY_FRACTION = 0.75
# Factors below this many bytes are not checked against the memory available (1 MiB: an
# island of about a thousand vertices; reading /proc/meminfo took 25-30 us per factor).
MEMORY_CHECK_FROM = 2 ** 20
# Positive definite systems of fewer unknowns are factored dense (`DenseFactor`) when no
# backend was asked for: a sparse factorization's fixed costs (CHOLMOD's analysis, its lower
# triangle, the factor's bookkeeping) exceed LAPACK's n^3/3 below this (measured on LSCM's
# complex H_ff, one BLAS thread: README, "Fixed costs, free path").
DENSE_BELOW = 140


class _State:
    """Process-wide, not per thread: the geodesic factorizations run in worker threads and
    must follow the caller's `use_backend` and count for its `records_backend`."""
    forced: str | None = None
    records: list = []


_state = _State()
# cvxopt keeps one CHOLMOD workspace (cholmod_common) and one options dict for the process:
# one call at a time, so the options set for a call are the ones it runs with.
_CHOLMOD_LOCK = threading.RLock()


# ------------------------------------------------------------------------------ backend choice


def cholmod_import() -> tuple[object | None, str]:
    """(the `cvxopt.cholmod` module or None, what happened: 'cvxopt 1.3.3' or the import
    error). Tried on every call: a module already imported costs one dictionary look-up."""
    try:
        import cvxopt
        import cvxopt.cholmod as cholmod
    except Exception as exc:  # noqa: BLE001 - any import failure (missing, wrong glibc/macOS)
        return None, f"{type(exc).__name__}: {exc}"
    return cholmod, f"cvxopt {getattr(cvxopt, '__version__', '?')}"


def backend() -> str:
    """Name of the backend for positive definite matrices: 'cholmod' or 'superlu'.

    `use_backend` wins, then ``CU_LINALG``, then CHOLMOD if it imports.

    Raises
    ------
    UnwrapError for an unknown name, or 'cholmod' asked for when cvxopt does not import.
    """
    name = _state.forced or os.environ.get(ENVIRONMENT_VARIABLE, "").strip()
    if not name:
        return "cholmod" if cholmod_import()[0] is not None else "superlu"
    name = name.lower()
    if name not in BACKENDS:
        raise UnwrapError(f"{ENVIRONMENT_VARIABLE}={name!r} is not a linear algebra backend: "
                          f"use one of {', '.join(BACKENDS)}, or unset it for the automatic "
                          "choice")
    if name == "cholmod" and cholmod_import()[0] is None:
        raise UnwrapError(f"the CHOLMOD backend was asked for but cvxopt does not import "
                          f"({cholmod_import()[1]}): install cvxopt==1.3.3, or use superlu")
    return name


def describe_backend() -> str:
    """One line for a console or a panel: which backend runs and why."""
    _, status = cholmod_import()
    try:
        name = backend()
    except UnwrapError as exc:
        return f"invalid linear algebra backend: {exc}"
    if name == "cholmod":
        return f"sparse solver: CHOLMOD supernodal ({status})"
    chosen = _state.forced or os.environ.get(ENVIRONMENT_VARIABLE, "")
    why = f"{ENVIRONMENT_VARIABLE}={chosen}" if chosen else f"CHOLMOD unavailable: {status}"
    return f"sparse solver: SuperLU ({why})"


@contextlib.contextmanager
def use_backend(name: str):
    """Context manager: factor positive definite matrices with backend `name` ('cholmod' or
    'superlu') inside the block (the whole process, worker threads included), whatever
    ``CU_LINALG`` says."""
    previous = _state.forced
    _state.forced = name
    try:
        backend()   # a bad name or a missing cvxopt fails here, not at the first factor
        yield name
    finally:
        _state.forced = previous


# ------------------------------------------------------------------------------ recording


class _Record:
    """Backends (in order of first use) and fallback notes of the factorizations made while
    it is open."""

    def __init__(self):
        self.backends: list[str] = []
        self.notes: list[str] = []


def _record(name: str, note: str | None = None) -> None:
    for rec in list(_state.records):
        if name not in rec.backends:
            rec.backends.append(name)
        if note and note not in rec.notes:
            rec.notes.append(note)


def records_backend(method):
    """Decorator for a solver returning a tuple with a SolveInfo in it (result, info, ...):
    sets `info.backend` to the
    factorization backends that ran inside it ('cholmod', 'superlu', 'cholmod+superlu' when
    a KKT system or a fallback used SuperLU; 'dense' for small systems, `DenseFactor`;
    'none' without a factorization) and adds the
    fallback notes to `info.warnings`. Nested solvers (ARAP's LSCM start) count for both;
    the record is process-wide (worker threads count), so solvers running concurrently in
    threads would share it."""

    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        rec = _Record()
        records = _state.records
        _state.records = records + [rec]
        try:
            out = method(*args, **kwargs)
        finally:
            _state.records = records
        info = next(x for x in out if isinstance(x, SolveInfo))
        info.backend = "+".join(rec.backends) or "none"
        info.warnings.extend(n for n in rec.notes if n not in info.warnings)
        return out

    return wrapper


# ------------------------------------------------------------------------------ factors


class Factor:
    """A sparse factorization of a square matrix with ``solve(b)`` for one or many columns
    (SuperLU's LU here; `CholmodFactor` for CHOLMOD's Cholesky)."""

    backend = "superlu"

    def __init__(self, lu, n: int, dtype, definite: bool = True):
        self._lu = lu
        self.n = n
        self.dtype = dtype
        self.definite = definite

    @property
    def nnz(self) -> int:
        """Non-zeros in the factors (a measure of fill and memory)."""
        return int(self._lu.L.nnz + self._lu.U.nnz)

    @property
    def ordering(self) -> np.ndarray | None:
        """(n,) the elimination order this factor was made with when one was given
        (`factor_positive_definite`'s ordering), else None (the backend's own): a matrix
        of the same pattern is factored in it without ordering again."""
        return getattr(self, "_p", None)

    def _solve(self, b: np.ndarray) -> np.ndarray:
        """x of A x = b for b (n,) or (n,k) of the factor's dtype."""
        return self._lu.solve(b)

    def solve(self, b: np.ndarray) -> np.ndarray:
        """Solve A x = b. b : (n,) or (n,k); real b is promoted for a complex factor."""
        b = np.asarray(b)
        if np.iscomplexobj(b) and not np.issubdtype(self.dtype, np.complexfloating):
            if b.ndim == 1:
                # both parts as one two-column solve: one pass over the factors (measured
                # 0.07 s against 0.096 s for two solves at 200k vertices)
                x = self._solve(np.column_stack([b.real, b.imag]))
                return x[:, 0] + 1j * x[:, 1]
            return self._solve(np.ascontiguousarray(b.real)) + \
                1j * self._solve(np.ascontiguousarray(b.imag))
        x = self._solve(np.ascontiguousarray(b, dtype=self.dtype))
        if not np.isfinite(x).all():
            bad = np.flatnonzero(~np.isfinite(x).reshape(len(x), -1).all(axis=1))
            raise MeshError(
                f"linear solve produced non-finite values ({len(bad)} of {self.n} unknowns, "
                f"first unknown {int(bad[0])}; for an island's vertex system that is its "
                "vertex): the system is numerically singular. Dissolve near-degenerate "
                "triangles (Mesh > Clean Up > Degenerate Dissolve), or make one of the hard "
                "constraints that meet there soft (give it a weight)")
        return x

    def refactor(self, A) -> "Factor":
        """A factor of A, a matrix with the pattern of the one this factor was made from
        (the next round of a reweighting). CHOLMOD reuses its symbolic analysis and
        overwrites this factor in place, so only the returned factor may be used after;
        SuperLU factors A anew."""
        if not self.definite:
            return factor_general(A)
        return factor_positive_definite(A)


def factor_positive_definite(A, ordering=None) -> Factor:
    """Factorize a sparse symmetric (or Hermitian) positive definite matrix.

    Parameters
    ----------
    A : (n,n) scipy.sparse matrix, real symmetric or complex Hermitian, positive definite
        (CHOLMOD reads its lower triangle only)
    ordering : (n,) int elimination order to use instead of the backend's own (SuperLU's
        minimum degree on A^T + A, CHOLMOD's AMD): `ordering[k]` is eliminated k-th; or
        None. For several matrices on one mesh graph an order computed once saves the
        ordering phase, which is a third of SuperLU's time on a 400k x 400k LinABF system.
        Or a callable (lower) -> (n,) int computing the order for CHOLMOD from the lower
        triangle it is given (a cvxopt spmatrix, `amd_order`): the triangle is then built
        once for the order and the factor; other backends use their own order then.

    Raises
    ------
    MeshError if the matrix is singular (e.g. an island with too few pins) or not finite,
    or if its factor would not fit in the memory available (`MEMORY_FRACTION`; the size is
    known from CHOLMOD's symbolic analysis, SuperLU gives none before it factors).
    Not positive definite: CHOLMOD stops and SuperLU factors the matrix (a note).
    """
    A = _checked(A)
    p = None
    if callable(ordering):
        p = ordering
    elif ordering is not None:
        p = np.asarray(ordering, dtype=np.int64)
        if p.shape != (A.shape[0],):
            raise ValueError(f"ordering has shape {p.shape}, matrix is {A.shape}")
    if p is None and 0 < A.shape[0] < DENSE_BELOW and _automatic():
        factor = _dense(A)
        if factor is not None:
            _record("dense")
            return factor
    return _sparse_factor(A, p)


def _sparse_factor(A, p) -> Factor:
    """`factor_positive_definite` of checked A with ordering p (an array, a callable of
    CHOLMOD's lower triangle, or None) by the backend in use, CHOLMOD falling back to
    SuperLU with a note."""
    if backend() == "cholmod" and A.shape[0] > 0:
        lower = _lower_of(A)
        if callable(p):
            p = _given_order(p(lower[0]), A.shape[0])
        factor, note = _cholmod(A, p, lower)
        if factor is not None:
            _record("cholmod")
            return factor
    else:
        note = None
        p = None if callable(p) else p
    factor = _superlu_for(A, p)
    _record("superlu", note)
    return factor


def _given_order(order, n: int) -> np.ndarray | None:
    """(n,) int64 of an order a callable ``ordering`` computed (None: the backend's)."""
    if order is None:
        return None
    p = np.asarray(order, dtype=np.int64).ravel()
    if p.shape != (n,):
        raise ValueError(f"ordering has shape {p.shape}, matrix is ({n}, {n})")
    return p


def amd_order(lower) -> np.ndarray:
    """(n,) int64 cvxopt's approximate minimum degree order of the graph of `lower`, the
    (n,n) lower triangle of a symmetric pattern as a cvxopt spmatrix (its values unused):
    the one `factor_positive_definite` hands a callable ``ordering``."""
    import cvxopt.amd
    return np.asarray(cvxopt.amd.order(lower, uplo="L"), dtype=np.int64).ravel()


def _automatic() -> bool:
    """True when no backend was asked for (`use_backend`, ``CU_LINALG``): only then may a
    small system be factored dense."""
    return _state.forced is None and not os.environ.get(ENVIRONMENT_VARIABLE, "").strip()


class DenseFactor(Factor):
    """LAPACK's dense Cholesky factor A = L L^H (`scipy.linalg.cho_factor`) of a small
    checked csc matrix: below DENSE_BELOW unknowns its n^3/3 operations cost less than a
    sparse factorization's analysis and set-up."""

    backend = "dense"

    def __init__(self, L, A):
        super().__init__(None, A.shape[0], A.dtype)
        self._L, self._A = L, A

    def solve(self, b: np.ndarray) -> np.ndarray:
        try:
            return super().solve(b)
        except MeshError:
            # a dense substitution spreads a non-finite unknown to the others (0 * inf);
            # the sparse factor names the first one that is, as it does without this path
            return _sparse_factor(self._A, None).solve(b)

    @property
    def nnz(self) -> int:
        return self.n * (self.n + 1) // 2

    def _solve(self, b: np.ndarray) -> np.ndarray:
        x, info = _lapack("potrs", self.dtype)(self._L, b, lower=1)
        if info != 0:
            raise ValueError(f"LAPACK potrs: illegal argument {-info}")
        return x


def _lapack(name: str, dtype):
    """LAPACK routine `name` (potrf, potrs) of dtype's precision, called directly: the
    wrappers `scipy.linalg.cho_factor` / `cho_solve` add checks worth half a small solve.
    Kept per (name, dtype): scipy's look-up costs a microsecond a call."""
    key = (name, dtype)                 # a type or a dtype: either is a key
    routine = _LAPACK.get(key)
    if routine is None:
        from scipy.linalg import get_lapack_funcs
        routine = _LAPACK[key] = get_lapack_funcs(name, dtype=dtype)
    return routine


_LAPACK: dict = {}


def _dense(A) -> DenseFactor | None:
    """Dense Cholesky factor of checked csc A (n,n), or None when LAPACK finds A not
    positive definite (the sparse path then factors it, with its notes and errors)."""
    n = A.shape[0]
    # Fortran order: the column-major block potrf reads, without a copy; the lower
    # triangle is all it reads
    D = np.zeros((n, n), dtype=A.dtype, order="F")
    D[A.indices, np.repeat(np.arange(n), np.diff(A.indptr))] = A.data
    L, info = _lapack("potrf", A.dtype)(D, lower=1, overwrite_a=1, clean=0)
    if info != 0:
        return None
    return DenseFactor(L, A)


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

    def refactor(self, A) -> Factor:
        return factor_positive_definite(A, ordering=self._p)


def factor_general(A, ordering=None) -> Factor:
    """Factorize a sparse square matrix that may be indefinite (a KKT system).

    SuperLU in symmetric mode with threshold pivoting: the minimum degree ordering on
    A^T + A keeps the symmetric structure's fill, and a pivot threshold of 0.1 keeps the
    diagonal unless it is ten times smaller than its column's largest entry, which is what a
    quasi-definite saddle-point matrix [[H, C^H], [C, -delta I]] needs. Measured: without
    symmetric mode (COLAMD-style free pivoting) a face.obj KKT system took 450 s instead of
    0.5 s, from fill.

    ordering : (n,) int a fill-reducing order of A's unknowns computed by the caller (an
        AMD order of a mesh's vertex graph, shared by several systems on it): SuperLU then
        factors A permuted by it in its natural order. SuperLU's own minimum degree
        ordering took 1.4 of the 2.1 CPU s of a 200k-vertex Tutte system; the same
        system in cvxopt's AMD order took 0.5 s to order and 0.7 s to factor, with as
        many non-zeros in the factors (9.92e6 against 9.99e6).

    Raises
    ------
    MeshError if the matrix is exactly singular or not finite.
    """
    A = _checked(A)
    if ordering is None:
        factor = _superlu(A, pivot_threshold=0.1)
    else:
        import scipy.sparse as sp
        p = np.asarray(ordering, dtype=np.int64)
        factor = _PermutedGeneral(_superlu(sp.csc_matrix(sp.csr_matrix(A)[p][:, p]),
                                           pivot_threshold=0.1, permc_spec="NATURAL"), p)
    factor.definite = False
    _record("superlu")
    return factor


class _PermutedGeneral(_PermutedFactor):
    """`_PermutedFactor` of a general (LU) factorization: refactored by `factor_general`
    in the same order."""

    def refactor(self, A) -> Factor:
        return factor_general(A, ordering=self._p)


def _checked(A):
    """A as a square csc matrix with sorted indices; MeshError naming the first non-finite
    entry."""
    import scipy.sparse as sp
    # a csc matrix is taken as it is (the constructor would wrap the same arrays: its
    # index sort below changes them either way)
    A = A if sp.isspmatrix_csc(A) else sp.csc_matrix(A)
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
    return A


def _superlu(A, pivot_threshold: float, permc_spec: str = "MMD_AT_PLUS_A") -> Factor:
    """SuperLU with the minimum degree ordering on A^T + A (or `permc_spec`) in symmetric
    mode; diagonal pivots unless one is `pivot_threshold` times smaller than its column's
    largest entry. A : checked csc (`_checked`)."""
    import scipy.sparse.linalg as spla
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


# ------------------------------------------------------------------------------ CHOLMOD


class CholmodFactor(Factor):
    """CHOLMOD's supernodal Cholesky factor P A P^T = L L^H of a checked csc matrix, with
    its symbolic analysis kept for `refactor`. Use `factor_positive_definite`."""

    backend = "cholmod"

    def __init__(self, cholmod, F, A, p, lower=None, sizes=None):
        super().__init__(None, A.shape[0], A.dtype)
        self._cholmod, self._F, self._p = cholmod, F, p
        self._pattern = (A.indptr.copy(), A.indices.copy())
        # sizes: `factor_sizes(F, n)` when the caller has read them already
        self._sizes = factor_sizes(F, A.shape[0]) if sizes is None else sizes
        # (cvxopt spmatrix of A's lower triangle, (nnz,) bool mask of it on A.data): a
        # refactor of the same pattern only writes the new values into it (`_lower_update`)
        self._lower = _lower_of(A) if lower is None else lower

    @property
    def nnz(self) -> int:
        """Entries CHOLMOD stores for L (its supernodes' dense blocks: a little more than the
        non-zeros of L); -1 when this CHOLMOD build does not expose it."""
        return -1 if self._sizes is None else self._sizes[0]

    def _solve(self, b: np.ndarray) -> np.ndarray:
        import cvxopt
        B = cvxopt.matrix(np.asfortranarray(b.reshape(self.n, -1)))
        with _CHOLMOD_LOCK:
            self._cholmod.solve(self._F, B)   # B is overwritten with the solution
        x = np.asarray(B)
        return x.reshape(-1) if b.ndim == 1 else x

    def refactor(self, A) -> Factor:
        A = _checked(A)
        same = (A.dtype == self.dtype and A.shape[0] == self.n
                and np.array_equal(A.indptr, self._pattern[0])
                and np.array_equal(A.indices, self._pattern[1]))
        if not same or backend() != "cholmod":
            return factor_positive_definite(A, ordering=self._p)
        failure = _numeric(self._cholmod, _lower_update(self._lower, A), self._F)
        if failure is None:
            _record("cholmod")
            return self
        factor = _superlu_for(A, self._p)
        _record("superlu", _fallback_note(self.n, failure))
        return factor

    def pivots(self) -> np.ndarray | None:
        """(n,) int the unknown eliminated k-th (CHOLMOD's final order: the given one,
        postordered), or None when the factor's layout is not readable."""
        layout = _numeric_layout(self._F, self.n)
        return None if layout is None else _read(int(layout[0][2]), self.n, np.int64)

    def trailing(self, t: int) -> np.ndarray | None:
        """(t,t) L_tt, the last t rows and columns of L (P A P^T = L L^H): L_tt L_tt^H is the
        Schur complement of the other n - t pivots. Read from the supernodes (each a dense
        column-major block of its rows, `cholmod_factor.super/pi/px/s/x`), no copy of L;
        None when the layout is not readable."""
        layout = _numeric_layout(self._F, self.n)
        if layout is None or not 0 < t <= self.n:
            return None
        words, complex_values = layout
        nsuper = int(words[13])
        first = self.n - t
        sup, pi, px = (_read(int(words[k]), nsuper + 1, np.int64) for k in (18, 19, 20))
        item = 16 if complex_values else 8
        out = np.zeros((t, t), dtype=np.complex128 if complex_values else np.float64)
        for k in range(int(np.searchsorted(sup, first, side="right")) - 1, nsuper):
            c0, c1, nr = int(sup[k]), int(sup[k + 1]), int(pi[k + 1] - pi[k])
            rows = _read(int(words[21]) + 8 * int(pi[k]), nr, np.int64)
            block = _read(int(words[8]) + item * int(px[k]), nr * (c1 - c0),
                          out.dtype).reshape(c1 - c0, nr).T
            cols = np.arange(max(c0, first), c1)
            keep = rows >= first
            out[np.ix_(rows[keep] - first, cols - first)] = block[np.ix_(keep, cols - c0)]
        return np.tril(out)

    def forward(self, b: np.ndarray) -> np.ndarray:
        """w = L^-1 P b for b (n,) or (n,k): the first half of `solve`."""
        return self._systems(b, (7, 4))

    def backward(self, w: np.ndarray) -> np.ndarray:
        """x = P^T L^-H w: the second half of `solve` (backward(forward(b)) solves A x = b)."""
        return self._systems(w, (5, 8))

    def _systems(self, b, systems) -> np.ndarray:
        """b run through cvxopt's `cholmod.solve` with each `sys` code in turn (7: P b,
        4: L^-1 b, 5: L^-H b, 8: P^T b)."""
        import cvxopt
        b = np.asarray(b)
        B = cvxopt.matrix(np.asfortranarray(b.reshape(self.n, -1), dtype=self.dtype))
        with _CHOLMOD_LOCK:
            for system in systems:
                self._cholmod.solve(self._F, B, sys=system)
        x = np.asarray(B)
        return x.reshape(-1) if b.ndim == 1 else x


def _superlu_for(A, p) -> Factor:
    """The SuperLU factor `factor_positive_definite` makes of checked A with ordering p."""
    import scipy.sparse as sp
    if p is None:
        return _superlu(A, pivot_threshold=0.0)
    A = sp.csc_matrix(sp.csr_matrix(A)[p][:, p])
    return _PermutedFactor(_superlu(A, pivot_threshold=0.0, permc_spec="NATURAL"), p)


def _lower(A):
    """The lower triangle of checked csc A as a cvxopt spmatrix ('d' or 'z')."""
    return _lower_of(A)[0]


def _lower_of(A):
    """(S, keep): the lower triangle of checked csc A as a cvxopt spmatrix S ('d' or 'z')
    and the int positions of its entries in A.data (ascending). Sorted csc order is CCS
    order, so S.V is A.data[keep] in order: a matrix of the same pattern is converted by
    that gather alone (`_lower_update`; by positions, a quarter of a boolean mask's time),
    without the triplet sort of the spmatrix constructor."""
    import cvxopt
    n = A.shape[0]
    # a mask on the sorted csc arrays, not sp.tril (a COO round trip): 1.9 instead of 2.9 ms
    # for a 10k-vertex LSCM matrix, 0.07 s less for LinABF's 400k angle system (measured)
    cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(A.indptr))
    rows = A.indices.astype(np.int64)
    keep = np.flatnonzero(rows >= cols)
    return cvxopt.spmatrix(A.data[keep], rows[keep], cols[keep], (n, n)), keep


def _lower_update(lower, A):
    """The spmatrix of `lower` (`_lower_of` of a matrix with A's pattern) holding the lower
    triangle of checked csc A: its values overwritten in place, its pattern kept."""
    import cvxopt
    S, keep = lower
    if len(S.V) != len(keep):
        return _lower_of(A)[0]              # no 1:1 values (a build that drops zeros)
    S.V = cvxopt.matrix(A.data[keep])
    return S


def _numeric(cholmod, S, F) -> str | None:
    """Numeric factorization of S into F; None, or why CHOLMOD failed."""
    try:
        with _CHOLMOD_LOCK:
            cholmod.options["supernodal"] = 2
            cholmod.numeric(S, F)
    except ArithmeticError as exc:
        return f"not positive definite at column {exc.args[0] if exc.args else '?'}"
    except MemoryError:
        return "out of memory"
    return None


def _fallback_note(n: int, failure: str) -> str:
    return (f"CHOLMOD could not factor a {n} x {n} system ({failure}); SuperLU factored it "
            "instead")


def _cholmod(A, p, lower=None) -> tuple[Factor | None, str | None]:
    """(CHOLMOD factor of checked A with ordering p or AMD, None), or (None, the fallback
    note) when CHOLMOD fails at run time. MeshError before a factor that would not fit.
    lower : `_lower_of(A)` when the caller has it."""
    import cvxopt
    cholmod, _ = cholmod_import()
    lower = _lower_of(A) if lower is None else lower
    S = lower[0]
    try:
        with _CHOLMOD_LOCK:
            cholmod.options["supernodal"] = 2
            # one method: the given order (the default also tries AMD and keeps the better)
            cholmod.options["nmethods"] = 1 if p is not None else 0
            F = cholmod.symbolic(S, uplo="L") if p is None else \
                cholmod.symbolic(S, p=cvxopt.matrix(p), uplo="L")
    except MemoryError:
        return None, _fallback_note(A.shape[0], "out of memory in its symbolic analysis")
    sizes = factor_sizes(F, A.shape[0])
    _check_memory(sizes, A.shape[0], A.dtype.itemsize)
    failure = _numeric(cholmod, S, F)
    if failure is not None:
        return None, _fallback_note(A.shape[0], failure)
    return CholmodFactor(cholmod, F, A, p, lower, sizes), None


def _factor_struct(F):
    """(words (22,) size_t, flags (8,) int) of the `cholmod_factor` a cvxopt CHOLMOD factor
    wraps (read through its capsule), or None when F is not one. The struct (CHOLMOD 3):
    size_t n, minor; Perm, ColCount, IPerm; size_t nzmax; p, i, x, z, nz, next, prev;
    size_t nsuper, ssize, xsize, maxcsize, maxesize; super, pi, px, s; int ordering,
    is_ll, is_super, is_monotonic, itype, xtype, dtype, useGPU."""
    import ctypes
    try:
        name_of = ctypes.pythonapi.PyCapsule_GetName
        name_of.restype, name_of.argtypes = ctypes.c_char_p, [ctypes.py_object]
        pointer_of = ctypes.pythonapi.PyCapsule_GetPointer
        pointer_of.restype = ctypes.c_void_p
        pointer_of.argtypes = [ctypes.py_object, ctypes.c_char_p]
        name = name_of(F)
        if not name or not name.startswith(b"CHOLMOD FACTOR"):
            return None
        address = pointer_of(F, name)
        words = (ctypes.c_size_t * 22).from_address(address)
        flags = (ctypes.c_int * 8).from_address(address + 22 * ctypes.sizeof(ctypes.c_size_t))
    except (AttributeError, TypeError, ValueError, OSError):
        return None
    return words, flags


def factor_sizes(F, n: int) -> tuple[int, int, int] | None:
    """(entries of L, largest update block, integers of the supernodes' row indices) of a
    supernodal CHOLMOD factor from its symbolic analysis (fields `xsize`, `maxcsize`,
    `ssize` of `cholmod_factor`, `_factor_struct`), or None when the layout is not the
    expected one."""
    struct = _factor_struct(F)
    if struct is None:
        return None
    words, flags = struct
    ssize, xsize, maxcsize = int(words[14]), int(words[15]), int(words[16])
    if int(words[0]) != n or flags[2] != 1 or xsize < n:
        return None
    return xsize, maxcsize, ssize


def _numeric_layout(F, n: int):
    """(words, complex) of a numeric supernodal LL^H CHOLMOD factor of n unknowns with 64-bit
    integers and double values (the layout `CholmodFactor.trailing` reads), else None."""
    struct = _factor_struct(F)
    if struct is None:
        return None
    words, flags = struct
    _, is_ll, is_super, _, itype, xtype, dtype, _ = list(flags)
    # CHOLMOD_LONG = 2; xtype REAL = 1, COMPLEX = 2; DOUBLE = 0; minor == n: factored
    if (int(words[0]) != n or int(words[1]) != n or is_ll != 1 or is_super != 1
            or itype != 2 or xtype not in (1, 2) or dtype != 0 or not words[8]):
        return None
    return words, xtype == 2


def _read(address: int, count: int, dtype) -> np.ndarray:
    """A copy of `count` values of `dtype` at `address` (CHOLMOD's arrays)."""
    import ctypes
    size = np.dtype(dtype).itemsize * count
    return np.frombuffer((ctypes.c_char * size).from_address(address), dtype=dtype).copy()


def available_memory() -> int | None:
    """Bytes of memory the system reports available (Linux MemAvailable, Windows
    ullAvailPhys, else free pages from sysconf), or None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    if os.name == "nt":
        import ctypes

        class _Status(ctypes.Structure):
            _fields_ = [("dwLength", ctypes.c_ulong), ("dwMemoryLoad", ctypes.c_ulong)] + [
                (f, ctypes.c_ulonglong) for f in (
                    "ullTotalPhys", "ullAvailPhys", "ullTotalPageFile", "ullAvailPageFile",
                    "ullTotalVirtual", "ullAvailVirtual", "ullAvailExtendedVirtual")]
        status = _Status()
        status.dwLength = ctypes.sizeof(_Status)
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
            return int(status.ullAvailPhys)
        return None
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _check_memory(sizes, n: int, itemsize: int) -> None:
    """MeshError when the factor CHOLMOD's symbolic analysis announces (sizes from
    `factor_sizes`) would take more than MEMORY_FRACTION of the memory available."""
    if sizes is None:
        return
    need = (sizes[0] + sizes[1]) * itemsize + 8 * (4 * n + sizes[2])
    if need < MEMORY_CHECK_FROM:
        return          # reading the system's memory costs more than such a factor
    available = available_memory()
    if available is None:
        return
    if need > MEMORY_FRACTION * available:
        raise MeshError(
            f"factoring this island's {n} x {n} system needs about {need / 2 ** 30:.1f} GiB, "
            f"more than {MEMORY_FRACTION:.0%} of the {available / 2 ** 30:.1f} GiB of memory "
            "available: split the island with seams (or decimate it), unwrap fewer islands "
            "at once, or close other programs")
