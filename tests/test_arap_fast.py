"""The free ARAP path's cheaper arithmetic (solvers/arap_core.py, refine.py, rotation_field.py)
computes the same quantities as the plain formulas: each rewrite is checked against the
formula it replaces, to rounding."""
import numpy as np
import pytest

from constrained_unwrap.solvers.arap import ARAPSolver
from constrained_unwrap.solvers.arap_core import _BlockGather

from meshgen import real_mesh

# rounding of sums of a few dozen float64 terms, relative to the largest entry
ROUNDING = 1e-12


@pytest.fixture(scope="module")
def lion():
    V, F = real_mesh("lion.off")
    return ARAPSolver(V, F)


def test_assembled_blocks_equal_the_sliced_weighted_laplacian(lion):
    """Overlap prevention keeps L_w[free][:, free] and L_w[free][:, held] assembled with a
    fixed pattern (`_BlockGather`) and refills their values from the edge weights each
    round: they must equal the slices of the assembled Laplacian for any face weights."""
    core = lion.core
    rng = np.random.default_rng(3)
    n = core.n
    held = np.sort(rng.choice(n, size=40, replace=False))
    free = np.setdiff1d(np.arange(n), held)
    weight = rng.uniform(0.5, 64.0, size=core.m)
    L = core.laplacian(weight).tocsr()
    ew = core.edge_weights(weight)
    scale = np.abs(L.data).max()
    for rows, cols in ((free, free), (free, held)):
        block = _BlockGather(core.geom.edges, rows, cols, n).assembled(ew)
        assert abs(block - L[rows][:, cols]).max() <= ROUNDING * scale


def test_face_energies_from_the_jacobian_equal_the_edge_form(lion):
    """With the flat 3D faces as reference, ARAP's per-face energy is computed from the
    Jacobian's parts a, b (2 A (|a - r|^2 + |b|^2)); it must equal the cotangent-weighted
    edge differences sum_k c_k |dz_k - r E_k|^2 to rounding, for any layout and rotations."""
    from constrained_unwrap.solvers.arap_core import ARAPEnergy
    s = lion
    plain = ARAPEnergy(s.geom, s.E, s.geom.cotangents, s.core.orientation)
    rng = np.random.default_rng(5)
    z = rng.normal(size=s.geom.n) + 1j * rng.normal(size=s.geom.n)
    r = np.exp(1j * rng.uniform(-np.pi, np.pi, size=s.geom.m))
    for zz, rr in ((z, r), (s.global_phase(s.initial_rotations()), s.initial_rotations())):
        fast, ref = s.core.face_energies(zz, rr), plain.face_energies(zz, rr)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=ROUNDING * ref.max())


def test_divergence_from_its_kept_matrix_equals_the_scatter(lion):
    """The global phase's right-hand side B_w r comes from an assembled B_w kept for the
    last weights: it must equal the scatter of the rotated target edges
    sum_T w_T r_T sum_k c_k E_k (e_{k+2} - e_{k+1}) to rounding, also after the weights
    change (the kept matrix must not be reused for other weights)."""
    core = lion.core
    S, cE = core._scatter
    rng = np.random.default_rng(7)
    r = np.exp(1j * rng.uniform(-np.pi, np.pi, size=core.m))
    weight = np.ones(core.m)
    for _ in range(3):
        ref = S @ ((weight * r)[:, None] * cE).ravel()
        got = core.divergence(r, weight)
        assert np.abs(got - ref).max() <= ROUNDING * np.abs(ref).max()
        weight = weight.copy()
        weight[rng.choice(core.m, size=50, replace=False)] *= 2.0


# Blender's MINIMUM_STRETCH (SLIM) on face.obj, symmetric Dirichlet mean (README, ARAP
# benchmark); the bar for ours is SLIM + 10 %
SLIM_FACE_SD = 1.757


