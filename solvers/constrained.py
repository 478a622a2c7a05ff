"""Equality-constrained quadratic minimisation with the factorization reused (paper ch. 8.2).

The one constrained solver of the project (libigl's `min_quad_with_fixed` idea): constrained
LSCM and LinABF's position rebuild (ch. 4.2, 5.1.1), ARAP's global phase (ch. 6.2.2), the proxy
steps of its distortion refinement and the deformation of ch. 7 all solve, many times with
the same matrix,

    minimise  z^H H z - 2 Re(z^H r)   over z = u + iv (complex, one per vertex)
    subject to  C z = d          (complex-linear rows: edge relations, similar triangles)
                Re(W^H z) = e    (real-linear rows: points on a line of fixed direction)
                z_b = zc         (pinned vertices)

with H Hermitian positive definite on the free vertices (a cotangent Laplacian, maybe with
soft-constraint penalties). Pins are split off (H_ff on the free vertices). The rows:

- substitution (the default; `substitution`): every hard row eliminated by a change of
  variables on the real unknowns x = [u_f; v_f], x = T y + t with T sparse (a line vertex
  keeps its position along the line, a rigid group two pivots, dependent rows dropped), one
  Cholesky factorization of the positive definite T^T H_r T, each solve one
  back-substitution;
- rows whose direction the caller still chooses (`turning`: LSCM's free lines, ch. 4.2)
  cannot be eliminated before it is known: the complex rows are eliminated on z
  (complex-linear, T^H H T stays complex Hermitian) and the real rows go to a Schur
  complement of that reduced system. Stationarity gives K y = b + W'^H mu with
  W' = T^H W_f, so Y = K^-1 W' is computed once (one back-substitution per row),
  S = Re(W'^H Y) once (positive semidefinite; dependent rows cut by rank), and each solve is
  y = y0 + Y S^+ (e_a - Re(W'^H y0)) with y0 = K^-1 b;
- a row component too big for the dense elimination (`substitution.MAX_COMPONENT_WORK`,
  a big kept region): the multiplier path on H_ff itself, the complex rows by the same Schur
  complement (two real rows each) or, beyond `SCHUR_MAX_ROWS`, in a regularised KKT matrix
  factored once by SuperLU and refined against the unregularised one.

`line_rows` gives the reduced problem of the turning rows in any directions
(`line_rows.LineRows`) from the same factor and the same dense blocks.

A solve never raises on inconsistent rows: it returns the least-squares compromise and
`row_residuals` tells how far each row is from holding; `check_solution` then names the
constraints that contradict or collapse (one set of tolerances for every method).
"""
from __future__ import annotations

from functools import cached_property

import numpy as np

from .errors import ConstraintError
from .line_rows import LineRows
from .linalg import factor_general, factor_positive_definite
from .mesh import compressed_matrix
from .rows import MAX_SOFT_WEIGHT  # noqa: F401

# A hard row holds when it misses by at most this times the UV diameter (rows have unit norm):
# direct solves reach 1e-13 to 1e-11, contradictions leave 1e-3 and more.
CONSISTENCY_TOL = 1e-9
# A hard constraint whose UV size is below this fraction of its size without the rows has
# collapsed: homogeneous rows C z = 0 always admit the collapsed solution, which is how
# contradictory angles (60 + 60 != 90) or a chain marked both line and circle show up.
COLLAPSE_TOL = 1e-6

# Real rows of the complex-linear rows (two per row) up to which they join the dense Schur
# complement; beyond it they go into the KKT matrix (the n x K dense block and the K x K
# eigendecomposition dominate: a 384-row kept region on a 26k-vertex island took 3.4 s by
# Schur, 0.5 s by KKT). Real rows (lines, locks) always use the Schur complement.
SCHUR_MAX_ROWS = 200
# Free vertices touched by rows up to which the rows-last path (`ConstrainedQuadratic`
# made by `refactoring(..., border=True)`) applies: its dense part (the factor's last t
# columns, a QR of 2t x (2t - rows) reals) grows as t^3.
BORDER_MAX_VERTICES = 1000
# Memory the dense Schur blocks may take, GiB (refused with a clear error beyond).
SCHUR_MAX_GIB = 4.0



# dtypes whose trailing block `_trailing_holds` has checked once in this process
_TRAILING_CHECKED: set = set()


def _trailing_holds(factor, A, L, pivots) -> bool:
    """True when L (t,t), read from the factor's memory (`CholmodFactor.trailing`), is the
    factor's own trailing block; checked once per process and dtype, since the reading
    depends on how this CHOLMOD build lays out its struct. With P A P^T = L_full L_full^H
    and w = [0; u], x = P^T L_full^-H w gives (A x)[pivots] = L_full w = [0; L u], as
    L_full is lower triangular. A misread block is off by O(|A| |x|); a true one by
    rounding, bounded here by 1e-8 |A|_inf |x|_inf (back-substitution is backward stable).
    """
    if A.dtype in _TRAILING_CHECKED:
        return True
    n, t = A.shape[0], len(L)
    u = np.linspace(1.0, 2.0, t)
    w = np.zeros(n, dtype=A.dtype)
    w[n - t:] = u
    x = factor.backward(w)
    r = (A @ x)[pivots]
    r[n - t:] -= L @ u
    scale = abs(A).sum(axis=1).max() * np.abs(x).max()
    if not np.abs(r).max() <= 1e-8 * scale:
        return False
    _TRAILING_CHECKED.add(A.dtype)
    return True


def _positions(index, n: int) -> np.ndarray:
    """(n,) int64: position of each of 0..n-1 in `index` (distinct), -1 elsewhere."""
    where = np.full(n, -1, dtype=np.int64)
    where[index] = np.arange(len(index))
    return where


def _vertex_part(M, axis: int, where, fmt: str):
    """M's columns (axis 1) or rows (axis 0) v with where[v] >= 0, renumbered where[v], as
    csc or csr: ``M[:, index]`` (``M[index]``) for the index `where` numbers, by one pass
    over M's few entries (the rows' blocks) instead of scipy's fancy indexing, whose fixed
    costs dominate on these; every stored entry kept."""
    import scipy.sparse as sp
    if sp.isspmatrix_csr(M) and M.has_canonical_format:
        # one entry per (row, column) already: its triplets read off, no coo conversion
        # (the entries are sorted below, so their order here does not matter)
        row = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
        col, data = M.indices, M.data
    else:
        coo = sp.coo_matrix(M)
        coo.sum_duplicates()                 # canonical: one entry per (row, column)
        row, col, data = coo.row, coo.col, coo.data
    major = col if axis == 1 else row
    new = where[major]
    keep = new >= 0
    count = int(where.max(initial=-1)) + 1
    if axis == 1:
        rows, cols, shape = row[keep], new[keep], (M.shape[0], count)
    else:
        rows, cols, shape = new[keep], col[keep], (count, M.shape[1])
    # the compressed arrays directly (the few entries sorted by major, then minor index)
    outer, inner = (cols, rows) if fmt == "csc" else (rows, cols)
    order = np.lexsort((inner, outer))
    indptr = np.zeros((shape[1] if fmt == "csc" else shape[0]) + 1, dtype=np.int64)
    np.cumsum(np.bincount(outer, minlength=len(indptr) - 1), out=indptr[1:])
    return compressed_matrix(fmt, data[keep][order], inner[order].astype(np.int64),
                             indptr, shape)


