"""Gridify and Rectify operators end to end (bpy module, background), and bad input leaving
mesh and UVs byte-identical."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402,F401
from constrained_unwrap.constraints.presets import grid_lines  # noqa: E402
from gridify_meshes import collapsed_grid, halftunnel_quads, ring_patch  # noqa: E402
from meshgen import disc, stored_uv  # noqa: E402
from test_constraint_storage import object_mode, select_faces  # noqa: E402
from test_operator import edit, make_object, report  # noqa: E402,F401

# Stored UVs are float32 (2^-24 relative rounding, in [0,1] after packing or in place on the
# previous layout's scale): a fitted line through such points is off by a few of those, so a
# line's straightness (distance / UV length L) is held to F32_DIST / L, as in
# test_constraint_operators.
F32_DIST = 8 * 2.0 ** -24


def mesh_state(ob):
    """Bytes of positions, topology, UVs and selection (Object Mode)."""
    me = ob.data
    object_mode()
    out = {}
    for name, coll, attr, n, dt in (("co", me.vertices, "co", 3, np.float32),
                                    ("loops", me.loops, "vertex_index", 1, np.int32),
                                    ("psel", me.polygons, "select", 1, bool),
                                    ("vsel", me.vertices, "select", 1, bool)):
        buf = np.zeros(len(coll) * n, dt)
        coll.foreach_get(attr, buf)
        out[name] = buf.tobytes()
    out["uv"] = stored_uv(ob).tobytes()
    return out


def vertex_uv(ob):
    """(nv,2) float64 UV of each vertex of the selected faces' corners (one island)."""
    me = ob.data
    object_mode()
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    uv = np.full((len(me.vertices), 2), np.nan)
    uv[cv] = stored_uv(ob)
    return uv


def polygon_lists(ob):
    me = ob.data
    return (np.array([p.loop_total for p in me.polygons]),
            np.array([v for p in me.polygons for v in p.vertices]))


def worst_line(ob, mask, uv_before):
    """Worst line straightness and axis error over F32_DIST / UV length (<= 1 passes), and
    the number of lines (the lines as the operator built them from the UVs before)."""
    fs, cv = polygon_lists(ob)
    lines, _ = grid_lines(fs, cv, mask, uv_before)
    uv = vertex_uv(ob)
    worst = 0.0
    for c in lines:
        P = uv[c.vertices]
        X = P - P.mean(axis=0)
        _, _, Vt = np.linalg.svd(X)
        length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
        axis_off = abs(Vt[0][1] if c.direction == "U" else Vt[0][0])
        worst = max(worst, np.abs(X @ Vt[1]).max() / length * length / F32_DIST,
                    axis_off * length / F32_DIST)
    return worst, len(lines)


def test_registered_in_the_constraints_menu(scene):
    from constrained_unwrap.operators import gridify
    assert gridify.MENU_IDS == ("uv.cu_gridify", "uv.cu_rectify", "uv.cu_unfold_axis")
    for name in ("cu_gridify", "cu_rectify", "cu_unfold_axis"):
        assert getattr(bpy.ops.uv, name).poll() is False          # Object Mode: refused
    for op in gridify.classes:
        assert op.bl_options == {'REGISTER', 'UNDO'}


def test_gridify_operator_straightens_every_loop(scene):
    ob = make_object(*collapsed_grid(), name="grid")
    uv_before = stored_uv(ob)
    edit(ob)
    assert bpy.ops.uv.cu_gridify() == {'FINISHED'}
    assert report().startswith("ok: Gridify: 1 island"), report()
    worst, n = worst_line(ob, np.ones(len(ob.data.polygons), bool), uv_before)
    # every line within F32_DIST of straight and of its axis, over its UV length
    assert n == 26 and worst <= 1.0, worst


