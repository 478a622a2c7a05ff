"""The ARAP energy on a given flat reference, its two phases and overlap prevention
(paper ch. 6.1, 6.3, 7.2).

One energy serves both the parameterization and the deformation; only the reference
differs. Complex notation: z = u + iv per vertex; per face T the reference edges E_k
(opposite corner k, E_k = w_{k+2} - w_{k+1} of the reference corners w), the cotangent
weights c_k = cot(angle k) / 2 of the reference triangle, a face weight w_T and a frame
rotation r_T = exp(i theta_T):

    E(z, r) = sum_T w_T sum_k c_k |z_{k+2} - z_{k+1} - r_T E_k|^2
            = z^H L_w z - 2 Re(z^H B_w r) + const.

- `solvers/arap.py` (ch. 6): the reference is the 3D mesh, each face laid flat
  isometrically (`MeshGeometry.flat_edges`, 3D cotangents);
- `solvers/deform.py` (ch. 7.2): the reference is the current UV layout (its own edges and
  cotangents), so the layout itself is the minimiser until handles move.

Global phase (ch. 6.1.2): for fixed rotations, L_w z = B_w r (the divergence of the rotated
reference edges) under the caller's pins and rows, solved by `constrained.ConstrainedQuadratic`
on `laplacian(weight)` and `divergence(r, weight)`. Local phase (ch. 6.1.1): for fixed z, the
best unit r_T maximises Re(conj(r_T) S_T) with S_T = sum_k c_k conj(E_k) (z_{k+2} - z_{k+1}),
so r_T = S_T / |S_T| (the weighted 2x2 Procrustes; for a non-degenerate reference S_T is a
positive multiple of dz/dw, the closest similarity of the Jacobian). The formula also holds
for a reference triangle of zero area, which the deformation meets in degenerate layouts.
Neither phase increases E.

Overlap prevention (ch. 6.3), `prevent_overlaps`: while triangles are flipped against the
reference orientation, multiply their weight and solve again. Vertices the caller holds stay
where they are, so the reweighted problem is a Dirichlet problem on the others, solved either
by conjugate gradients preconditioned with the factor of the unweighted matrix (L^-1 L_w - I
has rank at most two per stiffened triangle, so few back-substitutions replace a
factorization per round) or, when every round re-iterates the rotations and so solves many
times with one matrix, with a factor of the reweighted matrix itself. A round changes the
weights of few faces, so the edge weights and the right-hand side are updated on those faces
only; and since a round only decides which faces to stiffen, it may stop its conjugate
gradients after a few steps (`OverlapSettings.round_cg`: each step lowers the round's energy,
so the layout still improves) as long as the layout it accepts is solved tightly. With
`OverlapSettings.window` a round first solves the few rings around its flips exactly, the
rest held, with a factor of that window's size (`_Window`): the stiffening's local response
then costs O(window), and one step on the whole island from there carries the far field.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np


def signed_double_areas(z: np.ndarray, F: np.ndarray) -> np.ndarray:
    """(m,) twice the signed area of each triangle of the complex layout z (n,), positive
    for counter-clockwise corners."""
    a, b, c = z[F[:, 0]], z[F[:, 1]], z[F[:, 2]]
    return np.imag(np.conj(b - a) * (c - a))


def _real_times_complex(A, x: np.ndarray) -> np.ndarray:
    """A @ x for a real sparse A and a complex x, as two real products: scipy would copy A
    to complex on every call."""
    return A @ x.real + 1j * (A @ x.imag)


class ARAPEnergy:
    """The ARAP energy of one triangle mesh on a fixed reference (module docstring).

    Parameters
    ----------
    geom : MeshGeometry of the mesh; only its topology is used (F, n, undirected edges,
        `edge_matrix`), so any vertex positions with the right count do
    E : (m,3) complex128 reference edges, E[f, k] = w_{k+2} - w_{k+1} of face f
    cotangents : (m,3) float64 cot of the reference angle at each corner
    orientation : (m,) float64 +1 / -1 the reference orientation of each face, 0 for faces
        that never count as flipped (degenerate references, virtual hole-filling faces)
    holomorphic : optional callable z (n,) -> (m,) dz/dw per face, for a reference without
        degenerate faces: S_T is a positive multiple of it, so the local phase takes its
        argument; the 3D mesh has that operator anyway (flip tests, refinement) and it saves
        building a second one
    derivatives : optional callable z (n,) -> (dz/dw, dz/dw_bar) (m,) each, for a reference
        without degenerate faces (`MeshGeometry.complex_derivatives` of the flat 3D faces):
        then `face_energies` is A_T ||J_T - R_T||_F^2 = 2 A_T (|a - r_T|^2 + |b|^2) from two
        products with (m, n) operators of 3 entries a row, instead of the 3m edge
        differences

    Face weights are arguments of the methods, not state: overlap prevention changes them
    and the callers keep them.
    """

    def __init__(self, geom, E: np.ndarray, cotangents: np.ndarray, orientation: np.ndarray,
                 holomorphic=None, derivatives=None):
        self.geom = geom
        self._holomorphic = holomorphic
        self._derivatives = derivatives
        self.F = geom.F
        self.n, self.m = geom.n, geom.m
        self.E = np.asarray(E, dtype=np.complex128)
        self.cotangents = np.asarray(cotangents, dtype=np.float64)
        self.orientation = np.asarray(orientation, dtype=np.float64)
        self._divergence_cache = None           # (weights, B_w) of the last `divergence`

    # ------------------------------------------------------------------ matrices
    def edge_weights(self, weight: np.ndarray) -> np.ndarray:
        """(E,) per undirected edge of geom, sum over its faces of w_T c_k."""
        return self.geom.cotangent_edge_weights(weight, cotangents=self.cotangents)

    @cached_property
    def _corner_edges(self) -> np.ndarray:
        """(m,3) int: the undirected edge of geom opposite each corner."""
        return self.geom._undirected[1].reshape(3, self.m).T

    def edge_weight_change(self, faces: np.ndarray, dweight: np.ndarray) -> np.ndarray:
        """(E,) the change of `edge_weights` when the weights of `faces` (k,) change by
        `dweight` (k,): O(k) work plus the output, for rounds that stiffen a few faces."""
        edges, change = self.edge_weight_terms(faces, dweight)
        return np.bincount(edges, weights=change, minlength=len(self.geom.edges))

    def edge_weight_terms(self, faces: np.ndarray, dweight: np.ndarray):
        """(edges (3k,), changes (3k,)): `edge_weight_change` as one term per corner of
        `faces` (k,), an edge repeated where two of the faces share it."""
        return (self._corner_edges[faces].ravel(),
                (dweight[:, None] * self._half_cotangents[faces]).ravel())

    def divergence_change(self, r: np.ndarray, faces: np.ndarray,
                          dweight: np.ndarray) -> np.ndarray:
        """(n,) complex change of `divergence(r, weight)` when the weights of `faces` (k,)
        change by `dweight` (k,)."""
        t = ((dweight * r[faces])[:, None] * self._scatter[1][faces]).ravel()
        plus = self.F[faces][:, [2, 0, 1]].ravel()
        minus = self.F[faces][:, [1, 2, 0]].ravel()
        n = self.n
        return (np.bincount(plus, weights=t.real, minlength=n)
                - np.bincount(minus, weights=t.real, minlength=n)
                + 1j * (np.bincount(plus, weights=t.imag, minlength=n)
                        - np.bincount(minus, weights=t.imag, minlength=n)))

    def laplacian(self, weight: np.ndarray):
        """(n,n) csc L_w, the weighted cotangent Laplacian of the reference."""
        return self.geom.edge_matrix(self.edge_weights(weight))

    @cached_property
    def _scatter(self):
        """(S, cE): the target edge terms t_k = c_k E_k of a face go to its corner k+2 with +
        and to corner k+1 with -; S (n, 3m) does that scatter as one sparse product (called
        every iteration and every overlap round)."""
        import scipy.sparse as sp
        F, m = self.F, self.m
        cols = np.arange(3 * m)
        plus = F[:, [2, 0, 1]].ravel()          # corner k+2 of entry (f, k)
        minus = F[:, [1, 2, 0]].ravel()         # corner k+1
        S = sp.csr_matrix((np.r_[np.ones(3 * m), -np.ones(3 * m)],
                           (np.r_[plus, minus], np.r_[cols, cols])), shape=(self.n, 3 * m))
        return S, self._half_cotangents * self.E

    @cached_property
    def _areas(self) -> np.ndarray:
        """(m,) reference areas |E_1 x E_2| / 2."""
        E = self.E
        return 0.5 * np.abs(np.imag(np.conj(E[:, 1]) * E[:, 2]))

    @cached_property
    def _half_cotangents(self) -> np.ndarray:
        """(m,3) c_k = cot_k / 2."""
        return 0.5 * self.cotangents

    @cached_property
    def edge_operator(self):
        """(3m, n) real: entry (f, k) of the product with z is z_{k+2} - z_{k+1}."""
        return self._scatter[0].T.tocsr()

    @cached_property
    def _rotation_operator(self):
        """(m, n) complex: row f of the product with z is S_f of the local phase."""
        import scipy.sparse as sp
        cE = np.conj(self._scatter[1])
        coeff = sp.diags(cE.ravel()) @ self.edge_operator        # (3m, n)
        rows = np.repeat(np.arange(self.m), 3)
        fold = sp.csr_matrix((np.ones(3 * self.m), (rows, np.arange(3 * self.m))),
                             shape=(self.m, 3 * self.m))
        return (fold @ coeff).tocsr()

    def divergence_matrix(self, weight: np.ndarray):
        """(n,m) complex csr B_w: column T holds w_T sum_k c_k E_k (e_{k+2} - e_{k+1}). For
        many global phases with one set of weights: a product with it costs a third of
        `divergence`'s scatter."""
        import scipy.sparse as sp
        S, cE = self._scatter
        rows = np.repeat(np.arange(self.m), 3)
        spread = sp.csr_matrix(((cE * weight[:, None]).ravel(), (np.arange(3 * self.m), rows)),
                               shape=(3 * self.m, self.m))
        return (S @ spread).tocsr()

    # ------------------------------------------------------------------ phases
    def divergence(self, r: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """(n,) complex B_w r, the right-hand side of the global phase for rotations r (m,).
        B_w is assembled from a fixed pattern and kept for the last weights seen: the
        local/global iterations solve many times with one set of weights (overlap rounds
        update their right-hand side on the changed faces, `divergence_change`)."""
        cached = self._divergence_cache
        if cached is None or not np.array_equal(cached[0], weight):
            indptr, indices, order = self._divergence_pattern
            coefficients = (weight[:, None] * self._vertex_terms).ravel()[order]
            import scipy.sparse as sp
            B = sp.csr_matrix((coefficients, indices, indptr), shape=(self.n, self.m))
            cached = self._divergence_cache = (np.array(weight, dtype=np.float64), B)
        return cached[1] @ np.asarray(r, dtype=np.complex128)

    @cached_property
    def _vertex_terms(self) -> np.ndarray:
        """(m,3) complex: the share of corner j in face T's column of B_1. The target edge
        term t_k = c_k E_k goes to corner k+2 with + and to corner k+1 with -, so corner j
        receives t_{j+1} - t_{j+2}."""
        cE = self._scatter[1]
        return cE[:, [1, 2, 0]] - cE[:, [2, 0, 1]]

    @cached_property
    def _divergence_pattern(self):
        """(indptr, indices, order): the csr pattern of B (n, m), entry (F[T, j], T), and
        where each (T, j) of `_vertex_terms` goes in its data (no entry repeats: a face
        has three different corners)."""
        import scipy.sparse as sp
        m = self.m
        M = sp.coo_matrix((np.arange(3 * m, dtype=np.float64),
                           (self.F.ravel(), np.repeat(np.arange(m), 3))),
                          shape=(self.n, m)).tocsr()
        return M.indptr, M.indices, M.data.astype(np.int64)

    def local_phase(self, z: np.ndarray) -> np.ndarray:
        """(m,) unit complex rotations minimising E for the layout z (n,) (faces whose S_T
        vanishes keep the identity). The face weight scales S_T and leaves r_T as it is."""
        z = np.asarray(z, dtype=np.complex128)
        S = self._rotation_operator @ z if self._holomorphic is None else self._holomorphic(z)
        mag = np.abs(S)
        return np.where(mag > 0, S / np.where(mag > 0, mag, 1.0), 1.0)

    def face_energies(self, z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(m,) unweighted sum_k c_k |z_{k+2} - z_{k+1} - r_T E_k|^2 per face, each term
        formed from differences (no cancellation: exactly 0 at the reference), or with
        `derivatives` from the Jacobian's parts a, b: sum_k c_k |dz_k|^2 is the Dirichlet
        energy A_T ||J||_F^2 of the linear map, and ||J - R||_F^2 = 2 (|a - r|^2 + |b|^2)
        for J h = a h + b conj(h), R h = r h."""
        if self._derivatives is not None:
            a, b = self._derivatives(np.asarray(z, dtype=np.complex128))
            d = a - r
            return (2.0 * self._areas) * (d.real * d.real + d.imag * d.imag
                                          + b.real * b.real + b.imag * b.imag)
        dz = _real_times_complex(self.edge_operator, np.asarray(z)).reshape(-1, 3)
        d = dz - r[:, None] * self.E
        return ((d.real ** 2 + d.imag ** 2) * self._half_cotangents).sum(axis=1)

    def energy(self, z: np.ndarray, r: np.ndarray, weight: np.ndarray) -> float:
        """E(z, r) with the face weights `weight` (m,)."""
        return float((self.face_energies(z, r) * weight).sum())

    def flipped(self, z: np.ndarray) -> np.ndarray:
        """(m,) bool faces whose orientation in z is opposite to the reference's (faces of
        zero area in z or of orientation 0 do not count)."""
        return signed_double_areas(z, self.F) * self.orientation < 0


# ------------------------------------------------------------------------ overlap prevention
@dataclass(frozen=True)
class OverlapSettings:
    """Overlap prevention (ch. 6.3).

    rounds : at most this many reweighting rounds (0 disables the prevention)
    stiffen : factor on the weight of a flipped triangle per round
    rotation_iterations : local/global rounds after each reweighted solve, the rotations
        re-fitted to the current layout first (0: the rotations stay as given)
    tolerance : relative energy decrease that ends those local/global rounds early
    cg_tolerance : relative residual of the conjugate-gradient solves; the rounds only decide
        which triangles to stiffen and the result is checked for flips as it is
    refactor : factor each round's reweighted matrix and solve directly (for many solves
        per round) instead of conjugate gradients on the unweighted factor
    round_cg : > 0 (conjugate gradients without rotation iterations only): each round
        takes at most this many conjugate-gradient steps, warm started at the previous
        round's layout, and only decides which faces to stiffen; when a round leaves no
        flip, the layout is solved to `final_cg_tolerance` for the weights reached and
        tested again (the rounds go on if that solution flips). 0: every round is solved
        to `cg_tolerance`
    final_cg_tolerance : relative residual of that confirming solve: tighter than the
        rounds', so the layout is a function of the weights reached to about 1e-9 of its
        size, not of how many steps a looser solve happened to stop after
    window : > 0 (with `round_cg` > 0): each round first solves the vertices within this
        many rings of its flipped faces exactly, the others held (`_Window`, a small
        factor), then takes its `round_cg` steps on the whole island from there; the layout
        accepted is confirmed by an exact solve for the weights reached (a factorization)
        instead of `final_cg_tolerance`. The window carries the round's local response, so
        one step per round does what three did without it
    exact_in_place : (with `window`) that exact solve refactors the preconditioner's own
        factor in place (the caller needs no factor of the unweighted matrix afterwards:
        its symbolic analysis and memory are reused), and the rounds after it, should its
        layout flip, are preconditioned by it
    accept_flip_free : (with `window`) a round's layout without flips is returned as it is,
        not solved exactly first: for a caller that only needs a flip-free start (the
        refinement); the exact solve stays for the last round when it leaves flips
    window_only : (fraction, most) (with `window`): a round that starts with at most this
        fraction of the faces flipped, and at most `most` faces (0: no such bound), skips
        its conjugate-gradient step (the window alone decides), while the previous round
        lowered the flip count; one that did not takes the step. The few flips left late
        are local, and the step on the island costs a back-substitution of the island's
        factor per round; many windows together hold so much boundary that they fold
        about as many faces as they unfold
    """
    rounds: int = 30
    stiffen: float = 2.0
    rotation_iterations: int = 0
    tolerance: float = 1e-8
    cg_tolerance: float = 1e-5
    refactor: bool = False
    round_cg: int = 0
    final_cg_tolerance: float = 1e-9
    window: int = 0
    exact_in_place: bool = False
    accept_flip_free: bool = False
    window_only: tuple = (0.0, 0)

    @property
    def windowed(self) -> bool:
        """Whether the rounds are `_windowed_rounds` (a window, inexact conjugate-gradient
        rounds, no refactoring, no rotation iterations)."""
        return (self.window > 0 and self.round_cg > 0 and not self.refactor
                and not self.rotation_iterations)


@dataclass
class OverlapResult:
    """What `prevent_overlaps` returns: the layout z (n,), rotations r (m,), the face
    weights reached (m,), rounds run, conjugate-gradient iterations, the energies after
    every global phase with that round's weights (recorded with `rotation_iterations`,
    whose early stop they decide) and the faces still flipped (m,) bool."""
    z: np.ndarray
    r: np.ndarray
    weight: np.ndarray
    rounds: int = 0
    cg_iterations: int = 0
    energies: list = field(default_factory=list)
    flipped: np.ndarray = None


# conjugate-gradient steps at most per solve of the held phase
_CG_STEPS = 200


class _HeldPhase:
    """The global phase with the `frozen` vertices held at their current positions, for
    changing face weights. L_w = D^T diag(edge weights) D with D the signed edge-vertex
    incidence, so each entry of its free-free and free-held blocks is a signed sum of edge
    weights: both blocks are kept assembled with a fixed pattern and their values
    recomputed per round by one gather from the edge weights (`_BlockGather`);
    a product with the assembled real block costs a third of the two incidence products
    D^T (w * (D x)) it replaces. The windowed rounds update the free block's values on
    the edges of the faces a round stiffened instead (`_BlockGather.update`)."""

    def __init__(self, energy: ARAPEnergy, frozen: np.ndarray, factor, settings):
        import scipy.sparse.linalg as spla
        geom = energy.geom
        self.energy, self.settings = energy, settings
        self.frozen = frozen
        self.mi, self.hold = np.flatnonzero(~frozen), np.flatnonzero(frozen)
        self.free_block = _BlockGather(geom.edges, self.mi, self.mi, geom.n)
        self.held_block = _BlockGather(geom.edges, self.mi, self.hold, geom.n)
        nm = len(self.mi)
        self.precond = None if factor is None else spla.LinearOperator(
            (nm, nm), matvec=factor.solve, dtype=np.complex128)
        self.cg_iterations = 0
        self._factor = factor
        self._ordering = None if factor is None else factor.ordering
        self.exact = None    # the factor of `solve_exact`
        self.factor = None   # the round's factor with refactor
        self.ew = None
        self.Lff = None                         # the free block for self.ew (csr)
        self._weight = None                     # the weights self.ew was made for
        self._divergence = None                 # (r, weights, B_w r) of the last solve

    def reweight(self, weight: np.ndarray, z_hold: np.ndarray) -> None:
        """Take the face weights of a new round with the held vertices at z_hold: the held
        vertices' share of the right-hand side, and with `refactor` the round's factor and
        divergence matrix (its solves all use them). The edge weights are updated on the
        faces whose weight changed (a round stiffens few), not summed again, and in the
        windowed rounds so is the free block (`_BlockGather.update`)."""
        import scipy.sparse.linalg as spla
        from .linalg import factor_positive_definite
        self.weight = weight
        terms = None
        if self.ew is None:
            ew = self.energy.edge_weights(weight)
        else:
            changed = np.flatnonzero(weight != self._weight)
            terms = self.energy.edge_weight_terms(changed, weight[changed] -
                                                  self._weight[changed])
            ew = self.ew + np.bincount(terms[0], weights=terms[1], minlength=len(self.ew))
        self.ew, self._weight = ew, weight.copy()
        self.held = _real_times_complex(self.held_block.assembled(ew), z_hold)
        mi = self.mi
        if self.settings.refactor:
            L = self.energy.laplacian(weight).tocsr()
            M = L[mi][:, mi].tocsc()
            # same pattern every round: refactor (CHOLMOD keeps its symbolic analysis)
            self.factor = factor_positive_definite(M) if self.factor is None else \
                self.factor.refactor(M)
            self.B = self.energy.divergence_matrix(weight)[mi]
            return
        nm = len(mi)
        if terms is None or self.Lff is None or not self.settings.windowed:
            # the windowed rounds (free islands) update the block on the changed edges;
            # the others gather it whole, as their results were measured with
            self.Lff = self.free_block.assembled(ew)
        else:
            self.free_block.update(self.Lff, *terms)
        Lff = self.Lff
        self.A = spla.LinearOperator(
            (nm, nm), dtype=np.complex128,
            matvec=lambda x: _real_times_complex(Lff, np.ravel(x)))

    def solve(self, z: np.ndarray, r: np.ndarray, maxiter: int = _CG_STEPS,
              tolerance: float | None = None) -> np.ndarray:
        """(n,) z with its free vertices minimising E for rotations r, warm started at z
        (conjugate gradients: at most `maxiter` steps, to the relative residual
        `tolerance`, default `settings.cg_tolerance`)."""
        import scipy.sparse.linalg as spla
        mi = self.mi
        z = z.copy()
        if self.settings.refactor:
            z[mi] = self.factor.solve(self.B @ r - self.held)
            return z
        rhs = self._divergence_of(r)[mi] - self.held
        count = [0]

        def tick(_):
            count[0] += 1
        x, _ = spla.cg(self.A, rhs, x0=z[mi], rtol=tolerance or self.settings.cg_tolerance,
                       maxiter=maxiter, M=self.precond, callback=tick)
        self.cg_iterations += count[0]
        z[mi] = x
        return z

    def solve_exact(self, z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(n,) z with its free vertices minimising E for rotations r, by a factor of the
        current free block (refactored when called again; ordered as the preconditioner
        when it was given an order): for the layout a round accepts, one factorization
        instead of the conjugate-gradient steps from the rounds' residual down to
        `final_cg_tolerance` (face-200k: 12 steps of 50 ms against 0.4 s). With
        `settings.exact_in_place` the preconditioner's factor is refactored (no second
        symbolic analysis, no second factor in memory) and preconditions from then on."""
        import scipy.sparse.linalg as spla
        from .linalg import factor_positive_definite
        M = (self.free_block.assembled(self.ew) if self.Lff is None else self.Lff).tocsc()
        if self.exact is not None:
            self.exact = self.exact.refactor(M)
        elif self.settings.exact_in_place and self._factor is not None:
            self.exact = self._factor.refactor(M)
        else:
            self.exact = factor_positive_definite(M, ordering=self._ordering)
        if self.settings.exact_in_place and self.precond is not None:
            self.precond = spla.LinearOperator(self.precond.shape, matvec=self.exact.solve,
                                               dtype=np.complex128)
        z = z.copy()
        z[self.mi] = self.exact.solve(self._divergence_of(r)[self.mi] - self.held)
        return z

    def positions(self) -> np.ndarray | None:
        """(n,) position of each free vertex in the preconditioner's elimination order (held
        vertices after them), or None when it was made without a given order."""
        if self._ordering is None:
            return None
        positions = np.full(self.energy.n, len(self.mi), dtype=np.int64)
        positions[self.mi[self._ordering]] = np.arange(len(self.mi))
        return positions

    def _divergence_of(self, r: np.ndarray) -> np.ndarray:
        """B_w r for the current weights: with the rotations of the last solve (kept while
        only the weights change), updated on the faces whose weight changed."""
        cached = self._divergence
        w = self.weight
        if cached is None or cached[0] is not r:
            d = self.energy.divergence(r, w)
        else:
            changed = np.flatnonzero(w != cached[1])
            d = cached[2] + self.energy.divergence_change(r, changed,
                                                          w[changed] - cached[1][changed])
        self._divergence = (r, w.copy(), d)
        return d


