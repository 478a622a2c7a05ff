"""Real-linear constraint rows with directions the solver chooses (paper ch. 4.2, 8.2).

A hard straight line is the set of real rows Im(e^{-i psi}(z_j - z_0)) = 0, one per vertex j
of the chain after its first: the vertices lie on one line of direction psi, their positions
along it free. Lines tied by hard angles form a group whose directions turn together; a free
group's common rotation psi_g is chosen by the solver as the one of least energy.

With the rows as columns of W (Re(W^H z) = d) and z0 the minimiser of the quadratic
z^H H z - 2 Re(z^H r) without them, stationarity gives z = z0 + Y mu, Y = H^-1 W (one
back-substitution per column, once), and the real symmetric positive semidefinite system
S mu = d - Re(W^H z0), S = Re(W^H Y). Turning group g by psi_g multiplies its columns of W
and Y by e^{i psi_g}, so with G = W^H Y (K x K complex Hermitian, computed once) and
ph_k = e^{i psi_g(k)}

    S(psi) = Re(conj(ph) G ph),   r(psi) = d(psi) - Re(conj(ph) a),   a = W^H z0,
    energy rise  F(psi) = r^T S^+ r,

where a row through a pinned vertex has the right-hand side d_k = -Re(conj(ph_k) p_k)
(p_k = w_k^H z_pinned). F depends on all groups at once through the off-diagonal blocks of S,
so the directions are one small problem in as many unknowns as there are free groups,
solved by quasi-Newton descent with the exact gradient: by the envelope theorem (F is the
maximum over mu of 2 mu^T r - mu^T S mu)

    dF/dpsi_g = sum_{k in g} -2 mu_k Im(conj(ph_k) b_k) - 2 mu_k (Im(X) mu)_k,

with b = a + p and X = conj(ph) G ph. Every evaluation costs one K x K Cholesky factorization
(an eigendecomposition with a rank cut for dependent rows); Y and G are never recomputed. The start is the total
least-squares direction of each group in z0 (the rows that z0 misses least), and with at most
`SCAN_GROUPS` free groups each group's direction is first scanned on a grid of
`SCAN_POINTS` over [0, pi) (F has period pi: a line is undirected), as a guard against a
local minimum when a line fights its natural direction. The descent ends with Newton steps
on the exact gradient (its Jacobian by central differences): near the minimum F changes by
rounding only and BFGS's line search on F stalls with the gradient at ~1e-7 of the scale,
while the gradient itself stays accurate, so Newton resolves the directions to rounding.
"""
from __future__ import annotations

import numpy as np

# Free groups up to which each group's direction is scanned on a grid before the joint
# descent; beyond it the descent starts from the least-squares directions alone (a grid per
# group costs SCAN_POINTS eigendecompositions each: 20 free lines on a 99-vertex grid took
# over 60 s with a grid and golden section per group).
SCAN_GROUPS = 4
SCAN_POINTS = 24
# The descent stops when the gradient is below this fraction of the energy scale per radian.
GRADIENT_TOL = 1e-11
MAX_ITERATIONS = 200
# Newton steps after the quasi-Newton descent, and the step of their difference Hessian.
NEWTON_ITERATIONS = 4
NEWTON_STEP = 1e-5


