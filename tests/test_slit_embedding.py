"""Flip-free layouts with a long interior straight line (solvers/slit_embedding.py and the
ARAP slit start; paper ch. 6.3's overlap prevention cannot unfold the triangles held by the
line's vertices).

A 98-edge interior line across camelhead (`straighten.interior_chain`) used to end with 210
(similar) and 1867 (exact) flipped triangles while the line reported "satisfied": its chain
runs as a U in the isometric layout (arc 1.17, chord 0.65), so straightening it in place
folds the triangles around it. The slit start lays the island out flip-free with the line
already straight (Floater's theorem), and the refinement keeps both.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.solve import solve_island
from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.solvers.arap import arap
from constrained_unwrap.solvers.errors import MeshError
from constrained_unwrap.solvers.mesh import MeshGeometry
from constrained_unwrap.solvers.metrics import distortion
from constrained_unwrap.solvers.slit_embedding import slit_embedding

from meshgen import grid, real_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from straighten import interior_chain  # noqa: E402

# the project's residual bound is 1e-6; the rows are solved directly, so the slit start and
# every refinement step keep them to rounding (measured 2.5e-14 and 4.8e-14)
RESIDUAL_TOL = 1e-9
# SD mean (metrics.distortion) of the constrained result over the unconstrained ARAP one:
# measured 1.9 (similar) and 2.1 (exact) after the 200 refinement iterations from the slit
# start (the same refinement converged to 1.07x after 557 iterations, so the bound leaves
# room for the iteration budget only)
SD_FACTOR = 2.5


def _det(geom, z):
    a, b = geom.complex_derivatives(z)
    return np.abs(a) ** 2 - np.abs(b) ** 2


def _arc(V, path):
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(V[path], axis=0), axis=1))]


@pytest.fixture(scope="module")
def camelhead():
    V, F = real_mesh("camelhead.off")
    UV, info = arap(V, F)
    return V, F, interior_chain(V, F), distortion(V, F, UV)["symmetric_dirichlet_mean"]


@pytest.mark.slow
def test_slit_embedding_is_flip_free_with_the_chain_on_its_positions(camelhead):
    V, F, chain, _ = camelhead
    geom = MeshGeometry(V, F)
    along = 3.0 * _arc(V, chain)
    z = slit_embedding(geom, chain, along)
    # the chain's positions are fixed values of the solve: exact up to the recentring
    x = z[chain] - z[chain[0]]
    assert np.abs(x.imag).max() == 0.0
    assert np.abs(x.real - along).max() <= 1e-13 * along[-1]
    det = _det(geom, z)
    assert det.min() > 0, int((det <= 0).sum())
    loop = geom.boundary_loops[0]
    centre = 0.5 * (z[chain[0]] + z[chain[-1]])
    radius = np.abs(z[loop] - centre)
    assert np.ptp(radius) <= 1e-12 * radius.max()


def test_mean_value_weights_reproduce_a_flat_mesh():
    """Floater's mean-value coordinates have linear precision: on a flat mesh every interior
    vertex is the weighted average of its neighbours (the map is the identity), to rounding
    of the weighted sum (a few units of 1e-16 per term)."""
    from constrained_unwrap.solvers.slit_embedding import _mean_value_weights
    V, F = grid(9, 7, jitter=0.3, seed=3)     # jitter below half a cell: no face flips
    geom = MeshGeometry(V, F)
    W = _mean_value_weights(geom)
    assert W.data.min() > 0
    inner = np.setdiff1d(np.arange(geom.n), geom.boundary_loops[0])
    P = V[:, :2]
    moved = (W @ P)[inner] / np.asarray(W.sum(axis=1))[inner]
    assert np.abs(moved - P[inner]).max() <= 1e-13


# The slit layout's thinnest triangle, det J (3D to UV) over the layout's mean area ratio
# (UV area / 3D area): the share of the mean scale its most compressed triangle keeps. Any
# positive weights make the layout flip-free; how crushed it is depends on the weights and on
# the extensions to the boundary. Measured on the interior chains (`interior_chain`, the
# benchmark's line) with uniform weights and hop-shortest extensions: 1.7e-5 (face.obj) and
# 6.3e-5 (lion), and an absolute det J of 1.5e-10 on the generated face-200k, too crushed
# for the continuation start (`arap.CONTINUATION_MIN_DET`); with mean-value weights and
# extensions by 3D length kept out of the wedge about the cut: 2.1e-3 and 2.8e-4. The bound
# lies between the two.
THINNEST_SHARE = 1e-4


@pytest.mark.parametrize("name", ["face.obj", "lion.off"])
def test_slit_layout_keeps_its_thinnest_triangle_off_the_line(name):
    V, F = real_mesh(name)
    chain = interior_chain(V, F)
    geom = MeshGeometry(V, F)
    z = slit_embedding(geom, chain, _arc(V, chain))
    det = _det(geom, z)
    e1, e2 = z[F[:, 1]] - z[F[:, 0]], z[F[:, 2]] - z[F[:, 0]]
    uv_area = 0.5 * np.abs((e1.conj() * e2).imag).sum()
    mean = uv_area / geom.double_areas.sum() * 2.0
    assert det.min() > THINNEST_SHARE * mean, (det.min(), mean)


def test_slit_embedding_refuses_a_chain_with_a_shortcut_edge():
    V, F = grid(8, 8)
    geom = MeshGeometry(V, F)
    # two edges of one interior triangle: its third edge joins the chain's ends
    f = next(f for f in F if not np.isin(f, geom.boundary_vertices).any())
    with pytest.raises(MeshError, match="not consecutive"):
        slit_embedding(geom, np.array([f[0], f[1], f[2]]), np.array([0.0, 1.0, 2.0]))


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["similar", "exact"])
def test_long_interior_line_ends_flip_free(camelhead, mode):
    V, F, chain, sd0 = camelhead
    assert len(chain) - 1 == 98
    UV, info = solve_island("ARAP", V, F, constraints=[C("line", "L", vertices=chain, mode=mode)])
    m = distortion(V, F, UV)
    assert info.flipped == 0 and m["flipped"] == 0
    (res,) = info.residuals
    assert res.satisfied and res.residual <= RESIDUAL_TOL, res.residual
    assert any("line straight" in w for w in info.warnings), info.warnings
    e = np.array(info.refine.energies)
    assert (np.diff(e) <= 1e-12 * e[0]).all()
    assert m["symmetric_dirichlet_mean"] <= SD_FACTOR * sd0, m["symmetric_dirichlet_mean"] / sd0
    if mode == "exact":
        # exact: each vertex at its 3D arc length along the line
        z = UV[chain, 0] + 1j * UV[chain, 1]
        d = np.abs(z - z[0])
        arc = _arc(V, chain)
        assert np.abs(d - arc).max() <= RESIDUAL_TOL * arc[-1]


@pytest.mark.slow
def test_flips_left_name_the_line_and_say_why(camelhead):
    """With two UV pins the slit start does not apply (a similarity cannot put the line and
    both pins in place): the flips stay, and the report names the line and the reason."""
    V, F, chain, _ = camelhead
    loop = MeshGeometry(V, F).boundary_loops[0]
    b = np.array([loop[0], loop[len(loop) // 2]])
    UV0, _ = arap(V, F)
    UV, info = solve_island("ARAP", V, F, b=b, bc=UV0[b], constraints=[C("line", "L", vertices=chain)])
    assert info.flipped > 0
    (note,) = [w for w in info.warnings if "still flipped" in w]
    assert f"{info.flipped} triangles" in note and "line 'L'" in note
    assert "without UV pins" in note
