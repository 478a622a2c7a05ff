"""PACK through Blender's packer, measured on the UVs it writes (operators/pack.py): an
exact-mode island keeps its true scale, a set texel density stays uniform, islands kept by
their pins are obstacles, and the stored status is what a fresh check of the mesh says."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

from constrained_unwrap import compat, pipeline, texel  # noqa: E402
from constrained_unwrap.bridge import mesh_data  # noqa: E402
from constrained_unwrap.bridge.meshio import read_mesh  # noqa: E402

from meshgen import mesh_path, stored_uv  # noqa: E402
from test_constraint_storage import select_path  # noqa: E402

# float32 storage moves a coordinate u by up to 2^-24 |u|; lengths, areas and densities
# measured on stored UVs in [0, 1] carry a few of those relative to the island's size
F32 = 2.0 ** -24


def lion(cuts: int = 6):
    """lion.off as a Blender object in Edit Mode, all faces selected, cut into islands by
    seams between ``cuts`` slabs of faces across its longest axis (by face centre); UVs
    from Blender's unwrap."""
    mesh = read_mesh(mesh_path("lion.off"))
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    polys = [mesh.corner_verts[s:s + k].tolist() for s, k in zip(starts, mesh.face_sizes)]
    me = bpy.data.meshes.new("lion")
    me.from_pydata([tuple(p) for p in mesh.V], [], polys)
    me.update()
    me.uv_layers.new(name="UVMap")
    axis = int(np.argmax(np.ptp(mesh.V, axis=0)))
    centre = np.array([mesh.V[p, axis].mean() for p in polys])
    lo_c, hi_c = centre.min(), centre.max()
    band = np.minimum(((centre - lo_c) / (hi_c - lo_c) * cuts).astype(int), cuts - 1)
    fe = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("edge_index", fe)
    face_of_loop = np.repeat(np.arange(len(polys)), mesh.face_sizes)
    lo = np.full(len(me.edges), cuts), np.full(len(me.edges), -1)
    np.minimum.at(lo[0], fe, band[face_of_loop])
    np.maximum.at(lo[1], fe, band[face_of_loop])
    me.edges.foreach_set("use_seam", lo[0] != lo[1])
    ob = bpy.data.objects.new("lion", me)
    bpy.context.scene.collection.objects.link(ob)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    bpy.ops.uv.unwrap(margin=0.01)
    return ob


def arrays_of(ob):
    bpy.ops.object.mode_set(mode='OBJECT')
    try:
        return mesh_data.read_mesh(ob.data)
    finally:
        bpy.ops.object.mode_set(mode='EDIT')


def islands_of(ob):
    """The UV islands (enforce.uv_islands) of all faces, as stored."""
    return texel.islands_with_areas(arrays_of(ob), np.ones(len(ob.data.polygons), bool))[0]


