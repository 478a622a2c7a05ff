"""tools/blender_batch.py, the entry of ``blender -b --python``: it finds the code to run as an
installed extension (a bl_ext.<repo> package, simulated on the module path) or as the
repository it sits in, whatever the repository's folder is called, and says which. Run with
this interpreter's bpy module standing in for Blender (the script's code is the same)."""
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
IGNORE = shutil.ignore_patterns(".git", "__pycache__", "meshes", "*.zip", ".venv*", "wheels")


def copy_repo(dst: Path) -> Path:
    shutil.copytree(REPO, dst, ignore=IGNORE, symlinks=True)
    return dst


def run_script(script: Path, tmp_path: Path, pythonpath: str = ""):
    V, F = disc(4)
    src = tmp_path / "disc.obj"
    meshio.write_obj(src, V, np.full(len(F), 3), F.ravel())
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    # run from an empty folder: nothing found through the current directory
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    proc = subprocess.run([sys.executable, str(script), "--", str(src), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True,
                          timeout=300, env=env, cwd=cwd)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    doc = json.loads((tmp_path / "out" / "disc.json").read_text())
    assert doc["objects"][0]["status"] == "ok" and (tmp_path / "out" / "disc.obj").exists()
    return [l for l in proc.stderr.splitlines() if "constrained_unwrap batch:" in l]


def test_repository_under_another_folder_name(tmp_path):
    clone = copy_repo(tmp_path / "unwrap-clone-2")
    lines = run_script(clone / "tools" / "blender_batch.py", tmp_path)
    assert lines == [f"constrained_unwrap batch: using the repository {clone}"]


def test_installed_extension_comes_first(tmp_path):
    site = tmp_path / "site"
    repo_dir = site / "bl_ext" / "user_default"
    repo_dir.mkdir(parents=True)
    (site / "bl_ext" / "__init__.py").write_text("")
    (repo_dir / "__init__.py").write_text("")
    ext = copy_repo(repo_dir / "constrained_unwrap")
    clone = copy_repo(tmp_path / "clone")
    lines = run_script(clone / "tools" / "blender_batch.py", tmp_path, str(site))
    assert lines == ["constrained_unwrap batch: using the installed extension "
                     f"bl_ext.user_default.constrained_unwrap ({ext})"]
