"""The factorization layer's errors say what is wrong and what to do (solvers/linalg.py)."""
import numpy as np
import pytest
import scipy.sparse as sp

from constrained_unwrap.solvers.errors import MeshError
from constrained_unwrap.solvers.linalg import factor_general, factor_positive_definite


@pytest.mark.parametrize("factor", [factor_positive_definite, factor_general])
def test_singular_matrix_says_what_to_pin(factor):
    A = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 1.0]]))        # rank 1: exactly singular
    with pytest.raises(MeshError, match=r"linear system is singular \(SuperLU: .*\): the pins "
                                        r"and hard constraints .* Pin at least two vertices"):
        factor(A)


def test_general_factor_in_a_given_order_solves_the_same_system():
    """`factor_general(A, ordering=p)` (SuperLU in natural order on A permuted by p, the
    slit layout's shared AMD order) solves A x = b as SuperLU's own order does: both
    backward stable on a non-symmetric, row-diagonally dominant matrix (cond ~ 10), so they
    agree to 1e-12 of |x|; its refactor keeps the order."""
    rng = np.random.default_rng(3)
    n = 300
    R = sp.random(n, n, density=0.02, random_state=4, format="csr")
    R = R + R.T                                    # symmetric pattern, unequal values
    R.data = rng.uniform(0.1, 1.0, R.nnz)
    A = (sp.diags(np.asarray(R.sum(axis=1)).ravel() + 1.0) - R).tocsc()
    b = rng.standard_normal(n)
    p = rng.permutation(n)
    x_own = factor_general(A).solve(b)
    ordered = factor_general(A, ordering=p)
    x = ordered.solve(b)
    assert np.abs(x - x_own).max() <= 1e-12 * np.abs(x_own).max()
    assert np.array_equal(ordered.ordering, p) and not ordered.definite
    x2 = ordered.refactor(2 * A).solve(b)
    assert np.abs(2 * x2 - x_own).max() <= 1e-12 * np.abs(x_own).max()


def test_non_finite_entries_are_located():
    A = sp.csc_matrix(np.array([[2.0, 0.0, 0.0], [0.0, 2.0, np.inf], [0.0, np.inf, 2.0]]))
    with pytest.raises(MeshError, match=r"NaN or infinite entries \(2, first in row 2, column "
                                        r"1; .*\): .* Fix or delete that vertex"):
        factor_positive_definite(A)


def test_non_finite_solution_is_located():
    # a pivot of 1e-320 (subnormal, not zero: SuperLU factors it) divides 1 into infinity
    A = sp.csc_matrix(np.array([[1.0, 0.0], [0.0, 1e-320]]))
    f = factor_positive_definite(A)
    np.testing.assert_array_equal(f.solve(np.array([3.0, 0.0])), [3.0, 0.0])
    with pytest.raises(MeshError, match=r"non-finite values \(1 of 2 unknowns, first unknown "
                                        r"1; .*numerically singular"):
        f.solve(np.array([3.0, 1.0]))


# ------------------------------------------------------------------ two backends

import re  # noqa: E402
import sys  # noqa: E402

from constrained_unwrap.solvers import linalg  # noqa: E402
from constrained_unwrap.solvers.errors import UnwrapError  # noqa: E402
from constrained_unwrap.solvers.info import SolveInfo  # noqa: E402

cvxopt = pytest.importorskip("cvxopt")   # the comparisons need both backends

from meshgen import real_mesh  # noqa: E402

EPS = np.finfo(np.float64).eps