def interior_path(ob, island, n: int = 12):
    """A shortest edge path of about ``n`` edges between interior vertices of ``island``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra
    from constrained_unwrap.solvers.mesh import MeshGeometry
    geo = MeshGeometry(island.V, island.F)
    boundary = np.unique(geo.boundary_halfedges) if len(geo.boundary_halfedges) else []
    inner = np.setdiff1d(np.arange(len(island.V)), boundary)
    E = np.concatenate([island.F[:, [0, 1]], island.F[:, [1, 2]], island.F[:, [2, 0]]])
    ok = np.isin(E, inner).all(axis=1)
    E = E[ok]
    w = np.linalg.norm(island.V[E[:, 0]] - island.V[E[:, 1]], axis=1)
    G = coo_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                   shape=(len(island.V),) * 2).tocsr()
    hops = dijkstra(G, unweighted=True, indices=inner[0])
    end = inner[np.argmin(np.abs(np.where(np.isfinite(hops[inner]), hops[inner], 1e9) - n))]
    _, pred = dijkstra(G, indices=inner[0], return_predecessors=True)
    path = [int(end)]
    while path[-1] != inner[0]:
        path.append(int(pred[path[-1]]))
    return [int(island.vert_index[v]) for v in path[::-1]]


def vertex_uv(ob, verts):
    uv = stored_uv(ob).astype(np.float64)
    cv = np.zeros(len(ob.data.loops), np.int32)
    bpy.ops.object.mode_set(mode='OBJECT')
    ob.data.loops.foreach_get("vertex_index", cv)
    bpy.ops.object.mode_set(mode='EDIT')
    first = {}
    for c, v in enumerate(cv):
        first.setdefault(v, c)
    return uv[[first[v] for v in verts]]


def fresh_status(ob):
    """Status, problems and residuals of the mesh's stored UVs checked from scratch: its
    islands split again, its stored constraints resolved again, exact-mode constraints
    against their true scale (placement factor 1)."""
    from constrained_unwrap.bridge.islands import build_islands
    a = arrays_of(ob)
    mask = np.ones(len(a.face_sizes), bool)
    isl = build_islands(a.positions, a.face_sizes, a.corner_verts, a.corner_edges, a.seams,
                        mask, a.corner_tris, a.tri_faces).islands
    bpy.ops.object.mode_set(mode='OBJECT')
    cons = pipeline.island_constraints(isl, None, len(a.positions), len(a.face_sizes), [],
                                       ob.data)
    bpy.ops.object.mode_set(mode='EDIT')
    return pipeline.verify_islands(a.uv.astype(np.float64),
                                   [(i, c, 1.0) for i, c in zip(isl, cons)])


def reported():
    props = bpy.context.scene.constrained_unwrap
    return (props.last_status, [p for p in props.last_problems.split("\n") if p],
            {r.name: (r.residual, r.satisfied) for r in props.last_residuals})


def mark_exact_line(ob, scale):
    """A free-direction straight line of mode exact on an interior path of the first island;
    returns its vertices."""
    path = interior_path(ob, islands_of(ob)[0])
    select_path(ob, path)
    assert bpy.ops.uv.cu_mark_straight(direction='FREE') == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    item = ob.data.constrained_unwrap.constraints[0]
    item.mode, item.scale = 'exact', scale
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    return path


@pytest.mark.slow
def test_exact_island_keeps_true_scale_through_blender_pack(scene):
    ob = lion()
    V = np.array([v.co for v in ob.data.vertices])
    scale = 0.25 / float(np.ptp(V, axis=0).max())
    path = mark_exact_line(ob, scale)
    assert bpy.ops.uv.constrained_unwrap(method='ARAP', packer='SHELF') == {'FINISHED'}
    shelf = np.array(texel.measure_arrays(arrays_of(ob), 1024)["islands"])
    assert bpy.ops.uv.constrained_unwrap(method='ARAP', packer='BLENDER') == {'FINISHED'}
    P = vertex_uv(ob, path)
    uv_len = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    d3 = np.linalg.norm(np.diff(V[path], axis=0), axis=1).sum()
    # the written line has the asked-for absolute length: UV = 3D x scale (ARAP solves it
    # to 1e-10; float32 storage adds ~2^-24 per coordinate at most, relative to the length)
    assert abs(uv_len / (d3 * scale) - 1) < 1e-6 + 8 * F32 * len(path) / uv_len
    status, problems, residuals = reported()
    fresh = fresh_status(ob)
    assert status == fresh[0]
    assert [p for p in problems if "0-1 square" not in p] == fresh[1]
    for r in fresh[2]:
        got, sat = residuals[r["name"]]
        assert sat == r["satisfied"] and abs(got - r["residual"]) <= 1e-6
    assert residuals["Straight"][1]
    # the free islands share one factor against the shelf's layout (packed without
    # Blender's rescaling), so they keep one texel density among themselves
    after = np.array(texel.measure_arrays(arrays_of(ob), 1024)["islands"])
    free = np.ones(len(after), bool)
    free[0] = False
    ratio = after[free] / shelf[free]
    assert np.ptp(ratio) / ratio.mean() < 1e-5
    uv = stored_uv(ob)
    assert (uv.min() >= 0 and uv.max() <= 1) == (not any("0-1 square" in p for p in problems))
    assert uv.min() >= 0 and uv.max() <= 1


@pytest.mark.slow
def test_exact_island_too_large_for_the_square_is_degraded_not_shrunk(scene):
    ob = lion()
    V = np.array([v.co for v in ob.data.vertices])
    scale = 3.0 / float(np.ptp(V, axis=0).max())        # the island alone is wider than 1
    path = mark_exact_line(ob, scale)
    assert bpy.ops.uv.constrained_unwrap(method='ARAP', packer='BLENDER') == {'FINISHED'}
    P = vertex_uv(ob, path)
    uv_len = np.linalg.norm(np.diff(P, axis=0), axis=1).sum()
    d3 = np.linalg.norm(np.diff(V[path], axis=0), axis=1).sum()
    assert abs(uv_len / (d3 * scale) - 1) < 1e-6 + 8 * F32 * 3 * len(path) / uv_len
    status, problems, _ = reported()
    assert status == "degraded"
    assert any("outside the 0-1 square" in p and "exact scale" in p for p in problems)
    assert [p for p in problems if "0-1 square" not in p] == fresh_status(ob)[1]


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["CONCAVE", "AABB"])
def test_pack_at_set_density_keeps_every_island_at_it(scene, shape):
    ob = lion()
    D, N = 40.0, 1024
    assert bpy.ops.uv.constrained_unwrap(method='LSCM', packer='BLENDER', shape_method=shape,
                                         texel_density=D, texture_size=N) == {'FINISHED'}
    d = np.array(texel.measure_arrays(arrays_of(ob), N)["islands"])
    assert len(d) >= 6
    assert np.all(np.abs(d / D - 1) < 0.01), d
    uv = stored_uv(ob)
    status, problems, _ = reported()
    inside = uv.min() >= 0 and uv.max() <= 1
    assert inside == (not any("outside the 0-1 square" in p for p in problems))


@pytest.mark.slow
def test_pack_at_density_too_high_to_fit_is_named(scene):
    ob = lion()
    D, N = 4000.0, 1024
    assert bpy.ops.uv.constrained_unwrap(method='LSCM', packer='BLENDER',
                                         texel_density=D, texture_size=N) == {'FINISHED'}
    d = np.array(texel.measure_arrays(arrays_of(ob), N)["islands"])
    assert np.all(np.abs(d / D - 1) < 0.01)            # never shrunk silently
    status, problems, _ = reported()
    assert status == "degraded"
    assert any("outside the 0-1 square" in p and "texel density" in p for p in problems)
    assert stored_uv(ob).max() > 1


def test_no_exact_no_density_packs_with_blender_scale():
    """Without exact-mode islands or a density the call keeps Blender's scale (the default)."""
    from constrained_unwrap.operators.pack import call_options
    from types import SimpleNamespace as NS
    sol = NS(islands=[NS(packed=True, locked=False)])
    kwargs, notes = call_options([(None, sol)], {"margin": 0.001}, keep_scale=False)
    assert kwargs.get("scale", True) is True and not notes
    kwargs, _ = call_options([(None, sol)], {"margin": 0.001}, keep_scale=True)
    assert kwargs["scale"] is False


