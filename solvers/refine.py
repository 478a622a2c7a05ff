"""Flip-free symmetric-Dirichlet refinement of a parameterization.

ARAP with overlap prevention (paper ch. 6.3) ends flip-free but leaves the stiffened regions
compressed. This module descends the symmetric Dirichlet energy from such a start without
ever letting a triangle fold.

Complex notation as in arap.py: per face T the map's Jacobian has the holomorphic and
antiholomorphic parts a = dz/dw, b = dz/dw_bar (`MeshGeometry.complex_derivatives`), so its
singular values are s1 = |a| + |b|, s2 = |a| - |b| (signed), det J = |a|^2 - |b|^2 and, with
alpha = |a|^2, beta = |b|^2, d = alpha - beta,

    E = sum_T A_T (s1^2 + s2^2 + s1^-2 + s2^-2) = sum_T A_T 2 (alpha + beta) (1 + d^-2),

infinite when a triangle degenerates, so a descent that starts flip-free and never crosses
det J = 0 stays flip-free.

Method: a quadratic-proxy descent (Kovalsky, Galun and Lipman 2016). The proxy Hessian is
fixed, the cotangent Laplacian L (the Dirichlet part's Hessian up to a factor, constant in z),
so one factorization serves every iteration; the caller supplies it as `proxy_solve`, which
also projects on the island's linear constraints. Each iteration
1. takes the proxy step p = -L^{-1} grad E;
2. bounds the step length by a fraction of the largest flip-free one: along the line
   a(t) = a + t da, b(t) = b + t db, det J = |a(t)|^2 - |b(t)|^2 is quadratic in t and its
   smallest positive root bounds t (Smith and Schaefer 2015);
3. minimises E along the line below that bound (strong Wolfe point, Armijo safeguard), from
   six per-face arrays, without touching the mesh;
4. when the constraints allow it (`free_scale`), rescales the map optimally in closed form:
   E(s z) = s^2 D + s^-2 I is least at s^4 = I / D. ARAP (with or without overlap prevention)
   ends far from the SD-optimal scale on curved meshes, and a proxy step cannot fix the scale
   while a few near-degenerate triangles limit its length.
Onto hard rows from a layout that misses some (`descend_onto_rows`): a penalty continuation
SD + mu/2 |A x - c|^2 with mu raised geometrically, alternating a descent step that keeps
the misfit with the least-L_w step onto the rows (the misfit falls by (1 - t) along it, so
t = 1 lands on them), both under the same flip-free step bound, in a Laplacian reweighted
by the caller from the current singular values (a fixed L puts the whole correction next to
the rows and meets det J = 0 after a tiny fraction of each step).
No acceleration: the accelerated variant (Nesterov momentum with adaptive restart) reached
higher energies in 30 iterations on the shared meshes (measured), its extrapolated points
landing next to det J = 0, which forces restarts and tiny steps. The energies never
increase: every step is a line-search decrease, every rescaling an exact minimum.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import MeshError
from .mesh import MeshGeometry

# fraction of the largest flip-free step a refinement step may take. Along the step det J is
# quadratic in t with its first root at t_max; stopping at half of it keeps every triangle's
# det J at about half its value or more, so no triangle ends a step next to the barrier
# det J = 0, where its gradient would dominate (and shorten) the next proxy step. Smith and
# Schaefer (2015) start their search at 0.8-0.9; with 0.9 the descent alternated long and
# tiny steps and ended higher after more iterations (README, ARAP: face-200k SD 1.846 after
# 30 iterations against 1.760 after 21)
_MAX_STEP_FRACTION = 0.5
# the same bound for `move_toward`'s line searches towards a fixed target, and for
# `descend_onto_rows`, whose restoring steps must cover the misfit within `_REACH_BY`
# iterations from a thin start (a Tutte layout); its line searches accept the first point
# with |dE/dt| at most half the start's (the values before the refinement's were tightened).
# With the refinement's 0.5 and 0.1 instead, camelhead's 98-edge chain with a circle and a
# rectangle stopped after 50 steps with the rows missed by 8e-3 of the diameter (291 flips
# left), against on the rows and flip-free with 0.9 and 0.5 (numpy 1.26, with the metric's
# earlier s^-4 weights; arap.PROXY_EXPONENT)
_MOVE_STEP_FRACTION = _ROWS_STEP_FRACTION = 0.9
_ROWS_CURVATURE = 0.5
_ARMIJO = 1e-4
# strong-Wolfe fraction: the accepted point is then close to the line minimum (|dE/dt| at
# most a tenth of its start), nearly a smooth function of the data. With a loose test (0.5)
# it is the first of the bisection's points to pass, and which one passes flips on a
# near-tie: relabelling the mesh moved the refined layout by up to 8e-7 of its size
# (halftunnel) instead of 4e-14. A tighter test (0.01) converged slower on a pinned height
# field (exact line minima zigzag). Most steps end at the step bound anyway (the energy still
# descends there), so the test costs evaluations only at the few interior minima
_CURVATURE = 0.1
_LINE_EVALS = 40
_WINDOW = 5
# |dE/dt| / E below this is rounding: the map is stationary
_STATIONARY = 1e-13


@dataclass
class RefineInfo:
    """History of a refinement.

    energies : E after each accepted iterate, energies[0] at the start; non-increasing.
        In units of area (sum_T A_T (...)); divide by 4 * total area for the per-area mean
        that `metrics.distortion` reports (before its rescaling to 3D area).
    steps : step length t of each iteration along its proxy direction (0 for the initial
        rescaling when `free_scale`).
    iterations : iterations run.
    flipped : real faces with det J <= 0 at the end (0 when the start was flip-free).
    converged : stopped because the relative decrease fell below the tolerance.
    timings : seconds per phase (gradient, proxy solve, line search).
    """
    energies: list[float] = field(default_factory=list)
    steps: list[float] = field(default_factory=list)
    iterations: int = 0
    flipped: int = 0
    converged: bool = False
    timings: dict[str, float] = field(default_factory=dict)


class _Faces:
    """Per real face: area and the coefficients of a and b in the corner positions."""

    def __init__(self, geom: MeshGeometry, m_real: int):
        E = geom.flat_edges[:m_real]
        four_a = 2 * geom.double_areas[:m_real]
        self.F = geom.F[:m_real]
        self.area = geom.areas[:m_real]
        # a = sum_k z_k ca_k, b = sum_k z_k cb_k (MeshGeometry.complex_derivatives), as
        # sparse (m,n) operators: a matrix-vector product gathers and its adjoint scatters
        # several times faster than fancy indexing and bincount on large islands
        import scipy.sparse as sp
        if m_real == geom.m:
            # the mesh's own operators (the same entries): not a second copy of two (m,n)
            # complex matrices on a large island
            self.Da, self.Db = geom._derivative_operators
        else:
            rows = np.repeat(np.arange(m_real), 3)
            cols = self.F.ravel()
            shape = (m_real, geom.n)
            self.Da = sp.csr_matrix(((-1j * np.conj(E) / four_a[:, None]).ravel(),
                                     (rows, cols)), shape=shape)
            self.Db = sp.csr_matrix(((1j * E / four_a[:, None]).ravel(), (rows, cols)),
                                    shape=shape)
        self.DaH = self.Da.conj().T.tocsr()
        self.DbH = self.Db.conj().T.tocsr()

    def derivatives(self, z):
        return self.Da @ z, self.Db @ z

    def energy(self, a, b) -> float:
        """E of the faces with derivatives a, b; inf if any is degenerate or flipped."""
        alpha, beta = a.real * a.real + a.imag * a.imag, b.real * b.real + b.imag * b.imag
        d = alpha - beta
        if not (d > 0).all():
            return np.inf
        r = 1.0 / d
        return float((self.area * 2 * (alpha + beta) * (1 + r * r)).sum())

    def gradient(self, a, b) -> np.ndarray:
        """(n,) complex dE/du + i dE/dv = 2 dE/dz_bar.

        With alpha = a conj(a) and a linear in z: d alpha / d z_bar_k = a conj(ca_k), so
        2 dE/dz_bar_k = sum_T 2 A_T (f_alpha a conj(ca_k) + f_beta b conj(cb_k)),
        f = 2 (alpha + beta)(1 + d^-2): f_alpha, f_beta = 2 (1 + d^-2) -+ 4 (alpha + beta) d^-3.
        """
        alpha, beta = a.real * a.real + a.imag * a.imag, b.real * b.real + b.imag * b.imag
        r = 1.0 / (alpha - beta)
        common = 2 * (1 + r * r)
        cross = 4 * (alpha + beta) * r * r * r
        wa = 2 * self.area * (common - cross) * a
        wb = 2 * self.area * (common + cross) * b
        return self.DaH @ wa + self.DbH @ wb


class _Line:
    """E and dE/dt along a(t) = a + t da, b(t) = b + t db, from six (m,) arrays.

    With S = |a|^2 + |b|^2 and d = |a|^2 - |b|^2 = det J, both quadratic in t
    (S = S0 + S1 t + S2 t^2, likewise d), the energy is sum_T 2 A_T S (1 + d^-2) and
    dE/dt = sum_T 2 A_T (S' (1 + d^-2) - 2 S d' d^-3), so the line search never touches
    the mesh.
    """

    def __init__(self, area, a, b, da, db):
        aa = a.real * da.real + a.imag * da.imag
        bb = b.real * db.real + b.imag * db.imag
        a0, b0 = a.real * a.real + a.imag * a.imag, b.real * b.real + b.imag * b.imag
        a2, b2 = da.real * da.real + da.imag * da.imag, db.real * db.real + db.imag * db.imag
        self.w = 2 * area
        self.S = (a0 + b0, 2 * (aa + bb), a2 + b2)
        self.d = (a0 - b0, 2 * (aa - bb), a2 - b2)

    def _at(self, t):
        (S0, S1, S2), (d0, d1, d2) = self.S, self.d
        return S0 + t * (S1 + t * S2), d0 + t * (d1 + t * d2)

    def energy(self, t: float) -> float:
        S, d = self._at(t)
        if not (d > 0).all():
            return np.inf
        r = 1.0 / d
        return float((self.w * S * (1 + r * r)).sum())

    def slope(self, t: float) -> float:
        _, S1, S2 = self.S
        _, d1, d2 = self.d
        S, d = self._at(t)
        r = 1.0 / d
        r2 = r * r
        return float((self.w * ((S1 + 2 * t * S2) * (1 + r2)
                                - 2 * S * (d1 + 2 * t * d2) * r2 * r)).sum())

    def max_step(self) -> float:
        """Smallest t > 0 at which some face's det J vanishes (inf if none)."""
        return float(_smallest_positive_root(*self.d).min())


