"""ARAP core (paper ch. 6): rotation field, local/global phases, overlap prevention."""
import numpy as np
import scipy.sparse as sp

from constrained_unwrap.solvers.arap import ARAPSolver, arap
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.metrics import distortion, jacobians, singular_values
from constrained_unwrap.solvers.rotation_field import _wrap, dual_edges, rotation_field

from meshgen import cylinder_patch, disc, real_mesh


def test_flat_and_developable_meshes_unwrap_isometrically():
    for V, F in [disc(10), cylinder_patch(jitter=0.4)[:2]]:
        UV, info = arap(V, F)
        sv = singular_values(jacobians(V, F, UV))   # no rescaling: ARAP keeps lengths
        np.testing.assert_allclose(sv, 1.0, atol=1e-9)


def test_rotation_field_of_a_flat_mesh_is_its_frames():
    V, F = disc(6)
    g = MeshGeometry(V, F)
    Z = V[:, 0] + 1j * V[:, 1]
    frames = np.exp(1j * np.angle(Z[F[:, 1]] - Z[F[:, 0]]))   # local x axis is edge 0->1
    ratio = rotation_field(g) / frames
    np.testing.assert_allclose(ratio, ratio[0], atol=1e-12)


def test_rotation_field_closes_every_vertex_fan_on_a_curved_mesh():
    V, F = real_mesh("lion.off")
    g = MeshGeometry(V, F)
    r = rotation_field(g)
    f, h, tail, head, _, delta = dual_edges(g)
    # the turn the field applies across each dual edge differs from isometric unfolding by
    # omega; around each interior vertex the field itself must close: sum of field turns = 0
    field_turn = _wrap(np.angle(r[h] / r[f]))
    k = len(f)
    D = sp.csr_matrix((np.r_[-np.ones(k), np.ones(k)],
                       (np.r_[tail, head], np.r_[np.arange(k), np.arange(k)])), shape=(g.n, k))
    interior = np.setdiff1d(np.arange(g.n), g.boundary_vertices)
    closure = _wrap(D[interior] @ field_turn)
    assert np.abs(closure).max() < 1e-9
    # and the extra turns are small: the least-norm correction of curvature (|K| < 1 here)
    omega = _wrap(field_turn - delta)
    assert np.abs(omega).max() < 1.0


def test_energy_never_increases_with_fixed_weights():
    V, F = real_mesh("lion.off")
    solver = ARAPSolver(V, F)
    _, info = solver.solve(iterations=15, tolerance=0.0, max_reweight=0)
    e = np.array(info.energies)
    assert len(e) == 16
    assert (np.diff(e) <= 1e-12 * e[0]).all()


def _local_global(solver, iterations):
    """(n,2) the plain ch. 6.1 method by hand: the rotation field, its global phase, then
    `iterations` local and global phases."""
    r = solver.initial_rotations()
    z = solver.global_phase(r)
    for _ in range(iterations):
        z = solver.global_phase(solver.local_phase(z))
    return np.column_stack([z.real, z.imag])


def test_plain_local_global_runs_no_prevention_and_no_refinement():
    """max_reweight=0, refine=False (libigl's ARAP's work, benchmarks/arap_bench.py): the
    layout is the iterations' own, flips kept, nothing stiffened or refined. The same
    operations in the same order: equal to rounding of one solve (1e-12 of the extent)."""
    V, F = real_mesh("lion.off")
    solver = ARAPSolver(V, F)
    UV, info = solver.solve(iterations=10, tolerance=0.0, max_reweight=0, refine=False)
    assert info.iterations == 10 and info.reweight_rounds == 0 and info.cg_iterations == 0
    assert info.refine is None and "refinement" not in info.timings
    assert info.flipped == distortion(V, F, UV)["flipped"] > 100   # the folds are kept
    np.testing.assert_array_equal(solver.weight, solver._base_weight)
    by_hand = _local_global(ARAPSolver(V, F), 10)
    extent = np.ptp(by_hand, axis=0).max()
    np.testing.assert_allclose(UV, by_hand, rtol=0, atol=1e-12 * extent)


def test_plain_local_global_with_rows_factors_nothing_for_prevention():
    """With constraint rows, max_reweight=0 skips the prevention's blocks and the factor of
    their preconditioner: no prevention state is left, the weights are the base ones and
    the layout is the iterations' (the rows' rotations are the rotation field's)."""
    from constrained_unwrap.constraints.compile import compile_island
    from constrained_unwrap.constraints.model import Constraint
    V, F = real_mesh("lion.off")
    loop = MeshGeometry(V, F).boundary_loops[0]
    cons = [Constraint(type="line", name="S", vertices=loop[: len(loop) // 4])]
    geom = MeshGeometry(V, F)
    rows = compile_island(V, F, cons, geom)
    solver = ARAPSolver(V, F, rows=rows, geom=geom)
    UV, info = solver.solve(iterations=10, tolerance=0.0, max_reweight=0, refine=False)
    assert info.reweight_rounds == 0 and info.cg_iterations == 0 and info.refine is None
    assert solver._prevention is None and solver.flip_counts == []
    np.testing.assert_array_equal(solver.weight, solver._base_weight)
    geom = MeshGeometry(V, F)
    by_hand = _local_global(ARAPSolver(V, F, rows=compile_island(V, F, cons, geom),
                                       geom=geom), 10)
    np.testing.assert_allclose(UV, by_hand, rtol=0, atol=1e-12 * np.ptp(by_hand, axis=0).max())


def test_overlap_prevention_removes_all_flips_on_lion():
    V, F = real_mesh("lion.off")
    plain, _ = ARAPSolver(V, F).solve(iterations=10, max_reweight=0)
    assert distortion(V, F, plain)["flipped"] > 100        # the ARAP optimum folds here
    UV, info = arap(V, F)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and info.flipped == 0
    assert not m["boundary_overlap"]


def test_one_and_two_face_islands_are_isometric():
    """Smart UV Project leaves islands of one or two faces: no dual tree edges to walk."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0], [1, 1, 0.3]])
    for F in (np.array([[0, 1, 2]]), np.array([[0, 1, 2], [1, 3, 2]])):
        UV, info = arap(V[: F.max() + 1], F)
        sv = singular_values(jacobians(V[: F.max() + 1], F, UV))
        np.testing.assert_allclose(sv, 1.0, atol=1e-9)   # a triangle strip unfolds exactly
        assert info.flipped == 0
