"""The uv.constrained_unwrap operator end to end (bpy module, background)."""
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402
from constrained_unwrap.bridge import mesh_data  # noqa: E402
from constrained_unwrap.solvers.metrics import distortion  # noqa: E402

from meshgen import mesh_path, stored_uv  # noqa: E402

# UVs are stored as float32: a value v carries a rounding error up to 2^-24 |v|. Re-fitting an
# island onto stored UVs and storing the result again costs a few such roundings.
F32 = 2.0 ** -24


def make_object(P, polys, name="mesh", seams=()):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(p) for p in P], [], [tuple(f) for f in polys])
    me.update()
    layer = me.uv_layers.new(name="UVMap")
    rng = np.random.default_rng(len(name))
    layer.uv.foreach_set("vector", rng.random(2 * len(me.loops)).astype(np.float32))
    if seams:
        ev = np.zeros(2 * len(me.edges), np.int32)
        me.edges.foreach_get("vertices", ev)
        ev = np.sort(ev.reshape(-1, 2), axis=1)
        flags = np.array([tuple(e) in {tuple(sorted(s)) for s in seams} for e in ev])
        me.edges.foreach_set("use_seam", flags)
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def grid(nx=5, ny=4, bend=0.1):
    x, y = np.meshgrid(np.arange(nx + 1, dtype=float), np.arange(ny + 1, dtype=float))
    P = np.stack([x.ravel(), y.ravel(), bend * (x.ravel() - nx / 2) ** 2], axis=1)
    vid = lambda i, j: j * (nx + 1) + i  # noqa: E731
    polys = [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
             for j in range(ny) for i in range(nx)]
    return P, polys


def edit(*objects, select_all=True):
    """Make ``objects`` the edited objects (first one active) and select all faces."""
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    for ob in bpy.context.scene.objects:
        ob.select_set(False)
    for ob in objects:
        ob.select_set(True)
    bpy.context.view_layer.objects.active = objects[0]
    bpy.ops.object.mode_set(mode='EDIT')
    if select_all is not None:
        bpy.ops.mesh.select_all(action='SELECT' if select_all else 'DESELECT')


def report():
    return bpy.context.scene.constrained_unwrap.last_report


def test_registered_with_menus(scene):
    assert hasattr(bpy.types, "UV_OT_constrained_unwrap")
    from constrained_unwrap.operators.unwrap import menu_func
    for name in ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs_unwrap"):
        assert menu_func in getattr(bpy.types, name)._dyn_ui_initialize()
    assert hasattr(bpy.types, "IMAGE_PT_constrained_unwrap")
    from constrained_unwrap.solvers.methods import METHODS
    prop = bpy.ops.uv.constrained_unwrap.get_rna_type().properties["method"]
    assert [item.identifier for item in prop.enum_items] == list(METHODS)


def test_unwrap_reports_and_stays_in_edit_mode(scene):
    ob = make_object(*grid())
    edit(ob)
    before = stored_uv(ob)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    assert bpy.context.mode == 'EDIT_MESH'
    text = report()
    m = re.fullmatch(r"ok: (\d+) islands?, [\d.]+ s, conformal mean ([\d.]+), flips (\d+)", text)
    assert m, text
    assert int(m.group(1)) == 1 and int(m.group(3)) == 0
    assert float(m.group(2)) == pytest.approx(1.0, abs=1e-3)  # a developable sheet
    after = stored_uv(ob)
    assert after.min() >= 0 and after.max() <= 1 and np.any(after != before)
    # the sidebar names the factorization backend that ran
    from constrained_unwrap.solvers import linalg
    used = bpy.context.scene.constrained_unwrap.last_backend.split("+")
    assert used and set(used) <= {linalg.backend(), "dense"}   # dense: small islands


def _selection_state(ob):
    """Bytes of mesh and UV selection flags (Object Mode)."""
    from constrained_unwrap import compat
    me = ob.data
    state = {}
    for name, coll in (("poly", me.polygons), ("vert", me.vertices), ("edge", me.edges)):
        buf = np.zeros(len(coll), bool)
        coll.foreach_get("select", buf)
        state[name] = buf.tobytes()
    state.update(compat.uv_selection_state(me, me.uv_layers.active))
    state["pins"] = compat.read_uv_pins(me, me.uv_layers.active).tobytes()
    return state


def test_partial_selection_only_selected_loops_change(scene):
    P, polys = grid()
    ob = make_object(P, polys)
    me = ob.data
    # select the left three columns of faces in Edit Mode, as a user would (bmesh flushes the
    # selection to vertices and edges)
    import bmesh
    face_sel = np.array([i % 5 < 3 for i in range(len(polys))])
    edit(ob, select_all=False)
    bm = bmesh.from_edit_mesh(me)
    for face in bm.faces:   # 20 faces of a test mesh; deselecting would clear shared verts
        if face_sel[face.index]:
            face.select_set(True)
    bm.select_flush_mode()
    bmesh.update_edit_mesh(me)
    bpy.ops.object.mode_set(mode='OBJECT')
    before_uv = mesh_data.read_uv(me).copy()
    before_sel = _selection_state(ob)
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    after_uv = mesh_data.read_uv(me)
    assert _selection_state(ob) == before_sel
    loop_sel = np.repeat(face_sel, 4)
    assert after_uv[~loop_sel].tobytes() == before_uv[~loop_sel].tobytes()
    assert np.all(np.any(after_uv[loop_sel] != before_uv[loop_sel], axis=1))
    assert not any(a.name.startswith(".pn.") for a in me.attributes)


