"""Hard rows eliminated by substitution (`solvers.substitution`, `ConstrainedQuadratic`).

The substituted solve is compared with two references on small grids: a dense null-space
solve with numpy (x = x_p + N y over every row and pin, N from the SVD) and the Schur path
that `turning=True` keeps. Tolerance: both are backward-stable solves of a positive definite
system whose condition number is below 1e5 on these grids (cotangent Laplacian of ~140
vertices), so they agree to about 1e-16 * 1e5; 1e-9 relative leaves room for the rank cut.
"""
import numpy as np
import pytest
import scipy.linalg as sla

from constrained_unwrap.constraints.compile import compile_island
from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solvers import constrained as cq
from constrained_unwrap.solvers import substitution
from constrained_unwrap.solvers.assemble import collinear_rows, constraint_rows
from constrained_unwrap.solvers.constrained import (CONSISTENCY_TOL, ConstrainedQuadratic,
                                                    check_solution)
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.lscm import conformal_energy_matrix
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.substitution import eliminate, real_matrix, real_rows

from meshgen import grid, real_mesh

REL_TOL = 1e-9
NX, NY = 12, 10


def idx(i, j):
    """Vertex of grid column i, row j."""
    return j * (NX + 1) + i


def ring(i0, j0, i1, j1):
    """Counter-clockwise boundary loop of the grid block [i0, i1] x [j0, j1] as four sides
    (bottom, right, top, left), each starting at the previous one's last vertex."""
    bottom = [idx(i, j0) for i in range(i0, i1 + 1)]
    right = [idx(i1, j) for j in range(j0, j1 + 1)]
    top = [idx(i, j1) for i in range(i1, i0 - 1, -1)]
    left = [idx(i0, j) for j in range(j1, j0 - 1, -1)]
    return [np.array(s) for s in (bottom, right, top, left)]


def block_faces(i0, j0, i1, j1):
    """Triangles of the grid block (two per cell, `meshgen.grid`'s order)."""
    cells = [j * NX + i for j in range(j0, j1) for i in range(i0, i1)]
    return np.array(cells + [NX * NY + c for c in cells])


def constraint_case(name):
    """(constraints, pins, extra (row, rhs) anchors, lock edges) of one case."""
    line = Constraint("line", "line", vertices=np.array([idx(i, 5) for i in range(1, 11)]))
    kept = Constraint("keep_region", "kept", faces=block_faces(3, 3, 7, 8))
    sides = ring(2, 2, 6, 6)
    loop = np.concatenate([s[:-1] for s in sides])
    circle = Constraint("circle", "circle", vertices=loop)
    rect = Constraint("rectangle", "rect", sides=sides)
    pins = [idx(0, 0), idx(NX, NY)]
    cons, anchors, locks = [], [], []
    if name == "line":
        cons = [line]
    elif name == "lock":
        locks = [(idx(4, 4), idx(5, 4), 0.7), (idx(8, 7), idx(8, 8), -0.2)]
    elif name == "kept region":
        cons = [kept]
    elif name == "circle":
        cons = [circle]
    elif name == "rectangle":
        cons = [rect]
    elif name == "line crossing kept region":
        cons = [line, kept]
    elif name == "pinned vertex on a line":
        cons = [line]
        pins = [idx(0, 0), idx(4, 5)]
    elif name == "exact anchors":
        cons = [kept, Constraint("keep_shape", "shape", vertices=sides[0])]
        anchors = [((idx(3, 3), idx(4, 3)), 0.05 + 0.02j), ((sides[0][0], sides[0][1]), 0.08j)]
    return cons, pins, anchors, locks


CASES = ["pins only", "line", "lock", "kept region", "circle", "rectangle",
         "line crossing kept region", "pinned vertex on a line", "exact anchors"]


