"""Overlap prevention with inexact rounds (paper ch. 6.3; solvers/arap_core.py `round_cg`, on
free islands after an exact solve of the rings around the flips, `window`) and the flip-free
refinement step after it (solvers/refine.py)."""
import numpy as np
import pytest

from constrained_unwrap.solvers.arap import ARAPSolver
from constrained_unwrap.solvers.arap_core import (OverlapSettings, _HeldPhase, _Window,
                                                  _window_only)
from constrained_unwrap.solvers.linalg import factor_positive_definite
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.metrics import distortion, jacobians
from constrained_unwrap.solvers.refine import (laplacian_proxy, refine_symmetric_dirichlet,
                                               symmetric_dirichlet_gradient)

from meshgen import grid, real_mesh

# The refinement after overlap prevention is sensitive to where prevention stops: the
# README's tolerance study moved camelhead's final SD by 1.8 % (2.047 -> 2.011) between CG
# tolerances 1e-5 and 1e-3 of the same rounds. Inexact rounds change the stopping layout by
# about as much, so their SD may differ from the exact rounds' by that spread, rounded up.
SD_SPREAD = 0.02


def iterated(s, iterations=10):
    """(s, z, r): ARAPSolver s after its local-global iterations from the initial
    rotations, the layout and rotations overlap prevention starts from."""
    r = s.initial_rotations()
    z = s.global_phase(r)
    for _ in range(iterations):
        r = s.local_phase(z)
        z = s.global_phase(r)
    return s, z, r


def _after_iterations(name, round_cg=None):
    V, F = real_mesh(name)
    s = ARAPSolver(V, F)
    if round_cg is not None:
        s.round_cg = round_cg
    return iterated(s)


def test_incremental_edge_weights_and_divergence_equal_the_full_sums():
    """A round updates the edge weights and B_w r on the faces it stiffened only; the sums
    must be those of the full assembly (to rounding: 1e-12 of the largest entry)."""
    s, z, r = _after_iterations("lion.off")
    core = s.core
    rng = np.random.default_rng(0)
    w0 = np.ones(core.m)
    w1 = w0.copy()
    faces = rng.choice(core.m, 200, replace=False)
    w1[faces] *= 2.0 ** rng.integers(1, 6, len(faces))
    full = core.edge_weights(w1)
    incremental = core.edge_weights(w0) + core.edge_weight_change(faces, w1[faces] - w0[faces])
    np.testing.assert_allclose(incremental, full, rtol=0, atol=1e-12 * np.abs(full).max())
    full = core.divergence(r, w1)
    incremental = core.divergence(r, w0) + core.divergence_change(r, faces,
                                                                  w1[faces] - w0[faces])
    assert np.abs(incremental - full).max() <= 1e-12 * np.abs(full).max()


def test_a_round_lowers_its_energy_with_every_conjugate_gradient_step():
    """E_w(z) = z^H L_w z - 2 Re(z^H B_w r) + const is twice the quadratic that conjugate
    gradients minimise over growing Krylov spaces from the warm start, so the energy with
    the round's weights cannot rise from one step count to the next, and the confirming
    solve (relative residual 1e-9) reaches the direct solution's energy to about that
    relative residual squared times the condition: asserted at 1e-8."""
    s, z, r = _after_iterations("lion.off")
    core = s.core
    frozen = s._frozen()
    weight = s.weight.copy()
    bad = core.flipped(z)
    assert bad.any()                       # ARAP's map of lion folds: there is a round to do
    weight[bad] *= 2.0
    phase = _HeldPhase(core, frozen, s._system.factor, OverlapSettings(round_cg=3))
    phase.reweight(weight, z[phase.hold])
    energies = [core.energy(z, r, weight)]
    zk = z
    for steps in (1, 1, 3):
        zk = phase.solve(zk, r, steps)
        energies.append(core.energy(zk, r, weight))
    zk = phase.solve(zk, r, tolerance=1e-9)
    energies.append(core.energy(zk, r, weight))
    e = np.array(energies)
    assert (np.diff(e) <= 1e-12 * e[0]).all()
    assert e[-1] < e[0]
    # the direct minimiser with the held vertices where z has them
    exact = _held_minimiser(core, phase, z, r, weight)
    e_exact = core.energy(exact, r, weight)
    assert e_exact <= e[-1] <= e_exact + 1e-8 * abs(e_exact)


