"""Batch progress on stderr: one line per island with the seconds elapsed, --quiet silences
it, the result lines on stdout are unchanged (bpy module, background)."""
from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("bpy")

from constrained_unwrap import batch  # noqa: E402
from constrained_unwrap.bridge import meshio  # noqa: E402

from meshgen import disc  # noqa: E402

LINE = re.compile(r"two: solving island (\d) of 2 \((\d+) triangles\), (\d+\.\d\d) s elapsed")


@pytest.fixture
def two_discs(tmp_path):
    """One OBJ holding two disconnected flat discs (two islands)."""
    V, F = disc(rings=4)[:2]
    V2 = np.vstack([V, V + [3.0, 0.0, 0.0]])
    F2 = np.vstack([F, F + len(V)])
    path = tmp_path / "two.obj"
    meshio.write_obj(path, V2, np.full(len(F2), 3), F2.ravel())
    return path, len(F)


def test_one_stderr_line_per_island_with_elapsed_time(two_discs, tmp_path, capsys):
    path, n_tri = two_discs
    assert batch.main([str(path), "--out", str(tmp_path / "out"), "--no-png"]) == batch.EXIT_OK
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    matches = [LINE.fullmatch(line) for line in lines]
    assert all(matches), lines
    assert [int(m.group(1)) for m in matches] == [1, 2]
    assert all(int(m.group(2)) == n_tri for m in matches)
    elapsed = [float(m.group(3)) for m in matches]
    assert elapsed == sorted(elapsed)
    out = captured.out.splitlines()
    assert len(out) == 1 and out[0].startswith("two: ok, 2 islands")


def test_quiet_silences_progress_only(two_discs, tmp_path, capsys):
    path, _ = two_discs
    assert batch.main([str(path), "--out", str(tmp_path / "out"), "--no-png",
                       "--quiet"]) == batch.EXIT_OK
    captured = capsys.readouterr()
    assert captured.err == ""
    assert captured.out.startswith("two: ok, 2 islands")


def test_printer_never_cancels_and_quiet_is_none():
    import io
    stream = io.StringIO()
    show = batch.jobs.progress_printer("x", stream=stream)
    assert show(0, 3, "solving island 1 of 1 (4 triangles)") is False
    assert show(1, 3, "placing islands") is False          # phases other than islands: silent
    assert stream.getvalue().startswith("x: solving island 1 of 1 (4 triangles), ")
    assert stream.getvalue().count("\n") == 1
    assert batch.jobs.progress_printer("x", quiet=True) is None
