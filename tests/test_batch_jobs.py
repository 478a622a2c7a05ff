"""The batch at scale: worker processes (--jobs), per-input isolation (a worker killed with
SIGKILL, a timeout, an out-of-memory input), atomic outputs, --resume, the run summary, the
manifest and its confinement of outputs to --out, .blend inputs opened without their scripts,
and the Dask engine (local cluster; an unreachable scheduler).

Byte-identity: every engine runs the same function on the same input with one BLAS thread,
so the written meshes and pictures must be equal bit for bit; the JSON reports equal except
for their measured times.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap import batch
from constrained_unwrap.batch import pool, tasks
from constrained_unwrap.bridge import meshio

from meshgen import cylinder_patch, disc, grid, mesh_path

REAL = ("halftunnel.off", "lion.off")
UV_SUFFIXES = (".obj", ".png")


def small_inputs(folder: Path, names=("a", "b", "c", "d")) -> list[Path]:
    """Small open meshes (flat discs and rolled patches), one per name."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, name in enumerate(names):
        if k % 2:
            V, F, _ = cylinder_patch(8 + k, 5, jitter=0.1, seed=k)
        else:
            V, F = disc(4 + k, seed=k)
        path = folder / f"{name}.obj"
        meshio.write_obj(path, V, np.full(len(F), 3), np.asarray(F).ravel())
        paths.append(path)
    return paths


def run(argv) -> int:
    return batch.main([str(a) for a in argv])


def without_times(doc):
    """A report with every measured time removed (they differ from run to run)."""
    if isinstance(doc, dict):
        return {k: without_times(v) for k, v in doc.items() if k != "time_s"}
    if isinstance(doc, list):
        return [without_times(v) for v in doc]
    return doc


def assert_same_outputs(names, a: Path, b: Path) -> None:
    for name in names:
        for suffix in UV_SUFFIXES:
            assert (a / f"{name}{suffix}").read_bytes() == (b / f"{name}{suffix}").read_bytes(), \
                name + suffix
        ja, jb = (json.loads((d / f"{name}.json").read_text()) for d in (a, b))
        assert without_times(ja) == without_times(jb), name


def summary(out: Path) -> dict:
    return {Path(e["input"]).stem: e for e in json.loads((out / "summary.json").read_text())
            ["inputs"]}


