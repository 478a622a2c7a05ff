"""`make demo`: build a few meshes with Blender's own primitives, batch-unwrap them against
xatlas, and print a comparison table.

Inputs go to ``demo_out/inputs/``, results (OBJ/blend with UVs, JSON, PNG) to ``demo_out/``:

- ``suzanne.blend``: Blender's monkey (``primitive_monkey_add``) with seams marked from
  Smart UV Project islands (``uv.seams_from_islands``);
- ``saddle.obj``: a subdivided grid bent into a saddle z = (x^2 - y^2)/2, a curved open patch;
- ``sphere.blend``: a UV sphere cut open by a seam along one meridian, from pole to pole.

Then ``tools/demo_constraints.py``: the camel head with a line, a circle and a rectangle,
Blender's unwrap + Straighten against ours, written as pictures (``demo_out/
demo_constraints_layout.png``, ``demo_out/demo_constraints_render.png``).

Run as ``.venv/bin/python tools/demo.py`` from the repository root.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _import_package():
    try:
        import constrained_unwrap
    except ImportError:
        sys.path.insert(0, str(REPO.parent))
        import constrained_unwrap
    return constrained_unwrap


def mesh_arrays(mesh):
    """(V, face_sizes, corner_verts) of a bpy mesh, for writing it with meshio."""
    V = np.empty(3 * len(mesh.vertices), dtype=np.float32)
    mesh.vertices.foreach_get("co", V)
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    corners = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corners)
    return V.reshape(-1, 3).astype(np.float64), sizes, corners


def make_inputs(folder: Path) -> list[Path]:
    import bpy
    from constrained_unwrap.bridge import meshio
    folder.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)

    bpy.ops.mesh.primitive_monkey_add()
    monkey = bpy.context.active_object
    monkey.name = "Suzanne"
    # Suzanne has boundaries (around the eyes), so --seams auto would leave her alone and the
    # head would unwrap as one heavily stretched disc; mark seams with Blender's own tools
    # (Smart UV Project islands -> seams) and hand her over as a .blend, which keeps them.
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.uv.smart_project()
    bpy.ops.uv.seams_from_islands(mark_seams=True, mark_sharp=False)
    bpy.ops.object.mode_set(mode="OBJECT")
    suzanne = folder / "suzanne.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(suzanne))
    bpy.ops.object.delete()

    bpy.ops.mesh.primitive_grid_add(x_subdivisions=24, y_subdivisions=24, size=2.0)
    grid = bpy.context.active_object
    V, sizes, corners = mesh_arrays(grid.data)
    V[:, 2] = 0.5 * (V[:, 0] ** 2 - V[:, 1] ** 2)
    saddle = folder / "saddle.obj"
    meshio.write_obj(saddle, V, sizes, corners, header="grid bent into a saddle")

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16)
    sphere = bpy.context.active_object
    sphere.name = "Sphere"
    mesh = sphere.data
    # Seam along the meridian through +x (y = 0, x > 0): edges whose two vertices lie on it.
    co = np.empty(3 * len(mesh.vertices), dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    on = (np.abs(co[:, 1]) < 1e-5) & (co[:, 0] > -1e-5)
    on |= np.abs(np.abs(co[:, 2]) - 1) < 1e-5          # the poles
    ev = np.empty(2 * len(mesh.edges), dtype=np.int32)
    mesh.edges.foreach_get("vertices", ev)
    ev = ev.reshape(-1, 2)
    mesh.edges.foreach_set("use_seam", on[ev].all(axis=1))
    blend = folder / "sphere.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return [suzanne, saddle, blend]


def table(out: Path, inputs: list[Path]) -> str:
    rows = [("object", "status", "islands", "conformal ours", "conformal xatlas", "sym. Dirichlet ours",
             "sym. Dirichlet xatlas", "flips ours", "flips xatlas", "time ours s",
             "time xatlas s")]
    for path in inputs:
        doc = json.loads((out / f"{path.stem}.json").read_text())
        for o in doc["objects"]:
            if o["error"]:
                rows.append((o["name"], "failed", o["error"]) + ("",) * 8)
                continue
            m, b = o["metrics"], (o.get("baseline") or {})
            bm = b.get("metrics") or {}

            def num(d, k, fmt="{:.4f}"):
                return fmt.format(d[k]) if k in d and d[k] is not None else "-"
            rows.append((o["name"], o["status"], str(o["islands"]), num(m, "conformal_mean"),
                         num(bm, "conformal_mean"), num(m, "symmetric_dirichlet_mean", "{:.3f}"),
                         num(bm, "symmetric_dirichlet_mean", "{:.3f}"), str(m["flipped"]),
                         num(bm, "flipped", "{}"), f"{o['time_s']:.3f}",
                         num(b, "time_s", "{:.3f}")))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def main() -> int:
    _import_package()
    from constrained_unwrap import batch
    out = REPO / "demo_out"
    inputs = make_inputs(out / "inputs")
    print(f"inputs written to {out / 'inputs'}")
    rc = batch.main([str(p) for p in inputs] + ["--out", str(out), "--baseline", "xatlas",
                                                 "--seams", "auto", "--quiet"])
    print()
    print(table(out, inputs))
    print(f"\nUV layouts: {', '.join(str(out / (p.stem + '.png')) for p in inputs)}")
    # the constraints demo: Blender's unwrap + Straighten against ours, as pictures
    sys.path.insert(0, str(REPO / "tools"))
    import demo_constraints
    print("\n" + demo_constraints.markdown(demo_constraints.run(out)))
    print(f"pictures: {out / 'demo_constraints_layout.png'}, "
          f"{out / 'demo_constraints_render.png'} (tools/demo_constraints.py --docs "
          "writes them to docs/)")
    # 3 = everything written, some object degraded (its problems are printed above): the demo
    # did its job and shows the honest status; failures (1) and usage errors (2) fail it
    return 0 if rc in (batch.EXIT_OK, batch.EXIT_DEGRADED) else rc


if __name__ == "__main__":
    sys.exit(main())
