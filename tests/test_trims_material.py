"""Trims per material (Material.cu_trims, operators/texel.py, trims.island_rects): Fit to
Trim takes each island's trim from its material's list, the scene's list for a material
without trims; the panel shows the active material's list. halftunnel.off with Smart UV
Project islands, two materials."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

from constrained_unwrap import texel, trims  # noqa: E402
from constrained_unwrap.bridge import mesh_data  # noqa: E402
from constrained_unwrap.solvers.errors import UnwrapError  # noqa: E402

from meshgen import stored_uv  # noqa: E402
from test_texel_operators import halftunnel  # noqa: E402

SCENE = [(0.0, 0.0, 1.0, 0.1), (0.0, 0.9, 1.0, 1.0)]
WOOD = [(0.0, 0.2, 0.5, 0.3), (0.6, 0.4, 0.7, 0.9)]     # the second strip is vertical


def two_materials():
    """halftunnel with material 'wood' on the islands of its first half of faces (by the
    island's lowest face) and 'metal' on the rest; the active material is wood. Returns
    (object, per island: True for wood) in uv_islands order."""
    ob = halftunnel()
    me = ob.data
    wood, metal = bpy.data.materials.new("wood"), bpy.data.materials.new("metal")
    me.materials.append(wood)
    me.materials.append(metal)
    bpy.ops.object.mode_set(mode='OBJECT')
    islands = texel.islands_with_areas(mesh_data.read_mesh(me), None)[0]
    half = len(me.polygons) // 2
    is_wood = [int(isl.face_index.min()) < half for isl in islands]
    assert any(is_wood) and not all(is_wood)
    index = np.zeros(len(me.polygons), np.int32)
    for isl, w in zip(islands, is_wood):
        index[np.unique(isl.face_index)] = 0 if w else 1
    me.polygons.foreach_set("material_index", index)
    ob.active_material_index = 0
    bpy.ops.object.mode_set(mode='EDIT')
    return ob, islands, is_wood


def island_uv(ob, islands):
    uv = stored_uv(ob)
    return [uv[isl.corners] for isl in islands]


def inside(uv, rect):
    return bool(np.all(uv >= np.float32(rect[:2])) and np.all(uv <= np.float32(rect[2:])))


def test_fit_to_trim_takes_the_trim_of_each_islands_material(scene):
    ob, islands, is_wood = two_materials()
    for r in WOOD:                                      # the active material is wood
        assert bpy.ops.uv.cu_trim_add(name="wood", rect=r) == {'FINISHED'}
    assert len(bpy.data.materials["wood"].cu_trims.trims) == 2
    assert len(scene.cu_texel.trims) == 0
    for r in SCENE:                                     # an older file's scene list
        item = scene.cu_texel.trims.add()
        item.u_min, item.v_min, item.u_max, item.v_max = r
    assert bpy.ops.uv.cu_fit_to_trim(trim=1) == {'FINISHED'}
    for uv, w in zip(island_uv(ob, islands), is_wood):
        assert inside(uv, WOOD[1] if w else SCENE[1])
        # the vertical wood strip lays the islands along V, the scene strip along U
        ext = np.ptp(uv, axis=0)
        assert (ext[1] >= ext[0]) if w else (ext[0] >= ext[1])


def test_material_without_that_trim_is_a_named_error_uvs_unchanged(scene):
    ob, islands, is_wood = two_materials()
    assert bpy.ops.uv.cu_trim_add(name="wood", rect=WOOD[0]) == {'FINISHED'}
    for r in SCENE:
        item = scene.cu_texel.trims.add()
        item.u_min, item.v_min, item.u_max, item.v_max = r
    before = stored_uv(ob).tobytes()
    with pytest.raises(RuntimeError, match="no trim 1 in the trim list of material 'wood'"):
        bpy.ops.uv.cu_fit_to_trim(trim=1)
    assert stored_uv(ob).tobytes() == before
    # a zero-size trim in a material's list is refused like any other
    with pytest.raises(RuntimeError, match="zero size"):
        bpy.ops.uv.cu_trim_add(rect=(0.3, 0.3, 0.3, 0.5))
    assert len(bpy.data.materials["wood"].cu_trims.trims) == 1


def test_trim_remove_and_panel_use_the_active_material(scene):
    from test_panels import Layout
    ob, _, _ = two_materials()
    assert bpy.ops.uv.cu_trim_add(name="a", rect=WOOD[0]) == {'FINISHED'}
    assert bpy.ops.uv.cu_trim_add(name="b", rect=WOOD[1]) == {'FINISHED'}
    wood = bpy.data.materials["wood"].cu_trims
    assert wood.active_trim == 1
    assert bpy.ops.uv.cu_trim_remove() == {'FINISHED'}
    assert [t.name for t in wood.trims] == ["a"] and wood.active_trim == 0
    log = []
    bpy.types.IMAGE_PT_cu_texel.draw(type("PanelSelf", (), {"layout": Layout(log)})(),
                                     bpy.context)
    assert ("label", "Trims of material 'wood'") in log and ("list", "trims") in log
    ob.active_material_index = 1                       # metal: no trims, the scene has some
    item = scene.cu_texel.trims.add()
    item.name = "strip"
    log = []
    bpy.types.IMAGE_PT_cu_texel.draw(type("PanelSelf", (), {"layout": Layout(log)})(),
                                     bpy.context)
    assert ("label", "Trims of material 'metal'") in log
    assert ("label", "none: Fit to Trim uses the scene's 1") in log


def test_island_rects_and_materials_arrays():
    """The array API: one rectangle per island, each island inside its own; a wrong count
    or a zero-size one is a named error."""
    from test_texel import lion_split
    arrays = lion_split()                              # lion.off, 27 UV islands
    mask = np.ones(len(arrays.face_sizes), bool)
    islands = texel.islands_with_areas(arrays, mask)[0]
    k = len(islands)
    assert k >= 2
    rects = [(i / k, 0.0, (i + 0.9) / k, 0.5) for i in range(k)]
    sol = trims.fit_arrays(arrays, None, mask, island_rects=rects)
    for isl, r in zip(islands, rects):
        uv = sol.loop_uv[isl.corners].astype(np.float32)
        assert inside(uv, r)
    with pytest.raises(UnwrapError, match="trim rectangles for"):
        trims.fit_arrays(arrays, None, mask, island_rects=rects[:-1])
    with pytest.raises(trims.TrimError, match="zero size"):
        trims.fit_arrays(arrays, None, mask, island_rects=[(0, 0, 0, 1)] * k)
    material = np.zeros(len(arrays.face_sizes), np.int64)
    material[np.unique(islands[-1].face_index)] = 3
    assert trims.island_materials(arrays, mask, material) == [0] * (k - 1) + [3]
