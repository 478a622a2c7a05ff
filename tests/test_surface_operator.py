"""UV > Fit Trimmed Surface end to end (bpy, background): the objects it adds, its report,
and an error that leaves the mesh and its UVs untouched."""
import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402
from constrained_unwrap.bridge import constraint_storage as storage  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from meshgen import trimmed_patch  # noqa: E402


def _patch_object(with_rectangle=True):
    V, F, _, sides = trimmed_patch(16, 10, trim=9.0, notch=0.0)    # four sides, one chain each
    me = bpy.data.meshes.new("patch")
    me.from_pydata([tuple(p) for p in V], [], [tuple(map(int, f)) for f in F])
    me.update()
    me.uv_layers.new(name="UVMap")
    ob = bpy.data.objects.new("patch", me)
    bpy.context.scene.collection.objects.link(ob)
    if with_rectangle:
        ev = {tuple(sorted(e)): k for k, e in enumerate(storage.edge_vertices(me).tolist())}
        masks = []
        for (chain,) in sides:
            mask = np.zeros(len(me.edges), dtype=bool)
            mask[[ev[tuple(sorted(p))] for p in zip(chain[:-1].tolist(), chain[1:].tolist())]] = True
            masks.append(mask)
        storage.add_constraint(me, "rectangle", "Sides", sides=masks)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    return ob, V


def _state(me):
    co = np.zeros(3 * len(me.vertices))
    me.vertices.foreach_get("co", co)
    uv = np.zeros(2 * len(me.loops))
    me.uv_layers.active.uv.foreach_get("vector", uv)
    return co, uv


def test_fit_adds_the_surface_objects_and_leaves_the_mesh(scene):
    ob, V = _patch_object()
    bpy.ops.object.mode_set(mode='OBJECT')
    before = _state(ob.data)
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.ops.uv.cu_fit_trimmed_surface(tolerance=1e-3) == {'FINISHED'}
    assert bpy.context.mode == 'EDIT_MESH' and bpy.context.active_object == ob
    names = {o.name for o in bpy.data.objects}
    assert {"patch surface", "patch trimmed", "patch trim", "patch trim (parameters)"} <= names
    surf = bpy.data.objects["patch surface"]
    assert surf.type == 'SURFACE' and surf.data.splines[0].order_u == 4
    prev = bpy.data.objects["patch trimmed"].data
    assert len(prev.vertices) == len(V) and "deviation" in prev.attributes
    bpy.ops.object.mode_set(mode='OBJECT')
    after = _state(ob.data)
    assert all(np.array_equal(a, b) for a, b in zip(before, after))


def test_fit_without_a_rectangle_is_an_error_and_adds_nothing(scene):
    ob, _ = _patch_object(with_rectangle=False)
    n = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="0 rectangle constraints"):
        bpy.ops.uv.cu_fit_trimmed_surface()
    assert len(bpy.data.objects) == n and bpy.context.mode == 'EDIT_MESH'


def _select_edges(ob, chains):
    """Select exactly the edges of the given vertex chains (Edit Mode, via Object Mode)."""
    bpy.ops.object.mode_set(mode='OBJECT')
    me = ob.data
    ev = {tuple(sorted(e)): k for k, e in enumerate(storage.edge_vertices(me).tolist())}
    sel = np.zeros(len(me.edges), dtype=bool)
    for ch in chains:
        for p in zip(ch[:-1].tolist(), ch[1:].tolist()):
            sel[ev[tuple(sorted(p))]] = True
    me.polygons.foreach_set("select", np.zeros(len(me.polygons), dtype=bool))
    me.edges.foreach_set("select", sel)
    vsel = np.zeros(len(me.vertices), dtype=bool)
    vsel[np.unique(storage.edge_vertices(me)[sel])] = True
    me.vertices.foreach_set("select", vsel)
    bpy.ops.object.mode_set(mode='EDIT')


def test_mark_sides_of_several_chains_and_fit_the_trimmed_patch(scene):
    """Each side marked from its selected boundary chains (the bottom's two added one by
    one): the stored rectangle reads back as those chains, counter-clockwise and in order,
    and the surface fit runs on it."""
    V, F, _, sides = trimmed_patch(24, 16)
    me = bpy.data.meshes.new("trim")
    me.from_pydata([tuple(p) for p in V], [], [tuple(map(int, f)) for f in F])
    me.update()
    me.uv_layers.new(name="UVMap")
    ob = bpy.data.objects.new("trim", me)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_mode(type='EDGE')
    order = [("BOTTOM", [sides[0][1]]), ("BOTTOM", [sides[0][0]]), ("RIGHT", sides[1]),
             ("TOP", [c[::-1] for c in sides[2]]), ("LEFT", sides[3])]
    for side, chains in order:
        _select_edges(ob, chains)
        assert bpy.ops.uv.cu_mark_rectangle_side(side=side) == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    (rect,), _ = storage.read_constraints(ob.data)
    assert [[c.tolist() for c in s] for s in rect.sides] == \
        [[c.tolist() for c in s] for s in sides]
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    assert bpy.ops.uv.cu_fit_trimmed_surface() == {'FINISHED'}
    assert "trim trimmed" in bpy.data.objects


def test_mark_side_refuses_an_inner_edge(scene):
    ob, V = _patch_object(with_rectangle=False)
    bpy.ops.mesh.select_mode(type='EDGE')
    _, _, xy, _ = trimmed_patch(16, 10, trim=9.0, notch=0.0)
    row = np.flatnonzero(np.isclose(xy[:, 1], 1.0))
    row = row[np.argsort(xy[row, 0])][3:6]
    _select_edges(ob, [row])
    with pytest.raises(RuntimeError, match="is not on the mesh boundary"):
        bpy.ops.uv.cu_mark_rectangle_side(side='TOP')
