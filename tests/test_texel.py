"""Texel density get/set and Fit to Trim on real meshes (array level, no Blender)."""
import numpy as np
import pytest

from constrained_unwrap import texel, trims
from constrained_unwrap.bridge.arrays import polygon_arrays
from constrained_unwrap.bridge.meshio import read_mesh
from constrained_unwrap.solvers.lscm import lscm
from constrained_unwrap.solvers.errors import UnwrapError

from meshgen import mesh_path

# UVs are stored as float32: a coordinate u carries a rounding error up to 2^-24 |u|, so an
# island of width w far from the origin has a relative area error of order 2^-24 |u| / w.
# 1 % (the tolerance) is far above it for any island of this layout; the factor
# between islands (SELECTION) is float64 and exact to rounding.
F32 = 2.0 ** -24


def lion_split():
    """lion.off with an LSCM layout, split into UV islands of different densities: the
    corners of the first half of the faces (by index) are shifted and shrunk, so edges
    between the halves carry different UVs on their two sides; the first half is not
    connected, so this gives 27 UV islands (one large one, the rest small pieces)."""
    mesh = read_mesh(mesh_path("lion.off"))
    V, sizes, cv = mesh.V, mesh.face_sizes, mesh.corner_verts
    from constrained_unwrap.bridge.islands import triangulate
    F = triangulate(V, sizes, cv)[0]
    UV, _ = lscm(V, F)
    corner_uv = UV[cv]
    corner_face = np.repeat(np.arange(len(sizes)), sizes)
    first = corner_face < len(sizes) // 2
    corner_uv[first] = 0.4 * corner_uv[first] + 3.0
    return polygon_arrays(V, sizes, cv, corner_uv)


def stored(solution, arrays):
    out = arrays.uv.copy()
    out[solution.loop_mask] = solution.loop_uv[solution.loop_mask].astype(np.float32)
    arrays.uv = out
    return arrays


def islands_of(arrays):
    from constrained_unwrap.enforce import uv_islands
    return uv_islands(arrays, np.ones(len(arrays.face_sizes), bool)).islands


@pytest.fixture(scope="module")
def lion():
    return lion_split()


@pytest.mark.parametrize("mode", ["ISLAND", "SELECTION"])
def test_set_density_on_lion(lion, mode):
    before = texel.measure_arrays(lion, 2048)
    assert len(before["islands"]) >= 2
    assert before["max"] > 2 * before["min"]          # the shrunk half is a different density
    sol = texel.set_density_arrays(lion, 512.0, 2048, mode=mode)
    import copy
    after = texel.measure_arrays(stored(sol, copy.deepcopy(lion)), 2048)
    got = np.array(after["islands"]) if mode == "ISLAND" else np.array([after["selection"]])
    assert np.all(np.abs(got / 512.0 - 1) < 0.01)
    if mode == "SELECTION":   # one factor: the ratio between islands is kept
        r0 = before["islands"][0] / before["islands"][1]
        r1 = after["islands"][0] / after["islands"][1]
        assert abs(r1 / r0 - 1) < 0.01


def test_set_density_keeps_island_centre_and_shape(lion):
    sol = texel.set_density_arrays(lion, 100.0, 1024)
    old, new = lion.uv.astype(np.float64), sol.loop_uv
    assert sol.loop_mask.all()
    # per island a pure scale about its bounding-box centre: centres unchanged
    from constrained_unwrap.enforce import uv_islands
    for isl in uv_islands(lion, np.ones(len(lion.face_sizes), bool)).islands:
        a, b = old[isl.corners], new[isl.corners]
        ca = 0.5 * (a.min(0) + a.max(0))
        cb = 0.5 * (b.min(0) + b.max(0))
        assert np.allclose(ca, cb, atol=1e-12)
        k = np.linalg.norm(b - cb, axis=1).sum() / np.linalg.norm(a - ca, axis=1).sum()
        assert np.allclose(b - cb, k * (a - ca), atol=1e-9)


@pytest.mark.parametrize("density", [0.0, -5.0, float("nan"), float("inf")])
def test_bad_density_is_a_named_error(lion, density):
    uv = lion.uv.copy()
    with pytest.raises(texel.TexelDensityError, match="not positive"):
        texel.set_density_arrays(lion, density, 1024)
    assert np.array_equal(lion.uv, uv)


def test_bad_texture_size_is_a_named_error(lion):
    with pytest.raises(texel.TexelDensityError, match="texture size"):
        texel.set_density_arrays(lion, 512.0, 0)