def problem(name, complex_energy=False, seed=0):
    """(H, pins, zc, C, d, W, sources, r) of one case: the rows compiled on the regular grid
    (straight rows, exact targets), the energy from a jittered copy (irregular weights)."""
    import scipy.sparse as sp
    V0, F = grid(NX, NY)
    Vj, _ = grid(NX, NY, jitter=0.3, seed=seed)
    n = len(V0)
    geom = MeshGeometry(Vj, F)
    if complex_energy:
        H = conformal_energy_matrix(geom)
    else:
        H = geom.edge_matrix(geom.cotangent_edge_weights())
    cons, pins, anchors, locks = constraint_case(name)
    rows = compile_island(V0, F, cons)
    C, src, hard, _ = constraint_rows(rows, n, F)
    C, src = C[hard], list(src[hard])
    d = np.zeros(C.shape[0], dtype=np.complex128)
    extra = []
    for (i, j), rhs in anchors:
        row = np.zeros(n, dtype=np.complex128)
        row[j], row[i] = 1 / np.sqrt(2), -1 / np.sqrt(2)
        extra.append(row)
        d = np.r_[d, rhs / np.sqrt(2)]
        src.append("anchor")
    if extra:
        C = sp.vstack([C, sp.csr_matrix(np.array(extra))]).tocsr()
    directions = {nm: 0.3 + 0.4 * k for k, (nm, _, _) in enumerate(rows.collinear)}
    W = collinear_rows(rows, directions, n)
    src += [nm for nm, p, _ in rows.collinear for _ in p[1:]]
    for i, j, theta in locks:
        col = np.zeros(n, dtype=np.complex128)
        col[j], col[i] = 1j * np.exp(1j * theta) / np.sqrt(2), -1j * np.exp(1j * theta) / np.sqrt(2)
        W = np.column_stack([W, col])
        src.append("lock")
    rng = np.random.default_rng(seed)
    r = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    zc = np.array([0.0, 1.0 + 0.8j])
    return H, np.array(pins), zc, C, d, W, src, r


def dense_reference(H, pins, zc, C, d, W, r):
    """Dense null-space solve over x = [u; v] with every row and pin as an equality."""
    n = H.shape[0]
    Hr = real_matrix(H).toarray()
    Cd = C.toarray()
    P = np.zeros((len(pins), n))
    P[np.arange(len(pins)), pins] = 1.0
    Z = np.zeros_like(P)
    A = np.vstack([np.hstack([Cd.real, -Cd.imag]), np.hstack([Cd.imag, Cd.real]),
                   np.hstack([W.real.T, W.imag.T]), np.hstack([P, Z]), np.hstack([Z, P])])
    c = np.concatenate([d.real, d.imag, np.zeros(W.shape[1]), zc.real, zc.imag])
    xp = np.linalg.lstsq(A, c, rcond=None)[0]
    N = sla.null_space(A, rcond=1e-10)
    b = np.concatenate([r.real, r.imag])
    y = np.linalg.solve(N.T @ Hr @ N, N.T @ (b - Hr @ xp))
    x = xp + N @ y
    return x[:n] + 1j * x[n:]


def schur_reference(monkeypatch, *args, **kwargs):
    """The multiplier path (Schur complement, KKT for many complex rows): substitution
    refused for every component."""
    with monkeypatch.context() as m:
        m.setattr(substitution, "MAX_COMPONENT_WORK", -1)
        quad = ConstrainedQuadratic(*args, **kwargs)
    assert not quad.substituted
    return quad


@pytest.mark.parametrize("complex_energy", [False, True], ids=["laplacian", "conformal"])
@pytest.mark.parametrize("turning", [False, True], ids=["real split", "complex rows"])
@pytest.mark.parametrize("name", CASES)
def test_substituted_solve_equals_dense_and_schur(name, turning, complex_energy, monkeypatch):
    """Default: every row eliminated on [u; v]; turning=True: the complex rows eliminated
    on z, the real rows by the Schur complement of the reduced system."""
    H, pins, zc, C, d, W, src, r = problem(name, complex_energy)
    quad = ConstrainedQuadratic(H, pins, C, W, src, turning=turning)
    assert quad.substituted == (C.shape[0] > 0 or (W.shape[1] > 0 and not turning))
    assert quad.real_split == (quad.substituted and not turning)
    z = quad.solve(r, zc, d)
    ref = dense_reference(H, pins, zc, C, d, W, r)
    assert np.linalg.norm(z - ref) <= REL_TOL * np.linalg.norm(ref)
    schur = schur_reference(monkeypatch, H, pins, C, W, src).solve(r, zc, d)
    assert np.linalg.norm(z - schur) <= REL_TOL * np.linalg.norm(ref)
    diam = np.abs(z - z.mean()).max()
    assert quad.row_residuals(z, d).max(initial=0.0) <= CONSISTENCY_TOL * diam