def _free_blocks(H, fi, bi) -> tuple:
    """(H_ff, H_fb): H's blocks on the free rows fi and the free (fi) and pinned (bi)
    columns, csc, ``H[fi][:, fi].tocsc()`` and ``H[fi][:, bi].tocsc()`` entry for entry.

    H : (N,N) csr; fi : (nf,) sorted int64; bi : (k,) int64 in the pins' order. With
    canonical indices both come from one transposition of H (its csc: columns with sorted
    rows) by index arithmetic: scipy's two fancy indexings and two conversions are most of
    a one-off set-up on a small island."""
    if not H.has_canonical_format:
        rows = H[fi]
        return rows[:, fi].tocsc(), rows[:, bi].tocsc()
    Hc = H.tocsc()
    N, itype = H.shape[0], Hc.indices.dtype
    new = _positions(fi, N)
    row = new[Hc.indices]
    col = np.repeat(new, np.diff(Hc.indptr))
    ff = (row >= 0) & (col >= 0)
    indptr = np.zeros(len(fi) + 1, dtype=itype)
    np.cumsum(np.bincount(col[ff], minlength=len(fi)), out=indptr[1:])
    Hff = compressed_matrix("csc", Hc.data[ff], row[ff].astype(itype), indptr,
                            (len(fi), len(fi)))
    # the pinned columns in the pins' order, each column's free rows kept in order
    start, stop = Hc.indptr[bi].astype(np.int64), Hc.indptr[bi + 1].astype(np.int64)
    width = stop - start
    at = np.repeat(start - np.cumsum(width) + width, width) + np.arange(int(width.sum()))
    keep = row[at] >= 0
    at = at[keep]
    indptr = np.zeros(len(bi) + 1, dtype=itype)
    np.cumsum(np.bincount(np.repeat(np.arange(len(bi)), width)[keep], minlength=len(bi)),
              out=indptr[1:])
    Hfb = compressed_matrix("csc", Hc.data[at], row[at].astype(itype), indptr,
                            (len(fi), len(bi)))
    return Hff, Hfb


class FreeCut:
    """H's blocks on the free vertices, H_ff (nf,nf) and H_fb (nf,k) csc, cut out of any
    matrix of one csr pattern by one gather of its values each: the cut's index work (two
    fancy-index passes and a transposition, a sixth of a numeric refactorization at 200k
    vertices) is done once per pattern and pins, on the entries' positions.

    H : (N,N) csr with canonical (sorted, no duplicate) indices; pinned : (k,) int."""

    def __init__(self, H, pinned):
        import scipy.sparse as sp
        self.pinned = np.array(pinned, dtype=np.int64).ravel()
        self.indptr, self.indices = H.indptr.copy(), H.indices.copy()
        free = np.ones(H.shape[0], dtype=bool)
        free[self.pinned] = False
        fi = np.flatnonzero(free)
        # each entry's position + 1 as its value (exact in float64; + 1: no stored zero)
        position = sp.csr_matrix((np.arange(1.0, len(H.indices) + 1), self.indices.copy(),
                                  self.indptr.copy()), shape=H.shape)
        rows = position[fi]
        self._parts = tuple(self._part(rows[:, cols].tocsc())
                            for cols in (fi, self.pinned))

    @staticmethod
    def _part(block):
        """(gather, indices, indptr, shape) of one csc block of position values."""
        return (block.data.astype(np.int64) - 1, block.indices, block.indptr, block.shape)

    def matches(self, H, pinned) -> bool:
        """Whether H (csr) has this cut's pattern and `pinned` its pins."""
        pinned = np.asarray(pinned, dtype=np.int64).ravel()
        return (np.array_equal(pinned, self.pinned) and len(H.indices) == len(self.indices)
                and np.array_equal(H.indptr, self.indptr)
                and np.array_equal(H.indices, self.indices))

    def blocks(self, H):
        """(H_ff, H_fb) csc of H (csr, `matches`): H's values gathered, own index arrays (an
        in-place index operation on one block must not change the next)."""
        return tuple(compressed_matrix("csc", H.data[gather], indices.copy(), indptr.copy(),
                                       shape)
                     for gather, indices, indptr, shape in self._parts)


