"""As-rigid-as-possible parameterization by local-global iterations (paper ch. 6).

Complex notation: z = u + iv per vertex, each face laid flat with corners w_k, its edges
E_k = w_{k+2} - w_{k+1} (opposite corner k), a frame rotation r_T = exp(i theta_T). The energy

    E = sum_T w_T sum_k (cot_k / 2) |z_{k+2} - z_{k+1} - r_T E_k|^2
      = sum_T w_T A_T ||J_T - R_T||_F^2

(w_T = 1 except for overlap prevention) is minimised alternately over
- the global phase (6.1.2, 6.2.2): z, for fixed rotations: the Poisson equation L_w z = b with
  the weighted cotangent Laplacian, under the constraint rows of `arap_constraints` (Schur
  complement or KKT, `constrained.ConstrainedQuadratic`); one factorization reused for u and v
  and every iteration (overlap prevention solves its reweighted problems by CG on top of it);
- the local phase (6.1.1): the rotations, for fixed z: the rotation closest to J_T in the
  Frobenius norm is a / |a| with a = dz/dw the holomorphic part of J_T (the closed-form 2x2
  polar decomposition; a positive multiple of the Procrustes sum S_T of `arap_core`),
  vectorised over all faces.
The energy, both phases and overlap prevention are `arap_core.ARAPEnergy` with the flat faces
as reference, the same core the deformation of ch. 7.2 (`deform.py`) runs on the layout.
Neither phase increases E (the constraint rows are fixed after the initialisation, so the
previous iterate is always feasible). Initialisation by the rotation field with the
constraint rows (6.1.3, 6.2.1, `rotation_field.py`).

Local phase and constraints (6.2.3). The paper keeps the initial rotations of constrained
triangles because its global rows are written with those rotations. Here the rows carry
their own directions (taken from the field once), so every face takes its closest rotation:
for a triangle of a kept region that is the region's own rotation anyway (its Jacobian is a
similarity), and for the others it can only lower the energy.

Overlap prevention (6.3): after the iterations, triangles that flipped get their weight
multiplied and the phase is solved again, until none is flipped or a bound is hit
(`prevent_overlaps`: the constrained vertices held, CG preconditioned with the factor,
`arap_core.prevent_overlaps`).
Boundary self-overlap (a region spilling over a concave boundary) is detected and reported.
Then a flip-free descent of the symmetric Dirichlet energy (`refine.py`) brings the
distortion to SLIM's level; where flips remain, it starts from a flip-free layout carried
onto the rows without flips (`continuation_start`), or else from
the constrained conformal map (`conformal_start`), or, when that flips too and the
island's one constraint is a hard line, from a flip-free layout with the line already
straight (`slit_start`, `slit_embedding.py`). Flips that remain are reported naming the
constraints next to them and why no flip-free start was taken.

A large free island (no rows, no pins) is solved in a renumbering with memory locality and
returned in the caller's numbering (`arap`, `mesh.locality_order`): the same problem.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .arap_core import ARAPEnergy, OverlapSettings, prevent_overlaps
from .errors import ConstraintError, MeshError
from .mesh import MeshGeometry
from .info import SolveInfo
from .linalg import records_backend
from .rotation_field import rotation_field

from .constrained import CONSISTENCY_TOL
# Refinement iterations from the constrained conformal start (far from isometric: LSCM's area
# distortion) instead of 30 from the ARAP map.
CONFORMAL_START_ITERATIONS = 100
# Refinement iterations from the slit start: a Tutte layout with its boundary on a circle is
# much farther from the 3D metric than the conformal start, and the Laplacian proxy moves the
# boundary slowly.
SLIT_START_ITERATIONS = 200
# Refinement iterations after the continuation start (`continuation_start`): it ends on the
# rows with the distortion the continuation left, the refinement then spreads it.
CONTINUATION_ITERATIONS = 30
# Iterations of the continuation itself (`refine.descend_onto_rows`, reweighted proxy; it
# goes on descending once on the rows)
CONTINUATION_STEPS = 60
# The continuation's stop rule once on the rows (`descend_onto_rows`' refine_tolerance: the
# last 5 iterations lowered the energy by less than this share of it per iteration; the
# refinement after it stops at 5 iterations either way). Against 5e-4: a quarter to a third
# fewer iterations (each one refactorization), SD mean 0.4-1.9 % higher on the flip-free
# benchmark's cases (README, *The continuation's metric*); 2e-3 raised camelhead's whole
# chain's by 2.1 %.
CONTINUATION_TOLERANCE = 1.5e-3
# The continuation start is not tried from a straight-line layout whose thinnest triangle
# has det J (3D to UV) below this: its slivers outlast the continuation's iterations
# (measured with the uniform-weight slit layout: face-200k's 1.1e-10 after the move ended
# with 1338 slivers after 164 CPU s, 972 with the metric rebuilt every iteration on the
# rows, against 448 flips in 24 CPU s without the continuation; face-50k's 6.0e-6 ended
# flip-free with 4 slivers). With mean-value weights and extensions by 3D length
# (`slit_embedding`), after the move: lion 2.2e-3, camelhead 9.1e-4 to 1.1e-3, face-50k
# 1.8e-3, face-200k 4.7e-4, all ending flip-free and sliver-free.
CONTINUATION_MIN_DET = 1e-8
# The continuation's proxy metric (`_RowsProxy`) is rebuilt from the current map every
# PROXY_UPDATE iterations while it moves onto the rows, every PROXY_UPDATE_ON_ROWS once they
# hold (each rebuild one numeric refactorization, the symbolic analysis kept). On the rows,
# the energy fell mostly in the iteration after a rebuild (face-50k: x 0.5-0.7, then x 0.99
# on the stale metric): after 60 iterations SD 4.4e5 (area units) and 25 crushed with a
# rebuild every 5, 1.9e4 and 4 crushed with one every iteration, for 12.9 instead of 8.9
# CPU s. Moving onto the rows, every 2 with PROXY_EXPONENT below (measured on camelhead's
# demo set and its whole chain + circle + rectangle, numpy 1.26 and 2.5: every 1 and 3 ended
# flip-free too but with a refused CHOLMOD factorization on one of the two, every 5 left
# 240 and 8 flips on numpy 1.26).
PROXY_UPDATE = 2
PROXY_UPDATE_ON_ROWS = 1
# Exponent k of the continuation's face weights w = 1 + 3/2 (s1^-k + s2^-k) (`_RowsProxy`).
# The symmetric Dirichlet Hessian of a face (Smith, de Goes and Kim 2019, analytic
# eigensystems; halved) has the stretch eigenvalues 1 + 3 s^-4 and the flip (anticonformal
# shear) eigenvalue 1 + (s1^2 + s1 s2 + s2^2) / (s1 s2)^3, ~ s2^-3 / s1 on a sliver; a scalar
# weight serves both, and the one that minimises the worse of the ratios lambda / w, w /
# lambda is their geometric mean, ~ s2^-3.5 for s1 ~ 1. With k = 4 (the stretch eigenvalue,
# the paper's ch. 6 proxy) the weights next to a crushed line end passed 1e20: beyond double
# precision (a weight above 1/eps ~ 4.5e15 drowns its light neighbours in the factor),
# CHOLMOD refused the matrix and SuperLU's answer on a numerically singular matrix decided
# camelhead's whole chain + circle + rectangle (flip-free on numpy 1.26, 240 flips on 2.5).
# Measured (every 2): k = 3.5 ends every continuation case flip-free on both numpy versions
# with no refused factorization; k = 4 lost the whole chain + circle + rectangle, k = 3
# (every 1 or 3) camelhead's demo set, the exact geometric mean (with its 1/s1 factor) the
# chain + circle + rectangle; with k = 4, capping w at 1e8..1e14 or a floor on det J in the
# line searches lost that case too. k = 3.5 still lets w grow without bound on a sliver: a
# measured setting between failing ones, not a conditioning guarantee (README, *What make
# demo shows*).
PROXY_EXPONENT = 3.5
# Exponent k of the free refinement's proxy weights 1 + 3/2 (s1^-k + s2^-k)
# (`ARAPSolver._refinement_proxy`). Measured (refinement iterations, SD after; the plain
# Laplacian first): lion 28 / 1.6512, k = 0.5 24 / 1.6490, k = 1 23 / 1.6474; camelhead
# 30 / 1.9611, 30 / 1.9140, 29 / 1.8922; face 22 / 1.7603, 19 / 1.7579, 14 / 1.7582;
# face-50k 21 / 1.7593, 17 / 1.7582, 14 / 1.7582; face-200k 21 / 1.7606, 17 / 1.7578,
# 15 / 1.7577. k = 2 and 3.5 (the continuation's) ended higher: face 1.7628 / 1.9378.
REFINE_PROXY_EXPONENT = 1.0
# Stopping rule of the free refinement (`ARAPSolver.refine` on an island without rows): the
# mean decrease of E per iteration over the last REFINE_WINDOW iterations below
# REFINE_TOLERANCE of E (the constrained islands keep `refine_symmetric_dirichlet`'s 5 and
# 5e-4). The last iterations of the tighter rule each took 0.1-0.2 % off SD on the face
# ladder (its tail: 1.7644, 1.7611, 1.7584, 1.7572, 1.7559 at face-200k), so stopping there
# costs a few tenths of a per cent of SD against SLIM's 10 % margin; measured in the README
# (ARAP benchmarks).
REFINE_WINDOW = 3
REFINE_TOLERANCE = 3e-3
# Free islands (no rows, no pins) from this many vertices are solved in the renumbering of
# `mesh.locality_order` (`arap`): the per-face products and gathers run 2-4x faster there
# when the given order scatters neighbours (the face ladder's decimated scans, whole solve
# in one process: 800k 43.3 -> 36.3 CPU s, 200k 6.9 -> 5.7, 50k 1.47 -> 1.32; face.obj,
# 26k, 0.56 -> 0.61 and lion, camelhead the same: below this size the arrays fit the cache).
LOCALITY_VERTICES = 50_000
# A hard constraint whose UV size stays above this share of its 3D size is not collapsed
# (`collapse_reference`): the rows-free layout is then not solved for the check.
COLLAPSE_GATE = 1e-2
# A hard line whose UV edges next to flips are shorter than this share of their 3D length is
# named as crushed in the flip report (`_compression_note`).
COMPRESSION_NOTE = 0.25
# The continuation start (`ARAPSolver.continuation_start`) is tried before overlap
# prevention when the ARAP map's flips sit next to a hard line crushed below
# COMPRESSION_NOTE (`_crushed_line_folds`); prevention runs only if it fails. The start is
# the slit layout moved towards the folded map as far as that stays flip-free, which is
# hardly at all (its thinnest det J is the slit layout's), so the rounds' layout does not
# change the result and their cost is saved (measured in the README's flip-free bullets).
CONTINUATION_FIRST = True
# conjugate-gradient steps per overlap-prevention round on a free island
# (`OverlapSettings.round_cg`), after the exact solve of the WINDOW_RINGS rings around the
# round's flips (`OverlapSettings.window`). Without the steps (the window alone) the held
# window boundary folds its neighbours; step and ring counts are measured in the README.
ROUND_CG = 1
WINDOW_RINGS = 4
# a free island's rounds that start with at most this fraction of its faces flipped and at
# most this many faces (while the flip count falls) take the window solve alone
# (`OverlapSettings.window_only`): the late flips are local, and the island's step costs a
# back-substitution of its factor per round; the fraction and the count are measured in the
# README's ARAP benchmarks
WINDOW_ONLY = (5e-4, 200)
# Overlap prevention on an island with hard rows runs in blocks of this many rounds; it
# stops after a block that did not halve the flip count when the flips sit next to a hard
# line crushed below COMPRESSION_NOTE of its 3D length (`_compression_note`). A block
# multiplies a face that stays flipped by stiffen^3 = 8; folds that stiffening removes go
# at that rate, the ones a crushed line holds stay at any weight. Flips after rounds
# 0, 3, ..., 30 (measured, every round run): lion + bench set 466 101 25 22 23 24 24 24 24
# 24 24, camelhead demo line + circle + rectangle 645 75 57 51 19 8 8 8 8 8 8, face-50k +
# bench set 8172 3543 1210 781 430 320 294 290 299 307 311, face-200k 25389 9507 2169 905
# 554 432 385 393 422 414 415: none reaches zero in 30 rounds, and the rounds after the
# stop (9, 6, 9, 12) only cost time before the flip-free starts (blocks of 5, stopping at
# 15, 10, 20, 15: face-50k 24.8 against 17.0 CPU s, the same 3-4 crushed; camelhead's whole
# chain + circle + rectangle 227 flips against 0 from the continuation start).
WATCH_ROUNDS = 3


@dataclass
class ARAPInfo(SolveInfo):
    """SolveInfo plus the ARAP history: energies after every global phase (with the weights
    of that phase), iterations run, reweighting rounds of overlap prevention and the
    conjugate-gradient iterations they took, the flips left,
    whether the boundary overlaps itself (spill), and the refinement's record."""
    energies: list[float] = field(default_factory=list)
    iterations: int = 0
    reweight_rounds: int = 0
    cg_iterations: int = 0
    spill: bool = False
    energy: float = 0.0
    refine: object = None