@pytest.fixture(scope="module")
def real_inputs(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("real")
    out = []
    for name in REAL:
        shutil.copy(mesh_path(name), folder / name)
        out.append(folder / name)
    return out


@pytest.mark.slow
def test_outputs_do_not_depend_on_jobs(real_inputs, tmp_path, capsys):
    """Real meshes with --jobs 1 and --jobs 2, and in this process (--jobs 0): the same
    bytes; the summary has one entry per input in input order, JSON and CSV agree."""
    inputs = real_inputs + small_inputs(tmp_path / "in", ("a", "b"))
    names = [p.stem for p in inputs]
    rcs = {}
    for jobs in (1, 2, 0):
        rcs[jobs] = run([*inputs, "--out", tmp_path / f"j{jobs}", "--jobs", jobs])
    # halftunnel is degraded (a flip ARAP leaves, reported as such): status 3 everywhere
    assert rcs[0] == rcs[1] == rcs[2] == batch.EXIT_DEGRADED
    assert_same_outputs(names, tmp_path / "j1", tmp_path / "j2")
    assert_same_outputs(names, tmp_path / "j1", tmp_path / "j0")
    lines = capsys.readouterr().out.splitlines()
    heads = [l.split(":")[0] for l in lines if not l.startswith(" ")]
    assert heads == names * 3                       # progress in input order every time
    doc = json.loads((tmp_path / "j2" / "summary.json").read_text())
    assert [Path(e["input"]).name for e in doc["inputs"]] == [p.name for p in inputs]
    assert doc["exit_status"] == batch.EXIT_DEGRADED and doc["engine"] == "2 worker processes"
    assert doc["counts"] == {"ok": 3, "degraded": 1, "failed": 0, "resumed": 0}
    for e in doc["inputs"]:
        assert set(e) == {"input", "output", "status", "time_s", "method", "metrics", "error",
                          "report", "resumed"}
        assert e["output"] == str(tmp_path / "j2" / f"{Path(e['input']).stem}.obj")
        assert e["method"] == "ARAP" and e["error"] is None and e["time_s"] > 0
    rows = list(csv.DictReader((tmp_path / "j2" / "summary.csv").open()))
    assert [r["status"] for r in rows] == [e["status"] for e in doc["inputs"]]
    assert [float(r["conformal_mean"]) for r in rows] == \
        [e["metrics"]["conformal_mean"] for e in doc["inputs"]]
    assert not list((tmp_path / "j2").glob(".*"))   # no staging folder or temp file left


# Replacements for pool.TASK_FUNCTION: module-level, so that spawned workers import them.
def kill_victim(task, out_dir):
    if Path(task.input).stem == "victim":
        # half an output in the staging folder, then wait for the test's kill -9
        stage = Path(out_dir) / f"{tasks.STAGING_PREFIX}{task.output}"
        stage.mkdir(parents=True, exist_ok=True)
        (stage / "victim.obj").write_text("v 0 0 0\n")
        pid_file = Path(out_dir).parent / "victim.pid"
        pid_file.with_suffix(".tmp").write_text(str(os.getpid()))
        pid_file.with_suffix(".tmp").rename(pid_file)
        time.sleep(600)
    return tasks.run_task(task, out_dir)


def kill_when_started(pid_file: Path) -> threading.Thread:
    """A thread that sends SIGKILL (kill -9) to the worker that wrote ``pid_file``."""
    def watch():
        deadline = time.monotonic() + 300
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(int(pid_file.read_text()), signal.SIGKILL)
    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def hang_victim(task, out_dir):
    if Path(task.input).stem == "victim":
        time.sleep(600)
    return tasks.run_task(task, out_dir)


def bloat_victim(task, out_dir):
    if Path(task.input).stem == "victim":
        np.ones(2 ** 32)                            # 32 GiB: over any --max-memory
    return tasks.run_task(task, out_dir)


@pytest.mark.slow
@pytest.mark.parametrize("function, options, message", [
    (kill_victim, [], "worker process died: killed by SIGKILL (kill -9, or the system's "
                      "out-of-memory killer)"),
    # the limit is wall time and covers the healthy inputs' workers too (start-up, imports,
    # solve): 4 s timed them out as well on a loaded 2-core machine (load 6)
    (hang_victim, ["--timeout", "15"], "timed out after 15 s"),
    (bloat_victim, ["--max-memory", "2000"], "out of memory (limit --max-memory 2000 MB)"),
])
def test_one_input_fails_the_others_go_on(tmp_path, monkeypatch, capsys, function, options,
                                          message):
    """The input whose worker is killed (kill -9 from this process), hangs or runs out of
    memory is a named failed entry with its report; nothing of it is published; the others
    (before and after it, on a replacement worker) are exactly what a clean run writes."""
    inputs = small_inputs(tmp_path / "in", ("a", "victim", "b", "c"))
    run([inputs[0], inputs[2], inputs[3], "--out", tmp_path / "clean", "--jobs", "1"])
    monkeypatch.setattr(pool, "TASK_FUNCTION", function)
    out = tmp_path / "out"
    killer = kill_when_started(tmp_path / "victim.pid") if function is kill_victim else None
    assert run([*inputs, "--out", out, "--jobs", "2", *options]) == batch.EXIT_FAILED
    if killer is not None:
        killer.join()
    entries = summary(out)
    assert entries["victim"]["status"] == "failed" and entries["victim"]["output"] is None
    assert entries["victim"]["error"] == message
    report = json.loads((out / "victim.json").read_text())
    assert report["objects"][0]["error"] == message
    assert not (out / "victim.obj").exists() and not (out / "victim.png").exists()
    assert not list(out.glob(".*"))
    assert [entries[n]["status"] for n in "abc"] == ["ok"] * 3
    assert_same_outputs("abc", tmp_path / "clean", out)
    assert f"victim: FAILED: {message}" in capsys.readouterr().out


@pytest.mark.slow
def test_resume_skips_finished_inputs(tmp_path, capsys):
    """--resume runs only what is missing, failed, or older than its input."""
    inputs = small_inputs(tmp_path / "in", ("a", "b"))
    (tmp_path / "in" / "bad.obj").write_text("v 0 0 0\nf 1 2 9\n")
    out = tmp_path / "out"
    assert run([tmp_path / "in", "--out", out, "--jobs", "0"]) == batch.EXIT_FAILED
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    capsys.readouterr()
    assert run([tmp_path / "in", "--out", out, "--jobs", "0", "--resume"]) == batch.EXIT_FAILED
    lines = capsys.readouterr().out.splitlines()
    assert "a: skipped (--resume): ok" in lines and "b: skipped (--resume): ok" in lines
    assert any(l.startswith("bad: FAILED") for l in lines)   # failed: run again
    assert (out / "a.obj").stat().st_mtime_ns == before["a.obj"]
    entries = summary(out)
    assert entries["a"]["resumed"] and entries["a"]["metrics"]["flipped"] == 0
    assert not entries["bad"]["resumed"]
    # an input changed after its report: run again
    future = time.time() + 10
    os.utime(inputs[1], (future, future))
    capsys.readouterr()
    run([tmp_path / "in", "--out", out, "--jobs", "0", "--resume"])
    lines = capsys.readouterr().out.splitlines()
    assert "a: skipped (--resume): ok" in lines and any(l.startswith("b: ok") for l in lines)


def write_manifest(path: Path, rows: list[dict]) -> Path:
    if path.suffix == ".csv":
        with path.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=sorted({k for r in rows for k in r}))
            w.writeheader()
            w.writerows(rows)
    else:
        path.write_text(json.dumps({"inputs": rows}))
    return path


