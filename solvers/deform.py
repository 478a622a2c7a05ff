"""ARAP deformation of an existing 2D layout and constraint enforcement on it (paper ch. 7).

Deformation (ch. 7.2). The rest shape is the *current* layout: complex UVs z0 = u + iv, per
face the reference edges E_k = z0_{k+2} - z0_{k+1} (opposite corner k) and the weights
c_k = cot(angle k) / 2 of the UV triangle. The energy of a layout z with face rotations r_T,

    E(z, r) = sum_T w_T sum_k c_k |z_{k+2} - z_{k+1} - r_T E_k|^2 = z^H L z - 2 Re(r^H B^H z) + K,

is the ARAP energy of ch. 6.1 with the layout itself as the flat reference (L the weighted
cotangent Laplacian of the layout, B (n,m) the divergence of the rotated reference edges,
b = B r the right-hand side of ch. 6.1.2). Rotations start at identity, so the current layout
is the minimiser (E = 0) until handles move. Vertices with prescribed positions (handles,
constrained vertices) are constants removed from the global system (ch. 7.2):

    L_ff z_f = (B r)_f - L_fb z_b,

one real Cholesky-type factor of L_ff for both coordinates (complex right-hand side) and every
update with the same fixed set. The local phase is the exact minimiser over unit r_T:
r_T = S_T / |S_T| with S = B^H z (a weighted 2x2 Procrustes per face, ch. 6.1.1). Neither
phase increases E. All of it is `arap_core.ARAPEnergy` with the layout as reference, the core
ARAP of ch. 6 runs on the flat 3D faces; the global phase is `constrained.ConstrainedQuadratic`
with the fixed vertices as its pins, and overlap prevention (ch. 6.3) after a deformation is
`arap_core.prevent_overlaps` with the fixed vertices held and the rotations re-iterated in
every round (`DEFORM_OVERLAP`).

UV triangles of zero area have no cotangents; they take the 3D triangle's (when V is given),
the best available statement of their intended shape, with their (degenerate) UV edges as
reference. The weights are unsigned (|cross|), so a triangle already flipped in the layout
keeps its flipped rest shape and the form stays positive semidefinite.

Enforcement (ch. 7.1 then 7.2): the constrained vertices get target positions
(`constraints.targets`), then the island follows by the deformation with those vertices
fixed (`solve.enforce_constraints`). Every vertex prescribed (by constraints or handles)
leaves nothing to deform: ConstraintError, not a silent copy of the targets.

Interactive handles (ch. 7.2), `HandleDeformer`: the selected vertices are handles moved by
a similarity-or-affine transform about their centre; the other enforced constraints are held
at their enforced positions, and a constraint that shares a vertex with the handles moves
with them as a whole (so G/R/uniform S keep it exactly satisfied). Each update reuses one
factor (`Deformer.update`); `finish` is the one-shot `deform` of the rest layout with the
final targets, i.e. exactly what the Python/batch path computes for the same targets.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .arap_core import (ARAPEnergy, OverlapSettings, prevent_overlaps,
                        signed_double_areas as _signed_double_areas)
from .errors import ConstraintError, MeshError
from .info import SolveInfo
from .linalg import records_backend
from .mesh import as_layout

# A UV triangle whose doubled area is below this fraction of the squared mean UV edge length
# is degenerate for cotangent weights (cot would exceed ~1e12).
DEGENERATE_AREA = 1e-12
# Overlap prevention of the deformation: every round re-iterates the rotations (ten global
# phases with one matrix), so each round's matrix is factored and solved directly.
DEFORM_OVERLAP = OverlapSettings(rounds=40, stiffen=4.0, rotation_iterations=10,
                                 tolerance=1e-8, refactor=True)


def _cotangents_2d(z: np.ndarray, F: np.ndarray):
    """(m,3) cot of each corner angle of the UV triangles (unsigned) and (m,) bool degenerate."""
    zf = z[F]
    E = np.stack([zf[:, 2] - zf[:, 1], zf[:, 0] - zf[:, 2], zf[:, 1] - zf[:, 0]], axis=1)
    dbl = np.abs(_signed_double_areas(z, F))
    scale = np.abs(E).mean() ** 2 if len(E) else 1.0
    bad = dbl <= DEGENERATE_AREA * scale
    cots = np.empty((len(F), 3))
    for k in range(3):
        # angle at corner k between -E_{k+2} and E_{k+1}
        cots[:, k] = np.real(np.conj(-E[:, (k + 2) % 3]) * E[:, (k + 1) % 3]) / \
            np.where(bad, 1.0, dbl)
    return cots, bad, E


def _layout_energy(z0: np.ndarray, F: np.ndarray, V) -> ARAPEnergy:
    """The ARAP energy whose reference is the layout z0 (n,) complex (ch. 7.2): its UV edges,
    its UV cotangents, and for UV triangles of zero area the 3D triangle's cotangents (the
    best available statement of their intended shape) with their degenerate UV edges.

    Raises MeshError for zero-area UV triangles when V is None.
    """
    from .mesh import MeshGeometry
    cots, bad, E = _cotangents_2d(z0, F)
    if bad.any():
        if V is None:
            raise MeshError(f"{int(bad.sum())} UV triangles have zero area; pass the 3D "
                            "positions to weight them")
        cots[bad] = MeshGeometry(V, F[bad]).cotangents
    # the layout in the plane only gives the topology (edges, edge matrices)
    topology = MeshGeometry(np.column_stack([z0.real, z0.imag, np.zeros(len(z0))]), F)
    return ARAPEnergy(topology, E, cots, np.sign(_signed_double_areas(z0, F)))


def _check_layout(UV: np.ndarray, F: np.ndarray, fixed: np.ndarray) -> None:
    """Raise MeshError for a malformed layout or unused vertices, ConstraintError for a
    fixed set that is empty, out of range or everything."""
    if UV.ndim != 2 or UV.shape[1] != 2:
        raise MeshError(f"UV array must have shape (n,2), got {UV.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MeshError(f"face array must have shape (m,3), m > 0, got {F.shape}")
    if not np.isfinite(UV).all():
        raise MeshError("UVs contain NaN or infinity")
    n = len(UV)
    if F.min() < 0 or F.max() >= n:
        raise MeshError(f"face indices out of range 0..{n - 1}")
    if len(fixed) == 0:
        raise ConstraintError("no vertex is fixed: select handle vertices (or constrain "
                              "some) so the deformation has something to follow")
    if fixed.min() < 0 or fixed.max() >= n:
        raise ConstraintError(f"fixed vertex index out of range 0..{n - 1}")
    if len(fixed) == n:
        raise ConstraintError("every vertex is fixed: nothing is left to deform "
                              "(deselect some handles)")
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        raise MeshError(f"{int((~used).sum())} vertices are not used by any triangle")


def _check_anchored(L, fixed: np.ndarray) -> None:
    """A component without a fixed vertex makes L_ff singular: say which problem it is."""
    from scipy.sparse.csgraph import connected_components
    ncomp, label = connected_components(abs(L) > 0, directed=False)
    loose = np.setdiff1d(np.arange(ncomp), label[fixed])
    if ncomp > 1 and len(loose):
        raise ConstraintError(f"the island has {ncomp} separate parts and {len(loose)} of "
                              "them have no fixed vertex")


@dataclass
class DeformInfo(SolveInfo):
    """SolveInfo plus the deformation history: energies after each global phase,
    iterations run, new flips (faces whose orientation reversed against the input layout),
    and (enforcement) the constraints' residuals on the layout it started from."""
    energies: list[float] = field(default_factory=list)
    iterations: int = 0
    new_flips: int = 0
    reweight_rounds: int = 0
    residuals_before: list = field(default_factory=list)