class ConstrainedQuadratic:
    """Factor H on the free vertices once, and the constraint blocks once; then `solve`.

    Parameters
    ----------
    H : (N,N) scipy.sparse Hermitian (real symmetric or complex), positive definite on the
        free vertices
    pinned : (k,) int the pinned vertices, in the order their positions `zc` are given
    C : (k,N) scipy.sparse complex rows (k may be 0)
    W : (N,kr) complex dense columns of the real rows (kr may be 0)
    sources : (k + kr,) names of the constraints the rows come from (for errors)
    factor : how H on the free vertices is factored: None (`linalg.factor_positive_definite`),
        a `linalg.Factor` of it to reuse, or a callable (H_ff, free indices) -> Factor
        (`ordered`: a given elimination order; `refactored`: an earlier factor of the same
        pattern)
    schur_max_rows : `SCHUR_MAX_ROWS` unless given (0: the KKT path for any complex row);
        for the Schur path only
    turning : the real rows' directions are chosen later through `line_rows` (free lines):
        every row then stays on the Schur complement (or the KKT matrix). Otherwise (the
        default) the rows are eliminated by substitution (`substitution.eliminate`): one
        factorization of the reduced system, none of H_ff unless `unconstrained` is called

    Made by `refactoring(..., border=True)` it tries the rows-last path first (LSCM's
    constrained solves, `_border_setup`).

    Attributes callers read: substituted (the rows eliminated), bordered (the rows-last
    path), use_kkt (the complex rows in a KKT matrix, not among `line_rows`' columns), k,
    kr, fi, bi, free, factor, cut (the `FreeCut` of H's blocks when made with ``previous``,
    else None).
    """

    def __init__(self, H, pinned, C=None, W=None, sources=(), factor=None,
                 schur_max_rows=None, turning=False):
        import scipy.sparse as sp
        self.N = H.shape[0]
        self.bi = np.asarray(pinned, dtype=np.int64).ravel()
        self.free = np.ones(self.N, dtype=bool)
        self.free[self.bi] = False
        if len(np.unique(self.bi)) != len(self.bi):
            raise ValueError("a vertex is pinned twice")
        self.fi = np.flatnonzero(self.free)
        given, H = H, sp.csr_matrix(H)
        previous = getattr(self, "_previous_arg", None)
        self.cut = None
        same = (previous is not None and getattr(previous, "_given", None) is given
                and np.array_equal(previous.bi, self.bi))
        # (factor, zc, L^-1 P rhs) of the previous problem's `unconstrained` on the same H
        # and pins: `pins_form`'s forward pass when its first pin set is that zc
        self._known_forward = None
        if same:                  # the previous problem's own H and pins: its blocks serve
            self.Hff, self.Hfb = previous.Hff, previous.Hfb
            self.cut = previous.cut
            self._known_forward = getattr(previous, "_pins_forward", None)
        elif previous is None:    # a one-off system: the direct cut costs less than a FreeCut
            self.Hff, self.Hfb = _free_blocks(H, self.fi, self.bi)
        else:                     # a round: the cut of the previous one, or one to pass on
            cut = getattr(previous, "cut", None)
            self.cut = cut if cut is not None and cut.matches(H, self.bi) else \
                FreeCut(H, self.bi)
            self.Hff, self.Hfb = self.cut.blocks(H)
        C = sp.csr_matrix((0, self.N), dtype=np.complex128) if C is None else sp.csr_matrix(C)
        if W is None:
            W = np.zeros((self.N, 0), dtype=np.complex128)
        elif sp.issparse(W):
            # a line's row touches two vertices: sparse columns keep the (N, kr) dense
            # block out of every product (0.6 GB at 200k vertices and 183 rows)
            W = sp.csr_matrix(W, dtype=np.complex128)
        else:
            W = np.asarray(W)
        self.C, self.W = C, W
        parts = [_positions(index, self.N) for index in (self.fi, self.bi)]
        self.Cf, self.Cb = (_vertex_part(C, 1, where, "csc") for where in parts)
        if sp.issparse(W):
            self.Wf, self.Wb = (_vertex_part(W, 0, where, "csr") for where in parts)
        else:
            self.Wf, self.Wb = W[self.fi], W[self.bi]
        self.sources = np.asarray(list(sources), dtype=object)
        self.k, self.kr = C.shape[0], W.shape[1]
        self._factor_arg, self._factor = factor, None
        self._H, self._schur_max_rows, self._plain = H, schur_max_rows, None
        self._given = given       # the matrix object passed: a next problem on it shares H's cut
        # an earlier reduced factor to refactor (`refactoring`), else None
        self._reduced_arg, self._reduced = getattr(self, "_reduced_arg", None), None
        self._product_arg = getattr(self, "_product_arg", None)
        self._product = None
        self.use_kkt = False
        nf = len(self.fi)
        self.Wa = np.zeros((nf, 0), dtype=np.complex128)
        self.Y = np.zeros((nf, 0), dtype=np.complex128)
        # real split: every row eliminated; complex: the complex rows eliminated, the
        # turning real rows on a Schur complement of the reduced system; else none
        self.real_split = False
        allowed = not getattr(self, "_multipliers_only", False)
        self.bordered = (allowed and getattr(self, "_border_arg", False) and not turning
                         and self.k + self.kr > 0 and self._border_setup())
        self.substituted = (allowed and self.k + self.kr > 0 and not turning
                            and not self.bordered and self._substitute(True))
        self.real_split = self.substituted
        if allowed and turning and self.k:
            self.substituted = self._substitute(False)
        if self.substituted and not self.real_split and self.kr:
            from .substitution import sparse_columns
            self._check_dense(self.kr)
            # W' = T^H W_f stays sparse (each line row touches two vertices and their
            # pivots): the products W'^H Y, W'^H y0 cost its non-zeros, not p x kr
            self.Wa = (self._Th @ sparse_columns(self.Wf)).tocsc()
            self.Y = np.asarray(self._reduced.solve(self.Wa.toarray())).reshape(
                self.Wa.shape)
        elif not self.substituted and not self.bordered:
            self._schur_setup(schur_max_rows)
        # leading columns of `line_rows` that never turn (the complex rows on the Schur path)
        self.fixed_columns = 0 if (self.substituted or self.use_kkt or self.bordered) \
            else 2 * self.k

    @classmethod
    def refactoring(cls, reduced_factor, *args, product=None, border=False, ordering=None,
                    previous=None, **kwargs) \
            -> "ConstrainedQuadratic":
        """`ConstrainedQuadratic(*args, **kwargs)` whose substituted reduced matrix T^H H T
        refactors `reduced_factor` (`linalg.Factor` of an earlier reduced matrix of the
        same rows on the same mesh: a reweighting round), reusing its symbolic analysis
        when the pattern is the same; it must not be used after. None: factored anew.

        product : the `reduced_product` of an earlier round (used when T and H_ff's
            pattern are the same), or True: build one (a complex H split real: the next
            rounds then form T^T H T by one gather, `substitution.ReducedProduct`); None:
            sparse products.
        border : try the rows-last path first (`_border_setup`): the rows' free vertices
            eliminated last in the factor of H_ff itself (complex Hermitian), the rows
            solved on the dense Schur complement of the others that the factor holds in its
            last columns. ``factor=`` may be one whose last pivots hold those vertices
            (`rows_last`: the same factor then serves `unconstrained`); otherwise one is
            made. Where it does not apply the other paths follow.
        ordering : the elimination order of the reduced unknowns of a system with the same
            rows, pins and pattern (`linalg.Factor.ordering` of its reduced factor), used
            when the reduced matrix is factored anew instead of a new minimum degree order;
            None: computed from the vertex graph; "reduced": the minimum degree order of the
            reduced matrix's own graph (`_matrix_ordering`: costlier to compute, cheaper to
            refactor, for a system refactored many times).
        previous : an earlier `ConstrainedQuadratic` on a matrix of the same pattern (a
            reweighting round): its `FreeCut` (`cut`) cuts H's free blocks when the pins
            are the same, else one is made for the next round; on the rows-last path its
            elimination of the rows serves when the rows restricted to the row vertices
            are the same. None: both made anew, H's blocks cut directly (no `cut`)."""
        quad = cls.__new__(cls)
        quad._previous_arg = previous
        quad._reduced_arg = reduced_factor
        quad._product_arg = product
        quad._border_arg = border
        quad._ordering_arg = ordering
        quad.__init__(*args, **kwargs)
        quad._previous_arg = None      # taken what it needed: no chain of earlier rounds kept
        return quad

    def reweighted(self, H, K, fresh: bool = False) -> "ConstrainedQuadratic":
        """This problem (substituted, real split) with the quadratic H (N,N) instead, the
        same rows, pins and elimination, and its reduced matrix K = T^T H_r T (p,p) csc
        given (`EdgeReduction`: a gather instead of the products and a new elimination).
        The reduced factor is refactored in place (its symbolic analysis kept when K has
        its pattern), so this problem must not be used after; fresh=True: K factored anew
        in its own order (`_matrix_ordering`, for a series of reweightings that follow),
        this problem left as it is."""
        import copy
        import scipy.sparse as sp
        if not self.real_split:
            raise ValueError("reweighted needs the rows eliminated on the real unknowns")
        new = copy.copy(self)
        # H's blocks on the free vertices are cut out only if a solve needs them (pins or
        # eliminated rows with values: `_hs_times`, `_pinned_terms`); a descent step on the
        # reduced unknowns needs K's factor alone (at 200k vertices the cuts and the split
        # matrix took 0.1 s per reweighting, a quarter of the refactorization)
        new._Hff = new._Hfb = new._Hs = None
        new._H, new._factor_arg, new._factor, new._plain = sp.csr_matrix(H), None, None, None
        new._pinned = None
        if fresh:
            from .linalg import factor_positive_definite
            new._reduced = factor_positive_definite(K, ordering=self._matrix_ordering(K))
        else:
            new._reduced = self._reduced.refactor(K)
        return new

    @property
    def Hff(self):
        """(nf,nf) csc H on the free vertices (cut from H when first asked for)."""
        if self._Hff is None:
            self._Hff = self._H[self.fi][:, self.fi].tocsc()
        return self._Hff

    @Hff.setter
    def Hff(self, value):
        self._Hff = value

    @property
    def Hfb(self):
        """(nf,k) csc H's free rows and pinned columns (cut from H when first asked for)."""
        if self._Hfb is None:
            self._Hfb = self._H[:, self.bi][self.fi].tocsc()
        return self._Hfb

    @Hfb.setter
    def Hfb(self, value):
        self._Hfb = value

    @property
    def factor(self):
        """The factor of H on the free vertices (`linalg.Factor`): the Schur path's, or on
        the substituted path the one `unconstrained` uses, made at its first use (unless
        given)."""
        if self._factor is None:
            factor = self._factor_arg
            if factor is None:
                factor = factor_positive_definite(self.Hff)
            elif callable(factor):
                factor = factor(self.Hff, self.fi)
            self._factor = factor
        return self._factor

    def _substitute(self, real: bool) -> bool:
        """Eliminate the hard rows by a change of variables (`substitution.eliminate`) and
        factor T^H H T once: real=True every row on the real unknowns x = [u_f; v_f] (real
        rows are real-linear), else the complex rows on z_f (complex-linear). False when a
        row component is too big for the dense elimination or the rows leave no unknown (the
        Schur/KKT path then)."""
        import scipy.sparse as sp
        from .substitution import eliminate, real_matrix, real_rows
        A = real_rows(self.Cf, self.Wf) if real else sp.csr_matrix(self.Cf)
        el = eliminate(A)
        if el is None or el.T.shape[1] == 0:
            return False           # too big, or nothing left to solve for (multipliers)
        T = sp.csr_matrix(el.T)
        Th = T.conj().T.tocsr()
        self._el, self._T, self._Th = el, el.T, Th
        self._Hs = None
        K = self._product(self.Hff) if real and self._product_wanted(T) else None
        if K is None:
            Hs = real_matrix(self.Hff) if real else sp.csr_matrix(self.Hff)
            self._Hs = Hs
            # csr products throughout; K is Hermitian to rounding and CHOLMOD reads one
            # triangle, so its conjugate transpose (a csc view, no copy) is handed over as
            # it is: symmetrising and converting had cost a third of the setup at 200k
            K = (Th @ (_structural(Hs) @ T)).conj().T
        previous = self._reduced_arg
        if previous is not None and previous.n == K.shape[0]:
            self._reduced = previous.refactor(K)
        else:
            given = getattr(self, "_ordering_arg", None)
            if isinstance(given, str) and given == "reduced":
                order = self._matrix_ordering(K)
            else:
                order = given if given is not None and len(given) == K.shape[0] else \
                    self._reduced_ordering(el, real)
            self._reduced = factor_positive_definite(K, ordering=order)
        return True

    def _product_wanted(self, T) -> bool:
        """Whether the reduced matrix comes from a `substitution.ReducedProduct` (complex H
        split real, and one asked for by `refactoring`): the given one if it fits T and
        H_ff's pattern, else one built now (kept in `reduced_product`)."""
        from .substitution import ReducedProduct
        given = self._product_arg
        if given is None or given is False or not np.iscomplexobj(self.Hff.data):
            return False
        self.Hff.sort_indices()
        if isinstance(given, ReducedProduct) and given.matches(T, self.Hff):
            self._product = given
        else:
            self._product = ReducedProduct(T, self.Hff)
        return True

    def _row_positions(self) -> np.ndarray:
        """(t,) int the free positions some row touches (columns of C_f, rows of W_f)."""
        import scipy.sparse as sp
        cols = np.flatnonzero(np.diff(self.Cf.indptr))
        W = self.Wf
        rows = (np.flatnonzero(np.diff(sp.csr_matrix(W).indptr)) if sp.issparse(W)
                else np.flatnonzero((np.asarray(W) != 0).any(axis=1)))
        return np.union1d(cols, rows)

    def _border_factor(self, J):
        """(factor, t, pivots): a CHOLMOD factor of H_ff whose last t pivots hold the free
        positions J (the given `factor` when its pivots do, else one made with J last,
        `last_order`), or None (another backend, or J spread over too many pivots)."""
        from .linalg import CholmodFactor, backend
        candidates = []
        if self._factor_arg is not None:
            candidates.append(lambda: self.factor)
        if backend() == "cholmod":
            candidates.append(lambda: factor_positive_definite(
                self.Hff, ordering=last_order(J)))
        for make in candidates:
            factor = make()
            pivots = factor.pivots() if isinstance(factor, CholmodFactor) else None
            if pivots is None:
                continue
            where = np.empty(len(pivots), dtype=np.int64)
            where[pivots] = np.arange(len(pivots))
            t = len(pivots) - int(where[J].min())
            if t <= BORDER_MAX_VERTICES:
                self._factor = factor
                return factor, t, pivots
        return None

    def _border_setup(self) -> bool:
        """The rows-last path (paper ch. 4.2 by block elimination, `refactoring`'s `border`).

        With P H_ff P^T = L L^H and the t row vertices q last, L_tt L_tt^H is the Schur
        complement S of the other vertices, and for any right-hand side w = L^-1 P rhs the
        energy is, up to a constant, ||L_tt^H y - w_t||^2 in the row vertices' values y
        (the others at their optimum for y; z = P^T L^-H [w_R; L_tt^H y]). The rows act on
        y only: substituted on its real unknowns (`substitution.eliminate` of the rows
        restricted to q, y = T eta + t0), the least-squares problem in eta is solved by one
        dense QR of L_tt^H T (2t x p) made here. One complex factorization of n unknowns
        instead of the real 2n of the substitution, and it is H_ff's own.

        False when it does not apply: H_ff real, no CHOLMOD, more than
        BORDER_MAX_VERTICES row vertices, a row component too big for the dense
        elimination, or rows leaving no unknown (the default paths then)."""
        import scipy.linalg as sla
        from .substitution import eliminate, real_rows
        J = self._row_positions()
        if (not np.iscomplexobj(self.Hff.data) or not 0 < len(J) <= BORDER_MAX_VERTICES):
            return False
        found = self._border_factor(J)
        if found is None:
            return False
        factor, t, pivots = found
        L = factor.trailing(t)
        if L is None or not _trailing_holds(factor, self.Hff, L, pivots):
            return False
        q = pivots[len(pivots) - t:]
        A = real_rows(self.Cf[:, q], self.Wf[q])
        el = self._previous_elimination(q, A)
        el = eliminate(A) if el is None else el
        if el is None or el.T.shape[1] == 0:
            return False
        B = L.conj().T
        M = np.block([[B.real, -B.imag], [B.imag, B.real]])   # L_tt^H on [Re y; Im y]
        Q, R = sla.qr(np.asarray((el.T.T @ M.T).T), mode="economic")
        self._border = (factor, q, B, M, el, Q, R)
        self._border_rows = (q, A)
        return True

    def _previous_elimination(self, q, A):
        """The `substitution.eliminate` of rows A (csr, on the real unknowns of the row
        vertices q) that `refactoring`'s ``previous`` made, when its rows-last path had the
        same q and A (a function of A alone); else None."""
        previous = getattr(self, "_previous_arg", None)
        rows = getattr(previous, "_border_rows", None)
        if rows is None or not np.array_equal(rows[0], q):
            return None
        B = rows[1]
        same = (A.shape == B.shape and np.array_equal(A.indptr, B.indptr)
                and np.array_equal(A.indices, B.indices) and np.array_equal(A.data, B.data))
        return previous._border[4] if same else None

    def _border_solve(self, rhs, dd, ee) -> np.ndarray:
        """(nf,) complex free vertices on the rows-last path (`_border_setup`) for the
        linear term rhs (nf,) with the pins moved over and the rows' right-hand sides dd
        (k,), ee (kr,); or (nf,m) for m columns of each, by one pass over the factor."""
        factor, q = self._border[:2]
        w, y, _ = self._border_forward(factor.forward(rhs), dd, ee)
        zf = factor.backward(w)
        zf[q] = y          # the rows' values as solved (the back-substitution rounds them)
        return zf

    def _border_forward(self, w, dd, ee):
        """(u, y, d) on the rows-last path from w = L^-1 P rhs (nf,) or (nf,m): the row
        vertices' values y (t,) or (t,m) minimising ||L_tt^H y - w_t||^2 under the rows,
        u = w with its last t rows replaced by L_tt^H y (then z_f = P^T L^-H u), and
        d = L_tt^H y - w_t, the rows' share of the energy (||d||^2 above the free one)."""
        import scipy.linalg as sla
        factor, q, B, M, el, Q, R = self._border
        t, nf = len(q), len(self.fi)
        dd, ee = np.asarray(dd), np.asarray(ee, dtype=np.float64)
        t0 = el.offset(np.concatenate([dd.real, dd.imag, ee]))
        wt = w[nf - t:]
        eta = sla.solve_triangular(R, Q.T @ (np.concatenate([wt.real, wt.imag]) - M @ t0))
        x = el.T @ eta + t0
        y = x[:t] + 1j * x[t:]
        u = w.copy()
        u[nf - t:] = B @ y
        return u, y, u[nf - t:] - wt

    def solve_pins(self, zcs) -> list:
        """[(N,) complex minimiser for each pin position zc (len(bi),) of zcs], the other
        terms zero (`lscm._rotated_solution`'s two): on the rows-last path by one pass over
        the factor for all of them, else `solve` each."""
        if not self.bordered:
            return [self.solve(zc=zc) for zc in zcs]
        Z = np.column_stack([self._pins(zc) for zc in zcs])
        wz = self.Wb.conj().T @ Z
        zf = self._border_solve(-(self.Hfb @ Z), -(self.Cb @ Z), -np.real(wz))
        return [self.full(zf[:, j], Z[:, j]) for j in range(Z.shape[1])]

    def pins_form(self, zcs, H=None):
        """(E, combine) of the minimisers x_j of `solve_pins` for the pin positions zcs
        (m of them, each (len(bi),)): E (m,m) real, E_jk = Re(x_j^H H x_k), and
        combine(a) the (N,) minimiser sum_j a_j x_j of real weights a (m,)
        (`lscm._rotated_solution`: x(psi) = cos psi x_1 + sin psi x_2).

        On the rows-last path from the factor's side: with u_j, d_j of `_border_forward`
        and w_j = L^-1 P rhs_j, x_j^H H x_k = d_j^H d_k - w_j^H w_k + zc_j^H H_bb zc_k (the
        free energy plus the rows' share), so one forward pass (one column when the pin
        sets are complex multiples of the first: w is complex-linear in them) and one
        backward pass of the combination, no product with H. Otherwise from `solve_pins`
        and H (N,N), by default this problem's."""
        Z = np.column_stack([self._pins(zc) for zc in zcs])
        if not self.bordered:
            H = self._H if H is None else H
            x = self.solve_pins(list(Z.T))
            Hx = [H @ v for v in x]
            E = np.array([[np.real(np.vdot(a, hb)) for hb in Hx] for a in x])
            return E, lambda a: sum(aj * xj for aj, xj in zip(a, x))
        factor, q = self._border[:2]
        W = self._pin_forward(factor, Z)
        wz = (self.Wb.T @ Z.conj()).conj()            # W_b^H Z without transposed copies
        u, y, d = self._border_forward(W, -(self.Cb @ Z), -np.real(wz))
        E = np.real(d.conj().T @ d - W.conj().T @ W + Z.conj().T @ (self._pinned_block() @ Z))

        def combine(a):
            a = np.asarray(a, dtype=np.float64)
            zf = factor.backward(u @ a)
            zf[q] = y @ a
            return self.full(zf, Z @ a)
        return E, combine

    def _pinned_block(self) -> np.ndarray:
        """(k,k) dense H_bb, H on the pinned vertices, read from H's pinned rows (two
        sparse fancy indexings cost more than the rest of a small island's pin solve)."""
        H, bi = self._H, self.bi
        where = _positions(bi, self.N)
        out = np.zeros((len(bi), len(bi)), dtype=H.dtype)
        for a, v in enumerate(bi):
            lo, hi = H.indptr[v], H.indptr[v + 1]
            cols = where[H.indices[lo:hi]]
            keep = cols >= 0
            np.add.at(out[a], cols[keep], H.data[lo:hi][keep])
        return out

    def _pin_forward(self, factor, Z) -> np.ndarray:
        """(nf,m) L^-1 P rhs_j for the pins' columns Z (k,m), rhs_j = -H_fb Z_j: one
        forward pass of the first column when the others are complex multiples of it."""
        first = Z[:, 0]
        norm = np.vdot(first, first)
        scale = np.array([np.vdot(first, c) / norm if norm else 0.0 for c in Z.T])
        if norm and np.array_equal(first[:, None] * scale, Z):
            known = getattr(self, "_known_forward", None)
            if known is not None and known[0] is factor and np.array_equal(known[1], first):
                return known[2][:, None] * scale     # `unconstrained`'s, the same H_fb zc
            return factor.forward(-(self.Hfb @ first))[:, None] * scale
        return factor.forward(-(self.Hfb @ Z))

    def _hs_times(self, t) -> np.ndarray:
        """(2nf,) real_matrix(H_ff) @ t for t = [t_u; t_v] (real split). Without the split
        matrix (`ReducedProduct`) from its columns where t is not zero (the eliminated
        unknowns): each row's non-zero terms in the same order as the whole product, so
        the same sums bit for bit."""
        if self._Hs is not None:
            return self._Hs @ t
        from .substitution import real_matrix
        nf = len(self.fi)
        cols = np.flatnonzero(t)
        vertices = np.unique(cols % nf)
        columns = self._Hff[:, vertices] if self._Hff is not None else \
            self._H[:, self.fi[vertices]][self.fi]
        part = real_matrix(columns)                          # (2nf, 2k)
        where = np.searchsorted(vertices, cols % nf) + (cols >= nf) * len(vertices)
        return part[:, where] @ t[cols]

    @property
    def reduced_product(self):
        """The `substitution.ReducedProduct` of the reduced matrix, or None (sparse
        products): the next round's `refactoring(..., product=)`."""
        return self._product

    def _reduced_ordering(self, el, real):
        """The elimination order of the reduced unknowns from the free vertices' graph
        (`substitution.reduced_order`) for CHOLMOD, or None (its own AMD; SuperLU keeps
        its minimum degree ordering)."""
        import scipy.sparse as sp
        from .linalg import backend
        from .substitution import reduced_order, vertex_order
        if backend() != "cholmod" or len(self.fi) < 2:
            return None
        order = vertex_order(self.Hff)
        if order is None:
            return None
        dependents = np.diff(sp.csc_matrix(el.T).indptr) - 1
        return reduced_order(order, el.kept, len(self.fi), real, dependents)

    @staticmethod
    def _matrix_ordering(K):
        """The minimum degree order of the reduced matrix K's own graph (`substitution.
        vertex_order` of K) for CHOLMOD, or None (SuperLU keeps its own). On the real
        unknowns of a real-weighted H (u and v coupled only by the rows) it keeps each
        coordinate's columns together, where the vertex order doubled interleaves u and v
        of a vertex, whose columns share no row, and splits the factor's supernodes
        (face-200k with the bench line: half as many supernodes, 10 % fewer entries, a
        numeric refactorization 14 % faster; its ordering takes 2.5 times the vertex
        graph's)."""
        from .linalg import backend
        from .substitution import vertex_order
        if backend() != "cholmod" or K.shape[0] < 2:
            return None
        return vertex_order(K)

    @property
    def reduced_factor(self):
        """The factor of the substituted reduced matrix (`linalg.Factor`), None without
        substitution: the next round's `refactoring` argument."""
        return self._reduced

    def _check_dense(self, dense_cols: int) -> None:
        """ConstraintError when the dense Schur blocks (Wa, Y and a product, complex, one
        column per row) would take more than SCHUR_MAX_GIB."""
        nf = len(self.fi)
        need = 3 * 16 * nf * dense_cols / 2 ** 30
        if need > SCHUR_MAX_GIB:
            from .errors import quoted
            names = sorted(set(self.sources))
            raise ConstraintError(
                f"the constraints {quoted(names)} of this island give {dense_cols} dense rows "
                f"on {nf} vertices (about {need:.1f} GiB): mark fewer or shorter lines, or "
                "split the island with seams", names)

    def _schur_setup(self, schur_max_rows):
        """The pinned-only factor plus the rows by a dense Schur complement, or the complex
        rows by a regularised KKT matrix (many rows) with the real ones on top."""
        import scipy.sparse as sp
        K = 2 * self.k + self.kr
        nf = len(self.fi)
        limit = SCHUR_MAX_ROWS if schur_max_rows is None else schur_max_rows
        self.use_kkt = 2 * self.k > limit
        self._check_dense(self.kr if self.use_kkt else K)
        factor = self.factor
        Wf = self.Wf.toarray() if sp.issparse(self.Wf) else self.Wf
        if self.use_kkt:
            self._kkt_setup()
            Wa = Wf
            inner = self._kkt_solve_columns
        else:
            Cd = np.asarray(self.Cf.conj().T.toarray())
            Wa = np.hstack([Cd, 1j * Cd, Wf])
            inner = factor.solve
        self.Wa = Wa
        if Wa.shape[1]:
            self.Y = np.asarray(inner(Wa)).reshape(nf, -1)

    @cached_property
    def S_pinv(self) -> np.ndarray:
        """(K,K) pseudo-inverse of the Schur complement S = Re(Wa^H Y) (positive
        semidefinite; dependent rows cut by rank)."""
        if not self.Wa.shape[1]:
            return np.zeros((0, 0))
        S = np.real(self.Wa.conj().T @ self.Y)
        S = (S + S.T) / 2
        w, Q = np.linalg.eigh(S)
        keep = w > 1e-12 * max(w.max(), 0.0)
        return (Q[:, keep] / w[keep]) @ Q[:, keep].T

    # ------------------------------------------------------------------ KKT (many rows)
    def _kkt_setup(self):
        self._kkt = RegularisedKKT(self.Hff.astype(np.complex128), self.Cf)

    def _kkt_solve(self, rhs, d):
        return self._kkt.solve(np.concatenate([rhs, d]))[:len(self.fi)]

    def _kkt_solve_columns(self, X):
        """The KKT solve of every column of X (homogeneous rows) as one block: one pass
        over the factors for all columns instead of one per column."""
        X = X.reshape(len(self.fi), -1)
        block = np.vstack([X, np.zeros((self.k, X.shape[1]), dtype=np.complex128)])
        return self._kkt.solve(block)[:len(self.fi)]

    # ------------------------------------------------------------------ solve
    def solve(self, r=None, zc=None, d=None, e=None) -> np.ndarray:
        """(N,) complex minimiser.

        r : (N,) complex linear term (default 0); zc : (len(bi),) pinned positions
        (default 0); d : (k,) complex right-hand sides of C (default 0); e : (kr,) real
        right-hand sides of the real rows (default 0). All-default gives the homogeneous
        problem (a step that keeps every constraint and pin).
        """
        zc = self._pins(zc)
        if self.bordered:
            return self.full(self._border_solve(*self._right_sides(r, zc, d, e)), zc)
        z0, ea, t = self._base(r, zc, d, e)
        zf = z0
        if self.Wa.shape[1]:
            mu = self.S_pinv @ (ea - np.real(self.Wa.conj().T @ z0))
            zf = z0 + self.Y @ mu
        zf = self._free_values(zf, t)
        if t is not None and self.kr and not self.real_split and \
                not self._real_rows_hold(zf, zc, np.ones(self.kr), e):
            return self._multiplier_path().solve(r, zc, d, e)
        return self.full(zf, zc)

    def _real_rows_hold(self, zf, zc, phases, e=None) -> bool:
        """Whether the Schur rows (turned by `phases`) hold to a tenth of CONSISTENCY_TOL
        of the UV diameter: on the complex rows' substitution, contradictory rows would
        leave their whole misfit on the real rows (the complex ones are exact by
        construction), so the caller's check would name only them."""
        z = np.empty(self.N, dtype=np.complex128)
        z[self.fi], z[self.bi] = zf, zc
        ee = np.zeros(self.kr) if e is None else np.asarray(e)
        res = np.abs(np.real(np.conj(phases) * (self.W.conj().T @ z)) - ee)
        diam = float(np.abs(z - z.mean()).max()) if len(z) else 0.0
        return bool(np.isfinite(res).all() and res.max(initial=0.0) <= 0.1 * CONSISTENCY_TOL *
                    max(diam, 1e-300))

    def _multiplier_path(self) -> "ConstrainedQuadratic":
        """The same problem with every row on the Schur complement (or KKT matrix), made
        once when needed: its least-squares compromise spreads a contradiction over all
        the rows involved, so `check_solution` names every constraint taking part."""
        if self._plain is None:
            plain = ConstrainedQuadratic.__new__(ConstrainedQuadratic)
            plain._multipliers_only = True
            factor = self._factor if self._factor is not None else self._factor_arg
            plain.__init__(self._H, self.bi, self.C, self.W, self.sources, factor,
                           self._schur_max_rows, turning=True)
            self._plain = plain
        return self._plain

    def _free_values(self, y, t) -> np.ndarray:
        """(nf,) complex free vertices from the reduced unknowns y and the offset t (the
        identity without substitution, t None)."""
        if t is None:
            return y
        x = self._T @ y + t
        if self.real_split:
            nf = len(self.fi)
            return x[:nf] + 1j * x[nf:]
        return x

    def _reduced_base(self, rhs, dd, ee):
        """(y0, ea, t) on the substituted path: the pins and the eliminated rows' right-hand
        sides give t (`substitution.Elimination.offset`), then (T^H H T) y0 = T^H (b - H t)
        by the one reduced factor; ea the Schur rows' right-hand sides (real split: none)."""
        if self.real_split:
            t = self._el.offset(np.concatenate([dd.real, dd.imag, ee]))
            b = np.concatenate([rhs.real, rhs.imag]) - self._hs_times(t)
            return self._reduced.solve(self._Th @ b), np.zeros(0), t
        t = self._el.offset(dd)
        y0 = self._reduced.solve(self._Th @ (rhs - self._Hs @ t))
        return y0, ee - np.real(self.Wf.conj().T @ t), t

    def _pins(self, zc) -> np.ndarray:
        return np.zeros(len(self.bi), dtype=np.complex128) if zc is None else np.asarray(zc)

    def _base(self, r, zc, d, e):
        """(z0, ea (K,), t): the minimiser without the Schur rows (the KKT rows included on
        that path) on the free vertices (t None) or in the reduced unknowns (t the offset of
        the substitution), and the Schur rows' right-hand sides with the pins moved over."""
        rhs, dd, ee = self._right_sides(r, zc, d, e)
        if self.substituted:
            return self._reduced_base(rhs, dd, ee)
        if self.use_kkt:
            return self._kkt_solve(rhs, dd), ee, None
        return self.factor.solve(rhs), np.concatenate([dd.real, dd.imag, ee]), None

    def _right_sides(self, r, zc, d, e):
        """(rhs (nf,), dd (k,), ee (kr,)): the linear term on the free vertices and the
        rows' right-hand sides, with what the pins zc contribute moved over."""
        nf = len(self.fi)
        hz, cz, wz = self._pinned_terms(zc)
        rhs = np.zeros(nf, dtype=np.complex128) if r is None else np.asarray(r)[self.fi]
        dd = np.zeros(self.k, dtype=np.complex128) if d is None else np.asarray(d)
        ee = np.zeros(self.kr) if e is None else np.asarray(e, dtype=np.float64)
        return rhs - hz, dd - cz, ee - wz

    def _pinned_terms(self, zc):
        """(H_fb zc, C_b zc, Re(W_b^H zc)): what the pins add to the right-hand sides, kept
        for the last zc (iterations and handle frames solve many times with the same pins)."""
        cached = getattr(self, "_pinned", None)
        if cached is not None and np.array_equal(cached[0], zc):
            return cached[1:]
        terms = (self.Hfb @ zc, self.Cb @ zc, np.real(self.Wb.conj().T @ zc))
        self._pinned = (np.array(zc, copy=True), *terms)
        return terms

    def full(self, zf, zc) -> np.ndarray:
        """(N,) complex layout from the free vertices' zf and the pins' zc, checked finite."""
        z = np.empty(self.N, dtype=np.complex128)
        z[self.fi] = zf
        z[self.bi] = zc
        if not np.isfinite(z).all():
            from .errors import non_finite
            raise non_finite(self.sources)
        return z

    def line_rows(self, group, zc=None, r=None):
        """The reduced problem of the real rows whose directions the caller chooses
        (`line_rows.LineRows`), built on this factor and its dense blocks.

        group : (kr,) int direction group of each real row (-1: never turns)
        zc : pinned positions; r : linear term (default 0)
        Returns LineRows over the Schur columns `Wa` (the complex rows' real parts first on
        the Schur path, never turning); its `solve(psi)` gives the free vertices.
        """
        if self.real_split:
            raise ValueError("line_rows needs the real rows on a Schur complement: "
                             "construct the ConstrainedQuadratic with turning=True")
        zc = self._pins(zc)
        z0, ea, t = self._base(r, zc, None, None)
        p = self.Wb.conj().T @ zc
        if t is not None:
            p = p + self.Wf.conj().T @ t
        group = np.asarray(group, dtype=np.int64)
        if self.fixed_columns:
            group = np.concatenate([np.full(self.fixed_columns, -1), group])
            p = np.concatenate([np.zeros(self.fixed_columns, dtype=np.complex128), p])
        rows = _FreeLineRows(None, self.Wa, z0, ea, group, p, Y=self.Y)
        if t is not None:
            rows.to_free = lambda y: self._free_values(y, t)
            rows.fallback = lambda zf, psi: None if self._real_rows_hold(
                zf, zc, rows.phases(psi)) else self._multiplier_path()._line_rows_at(
                    group, zc, r, psi, rows.active)
        return rows

    def _line_rows_at(self, group, zc, r, psi, active):
        """(nf,) the free vertices of `line_rows` at the directions psi with the columns
        `active` taking part (built once per zc and r)."""
        key = (np.array(zc, copy=True), None if r is None else np.array(r, copy=True))
        cached = getattr(self, "_lines_cached", None)
        if cached is None or not all(
                (a is None and b is None) or (a is not None and b is not None
                                              and np.array_equal(a, b))
                for a, b in zip(cached[0], key)):
            self._lines_cached = (key, self.line_rows(group, zc, r))
        rows = self._lines_cached[1]
        rows.active = np.r_[np.ones(self.fixed_columns, dtype=bool), np.asarray(active)]
        return rows.solve(psi)

    def unconstrained(self, r=None, zc=None) -> np.ndarray:
        """(N,) complex minimiser with the pins only (no rows), from the same factor."""
        nf = len(self.fi)
        zc = np.zeros(len(self.bi), dtype=np.complex128) if zc is None else np.asarray(zc)
        rhs = np.zeros(nf, dtype=np.complex128) if r is None else np.asarray(r)[self.fi]
        z = np.empty(self.N, dtype=np.complex128)
        factor, b = self.factor, rhs - self.Hfb @ zc
        x = None
        if r is None and hasattr(factor, "forward") and np.dtype(factor.dtype) == b.dtype:
            # in two halves (the same numbers as `solve`): a constrained problem on this H
            # and pins (`refactoring(..., previous=)`) reuses the first in `pins_form`
            w = factor.forward(b)
            x = factor.backward(w)
            if np.logical_and.reduce(np.isfinite(x)):
                self._pins_forward = (factor, zc.copy(), w)
            else:
                x = None                 # `solve` names the fault
        z[self.fi] = factor.solve(b) if x is None else x
        z[self.bi] = zc
        return z

    def row_residuals(self, z, d=None, e=None, phases=None) -> np.ndarray:
        """(k + kr,) |C z - d| and |Re(W^H z) - e| per row; `phases` (kr,) turns the real
        rows as solved (`line_rows`: e^{i psi} of each row's group)."""
        dd = np.zeros(self.k) if d is None else np.asarray(d)
        ee = np.zeros(self.kr) if e is None else np.asarray(e)
        wz = self.W.conj().T @ z           # (kr,) without copying W (it may be sparse)
        if phases is not None:
            wz = np.conj(np.asarray(phases)) * wz
        rc = np.abs(self.C @ z - dd)
        rw = np.abs(np.real(wz) - ee)
        return np.concatenate([rc, rw])