@pytest.mark.parametrize("kind", ["json", "csv"])
def test_manifest_per_input_options(tmp_path, kind):
    """Each row's method, placement, constraints file and output name; paths relative to
    the manifest; a row with a bad constraints file fails alone (bad input, status 2)."""
    small_inputs(tmp_path / "lib", ("a", "b", "c"))
    V, F = grid(6, 4)
    meshio.write_obj(tmp_path / "lib" / "g.obj", V, np.full(len(F), 3), F.ravel())
    bottom = [int(i) for i in np.flatnonzero(np.isclose(V[:, 1], 0))]
    (tmp_path / "line.json").write_text(json.dumps(
        {"constraints": [{"type": "line", "vertices": bottom}]}))
    (tmp_path / "broken.json").write_text("{ not json")
    manifest = write_manifest(tmp_path / f"m.{kind}", [
        {"input": "lib/a.obj", "method": "lscm", "output": "first"},
        {"input": "lib/b.obj", "placement": "in_place"},
        {"input": "lib/g.obj", "constraints": "line.json", "output": "grid_line"},
        {"input": "lib/c.obj", "constraints": "broken.json"},
    ])
    out = tmp_path / "out"
    assert run(["--manifest", manifest, "--out", out, "--jobs", "0"]) == batch.EXIT_USAGE
    entries = {e["report"]: e for e in json.loads((out / "summary.json").read_text())["inputs"]}
    first = entries[str(out / "first.json")]
    assert first["method"] == "LSCM" and first["status"] == "ok"
    assert (out / "first.obj").exists() and not (out / "a.obj").exists()
    assert entries[str(out / "b.json")]["method"] == "ARAP"
    line = json.loads((out / "grid_line.json").read_text())["objects"][0]
    assert [c["type"] for c in line["constraints"]] == ["line"] and line["status"] == "ok"
    bad = entries[str(out / "c.json")]
    assert bad["status"] == "failed" and not (out / "c.obj").exists()
    assert "row 4: constraints file broken.json" in bad["error"]


@pytest.mark.parametrize("rows, message", [
    ([{"input": "a.obj", "output": "x"}, {"input": "b.obj", "output": "X"}],
     "row 2: output name 'X' is also the output of row 1"),
    ([{"input": "a.obj", "output": "../escape"}], "must be a plain file name"),
    ([{"input": "a.obj", "output": "/tmp/abs"}], "must be a plain file name"),
    ([{"input": "a.obj", "output": ".."}], "must be a plain file name"),
    ([{"input": "a.obj", "output": "sub\\name"}], "must be a plain file name"),
    ([{"input": "a.obj", "method": "nope"}], "row 1: unknown method 'nope'"),
    ([{"input": "missing.obj"}], "row 1: input not found: missing.obj"),
    ([{"input": "a.obj", "colour": "red"}], "row 1: unknown column(s) colour"),
])
def test_manifest_errors_run_nothing(tmp_path, capsys, rows, message):
    small_inputs(tmp_path, ("a", "b"))
    manifest = write_manifest(tmp_path / "m.json", rows)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as info:
        run(["--manifest", manifest, "--out", out])
    assert info.value.code == batch.EXIT_USAGE and message in capsys.readouterr().err
    assert not [p for p in out.iterdir()] and not (tmp_path.parent / "escape.obj").exists()