@pytest.mark.parametrize("name", ["line crossing kept region", "pinned vertex on a line"])
def test_turning_lines_on_the_reduced_system(name, monkeypatch):
    """`line_rows` over the reduced system of a substitution gives the same energy rise
    between directions and the same free vertices at any direction as over the Schur path (LSCM's free
    lines, `line_rows.LineRows`), and its rows hold turned."""
    H, pins, zc, C, d, W, src, r = problem(name, complex_energy=True)
    group = np.zeros(W.shape[1], dtype=np.int64)
    quad = ConstrainedQuadratic(H, pins, C, W, src, turning=True)
    plain = schur_reference(monkeypatch, H, pins, C, W, src, turning=True)
    assert quad.substituted == (C.shape[0] > 0) and quad.fixed_columns == 0
    a, b = quad.line_rows(group, zc), plain.line_rows(group, zc)
    # the rise is measured from the minimiser without the Schur rows, which includes the
    # complex rows on the reduced system and not on the Schur path: the two differ by the
    # complex rows' own (constant) rise, so compare the rises between directions
    a0, b0 = a.evaluate({0: 0.0})[2], b.evaluate({0: 0.0})[2]
    for psi in (0.0, 0.4, 2.1):
        Fa, Fb = a.evaluate({0: psi})[2] - a0, b.evaluate({0: psi})[2] - b0
        assert abs(Fa - Fb) <= REL_TOL * b0
        za, zb = a.solve({0: psi}), b.solve({0: psi})
        assert np.linalg.norm(za - zb) <= REL_TOL * np.linalg.norm(zb)
        z = quad.full(za, zc)
        res = quad.row_residuals(z, phases=np.full(W.shape[1], np.exp(1j * psi)))
        assert res.max() <= CONSISTENCY_TOL * np.abs(z - z.mean()).max()


def test_line_vertices_keep_one_unknown_each():
    """A line of k vertices on free vertices removes k - 1 real unknowns, and T stays
    sparse: each eliminated unknown depends on at most three kept ones (its own position
    along the line and the line's offset)."""
    H, pins, zc, C, d, W, src, r = problem("line")
    quad = ConstrainedQuadratic(H, pins, C, W, src)
    el = quad._el
    k = W.shape[1]
    assert len(el.dep) == k
    assert el.T.shape == (2 * len(quad.fi), 2 * len(quad.fi) - k)
    per_row = np.diff(el.T.tocsr().indptr)[el.dep]
    assert per_row.max() <= 3


def test_closed_loop_drops_its_dependent_rows():
    """A circle's relations around a closed loop are dependent: fewer unknowns are
    eliminated than there are real rows, and every row still holds."""
    H, pins, zc, C, d, W, src, r = problem("circle")
    A = real_rows(C[:, :], W)
    el = eliminate(A)
    assert len(el.dep) < A.shape[0]
    assert len(el.dep) == np.linalg.matrix_rank(A.toarray())


def test_reduced_system_is_factored_once(monkeypatch):
    calls = []
    real = cq.factor_positive_definite

    def counting(A, *args, **kwargs):
        calls.append(A.shape)
        return real(A, *args, **kwargs)

    monkeypatch.setattr(cq, "factor_positive_definite", counting)
    H, pins, zc, C, d, W, src, r = problem("line crossing kept region")
    quad = ConstrainedQuadratic(H, pins, C, W, src)
    for s in range(3):
        quad.solve(r * (s + 1), zc, d)
    quad.solve(zc=zc)
    assert len(calls) == 1


