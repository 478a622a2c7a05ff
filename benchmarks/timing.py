"""Wall and CPU seconds of one measured call, the factorization backend, and where results go.

The machines are shared and noisy: wall seconds say what a user waits, CPU seconds of this
process (every thread counted, Blender's own included since bpy runs in-process) are the
steadier figure for comparing methods. Both go into every benchmark table.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "bench_out"


class Clock:
    """``with Clock() as c: ...`` then ``c.wall``, ``c.cpu`` (seconds)."""

    def __enter__(self):
        self._wall, self._cpu = time.perf_counter(), time.process_time()
        self.wall = self.cpu = 0.0
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self._wall
        self.cpu = time.process_time() - self._cpu
        return False


def backend() -> str:
    """Name of the sparse factorization backend our solvers use in this process."""
    try:
        from constrained_unwrap.solvers.linalg import backend as name
    except ImportError:
        return "SuperLU"
    return str(name())


def save(name: str, data) -> Path:
    """Write a benchmark's rows to bench_out/NAME as JSON; returns the path."""
    OUT.mkdir(exist_ok=True)
    path = OUT / name
    path.write_text(json.dumps(data, indent=1))
    return path