class LineRows:
    """The reduced problem of real rows on top of a factored quadratic, for any directions.

    Parameters
    ----------
    solve : callable applying the (constrained) inverse of H to a block of columns, or None
        when `Y` is given
    W : (nf,K) complex columns of the real rows on the free vertices
    z0f : (nf,) complex minimiser without these rows
    d : (K,) float64 right-hand sides of the rows at psi = 0
    group : (K,) int direction group of each column, -1 for columns that never turn
    d_phase : (K,) complex w_k^H z_pinned of the columns that turn (their right-hand side
        turns with them), or None
    Y : (nf,K) the inverse applied to W when already computed (`ConstrainedQuadratic`)
    """

    def __init__(self, solve, W, z0f, d, group=None, d_phase=None, Y=None):
        self.Y = np.asarray(solve(W) if Y is None else Y).reshape(len(z0f), -1)
        Wh = _sparse_adjoint(W)
        self.G = np.asarray(Wh @ self.Y)
        self.a = np.asarray(Wh @ z0f).ravel()
        self.z0f = z0f
        self.K = W.shape[1]
        self.d = np.asarray(d, dtype=np.float64)
        self.group = np.full(self.K, -1) if group is None else np.asarray(group)
        self.turn = self.group >= 0
        self.p = np.zeros(self.K, dtype=np.complex128) if d_phase is None else \
            np.asarray(d_phase, dtype=np.complex128)
        self.active = np.ones(self.K, dtype=bool)     # the rows taking part

    def phases(self, psi: dict) -> np.ndarray:
        """(K,) e^{i psi_g} per column (1 for groups not in psi)."""
        ph = np.ones(self.K, dtype=np.complex128)
        for g, p in psi.items():
            ph[self.group == g] = np.exp(1j * p)
        return ph

    def evaluate(self, psi: dict):
        """(ph, mu, F) at the directions psi: multipliers and energy rise."""
        ph = self.phases(psi)
        X = np.conj(ph)[:, None] * self.G * ph[None, :]
        r = self.d.copy()
        r[self.turn] = -np.real(np.conj(ph[self.turn]) * self.p[self.turn])
        r -= np.real(np.conj(ph) * self.a)
        on = self.active
        S = np.real(X[np.ix_(on, on)])
        S = (S + S.T) / 2
        mu = np.zeros(self.K)
        mu[on] = _psd_solve(S, r[on])
        return ph, mu, float(r @ mu), X

    def gradient(self, psi: dict, groups):
        """(F, dF/dpsi_g for g in groups) by the envelope theorem (module docstring)."""
        ph, mu, F, X = self.evaluate(psi)
        b = self.a + self.p
        per_col = -2 * mu * np.imag(np.conj(ph) * b) - 2 * mu * (np.imag(X) @ mu)
        sums = np.bincount(self.group[self.turn], weights=per_col[self.turn],
                           minlength=max(groups, default=-1) + 1)
        return F, sums[list(groups)]

    def solve(self, psi: dict) -> np.ndarray:
        """(nf,) complex minimiser with the rows at the directions psi."""
        ph, mu, _, _ = self.evaluate(psi)
        return self.z0f + self.Y @ (ph * mu)     # Y diag(ph) mu without an (nf,K) temporary

    # ------------------------------------------------------------------ directions
    def start(self, groups) -> dict:
        """Per group the direction its rows would have in z0: the total-least-squares fit,
        psi minimising sum_k Re(e^{-i psi} b_k)^2, i.e. psi = (arg sum b_k^2 - pi) / 2."""
        b = self.a + self.p
        return {g: float((np.angle(np.sum(b[(self.group == g) & self.active] ** 2)) - np.pi)
                         / 2) for g in groups}

    def best_directions(self, groups, fixed=None) -> dict:
        """Directions of least energy rise for the free groups `groups`, the groups in
        `fixed` (dict) held at their given rotation. Returns {group: psi} for all of them."""
        from scipy.optimize import minimize
        groups = sorted(groups)
        fixed = dict(fixed or {})
        psi = {**fixed, **self.start(groups)}
        if not groups:
            return psi
        if len(groups) <= SCAN_GROUPS:
            grid = np.linspace(0, np.pi, SCAN_POINTS, endpoint=False)
            for g in groups:
                rises = [self.evaluate({**psi, g: psi[g] + t})[2] for t in grid]
                psi[g] = psi[g] + float(grid[int(np.argmin(rises))])
        x0 = np.array([psi[g] for g in groups])
        F0 = max(abs(self.evaluate(psi)[2]), 1e-300)

        def fun(x):
            F, grad = self.gradient({**fixed, **dict(zip(groups, x))}, groups)
            return F / F0, grad / F0
        res = minimize(fun, x0, jac=True, method="BFGS",
                       options={"gtol": GRADIENT_TOL, "maxiter": MAX_ITERATIONS})
        x = res.x if res.fun <= fun(x0)[0] else x0
        x = _newton_polish(lambda v: fun(v)[1], x)
        return {**fixed, **{g: float(v) for g, v in zip(groups, x)}}


def _newton_polish(grad, x):
    """Newton steps on the exact gradient until it is below GRADIENT_TOL: near a minimum F
    changes by rounding only, so BFGS's line search (on F) stops with the gradient at
    ~1e-7 of the energy scale, which resolves the directions to ~1e-8 only. The gradient
    stays accurate there; the Hessian is its central difference (step NEWTON_STEP: error
    NEWTON_STEP^2 ~ 1e-10 relative). A step is kept only if it lowers |gradient|."""
    g = grad(x)
    for _ in range(NEWTON_ITERATIONS):
        if np.abs(g).max() <= GRADIENT_TOL:
            break
        eye = np.eye(len(x)) * NEWTON_STEP
        Hs = np.array([(grad(x + e) - grad(x - e)) / (2 * NEWTON_STEP) for e in eye])
        Hs = (Hs + Hs.T) / 2
        try:
            c = np.linalg.cholesky(Hs)       # positive definite: a minimum's neighbourhood
        except np.linalg.LinAlgError:
            break
        step = -np.linalg.solve(c.T, np.linalg.solve(c, g))
        g_new = grad(x + step)
        if not np.abs(g_new).max() < np.abs(g).max():
            break
        x, g = x + step, g_new
    return x


def _psd_solve(S, r):
    """S^+ r for a symmetric positive semidefinite S: Cholesky while every pivot is above
    1e-10 of the largest (eight times cheaper than an eigendecomposition at K = 178), else
    the eigendecomposition with a rank cut at 1e-12 (dependent rows: a closed loop's last
    relations, a row whose vertices are all pinned)."""
    import scipy.linalg as sla
    if len(r) == 0:
        return np.zeros(0)
    try:
        c, low = sla.cho_factor(S, lower=True, check_finite=False)
        piv = np.diagonal(c) ** 2
        if piv.min() > 1e-10 * piv.max():
            return sla.cho_solve((c, low), r, check_finite=False)
    except np.linalg.LinAlgError:
        pass
    w, Q = np.linalg.eigh(S)
    keep = w > 1e-12 * max(w.max(initial=0.0), 0.0)
    return Q[:, keep] @ ((Q[:, keep].T @ r) / w[keep])


def _sparse_adjoint(W):
    """W^H as a sparse matrix when W (nf,K) is mostly zeros (a line's row touches two
    vertices: W^H Y then costs 2K^2 products instead of nf K^2), else as W^H dense."""
    import scipy.sparse as sp
    if sp.issparse(W):
        return W.conj().T.tocsr()
    nonzero = np.count_nonzero(W)
    if nonzero > W.size // 8:
        return W.conj().T
    return sp.csr_matrix(W.conj().T)