def test_inconsistent_pins_on_a_line_are_reported():
    """Two pins on one line off its direction: the row through both pins cannot hold, the
    solve returns without raising and check_solution names the line."""
    H, pins, zc, C, d, W, src, r = problem("line")
    line = [idx(i, 5) for i in range(1, 11)]
    pins = np.array([line[0], line[-1]])
    zc = np.array([0.0, 1.0 + 1.0j])       # direction 45 degrees, the rows say 0.3 rad
    quad = ConstrainedQuadratic(H, pins, C, W, src)
    z = quad.solve(r, zc)
    res = quad.row_residuals(z)
    assert res.max() > 1e-3
    rows = compile_island(grid(NX, NY)[0], grid(NX, NY)[1],
                          [Constraint("line", "line", vertices=np.array(line))])
    with pytest.raises(ConstraintError, match="line"):
        check_solution(z, quad.unconstrained(r, zc), res, quad.sources, rows, len(z), 2)


def test_rows_hold_on_a_real_mesh():
    """camelhead: a long interior line and a kept boundary part, substituted; the rows hold
    to CONSISTENCY_TOL of the UV diameter."""
    from constrained_unwrap.solvers.mesh import MeshGeometry as MG
    V, F = real_mesh("camelhead.off")
    geom = MG(V, F)
    loop = geom.boundary_loops[0]
    path = loop[: len(loop) // 5]
    cons = [Constraint("keep_shape", "kept", vertices=np.asarray(path))]
    rows = compile_island(V, F, cons)
    n = len(V)
    C, src, hard, _ = constraint_rows(rows, n, F)
    L = geom.edge_matrix(geom.cotangent_edge_weights())
    # a straight line through the kept part's first three vertices' neighbours is not
    # needed: a lock on an interior edge and the kept part already couple u and v
    e = geom.F[len(geom.F) // 2]
    col = np.zeros(n, dtype=np.complex128)
    col[e[1]], col[e[0]] = 1j / np.sqrt(2), -1j / np.sqrt(2)
    W = col[:, None]
    quad = ConstrainedQuadratic(L, [int(e[2])], C[hard], W, list(src[hard]) + ["lock"])
    rng = np.random.default_rng(1)
    z = quad.solve(rng.standard_normal(n) + 1j * rng.standard_normal(n), np.array([0j]))
    diam = np.abs(z - z.mean()).max()
    assert quad.substituted
    assert quad.row_residuals(z).max() <= CONSISTENCY_TOL * diam


def test_contradiction_spreads_as_on_the_schur_path(monkeypatch):
    """turning=True with rows that cannot all hold (two pins on a line through a kept
    region, 45 degrees apart from the line's rows): the complex rows' substitution would
    leave the whole misfit on the line's rows, so the solve and `line_rows` give the
    multiplier path's least-squares compromise instead, and `check_solution` names the same
    constraints as before."""
    H, pins, zc, C, d, W, src, r = problem("line crossing kept region", complex_energy=True)
    line = [idx(i, 5) for i in range(1, 11)]
    pins, zc = np.array([line[0], line[-1]]), np.array([0.0, 1.0 + 1.0j])
    quad = ConstrainedQuadratic(H, pins, C, W, src, turning=True)
    plain = schur_reference(monkeypatch, H, pins, C, W, src, turning=True)
    assert quad.substituted
    z, ref = quad.solve(r, zc), plain.solve(r, zc)
    assert np.linalg.norm(z - ref) <= REL_TOL * np.linalg.norm(ref)
    res, res_ref = quad.row_residuals(z), plain.row_residuals(ref)
    assert res.max() > 1e-3
    assert np.abs(res - res_ref).max() <= REL_TOL * res_ref.max()
    group = np.zeros(W.shape[1], dtype=np.int64)
    za = quad.line_rows(group, zc).solve({0: 0.3})
    zb = plain.line_rows(group, zc).solve({0: 0.3})
    assert np.linalg.norm(za - zb) <= REL_TOL * np.linalg.norm(zb)


@pytest.mark.parametrize("turning", [False, True])
def test_rows_that_leave_no_unknown_use_the_multipliers(turning):
    """A kept region over the whole grid with two pins fixes every vertex: the substitution
    would leave a 0 x 0 system, so the multiplier path solves it (same layout as the dense
    reference)."""
    import scipy.sparse as sp
    V0, F = grid(NX, NY)
    Vj, _ = grid(NX, NY, jitter=0.3)
    geom = MeshGeometry(Vj, F)
    H = conformal_energy_matrix(geom) if turning else geom.edge_matrix(
        geom.cotangent_edge_weights())
    rows = compile_island(V0, F, [Constraint("keep_region", "all", faces=np.arange(len(F)))])
    C, src, hard, _ = constraint_rows(rows, len(V0), F)
    pins, zc = np.array([idx(0, 0), idx(NX, 0)]), np.array([0.0, 2.0 + 0.5j])
    W = np.zeros((len(V0), 0), dtype=np.complex128)
    quad = ConstrainedQuadratic(H, pins, C[hard], W, list(src[hard]), turning=turning)
    assert not quad.substituted
    r = np.random.default_rng(2).standard_normal(len(V0)) * (1 + 1j)
    z = quad.solve(r, zc)
    ref = dense_reference(H, pins, zc, sp.csr_matrix(C[hard]),
                          np.zeros(C[hard].shape[0], dtype=np.complex128), W, r)
    assert np.linalg.norm(z - ref) <= REL_TOL * np.linalg.norm(ref)


def test_edge_reduction_is_the_reduced_matrix_and_reweighting_the_fresh_system():
    """`EdgeReduction` gathers T^T H_r T from the edge weights: on lion with the ARAP bench
    set (a 48-edge hard line and a kept boundary part, eliminated on the real unknowns)
    and face weights spread over 2^0..2^4, it equals the triple product to rounding (each
    entry sums the same products in another order: 1e-12 of the largest), and
    `ConstrainedQuadratic.reweighted` with it solves as a system built from scratch on the
    new weights (both backward stable on the same reduced matrix: REL_TOL)."""
    import sys
    from pathlib import Path
    import scipy.sparse as sp
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "benchmarks"))
    sys.path.insert(0, str(root / "tools"))
    import arap_bench
    from constrained_unwrap.solvers.arap import ARAPSolver
    from constrained_unwrap.solvers.constrained import EdgeReduction, _structural
    V, F = real_mesh("lion.off")
    cons = arap_bench.constraint_set(V, F)
    sv = ARAPSolver(V, F, rows=compile_island(V, F, cons))
    sv.initial_rotations()
    rows, geom = sv.rows, sv.geom
    rng = np.random.default_rng(0)
    ew = sv.core.edge_weights(sv._base_weight)
    system = ConstrainedQuadratic(geom.edge_matrix(ew), sv.b, rows.C, rows.W, rows.sources)
    assert system.real_split
    reduction = EdgeReduction(system, geom.edges)
    K = (system._Th @ (_structural(system._Hs) @ sp.csr_matrix(system._T))).tocsc()
    assert abs(reduction.matrix(ew) - K).max() <= 1e-12 * abs(K).max()
    ew2 = sv.core.edge_weights(sv._base_weight * 2.0 ** rng.integers(0, 5, geom.m))
    L2 = geom.edge_matrix(ew2)
    g = rng.standard_normal(geom.n) + 1j * rng.standard_normal(geom.n)
    fresh = ConstrainedQuadratic(L2, sv.b, rows.C, rows.W, rows.sources).solve(r=g)
    again = system.reweighted(L2, reduction.matrix(ew2))
    again = again.reweighted(L2, reduction.matrix(ew2))     # the factor refactored in place
    x = again.solve(r=g)
    assert np.abs(x - fresh).max() <= REL_TOL * np.abs(fresh).max()
    res = again.row_residuals(x, rows.d * 0)
    assert res.max() <= CONSISTENCY_TOL * float(np.abs(x - x.mean()).max())
    # with values on the rows and the pin (the continuation's restoring step): the
    # reweighted system cuts H's blocks for them only then, from the same H
    x0 = rng.standard_normal(geom.n) + 1j * rng.standard_normal(geom.n)
    args = dict(zc=np.full(len(sv.b), 0.25 - 0.5j), d=rows.d - rows.C @ x0,
                e=-np.real(rows.W.conj().T @ x0))
    fresh = ConstrainedQuadratic(L2, sv.b, rows.C, rows.W, rows.sources).solve(**args)
    x = again.solve(**args)
    assert np.abs(x - fresh).max() <= REL_TOL * np.abs(fresh).max()