class PinnedQuadratic:
    """`ConstrainedQuadratic` without rows: minimise z^H H z - 2 Re(z^H r) with z_b = zc only
    (free LSCM, paper ch. 4.1: H_ff z_f = r_f - H_fb zc): the factor of
    ``ConstrainedQuadratic(H, pinned)`` (the same H_ff) and its `unconstrained(r, zc)` to
    rounding (numpy's complex products in H_fb zc may round a last bit differently).

    The blocks are cut from H's csr arrays by index arithmetic: H_ff goes to the factor as
    csc (its csr arrays conjugated: H is Hermitian entry by entry) and H_fb zc is a sum over
    the few pinned columns; no substitution, no row bookkeeping, no scipy slicing (each
    fancy index is a few format conversions, most of the set-up on a small mesh).

    H : (N,N) scipy.sparse csr (or convertible) Hermitian, positive definite on the free
        vertices, indices sorted; pinned : (k,) int. Attributes: N, bi, fi, free, factor.
    """

    def __init__(self, H, pinned):
        import scipy.sparse as sp
        if not (sp.issparse(H) and H.format == "csr"):
            H = sp.csr_matrix(H)
        H.sort_indices()
        self.N = N = H.shape[0]
        self.bi = np.asarray(pinned, dtype=np.int64).ravel()
        self.free = np.ones(N, dtype=bool)
        self.free[self.bi] = False
        self.fi = np.flatnonzero(self.free)
        nf = len(self.fi)
        if nf + len(self.bi) != N:      # fewer vertices cleared than pins given
            raise ValueError("a vertex is pinned twice")
        new = np.full(N, -1, dtype=np.int64)
        new[self.fi] = np.arange(nf)
        row = new[np.repeat(np.arange(N), np.diff(H.indptr))]
        col = new[H.indices]
        ff = (row >= 0) & (col >= 0)
        indptr = np.zeros(nf + 1, dtype=H.indptr.dtype)
        np.cumsum(np.bincount(row[ff], minlength=nf), out=indptr[1:])
        # csr of H_ff read as csc is its transpose, conj(H_ff) for a Hermitian H
        data = H.data[ff]
        data = np.conj(data) if np.iscomplexobj(data) else data
        Hff = compressed_matrix("csc", data, col[ff].astype(H.indices.dtype), indptr, (nf, nf))
        self.Hff = Hff
        fb = (row >= 0) & (col < 0)
        self._fb = (row[fb], H.indices[fb], H.data[fb])
        self.factor = factor_positive_definite(Hff)

    def _pinned_sum(self, zc) -> np.ndarray:
        """(nf,) H_fb zc, summed per row in column order as a csr product does."""
        rows, cols, data = self._fb
        z = np.zeros(self.N, dtype=np.complex128)
        z[self.bi] = zc
        prod = data * z[cols]
        nf = len(self.fi)
        return (np.bincount(rows, weights=prod.real, minlength=nf)
                + 1j * np.bincount(rows, weights=prod.imag, minlength=nf))

    def unconstrained(self, r=None, zc=None) -> np.ndarray:
        """(N,) complex minimiser with the pins (default 0) and linear term r (default 0)."""
        nf = len(self.fi)
        zc = np.zeros(len(self.bi), dtype=np.complex128) if zc is None else np.asarray(zc)
        rhs = np.zeros(nf, dtype=np.complex128) if r is None else np.asarray(r)[self.fi]
        z = np.empty(self.N, dtype=np.complex128)
        z[self.fi] = self.factor.solve(rhs - self._pinned_sum(zc))
        z[self.bi] = zc
        return z