class ARAPSolver:
    """Precomputed ARAP problem of one island: geometry, flat edges, constraints, factor.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int, one connected island with a boundary
    b : (k,) int pinned vertices (UV pins), bc : (k,2) their UVs; none: translation free
    rows : `rows.IslandRows` of the island's constraints (`constraints.compile`), or None
    fill_holes : close inner loops by virtual fans (weighted as one average face) so the
        rotation field closes around holes; the virtual faces are dropped from the result
    geom : MeshGeometry of (V, F) when the caller built it already (the compiler's)

    Raises MeshError for an island that cannot be unwrapped, ConstraintError for constraints
    that cannot be reduced (naming them).
    """

    def __init__(self, V, F, b=None, bc=None, rows=None, fill_holes: bool = True, geom=None):
        geom = MeshGeometry(V, F) if geom is None else geom
        geom.check_disc_like()
        self.V = geom.V
        self.n_real, self.m_real = geom.n, geom.m
        self.F_real = geom.F
        mean_area = geom.areas.mean()
        self.boundary_halfedges = geom.boundary_halfedges
        if fill_holes and len(geom.boundary_loops) > 1:
            geom = MeshGeometry(*geom.filled_holes())
        self.geom = geom
        self.E = geom.flat_edges
        self.weight = np.ones(geom.m)
        self.weight[self.m_real:] = mean_area / geom.areas[self.m_real:]
        self._base_weight = self.weight.copy()  # overlap prevention changes self.weight
        # the flat triangles are counter-clockwise; virtual faces never count as flipped
        orientation = np.zeros(geom.m)
        orientation[: self.m_real] = 1.0
        self.core = ARAPEnergy(geom, self.E, geom.cotangents, orientation,
                               # dz/dw alone: one product with the (m, n) operator, not two
                               holomorphic=lambda z: geom._derivative_operators[0] @ np.asarray(
                                   z, dtype=np.complex128),
                               derivatives=geom.complex_derivatives)
        self.warnings: list[str] = []
        from .pins import island_pins
        self._user_pins = (b, bc)               # as given (the conformal start re-solves)
        self.reduction = rows
        b, bc, notes = island_pins(self.V, b, bc, rows)
        self.warnings += notes
        self.n_user_pins = len(b)
        zc = bc[:, 0] + 1j * bc[:, 1]
        if len(b) == 0:
            # ARAP fixes rotation and scale by itself; only the translation is free
            b, zc = np.array([0]), np.array([0j])
        self.b, self.zc = b, zc
        self.rows = None
        self._system = None
        self.round_cg = ROUND_CG
        self.window = WINDOW_RINGS
        self.window_only = WINDOW_ONLY
        self.continuation = None        # `refine.RowsInfo` of the continuation start
        self.flip_counts: list[int] = []  # flips after each block of `_watched_rounds`
        self.stalled = False            # `_watched_rounds` stopped early
        self._slit = None               # (`_slit_layout`,) once built
        self._prevention = None         # its `_PreventionState`, for `resume_prevention`
        self.resumed = False            # `resume_prevention` ran the skipped rounds
        self._positions = None          # `_vertex_positions`
        self._spent_factor = None       # the global factor prevention refactored in place
        self.face_labels = None         # (m_real,) the caller's number of each face

    # --------------------------------------------------------------- phases
    def _vertex_positions(self) -> np.ndarray | None:
        """(n,) position of each vertex in one AMD order of the vertex graph, shared by the
        rotation field's and the global phase's factorizations of a free island (each
        would order its own matrix, 0.27 s of CHOLMOD's 0.36 s analysis at 200k vertices;
        a subgraph eliminated in the whole graph's order fills no more than the whole),
        made at the first call; None with SuperLU or below `linalg.DENSE_BELOW` vertices
        (a dense factor there)."""
        from .linalg import DENSE_BELOW, backend
        if self.geom.n < DENSE_BELOW or backend() != "cholmod":
            return None
        if self._positions is None:
            from .linabf import vertex_order
            self._positions = vertex_order(self.geom, "amd")
        return self._positions

    def _build_system(self):
        from .constrained import ConstrainedQuadratic, ordered
        geom = self.geom
        L = self.core.laplacian(self.weight)
        rows = self.rows
        if rows is None:
            positions = self._vertex_positions()
            factor = None if positions is None else ordered(positions)
            self._system = ConstrainedQuadratic(L, self.b, factor=factor)
            return
        H = L if rows.penalty is None else (L + rows.penalty).tocsr()
        self._system = ConstrainedQuadratic(H, self.b, rows.C, rows.W, rows.sources)

    def divergence(self, r: np.ndarray, weight=None) -> np.ndarray:
        """(n,) complex right-hand side b of the global phase for rotations r (m,) (with the
        face weights `weight`, default the current ones)."""
        return self.core.divergence(r, self.weight if weight is None else weight)

    def global_phase(self, r: np.ndarray) -> np.ndarray:
        """(n,) complex z minimising E for the face rotations r (m,) under the constraint
        rows and pins."""
        if self._system is None:
            self._build_system()
        d = None if self.rows is None else self.rows.d
        return self._system.solve(self.divergence(r), self.zc, d)

    def local_phase(self, z: np.ndarray) -> np.ndarray:
        """(m,) unit complex rotations closest to each face's Jacobian."""
        return self.core.local_phase(z)

    def holomorphic_derivative(self, z: np.ndarray) -> np.ndarray:
        """(m,) dz/dw per face (MeshGeometry.complex_derivatives)."""
        return self.geom.complex_derivatives(z)[0]

    def energy(self, z: np.ndarray, r: np.ndarray, weighted: bool = True) -> float:
        """E above with the current weights, or (weighted=False) the plain ARAP energy
        sum_T A_T ||J_T - R_T||^2 of the real faces."""
        per_face = self.core.face_energies(z, r)
        if weighted:
            return float((per_face * self.weight).sum())
        return float(per_face[: self.m_real].sum())

    def flipped(self, z: np.ndarray) -> np.ndarray:
        """(m_real,) bool: real faces whose UV orientation is reversed (negative signed area;
        the flat reference triangles are all counter-clockwise)."""
        return self.core.flipped(z)[: self.m_real]

    # --------------------------------------------------------------- constraints
    def initial_rotations(self) -> np.ndarray:
        """The rotation field with the constraint rows (ch. 6.1.3, 6.2.1), turned so the
        first direction lock holds; builds the global-phase rows from it."""
        from .arap_constraints import (GlobalRows, init_rows, lock_rotation, region_turns)
        from .rotation_field import _DualGraph
        geom = self.geom
        if self.reduction is None:
            return rotation_field(geom, vertex_positions=self._vertex_positions())
        red = self.reduction
        dual = _DualGraph(geom)
        r = rotation_field(geom, init_rows(red), region_turns(geom, red, dual))
        r = r * lock_rotation(dual, r, red)
        mu = float(np.abs(geom.edge_matrix(geom.cotangent_edge_weights(self.weight))
                          .diagonal()).mean())
        self._mu = mu
        self.rows = GlobalRows(geom, self.V, red, r, mu)
        self.warnings += list(red.notes.get("isometric", ()))
        self._system = None
        return r

    def collapse_reference(self, z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """(n,) complex layout the collapse check compares z with: the global phase without
        the rows (`ConstrainedQuadratic.unconstrained`, one more factorization of L) only
        when some hard constraint's UV size in z is below COLLAPSE_GATE of its 3D size;
        otherwise z itself, which passes the check (a size above COLLAPSE_GATE x its 3D size
        is a collapse only if the rows-free layout made it more than COLLAPSE_GATE /
        COLLAPSE_TOL = 1e4 times its 3D size, and that layout fits the rotated 3D edges)."""
        red = self.reduction
        for name in red.names:
            vs = np.asarray(red.support[name])
            if len(vs) < 2 or not red.hard[name]:
                continue
            size_3d = np.linalg.norm(self.V[vs] - self.V[vs].mean(axis=0), axis=1).max()
            if np.abs(z[vs] - z[vs].mean()).max() <= COLLAPSE_GATE * size_3d:
                return self._system.unconstrained(self.divergence(r), self.zc)
        return z

    def check_rows(self, z: np.ndarray, z_free: np.ndarray) -> None:
        """Raise ConstraintError naming the hard constraints whose rows do not hold (they
        contradict each other or the pins) or that only hold collapsed to a point
        (`constrained.check_solution`)."""
        if self.rows is None:
            return
        from .constrained import check_solution
        check_solution(z, z_free, self._system.row_residuals(z, self.rows.d),
                       self.rows.sources, self.reduction, self.n_real, self.n_user_pins,
                       exact=True)

    # --------------------------------------------------------------- driver
    @records_backend
    def solve(self, iterations: int = 10, tolerance: float = 1e-6, max_reweight: int = 30,
              stiffen: float = 2.0, refine: bool = True):
        """Initialisation, `iterations` local-global rounds with fixed weights (stopping early
        when the relative energy decrease is below `tolerance`; the energy never rises),
        overlap prevention (at most `max_reweight` rounds, weights times `stiffen`; skipped
        when the continuation start, tried first on flips next to a crushed hard line,
        applies: `CONTINUATION_FIRST`), then (refine=True) the flip-free
        symmetric-Dirichlet refinement. Returns (UV (n_real,2), ARAPInfo).

        The plain local-global method of ch. 6.1 (what libigl's ARAP runs) is
        ``max_reweight=0, refine=False``: no prevention round (nothing factored for it), no
        flip-free start, no refinement, so UV is the last global phase's layout, flips
        included; ``tolerance=0`` runs every iteration while the energy falls."""
        t0 = time.perf_counter()
        timings = {}
        r = self.initial_rotations()
        timings["rotation field"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        z = self.global_phase(r)
        if self.rows is not None:
            self.check_rows(z, self.collapse_reference(z, r))
        energies = [self.energy(z, r)]
        it = 0
        for it in range(1, iterations + 1):
            r = self.local_phase(z)
            z_new = self.global_phase(r)
            e = self.energy(z_new, r)
            converged = energies[-1] - e <= tolerance * energies[-1]
            z = z_new
            energies.append(e)
            if converged:
                break
        timings["iterations"] = time.perf_counter() - t1
        refine_info = None
        refine_iterations = 30
        soft = self.rows is not None and self.rows.penalty is not None
        if refine and soft:
            # the refinement descends the distortion only and would drift soft rows
            self.warnings.append("distortion refinement skipped: the island has soft "
                                 "constraints")
        flip_notes = []
        z_start, rounds, cg_its = None, 0, 0
        if refine and not soft and self._crushed_line_folds(z):
            # overlap prevention cannot unfold these, and the continuation start does not
            # use its layout (`CONTINUATION_FIRST`): it is tried first
            t3 = time.perf_counter()
            z_start, note = self.continuation_start(z)
            timings["continuation start"] = time.perf_counter() - t3
            if z_start is not None:
                self._continuation_warning(z, "the ARAP map has")
                z, refine_iterations = z_start, CONTINUATION_ITERATIONS
        if z_start is None:
            t2 = time.perf_counter()
            # a flip-free round's layout is start enough for the refinement
            z, rounds, cg_its = self.prevent_overlaps(z, r, max_reweight, stiffen,
                                                      exact=not refine or soft)
            timings["overlap prevention"] = time.perf_counter() - t2
        if refine and not soft and z_start is None and self.flipped(z).any():
            t3 = time.perf_counter()
            z_start, note = self.continuation_start(z)
            timings["continuation start"] = timings.get("continuation start", 0.0) + \
                time.perf_counter() - t3
            if z_start is not None:
                self._continuation_warning(z, "overlap prevention left")
                z, refine_iterations = z_start, CONTINUATION_ITERATIONS
            else:
                flip_notes.append(note)
        if refine and not soft and self.flipped(z).any():
            t3 = time.perf_counter()
            z_arap = z
            z = self.conformal_start(z)
            timings["conformal start"] = time.perf_counter() - t3
            if z is not z_arap:
                refine_iterations = CONFORMAL_START_ITERATIONS
            else:
                flip_notes.append("the constrained conformal map flips too (or the "
                                  "constraints are exact-mode)")
                t3 = time.perf_counter()
                z, note = self.slit_start(z)
                timings["slit start"] = time.perf_counter() - t3
                if z is not z_arap:
                    refine_iterations = SLIT_START_ITERATIONS
                else:
                    flip_notes.append(note)
        if self.stalled and self.flipped(z).any():
            # no flip-free start applied: the rounds the stop rule skipped can still lower
            # the flips (they only cost time before a start that applies)
            t3 = time.perf_counter()
            z, rounds, cg_its = self.resume_prevention()
            timings["overlap prevention"] += time.perf_counter() - t3
        if refine and not soft and not self.flipped(z).any():
            t3 = time.perf_counter()
            z, refine_info = self.refine(z, refine_iterations)
            timings["refinement"] = time.perf_counter() - t3
        UV = np.column_stack([z.real, z.imag])[: self.n_real]
        if not np.isfinite(UV).all():
            raise MeshError("ARAP produced non-finite coordinates (degenerate island)")
        from .metrics import boundary_self_intersects
        spill = boundary_self_intersects(UV, self.boundary_halfedges)
        warnings = list(self.warnings)
        info = ARAPInfo("ARAP", time.perf_counter() - t0, self.b[: self.n_user_pins],
                        warnings, timings, [], energies=energies, iterations=it,
                        reweight_rounds=rounds, cg_iterations=cg_its, flipped=int(self.flipped(z).sum()),
                        spill=bool(spill), energy=self.energy(z, self.local_phase(z), False),
                        refine=refine_info)
        if info.flipped:
            info.warnings.append(self._flip_warning(z, rounds, flip_notes))
        if spill:
            info.warnings.append("the island's boundary overlaps itself in UV (a region "
                                 "spills over a concave boundary)")
        return UV, info

    def _continuation_warning(self, z: np.ndarray, what: str) -> None:
        self.warnings.append(
            f"{what} {int(self.flipped(z).sum())} flipped triangles next to the "
            "constraints: the distortion refinement started from a flip-free layout with "
            "the line straight, carried onto the constraints without flips, instead")

    def _crushed_line_folds(self, z: np.ndarray) -> bool:
        """Whether the continuation start is tried before overlap prevention
        (`CONTINUATION_FIRST`): hard rows only, a hard line, no UV pins, and z (the
        constrained ARAP map) has flips next to a hard line crushed below
        COMPRESSION_NOTE of its 3D length (`_compression_note`)."""
        if (not CONTINUATION_FIRST or self.rows is None or self.rows.penalty is not None
                or self.n_user_pins or not self.reduction.collinear):
            return False
        bad = self.flipped(z)
        return bool(bad.any()) and bool(self._compression_note(
            z, self.geom.F[: self.m_real][bad[: self.m_real]]))

    def _flip_warning(self, z: np.ndarray, rounds: int, notes: list[str]) -> str:
        """The report of flips left: how many, the constraints whose vertices they touch
        (named, so the artist knows which one to soften or shorten), how many have every
        corner constrained, and why each flip-free start was not taken."""
        faces = self.geom.F[: self.m_real][self.flipped(z)]
        held = self._frozen()[faces].all(axis=1)
        near = [self.reduction.labels[name] for name in self._near(faces)]
        text = f"{len(faces)} triangles still flipped after {rounds} reweighting rounds"
        if self.stalled:
            text += (f" (stopped when the flip count no longer halved per {WATCH_ROUNDS} "
                     "rounds)")
        if self.resumed:
            text += " (the rounds' layout with the fewest flips)"
        if near:
            text += " next to " + ", ".join(near)
        if held.any():
            text += (f" ({int(held.sum())} of them have every corner on a constraint or "
                     "pin: the constraints force them)")
        text += self._compression_note(z, faces)
        if notes:
            text += "; " + "; ".join(notes)
        if near:
            text += (": make the constraint soft or shorter, drop UV pins, or split the island "
                     "with a seam")
        return text

    def _compression_note(self, z: np.ndarray, faces: np.ndarray) -> str:
        """Why reweighting leaves flips along a hard line: the line's UV edges next to the
        flipped faces (k,3) against their 3D lengths. A line that bends in the flat map
        (the bench line on face-50k turns by about 190 degrees without the rows) is
        straightened by crushing part of it, and the triangles around a crushed stretch
        fold whatever their weights (measured: exact reweighted solves, rotation re-fits
        and letting the line's vertices slide all left as many flips or more).
        '' when no line is shortened below COMPRESSION_NOTE of its 3D length there."""
        if self.rows is None:
            return ""
        touched = np.zeros(self.geom.n, dtype=bool)
        touched[faces.ravel()] = True
        worst = []
        for name, path, _ in self.reduction.collinear:
            path = np.asarray(path)
            near = touched[path[:-1]] | touched[path[1:]]
            if not near.any():
                continue
            uv = np.abs(np.diff(z[path]))[near]
            xyz = np.linalg.norm(np.diff(self.V[path], axis=0), axis=1)[near]
            ratio = float((uv / np.maximum(xyz, 1e-300)).min())
            if ratio < COMPRESSION_NOTE:
                worst.append(f"'{name}' to {100 * ratio:.2g}%")
        if not worst:
            return ""
        return ("; the straightened line is crushed there (" + ", ".join(worst) +
                " of its 3D edge length), which reweighting cannot unfold")

    def _slit_layout(self) -> np.ndarray | None:
        """(n,) complex flip-free layout with the island's first hard line straight where
        its rows put it (`slit_embedding`, as `slit_start` builds it), the other rows
        not held; None with UV pins, without a hard line, or when the embedding does not
        apply or flips."""
        red = self.reduction
        if self.n_user_pins or not red.collinear:
            return None
        if self._slit is not None:
            return self._slit[0]        # a second continuation start (after prevention)
        self._slit = (self._built_slit_layout(),)
        return self._slit[0]

    def _built_slit_layout(self) -> np.ndarray | None:
        """`_slit_layout` computed."""
        from .slit_embedding import slit_embedding
        red = self.reduction
        name, path, _ = self.rows.reduction.collinear[0]
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(self.V[path], axis=0), axis=1))]
        try:
            w = slit_embedding(self.geom, path,
                               red.scale[name] * arc if name in red.exact else arc)
        except MeshError:
            return None
        w = (w - w[path[0]]) * np.exp(1j * self.rows.directions[name])
        w = w - w[self.b[0]] + self.zc[0]
        return None if self.flipped(w).any() else w

    def continuation_start(self, z: np.ndarray):
        """A flip-free start that satisfies every hard row, for an island with a hard line
        (no UV pins) whose constrained ARAP map z folds: the slit embedding of its first
        hard line (`_slit_layout`: flip-free, that line's rows hold), moved towards z as far
        as that stays flip-free (`refine.move_toward`), then carried onto the other rows
        by the flip-free penalty continuation of the symmetric Dirichlet energy
        (`refine.descend_onto_rows` in the reweighted metric of `_RowsProxy`; it goes on
        descending once on the rows). Accepted only flip-free with every row to
        CONSISTENCY_TOL of the diameter. (Started from the free ARAP map instead, the
        continuation stalls: lion with the bench set kept 77 % of its misfit after 200
        iterations, camelhead's 33-edge line 22 %, as `slit_embedding`'s docstring found
        for plain proxy steps.) Returns (z_start, "") or (None, the reason)."""
        from .refine import descend_onto_rows, move_toward
        if self.rows is None or self.rows.penalty is not None:
            return None, "the continuation start needs hard rows only"
        w = self._slit_layout()
        if w is None:
            return None, ("no flip-free layout with a hard line straight to start from (the "
                          "slit embedding needs a hard line and no UV pins)")
        # both hold the line's rows, so the segment does: the other rows' misfit shrinks
        # along it, and the Tutte layout's distortion with it
        w = move_toward(self.geom, w, z, self.m_real)
        a, b = self.geom.complex_derivatives(w)
        thinnest = float((np.abs(a) ** 2 - np.abs(b) ** 2)[: self.m_real].min())
        if thinnest < CONTINUATION_MIN_DET:
            return None, (f"the straight-line layout is too crushed to start from (smallest "
                          f"det J {thinnest:.2g})")
        try:
            z, info = descend_onto_rows(self.geom, w, _RowsProxy(self), self.m_real,
                                        iterations=CONTINUATION_STEPS,
                                        refine_tolerance=CONTINUATION_TOLERANCE)
        except MeshError as exc:
            # a metric too ill-conditioned to factor (weights ~ s2^-4 next to a sliver)
            return None, f"the row continuation from the straight-line layout failed: {exc}"
        self.continuation = info
        diam = float(np.abs(z - z.mean()).max()) or 1.0
        res = self._system.row_residuals(z, self.rows.d).max(initial=0.0) / diam
        if self.flipped(z).any() or res > CONSISTENCY_TOL:
            return None, (f"the row continuation from the straight-line layout stopped after "
                          f"{info.iterations} steps with the rows missing by {res:.2g}")
        return z, ""

    def slit_start(self, z: np.ndarray):
        """A flip-free start that satisfies the rows when the island's only constraint is
        one hard line (`slit_embedding`): the line on a diameter of a circle at the
        positions its rows ask for (arc lengths times the scale for mode exact), turned to
        the line's direction, then moved towards the constrained ARAP map z as far as that
        stays flip-free (`refine.move_toward`; both satisfy the rows, so the segment does).

        Returns (z_start, "") or, when it does not apply, (z unchanged, the reason).
        """
        from .refine import move_toward
        from .slit_embedding import slit_embedding
        red = self.reduction
        if (self.rows is None or self.n_user_pins or len(red.collinear) != 1
                or len(red.names) != 1):
            return z, ("a flip-free start with the rows holding is built only for one hard "
                       "line without UV pins")
        name, path, _ = self.rows.reduction.collinear[0]
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(self.V[path], axis=0), axis=1))]
        try:
            w = slit_embedding(self.geom, path,
                               red.scale[name] * arc if name in red.exact else arc)
        except MeshError as exc:
            return z, f"no flip-free start with line '{name}' straight: {exc}"
        w = (w - w[path[0]]) * np.exp(1j * self.rows.directions[name])
        w = w - w[self.b[0]] + self.zc[0]
        diam = float(np.abs(w - w.mean()).max()) or 1.0
        res = self._system.row_residuals(w, self.rows.d).max(initial=0.0) / diam
        if self.flipped(w).any() or res > CONSISTENCY_TOL:
            return z, (f"the straight-line start for '{c.name}' flips or misses its rows "
                       f"(by {res:.2g})")
        w = move_toward(self.geom, w, z, self.m_real, free_scale=self.scale_free(w))
        self.warnings.append(
            f"overlap prevention left {int(self.flipped(z).sum())} flipped triangles around "
            f"line '{name}' (held by its vertices): the distortion refinement started "
            "from a flip-free layout with the line straight instead")
        return w, ""

    def _frozen(self) -> np.ndarray:
        """(n,) bool: UV pins and every vertex a constraint row touches (held by windowed
        overlap prevention, so the rows keep holding). The vertex that only fixes the
        translation when there are no UV pins is held only when nothing else is: holding it
        beside the rows would pin an arbitrary vertex (the one listed first) where the
        unweighted solve put it, and the layout would depend on the numbering."""
        frozen = np.zeros(self.geom.n, dtype=bool)
        frozen[self.b[: self.n_user_pins]] = True
        rows = self.rows
        if rows is not None:
            frozen[np.unique(rows.C.tocoo().col)] = True
            if rows.W.shape[1]:
                frozen[np.flatnonzero(np.asarray(abs(rows.W).sum(axis=1)).ravel())] = True
            if rows.penalty is not None:
                frozen[np.unique(rows.penalty.tocoo().col)] = True
        if not frozen.any():
            frozen[self.b[0]] = True
        return frozen

    def prevent_overlaps(self, z: np.ndarray, r: np.ndarray, max_rounds: int = 30,
                         stiffen: float = 2.0, cg_tolerance: float = 1e-5,
                         exact: bool = True):
        """Overlap prevention (ch. 6.3, `arap_core.prevent_overlaps`): while triangles are
        flipped, multiply their weights by `stiffen` and solve the global phase again (at
        most `max_rounds` rounds; the weights stay in `self.weight`).

        Two departures from re-solving the constrained global phase, both for speed (each
        round would cost a factorization of the whole island and, with constraints, a Schur
        complement):
        - the pins and every vertex of a constraint row stay where the constrained solve put
          them (`_frozen`), so the rows keep holding exactly and the reweighted problem is a
          plain Dirichlet problem on the other vertices;
        - that problem is solved by conjugate gradients preconditioned with the unweighted
          factor (the global phase's own when it has the same free vertices), and a round
          only decides which triangles to stiffen: it solves the WINDOW_RINGS rings around
          its flips exactly (a small factor, the rest held), then takes `round_cg` steps
          (ROUND_CG) on the island from there (none while few flips are left and their
          number falls: WINDOW_ONLY), and a layout without flips is solved exactly for
          the weights reached and tested again before it is accepted, unless `exact` is
          False (`OverlapSettings.window`, `round_cg`, `window_only`). Should those
          rounds end with flips, the prevention runs again from the same start with every
          round solved to `cg_tolerance`; an island with constraint rows has every round
          solved to `cg_tolerance` from the start (flips held by its constrained vertices
          can outlast every round).
        The rotations stay those of the last iteration. Known limit: flips held by the
        constrained vertices stay; `solve` then tries the conformal start and, for one hard
        line, the slit start, and reports what remains.

        exact : False when only a flip-free start is needed (the refinement follows): on a
            free island the first round's layout without flips is returned as it is, not
            solved exactly for the weights reached (`OverlapSettings.accept_flip_free`)

        Returns (z, rounds, cg_iterations); max_rounds <= 0 returns z as given.
        """
        if max_rounds <= 0 or not self.flipped(z).any():
            return z, 0, 0
        frozen = self._frozen()
        system = self._system
        factor = None
        if (system is not None and np.array_equal(system.free, ~frozen)
                and (self.rows is None or self.rows.penalty is None)):
            factor = system.factor          # the same matrix on the same free vertices
        # with constraint rows, flips held by the constrained vertices can outlast every
        # round: there the inexact rounds would only add a second run, so the rounds are
        # solved to cg_tolerance from the start
        settings = OverlapSettings(rounds=max_rounds, stiffen=stiffen,
                                   cg_tolerance=cg_tolerance,
                                   round_cg=self.round_cg if self.rows is None else 0,
                                   window=self.window if self.rows is None else 0,
                                   window_only=self.window_only, accept_flip_free=not exact)
        if self.rows is not None:
            return self._watched_rounds(z, r, frozen, settings, factor)
        if factor is not None:
            # the exact solve of the accepted layout refactors the global factor in place:
            # the global phase is not solved again, and the refinement's proxy refactors
            # that factor once more (`_reusable_factor`)
            settings = replace(settings, exact_in_place=True)
            self._spent_factor, self._system = factor, None
        res = prevent_overlaps(self.core, z, r, self.weight, frozen, settings, factor)
        rounds, cg_its = res.rounds, res.cg_iterations
        if res.flipped.any() and settings.round_cg:
            # the inexact rounds stiffened too little somewhere: every round solved to
            # cg_tolerance, from the same start, preconditioned as they would have been
            if settings.exact_in_place:
                factor = factor.refactor(system.Hff)
                self._spent_factor = factor
            res = prevent_overlaps(self.core, z, r, self.weight, frozen,
                                   replace(settings, round_cg=0, window=0), factor)
            rounds, cg_its = rounds + res.rounds, cg_its + res.cg_iterations
        self.weight[:] = res.weight
        return res.z, rounds, cg_its

    def _watched_rounds(self, z: np.ndarray, r: np.ndarray, frozen: np.ndarray,
                        settings: OverlapSettings, factor, refresh: bool = True):
        """`arap_core.prevent_overlaps` in blocks of WATCH_ROUNDS rounds (each block starts
        from the last one's layout and weights), stopped early after a block that did not
        halve the flip count when `_compression_note` finds a crushed hard line next to the
        flips (WATCH_ROUNDS). The flip count after every block is kept in
        `self.flip_counts`, the state to go on from in `self._prevention`
        (`resume_prevention`). Returns (z, rounds, cg_iterations); the weights reached
        are left in `self.weight`.

        refresh : the conjugate-gradient preconditioner (a factor of the held problem,
            made here when `factor` is None) is refactored for the weights each block
            starts from (numeric only, the pattern is the same). The unweighted factor
            drifts from L_w as stiffened weights grow by 2 per round: face-200k + bench set
            took 25 steps per round at 43 ms each (17.3 CPU s for 12 rounds), refreshed
            5 (5.5 s); flips after the 12 rounds 554 stale, 638 refreshed, 641 with every
            round solved to 1e-9 (the stale factor's 1e-5 stops are the further from the
            exact rounds). False: one preconditioner, the blocks are then the same rounds
            as one call."""
        from .linalg import factor_positive_definite
        mi = np.flatnonzero(~frozen)
        refresh = refresh and factor is None      # a factor handed in is not ours to change
        if factor is None:
            # the preconditioner one call would factor: the unweighted held problem
            factor = factor_positive_definite(
                self.core.laplacian(self.weight).tocsr()[mi][:, mi].tocsc())
        state = _PreventionState(z, r, frozen, settings, factor, refresh,
                                 self.weight.copy(), [int(self.flipped(z).sum())])
        self.stalled = self._run_blocks(state, watch=True)
        self._prevention = state
        self.flip_counts = state.counts
        self.weight[:] = state.weight
        return state.z, state.rounds, state.cg_iterations

    def _run_blocks(self, state: "_PreventionState", watch: bool) -> bool:
        """Blocks of WATCH_ROUNDS rounds from `state` (updated in place) until no flip is
        left, `state.settings.rounds` are run or (watch) the stop rule of
        `_watched_rounds` holds; True when that rule stopped them."""
        mi = np.flatnonzero(~state.frozen)
        settings = state.settings
        while state.rounds < settings.rounds:
            if state.refresh and state.rounds:
                state.factor = state.factor.refactor(
                    self.core.laplacian(state.weight).tocsr()[mi][:, mi].tocsc())
            block = min(WATCH_ROUNDS, settings.rounds - state.rounds)
            res = prevent_overlaps(self.core, state.z, state.r, state.weight, state.frozen,
                                   replace(settings, rounds=block), state.factor)
            state.z, state.weight = res.z, res.weight
            state.rounds += res.rounds
            state.cg_iterations += res.cg_iterations
            bad = res.flipped[: self.m_real]
            state.counts.append(int(bad.sum()))
            if not bad.any() or res.rounds < block:
                return False
            if watch and 2 * state.counts[-1] > state.counts[-2] and self._compression_note(
                    state.z, self.geom.F[: self.m_real][bad]):
                return True
        return False

    def resume_prevention(self):
        """The rounds `_watched_rounds` stopped before, for an island whose flips no
        flip-free start removed: the blocks go on without the stop rule up to the round
        bound, and the layout with the fewest flips among the stop and every later block
        is kept (past the stop the counts are not monotone: face-200k + bench set, refreshed
        preconditioner, after rounds 12, 15, ..., 30: 638 508 477 495 448 614 653).
        Returns (z, rounds run in all, cg_iterations in all); the kept layout's weights are
        left in `self.weight`."""
        state = self._prevention
        best = (state.counts[-1], state.z, state.weight.copy())
        settings = state.settings
        while state.rounds < settings.rounds and state.counts[-1]:
            before = state.rounds
            # one block at a time, to keep the best
            state.settings = replace(settings, rounds=min(settings.rounds,
                                                          state.rounds + WATCH_ROUNDS))
            self._run_blocks(state, watch=False)
            state.settings = settings
            if state.rounds == before:
                break
            if state.counts[-1] < best[0]:
                best = (state.counts[-1], state.z, state.weight.copy())
        self.flip_counts = state.counts
        self.weight[:] = best[2]
        self.stalled, self.resumed = False, True
        return best[1], state.rounds, state.cg_iterations

    def conformal_start(self, z: np.ndarray) -> np.ndarray:
        """A flip-free start for the refinement when overlap prevention leaves flips held
        by constrained vertices (arap.py's known limit): the constrained LSCM map of the
        island, and global rows rebuilt from its own rotations (so its line directions and
        branches are the ones it has), projected onto those rows in the Laplacian norm.
        Only for scale- and rotation-free constraints (mode similar, hard): exact lengths
        have no conformal counterpart. Returns z unchanged when LSCM does not help (its map
        flips too, or it refuses the constraints)."""
        from .arap_constraints import GlobalRows
        from .lscm import lscm
        if self.rows is None or self.reduction.exact:
            return z
        b, bc = self._user_pins
        try:
            # without LSCM's own flip reweighting: one factorization instead of up to seven,
            # and flip-free wherever the reweighted map was in the measured cases (camelhead
            # rectangle and perpendicular lines, halftunnel kept + straight)
            UV, _ = lscm(self.V, self.F_real, b, bc, rows=self.reduction,
                         reweight_iterations=0)
        except MeshError:
            return z
        geom = self.geom
        w = np.empty(geom.n, dtype=np.complex128)
        w[: self.n_real] = UV[:, 0] + 1j * UV[:, 1]
        if geom.n > self.n_real:
            fan = geom.F[self.m_real:]
            centre = fan.max(axis=1)                   # the virtual vertex of each fan face
            ring = np.where(fan == centre[:, None], -1, fan)
            for v in np.unique(centre):
                loop = np.unique(ring[centre == v])
                w[v] = w[loop[loop >= 0]].mean()
        if self.flipped(w).any():
            return z
        saved = (self.rows, self._system, self.weight.copy())
        self.weight[: self.m_real] = 1.0
        self.rows = GlobalRows(geom, self.V, self.reduction, self.local_phase(w), self._mu)
        self._build_system()
        L = geom.edge_matrix(geom.cotangent_edge_weights(self.weight))
        w_proj = self._system.solve(r=L @ w, zc=w[self.b], d=self.rows.d)
        diam = float(np.abs(w_proj - w_proj.mean()).max()) or 1.0
        ok = (not self.flipped(w_proj).any() and self._system.row_residuals(
            w_proj, self.rows.d).max(initial=0.0) <= CONSISTENCY_TOL * diam)
        if not ok:
            self.rows, self._system, self.weight = saved
            return z
        self.warnings.append(
            f"overlap prevention left {int(self.flipped(z).sum())} flipped triangles next to "
            "constrained vertices: the distortion refinement started from the constrained "
            "conformal map instead")
        return w_proj

    def refine(self, z: np.ndarray, iterations: int = 30):
        """Flip-free descent of the symmetric Dirichlet energy from z, with the global
        phase's matrix and rows as the proxy (`refine.refine_symmetric_dirichlet`): every
        step keeps the constraints and pins. Without rows the proxy is reweighted from the
        start's singular values (`_refinement_proxy`)."""
        from .refine import refine_symmetric_dirichlet
        a, b = self.geom.complex_derivatives(z)
        degenerate = np.flatnonzero((np.abs(b) >= np.abs(a))[: self.m_real])
        if len(degenerate):
            # zero-area triangles pass the flip test but make the energy infinite: no
            # descent can start there; say which faces and constraints, keep the layout
            self.warnings.append(self._degenerate_note(degenerate))
            return z, None
        free_scale = self.scale_free(z)
        system = self._system
        if self.rows is None:
            system = self._refinement_proxy(a, b, free_scale)

        def proxy_solve(g):
            return system.solve(r=-np.asarray(g))
        stop = {} if self.rows is not None else {"tolerance": (REFINE_TOLERANCE,
                                                               REFINE_WINDOW)}
        return refine_symmetric_dirichlet(self.geom, z, proxy_solve, self.m_real,
                                          iterations=iterations, free_scale=free_scale, **stop)

    def _refinement_proxy(self, a: np.ndarray, b: np.ndarray, free_scale: bool):
        """The refinement's proxy on an island without rows: the cotangent Laplacian with
        face weights 1 + 3/2 (s1^-k + s2^-k), k = REFINE_PROXY_EXPONENT, from the singular
        values of the start (dz/dw a, dz/dw_bar b (m,); at the symmetric Dirichlet optimal
        scale when the scale is free), on the pins. The refinement starts next to
        det J = 0 where overlap prevention unfolded triangles: the plain Laplacian's steps
        then end at the flip-free bound of a few faces (t ~ 1e-2 of the proxy step for
        most of the 21 iterations at face-200k), the weighted one moves those faces less.
        The global phase's factor is refactored in place (numeric only; its pattern is the
        same), so the global phase is rebuilt should it be needed again."""
        from .constrained import ConstrainedQuadratic, refactored
        m = self.m_real
        alpha, beta = np.abs(a[:m]) ** 2, np.abs(b[:m]) ** 2
        scale = 1.0
        if free_scale:
            area = self.geom.areas[:m]
            scale = float(((area * (alpha + beta) / (alpha - beta) ** 2).sum()
                           / (area * (alpha + beta)).sum()) ** 0.25)
        s1 = scale * (np.abs(a[:m]) + np.abs(b[:m]))
        s2 = scale * (np.abs(a[:m]) - np.abs(b[:m]))
        k = REFINE_PROXY_EXPONENT
        weight = self._base_weight.copy()
        weight[:m] *= 1.0 + 1.5 * (s1 ** -k + s2 ** -k)
        old = self._reusable_factor()
        return ConstrainedQuadratic(self.core.laplacian(weight), self.b,
                                    factor=refactored(old))

    def _reusable_factor(self):
        """The factor of the global phase's pattern on an island without rows, to be
        refactored in place: the global phase's own, or the one overlap prevention
        refactored for its exact solves (`OverlapSettings.exact_in_place`); the global
        phase is rebuilt should it be needed again."""
        if self._system is None and self._spent_factor is None:
            self._build_system()
        factor = self._spent_factor if self._system is None else self._system.factor
        self._system, self._spent_factor = None, None
        return factor

    def _degenerate_note(self, faces: np.ndarray) -> str:
        """Report text for real faces of zero UV area (the refinement is skipped), naming
        them and the constraints whose vertices they touch."""
        from .errors import listing, quoted
        near = self._near(self.geom.F[faces])
        where = f", next to constraints {quoted(near)}" if near else ""
        return (f"distortion refinement skipped: {len(faces)} triangles have zero area in the "
                f"ARAP layout (faces {listing(self._caller_faces(faces))}){where}; relax or "
                "shorten the constraints there, or split the island with a seam")

    def _caller_faces(self, faces: np.ndarray) -> list[int]:
        """Real faces (k,) in the caller's numbering (`face_labels`), sorted."""
        faces = np.asarray(faces)
        return sorted((faces if self.face_labels is None else self.face_labels[faces]).tolist())

    def _near(self, corners: np.ndarray) -> list[str]:
        """Names of the constraints with a vertex among `corners` (k,3), in island order."""
        red = self.reduction
        if red is None:
            return []
        touched = np.zeros(self.geom.n, dtype=bool)
        touched[np.asarray(corners).ravel()] = True
        return [name for name in red.names if touched[red.support[name]].any()]

    def scale_free(self, z: np.ndarray) -> bool:
        """True when scaling the map about its centroid keeps every row and pin: no UV pins,
        and rows that are homogeneous in vertex differences (similar-mode features; exact
        lengths and fixed positions are not). Tested on z itself: twice the map about its
        centroid must satisfy the rows as well as z does."""
        if self.n_user_pins:
            return False
        if self.rows is None:
            return True
        if self.rows.penalty is not None:
            return False                       # soft rows: no scale claim made
        c = z.mean()
        diam = float(np.abs(z - c).max()) or 1.0
        res = self._system.row_residuals(c + 2 * (z - c), self.rows.d) / diam
        return bool(res.max(initial=0.0) <= CONSISTENCY_TOL)


