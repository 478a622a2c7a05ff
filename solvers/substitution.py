"""Hard equality rows eliminated by a change of variables (paper ch. 8.2).

Chapter 8.2 solves the constrained quadratics of LSCM and ARAP as KKT systems, symmetric but
indefinite, so no Cholesky factorization and no reuse of its symbolic analysis. Rows that
pin, merge or slide vertices can instead be eliminated: every x with A x = c is

    x = T y + t,    T (n,p) sparse, t = M c on the eliminated unknowns, 0 elsewhere,

and the quadratic x^T H x - 2 x^T b over y is (T^T H T) y = T^T (b - H t), positive
definite whenever H is on the unknowns (T has full column rank: it contains the identity on
the kept unknowns), so one Cholesky factorization serves every right-hand side.

The rows are split into the connected components of their shared unknowns (a line, a kept
shape, a rectangle with its sides). Per component with rows A_c (m_c, n_c) a QR
factorization with column pivoting A_c P = Q [R11 R12] of numerical rank r picks r unknowns
to eliminate (the pivot columns) and keeps the other n_c - r:

    x_dep = R11^-1 Q1^T c_c - R11^-1 R12 x_kept,

the reduced row echelon form of the rows for that choice, which is unique and as sparse as
the rows allow: a line vertex keeps one unknown, its position along the line, and depends
otherwise only on the line's offset; the vertices of a rigid group (a kept region or shape)
become z_v = a_v z_p + b_v z_q of two pivots. Dependent rows (a closed loop's last relation)
give no pivot and are dropped; for inconsistent rows x_dep is their least-squares solution,
so the rows' own residuals still show the contradiction.
"""
from __future__ import annotations

import numpy as np

# A pivot of R smaller than this fraction of the component's largest one is a dependent row
# (exact dependencies leave 1e-16 relative; the rows have unit norm).
RANK_TOL = 1e-10
# Entries of R11^-1 R12 below this fraction of the component's largest are rounding of a
# structural zero (a line's vertices do not depend on each other) and are dropped.
DROP_TOL = 1e-14
# Dense work (m_c * n_c * min(m_c, n_c), times 3 for complex rows) a component may take;
# beyond it `eliminate` returns None (a big kept region: the caller keeps its Schur/KKT
# path). Measured: QR with pivoting of a real 2000 x 1000 block (2e9) 0.34 s, complex 0.96 s.
MAX_COMPONENT_WORK = 2e9
# Entries (rows x unknowns) up to which `eliminate` cuts its blocks from a dense copy of the
# rows (8 MB): the rows-last path's rows on the row vertices' unknowns, not the whole island's.
DENSE_ROWS_ENTRIES = 10 ** 6


class Elimination:
    """x = T y + M_full c: the result of `eliminate`.

    Attributes
    ----------
    T : (n,p) scipy.sparse csr real, the kept unknowns' identity plus the eliminated ones'
        dependence on them
    M : (n_dep,m) scipy.sparse csr, the eliminated unknowns' particular part per row value
    dep : (n_dep,) int the eliminated unknowns, kept : (p,) int the kept ones
    n : unknowns in all
    """

    def __init__(self, T, M, dep, kept, n):
        self.T, self.M, self.dep, self.kept, self.n = T, M, dep, kept, n

    def offset(self, c) -> np.ndarray:
        """(n,) t for the right-hand sides c (m,), or (n,j) for j columns c (m,j): zero on
        the kept unknowns."""
        c = np.asarray(c)
        t = np.zeros((self.n,) + c.shape[1:], dtype=np.result_type(self.M.dtype, c.dtype))
        t[self.dep] = self.M @ c
        return t


