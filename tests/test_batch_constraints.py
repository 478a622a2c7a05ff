"""The batch command with --constraints FILE.json (needs bpy): residuals in the JSON, exit codes.

Tolerances: the JSON's residuals are measured on the UVs as written (float32, after packing,
by constraints.verify). A UV of size <= 1 is rounded by <= 2^-24 ~ 6e-8 per coordinate, so the
distance to the line moves by < 1e-7, i.e. < 1e-6 relative to chains of length > 0.1; a
direction by < 1e-6 rad = 6e-5 degrees. The OBJ's UVs are checked again here by a separate
fit, against the same bound.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.blender

pytest.importorskip("bpy")

from constrained_unwrap import batch  # noqa: E402
from constrained_unwrap.bridge import meshio  # noqa: E402

from meshgen import grid, mesh_path  # noqa: E402

NX, NY = 40, 20
STRAIGHT = 1e-6
REGION = 1e-6
ANGLE_DEG = 1e-4
FLOAT32_STRAIGHT = 1e-6


def vid(i: int, j: int) -> int:
    """Vertex index of grid column i, row j."""
    return j * (NX + 1) + i


def dome(path: Path) -> None:
    """A jittered 2 x 1 grid bent onto a bump (not developable), written as OBJ."""
    V, F = grid(NX, NY, jitter=0.3, seed=3)
    V[:, 0] *= 2.0
    V[:, 2] = 0.5 * np.sin(np.pi * V[:, 0] / 2) * np.sin(np.pi * V[:, 1])
    meshio.write_obj(path, V, np.full(len(F), 3), F.ravel())


ROW = [vid(i, 6) for i in range(3, 37)]           # 33 interior edges along a row
COLUMN = [vid(30, j) for j in range(10, 18)]      # 7 edges along a column, disjoint from ROW


def write_json(path: Path, doc) -> Path:
    path.write_text(json.dumps(doc))
    return path


def straightness_of(UV: np.ndarray) -> float:
    c = UV - UV.mean(axis=0)
    d = np.linalg.svd(c, full_matrices=False)[2][0]
    return float(np.abs(c @ np.array([-d[1], d[0]])).max()
                 / np.linalg.norm(np.diff(UV, axis=0), axis=1).sum())


def vertex_uv_from_obj(path: Path, n: int) -> np.ndarray:
    """(n,2) UV per vertex of a batch output OBJ (a seamless disc: one UV per vertex)."""
    lines = path.read_text().splitlines()
    vt = np.array([[float(t) for t in l.split()[1:]] for l in lines if l.startswith("vt ")])
    UV = np.zeros((n, 2))
    for l in lines:
        if l.startswith("f "):
            for ref in l.split()[1:]:
                v, t = (int(x) - 1 for x in ref.split("/"))
                UV[v] = vt[t]
    return UV


def run(tmp_path, src: Path, constraints: Path, capsys):
    out = tmp_path / "out"
    rc = batch.main([str(src), "--out", str(out), "--constraints", str(constraints)])
    doc = json.loads((out / f"{src.stem}.json").read_text())
    return rc, doc["objects"][0], capsys.readouterr().out, out


def test_generated_mesh_line_angle_region(tmp_path, capsys):
    src = tmp_path / "dome.obj"
    dome(src)
    # grid() lists all first triangles of the cells, then all second ones
    region = [k * NX * NY + j * NX + i for j in (14, 15) for i in (8, 9, 10) for k in (0, 1)]
    cons = write_json(tmp_path / "c.json", {"constraints": [
        {"type": "line", "vertices": ROW, "name": "row"},
        {"type": "line", "vertices": COLUMN},
        {"type": "angle", "a": 0, "b": 1, "degrees": 90},
        {"type": "keep_region", "faces": region, "name": "patch"},
    ]})
    rc, entry, printed, out = run(tmp_path, src, cons, capsys)
    assert rc == 0, entry["error"]
    assert entry["error"] is None
    by_name = {c["name"]: c for c in entry["constraints"]}
    assert set(by_name) == {"row", "line 1", "angle 2", "patch"}
    assert all(set(c) == {"name", "type", "residual", "satisfied", "hard", "note"}
               for c in by_name.values())
    assert [by_name[n]["type"] for n in ("row", "line 1", "angle 2", "patch")] == \
        ["line", "line", "angle", "keep_region"]
    assert by_name["row"]["residual"] <= STRAIGHT
    assert by_name["line 1"]["residual"] <= STRAIGHT
    assert by_name["angle 2"]["residual"] <= ANGLE_DEG
    assert by_name["patch"]["residual"] <= REGION
    assert all(c["satisfied"] for c in by_name.values())
    # the written float32 UVs are as straight as float32 allows
    UV = vertex_uv_from_obj(out / "dome.obj", (NX + 1) * (NY + 1))
    assert straightness_of(UV[ROW]) <= FLOAT32_STRAIGHT
    assert straightness_of(UV[COLUMN]) <= FLOAT32_STRAIGHT
    # the progress line shows the worst residual
    worst = max(by_name.values(), key=lambda c: c["residual"])
    assert f"4 constraints, worst residual {worst['residual']:.2e} ({worst['name']})" in printed


@pytest.mark.slow
def test_camelhead_and_face(tmp_path, capsys):
    """A real mesh: a row-like interior shortest path (>= 30 edges) marked Straight."""
    import sys
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from straighten import interior_chain
    for name in ("camelhead.off", "face.obj"):
        src = mesh_path(name)
        from meshgen import real_mesh
        V, F = real_mesh(name)
        chain = interior_chain(V, F)
        cons = write_json(tmp_path / f"{src.stem}.json",
                          {"constraints": [{"type": "line", "vertices": chain.tolist()}]})
        rc, entry, printed, out = run(tmp_path / src.stem, src, cons, capsys)
        # ok (exit 0) exactly when the written layout has no flip; otherwise degraded (exit 3)
        # with the flips named: never "ok" on a folded layout
        flips = entry["metrics"]["flipped"]
        assert (rc, entry["status"]) == ((0, "ok") if flips == 0 else (3, "degraded"))
        assert flips == 0 or f"{flips} flipped triangles" in " ".join(entry["problems"])
        [line] = entry["constraints"]
        assert line["name"] == "line 0" and line["type"] == "line" and line["satisfied"]
        assert line["residual"] <= STRAIGHT
        UV = vertex_uv_from_obj(out / f"{src.stem}.obj", len(V))
        assert straightness_of(UV[chain]) <= FLOAT32_STRAIGHT
        assert "1 constraint, worst residual" in printed


# A file that is malformed in itself: a usage error (exit 2) before any input runs.
BAD_FILE = [
    ({"constraints": [{"type": "straight", "vertices": [0, 1, 2]}]},
     "unknown type 'straight'"),
    ({"constraints": [{"type": "line", "vertices": ROW},
                      {"type": "pin", "vertex": 0, "uv": [0, 0]},
                      {"type": "angle", "a": 0, "b": 1, "degrees": 90}]},
     '"b" = 1 is a pin, not a line'),
]
# A file that does not fit this mesh: that input fails (its JSON says why), exit 2.
BAD_FOR_MESH = [
    ({"constraints": [{"type": "line", "vertices": [0, 1, 10 ** 6]}]},
     "vertex index 1000000 out of range (the mesh has 861 vertices"),
    # a gap: consecutive vertices that share no edge (found by constraints.chains)
    ({"constraints": [{"type": "line", "vertices": [vid(3, 6), vid(5, 6), vid(6, 6)],
                       "name": "gappy"}]}, "gappy"),
]


@pytest.mark.parametrize("doc, message", BAD_FILE, ids=["type", "angle_not_line"])
def test_malformed_constraints_file_is_a_usage_error(tmp_path, capsys, doc, message):
    src = tmp_path / "dome.obj"
    dome(src)
    cons = write_json(tmp_path / "bad.json", doc)
    with pytest.raises(SystemExit) as info:
        run(tmp_path, src, cons, capsys)
    assert info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out" / "dome.json").exists()


@pytest.mark.parametrize("doc, message", BAD_FOR_MESH, ids=["range", "gap"])
def test_constraints_that_do_not_fit_fail_that_input_with_exit_2(tmp_path, capsys, doc,
                                                                  message):
    src = tmp_path / "dome.obj"
    dome(src)
    cons = write_json(tmp_path / "bad.json", doc)
    rc, entry, printed, out = run(tmp_path, src, cons, capsys)
    assert rc == 2
    assert entry["status"] == "failed"
    assert entry["constraints"] is None and entry["metrics"] is None
    assert message in entry["error"]
    assert f"dome: FAILED: " in printed and message in printed
    # nothing written for the failed input but its JSON
    assert not (out / "dome.obj").exists()


def test_invalid_json_and_missing_file_are_usage_errors(tmp_path, capsys):
    src = tmp_path / "dome.obj"
    dome(src)
    bad = tmp_path / "bad.json"
    bad.write_text('{"constraints": [')
    with pytest.raises(SystemExit) as info:
        run(tmp_path, src, bad, capsys)
    assert info.value.code == 2 and "is not valid JSON" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        batch.main([str(src), "--out", str(tmp_path / "o"), "--constraints",
                    str(tmp_path / "missing.json")])
    assert info.value.code == 2
    assert "constraints file not found" in capsys.readouterr().err


def test_without_constraints_the_list_is_empty(tmp_path, capsys):
    src = tmp_path / "dome.obj"
    dome(src)
    out = tmp_path / "out"
    assert batch.main([str(src), "--out", str(out)]) == 0
    entry = json.loads((out / "dome.json").read_text())["objects"][0]
    assert entry["constraints"] == []


def test_constraints_stored_in_a_blend_are_used(tmp_path, capsys):
    import bpy
    from constrained_unwrap.bridge import constraint_storage
    registered_here = not constraint_storage.is_registered()
    if registered_here:
        constraint_storage.register()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    V, F = grid(NX, NY, jitter=0.3, seed=3)
    V[:, 2] = 0.5 * np.sin(np.pi * V[:, 0]) * np.sin(np.pi * V[:, 1])
    me = bpy.data.meshes.new("dome")
    me.from_pydata(V.tolist(), [], F.tolist())
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("dome", me))
    ev = constraint_storage.edge_vertices(me)
    on_row = np.isin(ev, ROW).all(axis=1)
    constraint_storage.add_constraint(me, "line", name="stored row", mask=on_row)
    src = tmp_path / "stored.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    if registered_here:
        # headless batch registers the storage itself for the file it reads
        constraint_storage.unregister()
    out = tmp_path / "out"
    assert batch.main([str(src), "--out", str(out)]) == 0
    assert constraint_storage.is_registered() == (not registered_here)
    entry = json.loads((out / "stored.json").read_text())["objects"][0]
    [line] = entry["constraints"]
    assert (line["name"], line["type"], line["satisfied"]) == ("stored row", "line", True)
    assert line["residual"] <= STRAIGHT


def test_pins_from_the_file_are_where_they_were_asked(tmp_path, capsys):
    """Two pins at (0.1, 0.1) and (0.9, 0.1): the island is not packed away from them, and the
    OBJ's float32 UVs hold them to float32 rounding (2^-24 ~ 6e-8 for UVs below 1). The pins
    are 2.0 apart in 3D: LSCM and ABF just scale the map; ARAP must squeeze an isometric
    layout to 40 % and spills over its own boundary, which it must say (degraded), pins held."""
    src = tmp_path / "dome.obj"
    dome(src)
    a, b = vid(0, 0), vid(NX, 0)
    cons = write_json(tmp_path / "pins.json", {"constraints": [
        {"type": "pin", "vertex": a, "uv": [0.1, 0.1]},
        {"type": "pin", "vertex": b, "uv": [0.9, 0.1]}]})
    for method in ("ARAP", "LSCM", "ABF"):
        out = tmp_path / method
        rc = batch.main([str(src), "--out", str(out), "--constraints", str(cons),
                         "--method", method])
        entry = json.loads((out / "dome.json").read_text())["objects"][0]
        if method == "ARAP":
            assert rc == 3 and entry["problems"] == [
                "island 0 (face 0): the island's boundary overlaps itself"]
        else:
            assert rc == 0 and entry["status"] == "ok", (method, entry["problems"])
        UV = vertex_uv_from_obj(out / "dome.obj", (NX + 1) * (NY + 1))
        np.testing.assert_allclose(UV[[a, b]], [[0.1, 0.1], [0.9, 0.1]], rtol=0, atol=1e-7)
        assert all(c["satisfied"] for c in entry["constraints"])


def test_warnings_reach_the_json_and_an_unmet_exact_ratio_is_degraded(tmp_path, capsys):
    """LSCM cannot keep exact lengths: it says so (a warning in the JSON and on stdout), and
    two exact lines with scales 1 and 3 that come out at another ratio are reported degraded
    (exit 3), never 'satisfied'."""
    src = tmp_path / "dome.obj"
    dome(src)
    cons = write_json(tmp_path / "exact.json", {"constraints": [
        {"type": "line", "vertices": ROW, "mode": "exact", "scale": 1, "name": "one"},
        {"type": "line", "vertices": COLUMN, "mode": "exact", "scale": 3, "name": "three"}]})
    out = tmp_path / "out"
    rc = batch.main([str(src), "--out", str(out), "--constraints", str(cons),
                     "--method", "lscm"])
    printed = capsys.readouterr().out
    entry = json.loads((out / "dome.json").read_text())["objects"][0]
    assert any("exact" in w for w in entry["warnings"])
    assert "warning:" in printed and "exact" in printed
    res = {c["name"]: c for c in entry["constraints"]}
    # one of the two is off its asked length by far more than the tolerance
    assert not (res["one"]["satisfied"] and res["three"]["satisfied"])
    assert rc == 3 and entry["status"] == "degraded"
    assert any("not within tolerance" in p for p in entry["problems"])
    # ARAP keeps exact lengths (both lines at scale 1 here): ok.
    same = write_json(tmp_path / "same.json", {"constraints": [
        {"type": "line", "vertices": ROW, "mode": "exact", "name": "one"},
        {"type": "line", "vertices": COLUMN, "mode": "exact", "name": "three"}]})
    out = tmp_path / "arap"
    assert batch.main([str(src), "--out", str(out), "--constraints", str(same)]) == 0
    entry = json.loads((out / "dome.json").read_text())["objects"][0]
    assert entry["status"] == "ok" and entry["warnings"] == []


def test_json_never_holds_bare_infinity(tmp_path):
    report = batch.ObjectReport(name="x", method="ARAP", status="degraded")
    metrics = {k: 1.0 for k in batch.METRIC_KEYS}
    metrics.update(flipped=3, boundary_overlap=False, conformal_max=float("inf"))
    report.metrics = batch._metrics_subset(metrics)
    report.constraints = batch._residuals_json([{"name": "l", "type": "line",
                                                 "residual": float("inf"), "satisfied": True}])
    batch.write_reports(tmp_path / "x.obj", tmp_path, [report], False)

    def no_constants(name):
        raise AssertionError(f"non-JSON constant {name}")
    doc = json.loads((tmp_path / "x.json").read_text(), parse_constant=no_constants)
    entry = doc["objects"][0]
    assert entry["metrics"]["conformal_max"] is None
    assert entry["constraints"][0] == {"name": "l", "type": "line", "residual": None,
                                       "satisfied": False, "hard": True, "note": ""}


@pytest.mark.parametrize("argv, message", [
    (["--margin", "5"], "0 <= M < 0.25"),
    (["--margin", "-1"], "0 <= M < 0.25"),
    (["--steps", "3"], "--steps applies to --enforce only"),
])
def test_bad_options_are_usage_errors(tmp_path, capsys, argv, message):
    src = tmp_path / "dome.obj"
    dome(src)
    with pytest.raises(SystemExit) as info:
        batch.main([str(src), "--out", str(tmp_path / "o")] + argv)
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_ctrl_c_stops_with_130_and_no_traceback(tmp_path, capsys, monkeypatch):
    src = tmp_path / "dome.obj"
    dome(src)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(batch, "process_mesh_file", interrupted)
    assert batch.main([str(src), "--out", str(tmp_path / "o")]) == 130
    err = capsys.readouterr().err
    assert err.startswith("interrupted") and "Traceback" not in err