def _system(name, complex_hermitian, face_weight=None):
    """(Hff, rhs) of a real mesh with two vertices pinned: the LSCM system (complex
    Hermitian, with face weights) or the cotangent Laplacian (real)."""
    from constrained_unwrap.solvers.lscm import conformal_energy_matrix
    from constrained_unwrap.solvers.mesh import MeshGeometry
    V, F = real_mesh(name + (".obj" if name == "face" else ".off"))
    geom = MeshGeometry(V, F)
    H = conformal_energy_matrix(geom, face_weight) if complex_hermitian else geom.laplacian
    H = sp.csr_matrix(H)
    loop = geom.boundary_loops[0]
    pins = np.array([loop[0], loop[len(loop) // 2]])
    free = np.setdiff1d(np.arange(geom.n), pins)
    zc = np.array([0.0, 1.0 + 0.5j]) if complex_hermitian else np.array([0.0, 1.0])
    rhs = -(H[free][:, pins] @ zc)
    return sp.csc_matrix(H[free][:, free]), rhs


@pytest.mark.parametrize("name, complex_hermitian", [
    ("lion", True), ("camelhead", True), ("camelhead", False), ("face", False)])
def test_backends_agree(name, complex_hermitian):
    """CHOLMOD's supernodal Cholesky and SuperLU solve the same SPD/HPD system to rounding.

    Both are backward stable (residual ~ n_nz-per-row * eps * |A||x|), so they differ by at
    most about kappa(A) * eps in relative terms; with two pins these Laplacians have kappa
    around 1e4..1e5 (h^-2 at ~10k vertices), which gives ~1e-11: 1e-10 leaves a factor ten
    and still fails for any real error (a wrong triangle, a missing conjugate: O(1))."""
    A, rhs = _system(name, complex_hermitian)
    x = {}
    for name_ in ("cholmod", "superlu"):
        with linalg.use_backend(name_):
            f = linalg.factor_positive_definite(A)
            assert f.backend == name_
            x[name_] = f.solve(rhs)
    scale = np.abs(x["superlu"]).max()
    assert np.abs(x["cholmod"] - x["superlu"]).max() <= 1e-10 * scale
    # and each is a solution: relative residual at rounding level
    for v in x.values():
        assert np.abs(A @ v - rhs).max() <= 1e-12 * abs(A).max() * scale * 100


def test_backends_agree_on_two_dimensional_and_promoted_right_hand_sides():
    A, rhs = _system("camelhead", False)
    B = np.column_stack([rhs, 2 * rhs, -rhs])
    out = {}
    for name_ in ("cholmod", "superlu"):
        with linalg.use_backend(name_):
            f = linalg.factor_positive_definite(A)
            out[name_] = (f.solve(B), f.solve(rhs + 1j * rhs))
    scale = np.abs(out["superlu"][0]).max()
    assert out["cholmod"][0].shape == B.shape
    assert np.abs(out["cholmod"][0] - out["superlu"][0]).max() <= 1e-10 * scale
    assert np.iscomplexobj(out["cholmod"][1])
    assert np.abs(out["cholmod"][1] - out["superlu"][1]).max() <= 1e-10 * scale


def test_lscm_backends_agree_and_are_named():
    from constrained_unwrap.solvers.lscm import lscm
    V, F = real_mesh("lion.off")
    UV, info = {}, {}
    for name_ in ("cholmod", "superlu"):
        with linalg.use_backend(name_):
            UV[name_], info[name_] = lscm(V, F)
    assert info["cholmod"].backend == "cholmod" and info["superlu"].backend == "superlu"
    diam = np.ptp(UV["superlu"], axis=0).max()
    assert np.abs(UV["cholmod"] - UV["superlu"]).max() <= 1e-10 * diam


def test_arap_backends_agree_end_to_end():
    """ARAP on camelhead (LSCM start, local/global iterations, overlap prevention, the
    distortion refinement): the layouts agree to 1e-8 of the diameter.

    Each solve differs by ~1e-12 relative (test_backends_agree); the local phase is a
    Lipschitz map of the layout (a polar decomposition per face, well conditioned away from
    degenerate faces) and about ten iterations plus the refinement's steps pass a difference
    on with a gain of order one each, so 1e-8 leaves room of 1e3..1e4 while any discrete
    divergence (a different line-search step, another flip round) shows up as 1e-4 or more.
    """
    from constrained_unwrap.solvers.arap import arap
    V, F = real_mesh("camelhead.off")
    UV, info = {}, {}
    for name_ in ("cholmod", "superlu"):
        with linalg.use_backend(name_):
            UV[name_], info[name_] = arap(V, F)
    assert info["cholmod"].backend == "cholmod" and info["superlu"].backend == "superlu"
    assert info["cholmod"].flipped == info["superlu"].flipped == 0
    diam = np.ptp(UV["superlu"], axis=0).max()
    assert np.abs(UV["cholmod"] - UV["superlu"]).max() <= 1e-8 * diam


# ------------------------------------------------------------------ symbolic analysis reuse


def test_refactor_reuses_the_analysis_and_matches_a_fresh_factor():
    """A reweighting round: other face weights, the same pattern (lscm._reweighted)."""
    A, rhs = _system("camelhead", True)
    m = len(real_mesh("camelhead.off")[1])
    A2, _ = _system("camelhead", True, 1.0 + np.cos(np.arange(m)) ** 2)
    assert abs(A2 - A).max() > 0.1 * abs(A).max()
    assert np.array_equal(A2.indices, A.indices) and np.array_equal(A2.indptr, A.indptr)
    with linalg.use_backend("cholmod"):
        first = linalg.factor_positive_definite(A)
        again = first.refactor(A2)
        assert again is first                  # same object: numeric step on the analysis
        fresh = linalg.factor_positive_definite(A2)
        other = fresh.refactor(A2[:-1, :-1])   # another pattern: a new analysis
        assert other is not fresh and other.n == A.shape[0] - 1
    x, y = again.solve(rhs), fresh.solve(rhs)
    assert np.abs(x - y).max() <= 1e-12 * np.abs(y).max()
    with linalg.use_backend("superlu"):
        s = linalg.factor_positive_definite(A).refactor(A2)
    assert s.backend == "superlu"
    assert np.abs(s.solve(rhs) - y).max() <= 1e-10 * np.abs(y).max()


def test_repeated_refactors_overwrite_the_kept_lower_triangle():
    """The factor keeps the lower-triangle matrix it hands CHOLMOD and a refactorization of
    the same pattern only overwrites its values: back and forth between two weightings,
    every solve matches a fresh factor of the matrix last given (rounding, 1e-12)."""
    A, rhs = _system("camelhead", True)
    m = len(real_mesh("camelhead.off")[1])
    A2, _ = _system("camelhead", True, 1.0 + np.cos(np.arange(m)) ** 2)
    with linalg.use_backend("cholmod"):
        factor = linalg.factor_positive_definite(A)
        for M in (A2, A, A2):
            factor = factor.refactor(M)
            y = linalg.factor_positive_definite(M).solve(rhs)
            assert np.abs(factor.solve(rhs) - y).max() <= 1e-12 * np.abs(y).max()


# ------------------------------------------------------------------ choice and fallback


def test_backend_choice_environment_and_errors(monkeypatch):
    monkeypatch.delenv("CU_LINALG", raising=False)
    assert linalg.backend() == "cholmod"              # automatic: cvxopt imports here
    monkeypatch.setenv("CU_LINALG", "superlu")
    assert linalg.backend() == "superlu"
    assert "SuperLU (CU_LINALG=superlu)" in linalg.describe_backend()
    with linalg.use_backend("cholmod"):                # the context manager wins
        assert linalg.backend() == "cholmod"
    monkeypatch.setenv("CU_LINALG", "mkl")
    with pytest.raises(UnwrapError, match=r"CU_LINALG='mkl' is not a linear algebra backend: "
                                          r"use one of cholmod, superlu"):
        linalg.backend()
    with pytest.raises(UnwrapError, match="not a linear algebra backend"):
        with linalg.use_backend("pardiso"):
            pass


def test_without_cvxopt_superlu_runs_and_says_why(monkeypatch):
    monkeypatch.delenv("CU_LINALG", raising=False)
    monkeypatch.setitem(sys.modules, "cvxopt", None)          # import cvxopt: ImportError
    monkeypatch.setitem(sys.modules, "cvxopt.cholmod", None)
    assert linalg.backend() == "superlu"
    assert re.match(r"sparse solver: SuperLU \(CHOLMOD unavailable: (ModuleNotFound|Import)"
                    r"Error: ", linalg.describe_backend())
    A, rhs = _system("camelhead", False)
    f = linalg.factor_positive_definite(A)
    assert f.backend == "superlu"
    assert np.abs(A @ f.solve(rhs) - rhs).max() <= 1e-9 * np.abs(rhs).max()
    monkeypatch.setenv("CU_LINALG", "cholmod")
    with pytest.raises(UnwrapError, match=r"CHOLMOD backend was asked for but cvxopt does "
                                          r"not import \(.*Error.*install cvxopt==1.3.3"):
        linalg.factor_positive_definite(A)


@linalg.records_backend
def _solve_recorded(A, b):
    f = linalg.factor_positive_definite(A)
    return f.solve(b), SolveInfo("test", 0.0, np.zeros(0, dtype=np.int64))


def test_not_positive_definite_falls_back_to_superlu_with_a_note():
    # symmetric, non-singular, eigenvalues -1 and 3: CHOLMOD stops at column 1, SuperLU's
    # LU with diagonal pivots factors it and the answer is exact
    A = sp.csc_matrix(np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 4.0]]))
    b = np.array([3.0, 3.0, 8.0])
    with linalg.use_backend("cholmod"):
        x, info = _solve_recorded(A, b)
    np.testing.assert_allclose(x, [1.0, 1.0, 2.0], rtol=1e-15)
    assert info.backend == "superlu"
    assert info.warnings == ["CHOLMOD could not factor a 3 x 3 system (not positive "
                             "definite at column 1); SuperLU factored it instead"]
    with linalg.use_backend("cholmod"):
        f = linalg.factor_positive_definite(sp.csc_matrix(np.diag([4.0, 1.0, 4.0])))
        assert f.backend == "cholmod"
        g = f.refactor(A)                     # same pattern? no: a new analysis, same fallback
    assert g.backend == "superlu"
    np.testing.assert_allclose(g.solve(b), [1.0, 1.0, 2.0], rtol=1e-15)