# Explicit zeros of H take this fraction of its largest entry in the reduced product (below).
STRUCTURAL_ZERO = 2.0 ** -600


def _structural_value(H) -> float:
    """The value `_structural` gives the explicit zeros of H's real split (`real_matrix`):
    STRUCTURAL_ZERO of its largest entry, H (n,n) complex."""
    return STRUCTURAL_ZERO * float(max(np.abs(H.data.real).max(initial=0.0),
                                       np.abs(H.data.imag).max(initial=0.0)))


def _structural(H):
    """H with its explicit zeros set to STRUCTURAL_ZERO of its largest entry, for the
    product T^H H T: sparse products drop the entries that sum to zero, so the reduced
    matrix of an energy with exact zeros (LSCM's area terms cancel on interior edges for
    unit weights, not after reweighting) would change pattern between reweighting rounds
    and CHOLMOD would analyse it again. The value is absorbed exactly by every non-zero
    above 2^-547 of the largest (rounding), so only the zeros change."""
    zero = H.data == 0
    if not zero.any():
        return H
    H = H.copy()
    H.data[zero] = STRUCTURAL_ZERO * float(np.abs(H.data).max())
    return H


class _FreeLineRows(LineRows):
    """`LineRows` in the reduced unknowns of a substitution whose `solve` gives the free
    vertices (`to_free`: the identity without substitution)."""

    to_free = staticmethod(lambda y: y)
    # (free vertices, psi) -> None, or the free vertices of the multiplier path when the
    # rows did not hold (`ConstrainedQuadratic._real_rows_hold`)
    fallback = staticmethod(lambda zf, psi: None)

    def solve(self, psi: dict) -> np.ndarray:
        zf = self.to_free(super().solve(psi))
        other = self.fallback(zf, psi)
        return zf if other is None else other


