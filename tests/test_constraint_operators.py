"""Constraint operators end to end on generated meshes (bpy module, background)."""
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402
from constrained_unwrap.bridge import constraint_storage as storage  # noqa: E402
from test_constraint_storage import (NX, NY, object_mode, row_vertices,  # noqa: E402
                                     select_faces, select_path)
from meshgen import stored_uv  # noqa: E402
from test_operator import edit, grid, make_object, report  # noqa: E402,F401

# UVs are stored as float32 (2^-24 relative rounding) and packed into [0,1]: each stored
# coordinate is off by at most 2^-24 from the solver's float64 value. A distance to a fitted
# line built from such points is off by a few of those; divided by the chain's UV length L it
# gives the tolerance F32_DIST / L below (the solver itself reaches ~1e-12).
F32 = 2.0 ** -24
F32_DIST = 8 * F32
# The report's residuals are measured on those stored UVs (constraints.verify): for the chains
# here (UV length >= 0.1) F32_DIST / L < 1.4e-6; the product's own bound is 1e-6 plus that
# allowance. STORED is 1e-6; angles: 1e-6 rad of direction error is 6e-5 degrees (STORED_DEG).
STORED = 1e-6
STORED_DEG = 1e-4


def column_vertices(i, j0=0, j1=NY):
    return [j * (NX + 1) + i for j in range(j0, j1 + 1)]


def dome(bend=0.15):
    """The 8x6 grid curved in both directions (not developable: rows bend when unwrapped)."""
    P, polys = grid(NX, NY, bend=bend)
    P = P.copy()
    P[:, 2] += bend * (P[:, 1] - NY / 2) ** 2
    return P, polys


def vertex_uv(ob, verts):
    """(k,2) float64 stored UV of each vertex (one island, no seams: all its corners agree)."""
    uv = stored_uv(ob).astype(np.float64)
    cv = np.zeros(len(ob.data.loops), np.int32)
    object_mode()
    ob.data.loops.foreach_get("vertex_index", cv)
    first = {}
    for c, v in enumerate(cv):
        first.setdefault(v, c)
    return uv[[first[v] for v in verts]]


def straightness(P):
    """max distance to the total-least-squares line / chain length, and the line direction."""
    X = P - P.mean(axis=0)
    _, _, Vt = np.linalg.svd(X)
    length = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    return np.abs(X @ Vt[1]).max() / length, Vt[0], length


def residuals():
    return {r.name: (r.type, r.residual, r.satisfied)
            for r in bpy.context.scene.constrained_unwrap.last_residuals}


def test_menus_and_registration(scene):
    from constrained_unwrap.operators.constraints import menu_func
    for name in ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs"):
        assert menu_func in getattr(bpy.types, name)._dyn_ui_initialize()
    for op in ("cu_mark_straight", "cu_mark_circle", "cu_mark_keep_shape", "cu_mark_keep_region",
               "cu_relate", "cu_mark_rectangle", "cu_select_members", "cu_remove",
               "cu_clear_all"):
        assert getattr(bpy.ops.uv, op).poll() is False      # Object Mode: refused
    assert hasattr(bpy.types, "IMAGE_PT_cu_constraints") and hasattr(bpy.types, "CU_UL_constraints")


def test_mark_straight_then_unwrap(scene):
    ob = make_object(*dome())
    row = row_vertices(3)
    select_path(ob, row)
    assert bpy.ops.uv.cu_mark_straight() == {'FINISHED'}
    # the overlay, right after marking in Edit Mode, would draw exactly the row's edges
    from constrained_unwrap import overlay
    overlay._cache.clear()
    (_, _, segments, _, _), = overlay._geometry(ob)
    assert len(segments) == len(row) - 1
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    m = re.search(r"1 constraint, worst residual (\S+) \(Straight\)$", report())
    assert m, report()
    kind, value, ok = residuals()["Straight"]
    assert kind == "line" and ok and value <= STORED and float(m.group(1)) == pytest.approx(value, abs=1e-10)
    s, _, length = straightness(vertex_uv(ob, row))
    assert s <= F32_DIST / length, (s, F32_DIST / length)
    # the unconstrained unwrap of the same bent sheet does bend that row (the test can fail)
    edit(ob)
    bpy.ops.uv.cu_clear_all()
    bpy.ops.uv.constrained_unwrap()
    assert straightness(vertex_uv(ob, row))[0] > 1e3 * F32_DIST / length