def test_refactor_that_is_not_positive_definite_falls_back():
    D = sp.csc_matrix(np.array([[4.0, 1.0], [1.0, 4.0]]))
    A = sp.csc_matrix(np.array([[1.0, 2.0], [2.0, 1.0]]))    # same pattern, indefinite
    with linalg.use_backend("cholmod"):
        f = linalg.factor_positive_definite(D)
        g = f.refactor(A)
    assert (f.backend, g.backend) == ("cholmod", "superlu")
    np.testing.assert_allclose(g.solve(np.array([3.0, 3.0])), [1.0, 1.0], rtol=1e-15)


def test_a_factor_that_would_not_fit_is_refused(monkeypatch):
    A, _ = _system("camelhead", True)
    with linalg.use_backend("cholmod"):
        f = linalg.factor_positive_definite(A)
        entries = f.nnz
        assert entries > A.shape[0]            # L has at least the diagonal, and fill
        need = entries * 16
        monkeypatch.setattr(linalg, "available_memory", lambda: int(need / 2))
        with pytest.raises(MeshError, match=r"factoring this island's \d+ x \d+ system needs "
                                            r"about [\d.]+ GiB, more than 75% of the [\d.]+ GiB "
                                            r"of memory available: split the island"):
            linalg.factor_positive_definite(A)
        monkeypatch.setattr(linalg, "available_memory", lambda: None)   # unknown: no check
        assert linalg.factor_positive_definite(A).backend == "cholmod"


