"""The constraints demo (tools/demo_constraints.py): the loops it marks on the camel head and
what its pictures compare (ours holds the three constraints, Blender's unwrap + Straighten
only the line)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import demo_constraints as demo  # noqa: E402

from meshgen import disc  # noqa: E402


def _signed_area(P):
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_disc_loop_is_one_counter_clockwise_loop_without_ears():
    V, F = disc(rings=10)
    dist = np.linalg.norm(V[:, :2], axis=1)
    loop = demo.disc_loop(F, dist, 0.55)
    assert loop is not None and len(np.unique(loop)) == len(loop) >= 12
    assert _signed_area(V[loop, :2]) > 0          # the faces are on its left
    # consecutive loop vertices share a mesh edge, and no triangle has two loop edges
    E = {tuple(sorted(e)) for f in F for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    ring = set()
    for a, b in zip(loop, np.roll(loop, -1)):
        assert tuple(sorted((a, b))) in E
        ring.add(tuple(sorted((a, b))))
    per_face = [sum(tuple(sorted(e)) in ring for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])))
                for f in F]
    assert max(per_face) <= 1


@pytest.fixture(scope="module")
def camel():
    V, F = demo.read_demo_mesh()
    return V, F, demo.demo_constraints(V, F)


def test_demo_constraints_on_the_camel_head(camel):
    V, F, (line, circle, rect) = camel
    E, count = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]),
                                 axis=1), axis=0, return_counts=True)
    boundary = set(E[count == 1].ravel().tolist())
    assert len(line.vertices) - 1 >= 30 // 3
    ring = np.concatenate([s[:-1] for s in rect.sides])
    for s, t in zip(rect.sides, rect.sides[1:] + rect.sides[:1]):
        assert s[-1] == t[0]                       # each side starts where the last ended
    groups = [set(line.vertices.tolist()), set(circle.vertices.tolist()), set(ring.tolist())]
    for i in range(3):
        assert not groups[i] & boundary
        for j in range(i + 1, 3):
            assert not groups[i] & groups[j]
    sizes = [len(s) - 1 for s in rect.sides]
    assert max(sizes) - min(sizes) <= 1            # four equal stretches of the loop


def test_pictures_show_the_constraints_and_the_legend(camel):
    V, F, constraints = camel
    rng = np.random.default_rng(0)
    UV = demo.normalised(V[:, :2] + 1e-3 * rng.standard_normal((len(V), 2)), F)
    img = np.asarray(demo.layout_picture(V, F, UV, constraints, "title"))
    assert img.shape == (demo.LAYOUT_SIZE + 30, demo.LAYOUT_SIZE, 3)
    for colour in demo.COLOURS.values():
        assert (img == colour).all(axis=2).sum() > 50
    key = np.asarray(demo.legend(600))
    ramp = key[17, 13:211, 0].astype(int)          # the grey ramp, light to dark
    assert ramp[0] >= 243 and ramp[-1] <= 92 and np.all(np.diff(ramp) <= 0)


@pytest.mark.slow
@pytest.mark.blender
def test_ours_holds_the_three_constraints_blender_straighten_only_the_line(camel):
    pytest.importorskip("bpy")
    sys.path.insert(0, str(demo.REPO / "benchmarks"))
    from straighten import blender_straighten
    from constrained_unwrap.solve import solve_island
    from constrained_unwrap.constraints.verify import TOLERANCE
    V, F, constraints = camel
    ours, _ = solve_island("ARAP", V, F, constraints=constraints)
    _, blender = blender_straighten(V, F, constraints[0].vertices, method="ANGLE_BASED")
    o, b = demo.measure(V, F, ours, constraints), demo.measure(V, F, blender, constraints)
    assert max(o["line"], o["circle"], o["rectangle"]) <= TOLERANCE
    # Straighten puts the line's UVs on a segment, stored as float32
    assert b["line"] <= 1e-6
    # a loop left as the unwrap made it: 10 % off a circle and a rectangle at least
    assert b["circle"] > 0.1 and b["rectangle"] > 0.1
