"""uv.cu_texel_density_get/set and uv.cu_fit_to_trim end to end on a real mesh (bpy module,
background), and PACK's uniform texel density."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402
from constrained_unwrap import texel  # noqa: E402
from constrained_unwrap.bridge import mesh_data  # noqa: E402
from constrained_unwrap.bridge.meshio import read_mesh  # noqa: E402

from meshgen import mesh_path, stored_uv  # noqa: E402


def halftunnel():
    """halftunnel.off (831 vertices, 3 boundary loops) with Blender's Smart UV Project layout
    (several islands), in Edit Mode with every face selected."""
    mesh = read_mesh(mesh_path("halftunnel.off"))
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    polys = [mesh.corner_verts[s:s + k].tolist() for s, k in zip(starts, mesh.face_sizes)]
    me = bpy.data.meshes.new("halftunnel")
    me.from_pydata([tuple(p) for p in mesh.V], [], polys)
    me.update()
    me.uv_layers.new(name="UVMap")
    ob = bpy.data.objects.new("halftunnel", me)
    bpy.context.scene.collection.objects.link(ob)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    bpy.ops.uv.smart_project(island_margin=0.01)
    return ob


def measure(ob, size):
    bpy.ops.object.mode_set(mode='OBJECT')
    try:
        return texel.measure_arrays(mesh_data.read_mesh(ob.data), size)
    finally:
        bpy.ops.object.mode_set(mode='EDIT')


def test_registered(scene):
    for name in ("UV_OT_cu_texel_density_set", "UV_OT_cu_texel_density_get",
                 "UV_OT_cu_fit_to_trim", "UV_OT_cu_trim_add", "UV_OT_cu_trim_remove"):
        assert hasattr(bpy.types, name)
    assert hasattr(scene, "cu_texel")


def test_density_set_and_get(scene):
    ob = halftunnel()
    before = measure(ob, 1024)
    assert len(before["islands"]) >= 2
    res = bpy.ops.uv.cu_texel_density_set(density=300.0, texture_size=1024, mode='ISLAND')
    assert res == {'FINISHED'}
    after = measure(ob, 1024)
    got = np.array(after["islands"])
    assert len(got) == len(before["islands"])
    assert np.all(np.abs(got / 300.0 - 1) < 0.01), got
    assert bpy.ops.uv.cu_texel_density_get(texture_size=1024) == {'FINISHED'}
    assert scene.cu_texel.readout.startswith("300.0 px/unit")


@pytest.mark.parametrize("density", [0.0, -1.0])
def test_bad_density_named_error_uvs_unchanged(scene, density):
    ob = halftunnel()
    uv = stored_uv(ob).tobytes()
    with pytest.raises(RuntimeError, match="not positive"):
        bpy.ops.uv.cu_texel_density_set(density=density, texture_size=1024)
    assert stored_uv(ob).tobytes() == uv


def test_fit_to_trim_from_scene_list(scene):
    ob = halftunnel()
    rect = (0.25, 0.5, 0.75, 0.625)
    assert bpy.ops.uv.cu_trim_add(name="strip", rect=rect) == {'FINISHED'}
    assert len(scene.cu_texel.trims) == 1 and scene.cu_texel.active_trim == 0
    assert bpy.ops.uv.cu_fit_to_trim(trim=0, scale_mode='HEIGHT') == {'FINISHED'}
    uv = stored_uv(ob)
    lo, hi = np.float32(rect[:2]), np.float32(rect[2:])
    assert np.all(uv >= lo) and np.all(uv <= hi)
    # the largest island fills the strip's height (a warning shrinks the long ones only)
    assert np.ptp(uv[:, 1]) > 0.99 * (rect[3] - rect[1])


@pytest.mark.parametrize("rect", [(0.2, 0.2, 0.2, 0.6), (0.1, 0.4, 0.9, 0.4)])
def test_zero_size_trim_named_error_uvs_unchanged(scene, rect):
    ob = halftunnel()
    uv = stored_uv(ob).tobytes()
    with pytest.raises(RuntimeError, match="zero size"):
        bpy.ops.uv.cu_fit_to_trim(rect=rect)
    assert stored_uv(ob).tobytes() == uv
    with pytest.raises(RuntimeError, match="zero size"):
        bpy.ops.uv.cu_trim_add(rect=rect)
    assert len(scene.cu_texel.trims) == 0


def test_pack_gives_every_island_one_density():
    """PACK (the array API's shelf packer) scales every island to the same texel density:
    lion.off cut by seams into 27 islands, LSCM, PACK; densities equal to float32 rounding
    (well inside 1 %)."""
    from constrained_unwrap.bridge.arrays import polygon_arrays
    from constrained_unwrap.unwrap import UnwrapSettings, solve_arrays
    mesh = read_mesh(mesh_path("lion.off"))
    arrays = polygon_arrays(mesh.V, mesh.face_sizes, mesh.corner_verts,
                            np.zeros((len(mesh.corner_verts), 2)))
    face = np.repeat(np.arange(len(mesh.face_sizes)), mesh.face_sizes)
    first = face < len(mesh.face_sizes) // 2
    edge_first = np.zeros(arrays.seams.shape, int)
    np.add.at(edge_first, arrays.corner_edges[first], 1)
    edge_any = np.zeros(arrays.seams.shape, int)
    np.add.at(edge_any, arrays.corner_edges, 1)
    arrays.seams = (edge_first == 1) & (edge_any == 2)      # between the two halves
    sol = solve_arrays(arrays, UnwrapSettings(method="LSCM", placement="PACK"))
    assert len(sol.islands) >= 2
    arrays.uv = sol.loop_uv.astype(np.float32)
    d = np.array(texel.measure_arrays(arrays, 1024)["islands"])
    assert len(d) == len(sol.islands)
    assert np.ptp(d) / d.mean() < 0.01


# --- PACK through Blender's packer -------------------------------------------------------

def _coverage(ob):
    """UV area covered (sum of the UV triangles' areas, overlap-free layouts) and bounds."""
    from constrained_unwrap.solvers.mesh import cross2
    bpy.ops.object.mode_set(mode='OBJECT')
    arrays = mesh_data.read_mesh(ob.data)
    bpy.ops.object.mode_set(mode='EDIT')
    t = arrays.uv.astype(np.float64)[arrays.corner_tris]
    area = 0.5 * np.abs(cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum()
    return float(area), arrays.uv.min(axis=0), arrays.uv.max(axis=0)


def _seamed_halftunnel():
    """halftunnel.off with seams from Smart UV Project's islands (several islands)."""
    ob = halftunnel()
    bpy.ops.uv.seams_from_islands()
    return ob


def test_blender_packer_runs_and_restores_selection_and_pins(scene):
    ob = _seamed_halftunnel()
    me = ob.data
    bpy.ops.object.mode_set(mode='OBJECT')
    sel = np.zeros(len(me.polygons), bool)
    me.polygons.foreach_get("select", sel)
    had_pins = me.attributes.get(".pn.UVMap") is not None
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.ops.uv.constrained_unwrap(method='LSCM', packer='SHELF') == {'FINISHED'}
    shelf = stored_uv(ob)
    assert bpy.ops.uv.constrained_unwrap(method='LSCM', packer='BLENDER',
                                         shape_method='CONCAVE') == {'FINISHED'}
    blender = stored_uv(ob)
    assert not np.array_equal(shelf, blender)          # Blender's packer did move islands
    area, lo, hi = _coverage(ob)
    assert np.all(lo >= 0) and np.all(hi <= 1)
    bpy.ops.object.mode_set(mode='OBJECT')
    after = np.zeros(len(me.polygons), bool)
    me.polygons.foreach_get("select", after)
    assert np.array_equal(sel, after)
    assert (me.attributes.get(".pn.UVMap") is not None) == had_pins
    bpy.ops.object.mode_set(mode='EDIT')


def test_blender_packer_keeps_locked_line_direction(scene):
    """A row locked to U stays horizontal through Blender's packer with free rotation."""
    from test_constraint_operators import dome, straightness, vertex_uv
    from test_constraint_storage import row_vertices, select_path
    from test_operator import edit, make_object
    ob = make_object(*dome())
    row = row_vertices(3)
    select_path(ob, row)
    bpy.ops.uv.cu_mark_straight(direction='U')
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap(packer='BLENDER', rotate=True,
                                         rotate_method='ANY') == {'FINISHED'}
    s, d, length = straightness(vertex_uv(ob, row))
    # float32 storage after Blender's pack: the same allowance as the shelf packer's test
    tol = 8 * 2.0 ** -24 / length
    assert s <= tol
    assert abs(d[1]) <= tol                   # direction (±1, 0)
    assert ob.data.attributes.get(".pn.UVMap") is None     # the call's pins are gone


def test_pack_margin_out_of_range_is_a_named_error():
    from constrained_unwrap.solvers.errors import UnwrapError
    from constrained_unwrap.unwrap import UnwrapSettings, _check_settings
    for margin in (-0.01, 0.25, 1.0):
        with pytest.raises(UnwrapError, match="margin .* out of range"):
            _check_settings(UnwrapSettings(margin=margin))


def test_fit_to_trim_keeps_a_locked_line_direction(scene):
    """A vertical strip would turn a free island a quarter turn; an island with a row locked
    to U is fitted unturned, so the row stays horizontal, and still lies inside the trim."""
    from test_constraint_operators import dome, straightness, vertex_uv
    from test_constraint_storage import row_vertices, select_path
    from test_operator import edit, make_object
    ob = make_object(*dome())
    row = row_vertices(3)
    select_path(ob, row)
    bpy.ops.uv.cu_mark_straight(direction='U')
    edit(ob)
    assert bpy.ops.uv.constrained_unwrap(packer='SHELF') == {'FINISHED'}
    rect = (0.8, 0.0, 0.95, 1.0)
    assert bpy.ops.uv.cu_fit_to_trim(rect=rect) == {'FINISHED'}
    s, d, length = straightness(vertex_uv(ob, row))
    assert abs(d[1]) <= 8 * 2.0 ** -24 / length
    uv = stored_uv(ob)
    assert np.all(uv >= np.float32(rect[:2])) and np.all(uv <= np.float32(rect[2:]))


def test_fit_to_trim_unknown_trim_index(scene):
    ob = halftunnel()
    uv = stored_uv(ob).tobytes()
    with pytest.raises(RuntimeError, match="no trim 3"):
        bpy.ops.uv.cu_fit_to_trim(trim=3)
    assert stored_uv(ob).tobytes() == uv


@pytest.mark.parametrize("space", ["IMAGE", "VIEW3D"])
def test_texel_panel_draws(scene, space):
    """The Texel & Trims panel against the recording layout of test_panels (every property
    and operator checked against Blender's RNA), after a Get and an Add Trim; and the
    unwrap panel shows Blender's packer options."""
    from test_panels import Layout
    halftunnel()
    assert bpy.ops.uv.cu_texel_density_get(texture_size=1024) == {'FINISHED'}
    assert bpy.ops.uv.cu_trim_add(name="strip", rect=(0, 0, 1, 0.25)) == {'FINISHED'}
    log = []
    for name in (f"{space}_PT_cu_texel", f"{space}_PT_constrained_unwrap"):
        fake = type("PanelSelf", (), {"layout": Layout(log)})()
        getattr(bpy.types, name).draw(fake, bpy.context)
    props = {n for kind, n in log if kind == "prop"}
    assert {"texture_size", "density", "mode", "u_min", "v_max", "trim_scale"} <= props
    assert {"packer", "shape_method", "rotate", "rotate_method", "margin_method"} <= props
    assert ("list", "trims") in log
    for op in ("uv.cu_texel_density_get", "uv.cu_texel_density_set", "uv.cu_fit_to_trim",
               "uv.cu_trim_add", "uv.cu_trim_remove"):
        assert ("operator", op) in log
    assert any(kind == "label" and "px/unit" in text for kind, text in log)   # the read-out


def test_blender_packer_leaves_pinned_island_where_its_pins_are(scene):
    """An island kept by its UV pins is not handed to Blender's packer: its corners keep
    their stored bytes while the others are packed."""
    from constrained_unwrap import compat
    ob = _seamed_halftunnel()
    me = ob.data
    bpy.ops.object.mode_set(mode='OBJECT')
    arrays = mesh_data.read_mesh(me)
    first = texel.islands_with_areas(arrays, None)[0][0]
    pins = np.zeros(len(me.loops), bool)
    pins[first.corners] = True
    compat.write_uv_pins(me, me.uv_layers.active, pins)
    before = mesh_data.read_uv(me).copy()
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.ops.uv.constrained_unwrap(method='LSCM', packer='BLENDER') == {'FINISHED'}
    after = stored_uv(ob)
    assert after[first.corners].tobytes() == before[first.corners].tobytes()
    others = np.setdiff1d(np.arange(len(me.loops)), first.corners)
    assert not np.array_equal(after[others], before[others])
    bpy.ops.object.mode_set(mode='OBJECT')
    assert np.array_equal(compat.read_uv_pins(me, me.uv_layers.active), pins)
    bpy.ops.object.mode_set(mode='EDIT')