def test_mark_straight_locked_to_v_stays_vertical(scene):
    ob = make_object(*dome())
    row = row_vertices(3)
    select_path(ob, row)
    bpy.ops.uv.cu_mark_straight(direction='V')
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    s, d, length = straightness(vertex_uv(ob, row))
    assert s <= F32_DIST / length
    assert abs(d[0]) <= F32_DIST / length       # direction (0, ±1) after packing


def test_relate_perpendicular(scene):
    ob = make_object(*dome())
    row, col = row_vertices(1, 0, 4), column_vertices(6, 2, 6)   # share no vertex
    select_path(ob, row)
    bpy.ops.uv.cu_mark_straight(constraint_name="Row")
    select_path(ob, col)
    bpy.ops.uv.cu_mark_straight(constraint_name="Column")
    edit(ob)
    assert bpy.ops.uv.cu_relate(a="Row", b="Column", relation='PERPENDICULAR') == {'FINISHED'}
    item = ob.data.constrained_unwrap.constraints[2]
    assert (item.type, item.degrees, item.name) == ("angle", 90.0, "Perpendicular Row/Column")
    with pytest.raises(RuntimeError, match="two different"):
        bpy.ops.uv.cu_relate(a="Row", b="Row")
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    kind, value, ok = residuals()["Perpendicular Row/Column"]
    assert kind == "angle" and ok and value <= STORED_DEG
    (_, da, la), (_, db, lb) = (straightness(vertex_uv(ob, p)) for p in (row, col))
    angle = np.degrees(np.arccos(min(1.0, abs(da @ db))))
    # direction error of a fitted line ~ F32_DIST / L radians
    assert abs(angle - 90.0) <= np.degrees(F32_DIST / la + F32_DIST / lb)


def test_keep_region(scene):
    ob = make_object(*dome())
    faces = [j * NX + i for j in range(1, 4) for i in range(4, 7)]
    select_faces(ob, faces)
    assert bpy.ops.uv.cu_mark_keep_region() == {'FINISHED'}
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    kind, value, ok = residuals()["Keep Region"]
    assert kind == "keep_region" and ok and value <= STORED


def test_select_members_selects_exactly_the_members(scene):
    ob = make_object(*grid(NX, NY))
    row = row_vertices(3)
    select_path(ob, row)
    bpy.ops.uv.cu_mark_straight()
    edit(ob)                                       # everything selected
    assert bpy.ops.uv.cu_select_members() == {'FINISHED'}
    object_mode()
    me = ob.data
    sel = np.zeros(len(me.edges), bool)
    me.edges.foreach_get("select", sel)
    member = storage.read_mask(me, me.constrained_unwrap.constraints[0].attribute, "EDGE")
    assert sel.tobytes() == member.tobytes() and sel.sum() == NX
    vsel = np.zeros(len(me.vertices), bool)
    me.vertices.foreach_get("select", vsel)
    assert sorted(np.flatnonzero(vsel)) == row


def test_remove_and_clear_all(scene):
    ob = make_object(*grid(NX, NY))
    select_path(ob, row_vertices(1, 0, 4))
    bpy.ops.uv.cu_mark_straight(constraint_name="A")
    select_path(ob, column_vertices(6, 2, 6))
    bpy.ops.uv.cu_mark_straight(constraint_name="B")
    edit(ob)
    bpy.ops.uv.cu_relate(a="A", b="B", relation='PARALLEL')
    select_faces(ob, [0])
    bpy.ops.uv.cu_mark_keep_region()
    me = ob.data
    names = [it.attribute for it in me.constrained_unwrap.constraints]
    # removing line A removes the angle built on it too
    assert bpy.ops.uv.cu_remove(index=0) == {'FINISHED'}
    assert [it.name for it in me.constrained_unwrap.constraints] == ["B", "Keep Region"]
    object_mode()
    assert me.attributes.get(names[0]) is None and me.attributes.get(names[1]) is not None
    edit(ob)
    assert bpy.ops.uv.cu_clear_all() == {'FINISHED'}
    object_mode()
    assert len(me.constrained_unwrap.constraints) == 0
    assert not [a.name for a in me.attributes if a.name.startswith(storage.ATTRIBUTE_PREFIX)]


