"""``--fit-surface`` in the batch (needs bpy for the batch's mesh path): the outputs and the
JSON entry of a trimmed patch whose rectangle has sides of several chains, bad options, and
a failed fit that writes nothing."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.blender
pytest.importorskip("bpy")

from constrained_unwrap import batch  # noqa: E402
from constrained_unwrap.bridge import meshio  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from meshgen import trimmed_patch  # noqa: E402


@pytest.fixture
def patch(tmp_path):
    V, F, _, sides = trimmed_patch(24, 16)
    src = tmp_path / "patch.obj"
    meshio.write_obj(src, V, np.full(len(F), 3), F.ravel())
    cons = tmp_path / "rect.json"
    cons.write_text(json.dumps({"constraints": [
        {"type": "rectangle", "name": "Sides",
         "sides": [[c.tolist() for c in s] for s in sides]}]}))
    return V, F, src, cons


def test_fit_surface_writes_preview_iges_and_the_json_entry(tmp_path, patch):
    V, F, src, cons = patch
    out = tmp_path / "out"
    rc = batch.main([str(src), "--out", str(out), "--constraints", str(cons), "--fit-surface",
                     "--tolerance", "0.002"])
    assert rc == 0
    entry = json.loads((out / "patch.json").read_text())["objects"][0]
    s = entry["surface"]
    assert set(s) >= {"degree", "control_grid", "smoothing", "rms_deviation",
                      "max_deviation", "diagonal", "trimmed_area"}
    assert s["degree"] == 3 and s["max_deviation"] <= 0.002 * s["diagonal"]
    prev = meshio.read_mesh(out / "patch.surface.obj")
    assert len(prev.V) == len(V) and np.array_equal(prev.corner_verts, F.ravel())
    # the preview moves vertices onto the surface: by at most the max deviation
    assert np.linalg.norm(prev.V - V, axis=1).max() <= s["max_deviation"] * (1 + 1e-9)
    assert (out / "patch.igs").read_text(encoding="ascii").splitlines()[-1][72] == "T"
    assert (out / "patch.obj").is_file()


def test_surface_options_need_fit_surface_and_ranges(tmp_path, patch, capsys):
    _, _, src, cons = patch
    for extra, message in [(["--degree", "2"], "--degree apply to --fit-surface only"),
                           (["--fit-surface", "--degree", "0"], "--degree must be at least 1"),
                           (["--fit-surface", "--tolerance", "0"], "--tolerance must be")]:
        with pytest.raises(SystemExit):
            batch.main([str(src), "--out", str(tmp_path / "o"), "--constraints", str(cons),
                        *extra])
        assert message in capsys.readouterr().err


def test_a_grid_the_data_cannot_support_fails_and_writes_nothing(tmp_path, patch):
    _, _, src, cons = patch
    out = tmp_path / "out"
    rc = batch.main([str(src), "--out", str(out), "--constraints", str(cons), "--fit-surface",
                     "--control-grid", "400", "10"])
    assert rc != 0
    entry = json.loads((out / "patch.json").read_text())["objects"][0]
    assert entry["status"] == "failed" and "382 control points in all" in entry["error"]
    assert not (out / "patch.igs").exists() and not (out / "patch.surface.obj").exists()
    assert not (out / "patch.obj").exists()


def test_object_names_become_plain_file_names():
    """A .blend object's name is part of its surface outputs' names: whatever it holds, the
    result is one file name inside the output folder."""
    from constrained_unwrap.batch.jobs import _file_name
    for name in ["../../etc/passwd", "..", "/abs/path", "C:\\evil", "a\x00b", ".hidden"]:
        plain = _file_name(name)
        assert plain and "/" not in plain and "\\" not in plain and ":" not in plain
        assert not plain.startswith(".") and "\x00" not in plain
    assert _file_name("Patch.001") == "Patch.001"