def test_available_memory_is_read():
    mem = linalg.available_memory()
    assert mem is None or 2 ** 20 < mem < 2 ** 50


def test_a_given_ordering_is_used():
    """The natural order of a k x k grid fills a band of width k (k^3 entries in L), AMD
    about k^2 log k (a supernodal factor stores some more): at k = 120 that is 1.7e6 against
    6e5, so a factor three tells whether the given order was taken or swapped for AMD."""
    k = 120
    T = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(k, k))
    A = sp.csc_matrix(sp.kron(T, sp.eye(k)) + sp.kron(sp.eye(k), T) + 1e-3 * sp.eye(k * k))
    b = np.cos(np.arange(k * k))
    with linalg.use_backend("cholmod"):
        own = linalg.factor_positive_definite(A)
        natural = linalg.factor_positive_definite(A, ordering=np.arange(k * k))
    assert natural.nnz > k ** 3 and natural.nnz > 3 * own.nnz
    np.testing.assert_allclose(natural.solve(b), own.solve(b), rtol=1e-10)


@pytest.mark.slow
def test_reweighting_rounds_reuse_the_symbolic_analysis(cholmod_calls):
    """Constrained LSCM's reweighting rounds factor matrices of one pattern: more rounds add
    CHOLMOD numeric steps only, one per round run, no symbolic analysis (cvxopt's calls
    counted). The rounds stop once the objective stops falling (`lscm._reweighted`), so the
    rounds run, not the rounds allowed, set the count."""
    from meshgen import Walker
    from constrained_unwrap.constraints.model import Constraint
    from constrained_unwrap.solve import solve_island
    V, F = real_mesh("camelhead.off")
    line = [Constraint("line", "spine", vertices=Walker(V, F).chord(18))]
    calls = cholmod_calls
    seen, run = [], []
    with linalg.use_backend("cholmod"):
        for rounds in (0, 6):
            before = dict(calls)
            UV, info = solve_island("LSCM", V, F, constraints=line,
                                    reweight_iterations=rounds)
            assert info.backend == "cholmod"
            seen.append({k: calls[k] - before[k] for k in calls})
            run.append(info.reweight_rounds)
    assert run[0] == 0 and 1 <= run[1] <= 6
    assert seen[1]["symbolic"] == seen[0]["symbolic"]
    assert seen[1]["numeric"] == seen[0]["numeric"] + run[1]


