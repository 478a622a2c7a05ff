"""A straight interior chain: our constrained LSCM against Blender's unwrap + UV > Align >
Straighten on the same chain (the post-hoc way), on real meshes (benchmarks/straighten.py).

Straightness is max distance to the fitted line / chain length. Ours is measured in float64
before any float32 write and must be <= 1e-8 (the core solver's tolerance for a hard line);
Straighten's is measured as Blender stores it, in float32, where it lands around 1e-7
(float32 rounding of UVs of size ~1 over chains of length ~0.5), so ours is at least as
straight. Distortion: ours must be lower than every post-hoc result, over the whole mesh and
over the chain's 2-ring where the post-snap damage concentrates, with no more flips
(Blender CONFORMAL and ANGLE_BASED, each followed by Straighten).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from meshgen import real_mesh

pytestmark = pytest.mark.blender

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import straighten  # noqa: E402

STRAIGHT = 1e-8


@pytest.fixture(scope="module")
def bpy_scene():
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy


def test_chain_is_an_interior_shortest_path():
    V, F = real_mesh("camelhead.off")
    chain = straighten.interior_chain(V, F)
    E, count = straighten._edges(F)
    key = set(map(tuple, E.tolist()))
    assert len(chain) - 1 >= 30 and len(np.unique(chain)) == len(chain)
    assert all(tuple(sorted(p)) in key for p in zip(chain[:-1].tolist(), chain[1:].tolist()))
    assert not np.isin(chain, E[count == 1]).any()
    # the 2-ring contains every face at a chain vertex and more
    ring = straighten.ring_faces(F, chain)
    at_chain = np.isin(F, chain).any(axis=1)
    assert ring[at_chain].all() and ring.sum() > at_chain.sum()


def test_straightness_measure():
    t = np.linspace(0, 1, 11)
    UV = np.column_stack([t, 2 * t + 1])
    chain = np.arange(11)
    assert straighten.straightness(UV, chain) < 1e-15
    # The middle vertex moved by h along the normal: the fitted line keeps its direction
    # (the offset sits at the mean parameter) and moves by h/11, so the distance is 10h/11;
    # the two segments at the vertex grow to sqrt(0.05 + h^2) each.
    h = 0.01
    UV[5] += h * np.array([-2.0, 1.0]) / np.sqrt(5)
    length = 8 * 0.1 * np.sqrt(5) + 2 * np.sqrt(0.05 + h * h)
    assert straighten.straightness(UV, chain) == pytest.approx(10 * h / 11 / length, rel=1e-12)


# Measured (README table): ours wins on every count but area on all three (lion's conformal
# mean 1.416 against ANGLE_BASED + Straighten's 1.504; it was 1.517 - 1.620, a strict
# expected failure, before the reweighting rounds stopped at their fixed point).


@pytest.mark.slow
@pytest.mark.parametrize("name", ["camelhead.off", "face.obj", "lion.off"])
def test_ours_straight_and_less_distorted_than_straighten(bpy_scene, name):
    V, F = real_mesh(name)
    rows = straighten.compare(Path(name).stem, V, F, ours_straightened=False)
    print("\n" + straighten.markdown(rows))
    ours = rows[-1]
    assert ours["method"] == "ours LSCM + line"
    assert ours["chain_edges"] >= 30
    assert ours["straightness"] <= STRAIGHT
    assert ours["solver_residual"] <= STRAIGHT
    for post in rows[:-1]:
        assert post["method"].endswith("+ Straighten")
        # Straighten does straighten (float32), and ours is at least as straight
        assert post["straightness"] < 1e-6
        assert ours["straightness"] <= post["straightness"]
        assert ours["conformal_mean"] < post["conformal_mean"]
        assert ours["local_conformal_mean"] < post["local_conformal_mean"]
        assert ours["flipped"] <= post["flipped"]