class Deformer:
    """Precomputed ARAP deformation of one layout with a fixed set of prescribed vertices:
    the ARAP energy of `arap_core` with the layout as its reference (module docstring).

    Parameters
    ----------
    UV : (n,2) float64 the current layout (rest shape)
    F : (m,3) int triangles (one connected piece; every vertex used)
    fixed : (k,) int vertices whose positions are prescribed in every update (handles and
        constrained vertices), 1 <= k < n
    V : (n,3) float64 optional 3D positions, for the weights of zero-area UV triangles
    face_weight : (m,) float64 optional per-face factor w_T (overlap prevention)

    Raises
    ------
    ConstraintError when no vertex or every vertex is fixed, or a part of the island has no
    fixed vertex (it could drift freely); MeshError for unused vertices or zero-area UV
    triangles without V.
    """

    def __init__(self, UV, F, fixed, V=None, face_weight=None):
        from .constrained import ConstrainedQuadratic
        UV = np.asarray(UV, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        fixed = np.unique(np.asarray(fixed, dtype=np.int64).ravel())
        _check_layout(UV, F, fixed)
        n = len(UV)
        self.n, self.m = n, len(F)
        self.F = F
        self.z0 = UV[:, 0] + 1j * UV[:, 1]
        self.core = _layout_energy(self.z0, F, V)
        self.E = self.core.E
        self.face_weight = np.ones(self.m) if face_weight is None else \
            np.asarray(face_weight, dtype=np.float64).copy()
        self.L = self.core.laplacian(self.face_weight)
        free_mask = np.ones(n, dtype=bool)
        free_mask[fixed] = False
        self.fixed, self.free = fixed, np.flatnonzero(free_mask)
        _check_anchored(self.L, fixed)
        t0 = time.perf_counter()
        self._system = ConstrainedQuadratic(self.L, fixed)
        self.factor_time = time.perf_counter() - t0
        self._factor = self._system.factor
        self._B = self.core.divergence_matrix(self.face_weight)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the rest layout with identity rotations."""
        self.z = self.z0.copy()
        self.r = np.ones(self.m, dtype=np.complex128)

    @property
    def UV(self) -> np.ndarray:
        """(n,2) float64 the current deformed layout."""
        return np.column_stack([self.z.real, self.z.imag])

    # ------------------------------------------------------------------ phases
    def _targets(self, targets) -> np.ndarray:
        T = np.asarray(targets, dtype=np.float64)
        if T.shape != (len(self.fixed), 2):
            raise ValueError(f"targets must have shape ({len(self.fixed)},2) (one per fixed "
                             f"vertex, in sorted vertex order), got {T.shape}")
        if not np.isfinite(T).all():
            raise ConstraintError("handle positions contain NaN or infinity")
        return T[:, 0] + 1j * T[:, 1]

    def global_phase(self, r: np.ndarray, zb: np.ndarray) -> np.ndarray:
        """(n,) complex z minimising E for rotations r (m,) with z_fixed = zb: the free part
        solves L_ff z_f = (B r)_f - L_fb zb by one back-substitution on the kept factor."""
        return self._system.solve(self._B @ r, zb)

    def local_phase(self, z: np.ndarray) -> np.ndarray:
        """(m,) unit complex rotations minimising E for the layout z."""
        return self.core.local_phase(z)

    def energy(self, z: np.ndarray, r: np.ndarray) -> float:
        """E(z, r) (module docstring), summed per face (no cancellation: exactly 0 at the
        rest layout)."""
        return self.core.energy(z, r, self.face_weight)

    # ------------------------------------------------------------------ drivers
    def update(self, targets, iterations: int = 3) -> np.ndarray:
        """Interactive path: the fixed vertices move to `targets`, `iterations` global/local
        rounds from the previous state's rotations (warm start), the factor reused.

        targets : (k,2) float64 positions of `self.fixed` (sorted vertex order)
        Returns (n,2) float64 the new layout (also kept as the state).
        """
        zb = self._targets(targets)
        r = self.r
        z = self.z
        for _ in range(max(iterations, 1)):
            z = self.global_phase(r, zb)
            r = self.local_phase(z)
        self.z, self.r = z, r
        return self.UV

    def solve(self, targets, iterations: int = 50, tolerance: float = 1e-8,
              warm: bool = True):
        """Iterate to convergence: stop when the relative energy decrease of a round is below
        `tolerance` or after `iterations` rounds.

        warm : start from the current state (else from the rest layout, identity rotations)
        Returns (UV (n,2), energies after each global phase).
        """
        zb = self._targets(targets)
        if not warm:
            self.reset()
        r = self.r
        z = self.global_phase(r, zb)
        energies = [self.energy(z, r)]
        for _ in range(iterations):
            r = self.local_phase(z)
            z = self.global_phase(r, zb)
            energies.append(self.energy(z, r))
            if energies[-2] - energies[-1] <= tolerance * max(energies[-2], 1e-300):
                break
        self.z, self.r = z, self.local_phase(z)
        return self.UV, energies


def flipped_faces(UV: np.ndarray, F: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(m,) bool faces whose UV orientation is opposite to the reference layout's (faces
    degenerate in either layout do not count)."""
    z = UV[:, 0] + 1j * UV[:, 1]
    z0 = reference[:, 0] + 1j * reference[:, 1]
    return _signed_double_areas(z, F) * _signed_double_areas(z0, F) < 0


def _prevent_flips(d: Deformer, settings: OverlapSettings, energies: list):
    """Overlap prevention (ch. 6.3, `arap_core.prevent_overlaps`) of the deformer's solved
    state against its rest layout, the fixed vertices held at their targets. `energies` is
    extended by those of the rounds. Returns (UV (n,2), new flips, rounds)."""
    frozen = np.zeros(d.n, dtype=bool)
    frozen[d.fixed] = True
    res = prevent_overlaps(d.core, d.z, d.r, d.face_weight, frozen, settings)
    energies += res.energies
    return np.column_stack([res.z.real, res.z.imag]), int(res.flipped.sum()), res.rounds


def deform(UV, F, b, bc, V=None, iterations: int = 50, tolerance: float = 1e-8,
           overlap: OverlapSettings = DEFORM_OVERLAP):
    """One-shot ARAP deformation of a layout with vertices b moved to bc.

    Parameters
    ----------
    UV : (n,2) float64 current layout, F : (m,3) int triangles
    b : (k,) int prescribed vertices, bc : (k,2) float64 their new positions
    V : (n,3) optional 3D positions (weights of zero-area UV triangles)
    iterations, tolerance : see `Deformer.solve`
    overlap : overlap prevention (ch. 6.3): while faces are flipped against the input
        layout, multiply their weight by `overlap.stiffen` and solve again (a new factor,
        `overlap.rotation_iterations` local/global rounds warm started), at most
        `overlap.rounds` times (0 disables it); `overlap.tolerance` ends each round's
        iterations. The default stiffens hard and re-iterates: fewer, stronger rounds reach
        a flip-free layout sooner than many gentle ones.

    Returns
    -------
    UV : (n,2) float64, info : DeformInfo
    """
    b = np.asarray(b, dtype=np.int64).ravel()
    bc = np.asarray(bc, dtype=np.float64).reshape(-1, 2)
    if len(b) != len(bc):
        raise ValueError("b and bc must have the same length")
    if len(np.unique(b)) != len(b):
        raise ConstraintError("a vertex is prescribed twice")
    order = np.argsort(b)
    out, info = deform_steps(UV, F, b[order], [bc[order]], V, iterations, tolerance, overlap)
    info.method = "ARAP deform"
    return out, info


@records_backend
def deform_steps(UV, F, b, steps, V=None, iterations: int = 50, tolerance: float = 1e-8,
                 overlap: OverlapSettings = DEFORM_OVERLAP):
    """ARAP deformation of a layout through gradual steps (ch. 7.1): the vertices b move to
    each step's positions in turn, the island following from the previous step (warm
    started, one factor), then overlap prevention after the last.

    UV : (n,2) float64 rest layout, F : (m,3) int; b : (k,) int64 sorted prescribed
    vertices; steps : list of (k,2) their positions per step (the last: the targets);
    V, iterations, tolerance, overlap : as in `deform`.

    Returns (UV (n,2) float64, DeformInfo). Raises as `Deformer`; MeshError for a
    non-finite result.
    """
    t0 = time.perf_counter()
    UV0 = np.asarray(UV, dtype=np.float64)
    d = Deformer(UV0, F, b, V)
    energies = []
    for bc in steps:
        out, e = d.solve(bc, iterations, tolerance)
        energies += e
    out, new_flips, rounds = _prevent_flips(d, overlap, energies)
    if not np.isfinite(out).all():
        raise MeshError("deformation produced non-finite coordinates (degenerate layout)")
    timings = {"factor": d.factor_time, "deformation": time.perf_counter() - t0}
    info = DeformInfo("ARAP deform", time.perf_counter() - t0, b, [], timings,
                      energies=energies, iterations=max(len(energies) - 1, 0),
                      new_flips=new_flips, reweight_rounds=rounds)
    if info.new_flips:
        info.warnings.append(f"{info.new_flips} triangles flipped by the deformation")
    return out, info


def everything_fixed(what: str) -> ConstraintError:
    return ConstraintError(f"every vertex of the island is {what}: nothing is left to deform "
                           "(remove a constraint or deselect some handles)")


# ---------------------------------------------------------------------------- handles
def similarity_targets(P, pivot, offset=(0.0, 0.0), angle: float = 0.0,
                       scale=(1.0, 1.0)) -> np.ndarray:
    """(k,2) pivot + offset + R(angle) diag(scale) (P - pivot): the handle transform
    (Blender's G / R / S about the handles' centre; a per-axis scale is an axis-locked S)."""
    P = np.asarray(P, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]]) * np.asarray(scale, dtype=np.float64)[None, :]
    pivot = np.asarray(pivot, dtype=np.float64)
    return (P - pivot) @ R.T + pivot + np.asarray(offset, dtype=np.float64)