@dataclass
class _PreventionState:
    """Where `ARAPSolver._watched_rounds` left overlap prevention: layout z (n,), rotations
    r (m,), held vertices (n,) bool, the settings, the preconditioner factor and whether it
    is refreshed per block, the weights (m,), the flip counts after every block, rounds and
    conjugate-gradient iterations run."""
    z: np.ndarray
    r: np.ndarray
    frozen: np.ndarray
    settings: OverlapSettings
    factor: object
    refresh: bool
    weight: np.ndarray
    counts: list
    rounds: int = 0
    cg_iterations: int = 0


class _RowsProxy:
    """The proxy metric of `refine.descend_onto_rows` for an ARAPSolver's island: the
    cotangent Laplacian with per-face weights w_T = 1 + 3 (s1^-k + s2^-k) / 2 from the
    current singular values, k = PROXY_EXPONENT (at k = 4 the scalar part of the symmetric
    Dirichlet Hessian, f''(s) = 2 + 6 s^-4 per direction, halved; 3.5 the geometric mean of
    its stretch and flip eigenvalues on a sliver, see PROXY_EXPONENT), on the island's rows
    and pins."""

    def __init__(self, solver, every: int = PROXY_UPDATE,
                 every_on_rows: int = PROXY_UPDATE_ON_ROWS):
        self.solver = solver
        self.system = None
        self.reduction = None           # `EdgeReduction` of the first system
        self.every, self.every_on_rows, self.calls = every, every_on_rows, 0
        self.on_rows = False            # the last `restore` found the rows holding

    def update(self, a, b):
        """New weights from the derivatives a, b (m_real,) on every `every`-th call, or
        every `every_on_rows`-th once the rows hold (each one refactorization of the
        reduced system)."""
        from .constrained import ConstrainedQuadratic, EdgeReduction
        self.calls += 1
        every = self.every_on_rows if self.on_rows else self.every
        if self.system is not None and (self.calls - 1) % every:
            return
        sv = self.solver
        s1, s2 = np.abs(a) + np.abs(b), np.abs(a) - np.abs(b)
        weight = sv._base_weight.copy()
        weight[: sv.m_real] *= 1.0 + 1.5 * (s1 ** -PROXY_EXPONENT + s2 ** -PROXY_EXPONENT)
        rows = sv.rows
        ew = sv.core.edge_weights(weight)
        # csr: the form `reweighted` keeps (a csc one was converted at every update)
        L = sv.geom.edge_matrix(ew, fmt="csr")
        if self.system is not None and self.reduction is not None:
            # the same rows and elimination every time: the reduced matrix gathered from
            # the edge weights, the last reduced factor refactored (its symbolic analysis
            # kept); the old system is not used after
            self.system = self.system.reweighted(L, self.reduction.matrix(ew))
            return
        first = sv._system
        if self.system is None and first is not None and first.real_split:
            # the global phase's system has the same rows, pins and pattern: its
            # elimination serves (no second substitution), its reduced matrix's pattern
            # is the one gathered here; refactored at every update, the first factor is
            # made in the reduced matrix's own order (its supernodes whole), which pays
            # for the extra ordering time within a few updates
            self.reduction = EdgeReduction(first, sv.geom.edges)
            self.system = first.reweighted(L, self.reduction.matrix(ew), fresh=True)
            return
        previous = None if self.system is None else self.system.reduced_factor
        self.system = ConstrainedQuadratic.refactoring(
            previous, L, sv.b, rows.C, rows.W, rows.sources, ordering="reduced")
        if self.system.real_split:
            self.reduction = EdgeReduction(self.system, sv.geom.edges)

    def descent(self, g):
        return self.system.solve(r=-np.asarray(g))

    def restore(self, x, tolerance: float = 0.0):
        rows, system = self.solver.rows, self.system
        res = float(np.linalg.norm(system.row_residuals(x, rows.d)))
        # descend_onto_rows' tolerance for being on the rows: there its step is not taken
        self.on_rows = res <= tolerance * (float(np.abs(x - x.mean()).max()) or 1.0)
        if self.on_rows:
            return None, res
        p = system.solve(zc=np.zeros(len(self.solver.b), dtype=np.complex128),
                         d=rows.d - rows.C @ x, e=-np.real(rows.W.conj().T @ x))
        return p, res