def _held_minimiser(core, phase, z, r, weight):
    """z with the free vertices of `phase` minimising E for r and weight, by a fresh direct
    factorization of L_w's free block (the held vertices where z has them)."""
    mi = phase.mi
    L = core.laplacian(weight).tocsr()
    rhs = core.divergence(r, weight) - L[:, phase.hold] @ z[phase.hold]
    exact = z.copy()
    exact[mi] = factor_positive_definite(L[mi][:, mi].tocsc()).solve(rhs[mi])
    return exact


def test_window_and_exact_solves_are_the_held_minimiser():
    """A window covering the island (more rings than the mesh is wide) is the held problem
    itself, assembled from the window's edges alone, and `solve_exact` factors the same
    matrix: both give the direct minimiser to rounding (1e-12 of the layout's size, two
    direct solves of one system); a 2-ring window moves only vertices within 2 rings of
    the flipped faces."""
    s, z, r = _after_iterations("lion.off")
    core = s.core
    frozen = s._frozen()
    weight = s.weight.copy()
    bad = core.flipped(z)
    weight[bad] *= 2.0
    phase = _HeldPhase(core, frozen, s._system.factor, OverlapSettings())
    phase.reweight(weight, z[phase.hold])
    exact = _held_minimiser(core, phase, z, r, weight)
    size = np.abs(exact - exact.mean()).max()
    whole = _Window(core, frozen, 10 ** 4).solve(z, r, weight, core.edge_weights(weight), bad)
    assert np.abs(whole - exact).max() <= 1e-12 * size
    assert np.abs(phase.solve_exact(z, r) - exact).max() <= 1e-12 * size
    window = _Window(core, frozen, 2)
    local = window.solve(z, r, weight, core.edge_weights(weight), bad)
    moved = np.flatnonzero(local != z)
    assert len(moved) and np.isin(moved, window.free_vertices(bad)).all()


@pytest.mark.parametrize("name", ["lion.off", "halftunnel.off",
                                  pytest.param("camelhead.off", marks=pytest.mark.slow)])
def test_inexact_rounds_end_flip_free_with_fewer_solves(name):
    """On real meshes whose ARAP maps fold, the inexact rounds end without a flipped face and
    with fewer conjugate-gradient steps (each one a back-substitution with the factor) than
    rounds solved to the tolerance each."""
    s, z, r = _after_iterations(name)
    assert s.flipped(z).any()
    out, rounds, cg = s.prevent_overlaps(z, r)
    assert rounds > 0 and not s.flipped(out).any()
    s0, z0, r0 = _after_iterations(name, round_cg=0)
    out0, rounds0, cg0 = s0.prevent_overlaps(z0, r0)
    assert not s0.flipped(out0).any()
    assert cg < cg0


def test_window_only_rounds_while_few_flips_fall():
    """A round skips the step on the island at most at `few` flips, and only while the
    previous round lowered their number."""
    assert _window_only([40], 50) and _window_only([90, 40], 50)
    assert not _window_only([60], 50) and not _window_only([30, 40], 50)
    assert not _window_only([40, 40], 50)


@pytest.mark.parametrize("name", ["lion.off", "halftunnel.off"])
def test_flip_free_round_accepted_as_it_is_or_solved_exactly(name):
    """With exact=False the rounds return their first flip-free layout (no exact solve);
    with exact=True the same rounds' layout is the held minimiser for the weights reached
    (factored directly: 1e-12 of the layout's size, the rounding of two direct solves).
    Both flip-free, and window-only rounds take fewer island steps than rounds."""
    results = {}
    for exact in (True, False):
        s, z, r = _after_iterations(name)
        s.window_only = (1.0, 0)                # every round whose flips fell: window only
        out, rounds, cg = s.prevent_overlaps(z, r, exact=exact)
        assert rounds > 0 and not s.flipped(out).any() and cg < rounds
        results[exact] = (s, out, r)
    for exact, (s, out, r) in results.items():
        phase = _HeldPhase(s.core, s._frozen(), None, OverlapSettings())
        held = _held_minimiser(s.core, phase, out, r, s.weight)
        gap = np.abs(out - held).max() / np.abs(held - held.mean()).max()
        assert (gap <= 1e-12) if exact else (gap > 1e-9)