def _triangles_overlap(A, B) -> int:
    """Pairs of 2D triangles, one of A (m,3,2) and one of B (k,3,2), that overlap with
    positive area: bounding boxes first, then the separating-axis test over the pair's six
    edge normals (touching, within 1e-6 of the normal's length, counts as apart)."""
    alo, ahi, blo, bhi = A.min(1), A.max(1), B.min(1), B.max(1)
    i, j = np.nonzero(np.all(alo[:, None] < bhi[None], -1) & np.all(ahi[:, None] > blo[None], -1))
    if not len(i):
        return 0
    P, Q = A[i], B[j]                                                   # (p,3,2) each
    overlap = np.ones(len(i), bool)
    for T in (P, Q):
        e = np.roll(T, -1, axis=1) - T
        normals = np.stack([-e[..., 1], e[..., 0]], axis=-1)            # (p,3,2)
        for k in range(3):
            n = normals[:, k]
            pa, pb = np.einsum("pjd,pd->pj", P, n), np.einsum("pjd,pd->pj", Q, n)
            eps = 1e-6 * np.linalg.norm(n, axis=-1)
            overlap &= ~((pa.max(1) <= pb.min(1) + eps) | (pb.max(1) <= pa.min(1) + eps))
    return int(overlap.sum())


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["AABB", "CONCAVE"])
def test_pinned_island_is_an_obstacle(scene, shape):
    """An island whose UVs are all pinned, moved into the middle of the square, keeps its
    bytes; Blender packs the others around it: no other island overlaps it (AABB: not even
    its bounding box)."""
    ob = lion()
    me = ob.data
    bpy.ops.object.mode_set(mode='OBJECT')
    arrays = mesh_data.read_mesh(me)
    isl = texel.islands_with_areas(arrays, None)
    first = isl[0][0]
    uv = mesh_data.read_uv(me).copy()
    c = uv[first.corners].astype(np.float64)
    uv[first.corners] = (c - c.mean(0)) / np.ptp(c, axis=0).max() * 0.35 + 0.5
    mesh_data.write_uv(me, uv)
    pins = np.zeros(len(me.loops), bool)
    pins[first.corners] = True
    compat.write_uv_pins(me, me.uv_layers.active, pins)
    before = mesh_data.read_uv(me).copy()
    bpy.ops.object.mode_set(mode='EDIT')
    assert bpy.ops.uv.constrained_unwrap(method='LSCM', packer='BLENDER',
                                         shape_method=shape) == {'FINISHED'}
    after = stored_uv(ob)
    assert after[first.corners].tobytes() == before[first.corners].tobytes()
    lo, hi = after[first.corners].min(0), after[first.corners].max(0)
    a = arrays_of(ob)
    tri_uv = a.uv.astype(np.float64)[a.corner_tris]                  # (T,3,2)
    tri_face = a.tri_faces
    pinned_faces = np.zeros(len(a.face_sizes), bool)
    pinned_faces[first.face_index] = True
    mine, others = tri_uv[pinned_faces[tri_face]], tri_uv[~pinned_faces[tri_face]]
    assert not np.array_equal(after[~pins], before[~pins])           # the others were packed
    if shape == "AABB":
        olo, ohi = others.min(axis=1), others.max(axis=1)
        overlap = np.all(olo < hi - 1e-6, axis=1) & np.all(ohi > lo + 1e-6, axis=1)
        assert not overlap.any()
    else:
        assert _triangles_overlap(mine, others) == 0
        assert _triangles_overlap(mine, mine[::-1]) > 0           # the test sees overlaps
    bpy.ops.object.mode_set(mode='OBJECT')
    assert np.array_equal(compat.read_uv_pins(me, me.uv_layers.active), pins)
    bpy.ops.object.mode_set(mode='EDIT')


@pytest.mark.parametrize("density", [-1.0, -1e-3])
def test_bad_pack_density_named_error_uvs_unchanged(scene, density):
    from test_texel_operators import halftunnel
    ob = halftunnel()
    before = stored_uv(ob).tobytes()
    with pytest.raises(RuntimeError, match="texel density .* not positive"):
        bpy.ops.uv.constrained_unwrap(method='LSCM', packer='BLENDER', texel_density=density)
    assert stored_uv(ob).tobytes() == before
    assert bpy.context.scene.constrained_unwrap.last_status == "failed"