@pytest.mark.parametrize("name", CASES[1:])
def test_rows_last_solve_equals_dense(name):
    """The rows-last path (`ConstrainedQuadratic.refactoring(..., border=True)`, LSCM's
    complex energy): the rows' vertices last in H_ff's own factor, the rows on the Schur
    complement its last columns hold, equal to the dense null-space solve (module
    docstring's tolerance), rows holding; a pinned-only problem factored by `rows_last`
    hands its factor over (no other factorization), and a real Laplacian keeps the
    substitution."""
    from constrained_unwrap.solvers.constrained import rows_last
    H, pins, zc, C, d, W, src, r = problem(name, complex_energy=True)
    quad = ConstrainedQuadratic.refactoring(None, H, pins, C, W, src, border=True)
    assert quad.bordered and not quad.substituted
    z = quad.solve(r, zc, d)
    ref = dense_reference(H, pins, zc, C, d, W, r)
    assert np.linalg.norm(z - ref) <= REL_TOL * np.linalg.norm(ref)
    diam = np.abs(z - z.mean()).max()
    assert quad.row_residuals(z, d).max(initial=0.0) <= CONSISTENCY_TOL * diam
    touched = np.flatnonzero(np.asarray(abs(C).sum(axis=0)).ravel() + np.abs(W).sum(axis=1))
    plain = ConstrainedQuadratic(H, pins, factor=rows_last(touched))
    again = ConstrainedQuadratic.refactoring(None, H, pins, C, W, src, border=True,
                                             factor=plain.factor)
    assert again.bordered and again.factor is plain.factor
    assert np.linalg.norm(again.solve(r, zc, d) - ref) <= REL_TOL * np.linalg.norm(ref)
    free = plain.unconstrained(r, zc)
    assert np.linalg.norm(again.unconstrained(r, zc) - free) <= 1e-14 * np.linalg.norm(free)
    Hl, *_ = problem(name)
    assert not ConstrainedQuadratic.refactoring(None, Hl, pins, C, W, src, border=True).bordered