class _BlockGather:
    """The block L_w[rows][:, cols] of an edge-weighted Laplacian as a fixed csr pattern
    whose values are gathered from the edge weights: entry (a, b) is -ew_e for the edge
    e = {a, b} and (a, a) the sum of ew over a's edges. No entry repeats, so the pattern
    comes from one counting-sort conversion and a round costs one gather of its values.
    rows, cols : sorted vertex indices (disjoint or equal)."""

    def __init__(self, edges: np.ndarray, rows: np.ndarray, cols: np.ndarray, n: int):
        import scipy.sparse as sp
        rmap = np.full(n, -1, dtype=np.int64)
        cmap = np.full(n, -1, dtype=np.int64)
        rmap[rows] = np.arange(len(rows))
        cmap[cols] = np.arange(len(cols))
        e = np.arange(len(edges))
        rv = np.concatenate([edges[:, 0], edges[:, 1]])
        cv = np.concatenate([edges[:, 1], edges[:, 0]])
        keep = (rmap[rv] >= 0) & (cmap[cv] >= 0)
        self.edges, self.n = edges, n
        self.off = np.concatenate([e, e])[keep]           # edge of each off-diagonal entry
        self.diag = rows[cmap[rows] >= 0]                 # vertex of each diagonal entry
        R = np.concatenate([rmap[rv[keep]], rmap[self.diag]])
        C = np.concatenate([cmap[cv[keep]], cmap[self.diag]])
        # entry numbers as values: their order in the csr data is the gather
        M = sp.coo_matrix((np.arange(len(R), dtype=np.float64), (R, C)),
                          shape=(len(rows), len(cols))).tocsr()
        self.order = M.data.astype(np.int64)
        self.indptr, self.indices, self.shape = M.indptr, M.indices, M.shape
        # where each edge's entries (a, b) and (b, a) and each vertex's diagonal entry sit
        # in the csr data (-1: not in the block), for `update`
        where = np.empty(len(self.order), dtype=np.int64)
        where[self.order] = np.arange(len(self.order))
        half = len(edges)
        self.at_edge = np.full((len(edges), 2), -1, dtype=np.int64)
        entry = np.flatnonzero(keep)
        self.at_edge[entry % half, entry // half] = where[:len(entry)]
        self.at_diag = np.full(n, -1, dtype=np.int64)
        self.at_diag[self.diag] = where[len(entry):]

    def assembled(self, ew: np.ndarray):
        """(len(rows), len(cols)) csr block for the edge weights ew (E,)."""
        import scipy.sparse as sp
        values = -ew[self.off]
        if len(self.diag):
            sums = np.bincount(self.edges.ravel(), weights=np.repeat(ew, 2), minlength=self.n)
            values = np.concatenate([values, sums[self.diag]])
        return sp.csr_matrix((values[self.order], self.indices, self.indptr), shape=self.shape)

    def update(self, M, edges: np.ndarray, change: np.ndarray) -> None:
        """Add `change` (k,) to the edge weights of `edges` (k,) (repeats add up) in the
        block M (`assembled`) in place: O(k) instead of gathering every entry again."""
        for side in (0, 1):
            at = self.at_edge[edges, side]
            keep = at >= 0
            np.subtract.at(M.data, at[keep], change[keep])
            at = self.at_diag[self.edges[edges, side]]
            keep = at >= 0
            np.add.at(M.data, at[keep], change[keep])


def _converged(energies: list, tolerance: float) -> bool:
    """The last local/global round lowered the energy by at most `tolerance` of it."""
    return energies[-2] - energies[-1] <= tolerance * max(energies[-2], 1e-300)


def prevent_overlaps(energy: ARAPEnergy, z: np.ndarray, r: np.ndarray, weight: np.ndarray,
                     frozen: np.ndarray, settings: OverlapSettings, factor=None):
    """Overlap prevention (ch. 6.3): while faces are flipped against the reference
    orientation, multiply their weight by `settings.stiffen` and solve the global phase
    again (then, with `rotation_iterations`, re-iterate the rotations), at most
    `settings.rounds` times.

    Parameters
    ----------
    energy : the island's ARAPEnergy
    z : (n,) complex layout after the unweighted iterations, r : (m,) its rotations
    weight : (m,) face weights of those iterations (not modified)
    frozen : (n,) bool vertices held where z has them (pins, constrained vertices, handles;
        at least one): the rows and targets on them keep holding exactly
    settings : OverlapSettings
    factor : `linalg.Factor` of L_w[~frozen][:, ~frozen] for the given weights (the
        conjugate-gradient preconditioner), or None to factor it here; unused with refactor

    Returns
    -------
    OverlapResult

    Known limit: flips whose corners are all held stay (the rows force them); the callers
    report them.
    """
    weight = np.array(weight, dtype=np.float64)
    bad = energy.flipped(z)
    result = OverlapResult(z, r, weight, flipped=bad)
    if not bad.any() or settings.rounds <= 0:
        return result
    if factor is None and not settings.refactor:
        from .linalg import factor_positive_definite
        mi = np.flatnonzero(~frozen)
        factor = factor_positive_definite(energy.laplacian(weight).tocsr()[mi][:, mi].tocsc())
    phase = _HeldPhase(energy, frozen, None if settings.refactor else factor, settings)
    if settings.windowed:
        _windowed_rounds(energy, phase, z, r, settings, result)
    else:
        _stiffening_rounds(energy, phase, z, r, settings, result)
    result.cg_iterations = phase.cg_iterations
    return result


def _stiffening_rounds(energy: ARAPEnergy, phase: _HeldPhase, z: np.ndarray, r: np.ndarray,
                       settings: OverlapSettings, result: OverlapResult) -> None:
    """The rounds of `prevent_overlaps`, filling `result` (its weights change in place)."""
    weight = result.weight
    # inexact rounds: only for one solve per round on conjugate gradients
    steps = settings.round_cg if (settings.round_cg > 0 and not settings.refactor
                                  and not settings.rotation_iterations) else _CG_STEPS
    bad, energies = result.flipped, []
    while bad.any() and result.rounds < settings.rounds:
        weight[bad] *= settings.stiffen
        result.rounds += 1
        phase.reweight(weight, z[phase.hold])
        if settings.rotation_iterations:
            r = energy.local_phase(z)
        z = phase.solve(z, r, steps)
        if settings.rotation_iterations:
            energies.append(energy.energy(z, r, weight))
        for _ in range(settings.rotation_iterations):
            r = energy.local_phase(z)
            z = phase.solve(z, r)
            energies.append(energy.energy(z, r, weight))
            if _converged(energies, settings.tolerance):
                break
        bad = energy.flipped(z)
        if steps < _CG_STEPS and (result.rounds == settings.rounds or not bad.any()):
            z = phase.solve(z, r, tolerance=settings.final_cg_tolerance)
            bad = energy.flipped(z)
    result.z, result.r, result.flipped, result.energies = z, r, bad, energies


class _Window:
    """The global phase restricted to the vertices within `rings` rings of the flipped faces,
    the others held where they are (paper ch. 6.3, a round's decision only): a Dirichlet
    problem of the window's size, assembled from the edge weights of the window's vertices
    alone and solved with its own small factor. Which faces a round stiffens then costs
    O(window) instead of back-substitutions with the island's factor; the layout accepted
    is solved on the whole island (`_windowed_rounds`)."""

    def __init__(self, energy: ARAPEnergy, frozen: np.ndarray, rings: int,
                 positions: np.ndarray | None = None):
        import scipy.sparse as sp
        geom = energy.geom
        n, edges = geom.n, geom.edges
        e = np.arange(len(edges))
        # vertex adjacency with the edge number as value: a row slice gives a vertex's
        # neighbours and the edges to them
        self.adjacency = sp.csr_matrix(
            (np.r_[e, e].astype(np.float64),
             (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])), shape=(n, n))
        m = energy.m
        self.incidence = sp.csr_matrix(
            (np.repeat(np.arange(m), 3).astype(np.float64),
             (energy.F.ravel(), np.repeat(np.arange(m), 3))), shape=(n, m))
        self.energy, self.frozen, self.rings = energy, frozen, rings
        self.positions = positions

    def free_vertices(self, bad: np.ndarray) -> np.ndarray:
        """Sorted vertices within `rings` rings of the faces `bad` (m,) bool, not held."""
        verts = np.unique(self.energy.F[bad].ravel())
        for _ in range(self.rings):
            verts = np.union1d(verts, self.adjacency[verts].indices)
        return verts[~self.frozen[verts]]

    def solve(self, z: np.ndarray, r: np.ndarray, weight: np.ndarray, ew: np.ndarray,
              bad: np.ndarray) -> np.ndarray:
        """(n,) z with the window's free vertices minimising E for rotations r (m,), face
        weights `weight` (m,) and their edge weights ew (E,), the rest held."""
        import scipy.sparse as sp
        from .linalg import factor_positive_definite
        energy = self.energy
        free = self.free_vertices(bad)
        if not len(free):
            return z
        k = len(free)
        local = np.full(energy.n, -1, dtype=np.int64)
        local[free] = np.arange(k)
        rows_block = self.adjacency[free]
        row = np.repeat(np.arange(k), np.diff(rows_block.indptr))
        nbr = rows_block.indices
        w = ew[rows_block.data.astype(np.int64)]
        col = local[nbr]
        inner = col >= 0
        M = sp.csc_matrix((np.r_[-w[inner], np.bincount(row, weights=w, minlength=k)],
                           (np.r_[row[inner], np.arange(k)], np.r_[col[inner], np.arange(k)])),
                          shape=(k, k))
        outer = ~inner
        rhs = (self._divergence(r, weight, free, local, k)
               + np.bincount(row[outer], weights=w[outer] * z[nbr[outer]].real, minlength=k)
               + 1j * np.bincount(row[outer], weights=w[outer] * z[nbr[outer]].imag,
                                  minlength=k))
        z = z.copy()
        z[free] = factor_positive_definite(M, ordering=self._ordering(free)).solve(rhs)
        return z

    def _ordering(self, free: np.ndarray) -> np.ndarray | None:
        """(k,) elimination order of the window's vertices `free` in the island's order
        (`positions`): a subgraph eliminated in the whole graph's order fills no more than
        the whole, and the window is not ordered again; None (the backend's own, dense
        when small) without positions or below `linalg.DENSE_BELOW` vertices."""
        from .linalg import DENSE_BELOW
        if self.positions is None or len(free) < DENSE_BELOW:
            return None
        return np.argsort(self.positions[free], kind="stable")

    def _divergence(self, r, weight, free, local, k) -> np.ndarray:
        """(k,) complex B_w r on the free vertices, from the faces around them only."""
        energy = self.energy
        faces = np.unique(self.incidence[free].data.astype(np.int64))
        t = (weight[faces] * r[faces])[:, None] * energy._vertex_terms[faces]
        corner = local[energy.F[faces]].ravel()
        keep = corner >= 0
        t = t.ravel()[keep]
        return (np.bincount(corner[keep], weights=t.real, minlength=k)
                + 1j * np.bincount(corner[keep], weights=t.imag, minlength=k))