def symmetric_dirichlet(geom: MeshGeometry, z: np.ndarray, m_real: int | None = None) -> float:
    """E = sum_T A_T (s1^2 + s2^2 + s1^-2 + s2^-2) over the first `m_real` faces of z.

    Parameters
    ----------
    geom : MeshGeometry; z : (n,) complex UV; m_real : faces counted (default all)

    Returns
    -------
    float, area units; inf if a counted face is flipped or degenerate.
    """
    faces = _Faces(geom, geom.m if m_real is None else m_real)
    return faces.energy(*faces.derivatives(np.asarray(z, dtype=np.complex128)))


def symmetric_dirichlet_gradient(geom: MeshGeometry, z: np.ndarray,
                                 m_real: int | None = None) -> np.ndarray:
    """(n,) complex gradient dE/du + i dE/dv of `symmetric_dirichlet` (z flip-free)."""
    faces = _Faces(geom, geom.m if m_real is None else m_real)
    return faces.gradient(*faces.derivatives(np.asarray(z, dtype=np.complex128)))


def _smallest_positive_root(c0, c1, c2) -> np.ndarray:
    """Per entry the smallest t > 0 with c0 + c1 t + c2 t^2 = 0 (inf if none), c0 > 0."""
    disc = c1 * c1 - 4 * c0 * c2
    with np.errstate(divide="ignore", invalid="ignore"):
        # cancellation-free pair of roots: q = -(c1 + sign(c1) sqrt(disc)) / 2,
        # t1 = q / c2, t2 = c0 / q (real roots exist iff disc >= 0)
        root = np.sqrt(np.maximum(disc, 0.0))
        q = -0.5 * (c1 + np.where(c1 >= 0, root, -root))
        t1 = np.where(c2 != 0, q / c2, np.inf)
        t2 = np.where(q != 0, c0 / q, np.inf)
    t1 = np.where((disc >= 0) & (t1 > 0), t1, np.inf)
    t2 = np.where((disc >= 0) & (t2 > 0), t2, np.inf)
    return np.minimum(t1, t2)