@pytest.mark.parametrize("name", ["line crossing kept region", "pinned vertex on a line"])
def test_rows_last_solves_several_pin_positions_at_once(name):
    """`solve_pins` on the rows-last path (one pass over the factor for all columns) gives
    each `solve(zc=...)` to rounding."""
    H, pins, zc, C, d, W, src, r = problem(name, complex_energy=True)
    quad = ConstrainedQuadratic.refactoring(None, H, pins, C, W, src, border=True)
    zcs = [zc, -1j * zc, np.array([0.3, -2.0 + 0.5j])]
    for z, one in zip(quad.solve_pins(zcs), zcs):
        ref = quad.solve(zc=one)
        assert np.linalg.norm(z - ref) <= 1e-12 * np.linalg.norm(ref)


@pytest.mark.parametrize("name", ["line crossing kept region", "pinned vertex on a line"])
def test_rows_last_reuses_the_previous_cut_and_elimination(name):
    """``refactoring(..., previous=)`` (a reweighting round: the same pattern, pins and rows,
    other values): H's free blocks come from the earlier `FreeCut` and the rows' elimination
    is the earlier one, and both give exactly what a fresh set-up computes (a gather of the
    same values, an elimination of the same rows), so the solves agree bit for bit; on the
    very matrix and pins of the previous one (the plain solve's H for the first constrained
    solve) its blocks themselves serve, no cut made; other pins or another pattern make a
    new cut."""
    import scipy.sparse as sp
    from constrained_unwrap.solvers.constrained import FreeCut
    H, pins, zc, C, d, W, src, r = problem(name, complex_energy=True)
    first = ConstrainedQuadratic.refactoring(None, H, pins, C, W, src, border=True)
    Vj, F = grid(NX, NY, jitter=0.3, seed=0)          # `problem`'s energy mesh
    geom = MeshGeometry(Vj, F)
    weight = np.random.default_rng(1).uniform(0.1, 10.0, geom.m)
    H2 = conformal_energy_matrix(geom, weight)         # the next round's weights
    assert np.array_equal(H2.indices, sp.csr_matrix(H).indices)
    second = ConstrainedQuadratic.refactoring(None, H, pins, C, W, src, border=True,
                                              previous=first)
    again = ConstrainedQuadratic.refactoring(None, H2, pins, C, W, src, border=True,
                                             previous=second)
    H3 = conformal_energy_matrix(geom, weight[::-1].copy())
    third = ConstrainedQuadratic.refactoring(None, H3, pins, C, W, src, border=True,
                                             previous=again)
    fresh = ConstrainedQuadratic.refactoring(None, H2, pins, C, W, src, border=True)
    fresh3 = ConstrainedQuadratic.refactoring(None, H3, pins, C, W, src, border=True)
    assert first.cut is None and second.cut is None         # the same H: its blocks shared
    assert second.Hff is first.Hff and second.Hfb is first.Hfb
    assert again.bordered and again.cut is not None          # made for the rounds to come
    assert third.bordered and third.cut is again.cut
    assert second._border[4] is first._border[4] and again._border[4] is first._border[4]
    assert third._border[4] is first._border[4]
    for a, b in ((again.Hff, fresh.Hff), (again.Hfb, fresh.Hfb), (third.Hff, fresh3.Hff),
                 (third.Hfb, fresh3.Hfb)):
        assert np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
        assert np.array_equal(a.data, b.data)
    assert np.array_equal(again.solve(r, zc, d), fresh.solve(r, zc, d))
    assert np.array_equal(third.solve(r, zc, d), fresh3.solve(r, zc, d))
    other = ConstrainedQuadratic.refactoring(None, H3, pins[:1], C, W, src, border=True,
                                             previous=third)
    assert other.cut is not None and other.cut is not third.cut
    assert not FreeCut(sp.csr_matrix(H), pins).matches(sp.csr_matrix(sp.eye(H.shape[0])), pins)