def ordered(ordering):
    """Factor H_ff with this elimination order of all N vertices (its free vertices' part):
    `ConstrainedQuadratic`'s ``factor=`` for several matrices on one mesh graph."""
    order = np.asarray(ordering)
    return lambda Hff, fi: factor_positive_definite(Hff, ordering=np.argsort(order[fi]))


def last_order(last, order=None):
    """`linalg.factor_positive_definite`'s ``ordering=`` for H_ff (nf,nf) with the positions
    `last` moved to the end in their order there (the rows-last path: their Schur complement
    is then the factor's last columns): of `order` (nf,) when given, an (nf,) int array;
    else a callable making the AMD order of H_ff's graph from the lower triangle CHOLMOD
    is given (`linalg.amd_order`: the triangle built once for the order and the factor)."""
    last = np.asarray(last, dtype=np.int64)

    def moved(base):
        is_last = np.zeros(len(base), dtype=bool)
        is_last[last] = True
        return np.concatenate([base[~is_last[base]], base[is_last[base]]])
    if order is not None:
        return moved(np.asarray(order, dtype=np.int64))
    from .linalg import amd_order
    return lambda lower: moved(amd_order(lower))


def rows_last(vertices, ranks=None):
    """Factor H_ff with the free ones of `vertices` (all N vertices' indices; pins skipped)
    eliminated last (`last_order`): `ConstrainedQuadratic`'s ``factor=`` for a pinned-only
    problem whose factor the rows-last path of a constrained one
    (``refactoring(..., border=True)``) on the same vertices then reuses.
    ranks : (N,) position of each vertex in an elimination order to follow otherwise (as
    `ordered`: LinABF's vertex order), else the AMD order of H_ff. Without CHOLMOD, or below
    `linalg.DENSE_BELOW` unknowns, the vertices are not moved."""
    vertices = np.asarray(vertices, dtype=np.int64)

    def make(Hff, fi):
        from .linalg import DENSE_BELOW, backend
        pos = np.searchsorted(fi, vertices)
        pos = pos[(pos < len(fi)) & (fi[np.minimum(pos, len(fi) - 1)] == vertices)]
        order = None if ranks is None else np.argsort(np.asarray(ranks)[fi])
        if backend() == "cholmod" and len(fi) >= DENSE_BELOW and len(pos):
            order = last_order(pos, order)
        return factor_positive_definite(Hff, ordering=order)
    return make


