"""farm/constrained_unwrap.js, the Flamenco job type, run under Node with a recorder of
Flamenco's job compiler API (tests/flamenco_recorder.js): the tasks and commands it authors,
its errors, and the recorded command lines run for real with Python standing in for Blender
(the installed extension simulated by a bl_ext package): the chunks cover every input once."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.bridge import meshio

from meshgen import disc

REPO = Path(__file__).resolve().parents[1]
JOB_TYPE = REPO / "farm" / "constrained_unwrap.js"
RECORDER = Path(__file__).resolve().parent / "flamenco_recorder.js"
NODE = shutil.which("node")
pytestmark = pytest.mark.skipif(NODE is None, reason="node (Node.js) is not installed: the "
                                "Flamenco job type is JavaScript and is tested under Node")
BLENDER_ARGS = ["-b", "--factory-startup", "--python-exit-code", "1", "--python-expr"]


def compile_job(settings: dict) -> dict:
    proc = subprocess.run([NODE, str(RECORDER), str(JOB_TYPE), json.dumps({"settings": settings})],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_job_type_settings():
    doc = compile_job({"input_folder": "/in", "output_folder": "/out", "chunks": 1})
    settings = {s["key"]: s for s in doc["job_type"]["settings"]}
    assert doc["job_type"]["label"] == "Constrained Unwrap"
    assert settings["input_folder"]["required"] and settings["output_folder"]["required"]
    assert settings["input_folder"]["subtype"] == "dir_path"
    assert settings["chunks"]["type"] == "int32" and settings["chunks"]["default"] == 8
    from constrained_unwrap.solvers.methods import METHODS
    assert settings["method"]["choices"] == list(METHODS)


def test_tasks_and_commands():
    doc = compile_job({"input_folder": "/farm/in", "output_folder": "/farm/out", "chunks": 3,
                       "method": "LSCM", "seams_auto": True, "extra_args": " --margin  0.002 ",
                       "blender_cmd": "{blender}", "extension_repo": "studio"})
    assert [t["name"] for t in doc["tasks"]] == [f"unwrap-{k}-of-3" for k in (1, 2, 3)]
    for k, task in enumerate(doc["tasks"], start=1):
        assert task["type"] == "blender" and task["dependencies"] == []
        (command,) = task["commands"]
        assert command["type"] == "blender-render"
        p = command["parameters"]
        assert p["exe"] == "{blender}" and p["exeArgs"] == "{blenderArgs}"
        assert p["argsBefore"] == BLENDER_ARGS
        assert p["blendfile"] == ("import sys; from bl_ext.studio.constrained_unwrap import "
                                  "batch; sys.exit(batch.main(inside_blender=True))")
        assert p["args"] == ["--", "/farm/in", "--out", "/farm/out", "--chunk", f"{k}/3",
                             "--method", "LSCM", "--placement", "PACK", "--resume",
                             "--ok-degraded", "--seams", "auto", "--margin", "0.002"]


@pytest.mark.parametrize("settings, message", [
    ({"input_folder": "/in", "output_folder": "/out", "chunks": 0}, "chunks must be"),
    ({"input_folder": "/in", "output_folder": "/out", "chunks": 2.5}, "chunks must be"),
    ({"output_folder": "/out", "chunks": 2}, "input_folder is required"),
    ({"input_folder": "/in", "output_folder": "/out", "chunks": 2,
      "extension_repo": "x; import os"}, "extension_repo must be a Python identifier"),
])
def test_bad_settings_are_errors(settings, message):
    doc = compile_job(settings)
    assert message in doc["error"]


@pytest.mark.slow
def test_recorded_commands_cover_every_input_once(tmp_path):
    """Run each task's command line (`blender ARGS_BEFORE BLENDFILE ARGS`) with Python for
    Blender: `--python-expr EXPR` becomes `-c EXPR`; bl_ext.user_default.constrained_unwrap
    is this repository (a symlink in a bl_ext package on the module path)."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    names = [f"asset{k}" for k in range(5)]
    for k, name in enumerate(names):
        V, F = disc(3 + k, seed=k)
        meshio.write_obj(inputs / f"{name}.obj", V, np.full(len(F), 3), F.ravel())
    site = tmp_path / "site"
    (site / "bl_ext" / "user_default").mkdir(parents=True)
    (site / "bl_ext" / "__init__.py").write_text("")
    (site / "bl_ext" / "user_default" / "__init__.py").write_text("")
    (site / "bl_ext" / "user_default" / "constrained_unwrap").symlink_to(REPO)
    out = tmp_path / "out"
    doc = compile_job({"input_folder": str(inputs), "output_folder": str(out), "chunks": 3})
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    for task in doc["tasks"]:
        p = task["commands"][0]["parameters"]
        assert p["argsBefore"][-1] == "--python-expr"
        proc = subprocess.run([sys.executable, "-c", p["blendfile"], *p["args"]],
                              capture_output=True, text=True, timeout=300, env=env,
                              cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    seen = []
    for k in (1, 2, 3):
        summary = json.loads((out / f"summary-{k}-of-3.json").read_text())
        seen += [Path(e["input"]).stem for e in summary["inputs"]]
        assert all(e["status"] == "ok" for e in summary["inputs"])
    assert seen == names                       # every input once, in sorted order
    assert all((out / f"{n}.obj").exists() for n in names)