def max_flip_free_step(a, b, da, db) -> np.ndarray:
    """(m,) per face the smallest t > 0 at which det J of a + t da, b + t db vanishes (inf if
    none): det J(t) = c0 + c1 t + c2 t^2 with c0 = |a|^2 - |b|^2 > 0,
    c1 = 2 Re(conj(a) da - conj(b) db), c2 = |da|^2 - |db|^2 (Smith and Schaefer 2015)."""
    return _smallest_positive_root(*_Line(np.zeros(len(a)), a, b, da, db).d)


def laplacian_proxy(geom: MeshGeometry, ground: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """proxy_solve for an unconstrained island: p = -L^{-1} g with vertex `ground` held
    (translation is the only null direction of the cotangent Laplacian L of a connected
    mesh). One real factorization, both coordinates by back-substitution."""
    from .linalg import factor_positive_definite
    keep = np.setdiff1d(np.arange(geom.n), [ground])
    factor = factor_positive_definite(geom.laplacian[keep][:, keep].tocsc())

    def proxy_solve(g):
        p = np.zeros(geom.n, dtype=np.complex128)
        p[keep] = -factor.solve(g[keep])
        return p
    return proxy_solve


def _line_minimum(line: _Line, e0: float, slope: float, t_max: float,
                  curvature: float = _CURVATURE):
    """Approximate minimiser of phi(t) = E along `line` on (0, t_max), phi'(0) = slope < 0:
    the first t found where |phi'| is below `_CURVATURE` |slope| (a strong Wolfe point), by
    bisection (geometric while the bracket spans decades: near det J = 0 the root can lie many
    decades below t_max) then regula falsi. Returns (t, phi(t)); t = 0 if no decrease."""
    hi = t_max
    if not np.isfinite(hi):
        # no face can flip along the line: grow a bracket until phi turns upwards
        hi = 1.0
        while line.slope(hi) < 0 and hi < 1e12:
            hi *= 4.0
    lo, d_lo = 0.0, slope
    d_hi = line.slope(hi)
    t = hi
    if d_hi > 0:
        for _ in range(_LINE_EVALS):
            if lo == 0.0 or hi > 8 * lo:
                t = np.sqrt(max(lo, hi * 1e-12) * hi)
            else:
                t = lo - d_lo * (hi - lo) / (d_hi - d_lo)
            d = line.slope(t)
            if abs(d) <= curvature * -slope:
                break
            if d < 0:
                lo, d_lo = t, d
            else:
                hi, d_hi = t, d
        else:
            t = lo if lo > 0 else t
    # Armijo safeguard (phi need not be convex along the line)
    while t > 0:
        et = line.energy(t)
        if et <= e0 + _ARMIJO * t * slope:
            return t, et
        t = t * 0.5 if t > 1e-14 * t_max else 0.0
    return 0.0, e0


def _optimal_scale(faces: _Faces, a, b) -> float:
    """s minimising E(s z) = s^2 D + s^-2 I (D, I the Dirichlet and inverse parts): s^4 = I/D."""
    alpha, beta = np.abs(a) ** 2, np.abs(b) ** 2
    dirichlet = (faces.area * (alpha + beta)).sum()
    inverse = (faces.area * (alpha + beta) / (alpha - beta) ** 2).sum()
    return float((inverse / dirichlet) ** 0.25)


def refine_symmetric_dirichlet(geom: MeshGeometry, z: np.ndarray,
                               proxy_solve: Callable[[np.ndarray], np.ndarray],
                               m_real: int | None = None, iterations: int = 30,
                               tolerance: float | tuple = 5e-4, free_scale: bool = False,
                               callback: Callable[[np.ndarray], None] | None = None,
                               ) -> tuple[np.ndarray, RefineInfo]:
    """Descend the symmetric Dirichlet energy from a flip-free map without flipping a face.

    Parameters
    ----------
    geom : MeshGeometry of the island; faces beyond `m_real` (virtual hole-filling faces)
        take no part in the energy or the flip test.
    z : (n,) complex flip-free start (u + iv per vertex).
    proxy_solve : g (n,) complex gradient dE/du + i dE/dv -> proxy step
        p = argmin_p Re(g^H p) + 1/2 p^H L p subject to the island's constraints in
        homogeneous form (so every iterate keeps satisfying them); `laplacian_proxy` is the
        unconstrained one.
    m_real : real faces (default all).
    iterations : maximum iterations.
    tolerance : fraction, or (fraction, window): stop when the last `window` (default
        `_WINDOW`, 5) iterations lowered E by less than the fraction of E per iteration on
        average (single steps can be tiny when one triangle nears det J = 0, and recover).
    free_scale : the island's constraints allow a uniform scaling about the centroid (none,
        or only scale-free ones such as `similar` features without pins): then the start and
        every iterate are also rescaled optimally, in closed form.
    callback : called with every accepted iterate z (n,) complex (progress, tests).

    Returns
    -------
    z : (n,) complex refined map; RefineInfo.

    Raises
    ------
    MeshError if the start has flipped or degenerate real faces (the energy is infinite there
    and no flip-free descent can start).
    """
    t_start = time.perf_counter()
    tolerance, window = tolerance if isinstance(tolerance, tuple) else (tolerance, _WINDOW)
    m_real = geom.m if m_real is None else m_real
    faces = _Faces(geom, m_real)
    z = np.array(z, dtype=np.complex128)
    a, b = faces.derivatives(z)
    e = faces.energy(a, b)
    if not np.isfinite(e):
        from .errors import listing
        bad = np.flatnonzero(np.abs(b) >= np.abs(a)).tolist()
        raise MeshError(f"refinement needs a flip-free start: faces {listing(bad)} are "
                        "flipped or have zero area (the distortion energy is infinite there); "
                        "start from a flip-free layout, e.g. unconstrained LSCM")
    info = RefineInfo(energies=[e])
    timings = {"gradient": 0.0, "proxy solve": 0.0, "line search": 0.0}

    def rescale(z, a, b, e):
        if not free_scale:
            return z, a, b, e
        s = _optimal_scale(faces, a, b)
        c = z.mean()
        z, a, b = c + s * (z - c), s * a, s * b
        return z, a, b, faces.energy(a, b)

    z, a, b, e = rescale(z, a, b, e)
    if free_scale:
        info.energies.append(e)
        info.steps.append(0.0)
        if callback is not None:
            callback(z)

    def step_from(y, ay, by, ey):
        """Proxy step from y with a flip-free line search: (z, a, b, E, t)."""
        t0 = time.perf_counter()
        g = faces.gradient(ay, by)
        t1 = time.perf_counter()
        p = proxy_solve(g)
        t2 = time.perf_counter()
        timings["gradient"] += t1 - t0
        timings["proxy solve"] += t2 - t1
        da, db = faces.derivatives(p)
        slope = float(np.vdot(g, p).real)          # directional derivative Re(g^H p)
        # stationary up to rounding (an isometry, say), or the proxy does not descend
        if not slope < -_STATIONARY * ey:
            return y, ay, by, ey, 0.0
        line = _Line(faces.area, ay, by, da, db)
        t, et = _line_minimum(line, ey, slope, _MAX_STEP_FRACTION * line.max_step())
        timings["line search"] += time.perf_counter() - t2
        return y + t * p, ay + t * da, by + t * db, et, t

    for it in range(1, iterations + 1):
        info.iterations = it
        z_new, a_new, b_new, e_new, t = step_from(z, a, b, e)
        if t == 0.0:
            info.converged = True
            break
        z, a, b, e = rescale(z_new, a_new, b_new, e_new)
        info.energies.append(e)
        info.steps.append(t)
        if callback is not None:
            callback(z)
        if it >= window and info.energies[-window - 1] - e <= window * tolerance * e:
            info.converged = True
            break
    info.flipped = int((np.abs(b) >= np.abs(a)).sum())
    timings["total"] = time.perf_counter() - t_start
    info.timings = timings
    return z, info


def move_toward(geom: MeshGeometry, z: np.ndarray, target: np.ndarray,
                m_real: int | None = None, free_scale: bool = False, rounds: int = 5
                ) -> np.ndarray:
    """Flip-free line searches of the symmetric Dirichlet energy from z towards `target`.

    Each round minimises E along z + t (target - z) for t below the largest flip-free step
    (as one refinement iteration does along its proxy step), then rescales optimally when
    `free_scale`. When z and target satisfy the same linear rows, so does every iterate
    (the segment between them does): a flip-free start far from the 3D metric (a Tutte
    layout) moves cheaply towards a low-distortion map that satisfies the rows but folds
    (the constrained ARAP map), as far as that is flip-free.

    Parameters
    ----------
    geom : MeshGeometry; z : (n,) complex flip-free start; target : (n,) complex;
    m_real : real faces (default all); free_scale : as in `refine_symmetric_dirichlet`;
    rounds : line searches (the target is fixed, so later rounds move less).

    Returns
    -------
    (n,) complex, flip-free, with E no higher than at z.
    """
    faces = _Faces(geom, geom.m if m_real is None else m_real)
    z = np.array(z, dtype=np.complex128)
    a, b = faces.derivatives(z)
    for _ in range(rounds):
        if free_scale:
            s = _optimal_scale(faces, a, b)
            c = z.mean()
            z, a, b = c + s * (z - c), s * a, s * b
        p = np.asarray(target, dtype=np.complex128) - z
        da, db = faces.derivatives(p)
        line = _Line(faces.area, a, b, da, db)
        e = faces.energy(a, b)
        slope = line.slope(0.0)
        if not slope < -_STATIONARY * e:
            break
        # t = 1 reaches the target: no point searching beyond it
        t, _ = _line_minimum(line, e, slope, min(_MOVE_STEP_FRACTION * line.max_step(), 1.0),
                             _ROWS_CURVATURE)
        if t == 0.0:
            break
        z, a, b = z + t * p, a + t * da, b + t * db
    return z


# the penalty weight of `descend_onto_rows` grows by at most this factor over its start
_MAX_GROWTH = 1e12
# iterations within which `descend_onto_rows` must reach the rows (measured: lion with the
# bench set 1, camelhead with a 98-edge line 1)
_REACH_BY = 50


class _PenaltyLine(_Line):
    """`_Line` plus the penalty mu/2 |A x(t) - c|^2 of rows that the step p satisfies at
    t = 1 (A (x + p) = c): the misfit is (1 - t) times the one at t = 0, so the penalty is
    mu/2 (1 - t)^2 R0^2 with R0^2 = |A x - c|^2."""

    def __init__(self, area, a, b, da, db, penalty: float):
        super().__init__(area, a, b, da, db)
        self.penalty = penalty                    # mu R0^2

    def energy(self, t: float) -> float:
        return super().energy(t) + 0.5 * self.penalty * (1.0 - t) ** 2

    def slope(self, t: float) -> float:
        return super().slope(t) - self.penalty * (1.0 - t)


@dataclass
class RowsInfo:
    """History of `descend_onto_rows`: energies (symmetric Dirichlet, area units) and the
    relative row misfits |A x - c| / diameter after every iterate (index 0 the start), the
    step lengths t (t = 1: the rows hold), iterations run, and whether the rows hold."""
    energies: list[float] = field(default_factory=list)
    misfits: list[float] = field(default_factory=list)
    steps: list[float] = field(default_factory=list)
    iterations: int = 0
    reached: bool = False


def descend_onto_rows(geom: MeshGeometry, z: np.ndarray, proxy, m_real: int | None = None,
                      iterations: int = 200, growth: float = 2.0, tolerance: float = 1e-12,
                      refine_tolerance: float = 5e-4) -> tuple[np.ndarray, RowsInfo]:
    """Carry a flip-free map that misses the island's hard rows A x = c onto them without
    flipping a face: a penalty continuation of the symmetric Dirichlet energy,

        minimise  E_SD(x) + mu_k / 2 |A x - c|^2,   mu_k = growth^k E_SD(x_0) / R_0^2

    (R = |A x - c|; the growth capped at `_MAX_GROWTH`). Each iteration takes two
    flip-free line searches (t below 0.9 of the Smith-Schaefer bound, so E_SD, a barrier,
    stays finite and no face flips), both in the proxy metric p^H L_w p of a Laplacian
    whose face weights follow the current map (`proxy.update`, the caller's choice):
    1. a descent step of E_SD that keeps the misfit (the proxy step of
       `refine_symmetric_dirichlet` with homogeneous rows): it relaxes what the last
       restoring step squeezed;
    2. the restoring step, the least-L_w move onto the rows
       p_r = argmin 1/2 p^H L_w p subject to A (x + p) = c, on t in (0, min(1, 0.9 t_flip)]:
       along it the misfit is (1 - t) R, so the penalty is exact on the line
       (`_PenaltyLine`) and t = 1 ends on the rows.
    Once the misfit is below `tolerance` of the map's diameter only the descent steps go on
(the refinement, in the same metric), until the last `_WINDOW` iterations lowered E_SD by
less than `refine_tolerance` of it per iteration on average, or `iterations`.

    Parameters
    ----------
    geom : MeshGeometry; z : (n,) complex flip-free start; m_real : real faces (default all)
    proxy : object with update(a, b) (the faces' derivatives (m_real,) complex: set the
        metric), descent(g) -> p (homogeneous rows, g the gradient (n,) complex) and
        restore(x, tolerance) -> (p_r (n,) complex, R = |A x - c| absolute), p_r None
        when R is at most `tolerance` times the diameter of x (on the rows: not taken)
    iterations : maximum iterations; growth : penalty factor per iteration;
    tolerance : relative misfit that counts as on the rows

    Returns
    -------
    (n,) complex flip-free map (on the rows to `tolerance` when info.reached), RowsInfo.

    Raises MeshError if the start is flipped or degenerate.
    """
    faces = _Faces(geom, geom.m if m_real is None else m_real)
    z = np.array(z, dtype=np.complex128)
    a, b = faces.derivatives(z)
    e = faces.energy(a, b)
    if not np.isfinite(e):
        raise MeshError("the row continuation needs a flip-free start")

    def relative(x, r):
        return r / (float(np.abs(x - x.mean()).max()) or 1.0)

    def search(p, penalty):
        da, db = faces.derivatives(p)
        line = _PenaltyLine(faces.area, a, b, da, db, penalty)
        t_max = _ROWS_STEP_FRACTION * line.max_step()
        if penalty:
            t_max = min(1.0, t_max)
        slope = line.slope(0.0)
        if not slope < -_STATIONARY * e:
            return 0.0, da, db
        return (_line_minimum(line, e + 0.5 * penalty, slope, t_max, _ROWS_CURVATURE)[0],
                da, db)

    proxy.update(a, b)
    proxy.update(a, b)
    p_r, res = proxy.restore(z, tolerance)
    mu0 = e / max(res * res, 1e-300)
    info = RowsInfo(energies=[e], misfits=[relative(z, res)])
    reach_by = _REACH_BY
    for it in range(1, iterations + 1):
        info.iterations = it
        on_rows = info.misfits[-1] <= tolerance or p_r is None
        p = proxy.descent(faces.gradient(a, b))
        t, da, db = search(p, 0.0)
        if t:
            z, a, b = z + t * p, a + t * da, b + t * db
            e = faces.energy(a, b)
        t_r = 0.0
        if not on_rows:
            t_r, da_r, db_r = search(p_r, mu0 * min(growth ** it, _MAX_GROWTH) * res * res)
            z, a, b = z + t_r * p_r, a + t_r * da_r, b + t_r * db_r
            e = faces.energy(a, b)
        if t == 0.0 and t_r == 0.0:
            break
        if not on_rows and it >= reach_by:
            break                           # not converging onto the rows: give up
        proxy.update(a, b)
        p_r, res = proxy.restore(z, tolerance)
        info.energies.append(e)
        info.misfits.append(relative(z, res))
        info.steps.append(t_r)
        if (on_rows and len(info.energies) > _WINDOW
                and info.energies[-_WINDOW - 1] - e <= _WINDOW * refine_tolerance * e):
            break
    info.reached = info.misfits[-1] <= tolerance
    return z, info