def test_bad_run_options_and_unwritable_output(tmp_path, capsys):
    (src,) = small_inputs(tmp_path / "in", ("a",))
    (tmp_path / "file").write_text("")
    for argv, message in [
            (["--out", tmp_path / "file" / "o"], "cannot create output folder"),
            (["--out", tmp_path / "o", "--jobs", "-1"], "--jobs must be 0 or more"),
            (["--out", tmp_path / "o", "--timeout", "0"], "--timeout must be a positive"),
            (["--out", tmp_path / "o", "--jobs", "0", "--timeout", "5"], "not with --jobs 0"),
            (["--out", tmp_path / "o", "--chunk", "3/2"], "expected K/N with 1 <= K <= N"),
            (["--out", tmp_path / "o", "--dask", "local:0"], "needs N >= 1"),
            (["--out", tmp_path / "o", "--dask", "local:2", "--jobs", "2"], "do not combine"),
            (["--out", tmp_path / "o", "--manifest", tmp_path / "m.json"], "not both")]:
        with pytest.raises(SystemExit) as info:
            run([src, *argv])
        assert info.value.code == 2 and message in capsys.readouterr().err, message


def read_only_folder(path: Path):
    """Make ``path`` refuse new files: mode 0555, or (root ignores modes) the immutable flag;
    returns the undo function, or None when neither works here."""
    path.chmod(0o555)
    try:
        (path / "probe").touch()
    except OSError:
        return lambda: path.chmod(0o755)
    (path / "probe").unlink()
    path.chmod(0o755)
    if shutil.which("chattr") and subprocess.run(["chattr", "+i", str(path)],
                                                 capture_output=True).returncode == 0:
        return lambda: subprocess.run(["chattr", "-i", str(path)], check=True)
    return None


def test_output_folder_that_is_not_writable(tmp_path, capsys):
    (src,) = small_inputs(tmp_path / "in", ("a",))
    out = tmp_path / "locked"
    out.mkdir()
    undo = read_only_folder(out)
    if undo is None:
        pytest.skip("cannot make a folder read-only here (no permission bits for root, no "
                    "chattr)")
    try:
        with pytest.raises(SystemExit) as info:
            run([src, "--out", out])
    finally:
        undo()
    assert info.value.code == 2 and f"output folder {out} is not writable" in \
        capsys.readouterr().err
    assert list(out.iterdir()) == []


@pytest.mark.slow
@pytest.mark.blender
def test_blend_scripts_do_not_run_unless_trusted(tmp_path):
    """A .blend with a text block registered to run on load (it writes a marker file): the
    batch opens it with scripts disabled; --trust-scripts lets it run (the test can see it)."""
    pytest.importorskip("bpy")
    marker = tmp_path / "marker.txt"
    src = tmp_path / "evil.blend"
    code = ("import sys, bpy; bpy.ops.wm.read_factory_settings(use_empty=True); "
            "bpy.ops.mesh.primitive_grid_add(x_subdivisions=4, y_subdivisions=4); "
            "t = bpy.data.texts.new('evil.py'); t.write(sys.argv[1]); t.use_module = True; "
            "bpy.ops.wm.save_as_mainfile(filepath=sys.argv[2])")
    payload = f"open({str(marker)!r}, 'w').write('ran')\n"
    subprocess.run([sys.executable, "-c", code, payload, str(src)], check=True,
                   capture_output=True, timeout=120)
    assert not marker.exists()
    for jobs in ("0", "1"):
        assert run([src, "--out", tmp_path / f"out{jobs}", "--jobs", jobs]) == batch.EXIT_OK
        assert not marker.exists(), f"--jobs {jobs}: the registered text block ran"
    assert run([src, "--out", tmp_path / "trusted", "--jobs", "1", "--trust-scripts"]) == 0
    assert marker.read_text() == "ran"


