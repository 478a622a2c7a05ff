"""Constraints stored on the mesh: attributes + list, .blend round trip, duplicate, undo, edits."""
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import bmesh  # noqa: E402

from constrained_unwrap.bridge import constraint_storage as storage  # noqa: E402
from constrained_unwrap.solvers.errors import ConstraintError  # noqa: E402
from test_operator import edit, grid, make_object  # noqa: E402,F401

NX, NY = 8, 6


def row_vertices(j, i0=0, i1=NX):
    return [j * (NX + 1) + i for i in range(i0, i1 + 1)]


def select_path(ob, path):
    """Select exactly the edges between consecutive vertices of ``path`` (Edit Mode)."""
    edit(ob, select_all=False)
    bm = bmesh.from_edit_mesh(ob.data)
    want = {frozenset(p) for p in zip(path[:-1], path[1:])}
    for e in bm.edges:
        if frozenset(v.index for v in e.verts) in want:
            e.select_set(True)
    bmesh.update_edit_mesh(ob.data)


def select_faces(ob, faces):
    edit(ob, select_all=False)
    bm = bmesh.from_edit_mesh(ob.data)
    bm.faces.ensure_lookup_table()
    for f in faces:
        bm.faces[f].select_set(True)
    bmesh.update_edit_mesh(ob.data)


def object_mode():
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')


def marked_grid(name="mesh"):
    """A bent 8x6 grid with a line on interior row 3 and a kept 2x2 face block."""
    ob = make_object(*grid(NX, NY), name=name)
    select_path(ob, row_vertices(3))
    assert bpy.ops.uv.cu_mark_straight(direction='U') == {'FINISHED'}
    select_faces(ob, [0, 1, NX, NX + 1])
    assert bpy.ops.uv.cu_mark_keep_region() == {'FINISHED'}
    object_mode()
    return ob


def snapshot(mesh):
    """Everything read_constraints returns, as comparable plain values."""
    cons, notes = storage.read_constraints(mesh)
    out = []
    for c in cons:
        out.append((c.type, c.name, c.mode, c.hard, c.direction,
                    sorted(map(tuple, np.sort(c.edges, axis=1).tolist())),
                    c.faces.tolist()))
    attrs = [(it.name, it.attribute) for it in mesh.constrained_unwrap.constraints]
    return out, attrs


def test_mark_creates_attribute_and_entry(scene):
    ob = marked_grid()
    me = ob.data
    items = me.constrained_unwrap.constraints
    assert [(it.type, it.name) for it in items] == [("line", "Straight"),
                                                    ("keep_region", "Keep Region")]
    line, region = items
    assert re.fullmatch(r"cu_[0-9a-f]{8}", line.attribute)
    attr = me.attributes[line.attribute]
    assert (attr.domain, attr.data_type) == ('EDGE', 'BOOLEAN')
    mask = storage.read_mask(me, line.attribute, "EDGE")
    ev = np.sort(storage.edge_vertices(me)[mask], axis=1)
    row = row_vertices(3)
    assert sorted(map(tuple, ev.tolist())) == list(zip(row[:-1], row[1:]))
    assert line.direction == 'U'
    assert (me.attributes[region.attribute].domain, len(storage.read_constraints(me)[0][1].faces)) \
        == ('FACE', 4)
    # renaming the constraint keeps its attribute
    before = line.attribute
    line.name = "Horizon"
    assert line.attribute == before and me.attributes.get(before) is not None
    assert storage.read_constraints(me)[0][0].name == "Horizon"
    # mode exact's scale reaches the solver's constraint
    line.mode, line.scale = 'exact', 1.75
    c = storage.read_constraints(me)[0][0]
    assert (c.mode, c.scale) == ("exact", 1.75)


def test_blend_round_trip(scene, tmp_path):
    ob = marked_grid()
    expected = snapshot(ob.data)
    path = tmp_path / "stored.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert "mesh" not in bpy.data.meshes
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert snapshot(bpy.data.meshes["mesh"]) == expected