def refactored(previous):
    """Refactor H_ff reusing the symbolic analysis of `previous`, a factor of a matrix with
    the same pattern (a reweighting round; `linalg.Factor.refactor`: `previous` must not be
    used after): `ConstrainedQuadratic`'s ``factor=``."""
    return lambda Hff, fi: previous.refactor(Hff)


def soft_penalty(C, weight, mu):
    """(N,N) sparse Hermitian sum_k w_k mu |c_k z|^2 of soft rows C (k,N) of unit norm:
    weight 1 weighs a row like one vertex's share of an energy whose matrix has mean
    diagonal mu."""
    return (C.conj().T @ C.multiply((mu * np.asarray(weight))[:, None])).tocsr()


def check_solution(z, z_free, residual, sources, rows, n_real: int, n_user_pins: int = 0,
                   exact: bool = False) -> None:
    """Refuse a constrained solve whose hard rows do not hold or that holds only collapsed.

    z : (N,) complex the constrained layout, z_free : (N,) the same problem without the rows
    residual : (K,) absolute residual of each hard row, sources : (K,) their constraint names
    rows : `rows.IslandRows` (hardness, supports, the lines each angle ties)
    n_real : vertices of the real island (the rest are hole fans); n_user_pins : UV pins
    exact : mention exact mode in the advice when one of the failing constraints has it

    Raises
    ------
    ConstraintError (`errors.contradiction`) naming the constraints whose rows miss by more
    than `CONSISTENCY_TOL` of the UV diameter, and the angles tying them; (`errors.collapse`)
    naming hard constraints whose UV size fell below `COLLAPSE_TOL` of their size without
    the rows, and the angles tying them.
    """
    from .errors import collapse, contradiction
    diam = float(np.abs(z[:n_real] - z[:n_real].mean()).max()) or 1.0
    res = np.asarray(residual, dtype=np.float64) / diam
    sources = np.asarray(sources, dtype=object)
    bad = sorted(set(sources[res > CONSISTENCY_TOL])) if len(res) else []
    bad += _ties(rows, bad)
    if bad:
        raise contradiction(bad, float(res.max()), n_user_pins,
                            exact and any(n in rows.exact for n in bad))
    collapsed = []
    for name in rows.names:
        vs = rows.support[name]
        if len(vs) < 2 or not rows.hard[name]:
            continue
        before = np.abs(z_free[vs] - z_free[vs].mean()).max()
        after = np.abs(z[vs] - z[vs].mean()).max()
        if after <= COLLAPSE_TOL * before:
            collapsed.append(name)
    collapsed += _ties(rows, collapsed)
    if collapsed:
        raise collapse(collapsed)


