"""The reweighting rounds' fixed-pattern shortcuts equal the generic path bit for bit:
the cached lower triangle handed to CHOLMOD (`linalg._lower_update`) and the reduced
product T^T Hr T (`substitution.ReducedProduct`), on real meshes with the benchmark's
constraint set (a hard line and a kept boundary part), with LSCM's rows-last path
(`ConstrainedQuadratic.refactoring(..., border=True)`, which needs neither) turned off:
they serve the substituted path, which LSCM keeps for rows on more than
`constrained.BORDER_MAX_VERTICES` vertices or without CHOLMOD."""
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from meshgen import real_mesh  # noqa: E402

from constrained_unwrap.solvers.lscm import conformal_energy_matrix  # noqa: E402
from constrained_unwrap.solvers.mesh import MeshGeometry  # noqa: E402


def _reduced_system(name):
    """(T csr, Hff csc sorted, the ConstrainedQuadratic, V, F) of the plain constrained
    LSCM solve of mesh `name` (a disc without holes) with `arap_bench.constraint_set`."""
    from arap_bench import constraint_set
    import constrained_unwrap.solvers.constrained as C
    from constrained_unwrap.solve import solve_island
    V, F = real_mesh(name)
    got = []
    original, border = C.ConstrainedQuadratic._substitute, C.ConstrainedQuadratic._border_setup

    def spy(self, real):
        ok = original(self, real)
        if ok and real and not got:
            got.append(self)
        return ok
    C.ConstrainedQuadratic._substitute = spy
    C.ConstrainedQuadratic._border_setup = lambda self: False
    try:
        solve_island("LSCM", V, F, constraints=constraint_set(V, F), reweight_iterations=0)
    finally:
        C.ConstrainedQuadratic._substitute = original
        C.ConstrainedQuadratic._border_setup = border
    quad = got[0]
    return sp.csr_matrix(quad._T), quad.Hff, quad, V, F


def _generic(T, Hff):
    """The generic reduced matrix: sparse products with structural zeros, sorted csc."""
    from constrained_unwrap.solvers.constrained import _structural
    from constrained_unwrap.solvers.substitution import real_matrix
    Th = T.conj().T.tocsr()
    K = sp.csc_matrix((Th @ (_structural(real_matrix(Hff)) @ T)).conj().T)
    K.sort_indices()
    return K


@pytest.mark.parametrize("name", ["lion.off", "camelhead.off"])
def test_reduced_product_equals_the_sparse_products_bit_for_bit(name):
    from constrained_unwrap.solvers.substitution import ReducedProduct
    T, Hff, quad, V, F = _reduced_system(name)
    product = ReducedProduct(T, Hff)
    assert product.matches(T, Hff)
    # not only identity columns: the line and the kept part take the sparse-product path
    assert 0 < len(product._A) < T.shape[1] // 10
    rng = np.random.default_rng(1)
    for _ in range(3):
        # a reweighting round: same pattern, new values (weights within the clamp)
        H = Hff.copy()
        geom = MeshGeometry(V, F)
        Hw = conformal_energy_matrix(geom, rng.uniform(0.1, 10.0, len(F)))
        assert Hw.shape[0] == quad.N                        # no hole fans
        H.data = sp.csc_matrix(Hw[quad.fi][:, quad.fi]).data
        K = product(H)
        expected = _generic(T, H)
        assert K is not None
        assert np.array_equal(K.indptr, expected.indptr)
        assert np.array_equal(K.indices, expected.indices)
        assert np.array_equal(K.data, expected.data)           # bit for bit


def test_split_product_with_a_vector_equals_the_split_matrix():
    from constrained_unwrap.solvers.substitution import ReducedProduct, real_matrix
    T, Hff, quad, _, _ = _reduced_system("lion.off")
    quad._Hs, t = None, np.zeros(2 * Hff.shape[0])
    dep = quad._el.dep
    t[dep] = np.random.default_rng(2).standard_normal(len(dep))
    assert np.array_equal(quad._hs_times(t), real_matrix(Hff) @ t)
    assert isinstance(ReducedProduct(T, Hff), ReducedProduct)


def test_cached_lower_triangle_equals_tril_on_real_matrices():
    pytest.importorskip("cvxopt")
    from constrained_unwrap.solvers.linalg import _checked, _lower_of, _lower_update
    V, F = real_mesh("camelhead.off")
    geom = MeshGeometry(V, F)
    rng = np.random.default_rng(3)
    A0 = _checked(conformal_energy_matrix(geom))
    lower = _lower_of(A0)
    for _ in range(2):
        A = _checked(conformal_energy_matrix(geom, rng.uniform(0.1, 10.0, len(F))))
        assert np.array_equal(A.indices, A0.indices)
        S = _lower_update(lower, A)
        L = sp.tril(A, format="csc")
        L.sort_indices()
        assert np.array_equal(np.asarray(S.V).ravel(), L.data)      # bit for bit
        assert np.array_equal(np.asarray(S.I).ravel(), L.indices)
        assert np.array_equal(np.asarray(S.J).ravel(),
                              np.repeat(np.arange(A.shape[0]), np.diff(L.indptr)))


def test_rounds_layout_equals_the_generic_path(monkeypatch):
    """Constrained LSCM with its reweighting rounds on lion: the same layout bit for bit
    and the same rounds with the fixed-pattern product as with the sparse products."""
    from arap_bench import constraint_set
    import constrained_unwrap.solvers.constrained as C
    from constrained_unwrap.solve import solve_island
    V, F = real_mesh("lion.off")
    cons = constraint_set(V, F)
    monkeypatch.setattr(C.ConstrainedQuadratic, "_border_setup", lambda self: False)
    UV, info = solve_island("LSCM", V, F, constraints=cons)
    monkeypatch.setattr(C.ConstrainedQuadratic, "_product_wanted", lambda self, T: False)
    UV0, info0 = solve_island("LSCM", V, F, constraints=cons)
    assert info.reweight_rounds == info0.reweight_rounds > 0
    assert np.array_equal(UV, UV0)


def test_plain_solve_shares_its_forward_pass_with_the_pins_form(monkeypatch):
    """The plain constrained LSCM on lion (rows-last path): the pins' forward pass of the
    first constrained solve (`ConstrainedQuadratic.pins_form`) is the one the free layout's
    `unconstrained` made on the same factor, H_fb and pins (one forward pass in all), and
    the layout is the one of a solve that runs it again, bit for bit (L^-1 P of the same
    right-hand side; `unconstrained` in two halves is CHOLMOD's solve)."""
    pytest.importorskip("cvxopt")
    from arap_bench import constraint_set
    from constrained_unwrap.solvers import constrained as C, linalg
    from constrained_unwrap.solve import solve_island
    V, F = real_mesh("lion.off")
    cons = constraint_set(V, F)
    calls = []
    forward = linalg.CholmodFactor.forward
    monkeypatch.setattr(linalg.CholmodFactor, "forward",
                        lambda self, b: calls.append(1) or forward(self, b))
    UV, info = solve_island("LSCM", V, F, constraints=cons, reweight_iterations=0)
    shared = len(calls)
    init = C.ConstrainedQuadratic.__init__

    def forgetful(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._known_forward = None
    monkeypatch.setattr(C.ConstrainedQuadratic, "__init__", forgetful)
    calls.clear()
    UV0, info0 = solve_island("LSCM", V, F, constraints=cons, reweight_iterations=0)
    assert shared == 1 and len(calls) == 2
    assert np.array_equal(UV, UV0) and info.flipped == info0.flipped