def test_in_place_keeps_island(scene):
    ob = make_object(*grid())
    edit(ob)
    bpy.ops.uv.constrained_unwrap(placement='PACK')
    packed = stored_uv(ob).astype(np.float64)
    # re-unwrap in place: the island reproduces itself
    bpy.ops.uv.constrained_unwrap(placement='IN_PLACE')
    again = stored_uv(ob).astype(np.float64)
    err = np.abs(again - packed).max()
    print(f"IN_PLACE re-unwrap max error {err:.3g} (float32 step {F32:.3g})")
    assert err <= 4 * F32 * np.abs(packed).max(), err
    # move, rotate and scale the layout by hand; IN_PLACE must keep that placement
    theta, s, t = 0.5, 0.3, np.array([0.4, -0.2])
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    moved = (s * packed @ R.T + t).astype(np.float32)
    bpy.ops.object.mode_set(mode='OBJECT')
    mesh_data.write_uv(ob.data, moved)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.uv.constrained_unwrap(placement='IN_PLACE')
    kept = stored_uv(ob).astype(np.float64)
    err = np.abs(kept - moved).max()
    print(f"IN_PLACE after similarity max error {err:.3g}")
    assert err <= 4 * F32 * np.abs(moved).max(), err


def test_deterministic(scene):
    ob = make_object(*grid(), seams=[(2, 8), (8, 14), (14, 20), (20, 26)])
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    first = stored_uv(ob)
    bpy.ops.uv.constrained_unwrap()
    second = stored_uv(ob)
    assert report().startswith("ok: 2 islands")
    assert first.tobytes() == second.tobytes()


def test_undo_restores_uvs(scene):
    # bpy in background does not push the operator's undo step by itself (the UI's event
    # loop does); push the steps around it explicitly, as the UI would.
    ob = make_object(*grid())
    edit(ob)
    before = stored_uv(ob)
    bpy.ops.ed.undo_push(message="before unwrap")
    bpy.ops.uv.constrained_unwrap()
    bpy.ops.ed.undo_push(message="Constrained Unwrap")
    bpy.ops.object.mode_set(mode='OBJECT')
    changed = mesh_data.read_uv(ob.data).copy()
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.ed.undo_push(message="mode toggles")
    assert changed.tobytes() != before.tobytes()
    bpy.ops.ed.undo()   # back over the mode toggles
    bpy.ops.ed.undo()   # back over the unwrap
    bpy.ops.object.mode_set(mode='OBJECT')
    restored = mesh_data.read_uv(ob.data).copy()
    assert restored.tobytes() == before.tobytes()


def _nonmanifold():
    P, polys = grid(2, 1, bend=0.0)
    return np.vstack([P, [[1, 0, 1]]]), polys + [[1, 4, 6]]


def _closed():
    P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    return P, [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]


def _zero_area():
    P, polys = grid(2, 1, bend=0.0)
    P = P.copy()
    P[4] = P[1]
    P[3] = P[0]
    return P, polys


def _duplicate():
    P, polys = grid(2, 1, bend=0.0)
    return P, polys + [list(reversed(polys[1]))]


def _nan():
    P, polys = grid(3, 2)
    P = P.copy()
    P[5, 2] = np.nan
    return P, polys


def _bowtie():
    # two quads that touch at one vertex only: an hourglass, one piece through a single vertex
    P = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 1, 0], [2, 2, 0], [1, 2, 0]],
                 float)
    return P, [[0, 1, 2, 3], [2, 4, 5, 6]]


def test_bowtie_vertex_is_split_into_two_islands(scene):
    """Two quads joined only through one vertex: not an error — the bridge splits the vertex,
    each quad is its own island, both flat and ok."""
    ob = make_object(*_bowtie())
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap() == {'FINISHED'}
    assert report().startswith("ok: 2 islands")


def _flipped_face():
    P, polys = grid(3, 2, bend=0.0)
    return P, polys[:2] + [list(reversed(polys[2]))] + polys[3:]


def _handle():
    # a torus (8 x 4 quads) with one quad removed: one boundary loop and a handle (genus 1)
    n, k = 8, 4
    u, v = np.meshgrid(2 * np.pi * np.arange(n) / n, 2 * np.pi * np.arange(k) / k)
    P = np.stack([(2 + np.cos(v)) * np.cos(u), (2 + np.cos(v)) * np.sin(u), np.sin(v)],
                 axis=-1).reshape(-1, 3)
    vid = lambda i, j: (j % k) * n + (i % n)  # noqa: E731
    polys = [[vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]
             for j in range(k) for i in range(n)]
    return P, polys[1:]


