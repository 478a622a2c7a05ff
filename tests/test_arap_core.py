"""The one ARAP core (paper ch. 6.1, 6.3, 7.2): the parameterization's energy on the flat 3D
faces and the deformation's on the layout are the same energy, its local phase is the
closed-form minimiser, and the one overlap prevention keeps what it holds."""
from dataclasses import replace

import numpy as np
import pytest

from constrained_unwrap.solvers.arap import ARAPSolver
from constrained_unwrap.solvers.arap_core import ARAPEnergy, OverlapSettings, prevent_overlaps
from constrained_unwrap.solvers.deform import DEFORM_OVERLAP, Deformer, flipped_faces

from meshgen import grid, real_mesh


@pytest.fixture(scope="module")
def lion_solver():
    V, F = real_mesh("lion.off")
    return ARAPSolver(V, F)


def random_layout(n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=n) + 1j * rng.normal(size=n)


def test_local_phase_is_the_rotation_of_the_holomorphic_derivative(lion_solver):
    # S_T = sum_k c_k conj(E_k) dz_k (the deformation's form, from edges and cotangents) is
    # a positive multiple of dz/dw (the parameterization's) for a non-degenerate reference:
    # both give the same unit rotation up to rounding (a few ulps)
    s = lion_solver
    generic = ARAPEnergy(s.geom, s.E, s.geom.cotangents, s.core.orientation)
    z = random_layout(s.geom.n)
    a = s.holomorphic_derivative(z)
    np.testing.assert_allclose(generic.local_phase(z), a / np.abs(a), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(s.local_phase(z), a / np.abs(a))


def test_local_phase_minimises_every_face(lion_solver):
    s = lion_solver
    z = random_layout(s.geom.n, 1)
    r = s.local_phase(z)
    best = s.core.face_energies(z, r)
    for turn in (1e-3, -1e-3, 0.5, np.pi):
        other = s.core.face_energies(z, r * np.exp(1j * turn))
        assert (best <= other * (1 + 1e-12)).all()
    # the minimum is the closed form sum c|dz|^2 + sum c|E|^2 - 2|S_T| (S_T of the module)
    c = 0.5 * s.geom.cotangents
    dz = (s.core.edge_operator @ z).reshape(-1, 3)
    S = (c * np.conj(s.E) * dz).sum(axis=1)
    closed = (c * (np.abs(dz) ** 2 + np.abs(s.E) ** 2)).sum(axis=1) - 2 * np.abs(S)
    np.testing.assert_allclose(best, closed, rtol=1e-9, atol=1e-12 * best.max())


def test_layout_reference_gives_the_3d_energy_of_a_planar_mesh():
    # a planar mesh laid flat is its own layout: ARAP's energy on the 3D faces (flat frames)
    # and the deformation's on the layout (UV edges) agree at any z once both take their
    # own best rotations; rounding only (relative 1e-12)
    V, F = grid(12, 9, jitter=0.3, seed=4)
    s = ARAPSolver(V, F)
    d = Deformer(V[:, :2], F, [0])
    for seed in range(3):
        z = random_layout(len(V), seed)
        e3 = s.energy(z, s.local_phase(z))
        e2 = d.energy(z, d.local_phase(z))
        assert abs(e3 - e2) <= 1e-12 * e3
    np.testing.assert_allclose(s.core.laplacian(s.weight).toarray(),
                               d.core.laplacian(d.face_weight).toarray(), rtol=0,
                               atol=1e-12 * abs(d.L).max())
    # the rest layout: zero energy, nothing flipped, for identity rotations
    z0 = V[:, 0] + 1j * V[:, 1]
    assert d.energy(z0, np.ones(len(F))) == 0.0
    assert not d.core.flipped(z0).any()


def test_flip_test_matches_the_jacobian_test(lion_solver):
    # without overlap prevention the ARAP optimum folds on lion: the signed-area test of the
    # core and |dz/dw_bar| > |dz/dw| count the same faces
    V, F = real_mesh("lion.off")
    s = ARAPSolver(V, F)
    plain, info = s.solve(iterations=10, refine=False, max_reweight=0)
    z = plain[:, 0] + 1j * plain[:, 1]
    a, b = s.geom.complex_derivatives(z)
    by_jacobian = np.abs(b) > np.abs(a)
    assert by_jacobian.sum() > 100
    np.testing.assert_array_equal(s.flipped(z), by_jacobian)


def pushed_grid():
    V, F = grid(16, 16, jitter=0.3, seed=2)
    UV = V[:, :2].copy()
    b = np.r_[np.arange(17), [288 - 8]]
    bc = UV[b].copy()
    bc[-1] += [0.0, -0.9]                              # the top middle pushed deep down
    return UV, F, b, bc


@pytest.mark.parametrize("settings", [
    DEFORM_OVERLAP,
    replace(DEFORM_OVERLAP, refactor=False, cg_tolerance=1e-10),
    OverlapSettings(rounds=40, stiffen=4.0)], ids=["refactor", "cg", "rotations kept"])
def test_overlap_prevention_holds_the_fixed_vertices_and_removes_flips(settings):
    UV, F, b, bc = pushed_grid()
    d = Deformer(UV, F, b)
    d.solve(bc)
    start = flipped_faces(d.UV, F, UV)
    assert start.sum() > 0
    frozen = np.zeros(len(UV), dtype=bool)
    frozen[b] = True
    res = prevent_overlaps(d.core, d.z, d.r, d.face_weight, frozen, settings)
    assert res.rounds >= 1 and not res.flipped.any()
    out = np.column_stack([res.z.real, res.z.imag])
    assert not flipped_faces(out, F, UV).any()
    np.testing.assert_array_equal(res.z[b], d.z[b])        # held exactly, not approximately
    # the weights grew only on faces that flipped at some round, by powers of `stiffen`
    grown = res.weight > 1
    assert grown[start].all()
    k = np.log(res.weight[grown]) / np.log(settings.stiffen)
    np.testing.assert_allclose(k, np.round(k), atol=1e-12)
    assert np.array_equal(d.face_weight, np.ones(len(F)))   # the caller's weights untouched
    if settings.rotation_iterations:
        # within a round every local/global step lowers the round's energy
        e = np.array(res.energies)
        rises = np.diff(e) > 1e-12 * e[:-1]
        # the only rises are where a new round stiffened more faces (at most rounds - 1)
        assert rises.sum() <= res.rounds - 1


def test_arap_reuses_the_global_factor_when_the_free_vertices_agree():
    # with UV pins and no constraint rows, overlap prevention holds exactly the pins: the
    # global phase's factor is the unweighted preconditioner, and it gives the layout a
    # fresh factorization gives: to rounding, since the global factor eliminates in the
    # island's shared vertex order (`ARAPSolver._vertex_positions`) and the fresh one in
    # CHOLMOD's own (a direct solve reproduces a layout to ~1e-12 of its size)
    V, F = real_mesh("lion.off")
    loop = ARAPSolver(V, F).geom.boundary_loops[0]
    b = loop[[0, len(loop) // 2]]
    bc = np.array([[0.0, 0.0], [1.0, 0.0]])
    s = ARAPSolver(V, F, b, bc)
    r = s.initial_rotations()
    z = s.global_phase(r)
    for _ in range(10):
        r = s.local_phase(z)
        z = s.global_phase(r)
    frozen = s._frozen()
    np.testing.assert_array_equal(frozen, ~s._system.free)
    settings = OverlapSettings()
    reused = prevent_overlaps(s.core, z, r, s.weight, frozen, settings, s._system.factor)
    fresh = prevent_overlaps(s.core, z, r, s.weight, frozen, settings)
    assert reused.rounds > 0 and not reused.flipped.any()
    size = np.abs(fresh.z - fresh.z.mean()).max()
    assert np.abs(reused.z - fresh.z).max() <= 1e-12 * size
    np.testing.assert_array_equal(reused.z[b], bc[:, 0] + 1j * bc[:, 1])
