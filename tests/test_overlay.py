"""The overlay's geometry: what it would draw for each constraint, read from the edit mesh.

Drawing itself needs a GPU context (none in background mode, where the handlers return at
once); the geometry it draws is computed here and checked against the marked members.
"""
import bpy
import numpy as np
import pytest

from test_operator import edit, grid, make_object  # noqa: F401

pytestmark = pytest.mark.blender


def test_overlay_geometry_is_the_marked_members(scene):
    from constrained_unwrap import overlay
    from constrained_unwrap.bridge import constraint_storage
    P, polys = grid()
    ob = make_object(P, polys)
    ev = constraint_storage.edge_vertices(ob.data)
    row = np.arange(1, 5) + 6
    on_row = np.isin(ev, row).all(axis=1)
    constraint_storage.add_constraint(ob.data, "line", name="row", mask=on_row)
    faces = np.zeros(len(polys), dtype=bool)
    faces[[0, 1]] = True
    constraint_storage.add_constraint(ob.data, "keep_region", name="corner", mask=faces)
    overlay.remember_masks(ob.data)          # what the mark operators do (used on 4.2)
    edit(ob)
    overlay._cache.clear()
    (c1, uv_seg, seg, uv_tri1, tri1), (c2, uv_seg2, seg2, uv_tri, tri) = overlay._geometry(ob)
    # the line: one 3D segment per marked edge, with the marked edges' end points
    got = {tuple(sorted(map(tuple, np.round(s, 6)))) for s in seg}
    want = {tuple(sorted(map(tuple, np.round(P[e], 6)))) for e in ev[on_row]}
    assert got == want and len(seg) == on_row.sum()
    # one UV segment per face corner along the marked edges (each interior edge has 2 faces)
    assert len(uv_seg) == 2 * on_row.sum()
    # the region: two quads, two triangles each, in 3D and in UV
    assert tri.shape == (4, 3, 3) and uv_tri.shape == (4, 3, 2)
    assert len(seg2) == 0 and len(tri1) == 0
    assert c1 != c2                                        # each constraint its own colour
    bpy.ops.object.mode_set(mode="OBJECT")
