"""Enforce Constraints on an existing layout and ARAP handles (paper ch. 7).

Solver-level tests first (numpy only), then the Blender side: the operator, Python and the
batch agree; cancel restores byte-identical UVs; the modal drag equals the one-shot path.

Tolerances. Curve flow and Procrustes are closed-form up to rounding, so chain edge lengths
hold to 1e-12 relative and straightness / roundness to 1e-9 in float64 (the flow rebuilds the
curve from angles and lengths; a few ulps per edge accumulate along ~30 edges). UVs stored by
Blender are float32: a value v carries up to 2^-24 |v| rounding, so straightness read back
from a layout of size ~1 holds to ~1e-6 relative to chains longer than 0.1 (F32_STRAIGHT).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.constraints.residuals import roundness, straightness
from constrained_unwrap.solve import enforce_constraints, handle_deformer
from constrained_unwrap.solvers.deform import HandleDeformer, deform, similarity_targets
from constrained_unwrap.solvers.errors import ConstraintError

from meshgen import grid, lion_layout, stored_uv

F64_SHAPE = 1e-9
F32_STRAIGHT = 1e-6
# Two runs of the same solve agree to rounding, not always bit for bit: numpy's reductions
# (the energies that stop the iterations) may take other SIMD paths for other memory
# alignments, which can shift the stop by a round (~1e-15 here). Same path: 1e-12 in float64,
# and at most one float32 ulp of a UV in [0, 2) once stored (2^-23).
SAME_F64 = 1e-12
SAME_F32 = 2.0 ** -23


def same_f32(a, b) -> bool:
    return bool(np.abs(a.astype(np.float64) - b.astype(np.float64)).max() <= SAME_F32)


def wavy(n=16):
    """A jittered planar grid with a smooth, fold-free warp as its 'existing layout'."""
    V, F = grid(n, n, jitter=0.3, seed=4)
    x, y = V[:, 0], V[:, 1]
    UV = np.column_stack([x + 0.04 * np.sin(6 * y), y + 0.04 * np.sin(5 * x)])
    return V, F, UV


def z(UV, idx):
    return UV[idx, 0] + 1j * UV[idx, 1]


def edge_lengths(P, closed):
    Q = np.roll(P, -1, axis=0) if closed else P[1:]
    A = P if closed else P[:-1]
    return np.linalg.norm(Q - A, axis=1)


@pytest.fixture(scope="module")
def lion():
    return lion_layout()


# ------------------------------------------------------------------------ mode exact
@pytest.mark.slow
@pytest.mark.parametrize("steps", [1, 3])
def test_exact_line_and_circle_take_their_3d_lengths_times_scale(lion, steps):
    V, F, UV, chain, loop = lion
    # each curve at the layout's own scale along it (LSCM shrinks the rim), so the exact
    # targets are a modest change
    def ratio(path, closed):
        return float(edge_lengths(UV[path], closed).sum() / edge_lengths(V[path], closed).sum())
    s = {"seam": ratio(chain, False), "rim": ratio(loop, True)}
    cons = [Constraint("line", "seam", vertices=chain, mode="exact", scale=s["seam"]),
            Constraint("circle", "rim", vertices=loop, mode="exact", scale=s["rim"])]
    out, info = enforce_constraints(V, F, UV, cons, steps=steps)
    for name, path, closed in [("seam", chain, False), ("rim", loop, True)]:
        np.testing.assert_allclose(edge_lengths(out[path], closed),
                                   s[name] * edge_lengths(V[path], closed), rtol=1e-12)
    assert straightness(z(out, chain)) <= F64_SHAPE
    assert roundness(z(out, loop)) <= F64_SHAPE
    res = {r.name: r for r in info.residuals}
    # exact residuals include the length error |L_uv / (scale L_3d) - 1|
    assert "scale" in res["seam"].note and res["seam"].residual <= 1e-6
    assert res["rim"].residual <= 1e-6
    assert info.new_flips == 0


def test_similar_line_keeps_its_uv_lengths(lion):
    V, F, UV, chain, _ = lion
    out, _ = enforce_constraints(V, F, UV, [Constraint("line", "seam", vertices=chain)])
    np.testing.assert_allclose(edge_lengths(out[chain], False),
                               edge_lengths(UV[chain], False), rtol=1e-12)


def test_exact_shape_scales_with_its_factor():
    V, F, UV = wavy(10)
    row = np.arange(11) + 11 * 5
    for scale in (0.5, 2.0):
        out, _ = enforce_constraints(V, F, UV, [Constraint("keep_shape", "k", vertices=row,
                                                           mode="exact", scale=scale)])
        # the grid is planar: the kept shape is its 3D polyline times scale, rigidly placed
        np.testing.assert_allclose(edge_lengths(out[row], False),
                                   scale * edge_lengths(V[row], False), rtol=1e-9)


# ------------------------------------------------------------------------ bad input
def test_every_vertex_constrained_or_a_handle_is_a_clear_error():
    V, F, UV = wavy(4)
    with pytest.raises(ConstraintError, match="every vertex of the island is constrained"):
        enforce_constraints(V, F, UV, [Constraint("keep_region", "all",
                                                  faces=np.arange(len(F)))])
    with pytest.raises(ConstraintError, match="every vertex of the island is a handle"):
        HandleDeformer(V, F, UV, np.arange(len(V)))
    with pytest.raises(ConstraintError, match="no handle"):
        HandleDeformer(V, F, UV, [])


def test_line_between_pins_it_cannot_reach_isometrically():
    V, F, UV = wavy(10)
    row = np.arange(11) + 11 * 5
    # pins at the chain's current ends: straightening keeps its length, so its end-to-end
    # distance must grow, which the pins forbid
    pins = [Constraint("pin", "a", vertex=int(row[0]), uv=tuple(UV[row[0]])),
            Constraint("pin", "b", vertex=int(row[-1]), uv=tuple(UV[row[-1]]))]
    before = UV.copy()
    with pytest.raises(ConstraintError, match="cannot be reached keeping its edge lengths"):
        enforce_constraints(V, F, UV, [Constraint("line", "l", vertices=row), *pins])
    np.testing.assert_array_equal(UV, before)


# ------------------------------------------------------------------------ handles (math)
def test_handles_follow_the_transform_and_constraints_stay_enforced():
    V, F, UV = wavy(12)
    row = np.arange(13) + 13 * 3                       # a line, away from the handles
    handles = np.arange(13) + 13 * 11                  # the second row from the top
    line = Constraint("line", "l", vertices=row)
    h = handle_deformer(V, F, UV, handles, [line])
    T = similarity_targets(UV[handles], h.pivot, (0.05, -0.02), 0.2)
    for k in range(1, 6):                              # a drag in 5 frames
        out = h.update(np.array([0.05, -0.02]) * k / 5, 0.2 * k / 5)
        np.testing.assert_allclose(out[handles], similarity_targets(
            UV[handles], h.pivot, np.array([0.05, -0.02]) * k / 5, 0.2 * k / 5), atol=1e-14)
        assert straightness(z(out, row)) <= F64_SHAPE
    np.testing.assert_allclose(out[handles], T, atol=1e-14)
    final, info = h.finish((0.05, -0.02), 0.2)
    # finish IS the one-shot path with the same targets
    ref, _ = deform(UV, F, h.b, h.targets((0.05, -0.02), 0.2), V)
    np.testing.assert_allclose(final, ref, rtol=0, atol=SAME_F64)
    assert {r.name: r.residual for r in info.residuals}["l"] <= 1e-6
    assert info.new_flips == 0


def test_a_constraint_under_the_handles_moves_with_them():
    V, F, UV = wavy(12)
    row = np.arange(13) + 13 * 10
    h = handle_deformer(V, F, UV, row[5:8], [Constraint("line", "l", vertices=row)])
    assert h.carried == ["l"] and h.moving[np.searchsorted(h.b, row)].all()
    out, _ = h.finish((0.02, 0.03), 0.3, (1.1, 1.1))
    # a similarity of a straight line is straight; its edge lengths scale by 1.1
    assert straightness(z(out, row)) <= F64_SHAPE
    straight = h.base[np.searchsorted(h.b, row)]
    np.testing.assert_allclose(edge_lengths(out[row], False),
                               1.1 * edge_lengths(straight, False), rtol=1e-12)


def test_update_offsets_moves_only_the_handles():
    V, F, UV = wavy(8)
    h = handle_deformer(V, F, UV, [80], [Constraint("pin", "p", vertex=0, uv=(0.0, 0.0))])
    out = h.update_offsets([0.1, 0.0])
    np.testing.assert_allclose(out[80], UV[80] + [0.1, 0.0], atol=1e-15)
    np.testing.assert_array_equal(out[0], [0.0, 0.0])


# ------------------------------------------------------------------------ transform input
def test_transform_state_reads_keys_mouse_and_typed_values():
    pytest.importorskip("bpy")
    from constrained_unwrap.operators.handles import TransformState
    st = TransformState(pivot=(0.5, 0.5), mouse=(0.6, 0.5))
    assert st.event("MOUSEMOVE", "NOTHING", (0.7, 0.6)) == "UPDATE"
    np.testing.assert_allclose(st.transform()[0], [0.1, 0.1])
    st.event("X", "PRESS")
    np.testing.assert_allclose(st.transform()[0], [0.1, 0.0])
    for key in ("MINUS", "ZERO", "PERIOD", "TWO", "FIVE"):
        st.event(key, "PRESS")
    np.testing.assert_allclose(st.transform()[0], [-0.25, 0.0])
    assert "Move" in st.header() and "[-0.25]" in st.header()
    st.event("R", "PRESS")                     # new mode from the current mouse
    assert st.transform()[1] == 0.0 and st.typed == ""
    st.event("MOUSEMOVE", "NOTHING", (0.5, 0.7))
    # (0.7,0.6) -> (0.5,0.7) about (0.5,0.5): from 26.57 deg to 90 deg
    assert math.degrees(st.transform()[1]) == pytest.approx(90 - math.degrees(math.atan(0.5)))
    st.event("S", "PRESS")
    st.event("Y", "PRESS")
    st.event("MOUSEMOVE", "NOTHING", (0.5, 0.9))
    np.testing.assert_allclose(st.transform()[2], [1.0, 2.0])
    assert st.event("ESC", "PRESS") == "CANCEL" and st.event("RET", "PRESS") == "CONFIRM"
    assert st.event("LEFTMOUSE", "PRESS") == "CONFIRM"
    assert st.event("RIGHTMOUSE", "PRESS") == "CANCEL"


# ============================================================================ Blender
NX, NY = 12, 8


def vid(i, j):
    return j * (NX + 1) + i


def _bpy():
    return pytest.importorskip("bpy")


@pytest.fixture
def scene():
    bpy = _bpy()
    import constrained_unwrap
    bpy.ops.wm.read_factory_settings(use_empty=True)
    constrained_unwrap.register()
    sync = bpy.context.scene.tool_settings.use_uv_select_sync
    yield bpy.context.scene
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    bpy.context.scene.tool_settings.use_uv_select_sync = sync   # no leak into later tests
    constrained_unwrap.unregister()


def wavy_object(name="wavy"):
    """A bent 12 x 8 quad grid whose UVs are a warped copy of its xy (one island, no
    seams), with a line marked on row 4 and a circle around the 2 x 2 cells at (8..10, 2..4)
    (stored on the mesh)."""
    bpy = _bpy()
    from constrained_unwrap.bridge import constraint_storage
    x, y = np.meshgrid(np.arange(NX + 1, dtype=float), np.arange(NY + 1, dtype=float))
    P = np.stack([x.ravel(), y.ravel(), 0.05 * (x.ravel() - NX / 2) ** 2], axis=1)
    polys = [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
             for j in range(NY) for i in range(NX)]
    me = bpy.data.meshes.new(name)
    me.from_pydata(P.tolist(), [], polys)
    me.update()
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    u = P[:, 0] / NX + 0.02 * np.sin(0.9 * P[:, 1])
    v = P[:, 1] / NX + 0.02 * np.sin(0.7 * P[:, 0])
    layer = me.uv_layers.new(name="UVMap")
    layer.uv.foreach_set("vector", np.column_stack([u, v])[cv].astype(np.float32).ravel())
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    ev = constraint_storage.edge_vertices(me)
    row = [vid(i, 4) for i in range(1, 7)]
    constraint_storage.add_constraint(me, "line", name="row", mask=_path_mask(ev, row))
    ring = [vid(8, 2), vid(9, 2), vid(10, 2), vid(10, 3), vid(10, 4), vid(9, 4), vid(8, 4),
            vid(8, 3)]
    constraint_storage.add_constraint(me, "circle", name="ring",
                                      mask=_path_mask(ev, ring + ring[:1]))
    return ob, row, ring


def _path_mask(ev, path):
    want = {tuple(sorted(e)) for e in zip(path[:-1], path[1:])}
    return np.array([tuple(sorted(e)) in want for e in ev.tolist()])


def edit(ob, select_all=True):
    bpy = _bpy()
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    for o in bpy.context.scene.objects:
        o.select_set(False)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT' if select_all else 'DESELECT')


def vertex_uv(ob, uv):
    cv = np.zeros(len(ob.data.loops), np.int32)
    ob.data.loops.foreach_get("vertex_index", cv)
    out = np.zeros((len(ob.data.vertices), 2))
    out[cv] = uv
    return out


@pytest.mark.blender
def test_operator_python_and_batch_agree(scene, tmp_path):
    bpy = _bpy()
    from constrained_unwrap import batch, enforce
    ob, row, ring = wavy_object()
    src = tmp_path / "wavy.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src), copy=True)
    before = stored_uv(ob)
    edit(ob)
    assert bpy.ops.uv.cu_enforce() == {'FINISHED'}
    assert bpy.context.mode == 'EDIT_MESH'
    text = scene.constrained_unwrap.last_report
    assert text.startswith("ok: 1 island enforced") and "flips 0 -> 0" in text, text
    op_uv = stored_uv(ob)
    P = vertex_uv(ob, op_uv)
    assert straightness(z(P, row)) <= F32_STRAIGHT
    assert roundness(z(P, ring)) <= F32_STRAIGHT
    assert np.any(op_uv != before)
    # Python on the same input
    bpy.ops.object.mode_set(mode='OBJECT')
    ob.data.uv_layers.active.uv.foreach_set("vector", before.ravel())
    solution = enforce.enforce_mesh(ob.data)
    py_uv = stored_uv(ob)
    assert same_f32(py_uv, op_uv)
    by_name = {r["name"]: r for r in solution.residuals}
    before_res = {r["name"]: r for r in solution.residuals_before}
    # the solution's residuals are measured on the stored float32 UVs
    assert by_name["row"]["residual"] <= F32_STRAIGHT and by_name["ring"]["residual"] <= F32_STRAIGHT
    assert before_res["row"]["residual"] > 1e-3 and not before_res["ring"]["satisfied"]
    # the batch on the saved input
    out = tmp_path / "out"
    assert batch.main([str(src), "--out", str(out), "--enforce"]) == 0
    doc = json.loads((out / "wavy.json").read_text())["objects"][0]
    assert doc["method"] == "ENFORCE" and doc["error"] is None
    assert {c["name"] for c in doc["constraints"]} == {"row", "ring"}
    assert all(c["satisfied"] for c in doc["constraints"])
    assert not all(c["satisfied"] for c in doc["before"]["constraints"])
    bpy.ops.wm.open_mainfile(filepath=str(out / "wavy.blend"))
    assert same_f32(stored_uv(bpy.data.objects["wavy"]), op_uv)


@pytest.mark.blender
def test_satisfied_constraints_stay_satisfied(scene):
    bpy = _bpy()
    ob, row, ring = wavy_object()
    edit(ob)
    bpy.ops.uv.cu_enforce()
    first = stored_uv(ob)
    bpy.ops.uv.cu_enforce(steps=3)
    second = stored_uv(ob)
    P = vertex_uv(ob, second)
    assert straightness(z(P, row)) <= F32_STRAIGHT and roundness(z(P, ring)) <= F32_STRAIGHT
    # enforcing what holds moves nothing beyond the float32 re-rounding of the input
    assert np.abs(second - first).max() <= 8 * 2.0 ** -24


@pytest.mark.blender
def test_unreachable_target_and_bad_selection_leave_uvs_unchanged(scene):
    bpy = _bpy()
    from constrained_unwrap import compat
    ob, row, ring = wavy_object()
    me = ob.data
    # UV pins at both ends of the (curved) row: straight at its UV length, it cannot fit
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    compat.write_uv_pins(me, me.uv_layers.active, np.isin(cv, [row[0], row[-1]]))
    before = stored_uv(ob)
    edit(ob)
    # operators report errors with {'ERROR'}, which bpy.ops raises as RuntimeError
    with pytest.raises(RuntimeError, match="cannot be reached keeping its edge lengths"):
        bpy.ops.uv.cu_enforce()
    assert "'row' shares 2 vertices" in scene.constrained_unwrap.last_report
    assert stored_uv(ob).tobytes() == before.tobytes()
    # handles see the same unreachable line (handles = the selected mesh vertices with UV
    # sync selection on: 5.0's default, set here for 4.2 whose default is off); without the
    # pins, every UV selected as a handle leaves nothing to deform
    scene.tool_settings.use_uv_select_sync = True
    with pytest.raises(RuntimeError, match="cannot be reached keeping its edge lengths"):
        bpy.ops.uv.cu_arap_handles(offset=(0.1, 0.0))
    scene.tool_settings.use_uv_select_sync = False
    bpy.ops.object.mode_set(mode='OBJECT')
    compat.write_uv_pins(me, me.uv_layers.active, np.zeros(len(me.loops), dtype=bool))
    bpy.ops.object.mode_set(mode='EDIT')
    _select_uv_handles(ob, np.arange(len(me.vertices)))
    with pytest.raises(RuntimeError, match="nothing is left to deform"):
        bpy.ops.uv.cu_arap_handles(offset=(0.1, 0.0))
    assert stored_uv(ob).tobytes() == before.tobytes()


def _select_uv_handles(ob, verts):
    """UV-select the corners of mesh vertices ``verts`` (Edit Mode, via Object Mode)."""
    bpy = _bpy()
    from constrained_unwrap import compat
    bpy.ops.object.mode_set(mode='OBJECT')
    me = ob.data
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    compat.write_uv_vertex_selection(me, me.uv_layers.active, np.isin(cv, verts))
    bpy.ops.object.mode_set(mode='EDIT')


def edit_mesh_uv(ob) -> np.ndarray:
    """(L,2) float32 corner UVs of the Edit-Mode BMesh in mesh corner order, read through a
    fresh BMesh wrapper (not the drag's own accessors) and without leaving Edit Mode."""
    import bmesh
    bm = bmesh.from_edit_mesh(ob.data)
    layer = bm.loops.layers.uv.active
    return np.array([tuple(loop[layer].uv) for face in bm.faces for loop in face.loops],
                    dtype=np.float32)


@pytest.mark.blender
def test_drag_cancel_restores_bytes_and_confirm_equals_execute_and_solver(scene):
    bpy = _bpy()
    from constrained_unwrap.bridge import mesh_data
    from constrained_unwrap.enforce import HandleSession
    from constrained_unwrap.operators.handles import HandleDrag, TransformState
    ob, row, ring = wavy_object()
    scene.tool_settings.use_uv_select_sync = False   # (5.0's default is on: mesh selection)
    edit(ob)
    handles = [vid(i, 7) for i in range(4, 9)]
    _select_uv_handles(ob, handles)
    before = stored_uv(ob)
    # the modal path, driven by synthetic events: G, mouse moves, then Esc
    drag = HandleDrag(ob)
    st = TransformState(drag.pivot, drag.pivot)
    for k in range(1, 4):
        if st.event("MOUSEMOVE", "NOTHING", drag.pivot + [0.02 * k, -0.01 * k]) == "UPDATE":
            drag.update(*st.transform())
    # the frames went into the edit mesh (read back from its BMesh, no mode switch)
    shown = edit_mesh_uv(ob)[drag.corners]
    assert np.abs(shown - before[drag.corners]).max() > 1e-3
    assert st.event("ESC", "PRESS") == "CANCEL"
    drag.cancel()
    assert stored_uv(ob).tobytes() == before.tobytes()
    # confirm after R typed 15 degrees
    drag = HandleDrag(ob)
    st = TransformState(drag.pivot, drag.pivot + [0.1, 0.0])
    for key in ("R", "ONE", "FIVE"):
        st.event(key, "PRESS")
        drag.update(*st.transform())
    assert st.event("RET", "PRESS") == "CONFIRM"
    drag.confirm(*st.transform())
    modal_uv = stored_uv(ob)
    # the execute path (redo panel / scripts) with the same transform
    bpy.ops.object.mode_set(mode='OBJECT')
    ob.data.uv_layers.active.uv.foreach_set("vector", before.ravel())
    bpy.ops.object.mode_set(mode='EDIT')
    _select_uv_handles(ob, handles)      # (writing UVs in Object Mode resets UV selection)
    assert bpy.ops.uv.cu_arap_handles(angle=math.radians(15)) == {'FINISHED'}
    assert same_f32(stored_uv(ob), modal_uv)
    # and the array-level session == the solver's one-shot deform
    bpy.ops.object.mode_set(mode='OBJECT')
    ob.data.uv_layers.active.uv.foreach_set("vector", before.ravel())
    bpy.ops.object.mode_set(mode='EDIT')
    _select_uv_handles(ob, handles)
    bpy.ops.object.mode_set(mode='OBJECT')
    arrays = mesh_data.read_mesh(ob.data)
    from constrained_unwrap.operators.handles import selected_uv_corners
    session = HandleSession(arrays, selected_uv_corners(ob.data, False), mesh=ob.data)
    sol = session.finish(angle=math.radians(15))
    assert same_f32(sol.loop_uv[sol.loop_mask].astype(np.float32), modal_uv[sol.loop_mask])
    _, isl, d, _ = session.parts[0]
    ref, _ = deform(d.UV0, d.F, d.b, d.targets(angle=math.radians(15)), d.V)
    np.testing.assert_allclose(sol.islands[0].UV, ref, rtol=0, atol=SAME_F64)
    P = vertex_uv(ob, modal_uv)
    assert straightness(z(P, row)) <= F32_STRAIGHT and roundness(z(P, ring)) <= F32_STRAIGHT


@pytest.mark.blender
def test_drag_frames_write_exactly_the_float32_solve_and_nothing_else(scene):
    """Each frame puts the float32 rounding of the solve into every corner of the dragged
    island and leaves every other corner alone; cancel and confirm write every corner."""
    import bmesh
    from constrained_unwrap.operators.handles import HandleDrag, TransformState
    ob, _, _ = wavy_object()
    scene.tool_settings.use_uv_select_sync = False
    edit(ob)
    _select_uv_handles(ob, [vid(i, 7) for i in range(4, 9)])
    bm = bmesh.from_edit_mesh(ob.data)
    for face in bm.faces:
        face.select = face.index >= NX         # the bottom row of faces is not dragged
    bmesh.update_edit_mesh(ob.data)
    before = stored_uv(ob)
    for finish in ("cancel", "confirm"):
        drag = HandleDrag(ob)
        outside = ~drag.session.loop_mask
        assert outside.sum() == 4 * NX and len(drag.corners) == 4 * NX * (NY - 1)
        st = TransformState(drag.pivot, drag.pivot)
        for k in range(1, 5):
            st.event("MOUSEMOVE", "NOTHING", drag.pivot + [0.03 * k, -0.02 * k])
            uv = drag.update(*st.transform())
            # the frame is each island's layout at its corners, the stored UVs elsewhere
            ref = drag.session.loop_uv.copy()
            for _, isl, d, _ in drag.session.parts:
                ref[isl.corners] = d.deformer.UV[isl.corner_vertex]
            assert uv.tobytes() == ref.tobytes()
            shown = edit_mesh_uv(ob)
            assert shown[drag.corners].tobytes() == \
                uv[drag.corners].astype(np.float32).tobytes()
            assert shown[outside].tobytes() == before[outside].tobytes()
            assert np.abs(shown - before).max() > 1e-3 * k      # the frame did move them
        if finish == "cancel":
            drag.cancel()
            expected = before
        else:
            sol = drag.confirm(*st.transform())
            expected = before.copy()
            expected[sol.loop_mask] = sol.loop_uv[sol.loop_mask].astype(np.float32)
        assert edit_mesh_uv(ob).tobytes() == expected.tobytes()
        assert stored_uv(ob).tobytes() == expected.tobytes()


@pytest.mark.blender
def test_batch_enforce_on_obj_uvs(tmp_path, capsys):
    from constrained_unwrap import batch
    from constrained_unwrap.bridge import meshio
    V, F, UV = wavy(10)
    src = tmp_path / "sheet.obj"
    # one vt per corner, the warped layout
    lines = [f"v {x!r} {y!r} {0.0!r}" for x, y, _ in V.tolist()]
    lines += [f"vt {u!r} {v!r}" for u, v in UV[F.ravel()].tolist()]
    lines += [f"f {a + 1}/{3 * k + 1} {b + 1}/{3 * k + 2} {c + 1}/{3 * k + 3}"
              for k, (a, b, c) in enumerate(F.tolist())]
    src.write_text("\n".join(lines) + "\n")
    row = (np.arange(11) + 11 * 5).tolist()
    cons = tmp_path / "c.json"
    cons.write_text(json.dumps({"constraints": [{"type": "line", "vertices": row,
                                                 "name": "row"}]}))
    out = tmp_path / "out"
    assert batch.main([str(src), "--out", str(out), "--enforce", "--constraints",
                       str(cons)]) == 0
    doc = json.loads((out / "sheet.json").read_text())["objects"][0]
    assert doc["constraints"][0]["residual"] <= F32_STRAIGHT
    assert doc["before"]["constraints"][0]["residual"] > 1e-3
    assert doc["metrics"]["flipped"] == 0
    from constrained_unwrap.bridge.obj_uv import read_obj_corner_uv
    corner = read_obj_corner_uv(out / "sheet.obj")
    poly = meshio.read_mesh(out / "sheet.obj")
    P = np.zeros((len(V), 2))
    P[poly.corner_verts] = corner
    assert straightness(z(P, row)) <= F32_STRAIGHT
    # a mesh file without UVs fails with a clear message (exit 1)
    bare = tmp_path / "bare.obj"
    meshio.write_obj(bare, V, np.full(len(F), 3), F.ravel())
    assert batch.main([str(bare), "--out", str(out), "--enforce"]) == 1
    doc = json.loads((out / "bare.json").read_text())["objects"][0]
    assert "no UVs (vt)" in doc["error"]


@pytest.mark.blender
def test_an_index_beyond_the_mesh_is_named_not_skipped(scene):
    """A keep_region on polygon 10**6 of a 96-polygon mesh, through the Python API: the mesh
    size reaches the checks, so it is a ConstraintError naming it (it was skipped as
    'outside the selected faces', and the rest reported ok)."""
    from constrained_unwrap import enforce
    ob, row, _ = wavy_object()
    cons = [Constraint("line", "row", vertices=np.asarray(row)),
            Constraint("keep_region", "far", faces=np.array([10 ** 6]))]
    with pytest.raises(ConstraintError, match=r"keep_region 'far': faces has face index "
                                              r"1000000 out of range \(the mesh has 96 faces"):
        enforce.solve_mesh(ob.data, face_mask=np.ones(len(ob.data.polygons), dtype=bool),
                           constraints=cons)
    # the region on a polygon that exists but is not selected is still skipped with a note
    mask = np.ones(len(ob.data.polygons), dtype=bool)
    mask[5] = False
    solution = enforce.solve_mesh(ob.data, face_mask=mask, constraints=[
        cons[0], Constraint("keep_region", "unselected", faces=np.array([5]))])
    assert any("'unselected' is outside the selected faces" in w for w in solution.warnings)