def _ties(rows, names) -> list[str]:
    """Hard angles tying a line in `names` that are not in it: they set its direction, so
    they are part of its contradiction."""
    return sorted({a for a, lines in rows.ties.items()
                   if (lines[0] in names or lines[1] in names)} - set(names))


class RegularisedKKT:
    """The KKT matrix K0 = [[H, C^H], [C, 0]] of an equality-constrained quadratic, factored
    once as [[H, C^H], [C, -delta I]] (SuperLU with pivoting; delta = 1e-10 of H's mean
    diagonal makes it nonsingular for dependent rows), and `solve(b)` refined against K0
    (the proximal method of multipliers removes the O(delta) bias). Shared by LSCM's many-row
    path and `ConstrainedQuadratic`."""

    def __init__(self, Hff, Cf):
        import scipy.sparse as sp
        k = Cf.shape[0]
        delta = 1e-10 * float(np.abs(Hff.diagonal()).mean())
        self.K0 = sp.bmat([[Hff, Cf.conj().T], [Cf, None]], format="csc")
        self.factor = factor_general((self.K0 - sp.block_diag(
            [sp.csc_matrix(Hff.shape), delta * sp.eye(k)])).tocsc())

    def solve(self, b):
        """One right-hand side (N,) or a block (N, k). Stops at a relative residual of
        1e-14 or when a step no longer halves the residual: on a 200k-vertex island the
        residual stalls at 2-7e-14 (rounding), and running all 20 steps regardless cost 21
        back-substitutions per solve (233 s for the dense columns of 183 line rows)."""
        x = self.factor.solve(b)
        scale = max(np.abs(b).max(), 1e-300)
        res = b - self.K0 @ x
        err = np.abs(res).max()
        for _ in range(20):
            if err <= 1e-14 * scale:
                break
            x_new = x + self.factor.solve(res)
            res_new = b - self.K0 @ x_new
            err_new = np.abs(res_new).max()
            if err_new >= err:
                break
            x, res, stalled = x_new, res_new, err_new > 0.5 * err
            err = err_new
            if stalled:
                break
        return x


class EdgeReduction:
    """The reduced matrix K = T^T H_r T of a substituted, real-split `ConstrainedQuadratic`
    (rows eliminated on x = [u; v], x = T y + t) as a linear function of edge weights, for
    H = sum_e w_e (d_a - d_b)(d_a - d_b)^T a real edge-weighted Laplacian
    (`MeshGeometry.edge_matrix`): with G = D_r T (D_r the (2E, 2nf) incidence of both
    coordinates on the free vertices), K = G^T diag(w, w) G, so each of K's entries is a
    fixed combination of the w_e, gathered by one sparse product (M (nnz K, E)) per set
    of weights instead of the triple product and a new elimination.

    system : the substituted real-split ConstrainedQuadratic; edges : (E,2) int, the edges
    of its H (every off-diagonal entry of H on one of them)."""

    def __init__(self, system, edges):
        import scipy.sparse as sp
        edges = np.asarray(edges, dtype=np.int64)
        nf, E = len(system.fi), len(edges)
        pos = np.full(system.N, -1, dtype=np.int64)
        pos[system.fi] = np.arange(nf)
        ends = pos[edges]                                   # (E,2), -1 on a pin
        rows, cols, vals = [], [], []
        for side, sign in ((0, 1.0), (1, -1.0)):
            keep = np.flatnonzero(ends[:, side] >= 0)
            for block in (0, 1):                            # u, then v
                rows.append(keep + block * E)
                cols.append(ends[keep, side] + block * nf)
                vals.append(np.full(len(keep), sign))
        D = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(2 * E, 2 * nf))
        G = sp.csr_matrix(D @ sp.csr_matrix(system._T))
        G.sum_duplicates()
        p = G.shape[1]
        lengths = np.diff(G.indptr)
        entry_row = np.repeat(np.arange(2 * E), lengths)
        # every ordered pair (i, j) of entries in one row of G: i repeated by its row length
        reps = lengths[entry_row]
        first = np.repeat(np.arange(G.nnz), reps)
        row = entry_row[first]
        start = np.repeat(np.cumsum(reps) - reps, reps)
        second = G.indptr[row] + (np.arange(len(first)) - start)
        key = G.indices[second].astype(np.int64) * p + G.indices[first]
        unique, slot = np.unique(key, return_inverse=True)   # csc order: column, then row
        self.M = sp.csr_matrix((G.data[first] * G.data[second], (slot, row % E)),
                               shape=(len(unique), E))
        self.indices = (unique % p).astype(np.int32)
        self.indptr = np.r_[0, np.cumsum(np.bincount(unique // p, minlength=p))].astype(
            np.int32)
        self.p = p

    def matrix(self, w):
        """(p,p) csc K for the edge weights w (E,) real."""
        import scipy.sparse as sp
        K = sp.csc_matrix((self.M @ np.asarray(w, dtype=np.float64), self.indices.copy(),
                           self.indptr.copy()), shape=(self.p, self.p))
        K.has_sorted_indices = True
        return K