def _components(A):
    """(row label (m,), column label (n,)) of the connected components of the rows through
    their shared columns; columns no row touches get -1."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    m, n = A.shape
    # the bipartite graph rows -> columns, one direction only (undirected components read
    # both): row r's columns are A's row r shifted past the m row nodes, csr as it is
    indptr = np.concatenate([A.indptr, np.full(n, A.indptr[-1], dtype=A.indptr.dtype)])
    G = sp.csr_matrix((np.ones(len(A.indices)), A.indices + m, indptr), shape=(m + n, m + n))
    _, label = connected_components(G, directed=False)
    col = label[m:].copy()
    col[np.bincount(A.indices, minlength=n) == 0] = -1
    return label[:m], col


def eliminate(A, max_work: float | None = None):
    """Eliminate the rows A x = c (module docstring).

    Parameters
    ----------
    A : (m,n) scipy.sparse, real or complex rows of about unit norm
    max_work : dense work limit per component (default `MAX_COMPONENT_WORK`)

    Returns
    -------
    `Elimination` with T (n,p) and M (n_dep,m) of A's dtype, or None when a component is
    beyond `max_work`.
    """
    import scipy.linalg as sla
    import scipy.sparse as sp
    A = sp.csr_matrix(A)
    max_work = MAX_COMPONENT_WORK if max_work is None else max_work
    m, n = A.shape
    rlab, clab = _components(A)
    # rows on few unknowns (the rows-last path's: the row vertices only): the blocks are
    # cut from one dense copy instead of two sparse fancy indexings each
    dense = A.toarray() if m * n <= DENSE_ROWS_ENTRIES else None
    order_r, order_c = np.argsort(rlab, kind="stable"), np.argsort(clab, kind="stable")
    labels = np.unique(rlab)
    rsplit = np.searchsorted(rlab[order_r], labels)
    dep_parts, x_parts, m_parts = [], [], []
    for s, lab in enumerate(labels):
        rows = order_r[rsplit[s]:(rsplit[s + 1] if s + 1 < len(labels) else m)]
        lo, hi = np.searchsorted(clab[order_c], [lab, lab + 1])
        cols = order_c[lo:hi]
        mc, nc = len(rows), len(cols)
        if nc == 0:
            continue                      # a row on no unknown (all its vertices pinned)
        if mc * nc * min(mc, nc) * (3 if np.iscomplexobj(A.data) else 1) > max_work:
            return None
        block = dense[np.ix_(rows, cols)] if dense is not None else A[rows][:, cols].toarray()
        Q, R, piv = sla.qr(block, mode="economic", pivoting=True)
        diag = np.abs(np.diag(R))
        r = int(np.count_nonzero(diag > RANK_TOL * diag[0])) if len(diag) else 0
        if r == 0:
            continue
        R11 = R[:r, :r]
        X = sla.solve_triangular(R11, R[:r, r:])
        X[np.abs(X) <= DROP_TOL * max(np.abs(X).max(initial=0.0), 1.0)] = 0.0
        Mc = sla.solve_triangular(R11, Q[:, :r].conj().T)
        dep_parts.append(cols[piv[:r]])
        x_parts.append((cols[piv[r:]], X))
        m_parts.append((rows, Mc))
    dtype = A.dtype
    dep = np.concatenate(dep_parts) if dep_parts else np.zeros(0, dtype=np.int64)
    is_dep = np.zeros(n, dtype=bool)
    is_dep[dep] = True
    kept = np.flatnonzero(~is_dep)
    index = np.full(n, -1, dtype=np.int64)
    index[kept] = np.arange(len(kept))
    ri, ci, vals = [kept], [np.arange(len(kept))], [np.ones(len(kept), dtype=dtype)]
    mi, mj, mv = [], [], []
    start = 0
    for d_cols, (k_cols, X), (rows, Mc) in zip(dep_parts, x_parts, m_parts):
        rr, cc = np.nonzero(X)
        ri.append(d_cols[rr])
        ci.append(index[k_cols[cc]])
        vals.append(-X[rr, cc])
        rr, cc = np.nonzero(Mc)
        mi.append(start + rr)
        mj.append(rows[cc])
        mv.append(Mc[rr, cc])
        start += len(d_cols)
    T = sp.csr_matrix((np.concatenate(vals).astype(dtype),
                       (np.concatenate(ri), np.concatenate(ci))), shape=(n, len(kept)))
    cat = (lambda parts, dt: np.concatenate(parts).astype(dt) if parts else
           np.zeros(0, dtype=dt))
    M = sp.csr_matrix((cat(mv, dtype), (cat(mi, np.int64), cat(mj, np.int64))),
                      shape=(len(dep), m))
    return Elimination(T, M, dep, kept, n)


def sparse_columns(W):
    """(n,k) scipy.sparse csc of the dense columns W (n,k) that touch few rows (lines,
    locks; W itself when already sparse): the rows are found first by one vectorised pass over the block (np.nonzero over
    all of it took 0.8 s for 183 columns at 200k vertices)."""
    import scipy.sparse as sp
    if sp.issparse(W):
        return sp.csc_matrix(W)
    W = np.asarray(W)
    touched = np.flatnonzero((W != 0).any(axis=1))
    part = sp.coo_matrix(W[touched])
    return sp.csc_matrix((part.data, (touched[part.row], part.col)), shape=W.shape)


def real_rows(Cf, Wf):
    """(2k + kr, 2nf) real rows on x = [u; v] of the complex rows Cf (k,nf) (Re and Im of
    c z: [Re c, -Im c] and [Im c, Re c]) and of the real rows Re(w^H z) of the columns
    Wf (nf,kr) ([Re w, Im w])."""
    import scipy.sparse as sp
    C = sp.coo_matrix(Cf)
    W = sparse_columns(Wf).tocoo()             # (nf,kr): row j of the result is its column j
    k, nf = C.shape
    kr = W.shape[1]
    # the six blocks' triplets at once (every stored entry kept, zeros included: the
    # pattern is the rows' structure), one sort into csr
    rows = np.concatenate([C.row, C.row, k + C.row, k + C.row, 2 * k + W.col, 2 * k + W.col])
    cols = np.concatenate([C.col, nf + C.col, C.col, nf + C.col, W.row, nf + W.row])
    vals = np.concatenate([C.data.real, -C.data.imag, C.data.imag, C.data.real,
                           W.data.real, W.data.imag]).astype(np.float64)
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * k + kr, 2 * nf))


def real_matrix(H):
    """(2n,2n) real symmetric [[Re H, -Im H], [Im H, Re H]] of Hermitian H (n,n): x^T Hr x =
    z^H H z for x = [u; v]; block diagonal for real H."""
    import scipy.sparse as sp
    H = sp.csr_matrix(H)
    if not np.iscomplexobj(H.data):
        return sp.block_diag([H, H], format="csr")
    return sp.bmat([[H.real, -H.imag], [H.imag, H.real]], format="csr")


def vertex_order(H):
    """(n,) int an approximate minimum degree elimination order of the graph of H (n,n)
    (cvxopt's AMD), or None without cvxopt."""
    try:
        import cvxopt
        import cvxopt.amd
    except ImportError:
        return None
    import scipy.sparse as sp
    from .linalg import amd_order
    low = sp.tril(sp.csr_matrix(H), format="coo")
    n = H.shape[0]
    return amd_order(cvxopt.spmatrix(1.0, low.row.astype(np.int64), low.col.astype(np.int64),
                                     (n, n)))


# A kept unknown on which more eliminated ones depend than this (a line's offset, a rigid
# group's two pivots) couples them all: it is eliminated last (as AMD does with dense rows).
DENSE_DEPENDENTS = 16


def reduced_order(order, kept, nf: int, real: bool, dependents=None) -> np.ndarray:
    """(p,) elimination order of the kept unknowns of an `Elimination` from the vertex
    order `order` (nf,): on x = [u; v] (real) both unknowns of a vertex in its place, one
    after the other; on z one per vertex; `dependents` (p,) the eliminated unknowns that
    depend on each kept one (columns of T less the identity): those above
    DENSE_DEPENDENTS last. The reduced matrix's graph is the vertex graph
    with each vertex doubled (plus the few couplings of the rows), so the vertex order
    serves it: ordering the doubled graph itself cost twice the vertex graph's AMD
    (face-200k: 0.7 s against 0.31 s), the rest of the analysis being the same."""
    rank = np.empty(nf, dtype=np.int64)
    rank[order] = np.arange(nf)
    kept = np.asarray(kept, dtype=np.int64)
    key = 2 * rank[kept % nf] + kept // nf if real else rank[kept]
    if dependents is not None:
        key = np.where(np.asarray(dependents) > DENSE_DEPENDENTS, key + 2 * nf, key)
    return np.argsort(key, kind="stable")


class ReducedProduct:
    """K = T^T Hr T, Hr = `real_matrix`(H) of a complex Hermitian H (n,n), on the fixed
    patterns of T (2n,p) and H (a reweighting round: the same rows, new weights), equal bit
    for bit to the sparse products ``(T^T @ (Hr @ T)).T`` with H's explicit zeros made
    structural (`constrained._structural`) and sorted: the rounds' feedback through the
    weights amplifies a last-bit difference of K to 1e-10 of the layout after a few rounds.

    A column a of K with one entry in T (a kept unknown on which nothing depends) whose
    vertex row of Hr meets only such unknowns is that row of Hr moved to new positions
    (each product is a single term times 1.0, exact): one gather, most of K. The other
    columns (the rows' vertices and their neighbours) are the same sparse products on
    their rows only, which compute each of those entries in the same order as the whole
    product. Their pattern is checked every round (a sum cancelling to zero drops an
    entry): `__call__` returns None when it changed.

    T : (2n,p) scipy.sparse real; H : (n,n) scipy.sparse csc complex, sorted indices.
    """

    def __init__(self, T, H):
        import scipy.sparse as sp
        from .constrained import _structural_value
        T = sp.csr_matrix(T)
        n, nh, p = H.shape[0], H.nnz, T.shape[1]
        self._T = (T.indptr.copy(), T.indices.copy(), T.data.copy())
        self._H = (H.indptr.copy(), H.indices.copy())
        self.shape = (p, p)
        # H's csr order (the one `real_matrix` works in) as positions of its csc data
        Hc = sp.csc_matrix((np.arange(nh, dtype=np.float64), H.indices, H.indptr),
                           shape=H.shape).tocsr()
        csr = Hc.data.astype(np.int64)
        crow = np.repeat(np.arange(n, dtype=np.int64), np.diff(Hc.indptr))
        ccol = Hc.indices.astype(np.int64)
        # unknowns whose T row is 1.0 at a column nothing else uses
        first = np.minimum(T.indptr[:-1], max(T.nnz - 1, 0))
        sigma = T.indices[first].astype(np.int64)
        ident = ((np.diff(T.indptr) == 1) & (T.data[first] == 1.0)
                 & (np.bincount(T.indices, minlength=p)[sigma] == 1))
        bad = np.bincount(crow, weights=~ident[ccol] | ~ident[ccol + n], minlength=n) > 0
        plain = ident & ~np.r_[bad, bad]
        colplain = np.zeros(p, dtype=bool)
        colplain[sigma[plain]] = True
        self._rest_setup(T, Hc, np.flatnonzero(~colplain))
        # Hr's entries in its four blocks: (row, column, value: a part of an entry of
        # H's csc data, in `__call__`'s values [Re h; Im h; -Im h; the rest's entries])
        keys, variables = [], []
        for ro, co, part in ((0, 0, 0), (0, n, 2), (n, 0, 1), (n, n, 0)):
            keep = plain[crow + ro]
            keys.append(sigma[crow[keep] + ro] * p + sigma[ccol[keep] + co])
            variables.append(csr[keep] + part * nh)
        Ra = self._rest_product(H, _structural_value(H))
        keys.append(np.repeat(self._A, np.diff(Ra.indptr)) * p + Ra.indices)
        variables.append(3 * nh + np.arange(Ra.nnz))
        key = np.concatenate(keys)
        order = np.argsort(key, kind="stable")
        key = key[order]
        index = np.int32 if max(len(key), p) < 2 ** 31 else np.int64
        self._indices = (key % p).astype(index)
        self._indptr = np.searchsorted(key, np.arange(p + 1, dtype=np.int64) * p).astype(
            index)
        self._source = np.concatenate(variables)[order]
        self._rest_pattern = (Ra.indptr.copy(), Ra.indices.copy())

    def _rest_setup(self, T, Hc, A):
        """What `_rest_product` needs, fixed by the patterns: the columns A of K, their
        rows of Th with the rows of Hr they meet renumbered, and those rows' vertices as
        a csr block of H (Hc: H's csr pattern holding the positions of its csc data)."""
        import scipy.sparse as sp
        n = Hc.shape[0]
        self._A, self._Tr = A, T
        Tha = T.T.tocsr()[A]
        rows = np.unique(Tha.indices)
        vertices = np.unique(rows % n)
        self._where = np.searchsorted(vertices, rows % n) + (rows >= n) * len(vertices)
        self._Tha = sp.csr_matrix((Tha.data, np.searchsorted(rows, Tha.indices),
                                   Tha.indptr), shape=(len(A), len(rows)))
        block = Hc[vertices]
        self._block = (block.indptr, block.indices, block.data.astype(np.int64),
                       block.shape)

    def _rest_product(self, H, structural: float):
        """The rows `_A` of Th @ (Hr' @ T) (Hr' with its zeros set to `structural`), csr
        sorted: each entry the same sums in the same order as in the whole product."""
        import scipy.sparse as sp
        indptr, indices, position, shape = self._block
        block = sp.csr_matrix((H.data[position], indices, indptr), shape=shape)
        part = real_matrix(block)[self._where]               # rows of Hr, in csr order
        zero = part.data == 0
        if zero.any():
            part.data[zero] = structural
        Ra = sp.csr_matrix(self._Tha @ (part @ self._Tr))
        Ra.sort_indices()
        return Ra

    def matches(self, T, H) -> bool:
        """Whether T and H have the patterns (and T the values) this product was built for."""
        import scipy.sparse as sp
        T = sp.csr_matrix(T)
        return (H.shape[0] == len(self._H[0]) - 1 and H.format == "csc"
                and all(np.array_equal(a, b) for a, b in zip(
                    (T.indptr, T.indices, T.data, H.indptr, H.indices), self._T + self._H)))

    def __call__(self, H):
        """(p,p) scipy.sparse csc K for H of the pattern built for, sorted indices; None
        when a sum of the other columns cancelled to zero (the pattern changed)."""
        import scipy.sparse as sp
        from .constrained import _structural_value
        structural = _structural_value(H)
        Ra = self._rest_product(H, structural)
        if not (np.array_equal(Ra.indptr, self._rest_pattern[0])
                and np.array_equal(Ra.indices, self._rest_pattern[1])):
            return None
        h = H.data
        data = np.concatenate([h.real, h.imag, -h.imag, Ra.data])[self._source]
        zero = data == 0                     # H's explicit zeros (the rest has none)
        if zero.any():
            data[zero] = structural
        K = sp.csc_matrix((data, self._indices, self._indptr), shape=self.shape)
        K.has_sorted_indices = True
        return K