@pytest.mark.parametrize("name_", ["cholmod", "superlu"])
def test_every_method_names_its_backend(name_):
    from meshgen import disc
    from constrained_unwrap.solvers.arap import arap
    from constrained_unwrap.solvers.deform import deform
    from constrained_unwrap.solvers.linabf import linabf
    from constrained_unwrap.solvers.lscm import lscm
    V, F = disc(6)
    with linalg.use_backend(name_):
        infos = [f(V, F)[1] for f in (lscm, linabf, arap)]
        UV = lscm(V, F)[0]
        _, d = deform(UV, F, [0, 1], UV[[0, 1]] + [[0.0, 0.0], [0.05, 0.0]])
    assert [i.backend for i in infos + [d]] == [name_] * 4


@pytest.mark.parametrize("complex_hermitian", [False, True], ids=["real", "complex"])
def test_trailing_block_is_the_schur_complement_and_halves_make_a_solve(complex_hermitian):
    """`CholmodFactor.trailing`: the last t columns of L, read from the supernodes, give
    L_tt L_tt^H = the Schur complement of the other pivots (dense, to rounding: 1e-12 of
    its largest entry on a well conditioned matrix); `forward` then `backward` is `solve`."""
    pytest.importorskip("cvxopt")
    n, t = 400, 60
    rng = np.random.default_rng(4)
    A = sp.random(n, n, 0.01, random_state=5)
    if complex_hermitian:
        A = A + 1j * sp.random(n, n, 0.01, random_state=6)
    A = sp.csc_matrix(A @ A.conj().T + 4.0 * sp.eye(n))
    with linalg.use_backend("cholmod"):
        f = linalg.factor_positive_definite(A, ordering=rng.permutation(n))
    piv = f.pivots()
    assert sorted(piv) == list(range(n))
    D = A.toarray()[np.ix_(piv, piv)]
    R, J = slice(0, n - t), slice(n - t, n)
    S = D[J, J] - D[J, R] @ np.linalg.solve(D[R, R], D[R, J])
    L = f.trailing(t)
    assert np.array_equal(L, np.tril(L))
    assert np.abs(L @ L.conj().T - S).max() <= 1e-12 * np.abs(S).max()
    b = rng.standard_normal(n) + (1j * rng.standard_normal(n) if complex_hermitian else 0)
    x = f.backward(f.forward(b))
    assert np.abs(x - f.solve(b)).max() <= 1e-12 * np.abs(x).max()


@pytest.mark.parametrize("complex_hermitian", [False, True], ids=["real", "complex"])
def test_trailing_block_check_accepts_the_read_block_and_refuses_a_wrong_one(complex_hermitian):
    """`constrained._trailing_holds`, the once-per-process check of the struct reading:
    the block `trailing` reads passes; the same block with one entry off by 1 % of the
    largest (what a misread layout gives, and far above rounding) is refused, and nothing
    is remembered from the refusal."""
    pytest.importorskip("cvxopt")
    from constrained_unwrap.solvers import constrained
    n, t = 300, 40
    A = sp.random(n, n, 0.02, random_state=7)
    if complex_hermitian:
        A = A + 1j * sp.random(n, n, 0.02, random_state=8)
    A = sp.csc_matrix(A @ A.conj().T + 4.0 * sp.eye(n))
    with linalg.use_backend("cholmod"):
        f = linalg.factor_positive_definite(A)
    piv, L = f.pivots(), f.trailing(t)
    constrained._TRAILING_CHECKED.discard(A.dtype)
    wrong = L.copy()
    wrong[t - 1, t // 2] += 0.01 * np.abs(L).max()
    assert not constrained._trailing_holds(f, A, wrong, piv)
    assert A.dtype not in constrained._TRAILING_CHECKED
    assert constrained._trailing_holds(f, A, L, piv)
    assert A.dtype in constrained._TRAILING_CHECKED
