"""Our LSCM against Blender's own CONFORMAL unwrap of the same mesh, computed here."""
import sys
from pathlib import Path

import pytest

from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.metrics import distortion

from meshgen import real_mesh

pytestmark = pytest.mark.blender

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from blender_peers import blender_unwrap  # noqa: E402  (the benchmark's peer runner)


@pytest.mark.parametrize("name", [pytest.param("camelhead.off", marks=pytest.mark.slow),
                                  pytest.param("face.obj", marks=pytest.mark.slow),
                                  "lion.off", "halftunnel.off"])
def test_no_flips_and_at_least_as_conformal_as_blender(name):
    V, F = real_mesh(name)
    ours = distortion(V, F, solve_island("LSCM", V, F)[0])
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    theirs = distortion(V, F, blender_unwrap(V, F, "CONFORMAL")[0])
    print(name, "ours", ours["conformal_mean"], ours["flipped"],
          "Blender", theirs["conformal_mean"], theirs["flipped"])
    assert ours["flipped"] == 0
    assert not ours["boundary_overlap"]
    assert ours["conformal_mean"] <= theirs["conformal_mean"]
