"""Where enforcement puts the constrained vertices of an existing layout (paper ch. 7.1).

The deformation's compile step: each enforceable constraint of an island becomes target
positions for its vertices — lines and circles by the isometric curvature flow
(`solvers.curve_flow`), kept shapes and regions by the Procrustes fit of their 3D shape
projected on its best-fit plane (`solvers.procrustes.fit_shape`), pins at their UV — after
each gradual step. The deformation (`solvers.deform`) then receives only fixed vertices and
their positions.

Vertices shared by several constraints are placed in a fixed order (pins, regions, shapes,
circles, lines): each later constraint is fitted rigidly through the vertices already placed
(one shared vertex: rotation about it; two or more: they must agree, else ConstraintError
naming both). Lines with a direction are rotated to it about their centre. Angle and
rectangle constraints are not enforced here (reported in the warnings and residuals).

Modes. `similar` keeps the layout's own scale: lines and circles keep their UV edge lengths
(the flow is isometric in UV), kept shapes and regions are fitted with a scale. `exact`
gives the feature its 3D size times `Constraint.scale` (ch. 6.2.2): every chain edge its 3D
length times `scale` (gradual steps interpolate the edge lengths linearly and project the
flow's angles onto the closed curves of those lengths), shapes and regions the rigid fit of
their planar 3D shape scaled by `scale`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..solvers.curve_flow import (curve_flow, project_closed, rebuild, target_turning,
                                  turning_angles)
from ..solvers.errors import ConstraintError
from ..solvers.mesh import as_layout
from ..solvers.planar import face_normals
from ..solvers.procrustes import (align_curve, apply, curve_centre, curve_mass, fit_shape,
                                  procrustes)
from .reduce import loop_orientation, reduce_island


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
    V, F, UV = as_layout(V, F, UV)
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