def _windowed_rounds(energy: ARAPEnergy, phase: _HeldPhase, z: np.ndarray, r: np.ndarray,
                     settings: OverlapSettings, result: OverlapResult) -> None:
    """The rounds of `prevent_overlaps` with `settings.window` rings: each round stiffens
    the flipped faces, solves the window around them exactly (`_Window`), then takes
    `settings.round_cg` conjugate-gradient steps on the whole island from there; when no
    face is left flipped (or the rounds run out), the whole island is solved exactly for
    the weights reached (`_HeldPhase.solve_exact`; not with `settings.accept_flip_free`
    unless the last round flips) and tested again, the rounds going on from there if it
    flips. Rounds with few flips left may skip the step on the island
    (`settings.window_only`, `_window_only`). Fills `result` (its weights change in place)."""
    weight = result.weight
    window = _Window(energy, phase.frozen, settings.window, phase.positions())
    bad = result.flipped
    counts = [int(bad.sum())]
    fraction, most = settings.window_only
    few = fraction * len(weight) if most <= 0 else min(fraction * len(weight), most)
    while bad.any() and result.rounds < settings.rounds:
        weight[bad] *= settings.stiffen
        result.rounds += 1
        # the window moves no held vertex: the round's weights are taken first
        phase.reweight(weight, z[phase.hold])
        z = window.solve(z, r, weight, phase.ew, bad)
        if not _window_only(counts, few):
            # the far field's share of the round: the held window boundary alone folds
            # the faces next to it (face: 404 flips -> 941 after a 4-ring round)
            z = phase.solve(z, r, settings.round_cg)
        bad = energy.flipped(z)
        counts.append(int(bad.sum()))
        last = result.rounds == settings.rounds
        if (last and bad.any()) or (not bad.any() and not settings.accept_flip_free):
            z = phase.solve_exact(z, r)
            bad = energy.flipped(z)
    result.z, result.r, result.flipped = z, r, bad


def _window_only(counts: list, few: float) -> bool:
    """Whether a round whose predecessors left `counts` flips (counts[-1] the last) skips
    the step on the island: at most `few` flips, and the last round lowered their number
    (the held window boundary can fold as many faces as it unfolds: face with every round
    of at most 26 flips window-only stayed at 6 flips for 6 rounds)."""
    if counts[-1] > few:
        return False
    return len(counts) < 2 or counts[-1] < counts[-2]