def test_vertex_part_is_scipys_fancy_index():
    """`constrained._vertex_part` of a canonical csr (its triplets read off) and of a coo
    with duplicates (summed first) equals scipy's ``M[:, index]`` / ``M[index]``: the same
    entries, sorted, explicit zeros kept."""
    import scipy.sparse as sp
    from constrained_unwrap.solvers.constrained import _positions, _vertex_part
    rng = np.random.default_rng(2)
    n = 40
    dense = rng.standard_normal((7, n)) * (rng.random((7, n)) < 0.2)
    M = sp.csr_matrix(dense)
    M.data[::5] = 0.0                                   # explicit zeros stay stored
    index = np.sort(rng.choice(n, 25, replace=False))
    where = _positions(index, n)
    dup = sp.coo_matrix((np.r_[M.tocoo().data, 1.0], (np.r_[M.tocoo().row, 0],
                                                         np.r_[M.tocoo().col, index[0]])),
                        shape=M.shape)
    for A in (M, dup):
        ref = sp.csr_matrix(A)
        ref.sum_duplicates()
        for got, want in ((_vertex_part(A, 1, where, "csc"), ref[:, index].tocsc()),
                          (_vertex_part(A.T.tocsr() if A is M else A.T, 0, where, "csr"),
                           ref.T.tocsr()[index])):
            want.sort_indices()
            assert got.shape == want.shape and got.nnz == want.nnz
            assert np.array_equal(got.indptr, want.indptr)
            assert np.array_equal(got.indices, want.indices)
            assert np.array_equal(got.data, want.data)