def arap(V, F, b=None, bc=None, rows=None, geom=None, **options):
    """One-shot ARAP parameterization. rows : `rows.IslandRows` or None; geom : MeshGeometry
    of (V, F) if already built; options : `ARAPSolver.solve`'s (iterations, tolerance,
    refine, ...). Returns (UV, ARAPInfo). An island of at least LOCALITY_VERTICES vertices
    without rows and pins is solved renumbered (`_renumbered`)."""
    if rows is None and b is None and len(V) >= LOCALITY_VERTICES:
        return _renumbered(V, F, geom, options)
    return ARAPSolver(V, F, b, bc, rows, geom=geom).solve(**options)


def _renumbered(V, F, geom, options):
    """`arap` of a free island in the renumbering of `mesh.locality_order`, its UV
    (n,2) returned in the caller's numbering: the same problem, so the layout to
    rounding. Faces a warning names are the caller's (`ARAPSolver.face_labels`); on a
    MeshError the island is solved again as given, so that the error names the caller's
    vertices and faces too (the checks that raise most of them come before any solve)."""
    from .mesh import locality_order
    geom = MeshGeometry(V, F) if geom is None else geom     # validates V and F
    order, faces = locality_order(geom.V, geom.F)
    # vertex 0 holds the translation and face 0 roots the rotation field's tree: kept first,
    # the layout is the caller's (not turned and moved)
    order = np.r_[0, order[order != 0]]
    faces = np.r_[0, faces[faces != 0]]
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))
    try:
        solver = ARAPSolver(geom.V[order], inverse[geom.F[faces]])
        solver.face_labels = faces
        UV_local, info = solver.solve(**options)
    except MeshError:
        return ARAPSolver(V, F, geom=geom).solve(**options)
    UV = np.empty_like(UV_local)
    UV[order] = UV_local
    return UV, info