def test_gridify_operator_on_a_real_mesh_selection(scene):
    V, fs, cv = halftunnel_quads()
    start = np.cumsum(fs) - fs
    ob = make_object(V, [cv[a:a + n].tolist() for a, n in zip(start, fs)], name="tunnel")
    mask = ring_patch(fs, cv, 259, 5)
    select_faces(ob, np.flatnonzero(mask).tolist())
    unselected = stored_uv(ob)[~np.repeat(mask, fs)]
    edit(ob, select_all=None)
    assert bpy.ops.uv.cu_gridify() == {'FINISHED'}
    assert report().startswith("ok:"), report()
    # only the selected faces' corners change
    assert stored_uv(ob)[~np.repeat(mask, fs)].tobytes() == unselected.tobytes()


def test_gridify_without_quads_changes_nothing(scene):
    P, F = disc(4)
    ob = make_object(P, F.tolist(), name="tris")
    edit(ob)
    before = mesh_state(ob)
    edit(ob, select_all=None)
    with pytest.raises(RuntimeError, match="no quads"):
        bpy.ops.uv.cu_gridify()
    assert bpy.context.mode == 'EDIT_MESH'
    assert mesh_state(ob) == before
    # quads in the mesh, only triangles selected
    P, polys = collapsed_grid()
    ob = make_object(P, polys, name="some")
    tris = [k for k, p in enumerate(polys) if len(p) == 3]
    select_faces(ob, tris)
    before = mesh_state(ob)
    edit(ob, select_all=None)
    with pytest.raises(RuntimeError, match="no quads"):
        bpy.ops.uv.cu_gridify()
    assert mesh_state(ob) == before


def test_rectify_operator_and_its_bad_input(scene):
    P, polys = collapsed_grid(8, 5)
    ob = make_object(P, polys, name="sheet")
    edit(ob)
    assert bpy.ops.uv.cu_rectify() == {'FINISHED'}
    r = {x.name: (x.type, x.residual, x.satisfied)
         for x in bpy.context.scene.constrained_unwrap.last_residuals}
    assert r["Rectify"][0] == "rectangle" and r["Rectify"][2] and r["Rectify"][1] <= 1e-6
    # three selected vertices as corners: a named error, nothing changed
    from constrained_unwrap import compat
    object_mode()
    me = ob.data
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    compat.write_uv_vertex_selection(me, me.uv_layers.active, np.isin(cv, (0, 1, 2)))
    before = mesh_state(ob)
    edit(ob, select_all=None)
    with pytest.raises(RuntimeError, match="exactly four"):
        bpy.ops.uv.cu_rectify(corners='SELECTED')
    assert mesh_state(ob) == before
    # a round disc has no four corners
    Pd, Fd = disc(6)
    disc_ob = make_object(Pd, Fd.tolist(), name="disc")
    edit(disc_ob)
    before = mesh_state(disc_ob)
    edit(disc_ob, select_all=None)
    with pytest.raises(RuntimeError, match="fewer than four corners"):
        bpy.ops.uv.cu_rectify()
    assert mesh_state(disc_ob) == before


def test_unfold_axis_operator_keeps_v_bytes(scene):
    P, polys = collapsed_grid(8, 5)
    ob = make_object(P, polys, name="sheet")
    edit(ob)
    bpy.ops.uv.cu_gridify()                     # a sensible layout to start from
    before = stored_uv(ob)
    edit(ob)
    assert bpy.ops.uv.cu_unfold_axis(axis='V') == {'FINISHED'}
    assert report().startswith("ok: Unfold keeping V: 1 island"), report()
    after = stored_uv(ob)
    assert after[:, 1].tobytes() == before[:, 1].tobytes()
    assert np.isfinite(after).all()
    # nothing selected: a named error, nothing written
    edit(ob, select_all=False)
    with pytest.raises(RuntimeError, match="no faces selected"):
        bpy.ops.uv.cu_unfold_axis(axis='U')
    assert stored_uv(ob).tobytes() == after.tobytes()