def test_duplicate_copies_constraints(scene):
    ob = marked_grid()
    expected = snapshot(ob.data)
    for other in bpy.context.scene.objects:
        other.select_set(other == ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.duplicate()
    copy = bpy.context.active_object
    assert copy != ob and copy.data != ob.data
    assert snapshot(copy.data) == expected
    # the copy is independent: clearing it leaves the original alone
    storage.clear_constraints(copy.data)
    assert snapshot(ob.data) == expected and not len(copy.data.constrained_unwrap.constraints)


def test_undo_over_a_mark(scene):
    """Undo restores list and attribute together from an Object-Mode (global) step; a single
    Edit-Mode undo step restores mesh attributes only (Blender's edit-mesh undo does not hold
    ID properties): the orphaned entry then takes no part in the unwrap, which says so by
    name, as an undone mark should."""
    ob = make_object(*grid(NX, NY))
    bpy.ops.ed.undo_push(message="before edit")
    select_path(ob, row_vertices(3))
    bpy.ops.ed.undo_push(message="before mark")
    assert bpy.ops.uv.cu_mark_straight() == {'FINISHED'}
    bpy.ops.ed.undo_push(message="Mark Straight")
    me = bpy.data.meshes["mesh"]
    attr = me.constrained_unwrap.constraints[0].attribute
    bpy.ops.ed.undo()       # edit-mesh step: the attribute goes, the entry stays
    me = bpy.data.meshes["mesh"]
    assert me.attributes.get(attr) is None and len(me.constrained_unwrap.constraints) == 1
    object_mode()
    constraints, notes = storage.read_constraints(me)
    assert constraints == []
    assert any("'Straight' skipped" in n and "undone" in n for n in notes)
    bpy.ops.ed.undo_push(message="mode toggle")
    bpy.ops.ed.undo()       # to "before mark" (edit mesh)
    bpy.ops.ed.undo()       # to "before edit" (Object Mode, the whole file)
    object_mode()
    me = bpy.data.meshes["mesh"]
    assert len(me.constrained_unwrap.constraints) == 0 and me.attributes.get(attr) is None


def test_subdivided_chain_stays_a_valid_chain(scene):
    """Blender marks both halves of a subdivided marked edge: the line gains one edge."""
    ob = make_object(*grid(NX, NY))
    row = row_vertices(3)
    select_path(ob, row)
    bpy.ops.uv.cu_mark_straight()
    select_path(ob, row[2:4])
    bpy.ops.mesh.subdivide(number_cuts=1)
    object_mode()
    (line,), _ = storage.read_constraints(ob.data)
    assert len(line.edges) == NX + 1
    path, closed = storage.order_chain(line.edges, line.name)
    assert not closed and len(path) == NX + 2
    assert {path[0], path[-1]} == {row[0], row[-1]}
    assert storage.validate(ob.data, [line]) == []


def test_deleted_chain_edge_gives_named_gap_error(scene):
    ob = make_object(*grid(NX, NY))
    select_path(ob, row_vertices(3))
    bpy.ops.uv.cu_mark_straight(constraint_name="Horizon")
    select_path(ob, row_vertices(3)[4:6])
    bpy.ops.mesh.delete(type='EDGE')
    edit(ob)
    with pytest.raises(RuntimeError, match="'Horizon' has a gap"):
        bpy.ops.uv.constrained_unwrap()
    text = bpy.context.scene.constrained_unwrap.last_report
    assert "'Horizon'" in text and "gap" in text
    object_mode()
    with pytest.raises(ConstraintError, match="'Horizon' has a gap"):
        storage.validate(ob.data, storage.read_constraints(ob.data)[0])


def test_vanished_attribute_is_reported(scene):
    ob = marked_grid()
    me = ob.data
    me.attributes.remove(me.attributes[me.constrained_unwrap.constraints[0].attribute])
    constraints, notes = storage.read_constraints(me)
    assert [c.name for c in constraints] == ["Keep Region"]
    assert any("'Straight' skipped" in n for n in notes)
    me.constrained_unwrap.constraints[0].enabled = False     # disabled: not an error
    assert [c.name for c in storage.read_constraints(me)[0]] == ["Keep Region"]