@pytest.mark.slow
def test_the_refinement_is_not_throttled_by_the_flip_barrier():
    """Each refinement step stops at half the largest flip-free step (`_MAX_STEP_FRACTION`),
    so no triangle ends a step next to det J = 0 and the descent converges: on face.obj
    the refinement meets its stopping rule (mean decrease below 5e-4 per iteration over 5
    iterations) before its 30 iterations, flip-free, with SD within SLIM + 10 %."""
    from constrained_unwrap.solvers.arap import arap
    from constrained_unwrap.solvers.metrics import distortion
    V, F = real_mesh("face.obj")
    UV, info = arap(V, F)
    m = distortion(V, F, UV)
    assert info.refine.converged and info.refine.iterations < 30
    e = np.array(info.refine.energies)
    assert (np.diff(e) <= 0).all()
    assert m["flipped"] == 0
    assert m["symmetric_dirichlet_mean"] <= 1.10 * SLIM_FACE_SD


def test_block_update_on_changed_edges_equals_the_gather(lion):
    """The windowed rounds update the assembled free block on the edges of the faces they
    stiffened (`_BlockGather.update`, an edge repeated where two faces share it): the
    block must equal the one gathered from the summed edge weights, to rounding."""
    core = lion.core
    rng = np.random.default_rng(5)
    n = core.n
    free = np.setdiff1d(np.arange(n), rng.choice(n, size=40, replace=False))
    gather = _BlockGather(core.geom.edges, free, free, n)
    weight = rng.uniform(0.5, 4.0, size=core.m)
    ew = core.edge_weights(weight)
    block = gather.assembled(ew)
    for _ in range(3):
        faces = np.unique(rng.choice(core.m, size=200))
        change = weight[faces] * rng.uniform(0.5, 3.0, size=len(faces))
        edges, terms = core.edge_weight_terms(faces, change)
        gather.update(block, edges, terms)
        weight[faces] += change
    expected = gather.assembled(core.edge_weights(weight))
    assert abs(block - expected).max() <= ROUNDING * np.abs(expected.data).max()


def test_renumbered_free_island_gives_the_callers_layout(monkeypatch):
    """A free island solved in the locality renumbering (`arap._renumbered`) returns the
    layout of the solve in the caller's numbering: the same problem with the same
    translation vertex and rotation-field root, so equal to rounding (the relabelling
    bound, 1e-9 of the layout's size), with the same rounds and refinement steps."""
    from constrained_unwrap.solvers import arap as arap_module
    V, F = real_mesh("lion.off")
    UV, info = arap_module.arap(V, F)
    monkeypatch.setattr(arap_module, "LOCALITY_VERTICES", 0)
    UV_r, info_r = arap_module.arap(V, F)
    size = np.abs(UV - UV.mean(axis=0)).max()
    assert np.abs(UV_r - UV).max() <= 1e-9 * size
    assert (info_r.flipped, info_r.reweight_rounds, info_r.refine.iterations) == \
        (info.flipped, info.reweight_rounds, info.refine.iterations)


def test_renumbered_island_errors_name_the_callers_faces(monkeypatch):
    """A mesh error of a renumbered island names the caller's faces: the island is solved
    again as given (`arap._renumbered`), so the message is the one without renumbering."""
    from constrained_unwrap.solvers import arap as arap_module
    from constrained_unwrap.solvers.errors import MeshError
    V, F = real_mesh("lion.off")
    V = V.copy()
    a, _, c = F[1234]
    V[c] = V[a]                 # face 1234 and its neighbour across (a, c) of zero area
    with pytest.raises(MeshError) as direct:
        arap_module.arap(V, F)
    monkeypatch.setattr(arap_module, "LOCALITY_VERTICES", 0)
    with pytest.raises(MeshError) as renumbered:
        arap_module.arap(V, F)
    assert "zero-area faces (first: face" in str(direct.value)
    assert str(renumbered.value) == str(direct.value)