class HandleDeformer:
    """Interactive ARAP handles on one island with its other constraints enforced (ch. 7.2).

    Parameters
    ----------
    V : (n,3), F : (m,3), UV : (n,2) the island and its current layout (the rest shape)
    handles : (h,) int the vertices the user drags (at least one)
    targets : where the island's enforceable constraints go (`constraints.targets.
        EnforcedTargets`: b, steps, groups, warnings), or None; they are held there, and a
        group that shares a vertex with the handles joins them and moves with the transform
        as a whole
    iterations : local/global rounds per interactive update
    measure : callable UV (n,2) -> residuals of the constraints, run by `finish`, or None

    Attributes
    ----------
    b : (k,) int64 all prescribed vertices (sorted), moving : (k,) bool those that follow
        the transform, base : (k,2) their positions before any transform (enforced
        positions for constrained vertices, the layout elsewhere), pivot : (2,) the centre
        of the handles (mean of their base positions)

    Raises
    ------
    ConstraintError: no handle, a handle index out of range, every vertex a handle or
    constrained (nothing left to deform), constraints that cannot be enforced.
    """

    def __init__(self, V, F, UV, handles, targets=None, iterations: int = 3, measure=None):
        V, F, UV = as_layout(V, F, UV)
        handles = np.unique(np.asarray(handles, dtype=np.int64).ravel())
        if len(handles) == 0:
            raise ConstraintError("no handle selected: select the UVs to drag")
        if handles.min() < 0 or handles.max() >= len(V):
            raise ConstraintError(f"handle index out of range 0..{len(V) - 1}")
        held = np.zeros(0, dtype=np.int64) if targets is None else targets.b
        self.warnings = [] if targets is None else list(targets.warnings)
        base = {int(v): UV[v] for v in handles}
        base.update({int(v): p for v, p in zip(held, targets.steps[-1])} if len(held) else {})
        moving = set(map(int, handles))
        self.carried = []
        for name, idx in ({} if targets is None else targets.groups).items():
            if np.isin(idx, handles).any():
                moving.update(map(int, idx))
                self.carried.append(name)
        b = np.array(sorted(base), dtype=np.int64)
        if len(b) == len(V):
            raise everything_fixed("a handle or constrained" if len(held) else "a handle")
        self.V, self.F, self.UV0 = V, F, UV
        self.handles, self.b = handles, b
        self.base = np.array([base[int(v)] for v in b])
        self.moving = np.isin(b, np.fromiter(moving, dtype=np.int64))
        self.pivot = UV[handles].mean(axis=0)
        self.iterations = iterations
        self.measure = measure
        self.deformer = Deformer(UV, F, b, V)

    def targets(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0)) -> np.ndarray:
        """(k,2) positions of `b` for a transform of the handles (`similarity_targets`)."""
        T = self.base.copy()
        T[self.moving] = similarity_targets(self.base[self.moving], self.pivot, offset,
                                            angle, scale)
        return T

    def update(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0)) -> np.ndarray:
        """One interactive frame: (n,2) layout with the handles transformed, `iterations`
        warm-started rounds on the reused factor."""
        return self.deformer.update(self.targets(offset, angle, scale), self.iterations)

    def update_offsets(self, offsets) -> np.ndarray:
        """One interactive frame with a per-handle offset (h,2) (or one (2,) for all)
        added to the handles' base positions; constrained vertices that are not handles
        stay where they are."""
        off = np.broadcast_to(np.asarray(offsets, dtype=np.float64),
                              (len(self.handles), 2))
        T = self.base.copy()
        T[np.searchsorted(self.b, self.handles)] += off
        return self.deformer.update(T, self.iterations)

    def finish(self, offset=(0.0, 0.0), angle: float = 0.0, scale=(1.0, 1.0), targets=None,
               **options):
        """The converged result for the final transform (or explicit `targets` (k,2)):
        exactly `deform(UV, F, b, targets, V, **options)` of the rest layout, overlap
        prevention included, with the residuals `measure` gives.
        Returns (UV (n,2), DeformInfo)."""
        T = self.targets(offset, angle, scale) if targets is None else targets
        out, info = deform(self.UV0, self.F, self.b, T, self.V, **options)
        info.method = "ARAP handles"
        info.warnings = self.warnings + info.warnings
        if self.measure is not None:
            info.residuals = self.measure(out)
        return out, info
