"""The headless batch command end to end (needs bpy): outputs, JSON, exit codes, baseline."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("bpy")

from constrained_unwrap import batch  # noqa: E402
from constrained_unwrap.bridge import meshio  # noqa: E402
from constrained_unwrap.solvers.methods import METHODS  # noqa: E402
from constrained_unwrap.solvers import linalg  # noqa: E402

from meshgen import cylinder_patch, disc, mesh_path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
METRIC_TYPES = {"conformal_mean": float, "conformal_max": float, "area_distortion_mean": float,
                "symmetric_dirichlet_mean": float, "flipped": int, "boundary_overlap": bool}


def quad_patch(path: Path, nu: int = 8, nv: int = 5) -> None:
    """A curved patch of quads (a grid rolled onto a cylinder): n-gon input for the batch."""
    V, _, _ = cylinder_patch(nu, nv, jitter=0.0)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nv + 1, nu + 1)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    meshio.write_obj(path, V, np.full(len(quads), 4), quads.ravel())


def cube(path: Path) -> None:
    V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    faces = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4],
                      [1, 5, 7, 3]])
    meshio.write_off(path, V, np.full(6, 4), faces.ravel())


def read_obj_output(path: Path):
    lines = path.read_text().splitlines()
    v = np.array([[float(t) for t in l.split()[1:]] for l in lines if l.startswith("v ")])
    vt = np.array([[float(t) for t in l.split()[1:]] for l in lines if l.startswith("vt ")])
    refs = [[tuple(int(x) for x in r.split("/")) for r in l.split()[1:]]
            for l in lines if l.startswith("f ")]
    return v, vt, refs


def check_object_json(entry: dict, baseline: bool) -> None:
    keys = {"name", "status", "problems", "warnings", "islands", "method", "time_s", "metrics",
            "error", "constraints", "backend"} | ({"baseline"} if baseline else set())
    assert set(entry) == keys
    assert entry["error"] is None
    # a free unwrap factors positive definite systems only: the backend in use, and islands
    # below linalg.DENSE_BELOW free vertices dense, nothing else
    used = entry["backend"].split("+")
    assert used and set(used) <= {linalg.backend(), "dense"}, entry["backend"]
    assert entry["status"] == "ok" and entry["problems"] == []
    assert isinstance(entry["name"], str) and isinstance(entry["islands"], int)
    assert entry["islands"] >= 1 and entry["method"] == next(iter(METHODS))
    assert isinstance(entry["time_s"], float)
    for key, typ in METRIC_TYPES.items():
        assert type(entry["metrics"][key]) is typ, key
    if baseline:
        b = entry["baseline"]
        assert b["method"] == "xatlas" and b["error"] is None and isinstance(b["time_s"], float)
        for key, typ in METRIC_TYPES.items():
            assert type(b["metrics"][key]) is typ, key


def check_mesh_output(src: Path, out: Path, baseline: bool) -> dict:
    name = src.stem
    ref = meshio.read_mesh(src)
    v, vt, refs = read_obj_output(out / f"{name}.obj")
    # Same vertices, bit for bit and in order; faces in the input's order and corners.
    assert np.array_equal(v, ref.V)
    assert [len(f) for f in refs] == ref.face_sizes.tolist()
    assert [r[0] - 1 for f in refs for r in f] == ref.corner_verts.tolist()
    # One vt per face corner reference, referenced in corner order.
    assert len(vt) == ref.corner_verts.size
    assert [r[1] - 1 for f in refs for r in f] == list(range(len(vt)))
    assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads((out / f"{name}.json").read_text())
    assert len(doc["objects"]) == 1
    entry = doc["objects"][0]
    check_object_json(entry, baseline)
    assert entry["name"] == name
    assert entry["metrics"]["flipped"] == 0
    if entry["method"] == "LSCM":
        assert entry["metrics"]["conformal_mean"] < 1.1
    else:
        # ARAP + refinement (the default): Blender's SLIM reaches 1.64 on lion, the bar
        # is SLIM + 10 % (1.8); developable inputs unroll isometrically (SD = 1)
        assert entry["metrics"]["symmetric_dirichlet_mean"] < 1.8
    if baseline:
        xv, xvt, xrefs = read_obj_output(out / f"{name}.xatlas.obj")
        assert np.array_equal(xv, ref.V) and len(xvt) == ref.corner_verts.size
        assert np.all((xvt >= 0) & (xvt <= 1))
        # xatlas charts differ from ours: its UVs are not a copy of our layout
        assert not np.allclose(xvt, vt)
    return entry


@pytest.fixture
def inputs(tmp_path):
    d = tmp_path / "in"
    d.mkdir()
    quad_patch(d / "patch.obj")
    V, F = disc(5)
    meshio.write_ply(d / "disc.ply", V, np.full(len(F), 3), F.ravel(), binary=True)
    cube(d / "cube.off")
    (d / "garbage.obj").write_text("v 0 0 0\nthis is not obj\nf 1 2 3 ?\n")
    return d


def test_mesh_inputs_with_baseline(inputs, tmp_path):
    out = tmp_path / "out"
    rc = batch.main([str(inputs / "patch.obj"), str(inputs / "disc.ply"), "--out", str(out),
                     "--baseline", "xatlas"])
    assert rc == 0
    patch = check_mesh_output(inputs / "patch.obj", out, baseline=True)
    disc_entry = check_mesh_output(inputs / "disc.ply", out, baseline=True)
    # Developable patch and flat disc: LSCM is conformal to solver precision.
    assert patch["metrics"]["conformal_max"] < 1 + 1e-6
    assert disc_entry["metrics"]["conformal_max"] < 1 + 1e-6
    assert patch["islands"] == 1 and disc_entry["islands"] == 1


def test_mesh_files_are_solved_from_arrays_without_bpy(inputs, tmp_path):
    """Quads and triangles in .obj/.ply go arrays -> islands -> solve -> OBJ: bpy is never
    imported (a fresh interpreter), and the UVs equal those solved on the Blender mesh of
    the same file, bit for bit."""
    out = tmp_path / "out"
    code = ("import sys; from constrained_unwrap import batch; "
            f"rc = batch.main([{str(inputs / 'patch.obj')!r}, {str(inputs / 'disc.ply')!r}, "
            f"'--out', {str(out)!r}]); print(rc, 'bpy' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code],
                          capture_output=True, text=True, timeout=300)
    assert proc.stdout.splitlines()[-1] == "0 False", proc.stdout + proc.stderr
    from constrained_unwrap.batch.blender import mesh_arrays
    from constrained_unwrap.bridge.arrays import polygon_arrays
    from constrained_unwrap.unwrap import UnwrapSettings, solve_arrays
    for name in ("patch.obj", "disc.ply"):
        poly = meshio.read_mesh(inputs / name)
        ours = polygon_arrays(poly.V, poly.face_sizes, poly.corner_verts)
        blender = mesh_arrays("m", poly, None, seams_auto=False)
        a, b = (solve_arrays(x, UnwrapSettings(), np.ones(len(poly.face_sizes), dtype=bool))
                for x in (ours, blender))
        assert np.array_equal(a.loop_uv, b.loop_uv), name
        written = read_obj_output(out / f"{Path(name).stem}.obj")[1]
        assert np.array_equal(written.astype(np.float32), a.loop_uv.astype(np.float32))


def test_closed_mesh_fails_without_auto_seams_but_batch_goes_on(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    rc = batch.main([str(inputs / "cube.off"), str(inputs / "patch.obj"), "--out", str(out)])
    assert rc == 1
    cube_doc = json.loads((out / "cube.json").read_text())["objects"][0]
    assert "seams" in cube_doc["error"] and cube_doc["metrics"] is None
    assert not (out / "cube.obj").exists() and not (out / "cube.png").exists()
    check_mesh_output(inputs / "patch.obj", out, baseline=False)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and "cube: FAILED" in lines[0] and lines[1].startswith("patch: ok, 1 island")


@pytest.mark.parametrize("uv_sync", [True, False])
def test_closed_mesh_with_auto_seams(inputs, tmp_path, uv_sync):
    """Seams from Islands reads the UV selection when UV sync selection is off: the result
    must not depend on that user setting."""
    import bpy
    tool = bpy.context.scene.tool_settings
    before = tool.use_uv_select_sync
    tool.use_uv_select_sync = uv_sync
    out = tmp_path / "out"
    try:
        rc = batch.main([str(inputs / "cube.off"), "--out", str(out), "--seams", "auto"])
    finally:
        tool.use_uv_select_sync = before
    assert rc == 0
    entry = check_mesh_output(inputs / "cube.off", out, baseline=False)
    # Smart UV Project cuts the cube into several islands (how many is Blender's choice).
    assert entry["islands"] >= 2


def test_garbage_file_subprocess_no_traceback(inputs, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m",
                           "constrained_unwrap.batch", str(inputs / "garbage.obj"),
                           str(inputs / "disc.ply"), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    entry = json.loads((out / "garbage.json").read_text())["objects"][0]
    # unknown records are skipped (OBJ allows them); the bad face reference is on line 3
    assert "line 3: bad face vertex" in entry["error"] and entry["islands"] == 0
    assert not (out / "garbage.obj").exists()
    assert "garbage: FAILED" in proc.stdout
    check_mesh_output(inputs / "disc.ply", out, baseline=False)


def test_folder_input_sorted_and_bad_arguments(inputs, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        batch.main([str(inputs / "patch.obj")])           # --out missing
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        batch.main([str(tmp_path / "missing.obj"), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        batch.main([str(inputs), "--out", str(tmp_path / "o"), "--method", "nope"])
    assert exc.value.code == 2
    capsys.readouterr()
    rc = batch.main([str(inputs), "--out", str(tmp_path / "o"), "--seams", "auto"])
    assert rc == 1    # garbage.obj fails, the rest succeed
    names = [l.split(":")[0] for l in capsys.readouterr().out.splitlines()]
    assert names == ["cube", "disc", "garbage", "patch"]


def test_blend_input_every_object_and_baseline_uv_map(tmp_path):
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=6, y_subdivisions=4, size=2.0)
    bpy.context.active_object.name = "Grid"
    bpy.ops.mesh.primitive_uv_sphere_add(segments=12, ring_count=6, location=(3, 0, 0))
    bpy.context.active_object.name = "Sphere"
    src = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    out = tmp_path / "out"
    rc = batch.main([str(src), "--out", str(out), "--seams", "auto", "--baseline", "xatlas"])
    assert rc == 0
    doc = json.loads((out / "scene.json").read_text())
    assert [o["name"] for o in doc["objects"]] == ["Grid", "Sphere"]
    for entry in doc["objects"]:
        check_object_json(entry, baseline=True)
        assert entry["metrics"]["flipped"] == 0
    bpy.ops.wm.open_mainfile(filepath=str(out / "scene.blend"))
    for name in ("Grid", "Sphere"):
        mesh = bpy.data.objects[name].data
        assert {"UVMap", batch.BASELINE_UV_NAME} <= set(mesh.uv_layers.keys())
        assert mesh.uv_layers.active.name == "UVMap"
        uv = np.empty(2 * len(mesh.loops), dtype=np.float32)
        mesh.uv_layers["UVMap"].data.foreach_get("uv", uv)
        assert np.all((uv >= 0) & (uv <= 1)) and np.ptp(uv) > 0.5
    grid_mesh = bpy.data.objects["Grid"].data
    seams = np.empty(len(grid_mesh.edges), dtype=bool)
    grid_mesh.edges.foreach_get("use_seam", seams)
    assert not seams.any()      # the open grid needed no seams: --seams auto left it alone


@pytest.mark.slow
def test_lion(tmp_path):
    out = tmp_path / "out"
    rc = batch.main([str(mesh_path("lion.off")), "--out", str(out), "--baseline", "xatlas"])
    assert rc == 0
    check_mesh_output(mesh_path("lion.off"), out, baseline=True)


def test_json_names_the_backend_forced_by_the_environment(inputs, tmp_path, monkeypatch):
    """CU_LINALG=superlu: the same unwrap through SuperLU, and the JSON says so."""
    out = {}
    for name in ("superlu", "cholmod"):
        monkeypatch.setenv("CU_LINALG", name)
        if name == "cholmod" and linalg.cholmod_import()[0] is None:
            continue
        rc = batch.main([str(inputs / "disc.ply"), "--out", str(tmp_path / name)])
        assert rc == 0
        entry = json.loads((tmp_path / name / "disc.json").read_text())["objects"][0]
        assert entry["backend"] == name
        out[name] = entry["metrics"]["conformal_max"]
    if len(out) == 2:
        assert out["superlu"] == pytest.approx(out["cholmod"], abs=1e-9)
