"""LSCM (paper ch. 4.1): exactness on developable input, invariances, pins, real meshes."""
import numpy as np
import pytest

from constrained_unwrap.solvers.errors import MeshError
from constrained_unwrap.solvers.lscm import lscm
from constrained_unwrap.solvers.metrics import jacobians, singular_values, distortion
from constrained_unwrap.solve import solve_island

from meshgen import cylinder_patch, disc, grid, real_mesh


def _sigma(V, F, UV):
    """Singular values with the UV area scaled to the 3D area (as the metrics do)."""
    J = jacobians(V, F, UV)
    det = np.linalg.det(J)
    A = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    s = np.sqrt(A.sum() / (np.abs(det) * A).sum())
    return singular_values(J) * s


def test_flat_disc_is_reproduced_isometrically():
    V, F = disc(12)
    UV, info = lscm(V, F)
    sv = _sigma(V, F, UV)
    np.testing.assert_allclose(sv, 1.0, atol=1e-9)
    assert len(info.pins) == 2


def test_developable_cylinder_patch_is_conformal_and_isometric():
    V, F, P = cylinder_patch(jitter=0.4)
    UV, _ = lscm(V, F)
    sv = _sigma(V, F, UV)
    np.testing.assert_allclose(sv[:, 0], sv[:, 1], atol=1e-9)
    np.testing.assert_allclose(sv, 1.0, atol=1e-9)
    # and it is the unrolled patch up to a rigid motion: pairwise distances agree
    D = lambda X: np.linalg.norm(X[:, None] - X[None], axis=2)
    k = np.arange(0, len(P), 7)
    scale = np.sqrt(np.abs(np.linalg.det(jacobians(V, F, UV))).mean())
    np.testing.assert_allclose(D(UV[k]) / scale, D(P[k]), atol=1e-8)


def test_pins_are_boundary_vertices_and_exactly_placed():
    V, F, _ = cylinder_patch()
    UV, info = lscm(V, F)
    from constrained_unwrap.solvers.mesh import MeshGeometry
    assert set(info.pins) <= set(MeshGeometry(V, F).boundary_vertices)
    np.testing.assert_array_equal(UV[info.pins[0]], [0.0, 0.0])
    assert UV[info.pins[1], 1] == 0.0


def test_user_pins_are_kept_exactly():
    V, F, _ = cylinder_patch(jitter=0.4)
    b = np.array([0, 17, 150])
    bc = np.array([[0.1, 0.2], [0.9, 0.25], [0.5, 0.8]])
    UV, info = lscm(V, F, b, bc)
    np.testing.assert_array_equal(UV[b], bc)
    assert np.isfinite(UV).all()


def test_one_pin_gets_a_partner_and_a_warning():
    V, F, _ = cylinder_patch()
    UV, info = lscm(V, F, [5], [[0.3, 0.4]])
    np.testing.assert_array_equal(UV[5], [0.3, 0.4])
    assert len(info.pins) == 2 and info.warnings


def test_coincident_pins_are_an_error():
    V, F, _ = cylinder_patch()
    with pytest.raises(MeshError, match="same UV position"):
        lscm(V, F, [0, 9], [[0.5, 0.5], [0.5, 0.5]])


def test_invariant_under_reindexing_and_rigid_motion():
    V, F = real_mesh("lion.off")
    UV, _ = lscm(V, F)
    rng = np.random.default_rng(3)
    perm = rng.permutation(len(V))            # new index of old vertex i is inv[i]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(V))
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q *= np.sign(np.linalg.det(Q))            # proper rotation
    V2 = V[perm] @ Q.T + [3.0, -2.0, 7.0]
    F2 = inv[F][rng.permutation(len(F))]
    UV2, _ = lscm(V2, F2)
    scale = np.abs(UV).max()
    np.testing.assert_allclose(UV2[inv], UV, atol=1e-9 * scale)


def test_multiply_connected_island():
    V, F = real_mesh("halftunnel.off")
    UV, _ = lscm(V, F)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0
    assert not m["boundary_overlap"]
    # Without filling the two inner holes, free-boundary LSCM shrinks them almost to points
    # and the layout overlaps itself (Blender avoids this the same way, fill_holes=True); the
    # metric must say so rather than hide it (checked against brute force in test_metrics).
    UV_open, _ = lscm(V, F, fill_holes=False)
    m_open = distortion(V, F, UV_open)
    assert m_open["boundary_overlap"]
    assert m["conformal_max"] < m_open["conformal_max"]


@pytest.mark.parametrize("name, bound", [("camelhead.off", 1.08), ("face.obj", 1.035),
                                         ("lion.off", 1.075)])
def test_real_meshes_flip_free_and_nearly_conformal(name, bound):
    # Bounds: DESIGN.md measured conformal means 1.03-1.07 for LSCM/ABF on these meshes;
    # each bound is that figure plus < 0.01 slack.
    V, F = real_mesh(name)
    UV, info = solve_island("LSCM", V, F)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0
    assert not m["boundary_overlap"]
    assert m["conformal_mean"] < bound
    assert np.isfinite(UV).all()


def test_closed_mesh_names_the_fix():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    with pytest.raises(MeshError, match="mark seams"):
        solve_island("LSCM", V, F)
