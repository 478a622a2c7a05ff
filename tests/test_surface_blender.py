"""The fitted surface in Blender (paper ch. 8.4): the NURBS surface object evaluates to our
surface, the preview mesh carries the deviation, the trim curves close (bpy, background).

Bound: Blender stores control points and evaluates in float32, so its surface differs from
ours by a few 2^-24 of the coordinates (5e-7 of the diagonal measured); the issue's bound is
1e-5 of the diagonal.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

from constrained_unwrap.bridge import surface_object as so  # noqa: E402
from constrained_unwrap.constraints.model import Constraint as C  # noqa: E402
from constrained_unwrap.solvers.bspline import BSplineSurface, clamped_knots  # noqa: E402
from constrained_unwrap.surface import fit_patch  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from meshgen import trimmed_patch  # noqa: E402


@pytest.fixture
def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene


@pytest.mark.parametrize("grid, degree", [((7, 5), 3), ((4, 6), 2), ((3, 3), 1), ((9, 8), 4)])
def test_blender_surface_is_ours_point_to_point(scene, grid, degree):
    rng = np.random.default_rng(degree)
    nu, nv = grid
    P = rng.normal(size=(nu, nv, 3)) * 0.2
    P[..., 0] += np.linspace(0, 3, nu)[:, None]
    P[..., 1] += np.linspace(0, 2, nv)[None, :]
    S = BSplineSurface(P, clamped_knots(nu, degree), clamped_knots(nv, degree), degree)
    ob = so.nurbs_surface("s", P, degree, resolution=3)
    sp = ob.data.splines[0]
    assert (sp.order_u, sp.order_v, sp.use_endpoint_u, sp.use_endpoint_v) == (
        degree + 1, degree + 1, True, True)
    B = so.evaluated_points(ob)
    st = so.evaluated_parameters(ob)
    assert len(B) == len(st) == 9 * nu * nv
    ours = S.evaluate(st[:, 0], st[:, 1])
    assert np.abs(ours - B).max() <= 1e-5 * np.linalg.norm(np.ptp(ours, axis=0))


def test_patch_objects(scene):
    V, F, _, sides = trimmed_patch(24, 16)
    pf = fit_patch(V, F, C("rectangle", "R", sides=sides))
    obs = so.add_surface_objects("patch", pf)
    me = obs["preview"].data
    assert len(me.vertices) == len(V) and len(me.polygons) == len(F)
    dev = np.zeros(len(V), dtype=np.float32)
    me.attributes[so.DEVIATION_ATTRIBUTE].data.foreach_get("value", dev)
    assert np.allclose(dev, pf.fit.deviation, rtol=1e-6, atol=1e-7 * pf.fit.diagonal)
    nodes = me.materials[0].node_tree.nodes
    assert any(n.type == "VALTORGB" for n in nodes)
    assert any(n.type == "ATTRIBUTE" and n.attribute_name == "deviation" for n in nodes)
    for key, dim in (("trim_2d", "2D"), ("trim_3d", "3D")):
        cu = obs[key].data
        assert cu.dimensions == dim and cu.splines[0].use_cyclic_u
        assert len(cu.splines[0].points) == len(pf.trim)
    ob = obs["surface"]
    B = so.evaluated_points(ob)
    st = so.evaluated_parameters(ob)
    ours = pf.fit.surface.evaluate(st[:, 0], st[:, 1])
    assert np.abs(ours - B).max() <= 1e-5 * pf.fit.diagonal
