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

Enforcement (ch. 7.1 then 7.2), `enforce_constraints`: target positions for the constrained
vertices — lines and circles by the isometric curvature flow (`curve_flow`), kept shapes and
regions by the Procrustes fit of their 3D shape projected on its best-fit plane
(`procrustes.fit_shape`), pins at their UV — then the island follows by the deformation with
those vertices fixed. Vertices shared by several constraints are handled in a fixed order
(pins, regions, shapes, circles, lines): each later constraint is fitted rigidly through the
vertices already placed (one shared vertex: rotation about it; two or more: they must agree,
else ConstraintError naming both). Lines with a direction are rotated to it about their
centre. Angle and rectangle constraints are not enforced here (reported in the warnings and
residuals).

Modes. `similar` (the default) keeps the layout's own scale: lines and circles keep their UV
edge lengths (the flow is isometric in UV), kept shapes and regions are fitted with a scale.
`exact` means what it means for the unwrap (ch. 6.2.2): the feature gets its 3D size times
`Constraint.scale` -- every chain edge its 3D length times `scale` (a straight line or the
cyclic polygon of those lengths; gradual steps interpolate the edge lengths linearly and
project the flow's angles onto the closed curves of those lengths), shapes and regions the
rigid fit of their planar 3D shape scaled by `scale`. On a layout packed into 0-1 an exact
feature is therefore usually far from the island's scale: choose `scale` accordingly or use
`similar`. The residuals then also count the relative length error (`constraints.residuals`).

Every vertex of the island prescribed (by constraints or handles) leaves nothing to deform:
ConstraintError, not a silent copy of the targets.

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
from .methods import SolveInfo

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
    iterations run, new flips (faces whose orientation reversed against the input layout)."""
    energies: list[float] = field(default_factory=list)
    iterations: int = 0
    new_flips: int = 0
    reweight_rounds: int = 0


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
        self._system = ConstrainedQuadratic(self.L, free_mask)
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
    t0 = time.perf_counter()
    b = np.asarray(b, dtype=np.int64).ravel()
    bc = np.asarray(bc, dtype=np.float64).reshape(-1, 2)
    if len(b) != len(bc):
        raise ValueError("b and bc must have the same length")
    if len(np.unique(b)) != len(b):
        raise ConstraintError("a vertex is prescribed twice")
    order = np.argsort(b)
    b, bc = b[order], bc[order]
    UV0 = np.asarray(UV, dtype=np.float64)
    d = Deformer(UV0, F, b, V)
    out, energies = d.solve(bc, iterations, tolerance)
    timings = {"factor": d.factor_time}
    out, new_flips, rounds = _prevent_flips(d, overlap, energies)
    if not np.isfinite(out).all():
        raise MeshError("deformation produced non-finite coordinates (degenerate layout)")
    info = DeformInfo("ARAP deform", time.perf_counter() - t0, b, [], timings,
                      energies=energies, iterations=len(energies) - 1,
                      new_flips=new_flips, reweight_rounds=rounds)
    if info.new_flips:
        info.warnings.append(f"{info.new_flips} triangles flipped by the deformation")
    return out, info


# ---------------------------------------------------------------------------- enforcement
# the order in which constraints sharing vertices are placed (earlier ones win, later ones
# are fitted rigidly through what is already placed)
_ORDER = {"pin": 0, "keep_region": 1, "keep_shape": 2, "circle": 3, "line": 4}
# the types `enforce_constraints` moves; the others are only reported
ENFORCED_TYPES = tuple(_ORDER)
# shared vertices must agree to this fraction of the constraint's size (rounding of the fits)
SHARED_TOLERANCE = 1e-9


def _chain(c):
    """(path, closed) of an island-level chain constraint (keep_shape repeats its first
    vertex at the end when closed, circles never do)."""
    v = np.asarray(c.vertices, dtype=np.int64)
    if c.type == "circle":
        return v, True
    if c.type == "keep_shape" and len(v) > 2 and v[0] == v[-1]:
        return v[:-1], True
    return v, False


def _exact_lengths(seq, P, target, closed, orientation, name):
    """Mode exact for a line or circle: the flow's curves `seq` (steps,k,2) of the UV curve P
    rebuilt with edge lengths moving linearly from P's to `target` (e,), the last step exactly
    the straight line / cyclic polygon of `target`, each aligned to P (ch. 7.1 Procrustes).
    Closed intermediate curves are the closed curves of those lengths nearest the flow's
    turning angles in the flow metric (`curve_flow.project_closed`)."""
    from .curve_flow import project_closed, rebuild, target_turning, turning_angles
    from .procrustes import align_curve
    lengths0, _, _ = turning_angles(P, closed, name)
    final = target_turning(target, closed, orientation, name)   # unreachable: raises here
    steps = len(seq)
    out = np.empty_like(seq)
    for s in range(steps):
        t = (s + 1) / steps
        lt = lengths0 + t * (target - lengths0)
        if s == steps - 1:
            phi = final
        else:
            _, phi, _ = turning_angles(seq[s], closed, name)
            if closed:
                phi = project_closed(lt, phi, target_turning(lt, True, orientation, name),
                                     orientation, name)
        out[s] = align_curve(rebuild(lt, phi, closed), P, closed)
    return out


def _schedule(c, V, F, UV, steps):
    """Vertices of constraint c and their target positions after each gradual step.

    Returns idx (k,), positions (steps, k, 2), weights for refitting through shared vertices.
    """
    from ..constraints.reduce import face_normals, loop_orientation
    from .curve_flow import curve_flow
    from .procrustes import curve_mass, curve_centre, fit_shape
    frac = (np.arange(1, steps + 1) / steps)[:, None, None]
    exact = c.mode == "exact"
    if exact and not (np.isfinite(c.scale) and c.scale > 0):
        raise ConstraintError(f"'{c.name}': mode exact needs a positive scale, got {c.scale}",
                              [c.name])
    if c.type == "pin":
        idx = np.array([c.vertex], dtype=np.int64)
        return idx, np.broadcast_to(np.asarray(c.uv, float), (steps, 1, 2)).copy(), None
    if c.type == "keep_region":
        faces = np.asarray(c.faces, dtype=np.int64)
        idx = np.unique(F[faces])
        local = np.searchsorted(idx, F[faces])
        area = 0.5 * np.linalg.norm(face_normals(V, F[faces]), axis=1)
        w = np.bincount(local.ravel(), np.repeat(area / 3, 3), minlength=len(idx))
        # exact: the 3D shape times c.scale, fitted rigidly (module docstring, modes)
        fit = fit_shape(V[idx] * (c.scale if exact else 1.0), UV[idx], w,
                        face_normals(V, F[faces]).sum(axis=0), scale=not exact)
        # ch. 7.1: gradual steps interpolate linearly between the old and the fitted positions
        return idx, UV[idx] + frac * (fit - UV[idx]), w
    idx, closed = _chain(c)
    if c.type == "keep_shape":
        touching = np.isin(F, idx).any(axis=1)
        w = curve_mass(UV[idx], closed)
        fit = fit_shape(V[idx] * (c.scale if exact else 1.0), UV[idx], w,
                        face_normals(V, F[touching]).sum(axis=0), scale=not exact)
        return idx, UV[idx] + frac * (fit - UV[idx]), w
    closed = c.type == "circle"
    orientation = loop_orientation(V, F, idx) if closed else None
    seq = curve_flow(UV[idx], closed, steps, orientation=orientation, name=c.name)
    if exact:
        nxt = np.roll(idx, -1) if closed else idx[1:]
        cur = idx if closed else idx[:-1]
        target = c.scale * np.linalg.norm(V[nxt] - V[cur], axis=1)
        seq = _exact_lengths(seq, UV[idx], target, closed, orientation or 1, c.name)
    if closed:
        return idx, seq, curve_mass(UV[idx], True)
    if c.direction != "FREE":
        theta = {"U": 0.0, "V": np.pi / 2}.get(c.direction, np.radians(c.direction_degrees))
        for s in range(steps):
            z = seq[s, :, 0] + 1j * seq[s, :, 1]
            d = z[-1] - z[0]
            # lines are undirected: turn to theta or theta + pi, whichever is nearer
            turn = np.angle(np.exp(1j * theta) / d * abs(d))
            turn = (turn + np.pi / 2) % np.pi - np.pi / 2
            m = curve_centre(seq[s], False)
            zc = m[0] + 1j * m[1]
            z = zc + (z - zc) * np.exp(1j * turn * (s + 1) / steps)
            seq[s] = np.column_stack([z.real, z.imag])
    return idx, seq, curve_mass(UV[idx], False)


def _place(c, idx, P, weights, placed, owner, UV):
    """Fit proposal P (k,2) of constraint c rigidly through its vertices already placed."""
    from .procrustes import apply, procrustes
    have = np.array([int(v) in placed for v in idx])
    if not have.any():
        return P
    A = np.flatnonzero(have)
    Q = np.array([placed[int(idx[a])] for a in A])
    size = max(np.ptp(P, axis=0).max(), np.ptp(UV[idx], axis=0).max(), 1e-300)
    if len(A) == 1:
        a = A[0]
        if len(idx) == 1:
            return Q
        # rotate about the shared vertex, fitting the rest to where it was
        out = apply(P, *procrustes(P, UV[idx], weights, centre=(P[a], Q[0])))
    else:
        out = apply(P, *procrustes(P[A], Q))
        gap = np.abs(out[A] - Q).max()
        if gap > SHARED_TOLERANCE * size:
            others = sorted({owner[int(idx[a])] for a in A})
            why = (": its target cannot be reached keeping its edge lengths"
                   if c.type in ("line", "circle") else "")
            raise ConstraintError(
                f"'{c.name}' shares {len(A)} vertices with {', '.join(map(repr, others))}; "
                f"both cannot hold at once (they disagree by {gap / size:.2g} of its size)"
                f"{why}", [c.name, *others])
    out[A] = Q
    return out


def _prepare(V, F, UV):
    from .mesh import as_mesh
    V, F = as_mesh(V, F)
    UV = np.asarray(UV, dtype=np.float64)
    if UV.shape != (len(V), 2):
        raise MeshError(f"UV array must have shape ({len(V)},2), got {UV.shape}")
    if not np.isfinite(UV).all():
        raise MeshError("UVs contain NaN or infinity")
    return V, F, UV


@dataclass
class EnforcedTargets:
    """Where `enforce_constraints` puts the constrained vertices (ch. 7.1).

    b : (k,) int64 constrained vertices, sorted
    steps : list of (k,2) float64 their positions after each gradual step (last: the targets)
    owner : {vertex: name of the constraint that placed it}
    groups : {constraint name: (k_c,) its vertices}
    active : the enabled island-level constraints, reduction : their `Reduction`
    warnings : notes (planarity, constraints only reported)
    """
    b: np.ndarray
    steps: list
    owner: dict
    groups: dict
    active: list
    reduction: object
    warnings: list


def constraint_targets(V, F, UV, constraints, steps: int = 1,
                       require: bool = True) -> EnforcedTargets:
    """Target positions of the constrained vertices of a layout (paper ch. 7.1).

    V : (n,3), F : (m,3), UV : (n,2) the island and its layout; constraints : island-level
    constraints; steps : gradual steps; require : raise when nothing is enforceable (else an
    empty `b`).

    Raises ConstraintError as `enforce_constraints`.
    """
    from ..constraints.reduce import reduce_island
    V, F, UV = _prepare(V, F, UV)
    if steps < 1:
        raise ValueError("steps must be at least 1")
    active = [c for c in constraints if c.enabled]
    red = reduce_island(V, F, active)          # validates every constraint, names the bad one
    todo = sorted((c for c in active if c.type in _ORDER), key=lambda c: _ORDER[c.type])
    if not todo and require:
        raise ConstraintError("no line, circle, kept shape, kept region or pin to enforce "
                              "on this island")
    warnings = list(red.warnings)
    skipped = [c.name for c in active if c.type not in _ORDER]
    if skipped:
        warnings.append(f"not enforced on an existing layout (reported only): "
                        f"{', '.join(skipped)}")
    plans = [(c, *_schedule(c, V, F, UV, steps)) for c in todo]
    per_step, owner = [], {}
    for s in range(steps):
        placed, owner = {}, {}
        for c, idx, seq, w in plans:
            P = _place(c, idx, seq[s], w, placed, owner, UV)
            for v, p in zip(idx, P):
                placed.setdefault(int(v), p)
                owner.setdefault(int(v), c.name)
        per_step.append(placed)
    b = np.array(sorted(per_step[-1]) if per_step else [], dtype=np.int64)
    bcs = [np.array([placed[int(v)] for v in b]).reshape(-1, 2) for placed in per_step]
    groups = {c.name: np.asarray(idx, dtype=np.int64) for c, idx, _, _ in plans}
    return EnforcedTargets(b, bcs, owner, groups, active, red, warnings)


def _everything_fixed(what: str) -> ConstraintError:
    return ConstraintError(f"every vertex of the island is {what}: nothing is left to deform "
                           "(remove a constraint or deselect some handles)")


def enforce_constraints(V, F, UV, constraints, steps: int = 1, iterations: int = 50,
                        tolerance: float = 1e-8, max_reweight: int = 40, stiffen: float = 4.0,
                        reweight_iterations: int = 10):
    """Enforce constraints on an existing layout by deforming it (paper ch. 7).

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int the island
    UV : (n,2) float64 its current layout
    constraints : island-level `constraints.model.Constraint` list (`constraints.chains`);
        lines, circles, keep_shape, keep_region and pins are enforced, angle and rectangle
        constraints only reported; mode exact: 3D size times `scale` (module docstring)
    steps : gradual steps; each moves the constrained vertices a step further (curve flow
        steps, linear interpolation for fitted shapes) and deforms the island
    iterations, tolerance : local/global rounds per step (`Deformer.solve`)
    max_reweight, stiffen, reweight_iterations : overlap prevention after the last step
        (`deform`); max_reweight=0 disables it

    Returns
    -------
    UV : (n,2) float64 the new layout
    info : DeformInfo with one residual per constraint (`constraints.residuals`, exact
        constraints with their length error)

    Raises
    ------
    ConstraintError for constraints that cannot be reduced or reached (a loop whose longest
    edge is at least half its length, zero-length chain edges, an exact loop whose 3D edge
    lengths have no inscribed polygon), constraints that share vertices and disagree,
    nothing to enforce, or every vertex constrained; MeshError for a bad mesh or layout.
    """
    from ..constraints.residuals import constraint_residuals
    t0 = time.perf_counter()
    V, F, UV = _prepare(V, F, UV)
    tg = constraint_targets(V, F, UV, constraints, steps)
    timings = {"targets": time.perf_counter() - t0}
    b, bcs = tg.b, tg.steps
    if len(b) == len(V):
        raise _everything_fixed("constrained")
    t1 = time.perf_counter()
    d = Deformer(UV, F, b, V)
    energies = []
    for bc in bcs:
        out, e = d.solve(bc, iterations, tolerance)
        energies += e
    overlap = OverlapSettings(max_reweight, stiffen, reweight_iterations, tolerance,
                              refactor=True)
    out, new_flips, rounds = _prevent_flips(d, overlap, energies)
    timings["deformation"] = time.perf_counter() - t1
    if not np.isfinite(out).all():
        raise MeshError("deformation produced non-finite coordinates (degenerate layout)")
    info = DeformInfo("Enforce", time.perf_counter() - t0, b, tg.warnings, timings,
                      constraint_residuals(out, F, tg.active, tg.reduction, V),
                      energies=energies, iterations=max(len(energies) - 1, 0),
                      new_flips=new_flips, reweight_rounds=rounds)
    if new_flips:
        info.warnings.append(f"{new_flips} triangles flipped by the deformation")
    return out, info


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
    constraints : island-level constraints; the enforceable ones are placed once
        (`constraint_targets`) and held there; one that shares a vertex with the handles
        joins them and moves with the transform as a whole
    iterations : local/global rounds per interactive update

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

    def __init__(self, V, F, UV, handles, constraints=(), iterations: int = 3):
        V, F, UV = _prepare(V, F, UV)
        handles = np.unique(np.asarray(handles, dtype=np.int64).ravel())
        if len(handles) == 0:
            raise ConstraintError("no handle selected: select the UVs to drag")
        if handles.min() < 0 or handles.max() >= len(V):
            raise ConstraintError(f"handle index out of range 0..{len(V) - 1}")
        tg = constraint_targets(V, F, UV, constraints, require=False)
        self.warnings = list(tg.warnings)
        base = {int(v): UV[v] for v in handles}
        base.update({int(v): p for v, p in zip(tg.b, tg.steps[-1])} if len(tg.b) else {})
        moving = set(map(int, handles))
        self.carried = []
        for name, idx in tg.groups.items():
            if np.isin(idx, handles).any():
                moving.update(map(int, idx))
                self.carried.append(name)
        b = np.array(sorted(base), dtype=np.int64)
        if len(b) == len(V):
            raise _everything_fixed("a handle or constrained" if len(tg.b) else "a handle")
        self.V, self.F, self.UV0 = V, F, UV
        self.handles, self.b = handles, b
        self.base = np.array([base[int(v)] for v in b])
        self.moving = np.isin(b, np.fromiter(moving, dtype=np.int64))
        self.pivot = UV[handles].mean(axis=0)
        self.iterations = iterations
        self.active, self.reduction = tg.active, tg.reduction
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
        prevention included, with the residuals of the island's constraints.
        Returns (UV (n,2), DeformInfo)."""
        from ..constraints.residuals import constraint_residuals
        T = self.targets(offset, angle, scale) if targets is None else targets
        out, info = deform(self.UV0, self.F, self.b, T, self.V, **options)
        info.method = "ARAP handles"
        info.warnings = self.warnings + info.warnings
        if self.active:
            info.residuals = constraint_residuals(out, self.F, self.active, self.reduction,
                                                  self.V)
        return out, info
