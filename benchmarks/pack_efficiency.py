"""`python benchmarks/pack_efficiency.py [--meshes halftunnel.off lion.off ...]`: packing
efficiency of PACK with the add-on's shelf packer against Blender's packer
(``bpy.ops.uv.pack_islands``), on the real meshes of tests/meshes.

Per mesh: Blender's Smart UV Project (angle limit 66°) makes the charts, ``Seams from
Islands`` turns them into seams, then the Constrained Unwrap operator (LSCM, PACK, margin
0.001) unwraps every chart and packs it, once per packer (Blender's with each shape method,
rotation on). Efficiency = UV area covered (sum of the UV triangle areas; the layouts are
overlap-free when the status is ok; a degraded island that overlaps itself counts its
overlap twice) / area of the unit square. Density spread = largest / smallest texel density
over the islands (1 = one density for all). The status is the operator's, measured on the
UVs as written (after Blender's packer for its rows). Wall and CPU seconds are those of the
whole operator (the solve is the same for every row, so differences are the packer's);
ratios against the shelf row.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from meshes import mesh_path  # noqa: E402
from timing import Clock, save  # noqa: E402

DEFAULT = ["halftunnel.off", "lion.off", "fandisk.obj", "camelhead.off"]
ROWS = [("shelf", dict(packer='SHELF')),
        ("blender CONCAVE", dict(packer='BLENDER', shape_method='CONCAVE')),
        ("blender CONVEX", dict(packer='BLENDER', shape_method='CONVEX')),
        ("blender AABB", dict(packer='BLENDER', shape_method='AABB'))]


def charted_object(name: str):
    """The mesh as a Blender object with Smart UV Project charts marked as seams, in Edit
    Mode with every face selected."""
    import bpy
    from constrained_unwrap.bridge.meshio import read_mesh
    mesh = read_mesh(mesh_path(name))
    starts = np.cumsum(mesh.face_sizes) - mesh.face_sizes
    polys = [mesh.corner_verts[s:s + k].tolist() for s, k in zip(starts, mesh.face_sizes)]
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(p) for p in mesh.V], [], polys)
    me.update()
    me.uv_layers.new(name="UVMap")
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    for other in bpy.context.scene.objects:
        other.select_set(other is ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='SELECT')
    bpy.ops.uv.smart_project(angle_limit=np.radians(66.0), island_margin=0.0)
    bpy.ops.uv.seams_from_islands()
    return ob


def coverage(ob) -> tuple[float, int, float]:
    """(UV area of the mesh's triangles, number of corners outside [0,1]², largest / smallest
    island texel density)."""
    import bpy
    from constrained_unwrap.bridge import mesh_data
    from constrained_unwrap.solvers.mesh import cross2
    bpy.ops.object.mode_set(mode='OBJECT')
    arrays = mesh_data.read_mesh(ob.data)
    bpy.ops.object.mode_set(mode='EDIT')
    uv = arrays.uv.astype(np.float64)
    t = uv[arrays.corner_tris]
    area = 0.5 * float(np.abs(cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum())
    outside = int(np.sum(np.any((uv < 0) | (uv > 1), axis=1)))
    from constrained_unwrap import texel
    d = texel.measure_arrays(arrays, 1024, np.ones(len(arrays.face_sizes), bool))
    return area, outside, d["max"] / d["min"]


def run(names):
    import bpy
    import constrained_unwrap
    bpy.ops.wm.read_factory_settings(use_empty=True)
    constrained_unwrap.register()
    rows = []
    for name in names:
        ob = charted_object(name)
        for label, options in ROWS:
            with Clock() as c:
                result = bpy.ops.uv.constrained_unwrap(method='LSCM', placement='PACK',
                                                       margin=0.001, **options)
            area, outside, spread = coverage(ob)
            found = re.search(r"(\d+) islands?", bpy.context.scene.constrained_unwrap
                              .last_report)
            n = int(found.group(1)) if found else 0
            rows.append(dict(mesh=name, packer=label, result=sorted(result)[0],
                             islands=n, status=bpy.context.scene.constrained_unwrap
                             .last_status, efficiency=area, outside=outside, spread=spread,
                             wall=c.wall, cpu=c.cpu))
        bpy.ops.object.mode_set(mode='OBJECT')
        bpy.data.objects.remove(ob)
    return rows


def table(rows) -> str:
    lines = ["| mesh | islands | status | packer | UV area covered | vs shelf | corners "
             "outside [0,1]² | density spread | wall s | CPU s |",
             "|---|---|---|---|---:|---:|---:|---:|---:|---:|"]
    shelf = {r["mesh"]: r["efficiency"] for r in rows if r["packer"] == "shelf"}
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['islands']} | {r['status']} | {r['packer']} | "
                     f"{100 * r['efficiency']:.1f} % | "
                     f"{r['efficiency'] / shelf[r['mesh']]:.2f} | {r['outside']} | "
                     f"{r['spread']:.6f} | "
                     f"{r['wall']:.2f} | {r['cpu']:.2f} |")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=DEFAULT)
    args = parser.parse_args(argv)
    rows = run(args.meshes)
    print(table(rows))
    print(f"saved {save('pack_efficiency.json', rows)}")


if __name__ == "__main__":
    main()