@pytest.mark.parametrize("build, message", [
    (_nonmanifold, "non-manifold edge"),
    (_closed, "island 0 is closed: mark seams"),
    (_zero_area, "has zero area"),
    (_duplicate, "duplicate faces"),
    (_nan, "vertex 5 has a NaN or infinite coordinate: fix or delete it"),
    (_flipped_face, "faces 1 and 2 have opposite orientation across edge 5: recalculate "
                    "normals"),
    (_handle, "handle"),
    (None, "no faces selected"),
])
def test_failure_leaves_uvs_untouched(scene, build, message):
    ob = make_object(*(build() if build else grid()))
    edit(ob, select_all=build is not None)
    before = stored_uv(ob)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.uv.constrained_unwrap()
    assert bpy.context.mode == 'EDIT_MESH'
    assert message in report()
    assert stored_uv(ob).tobytes() == before.tobytes()


def test_failure_in_one_object_writes_no_object(scene):
    good = make_object(*grid(), name="good")
    bad = make_object(*_closed(), name="bad")
    edit(good, bad)
    before = (stored_uv(good), stored_uv(bad))
    with pytest.raises(RuntimeError, match="bad: island 0 is closed"):
        bpy.ops.uv.constrained_unwrap()
    assert stored_uv(good).tobytes() == before[0].tobytes()
    assert stored_uv(bad).tobytes() == before[1].tobytes()


def test_non_mesh_active_object(scene):
    ob = make_object(*grid())
    before = stored_uv(ob)
    empty = bpy.data.objects.new("empty", None)
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.view_layer.objects.active = empty
    with pytest.raises(RuntimeError, match="must be a mesh in Edit Mode"):
        bpy.ops.uv.constrained_unwrap()
    assert stored_uv(ob).tobytes() == before.tobytes()


def _vertex_uvs(ob):
    """Per-vertex UVs of a seamless single-island mesh plus its triangles (Object Mode)."""
    me = ob.data
    arrays = mesh_data.read_mesh(me)
    UV = np.zeros((len(me.vertices), 2))
    UV[arrays.corner_verts] = arrays.uv
    F = arrays.corner_verts[arrays.corner_tris]
    return arrays.positions, F, UV


@pytest.mark.slow
def test_camelhead_vs_blender_conformal(scene):
    path = mesh_path("camelhead.off")
    from constrained_unwrap.bridge.meshio import read_mesh
    mesh = read_mesh(path)
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    polys = [mesh.corner_verts[s:s + k].tolist() for s, k in zip(starts, mesh.face_sizes)]
    ob = make_object(mesh.V, polys, name="camelhead")
    edit(ob)
    bpy.ops.uv.unwrap(method='CONFORMAL', margin=0.001)
    bpy.ops.object.mode_set(mode='OBJECT')
    blender = distortion(*_vertex_uvs(ob))
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap(method='LSCM') == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    ours = distortion(*_vertex_uvs(ob))
    print(f"camelhead: ours conformal {ours['conformal_mean']:.4f} flips {ours['flipped']}; "
          f"Blender CONFORMAL {blender['conformal_mean']:.4f} flips {blender['flipped']}")
    assert ours["flipped"] == 0
    assert ours["conformal_mean"] <= blender["conformal_mean"]
    assert not ours["boundary_overlap"]


def test_degraded_result_is_written_and_reported_as_a_warning(scene, capsys):
    """UV pins that mirror the grid (the top-left corner pinned below the bottom row): no
    orientation-preserving map can hold them: overlap prevention unfolds the triangles and the
    layout spills over its own boundary instead. The operator
    writes the layout (the pins hold) but says so: a WARNING naming the fault, status
    'degraded' in the sidebar."""
    from constrained_unwrap import compat
    P, polys = grid(10, 4, bend=0.0)
    ob = make_object(P, polys)
    me = ob.data
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    a, b, d = 0, 10, 44                            # bottom row's ends, the top-left corner
    uv = stored_uv(ob).reshape(-1, 2).copy()
    uv[cv == a] = (0.1, 0.5)
    uv[cv == b] = (0.9, 0.5)
    uv[cv == d] = (0.1, 0.2)
    me.uv_layers.active.uv.foreach_set("vector", uv.astype(np.float32).ravel())
    compat.write_uv_pins(me, me.uv_layers.active, np.isin(cv, [a, b, d]))
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap(method='ARAP') == {'FINISHED'}
    printed = capsys.readouterr().out
    props = bpy.context.scene.constrained_unwrap
    assert props.last_status == "degraded"
    assert "overlaps itself" in props.last_problems
    assert re.search(r"Warning: Degraded: island 0 \(face \d+\): the island's boundary "
                     r"overlaps itself", printed), printed
    assert report().startswith("degraded: 1 island")
    bpy.ops.object.mode_set(mode='OBJECT')
    out = stored_uv(ob).reshape(-1, 2)
    for v, p in ((a, (0.1, 0.5)), (b, (0.9, 0.5)), (d, (0.1, 0.2))):
        np.testing.assert_array_equal(out[cv == v], np.float32([p] * (cv == v).sum()))