def test_exact_scale_is_density_over_size():
    assert texel.exact_scale(512.0, 1024) == 0.5


RECT = (0.1, 0.6, 0.9, 0.75)


@pytest.mark.parametrize("mode", ["FIT", "HEIGHT"])
def test_fit_to_trim_inside_rectangle(lion, mode):
    sol = trims.fit_arrays(lion, RECT, scale_mode=mode)
    uv = sol.loop_uv[sol.loop_mask].astype(np.float32)       # as stored
    assert sol.loop_mask.all()
    assert uv[:, 0].min() >= np.float32(RECT[0]) and uv[:, 0].max() <= np.float32(RECT[2])
    assert uv[:, 1].min() >= np.float32(RECT[1]) and uv[:, 1].max() <= np.float32(RECT[3])
    # laid along the horizontal strip: each island longer in U than in V
    from constrained_unwrap.enforce import uv_islands
    for isl in uv_islands(lion, np.ones(len(lion.face_sizes), bool)).islands:
        ext = np.ptp(sol.loop_uv[isl.corners], axis=0)
        assert ext[0] >= ext[1]
        # the island touches the trim on two opposite sides (FIT) / fills its height (HEIGHT)
        H = RECT[3] - RECT[1]
        if mode == "HEIGHT":
            assert abs(ext[1] / H - 1) < 1e-5
        else:
            assert max(ext[0] / (RECT[2] - RECT[0]), ext[1] / H) > 1 - 1e-5


def test_fit_to_trim_keeps_shape(lion):
    """A similarity: every 3D edge's UV length scales by one factor per island."""
    sol = trims.fit_arrays(lion, RECT)
    old, new = lion.uv.astype(np.float64), sol.loop_uv
    nxt = np.arange(len(old)) + 1
    ends = np.cumsum(lion.face_sizes) - 1
    nxt[ends] = ends - lion.face_sizes + 1
    r = np.linalg.norm(new[nxt] - new, axis=1) / np.linalg.norm(old[nxt] - old, axis=1)
    for isl in islands_of(lion):
        part = r[isl.corners]
        assert np.ptp(part) / part.mean() < 1e-6


def test_fit_to_trim_vertical_strip_turns_island(lion):
    rect = (0.8, 0.0, 0.95, 1.0)
    sol = trims.fit_arrays(lion, rect)
    ext = np.ptp(sol.loop_uv, axis=0)
    assert ext[1] > ext[0]


def test_fit_to_trim_locked_island_not_turned(lion):
    n = len(islands_of(lion))
    sol = trims.fit_arrays(lion, RECT, locked=[True] * n)
    assert sol.turned == [False] * n
    # no rotation: corner UVs are old UVs scaled and translated, per island
    old, new = lion.uv.astype(np.float64), sol.loop_uv
    for isl in islands_of(lion):
        part = isl.corners
        a, b = old[part] - old[part].mean(0), new[part] - new[part].mean(0)
        k = np.sum(a * b) / np.sum(a * a)
        assert np.allclose(b, k * a, atol=1e-6 * np.abs(b).max())


def test_fit_to_trim_at_density(lion):
    import copy
    sol = trims.fit_arrays(lion, (0.0, 0.0, 1.0, 1.0), scale_mode="DENSITY", density=64.0,
                           texture_size=1024)
    after = texel.measure_arrays(stored(sol, copy.deepcopy(lion)), 1024)
    assert np.all(np.abs(np.array(after["islands"]) / 64.0 - 1) < 0.01)


def test_fit_to_trim_density_too_large_is_a_named_error(lion):
    with pytest.raises(trims.TrimError, match="larger than the trim"):
        trims.fit_arrays(lion, RECT, scale_mode="DENSITY", density=1e6, texture_size=1024)


@pytest.mark.parametrize("rect", [(0.2, 0.2, 0.2, 0.5), (0.2, 0.5, 0.6, 0.5),
                                  (0.5, 0.5, 0.1, 0.9), (0, 0, float("nan"), 1)])
def test_zero_size_trim_is_a_named_error(lion, rect):
    uv = lion.uv.copy()
    with pytest.raises(trims.TrimError):
        trims.fit_arrays(lion, rect)
    assert np.array_equal(lion.uv, uv)


def test_no_uv_map_is_an_error():
    mesh = read_mesh(mesh_path("lion.off"))
    arrays = polygon_arrays(mesh.V, mesh.face_sizes, mesh.corner_verts, None)
    with pytest.raises(UnwrapError, match="no UV map"):
        texel.measure_arrays(arrays, 1024)