@pytest.mark.parametrize("pins", ["two", "many", "last"])
def test_free_blocks_are_scipys_cut(pins):
    """`constrained._free_blocks` (a one-off system's H_ff and H_fb by index arithmetic on
    H's csc) holds exactly the arrays of scipy's ``H[fi][:, fi].tocsc()`` and
    ``H[fi][:, bi].tocsc()``: the same entries in the same order, the pins' columns in
    their given order; also for a csr with unsorted indices (scipy's route)."""
    from constrained_unwrap.solvers.constrained import _free_blocks
    V, F = real_mesh("lion.off")
    H = conformal_energy_matrix(MeshGeometry(V, F))
    n = H.shape[0]
    bi = {"two": np.array([17, 3]), "last": np.array([n - 1]),
          "many": np.random.default_rng(4).choice(n, 60, replace=False)}[pins]
    free = np.ones(n, dtype=bool)
    free[bi] = False
    fi = np.flatnonzero(free)
    unsorted = H.copy()
    unsorted.indices[:2], unsorted.data[:2] = unsorted.indices[1::-1], unsorted.data[1::-1]
    unsorted.has_sorted_indices = False
    for M in (H, unsorted):
        rows = M[fi]
        for got, ref in zip(_free_blocks(M, fi, bi), (rows[:, fi].tocsc(), rows[:, bi].tocsc())):
            assert got.format == "csc" and got.shape == ref.shape
            for name in ("data", "indices", "indptr"):
                a, b = getattr(got, name), getattr(ref, name)
                assert a.dtype == b.dtype and np.array_equal(a, b)


def test_fresh_reweighting_keeps_the_original_and_orders_the_reduced_matrix():
    """`ConstrainedQuadratic.reweighted(..., fresh=True)` (the continuation's first metric
    from the global phase's system, `arap._RowsProxy`): on lion with the ARAP bench set it
    solves as a system built from scratch on the new weights (REL_TOL), leaves the original
    system's factor and solve as they were (bit for bit), and factors the reduced matrix in
    its own minimum degree order, whose factor holds fewer entries than the vertex order
    doubled (u and v of a vertex interleaved) that the original uses."""
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    sys.path.insert(0, str(root / "benchmarks"))
    import arap_bench
    from constrained_unwrap.solvers.arap import ARAPSolver
    from constrained_unwrap.solvers.constrained import EdgeReduction
    from constrained_unwrap.solvers.linalg import backend
    V, F = real_mesh("lion.off")
    sv = ARAPSolver(V, F, rows=compile_island(V, F, arap_bench.constraint_set(V, F)))
    sv.initial_rotations()
    rows, geom = sv.rows, sv.geom
    rng = np.random.default_rng(1)
    system = ConstrainedQuadratic(geom.edge_matrix(sv.core.edge_weights(sv._base_weight)),
                                  sv.b, rows.C, rows.W, rows.sources)
    g = rng.standard_normal(geom.n) + 1j * rng.standard_normal(geom.n)
    before = system.solve(r=g)
    reduction = EdgeReduction(system, geom.edges)
    ew2 = sv.core.edge_weights(sv._base_weight * 2.0 ** rng.integers(0, 5, geom.m))
    L2 = geom.edge_matrix(ew2, fmt="csr")
    new = system.reweighted(L2, reduction.matrix(ew2), fresh=True)
    assert new.reduced_factor is not system.reduced_factor
    fresh = ConstrainedQuadratic(L2, sv.b, rows.C, rows.W, rows.sources).solve(r=g)
    x = new.solve(r=g)
    assert np.abs(x - fresh).max() <= REL_TOL * np.abs(fresh).max()
    assert np.array_equal(system.solve(r=g), before)
    if backend() == "cholmod":
        assert 0 < new.reduced_factor.nnz < system.reduced_factor.nnz