def test_bad_chains_refused_at_mark_time(scene):
    ob = make_object(*grid(NX, NY))
    # a T: branch
    select_path(ob, row_vertices(3))
    import bmesh
    bm = bmesh.from_edit_mesh(ob.data)
    for e in bm.edges:
        if {v.index for v in e.verts} == {row_vertices(3)[4], row_vertices(4)[4]}:
            e.select_set(True)
    bmesh.update_edit_mesh(ob.data)
    with pytest.raises(RuntimeError, match="'T' branches at vertex"):
        bpy.ops.uv.cu_mark_straight(constraint_name="T")
    # a closed loop marked straight, an open chain marked circle
    loop = [10, 11, 12, 21, 30, 29, 28, 19, 10]
    select_path(ob, loop)
    with pytest.raises(RuntimeError, match="'Ring' is a closed loop"):
        bpy.ops.uv.cu_mark_straight(constraint_name="Ring")
    select_path(ob, row_vertices(3))
    with pytest.raises(RuntimeError, match="'Arc' is an open chain"):
        bpy.ops.uv.cu_mark_circle(constraint_name="Arc")
    object_mode()
    assert len(ob.data.constrained_unwrap.constraints) == 0
    assert not [a.name for a in ob.data.attributes if a.name.startswith("cu_")]


def test_circle_and_keep_shape(scene):
    ob = make_object(*dome())
    loop = [10, 11, 12, 21, 30, 29, 28, 19, 10]
    select_path(ob, loop)
    assert bpy.ops.uv.cu_mark_circle() == {'FINISHED'}
    select_path(ob, column_vertices(6, 1, 5))
    assert bpy.ops.uv.cu_mark_keep_shape() == {'FINISHED'}
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    res = residuals()
    assert res["Circle"][0] == "circle" and res["Circle"][1] <= STORED
    assert res["Keep Shape"][0] == "keep_shape" and res["Keep Shape"][1] <= STORED


def test_mark_rectangle_from_the_boundary_loop(scene):
    ob = make_object(*grid(4, 3, bend=0.0))
    edit(ob)
    bpy.ops.uv.unwrap()                           # UVs that tell bottom from top
    bound = [0, 1, 2, 3, 4, 9, 14, 19, 18, 17, 16, 15, 10, 5, 0]
    select_path(ob, bound)
    assert bpy.ops.uv.cu_mark_rectangle(axis_aligned=True) == {'FINISHED'}
    object_mode()
    (rect,), _ = storage.read_constraints(ob.data)
    # Blender's unwrap of this flat grid keeps its orientation up to a rotation: find which
    # side came out lowest in V and check the labels go round counter-clockwise from it.
    sides = [list(s) for s in rect.sides]
    expected_sets = [[0, 1, 2, 3, 4], [4, 9, 14, 19], [19, 18, 17, 16, 15], [15, 10, 5, 0]]
    assert sorted(map(sorted, sides)) == sorted(map(sorted, expected_sets))
    for k in range(4):
        assert sides[k][-1] == sides[(k + 1) % 4][0]
    uv = storage.vertex_uvs(ob.data)
    assert np.argmin([uv[s, 1].mean() for s in sides]) == 0
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    assert residuals()["Rectangle"][1] <= STORED


def test_failing_unwrap_leaves_uvs_and_names_the_constraint(scene):
    ob = make_object(*grid(NX, NY))
    select_path(ob, row_vertices(3))
    bpy.ops.uv.cu_mark_straight(constraint_name="Horizon")
    object_mode()
    me = ob.data
    attr = me.constrained_unwrap.constraints[0].attribute
    mask = storage.read_mask(me, attr, "EDGE")
    ev = np.sort(storage.edge_vertices(me), axis=1)
    a, b = row_vertices(3)[4], row_vertices(4)[4]
    mask[np.flatnonzero((ev[:, 0] == a) & (ev[:, 1] == b))] = True    # a branch
    storage.write_mask(me, attr, "EDGE", mask)
    before = stored_uv(ob)
    edit(ob)
    with pytest.raises(RuntimeError, match="'Horizon' branches"):
        bpy.ops.uv.constrained_unwrap()
    assert stored_uv(ob).tobytes() == before.tobytes()


def test_overlay_registers_in_background(scene):
    from constrained_unwrap import overlay
    assert bpy.app.background
    assert overlay._invalidate in bpy.app.handlers.depsgraph_update_post
    assert len(overlay._handles) == 2
    assert overlay.draw_uv_editor() is None and overlay.draw_viewport() is None
    constrained_unwrap.unregister()
    assert overlay._invalidate not in bpy.app.handlers.depsgraph_update_post
    assert overlay._handles == []
    constrained_unwrap.register()             # for the fixture's teardown
