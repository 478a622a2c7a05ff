"""Gridify against Blender's Follow Active Quads on the same selections.

Today an artist unwraps, makes one quad the active face and runs UV > Follow Active Quads
(``bpy.ops.uv.follow_active_quads(mode='LENGTH_AVERAGE')``), which lays every selected quad
out from the active one along its edge loops. Ours, ``uv.cu_gridify``, unwraps the selection
with the quads' edge loops as hard lines locked alternately to U and V (ARAP for the rest).
Both start from the same Blender Unwrap (ANGLE_BASED) of the same selection, in the same
bpy session.

Cases: the doubly curved 12 x 10 grid with a collapsed edge (a valence-6 pole, two triangles)
and a split quad (tests/gridify_meshes.collapsed_grid), and patches of
tests/meshes/halftunnel.off joined back into quads (``ring_patch(polygon, 5)``, with the poles
and triangles the table counts; "quad poles" are interior vertices with quads only, not four
of them — the collapsed grid's valence-6 vertex also touches its two triangles).

Reported, on the stored float32 UVs of the selected faces: straightness (the worst grid line's
max distance to its fitted line / its UV length, over the lines Gridify builds), right angles
(the worst and the median |cos| between a U and a V line edge at their crossing
vertices), symmetric
Dirichlet mean and flips (``solvers.metrics.distortion`` over the selection's triangles, scale
removed; flips counted against the majority orientation), wall and CPU seconds of the
operator call.

A second table: Unfold Along Axis keeping U on the first four patches after their V was
spoiled (``unfold_table``).

A third (``large_table``, alone with ``--large``, no bpy needed): building Gridify's lines
(``constraints.presets.grid_lines``) on large selections, the numpy version against the
loop-by-loop one it replaced (tests/gridify_reference.py), best of three runs each, and
whether their lines are identical.

Run: ``PYTHONPATH=<pkg> .venv/bin/python benchmarks/gridify_bench.py [--large]``; prints
Markdown tables and writes ``bench_out/gridify.json`` (``gridify_large.json``).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE))

PATCHES = [(37, 5), (0, 5), (259, 5), (481, 5), (111, 3), (592, 3)]


def make_object(bpy, P, polys, name):
    me = bpy.data.meshes.new(name)
    me.from_pydata([tuple(p) for p in P], [], [tuple(int(v) for v in f) for f in polys])
    me.update()
    me.uv_layers.new(name="UVMap")
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def select(bpy, ob, mask, active):
    """Edit Mode on `ob` with exactly the masked faces selected and `active` the active one."""
    import bmesh
    for o in bpy.context.scene.objects:
        o.select_set(False)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bpy.ops.mesh.select_all(action='DESELECT')
    bm = bmesh.from_edit_mesh(ob.data)
    bm.faces.ensure_lookup_table()
    for f in np.flatnonzero(mask):
        bm.faces[int(f)].select_set(True)
    bm.faces.active = bm.faces[int(active)]
    bmesh.update_edit_mesh(ob.data)


def measure(ob, mask, lines):
    from constrained_unwrap.bridge import mesh_data
    from constrained_unwrap.solvers.metrics import distortion
    me = ob.data
    uv = mesh_data.read_uv(me).astype(np.float64)
    arrays = mesh_data.read_mesh(me)
    cv = arrays.corner_verts
    sel = np.repeat(mask, arrays.face_sizes)
    vuv = np.full((len(me.vertices), 2), np.nan)
    vuv[cv[sel][::-1]] = uv[sel][::-1]
    straight, coss = 0.0, []
    nxt = {}
    for c in lines:
        P = vuv[c.vertices]
        X = P - P.mean(axis=0)
        _, _, Vt = np.linalg.svd(X)
        straight = max(straight, np.abs(X @ Vt[1]).max()
                       / np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
        for a, b in zip(c.vertices[:-1], c.vertices[1:]):
            nxt.setdefault((c.direction, int(a)), int(b))
    for (d, a), b in nxt.items():
        if d == "U" and ("V", a) in nxt:
            e1, e2 = vuv[b] - vuv[a], vuv[nxt[("V", a)]] - vuv[a]
            coss.append(abs(e1 @ e2) / (np.linalg.norm(e1) * np.linalg.norm(e2)))
    tris = arrays.corner_tris[mask[arrays.tri_faces]]
    V = arrays.positions[cv[tris]].reshape(-1, 3)
    F = np.arange(len(V)).reshape(-1, 3)
    m = distortion(V, F, uv[tris].reshape(-1, 2))
    flips = min(m["flipped"], len(F) - m["flipped"])
    return straight, (max(coss), float(np.median(coss))), m["symmetric_dirichlet_mean"], flips


def cases():
    from gridify_meshes import collapsed_grid, halftunnel_quads, ring_patch
    P, polys = collapsed_grid()
    yield "collapsed grid 12x10", P, polys, np.ones(len(polys), bool), 0
    V, fs, cv = halftunnel_quads()
    start = np.cumsum(fs) - fs
    polys = [cv[a:a + n] for a, n in zip(start, fs)]
    for face, rings in PATCHES:
        yield f"halftunnel patch {face}/{rings}", V, polys, ring_patch(fs, cv, face, rings), face


def main():
    import bpy
    import constrained_unwrap
    from constrained_unwrap.constraints.presets import grid_lines, poles
    from timing import Clock, save
    bpy.ops.wm.read_factory_settings(use_empty=True)
    constrained_unwrap.register()
    rows = []
    print("| selection | quads | quad poles | triangles | method | straightness | worst cos "
          "| median cos | SD mean | flips | status | wall s | CPU s |")
    print("|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---|---:|---:|")
    for name, P, polys, mask, active in cases():
        fs = np.array([len(p) for p in polys])
        cvs = np.concatenate(polys)
        for method in ("Follow Active Quads", "Gridify"):
            ob = make_object(bpy, P, polys, name)
            select(bpy, ob, mask, active)
            bpy.ops.uv.unwrap(method='ANGLE_BASED', margin=0.001)
            bpy.ops.object.mode_set(mode='OBJECT')
            from constrained_unwrap.bridge import mesh_data
            uv0 = mesh_data.read_uv(ob.data).copy()
            lines, _ = grid_lines(fs, cvs, mask, uv0)
            bpy.ops.object.mode_set(mode='EDIT')
            status = "-"               # Blender reports no status
            with Clock() as clock:
                if method == "Gridify":
                    bpy.ops.uv.cu_gridify()
                    status = bpy.context.scene.constrained_unwrap.last_status
                else:
                    bpy.ops.uv.follow_active_quads(mode='LENGTH_AVERAGE')
            bpy.ops.object.mode_set(mode='OBJECT')
            s, c, sd, flips = measure(ob, mask, lines)
            row = dict(selection=name, quads=int((fs[mask] == 4).sum()),
                       poles=len(poles(fs, cvs, mask)), triangles=int((fs[mask] == 3).sum()),
                       method=method, straightness=s, worst_cos=c[0], median_cos=c[1], sd_mean=sd, flips=flips,
                       status=status, wall=clock.wall, cpu=clock.cpu)
            rows.append(row)
            print(f"| {name} | {row['quads']} | {row['poles']} | {row['triangles']} | {method} "
                  f"| {s:.1e} | {c[0]:.1e} | {c[1]:.1e} | {sd:.4f} | {flips} | {status} | {clock.wall:.3f} "
                  f"| {clock.cpu:.3f} |", flush=True)
            bpy.data.objects.remove(ob)
    save("gridify.json", rows + unfold_table())


def unfold_table():
    """Unfold keeping U on halftunnel patches whose V was squashed to 0.6 and waved
    (0.05 sin 20u) after a free ARAP unwrap: SD before, after, and the free optimum."""
    from constrained_unwrap import presets
    from constrained_unwrap.bridge.arrays import polygon_arrays
    from gridify_meshes import halftunnel_quads, ring_patch
    from timing import Clock
    V, fs, cv = halftunnel_quads()
    rows = []
    print("\n| patch | SD before | SD after (U kept) | SD free ARAP | rounds | flips | wall s "
          "| CPU s |\n|---|---:|---:|---:|---:|---:|---:|---:|")
    for face, rings in PATCHES[:4]:
        mask = ring_patch(fs, cv, face, rings)
        good = presets.solve_arrays(polygon_arrays(V, fs, cv),
                                    presets.UnwrapSettings(method="ARAP"), mask)
        uv = good.loop_uv.copy()
        uv[:, 1] = 0.6 * uv[:, 1] + 0.05 * np.sin(20 * uv[:, 0])
        arrays = polygon_arrays(V, fs, cv, uv)
        with Clock() as clock:
            s = presets.unfold_axis_arrays(arrays, "U", mask)
        row = dict(patch=f"{face}/{rings}", sd_before=s.metrics_before["symmetric_dirichlet_mean"],
                   sd_after=s.metrics["symmetric_dirichlet_mean"],
                   sd_free=good.metrics["symmetric_dirichlet_mean"],
                   rounds=s.islands[0].rounds, flips=s.metrics["flipped"], wall=clock.wall,
                   cpu=clock.cpu)
        rows.append(row)
        print(f"| {row['patch']} | {row['sd_before']:.4f} | {row['sd_after']:.4f} "
              f"| {row['sd_free']:.4f} | {row['rounds']} | {row['flips']} | {clock.wall:.3f} "
              f"| {clock.cpu:.3f} |", flush=True)
    return rows


def _quad_grid(n: int):
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    return np.full(len(q), 4), q.ravel()


def large_cases():
    from constrained_unwrap.bridge.meshio import read_mesh
    from gridify_meshes import halftunnel_quads
    from meshgen import mesh_path
    for n in (100, 200):
        fs, cv = _quad_grid(n)
        yield f"quad grid {n}x{n}", fs, cv, np.ones(len(fs), bool)
    fs, cv = _quad_grid(200)
    yield "quad grid 200x200, 10 % of quads left out", fs, cv, \
        np.random.default_rng(0).random(len(fs)) >= 0.1
    _, fs, cv = halftunnel_quads()
    yield "halftunnel, all quads", fs, cv, np.ones(len(fs), bool)
    face = read_mesh(mesh_path("face.obj"))
    yield "face.obj", face.face_sizes, face.corner_verts, np.ones(len(face.face_sizes), bool)


def large_table():
    """grid_lines, numpy against the loop version, on large selections (module docstring)."""
    from constrained_unwrap.constraints.presets import grid_lines
    from constrained_unwrap.solvers.errors import ConstraintError
    from gridify_reference import reference_grid_lines
    from timing import Clock, save
    rows = []
    print("\n| selection | quads | lines | loops: wall s | loops: CPU s | numpy: wall s "
          "| numpy: CPU s | CPU ratio | identical |\n|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for name, fs, cv, mask in large_cases():
        quads = int((mask & (fs == 4)).sum())
        if quads == 0:
            print(f"| {name} | 0 | - | - | - | - | - | - | no quads ({len(fs)} faces, "
                  f"largest {int(fs.max())} corners): Gridify's named error |")
            try:
                grid_lines(fs, cv, mask)
            except ConstraintError:
                pass
            continue
        out, best = {}, {}
        for key, fn in (("loops", reference_grid_lines), ("numpy", grid_lines)):
            runs = []
            for _ in range(3):
                with Clock() as clock:
                    out[key] = fn(fs, cv, mask)
                runs.append(clock)
            best[key] = min(runs, key=lambda c: c.cpu)
        same = out["loops"][1] == out["numpy"][1] and all(
            a.name == b.name and a.direction == b.direction
            and np.array_equal(a.vertices, b.vertices)
            for a, b in zip(out["loops"][0], out["numpy"][0])) \
            and len(out["loops"][0]) == len(out["numpy"][0])
        row = dict(selection=name, quads=quads, lines=len(out["numpy"][0]),
                   loops_wall=best["loops"].wall, loops_cpu=best["loops"].cpu,
                   numpy_wall=best["numpy"].wall, numpy_cpu=best["numpy"].cpu, identical=same)
        rows.append(row)
        print(f"| {name} | {quads} | {row['lines']} | {row['loops_wall']:.3f} "
              f"| {row['loops_cpu']:.3f} | {row['numpy_wall']:.3f} | {row['numpy_cpu']:.3f} "
              f"| {row['loops_cpu'] / row['numpy_cpu']:.1f}x | {'yes' if same else 'NO'} |",
              flush=True)
    save("gridify_large.json", rows)
    return rows


if __name__ == "__main__":
    if "--large" in sys.argv:
        large_table()
    else:
        main()
        large_table()
