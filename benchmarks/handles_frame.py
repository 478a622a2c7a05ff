"""ARAP handle frames in Blender (paper ch. 7.2): solve, write and whole-frame time at 5k-100k.

One frame is ``operators.handles.HandleDrag.update``, the modal operator's own update path:
the solve (``enforce.HandleSession.update``: k local/global rounds warm-started, the factor
made once per drag) then the write (``HandleDrag.write``: the island's corner UVs into the
Edit-Mode BMesh, then ``bmesh.update_edit_mesh``). Target: <= 33 ms per frame (30 frames/s)
at 20k vertices, write included.

Mesh: a jittered quad grid (four corners per inner vertex, as a modelled surface) on a gently
curved sheet, built in bpy; its UV map is the grid itself (one island). Handles: the UV
selection of the 0.2 % of the vertices nearest the top centre; the bottom row is UV-pinned
(it stays, as an artist's anchor). A drag is G then ``--frames`` mouse moves of a small step.

Reported per size: vertices, corners written, the drag's start (read + factor), solve / write /
frame milliseconds (median and p90 of the frames; write = frame - solve), the frame's CPU
median, and cancel (every corner put back) milliseconds. One BLAS thread.

Run: ``.venv/bin/python benchmarks/handles_frame.py [--sizes 5000 20000 100000]
[--frames 30]`` (needs the ``bpy`` module); prints a Markdown table and writes
``bench_out/handles_frame.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from timing import save  # noqa: E402
BUDGET_MS = 33.0


def quad_grid(n_vertices: int, seed: int = 0):
    """(P (n,3) positions, UV (n,2), quads (m,4)): a k x k quad grid of about n_vertices,
    inner vertices jittered by up to 0.3 of the spacing (never flipped), on z = 0.1 sin 3x."""
    from meshes import jittered_quads
    UV, quads = jittered_quads(n_vertices, seed)
    P = np.column_stack([UV, 0.1 * np.sin(3 * UV[:, 0])])
    return P, UV, quads


def grid_object(n_vertices: int):
    """A mesh object in Edit Mode: the quad grid with its UV map, every face selected, the
    handle corners UV-selected and the bottom row UV-pinned (module docstring)."""
    import bpy
    from constrained_unwrap import compat
    P, UV, quads = quad_grid(n_vertices)
    me = bpy.data.meshes.new(f"grid{n_vertices}")
    me.from_pydata(P.tolist(), [], quads.tolist())
    me.update()
    cv = np.zeros(len(me.loops), np.int32)
    me.loops.foreach_get("vertex_index", cv)
    me.uv_layers.new(name="UVMap").uv.foreach_set("vector", UV[cv].astype(np.float32).ravel())
    ob = bpy.data.objects.new(me.name, me)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    # UV selection and pins are written as Object-Mode data (Edit Mode reads them on entry)
    bpy.ops.object.mode_set(mode='OBJECT')
    top = np.array([0.5, 1.0])
    handles = np.argsort(np.linalg.norm(UV - top, axis=1))[: max(1, len(UV) // 500)]
    layer = me.uv_layers.active
    compat.write_uv_vertex_selection(me, layer, np.isin(cv, handles))
    compat.write_uv_pins(me, me.uv_layers.active, UV[cv, 1] == 0.0)
    bpy.ops.object.mode_set(mode='EDIT')
    return ob


def measure(n_vertices: int, frames: int) -> dict:
    """Drag the handles of a fresh grid object for `frames` frames, then cancel."""
    from constrained_unwrap.operators.handles import HandleDrag, TransformState
    ob = grid_object(n_vertices)
    t0 = time.perf_counter()
    drag = HandleDrag(ob)
    start = time.perf_counter() - t0
    solve_times = []
    solve = drag.session.update

    def timed_solve(*args):
        t = time.perf_counter()
        out = solve(*args)
        solve_times.append(time.perf_counter() - t)
        return out

    drag.session.update = timed_solve          # the solve's share of each frame
    state = TransformState(drag.pivot, drag.pivot)
    state.event("G", "PRESS")
    step = np.array([0.004, -0.006])
    wall, cpu = [], []
    for f in range(1, frames + 1):
        state.event("MOUSEMOVE", "NOTHING", drag.pivot + f * step)
        t, c = time.perf_counter(), time.process_time()
        drag.update(*state.transform())
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    t = time.perf_counter()
    drag.cancel()
    cancel = time.perf_counter() - t
    wall, cpu, solve_ms = (1000 * np.array(a) for a in (wall, cpu, solve_times))
    write_ms = wall - solve_ms
    row = dict(n=len(ob.data.vertices), corners=len(drag.corners), start_s=start,
               cancel_ms=1000 * cancel, frame_cpu_ms=float(np.median(cpu)))
    for name, a in (("solve", solve_ms), ("write", write_ms), ("frame", wall)):
        row[f"{name}_ms"] = float(np.median(a))
        row[f"{name}_p90_ms"] = float(np.percentile(a, 90))
    return row


def table(rows) -> str:
    head = ["n", "corners", "start s", "solve ms", "write ms", "frame ms", "frame p90",
            "frame CPU ms", "of 33 ms", "cancel ms"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"{r['n']}", f"{r['corners']}", f"{r['start_s']:.2f}",
                 f"{r['solve_ms']:.1f} (p90 {r['solve_p90_ms']:.1f})",
                 f"{r['write_ms']:.1f} (p90 {r['write_p90_ms']:.1f})",
                 f"{r['frame_ms']:.1f}", f"{r['frame_p90_ms']:.1f}",
                 f"{r['frame_cpu_ms']:.1f}", f"{100 * r['frame_ms'] / BUDGET_MS:.0f} %",
                 f"{r['cancel_ms']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5000, 20000, 100000])
    parser.add_argument("--frames", type=int, default=30)
    args = parser.parse_args(argv)
    import bpy
    import constrained_unwrap
    bpy.ops.wm.read_factory_settings(use_empty=True)
    constrained_unwrap.register()
    bpy.context.scene.tool_settings.use_uv_select_sync = False   # UV selection = handles
    rows = []
    for size in args.sizes:
        rows.append(measure(size, args.frames))
        bpy.ops.object.mode_set(mode='OBJECT')
    print(table(rows))
    print(f"\nBlender {bpy.app.version_string}; OpenBLAS threads: "
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'default')}; G moves, median of "
          f"{args.frames} frames")
    save("handles_frame.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
