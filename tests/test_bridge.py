"""Bridge round trips on real Blender meshes (bpy module, background)."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

from constrained_unwrap import compat  # noqa: E402
from constrained_unwrap.bridge import mesh_data  # noqa: E402
from constrained_unwrap.unwrap import UnwrapSettings, solve_mesh, write_solution  # noqa: E402


def ngon_grid(nx=6, ny=4):
    """Quad grid on a gently curved sheet with some quads merged into n-gons.

    Returns (positions, polygons); polygons 0 and 1 are a hexagon and an octagon-free pentagon
    with a vertex on one side (collinear corners).
    """
    x, y = np.meshgrid(np.arange(nx + 1, dtype=float), np.arange(ny + 1, dtype=float))
    P = np.stack([x.ravel(), y.ravel(), 0.05 * (x.ravel() - 3) ** 2], axis=1)
    vid = lambda i, j: j * (nx + 1) + i  # noqa: E731
    polys = [
        # hexagon over quads (0,0) and (1,0)
        [vid(0, 0), vid(1, 0), vid(2, 0), vid(2, 1), vid(1, 1), vid(0, 1)],
    ]
    for j in range(ny):
        for i in range(nx):
            if j == 0 and i < 2:
                continue
            polys.append([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)])
    return P, polys, vid


def make_object(P, polys, name="mesh", uv=True):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(p) for p in P], [], [tuple(f) for f in polys])
    me.update()
    if uv:
        layer = me.uv_layers.new(name="UVMap")
        rng = np.random.default_rng(0)
        layer.uv.foreach_set("vector", rng.random(2 * len(me.loops)).astype(np.float32))
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def edge_index(me, a, b):
    ev = np.zeros(2 * len(me.edges), np.int32)
    me.edges.foreach_get("vertices", ev)
    ev = np.sort(ev.reshape(-1, 2), axis=1)
    return int(np.flatnonzero((ev == sorted((a, b))).all(axis=1))[0])


def set_seams(me, pairs):
    seams = np.zeros(len(me.edges), bool)
    for a, b in pairs:
        seams[edge_index(me, a, b)] = True
    me.edges.foreach_set("use_seam", seams)


def uv_bytes(me):
    return mesh_data.read_uv(me).copy()


def snapshot(me):
    """Bytes of everything write_solution must not touch."""
    layer = me.uv_layers.active
    state = {"attributes": sorted(a.name for a in me.attributes)}
    for coll, attr in ((me.polygons, "select"), (me.vertices, "select"), (me.edges, "select")):
        buf = np.zeros(len(coll), bool)
        coll.foreach_get(attr, buf)
        state[f"{attr}:{len(coll)}"] = buf.tobytes()
    state["pins"] = compat.read_uv_pins(me, layer).tobytes()
    state.update(compat.uv_selection_state(me, layer))
    return state


@pytest.fixture
def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield bpy.context.scene


def test_round_trip_ngons_seams_pins(scene):
    P, polys, vid = ngon_grid()
    ob = make_object(P, polys)
    me = ob.data
    # a seam along x = 3 from bottom to top: two islands
    set_seams(me, [(vid(3, j), vid(3, j + 1)) for j in range(4)])
    # select everything except the top-right quad
    face_select = np.ones(len(me.polygons), bool)
    face_select[-1] = False
    me.polygons.foreach_set("select", face_select)
    # pin every loop of two vertices of the left island
    layer = me.uv_layers.active
    corner_verts = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", corner_verts)
    pins = np.isin(corner_verts, [vid(0, 0), vid(0, 4)])
    compat.write_uv_pins(me, layer, pins)
    # the pinned loops of one vertex share their UV (as the UV editor keeps them)
    uv = mesh_data.read_uv(me)
    uv[corner_verts == vid(0, 0)] = (0.1, 0.2)
    uv[corner_verts == vid(0, 4)] = (0.1, 0.9)
    mesh_data.write_uv(me, uv)

    before_uv = uv_bytes(me)
    before = snapshot(me)
    sol = solve_mesh(me, UnwrapSettings(method="LSCM", placement="PACK"))
    after_solve_uv = uv_bytes(me)
    assert after_solve_uv.tobytes() == before_uv.tobytes()   # solve_mesh writes nothing
    write_solution(me, sol)
    after_uv = uv_bytes(me)

    assert len(sol.islands) == 2
    assert sol.metrics["flipped"] == 0
    assert snapshot(me) == before           # selection, pins, UV selection, attribute set
    loop_face = np.repeat(np.arange(len(me.polygons)), [len(p) for p in polys])
    unselected = ~face_select[loop_face]
    np.testing.assert_array_equal(sol.loop_mask, ~unselected)
    assert after_uv[unselected].tobytes() == before_uv[unselected].tobytes()
    assert after_uv[pins].tobytes() == before_uv[pins].tobytes()
    changed = np.any(after_uv != before_uv, axis=1)
    assert np.all(changed[~unselected & ~pins])
    # the pinned island is conformal and exactly through its pins; pins are 0.7 apart in v
    left = sol.islands[0]
    assert left.info.pins.size == 2
    # loops of one mesh vertex share their UV inside an island; on the seam (x = 3) there
    # are exactly two UVs per vertex, one per island
    for v in range(len(P)):
        loops = np.flatnonzero((corner_verts == v) & ~unselected)
        if len(loops):
            distinct = {after_uv[k].tobytes() for k in loops}
            assert len(distinct) == (2 if P[v, 0] == 3 else 1), v
    # the unpinned right island was packed into the unit square
    right = sol.islands[1]
    assert right.UV.min() >= 0 and right.UV.max() <= 1
    # IslandSolution UVs are what was written (float32 rounding only)
    k = np.flatnonzero(~unselected & ~pins)
    expected = sol.loop_uv[k].astype(np.float32)
    assert after_uv[k].tobytes() == expected.tobytes()


def test_write_creates_uv_map_and_touches_only_masked(scene):
    P, polys, vid = ngon_grid(3, 2)
    ob = make_object(P, polys, uv=False)
    me = ob.data
    assert len(me.uv_layers) == 0
    sol = solve_mesh(me, UnwrapSettings(), face_mask=np.ones(len(me.polygons), bool))
    assert len(me.uv_layers) == 0                 # solving creates nothing
    write_solution(me, sol)
    assert [layer.name for layer in me.uv_layers] == ["UVMap"]
    assert compat.read_uv_pins(me, me.uv_layers.active).sum() == 0
    assert not any(a.name.startswith(".pn.") for a in me.attributes)
    uv = mesh_data.read_uv(me)
    assert uv.min() >= 0 and uv.max() <= 1 and sol.metrics["flipped"] == 0


def test_uv_vertex_selection_written_and_read_back_through_one_attribute(scene):
    """compat's writer and reader agree on every version, writing twice keeps one attribute
    (5.0: no ``.uv_select_vert.001`` twin)."""
    P, polys, _ = ngon_grid(3, 2)
    me = make_object(P, polys).data
    names = {a.name for a in me.attributes}
    for seed in (1, 2):                    # the second write finds the attribute there
        flags = np.random.default_rng(seed).random(len(me.loops)) < 0.4
        compat.write_uv_vertex_selection(me, me.uv_layers.active, flags)
        got = compat.read_uv_vertex_selection(me, me.uv_layers.active)
        assert got.tobytes() == flags.tobytes()
    assert not any(n.endswith(".001") for n in {a.name for a in me.attributes} - names)


def test_read_mesh_arrays_match_blender(scene):
    P, polys, vid = ngon_grid(3, 2)
    me = make_object(P, polys).data
    arrays = mesh_data.read_mesh(me)
    np.testing.assert_array_equal(arrays.face_sizes, [len(p) for p in polys])
    np.testing.assert_array_equal(arrays.corner_verts, np.concatenate(polys))
    np.testing.assert_allclose(arrays.positions, P, atol=1e-6)
    assert arrays.corner_tris.shape == (sum(len(p) - 2 for p in polys), 3)
    # each loop-triangle's corners belong to its polygon
    np.testing.assert_array_equal(
        np.repeat(np.arange(len(polys)), [len(p) for p in polys])[arrays.corner_tris],
        np.repeat(arrays.tri_faces[:, None], 3, axis=1))


def _pinned_grid(pinned_vertices):
    P, polys, vid = ngon_grid(4, 3)
    me = make_object(P, polys).data
    layer = me.uv_layers.active
    corner_verts = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", corner_verts)
    pins = np.isin(corner_verts, [vid(*v) for v in pinned_vertices])
    compat.write_uv_pins(me, layer, pins)
    uv = mesh_data.read_uv(me)
    for k, v in enumerate(pinned_vertices):
        uv[corner_verts == vid(*v)] = (0.25 + 0.5 * k, 0.5)
    mesh_data.write_uv(me, uv)
    return me, pins


def test_single_pin_stays_and_warns(scene):
    me, pins = _pinned_grid([(0, 0)])
    before = uv_bytes(me)
    # LSCM needs two pins (scale and rotation are free): it picks a second one and says so
    sol = solve_mesh(me, UnwrapSettings(method="LSCM", placement="PACK"))
    write_solution(me, sol)
    after = uv_bytes(me)
    assert after[pins].tobytes() == before[pins].tobytes()
    assert any("one UV pin" in w for w in sol.warnings)
    assert sol.islands[0].info.pins.size == 2 and sol.metrics["flipped"] == 0
    # ARAP fixes rotation and scale itself: the one pin is all it holds
    sol = solve_mesh(me, UnwrapSettings(method="ARAP", placement="PACK"))
    write_solution(me, sol)
    assert uv_bytes(me)[pins].tobytes() == before[pins].tobytes()
    assert not any("one UV pin" in w for w in sol.warnings)
    assert sol.islands[0].info.pins.size == 1 and sol.metrics["flipped"] == 0


def test_use_pins_off_ignores_pins(scene):
    me, pins = _pinned_grid([(0, 0), (4, 3)])
    sol = solve_mesh(me, UnwrapSettings(placement="PACK", use_pins=False))
    write_solution(me, sol)
    after = uv_bytes(me)
    # packed into the unit square with the margin, pins moved with everything else
    assert after.min() >= 0.001 - 1e-7 and after.max() <= 0.999 + 1e-7
    assert not np.allclose(after[pins], (0.25, 0.5))
    assert compat.read_uv_pins(me, me.uv_layers.active).tobytes() == pins.tobytes()


def test_in_place_without_previous_uvs_falls_back_to_pack(scene):
    P, polys, vid = ngon_grid(3, 2)
    me = make_object(P, polys).data
    mesh_data.write_uv(me, np.zeros((len(me.loops), 2)))
    sol = solve_mesh(me, UnwrapSettings(placement="IN_PLACE"))
    assert any("packed instead" in w for w in sol.warnings)
    uv = sol.loop_uv
    assert uv.min() >= 0.001 - 1e-12 and uv.max() <= 0.999 + 1e-12


def test_packed_islands_share_texel_density(scene):
    P, polys, vid = ngon_grid(6, 4)
    me = make_object(P, polys).data
    # seam at x = 2 makes a narrow and a wide island of different 3D area
    set_seams(me, [(vid(2, j), vid(2, j + 1)) for j in range(4)])
    sol = solve_mesh(me, UnwrapSettings(placement="PACK", margin=0.01),
                     face_mask=np.ones(len(me.polygons), bool))
    assert len(sol.islands) == 2
    density = np.array(sol.metrics["texel_density"])
    assert abs(density[0] / density[1] - 1) < 1e-12
    assert sol.metrics["flipped"] == 0 and not sol.metrics["boundary_overlap"]
    allp = np.vstack([isl.UV for isl in sol.islands])
    assert allp.min() >= 0.01 * (1 - 1e-9) and allp.max() <= 0.99 * (1 + 1e-9)


def _blender_arrays(P, polys):
    me = bpy.data.meshes.new("tris")
    try:
        me.from_pydata([tuple(p) for p in P], [], [tuple(f) for f in polys])
        me.update()
        return mesh_data.read_mesh(me)
    finally:
        bpy.data.meshes.remove(me)


def test_polygon_arrays_are_what_blender_holds():
    """A mesh file's arrays built without Blender (bridge.arrays) equal Blender's for
    triangles and quads: float32 positions, corners, the quad split (convex, concave and
    folded quads, where Blender splits along 1-3) and edges that pair the same corners."""
    from constrained_unwrap.bridge.arrays import polygon_arrays
    rng = np.random.default_rng(3)
    n = 200
    P = rng.normal(size=(4 * n + 3, 3)) * [1.0, 1.0, 0.3]
    polys = [list(range(4 * k, 4 * k + 4)) for k in range(n)] + [[4 * n, 4 * n + 1, 4 * n + 2]]
    sizes = np.array([len(f) for f in polys])
    ours = polygon_arrays(P, sizes, np.concatenate(polys))
    theirs = _blender_arrays(P, polys)
    # the sample holds quads of both splits: first triangle (0,1,2) and (0,1,3)
    first = theirs.corner_tris[0:2 * n:2] - 4 * np.arange(n)[:, None]
    split_13 = np.count_nonzero((first == [0, 1, 3]).all(axis=1))
    assert 0 < split_13 < n
    np.testing.assert_array_equal(ours.positions, theirs.positions)
    for key in ("face_sizes", "loop_start", "corner_verts", "corner_tris", "tri_faces",
                "face_select", "pins"):
        np.testing.assert_array_equal(getattr(ours, key), getattr(theirs, key), err_msg=key)
    # edge numbers differ; the corners each edge joins are the same
    pairs = {tuple(np.flatnonzero(ours.corner_edges == e)) for e in range(ours.seams.size)}
    assert pairs == {tuple(np.flatnonzero(theirs.corner_edges == e))
                     for e in range(theirs.seams.size)}
    assert ours.uv is None and theirs.uv is None and not theirs.seams.any()