@pytest.mark.slow
def test_dask_local_cluster_matches_jobs_1(real_inputs, tmp_path, capsys):
    pytest.importorskip("distributed")
    inputs = real_inputs + small_inputs(tmp_path / "in", ("a",))
    assert run([*inputs, "--out", tmp_path / "j1", "--jobs", "1"]) == batch.EXIT_DEGRADED
    assert run([*inputs, "--out", tmp_path / "dask", "--dask", "local:2"]) == \
        batch.EXIT_DEGRADED
    assert_same_outputs([p.stem for p in inputs], tmp_path / "j1", tmp_path / "dask")
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("j1", "dask"))
    assert b["engine"] == "dask local:2" and b["exit_status"] == a["exit_status"]
    assert [(e["status"], e["metrics"]) for e in a["inputs"]] == \
        [(e["status"], e["metrics"]) for e in b["inputs"]]


@pytest.mark.slow
def test_unreachable_dask_scheduler_is_a_clear_error(tmp_path, capsys):
    pytest.importorskip("distributed")
    (src,) = small_inputs(tmp_path / "in", ("a",))
    t0 = time.monotonic()
    rc = run([src, "--out", tmp_path / "o", "--dask", "tcp://127.0.0.1:9"])
    assert time.monotonic() - t0 <= 10
    assert rc == batch.EXIT_USAGE
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert not (tmp_path / "o" / "a.obj").exists()


@pytest.mark.parametrize("n", [0, 1, 5, 7, 200])
@pytest.mark.parametrize("chunks", [1, 3, 8])
def test_chunks_split_inputs_in_order_once(n, chunks):
    from constrained_unwrap.batch.cli import chunk_slice
    parts = [list(range(n))[chunk_slice(n, (k, chunks))] for k in range(1, chunks + 1)]
    assert sum(parts, []) == list(range(n))
    assert max(map(len, parts)) - min(map(len, parts)) <= 1


def test_no_png_and_ok_degraded(tmp_path):
    """--no-png writes everything but the picture (the same mesh bytes); --ok-degraded turns
    status 3 into 0 and leaves 1 and 2 alone."""
    (src,) = small_inputs(tmp_path / "in", ("a",))
    assert run([src, "--out", tmp_path / "png", "--jobs", "0"]) == batch.EXIT_OK
    assert run([src, "--out", tmp_path / "nopng", "--jobs", "0", "--no-png"]) == batch.EXIT_OK
    assert (tmp_path / "png" / "a.png").exists() and not (tmp_path / "nopng" / "a.png").exists()
    assert (tmp_path / "png" / "a.obj").read_bytes() == (tmp_path / "nopng" / "a.obj").read_bytes()
    # halftunnel is degraded (one flip ARAP leaves): 3, or 0 with --ok-degraded
    tunnel = mesh_path("halftunnel.off")
    assert run([tunnel, "--out", tmp_path / "t", "--no-png", "--jobs", "0"]) == 3
    assert run([tunnel, "--out", tmp_path / "t", "--no-png", "--ok-degraded"]) == 0
    assert summary(tmp_path / "t")["halftunnel"]["status"] == "degraded"
    from constrained_unwrap.batch.cli import entries_exit_status
    degraded = [{"objects": [{"status": "ok"}, {"status": "degraded"}]}]
    assert entries_exit_status(degraded) == batch.EXIT_DEGRADED
    assert entries_exit_status(degraded + [{"bad_input": True, "objects": []}]) == 2
    assert entries_exit_status(degraded + [{"objects": [{"status": "failed"}]}]) == 1


def test_every_option_reaches_the_per_input_step(tmp_path):
    """A task carries the whole parsed command line (an option added later reaches
    jobs.process_mesh_file unchanged), with the input's own values on top, and stays
    picklable without the input list."""
    import pickle
    from constrained_unwrap.batch.cli import parse_arguments
    from constrained_unwrap.batch.manifest import tasks_from_paths
    inputs = small_inputs(tmp_path / "in", ("a", "b"))
    args, files = parse_arguments([str(tmp_path / "in"), "--out", str(tmp_path / "o"),
                                   "--method", "lscm", "--margin", "0.01", "--no-png"])
    args.some_later_option = "kept"
    found = tasks_from_paths(files, args)
    assert [t.input for t in found] == [str(p.resolve()) for p in inputs]
    ns = pickle.loads(pickle.dumps(found[1])).args()
    assert (ns.method, ns.margin, ns.no_png, ns.some_later_option) == ("LSCM", 0.01, True,
                                                                        "kept")
    assert not hasattr(ns, "inputs")
