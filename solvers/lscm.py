"""Least-squares conformal map (LSCM / DNCP, paper ch. 4.1).

Energy. Write the UV map as one complex number per vertex, z = u + iv, and lay every face flat
isometrically with corners w_k = x_k + i y_k (counter-clockwise). On a face the linear map has
anti-holomorphic derivative dz/dw_bar = (i / 4A) sum_k z_k e_k, with e_k = w_{k+2} - w_{k+1}
the edge opposite corner k. Since E_D - A = 2 A |dz/dw_bar|^2 per face, the conformal energy
of the paper,

    E_C = E_D - A = sum_T 1/(8 A_T) |sum_k z_k e_k|^2 = z^H H z,

is a Hermitian form whose real part is half the cotangent Laplacian (the Dirichlet energy) and
whose imaginary part is the signed-area term; the per-face area terms cancel across interior
edges, leaving exactly the boundary area term of ch. 4.1. ``area_weighted=True`` divides each
face's term by its area (normalised by the mean area so the energy stays scale-free): the
Mullen et al. weighting the paper describes; the area terms then no longer telescope. It is
an option, not the default: measured against unit weights on the shared meshes it was as
conformal or slightly worse on every disc (README), the paper's ch. 4.1 gives no numbers.

Holes. Inner boundary loops are closed by virtual fans for the solve (Blender's unwrap does the
same, `fill_holes`), otherwise free-boundary LSCM shrinks them to points and overlaps.

Pins. E_C is invariant under z -> a z + b, so two vertices are fixed. Without user pins we
take the farthest pair of *boundary* vertices by shortest edge paths (double sweep): pinning
interior vertices, as Blender's bounding-box choice can, folds the map around them (DESIGN.md
measured 2466 flips on camelhead).

Solve. Minimising z^H H z with z_b fixed gives H_ff z_f = -H_fb z_b, a Hermitian positive
definite n x n complex system, about half the cost of the equivalent 2n x 2n real one.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from .errors import MeshError
from .constrained import (CONSISTENCY_TOL, ConstrainedQuadratic, PinnedQuadratic, refactored,
                          rows_last)
from . import linalg
from .mesh import MeshGeometry, compressed_matrix, one_loop_disc, row_norms
from .assemble import (collinear_rows, constraint_rows, line_directions, lock_rows,
                       row_vertices)
from .pins import geodesic_distance, island_pins, two_pins
from .planar import fitted_direction
from .info import SolveInfo
from .metrics import flip_warning, flipped_triangles
from .linalg import _lapack, records_backend
from .rows import EdgeRelation


def conformal_energy_matrix(geom: MeshGeometry, face_weight=None, cotangents=None):
    """(n,n) complex Hermitian scipy.sparse.csr_matrix H with E_C = z^H H z.

    Face T contributes w_T/(8A_T) conj(e_j) e_k at (j,k): real part -w_T cot(theta_l)/4 (a
    weighted cotangent Laplacian over 2) and, for each halfedge i->j of T, imaginary part
    +w_T/4 at (i,j) (its signed-area term). Summed per edge; with w_T = 1 the interior area
    terms cancel exactly and only the boundary area term of ch. 4.1 remains.

    face_weight : (m,) w_T, default 1. The Mullen et al. weighting of ch. 4.1 is
        w_T = mean(A)/A_T.
    cotangents : (m,3) cotangents of prescribed corner angles, default the mesh's own. The
        energy depends on each face's shape only (its angles), so this is the conformal
        energy towards flattened angles: the position rebuild of LinABF (paper ch. 5.1.1).
    """
    # unit weights (the default) are not multiplied in: the same numbers, fewer passes
    w = None if face_weight is None else np.asarray(face_weight, dtype=np.float64)
    H = geom.halfedges
    _, inverse, _ = geom._undirected
    along = np.where(H[:, 0] < H[:, 1], 1.0, -1.0)        # halfedge runs min -> max
    area_term = np.bincount(inverse, weights=along * (0.25 if w is None else np.tile(w, 3) / 4),
                            minlength=len(geom.edges))
    if cotangents is None:
        cot_weights = geom.cotangent_edge_weights(w)
    else:   # as MeshGeometry.cotangent_edge_weights, from the given cotangents
        cot = np.asarray(cotangents, dtype=np.float64)
        cot = cot if w is None else cot * w[:, None]
        cot_weights = np.bincount(inverse, weights=0.5 * cot.T.ravel(),
                                  minlength=len(geom.edges))
    # cot_weights / 2 - 1j * area_term by parts (the same numbers, no complex temporaries)
    weights = np.empty(len(cot_weights), dtype=np.complex128)
    weights.real = cot_weights / 2
    weights.imag = 0.0 - area_term
    return geom.edge_matrix(weights, fmt="csr")



# Islands of fewer vertices take `free_one_loop_lscm` when they can: its sorts (radix
# passes on uint16 vertex indices, `mesh._key_order`) and per-halfedge arrays cost less than
# `MeshGeometry`'s passes up to 60k vertices (README, "One-loop islands"); from 2^16
# vertices on its sorts are numpy's quicksort and it loses (664 against 617 ms at 100k).
ONE_LOOP_BELOW = 2 ** 16


@dataclass(frozen=True)
class LSCMSettings:
    """Options of `lscm`.

    area_weighted : divide each face's energy by its (normalised) area (the Mullen et al.
        weighting of ch. 4.1). Off by default: on the shared disc meshes the unit weight is
        as conformal or better (README)
    fill_holes : close inner boundary loops with virtual fans for the solve (as Blender's
        unwrap does); the virtual faces take part in the energy and are dropped afterwards.
        Each virtual face is weighted mean(A_real)/A_T, so it counts like one average real
        face whatever its size: a large fan then keeps its hole open without pulling the
        real faces around it
    schur_max_rows : real rows of the complex-linear constraint rows up to which they join
        the Schur complement (default `constrained.SCHUR_MAX_ROWS`; 0: always the KKT path)
    reweight_iterations : with constraints, rounds of scale-invariant reweighting
        (`_reweighted`); 0 gives the plain constrained LSCM of ch. 4.2
    """
    area_weighted: bool = False
    fill_holes: bool = True
    schur_max_rows: int | None = None
    reweight_iterations: int = 6


@records_backend
def lscm(V, F, b=None, bc=None, rows=None, geom=None, **options):
    """Free-boundary least-squares conformal map of one disc-like island.

    Parameters
    ----------
    V : (n,3) float64 vertex positions
    F : (m,3) int triangles (one connected, consistently oriented, manifold piece with a boundary)
    b : (k,) int pinned vertices, or None/empty to pin the farthest boundary pair
    bc : (k,2) float64 UV positions of the pins
    rows : `rows.IslandRows` of the island's constraints (paper ch. 4.2, compiled by
        `constraints.compile`), see `solve_constrained`; their pins join `b`, `bc`
    geom : MeshGeometry of (V, F) when the caller built it already
    options : fields of `LSCMSettings`

    Returns
    -------
    UV : (n,2) float64
    info : SolveInfo (pins used, time, warnings)

    Raises
    ------
    MeshError for an island that cannot be unwrapped; ConstraintError (naming them) for
    hard constraints that contradict each other or the pins.
    """
    t0 = time.perf_counter()
    opt = LSCMSettings(**options)
    if rows is None and not opt.area_weighted and _no_pins(b) and _no_pins(bc):
        # free LSCM of a disc-like island: the lean path when it applies
        geom = MeshGeometry(V, F) if geom is None else geom
        out = free_one_loop_lscm(geom, t0, opt.fill_holes) if geom.n < ONE_LOOP_BELOW \
            else None
        if out is not None:
            return out
    timings = {}
    geom = MeshGeometry(V, F) if geom is None else geom
    geom.check_disc_like()
    n_real, m_real = geom.n, geom.m
    weight = geom.areas.mean() / geom.areas if opt.area_weighted else np.ones(geom.m)
    unit = not opt.area_weighted
    if opt.fill_holes and len(geom.boundary_loops) > 1:
        mean_area = geom.areas.mean()
        geom = geom.filled_geometry()
        weight = np.concatenate([weight, mean_area / geom.areas[m_real:]])
        unit = False
    timings["checks"] = time.perf_counter() - t0
    b, bc, warnings = island_pins(V, b, bc, rows)
    n_user_pins = len(b)
    b, zc = two_pins(geom, b, bc[:, 0] + 1j * bc[:, 1], geodesic_distance, warnings)
    timings["pins"] = time.perf_counter() - t0 - timings["checks"]
    H = conformal_energy_matrix(geom, None if unit else weight)
    t1 = time.perf_counter()
    timings["assemble"] = t1 - t0 - timings["checks"] - timings["pins"]
    # without rows the pins alone: blocks by index arithmetic, no constrained set-up; with
    # rows the rows' vertices are eliminated last, so the constrained solves reuse this
    # factor (`ConstrainedQuadratic`'s rows-last path)
    plain = (ConstrainedQuadratic(H, b, factor=rows_last(row_vertices(rows, geom.F)))
             if rows is not None else PinnedQuadratic(H, b))
    t2 = time.perf_counter()
    timings["factor"] = t2 - t1
    z = plain.unconstrained(zc=zc)
    timings["solve"] = time.perf_counter() - t2
    reweight_rounds = 0
    if rows is not None:
        problem = ConstrainedLSCM(geom, b, zc, rows, n_real, m_real, n_user_pins,
                                  opt.schur_max_rows,
                                  rounds_follow=opt.reweight_iterations > 0,
                                  previous=plain)
        z_unc = z
        problem.z_free = z_unc
        local = []
        z = solve_constrained(problem, H, z_unc, local, timings, plain.factor)
        if opt.reweight_iterations:
            z, local, objectives = _reweighted(problem, weight, z, local, timings,
                                               opt.reweight_iterations, plain.factor)
            reweight_rounds = len(objectives) - 1
        warnings += local
    UV = np.column_stack([z.real, z.imag])[:n_real]
    flipped = report_flips(UV, geom.F[:m_real], warnings, "LSCM")
    return UV, SolveInfo("LSCM", time.perf_counter() - t0, b, warnings, timings, [], flipped,
                         reweight_rounds=reweight_rounds)


def _no_pins(x) -> bool:
    """True for pins (b or bc) not given: None or empty."""
    return x is None or np.size(x) == 0


def free_one_loop_lscm(geom: MeshGeometry, t0, fill_holes: bool = True):
    """Free LSCM (no pins given, no rows, unit weights) of a disc-like island, or None
    when a check fails: the general path of `lscm` then runs and names every fault as
    before.

    The same numbers as the general path (`MeshGeometry`, `two_pins`,
    `conformal_energy_matrix`, `PinnedQuadratic`) by the same operations, bit for bit,
    without its objects: the checks in one pass over the halfedges (`mesh.one_loop_disc`),
    connectivity from the pins' shortest-path sweep, H's csr written from the halfedges.
    An island with holes (fill_holes) is filled by the general path's fans first
    (`_filled_disc`), its fans weighted as there. Below
    `linalg.DENSE_BELOW` free vertices under the automatic backend choice H_ff is written
    dense and factored by LAPACK directly (`linalg.DenseFactor`'s calls), above it by
    CHOLMOD directly (`_cholmod_pinned_solve`). geom : the island's MeshGeometry, of which
    only V and F are read (an island that steps aside leaves its edges there for the
    general path: `mesh.one_loop_disc`); t0 the call's start (perf_counter). Returns
    (UV (n,2), SolveInfo) like `lscm`.
    """
    timings = {}
    V, F = geom.V, geom.F
    n_real, w = len(V), None
    d = one_loop_disc(V, F, geom)
    if d is None and fill_holes:
        d, w = _filled_disc(V, F, geom)
        V = d.vertices if d is not None else V
    if d is None:
        return None
    t1 = time.perf_counter()
    timings["checks"] = t1 - t0
    pins = _one_loop_pins(V, d)
    if pins is None:
        return None
    p, q, dist = pins
    t2 = time.perf_counter()
    timings["pins"] = t2 - t1
    if d.n - 2 < linalg.DENSE_BELOW and linalg._automatic():
        D = (_one_loop_energy_dense(d) if w is None
             else _dense_of(_one_loop_energy_arrays(d, w)))
        timings["assemble"] = time.perf_counter() - t2
        z = _dense_pinned_solve(D, p, q, dist, timings)
        if z is None:
            return None
        linalg._record("dense")
    elif linalg._automatic() and linalg.backend() == "cholmod":
        arrays = _one_loop_energy_arrays(d, w)
        timings["assemble"] = time.perf_counter() - t2
        z = _cholmod_pinned_solve(arrays, d.n, p, q, dist, timings)
        if z is None:
            return None
        linalg._record("cholmod")
    else:
        data, indices, indptr, _ = _one_loop_energy_arrays(d, w)
        H = compressed_matrix("csr", data, indices, indptr, (d.n, d.n))
        t3 = time.perf_counter()
        timings["assemble"] = t3 - t2
        plain = PinnedQuadratic(H, [p, q])
        t4 = time.perf_counter()
        timings["factor"] = t4 - t3
        z = plain.unconstrained(zc=np.array([0.0, dist + 0j]))
        timings["solve"] = time.perf_counter() - t4
    z = z[:n_real]                               # the hole fans' centres dropped
    UV = z.view(np.float64).reshape(-1, 2)       # column_stack([z.real, z.imag]), no copy
    warnings: list[str] = []
    flipped = _flip_count(z, F)
    if flipped:                                  # the warning naming them, as before
        flipped = report_flips(UV, F, warnings, "LSCM")
    return UV, SolveInfo("LSCM", time.perf_counter() - t0, np.array([p, q]), warnings,
                         timings, [], flipped)


def _filled_disc(V, F, geom):
    """(d, w) for an island whose boundary is several loops: `mesh.OneLoopDisc` d of the
    hole-filled mesh (`MeshGeometry.filled_holes`, the general path's fans; d.vertices its
    positions) and w (m+k,) the face weights of `lscm`'s general path (1 on the real faces,
    mean(A_real)/A_T on the fans'), or (None, None) when the island is not such a one or a
    check fails: a bow-tie vertex (`boundary_loops`), a handle (Euler's formula on the
    filled mesh), a zero-area real face, checked against the real faces' mean edge length
    as the general path checks the island before filling it (the fans are not checked
    there). geom : the island's MeshGeometry, with the edges `one_loop_disc` leaves on a
    manifold, oriented island (else this is not tried)."""
    if "_undirected" not in geom.__dict__:
        return None, None
    try:
        loops = geom.boundary_loops
    except MeshError:                   # a bow-tie vertex: the general checks name it
        return None, None
    filled = geom.filled_holes() if len(loops) > 1 else None
    d = None if filled is None else one_loop_disc(*filled)
    if d is None:
        return None, None
    m, mf = len(F), d.m
    real = d.lengths.reshape(3, mf)[:, :m].ravel()
    double = d.double_areas
    if np.minimum.reduce(double[:m]) <= \
            1e-14 * max(float(np.add.reduce(real)) / len(real), 1e-300) ** 2:
        return None, None
    areas = 0.5 * double
    w = np.ones(mf)
    w[m:] = areas[:m].mean() / areas[m:]
    d.vertices = filled[0]
    return d, w


def _one_loop_pins(V, d):
    """(a, b, distance) of `pins.farthest_boundary_pair` on `mesh.OneLoopDisc` d (the same
    operations), or None when the sweep leaves a vertex unreached (another piece) or finds
    no second vertex."""
    bnd, m, n = d.boundary, d.m, d.n
    P = d.tails                               # corners 1, 2, 0 of every face
    areas = 0.5 * d.double_areas
    # the reductions called directly: the wrappers of sum and argmax are a third of them
    add = np.add.reduce
    centroid = add((P[2 * m:] + P[:m] + P[m:2 * m]) / 3 * areas[:, None], 0) / add(areas)
    Vb = V.take(bnd, axis=0)
    start = bnd[row_norms(Vb - centroid).argmax()]
    a = bnd[row_norms(Vb - V[start]).argmax()]
    if n < SWEEP_IN_PYTHON_BELOW:
        da = _small_sweep(d, int(a))
    else:
        from scipy.sparse.csgraph import dijkstra
        G = compressed_matrix("csr", d.graph_lengths, d.keys % n, d.indptr, (n, n))
        da = dijkstra(G, directed=True, indices=np.array([a]), min_only=True)
    b = bnd[da[bnd].argmax()]
    dist = float(da[b])
    if a == b or not (np.logical_and.reduce(np.isfinite(da)) and dist > 0):
        return None
    return int(a), int(b), dist


# Vertices below which the pins' sweep runs on Python lists and heapq rather than scipy's
# dijkstra, whose fixed cost (graph validation, argument checks: about 55 us) is more than
# the whole sweep on a small island (README, "Small islands").
SWEEP_IN_PYTHON_BELOW = 64


def _small_sweep(d, a: int) -> np.ndarray:
    """(n,) shortest edge-path distances from vertex a over `mesh.OneLoopDisc` d's symmetric
    edge graph (inf where unreached): scipy's `dijkstra(..., min_only=True)` bit for bit.
    Both relax d(u) + w(u, v) from settled vertices only, and floating-point addition of a
    non-negative w is monotone in d(u), so each computes the least left-to-right path sum
    over all paths, whatever order the heap breaks ties in."""
    from heapq import heappop, heappush
    n = d.n
    cols = (d.keys % n).tolist()
    w = d.graph_lengths.tolist()
    ptr = d.indptr.tolist()
    dist = [np.inf] * n
    dist[a] = 0.0
    heap = [(0.0, a)]
    while heap:
        du, u = heappop(heap)
        if du > dist[u]:
            continue                    # a stale entry: u was settled nearer
        for j in range(ptr[u], ptr[u + 1]):
            nd = du + w[j]
            v = cols[j]
            if nd < dist[v]:
                dist[v] = nd
                heappush(heap, (nd, v))
    return np.array(dist)


def _one_loop_energy(d):
    """(n,n) complex csr H = `conformal_energy_matrix` of `mesh.OneLoopDisc` d with unit
    weights, the same arrays (`MeshGeometry.edge_matrix`'s csr) bit for bit: per edge
    -(c1 + c2)/4 (a sum of two terms in either order) and the area terms +-i/4 of the
    boundary halfedges (0 on interior edges), on the diagonal the edges' sums in the order
    of their other vertex, as the edge list's bincount adds them."""
    data, indices, indptr, _ = _one_loop_energy_arrays(d)
    return compressed_matrix("csr", data, indices, indptr, (d.n, d.n))


def _one_loop_energy_arrays(d, w=None):
    """(data, indices, indptr, rows) of `_one_loop_energy`'s csr H, int64 indices, and
    rows (nnz,) the row of every entry. w : (m,) face weights or None (unit): then H is
    `conformal_energy_matrix(geom, w)`'s, per edge -(w1 c1 + w2 c2)/4 and the area terms
    +-(w_self - w_twin)/4 (either order: two terms)."""
    n, m3, b = d.n, 3 * d.m, d.boundary_mask
    w3 = None if w is None else np.tile(w, 3)           # per halfedge, corner-major
    c = d.cotangents if w is None else d.cotangents * w3
    q = -0.25 * c
    # halfedge t -> h: H[t, h] = -c/4 + i/4 plus its twin's -c/4 - i/4; the boundary
    # halfedges' reversed pairs (h, t) = -c/4 - i/4
    vals = np.empty(len(d.keys), dtype=np.complex128)
    vals.real[:m3] = q + np.where(b, 0.0, q.take(d.twin))
    vals.real[m3:] = q[b]
    if w is None:
        vals.imag[:m3] = 0.25 * b
        vals.imag[m3:] = -0.25
    else:
        a = 0.25 * w3
        vals.imag[:m3] = np.where(b, a, a - a.take(d.twin))
        vals.imag[m3:] = -a[b]
    vals = vals[d.graph_order]
    keys, indptr = d.keys, d.indptr
    rows = keys // n
    cols = keys - rows * n
    diag = np.bincount(rows, weights=-vals.real, minlength=n)
    # the diagonal entry of row r goes after the row's columns below r
    k1 = np.arange(n + 1)
    k = k1[:n]
    diag_at = np.searchsorted(keys, k * (n + 1)) + k
    at = np.arange(len(keys)) + rows + (cols > rows)
    data = np.empty(len(keys) + n, dtype=np.complex128)
    data[at] = vals
    data[diag_at] = diag
    indices = np.empty(len(data), dtype=np.int64)
    indices[at] = cols
    indices[diag_at] = k
    every_row = np.empty(len(data), dtype=np.int64)
    every_row[at] = rows
    every_row[diag_at] = k
    return data, indices, indptr + k1, every_row


def _dense_of(arrays):
    """(n,n) complex C-ordered H^T of `_one_loop_energy_arrays`' csr H (what
    `_one_loop_energy_dense` writes for unit weights)."""
    data, indices, indptr, rows = arrays
    n = len(indptr) - 1
    Ht = np.zeros(n * n, dtype=np.complex128)
    Ht[indices * n + rows] = data
    return Ht.reshape(n, n)


def _one_loop_energy_dense(d):
    """(n,n) complex C-ordered conj(H) = H^T, H = `conformal_energy_matrix` of
    `mesh.OneLoopDisc` d with unit weights: its transpose is H in Fortran order, what LAPACK
    reads. The same entries bit for bit: per edge -(c1 + c2)/4 (a sum of two terms in
    either order) and the area terms +-1/4 (0 on interior edges), on the diagonal the
    edges' sums in the order of their other vertex, as the edge list's bincount adds them.
    """
    n = d.n
    q = 0.25 * d.cotangents
    Ht = np.zeros(n * n, dtype=np.complex128)
    # halfedge t -> h adds -c/4 + i/4 to H[t, h] = Ht[h, t] and -c/4 - i/4 to H[h, t]
    Ht[d.forward] = -q - 0.25j
    Ht[d.backward] += -q + 0.25j
    keys = d.keys
    diag = np.bincount(keys // n, weights=-Ht[keys].real, minlength=n)
    Ht[::n + 1] = diag
    return Ht.reshape(n, n)


def _dense_pinned_solve(Ht, p, q, dist, timings):
    """(n,) complex layout with z_p = 0, z_q = dist: H_ff z_f = -H_fq dist by LAPACK's
    Cholesky (`linalg.DenseFactor`'s calls); None when LAPACK finds H_ff not positive
    definite or the solution is not finite (the general path reports it)."""
    t0 = time.perf_counter()
    n = len(Ht)
    lo, hi = min(p, q), max(p, q)
    fi = np.arange(n - 2)                      # the free vertices in order
    fi[lo:] += 1
    fi[hi - 1:] += 1
    D = Ht.take(fi, axis=0).take(fi, axis=1).T      # H_ff, Fortran order
    L, info = _lapack("potrf", np.complex128)(D, lower=1, overwrite_a=1, clean=0)
    if info != 0:
        return None
    t1 = time.perf_counter()
    timings["factor"] = t1 - t0
    # `PinnedQuadratic`'s right-hand side -H_fb zc with zc = (0, dist): H_fp 0 adds zeros
    rhs = -(Ht[q].take(fi) * dist)                   # H[f, q] = H^T[q, f]
    x, info = _lapack("potrs", np.complex128)(L, rhs, lower=1)
    if info != 0 or not np.logical_and.reduce(np.isfinite(x)):
        return None
    z = np.empty(n, dtype=np.complex128)
    z[fi] = x
    z[p], z[q] = 0.0, dist
    timings["solve"] = time.perf_counter() - t1
    return z


def _cholmod_pinned_solve(arrays, n, p, q, dist, timings):
    """(n,) complex layout with z_p = 0, z_q = dist by CHOLMOD's Cholesky of H_ff, the
    numbers of `PinnedQuadratic(H, [p, q]).unconstrained` bit for bit: the same lower
    triangle of H_ff (conj of H's csr upper triangle, in CCS order) to the same symbolic
    analysis (AMD) and supernodal factor, the same right-hand side 0 - H_fb zc summed per
    row in column order. arrays : `_one_loop_energy_arrays`. None when H has a non-finite
    entry, CHOLMOD stops (not positive definite, out of memory) or the solution is not
    finite: the general path then reports it (or falls back to SuperLU, with its note)."""
    import cvxopt
    t0 = time.perf_counter()
    data, indices, _, row = arrays
    lo, hi = min(p, q), max(p, q)
    new = np.arange(n)                          # free vertices renumbered, pins -1
    new[lo:] -= 1
    new[hi:] -= 1
    new[p] = new[q] = -1
    nf = n - 2
    rf, cf = new.take(row), new.take(indices)
    upper = (rf >= 0) & (cf >= rf)              # both free: H_ff's csc lower triangle
    values = data[upper]
    if not np.logical_and.reduce(np.isfinite(values)):
        return None
    S = cvxopt.spmatrix(values.conj(), cf[upper], rf[upper], (nf, nf))
    cholmod, _ = linalg.cholmod_import()
    try:
        with linalg._CHOLMOD_LOCK:
            cholmod.options["supernodal"] = 2
            cholmod.options["nmethods"] = 0
            Fc = cholmod.symbolic(S, uplo="L")
            cholmod.numeric(S, Fc)
    except (ArithmeticError, MemoryError):
        return None
    t1 = time.perf_counter()
    timings["factor"] = t1 - t0
    # `PinnedQuadratic._pinned_sum` with zc = (0, dist): H_fp 0 and H_fq dist per row
    fb = (rf >= 0) & (cf < 0)
    zc = np.zeros(n, dtype=np.complex128)
    zc[q] = dist
    prod = data[fb] * zc.take(indices[fb])
    rows = rf[fb]
    pinned = (np.bincount(rows, weights=prod.real, minlength=nf)
              + 1j * np.bincount(rows, weights=prod.imag, minlength=nf))
    B = cvxopt.matrix(np.zeros(nf, dtype=np.complex128) - pinned)
    with linalg._CHOLMOD_LOCK:
        cholmod.solve(Fc, B)                    # B is overwritten with the solution
    x = np.asarray(B).reshape(-1)
    if not np.logical_and.reduce(np.isfinite(x)):
        return None
    z = np.empty(n, dtype=np.complex128)
    z[new >= 0] = x
    z[p], z[q] = 0.0, dist
    timings["solve"] = time.perf_counter() - t1
    return z


def _flip_count(z, F) -> int:
    """The number of `metrics.flipped_triangles` of the layout z (n,) complex, F (m,3): the
    same signed areas by the same operations (a complex difference is the two real ones)."""
    Z = z.take(F)
    e1, e2 = Z[:, 1] - Z[:, 0], Z[:, 2] - Z[:, 0]
    area = e1.real * e2.imag - e1.imag * e2.real
    sign = -1.0 if np.add.reduce(area) < 0 else 1.0
    return len(area) - int(np.count_nonzero(sign * area > 0))


def report_flips(UV, F, warnings, method) -> int:
    """Number of flipped or zero-area triangles of the layout; a warning naming them is
    added unless one about flipped triangles is there already."""
    bad = flipped_triangles(F, UV)
    count = int(np.count_nonzero(bad))
    if count and not any("flipped" in s for s in warnings):
        warnings.append(flip_warning(bad, method))
    return count


# ------------------------------------------------------------------------------ constraints



def _choose_branches(rows, z0):
    """Relations between undirected lines (angles, direction locks) hold modulo pi: take the
    branch closer to the unconstrained layout z0, and relate every locked line to the first."""
    from dataclasses import replace
    rel = list(rows.relations)
    flippable = list(rows.flippable)
    if len(rows.locks) > 1:
        name0, i0, j0, th0 = rows.locks[0]
        for name, i, j, th in rows.locks[1:]:
            flippable.append(len(rel))
            rel.append(EdgeRelation(i0, j0, i, j, th - th0, 1.0, name, rows.hard[name],
                                    rows.weight[name]))
    for r in flippable:
        e = rel[r]
        a, c = z0[e.j] - z0[e.i], z0[e.l] - z0[e.k]
        if e.scale == 1.0 and e.source in {name for name, *_ in rows.locks}:
            # locked lines: keep the UV length ratio of the unconstrained layout
            e = replace(e, scale=float(abs(c) / abs(a)) if abs(a) > 0 else 1.0)
        if abs(a) > 0 and abs(c) > 0 and np.cos(np.angle(c / a) - e.angle) < 0:
            e = replace(e, angle=e.angle + np.pi)
        rel[r] = e
    return replace(rows, relations=tuple(rel), flippable=tuple(flippable))


def _line_solution(rows, free_groups, spin, is_lock, lock_edges, z, fi):
    """Free vertices and directions of the constrained solve with real rows `rows`
    (`line_rows.LineRows`): the free groups' directions of least energy.

    With hard locks in the spin group (locks rotating with the locked lines, fewer than two
    user pins) the pins can fix the locked feature's direction by themselves: two automatic
    pins on a rectangle that covers the boundary fix its similarity. Its lock row then
    depends on the other rows and holds for one rotation of the spin group only, which no
    energy comparison finds; that rotation is read off the solution without the lock rows
    (the direction the pins give the locked edge, minus the lock's angle) and the other free
    groups are chosen again with it. Returns (z_f (nf,), psi {group: radians}).
    """
    psi = rows.best_directions(free_groups)
    zf = rows.solve(psi)
    if spin is None or not is_lock.any():
        return zf, psi
    i, j, theta = lock_edges[0]
    full = z.copy()

    def miss(zf, psi):
        full[fi] = zf
        return abs(np.sin(np.angle(full[j] - full[i]) - theta - psi[spin]))
    diam = float(np.abs(full - full.mean()).max()) or 1.0
    if miss(zf, psi) * abs(full[j] - full[i]) <= CONSISTENCY_TOL * diam:
        return zf, psi
    rows.active = ~is_lock
    for _ in range(3):
        full[fi] = zf
        fixed = {spin: float(np.angle(full[j] - full[i]) - theta)}
        psi = rows.best_directions(set(free_groups) - {spin}, fixed)
        zf = rows.solve(psi)
    rows.active = np.ones(len(is_lock), dtype=bool)
    return rows.solve(psi), psi





# Reweighting keeps each face's weight within this factor of the median weight. The bound
# trades angles against scale: stronger bounds buy angles by crushing a constrained line to a
# tiny segment (an unusable texel density), without a bound the iteration diverges; 10 keeps
# the line's scale within a factor of ~2 of plain LSCM while removing most of its flips
# (measured on three meshes: README, "Measured choices").
REWEIGHT_CLAMP = 10.0
# A reweighting round that lowers the scale-invariant objective by less than this fraction
# ends the rounds (per face the objective is |b|^2/|a|^2 = ((s1 - s2)/(s1 + s2))^2): the
# falls shrink fast (lion 47, 22, 1.8 %; face-200k 43, 45, 4.2 %; those last rounds are now
# not run at all, `REWEIGHT_MIN_CHANGE`), and on the benchmark
# meshes the round after one below 5 % rose or fell by at most 1 % (camelhead with a line
# and a kept part: 0.5 % then 1.0, 0.7, 0.5 %), while every round costs one
# refactorization and one constrained solve. It was 1e-3, which ran one round more on lion
# and face-200k to the same layout, and three more on camelhead for 2.2 % (README,
# "Benchmarks").
REWEIGHT_MIN_FALL = 0.05
# A round whose face weights would differ from the last ones by less than this (the
# area-weighted mean of |log(w / w_last)|, `_weights_change`) is not run: the iteration is
# at its fixed point, and on the benchmark meshes such a round moved the objective by 4.2 %
# or less (or rose), while the one round above it (face-50k's third, 0.075) fell by 8.8 %;
# each round costs one refactorization and one constrained solve (README, "Benchmarks":
# the weight changes, falls, flips and per-face measures with and without those rounds).
REWEIGHT_MIN_CHANGE = 0.065


def conformal_objective(geom, z, m_real, derivatives=None) -> float:
    """sum_T A_T |dz/dw_bar|^2 / |dz/dw|^2 over the real faces: the scale-invariant
    conformal distortion (|b|/|a| = (s1 - s2)/(s1 + s2) per face); inf if a face collapses.
    derivatives : `geom.complex_derivatives(z)` when the caller has them."""
    if derivatives is None:
        derivatives = geom.complex_derivatives(z)
    a, bb = (d[:m_real] for d in derivatives)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.abs(bb) ** 2 / np.abs(a) ** 2
    return float((geom.areas[:m_real] * q).sum()) if np.isfinite(q).all() else float("inf")


def _weights_change(areas, w, w_last) -> float:
    """sum_T A_T |log(w_T / w_last_T)| / sum_T A_T over faces (m,): how far a round's
    face weights w moved from the last round's w_last (both positive)."""
    return float((areas * np.abs(np.log(w / w_last))).sum() / areas.sum())


def _reweighted(problem, weight, z, warnings, timings, rounds, factor=None):
    """Iteratively reweighted constrained LSCM.

    LSCM's energy sum_T A_T |dz/dw_bar|^2 is not scale invariant: with constraints that fight
    the natural layout it prefers to shrink whole regions, where distortion costs little
    energy but shows in every per-face measure. Weighting each face by 1 / |dz/dw|^2 of the
    previous solution (clamped, `REWEIGHT_CLAMP`) turns the energy into the scale-invariant
    sum_T A_T |dz/dw_bar|^2 / |dz/dw|^2; each round is one numeric refactorization (the
    pattern never changes: `constrained.refactored` of `factor`, the plain solve's factor,
    which is not used after) and one constrained solve. The rounds stop after the first one
    that does not lower the best objective by at least `REWEIGHT_MIN_FALL` (5 %) of it (a
    round costs as much as the constrained solve itself), or before one whose weights
    differ from the last round's by less than `REWEIGHT_MIN_CHANGE` (the fixed point
    reached: the round would barely move), and the round with the smallest
    objective is kept, so the result is never worse than plain constrained LSCM by that
    measure.

    problem : `ConstrainedLSCM`; weight : (m,) the face weights of the plain solve;
    z, warnings : the plain constrained solve and its notes; rounds : at most this many;
    factor : `linalg.Factor` of the plain H_ff, or None.
    Returns (z (N,) complex, warnings of the round kept, objectives: the plain solve's and
    one per round run).
    """
    from .constrained import ConstrainedQuadratic
    t0 = time.perf_counter()
    geom, m_real = problem.geom, problem.m_real
    # the derivatives of the latest layout serve its objective and the next weights
    derivatives = geom.complex_derivatives(z)
    objectives = [conformal_objective(geom, z, m_real, derivatives)]
    best = (objectives[0], z, warnings)
    w_last = None
    for _ in range(rounds):
        s2 = np.abs(derivatives[0][:m_real]) ** 2
        med = np.median(s2)
        if not med > 0:
            break
        w = weight.copy()
        w[:m_real] *= np.clip(med / np.maximum(s2, 1e-300), 1 / REWEIGHT_CLAMP, REWEIGHT_CLAMP)
        if w_last is not None and _weights_change(
                geom.areas[:m_real], w[:m_real], w_last) < REWEIGHT_MIN_CHANGE:
            break
        w_last = w[:m_real]
        H = conformal_energy_matrix(geom, w)
        if problem.z_free is None or _needs_reweighted_free(problem):
            # same pattern every round: one symbolic analysis for all of them
            plain = ConstrainedQuadratic.refactoring(
                None, H, problem.b, factor=None if factor is None else refactored(factor),
                previous=problem.previous)
            factor = round_factor = plain.factor
            z_w = plain.unconstrained(zc=problem.zc)
        else:
            # H_ff of this round's weights is refactored only if the solve asks for it
            # (the Schur path); the substituted path factors its reduced matrix alone
            z_w = problem.z_free
            round_factor = None if factor is None else refactored(factor)
        local: list[str] = []
        try:
            z = solve_constrained(problem, H, z_w, local, timings, round_factor)
        except Exception:   # a reweighted round that fails keeps the best round so far
            break
        derivatives = geom.complex_derivatives(z)
        q = conformal_objective(geom, z, m_real, derivatives)
        objectives.append(q)
        falls = q < best[0] * (1 - REWEIGHT_MIN_FALL)
        if q < best[0]:
            best = (q, z, local)
        if not falls:
            break
    timings["reweighting"] = time.perf_counter() - t0
    return best[1], best[2], objectives


def _needs_reweighted_free(problem) -> bool:
    """Whether a reweighting round needs the free layout of its own weights (one more
    factorization) rather than the plain solve's (`ConstrainedLSCM.z_free`).

    The free layout serves three things: the branch of relations defined modulo pi
    (flippable relations, several locks) is the one nearer to it, so it follows the
    weights; with soft rows each round keeps its own free layout as before (the soft
    compromise is judged against the layout of the same weights); otherwise it is only the
    reference of the collapse check (a hard constraint below 1e-6 of its free size) and
    of the degeneration notes (the island below 1e-2 of its free area, flips the free
    layout does not have): weights clamped to REWEIGHT_CLAMP of the median change a
    region's free size by far less than those factors, and the flips compared are then
    plain LSCM's, the layout a user compares with."""
    rows = problem.rows
    soft = any(not rows.hard[name] for name in rows.names if name in rows.hard)
    return bool(rows.flippable) or len(rows.locks) > 1 or soft


@dataclass
class ConstrainedLSCM:
    """What stays fixed across the constrained solves of one island (plain and reweighted).

    geom : MeshGeometry (holes filled); b : (k,) pinned vertices, zc : (k,)
    their UVs; rows : `rows.IslandRows`; n_real, m_real : the real island's vertices and
    faces; n_user_pins : UV pins given (fewer than two leave the rotation free);
    schur_max_rows : `constrained.SCHUR_MAX_ROWS` unless given.
    """
    geom: MeshGeometry
    b: np.ndarray
    zc: np.ndarray
    rows: object
    n_real: int
    m_real: int
    n_user_pins: int
    schur_max_rows: int | None = None
    # the factor of H + soft penalties of the last solve: the next round (same pattern)
    # refactors it instead of analysing it again
    soft_factor: object = None
    # the factor of the substituted reduced matrix of the last solve (same pattern next
    # round: `ConstrainedQuadratic.refactoring`)
    reduced_factor: object = None
    # its `substitution.ReducedProduct` (same rows and pattern next round), or None
    reduced_product: object = None
    # reweighting rounds follow the plain solve: it builds the ReducedProduct they reuse
    rounds_follow: bool = False
    # (N,) the plain solve's free layout (pins only), the reweighting rounds' reference
    # unless `_needs_reweighted_free`; None: every round solves its own
    z_free: object = None
    # the last `constrained.ConstrainedQuadratic` of this island (H of the same pattern,
    # the same pins): the next one reuses its cut of H's free blocks and, on the rows-last
    # path, its elimination of the same rows (`ConstrainedQuadratic.refactoring`)
    previous: object = None
    # (z_unc, its `_signed_areas`) of the last solve's free layout, for the next one's notes
    free_areas: tuple | None = None


def solve_constrained(problem: ConstrainedLSCM, H, z_unc, warnings, timings, factor=None):
    """Constrained LSCM (paper ch. 4.2): min z^H H z subject to the hard rows C z = 0, with
    soft rows added as weighted penalties (`constrained.soft_penalty`), z_b = zc pinned,
    by the one constrained solver (`constrained.ConstrainedQuadratic`).

    Hard lines and hard direction locks are real rows (`collinear_rows`, `lock_rows`) whose
    free directions are chosen by energy (`line_rows.LineRows`); soft locks without a hard
    one are set by a final rotation. Then the checks (`constrained.check_solution`) and the
    degeneration notes. `factor` is the factorization of the unconstrained H_ff, or a
    callable making it (`constrained.refactored`: only the Schur path calls it), reused
    when there are no soft rows. Returns z (N,) complex.
    """
    from .constrained import ConstrainedQuadratic, check_solution, soft_penalty
    t0 = time.perf_counter()
    p, geom = problem, problem.geom
    warnings += list(p.rows.notes.get("conformal", ()))
    lines = _line_setup(p.rows, geom.n, p.n_user_pins)
    rows = _choose_branches(replace(p.rows, locks=tuple(lines.rotation_locks)), z_unc)
    C, src, hard, weight = constraint_rows(rows, geom.n, geom.F)
    from .substitution import sparse_columns
    import scipy.sparse as sp
    Wl = sp.hstack([collinear_rows(rows, lines.directions, geom.n, sparse=True),
                    sparse_columns(lines.W_lock)], format="csc")
    Hs = H
    soft = bool((~hard).any())
    if soft:
        mu = float(np.abs(H.diagonal()).mean())
        Hs = (H + soft_penalty(C[~hard], weight[~hard], mu)).tocsr()
        factor = None if p.soft_factor is None else refactored(p.soft_factor)
    sources = list(src[hard]) + list(lines.wsrc)
    zc = p.zc
    turning = _turning_groups(lines)
    z, psi, quad = None, {}, None
    rotated = not turning or (len(turning) == 1 and (lines.wgroup == turning[0]).all()
                              and (geom.n - len(p.b)) * Wl.shape[1] >= ROTATED_MIN_WORK)
    if rotated:
        # every real row fixed, or all in one free group: substituted at the directions
        # given, the free group's direction by `_rotated_solution` (one factorization)
        # with rounds to follow the reduced matrix is formed on its fixed pattern
        # (`substitution.ReducedProduct`, built by the plain solve: costs it ~0.1 s at
        # 200k vertices more than the sparse products, saves each round 0.4 s)
        product = p.reduced_product or p.rounds_follow or p.reduced_factor is not None
        quad = ConstrainedQuadratic.refactoring(p.reduced_factor, Hs, p.b, C[hard], Wl,
                                                sources, factor=factor,
                                                schur_max_rows=p.schur_max_rows,
                                                product=product, border=True,
                                                previous=p.previous)
        p.previous = quad
        if quad.substituted:
            p.reduced_factor = quad.reduced_factor
            p.reduced_product = quad.reduced_product
        if turning:
            z, psi = _rotated_solution(quad, Hs, zc, turning[0])
            if not _locks_hold(z, lines, psi):
                z, psi = None, {}          # the pins set the locked feature: `_line_solution`
        else:
            z = quad.solve(zc=zc)
    if z is None:
        quad = ConstrainedQuadratic(Hs, p.b, C[hard], Wl, sources, factor=factor,
                                    schur_max_rows=p.schur_max_rows, turning=True)
        line_rows = quad.line_rows(lines.wgroup, zc)
        is_lock = np.r_[np.zeros(quad.fixed_columns, dtype=bool), lines.is_lock]
        zf, psi = _line_solution(line_rows, lines.free_groups, lines.spin, is_lock,
                                 lines.lock_edges, z_unc.copy(), quad.fi)
        z = quad.full(zf, zc)
    if soft and not quad.substituted:
        # the soft matrix's factor (made by the Schur path) is refactored next round; the
        # substituted path factors its reduced matrix instead and never makes this one
        p.soft_factor = quad.factor
    phases = np.ones(Wl.shape[1], dtype=np.complex128)
    for g, ang in psi.items():     # the rows as solved: free groups rotated by their psi
        phases[lines.wgroup == g] = np.exp(1j * ang)
    check_solution(z, z_unc, quad.row_residuals(z, phases=phases), quad.sources, p.rows,
                   p.n_real, p.n_user_pins)
    z = _final_rotation(z, p, lines, psi)
    timings["constraints"] = time.perf_counter() - t0
    F = geom.F[:p.m_real]
    if p.free_areas is None or p.free_areas[0] is not z_unc:
        p.free_areas = (z_unc, _signed_areas(F, z_unc))    # the same free layout each round
    _degeneration_notes(F, z_unc, z, warnings, p.free_areas[1])
    return z


# Free vertices times real rows from which one free group is solved by `_rotated_solution`
# rather than on the Schur complement: below it (a line on a 99-vertex grid) both cost the
# same (measured 0.031 against 0.039 CPU s per solve) and the Schur path's joint descent
# (`line_rows.LineRows`) stays the one exercised on small meshes; above it the Schur path
# pays one back-substitution per row (2 x 183 at 200k vertices, ~11 ms each).
ROTATED_MIN_WORK = 1e4


def _turning_groups(lines) -> list:
    """The free direction groups that have real rows (sorted)."""
    present = set(int(g) for g in lines.wgroup if g >= 0)
    return sorted(present & set(lines.free_groups))


def _rotated_solution(quad, H, zc, group):
    """(z (N,), {group: psi}): the constrained minimiser when every real row belongs to one
    free group, from one factorization.

    Turning the group by psi turns its rows Re(e^{-i psi} w_k^H z) = 0 (ch. 4.2). With
    z = e^{i psi} x the rows become Re(w_k^H x) = 0, the complex rows C x = 0 (homogeneous)
    and x^H H x = z^H H z, while the pins become x_b = e^{-i psi} zc: the problem at psi is
    the one at psi = 0 with the pins turned back. Its minimiser is real-linear in the pins,
    so x(psi) = cos(psi) x1 + sin(psi) x2 with x1, x2 the solves for the pins zc and -i zc
    (`quad` substitutes the rows at psi = 0), and the energy is the quadratic form
    E(psi) = [c s] E [c s]^T with E_jk = Re(x_j^H H x_k): its least value on the unit circle
    is the smallest eigenvalue of the 2 x 2 E, at its eigenvector (c, s). Exact and global,
    where the Schur path needs one back-substitution per row and a descent over psi.
    H : (N,N) the energy's matrix (soft penalties included); zc : the pins' UVs.
    """
    E, combine = quad.pins_form([zc, -1j * np.asarray(zc)], H)
    _, vec = np.linalg.eigh((E + E.T) / 2)
    c, s = vec[:, 0]
    psi = float(np.arctan2(s, c))
    return np.exp(1j * psi) * combine([c, s]), {group: psi}


def _locks_hold(z, lines, psi) -> bool:
    """Whether the spin group's first hard lock holds in z (`_line_solution`: with fewer
    than two user pins the pins can set the locked feature's direction by themselves, and
    then no choice of energy finds the rotation)."""
    if lines.spin is None or not lines.is_lock.any() or lines.spin not in psi:
        return True
    i, j, theta = lines.lock_edges[0]
    diam = float(np.abs(z - z.mean()).max()) or 1.0
    miss = abs(np.sin(np.angle(z[j] - z[i]) - theta - psi[lines.spin]))
    return bool(miss * abs(z[j] - z[i]) <= CONSISTENCY_TOL * diam)


@dataclass
class _Lines:
    """The real rows of one island's hard lines and locks and how their directions turn."""
    directions: dict
    group_of: dict
    free_groups: set
    spin: int | None
    W_lock: np.ndarray
    lock_edges: list
    wsrc: np.ndarray
    wgroup: np.ndarray
    is_lock: np.ndarray
    hard_locks: list
    rotation_locks: list


def _line_setup(rows, n: int, n_user_pins: int) -> _Lines:
    """Directions, groups and lock rows of the hard lines (`line_directions`, `lock_rows`).

    Without two user pins the island's rotation is free (the energy is rotation invariant):
    locked lines then rotate together with the layout during the solve (the spin group) and
    one rotation of the whole island at the end sets their direction, instead of fighting
    the automatic pins (a line locked to V on camelhead folds 58 triangles as exact rows,
    none this way). Hard locks are rows, all rotating together in the spin group: a lock
    applied as a final rotation would undo another lock's rows (an axis-aligned rectangle
    and a locked line). Soft locks are tied to the first hard lock by soft relations, or
    without one set by the final rotation.
    """
    directions, group_of, free_groups = line_directions(rows)
    locked_groups = {group_of[nm] for nm, _, th in rows.collinear if th is not None}
    W_lock, lock_src, lock_edges = lock_rows(rows, n)
    spin = None
    if n_user_pins < 2 and (locked_groups or lock_src):
        spin = min(locked_groups) if locked_groups else len(set(group_of.values()))
        group_of = {nm: (spin if g in locked_groups else g) for nm, g in group_of.items()}
        free_groups = set(free_groups) | {spin}
    all_locks = list(rows.locks)
    hard_locks = [lk for lk in all_locks if rows.hard[lk[0]]]
    rotation_locks = hard_locks[:1] + [lk for lk in all_locks if not rows.hard[lk[0]]]
    n_line = sum(len(path) - 1 for _, path, _ in rows.collinear)
    wsrc = np.array([nm for nm, path, _ in rows.collinear for _ in path[1:]] + lock_src,
                    dtype=object)
    wgroup = np.array([group_of[nm] for nm, path, _ in rows.collinear for _ in path[1:]]
                      + [-1 if spin is None else spin] * len(lock_src), dtype=np.int64)
    is_lock = np.r_[np.zeros(n_line, dtype=bool), np.ones(len(lock_src), dtype=bool)]
    return _Lines(directions, group_of, free_groups, spin, W_lock, lock_edges, wsrc, wgroup,
                  is_lock, hard_locks, rotation_locks)


def _final_rotation(z, p: ConstrainedLSCM, lines: _Lines, psi: dict):
    """Undo the spin group's rotation (its locks then hold as given), and turn the island
    for soft direction locks without a hard one (the energy is rotation invariant; with two
    user pins the rotation is theirs)."""
    centre = z[p.b[0]] if p.n_user_pins == 1 else 0
    if lines.spin is not None and psi.get(lines.spin):
        z = centre + (z - centre) * np.exp(-1j * psi[lines.spin])
    rows = p.rows
    if rows.locks and not lines.hard_locks and p.n_user_pins < 2:
        name0, i0, j0, th0 = rows.locks[0]
        ang = np.angle(fitted_direction(z[rows.lock_paths[name0]]))
        rot = (th0 - ang + np.pi / 2) % np.pi - np.pi / 2
        z = centre + (z - centre) * np.exp(1j * rot)
    return z


def _signed_areas(F, w) -> np.ndarray:
    """(m,) signed UV area of each face of F (m,3) in the layout w (N,) complex."""
    q = w[F]
    return np.imag(np.conj(q[:, 1] - q[:, 0]) * (q[:, 2] - q[:, 0])) / 2


def _degeneration_notes(F, z_unc, z, warnings, a_unc=None) -> None:
    """Warnings when the constraints shrink the island or flip triangles that the
    unconstrained solve did not flip (F: the real faces; a_unc: `_signed_areas` of z_unc
    when the caller has them)."""
    a_unc = _signed_areas(F, z_unc) if a_unc is None else a_unc
    a_con = _signed_areas(F, z)
    area_ratio = np.abs(a_con).sum() / np.abs(a_unc).sum()
    flips, flips_unc = int((a_con <= 0).sum()), int((a_unc <= 0).sum())
    if area_ratio < 1e-2:
        warnings.append(f"degenerate layout: the constraints shrink the island to "
                        f"{100 * area_ratio:.2g}% of its unconstrained UV area (LSCM "
                        "degenerates when only part of the boundary is constrained)")
    if flips > flips_unc:
        warnings.append(f"degenerate layout: {flips} flipped triangles with constraints "
                        f"({flips_unc} without)")