def test_flips_left_by_inexact_rounds_fall_back_to_exact_rounds():
    """With too few rounds for the inexact ones to unflip lion, the prevention reruns the
    rounds solved to the tolerance from the same start: the layout returned is exactly that
    of the exact rounds alone, and the rounds of both runs are counted."""
    s, z, r = _after_iterations("lion.off")
    s.round_cg = 1
    out, rounds, cg = s.prevent_overlaps(z, r, max_rounds=2)
    s0, z0, r0 = _after_iterations("lion.off", round_cg=0)
    out0, rounds0, cg0 = s0.prevent_overlaps(z0, r0, max_rounds=2)
    assert s0.flipped(out0).any()                  # two rounds are too few for either
    np.testing.assert_array_equal(out, out0)
    np.testing.assert_array_equal(s.weight, s0.weight)
    assert rounds == 2 + rounds0 and cg > cg0


@pytest.mark.parametrize("name", ["lion.off", "halftunnel.off",
                                  pytest.param("camelhead.off", marks=pytest.mark.slow),
                                  pytest.param("face.obj", marks=pytest.mark.slow)])
def test_symmetric_dirichlet_no_worse_than_with_exact_rounds(name):
    """The whole solve (iterations, prevention, refinement): flip-free, and the symmetric
    Dirichlet mean within SD_SPREAD of the same solve with every round solved to the
    tolerance."""
    V, F = real_mesh(name)
    results = {}
    for round_cg in (None, 0):
        s = ARAPSolver(V, F)
        if round_cg is not None:
            s.round_cg = round_cg
        UV, info = s.solve()
        m = distortion(V, F, UV)
        assert info.flipped == 0 and m["flipped"] == 0
        results[round_cg] = m["symmetric_dirichlet_mean"]
    assert results[None] <= (1 + SD_SPREAD) * results[0]


def test_refinement_step_is_bounded_where_the_full_step_would_flip():
    """A grid with one interior vertex pushed most of the way to its neighbour (thin, not
    flipped triangles): the proxy step at t = 1 flips faces, the refinement's bounded step (smallest
    positive root of det J(t) = 0, Smith and Schaefer) never does, after every iterate,
    and the energy falls at every one (each step is a line-search decrease)."""
    V, F = grid(6, 6)
    g = MeshGeometry(V, F)
    z = V[:, 0] + 1j * V[:, 1]
    v = 3 * 7 + 3                                  # an interior vertex of the 7 x 7 grid
    z[v] += 0.8 / 6                                # 80 % of the way to its right neighbour
    J = jacobians(V, F, np.column_stack([z.real, z.imag]))
    assert (np.linalg.det(J) > 0).all()            # the start is flip-free
    proxy = laplacian_proxy(g)
    p = proxy(symmetric_dirichlet_gradient(g, z))
    full = z + p
    Jf = jacobians(V, F, np.column_stack([full.real, full.imag]))
    assert (np.linalg.det(Jf) <= 0).any()          # the unbounded step would flip
    dets = []

    def record(zk):
        Jk = jacobians(V, F, np.column_stack([zk.real, zk.imag]))
        dets.append(float(np.linalg.det(Jk).min()))

    _, info = refine_symmetric_dirichlet(g, z, proxy, iterations=20, callback=record)
    assert len(dets) == info.iterations or info.converged
    assert min(dets) > 0 and info.flipped == 0
    e = np.array(info.energies)
    assert (np.diff(e) < 0).all()
