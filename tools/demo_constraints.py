"""The constraints demo of ``make demo``: one real mesh, three constraints, Blender's way
against ours, as pictures.

The mesh is ``tests/meshes/camelhead.off`` (one boundary loop: a disc, no seams needed). On
it: a straight line (the middle third of the interior chain of ``benchmarks/straighten.py``),
a circle and a
rectangle (the boundary loops of two geodesic discs of the surface, away from the line and
each other; the rectangle's four sides are four equal stretches of its loop). Two layouts:

- Blender: ``uv.unwrap`` (ANGLE_BASED, its default), then UV > Align > Straighten on the
  line's UVs (``benchmarks.straighten.blender_straighten``): what an artist does today;
  Blender has no tool that makes a loop a circle or a rectangle inside the unwrap;
- ours: the default method with the three constraints as hard constraints (``solve_island``).

Both are measured with ``constraints.verify.constraint_checks`` (the residuals the add-on
reports) and ``solvers.metrics.distortion``, and drawn: the UV layouts shaded by conformal
distortion with the constraints in colour and a legend, and a small Cycles render (CPU) of
the model with a checker texture through each layout.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MESH = "camelhead.off"
COLOURS = {"line": (30, 90, 230), "circle": (20, 160, 60), "rectangle": (235, 130, 0)}
LAYOUT_SIZE = 420


def read_demo_mesh():
    """(V (n,3), F (m,3)) of tests/meshes/MESH (the repository's gzipped copy)."""
    sys.path.insert(0, str(REPO / "tests"))
    from meshgen import mesh_path
    from constrained_unwrap.bridge import meshio
    poly = meshio.read_mesh(mesh_path(MESH))
    if not (poly.face_sizes == 3).all():
        raise ValueError(f"{MESH}: the demo expects triangles")
    return poly.V, poly.corner_verts.reshape(-1, 3).astype(np.int64)


# ------------------------------------------------------------------------- constraints (pure)
def _graph(V, F):
    from scipy.sparse import coo_matrix
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1),
                  axis=0)
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    n = len(V)
    return coo_matrix((np.concatenate([w, w]), (np.concatenate([E[:, 0], E[:, 1]]),
                                                np.concatenate([E[:, 1], E[:, 0]]))),
                      shape=(n, n)).tocsr()


def _boundary_edge_count(F: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """(m,) how many edges of each triangle lie on the boundary of the ``inside`` faces."""
    n = int(F.max()) + 1
    E = np.sort(np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=2)
    key = E[..., 0] * n + E[..., 1]                 # (m,3)
    uniq, inv = np.unique(key, return_inverse=True)
    inv = inv.reshape(key.shape)
    count = np.zeros(len(uniq), dtype=np.int64)
    np.add.at(count, inv[inside].ravel(), 1)
    on = count[inv] == 1                            # edge with exactly one inside face
    # for an outside triangle, its edge is on the boundary when the one face there is inside
    return on.sum(axis=1)


def disc_loop(F: np.ndarray, dist: np.ndarray, radius: float) -> np.ndarray | None:
    """The boundary of the faces with every corner closer than ``radius`` (``dist`` per
    vertex), as one vertex loop counter-clockwise around those faces (they lie on its left,
    as the faces are ordered); None when that boundary is not one simple loop."""
    inside = (dist[F] < radius).all(axis=1)
    if not inside.any():
        return None
    # a triangle with two edges on the loop would be flattened by a straight side: smooth
    # such notches and ears away (toggle the triangle) until there are none
    for _ in range(50):
        on = _boundary_edge_count(F, inside)
        ears = np.flatnonzero(on >= 2)
        if len(ears) == 0:
            break
        inside[ears] = ~inside[ears]
    T = F[inside]
    directed = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    keys = {tuple(e) for e in directed}
    boundary = [tuple(e) for e in directed if (e[1], e[0]) not in keys]
    nxt = {}
    for a, b in boundary:
        if a in nxt:
            return None                           # a vertex where the region pinches
        nxt[a] = b
    start = boundary[0][0]
    loop = [start]
    while nxt[loop[-1]] != start:
        loop.append(nxt[loop[-1]])
        if len(loop) > len(boundary):
            return None
    return np.array(loop, dtype=np.int64) if len(loop) == len(boundary) else None


def demo_constraints(V: np.ndarray, F: np.ndarray):
    """The line, circle and rectangle of the module docstring (mesh-vertex indices).

    Returns [line, circle, rectangle] as ``constraints.model.Constraint``.
    """
    from scipy.sparse.csgraph import dijkstra
    sys.path.insert(0, str(REPO / "benchmarks"))
    from straighten import interior_chain
    from constrained_unwrap.constraints.model import Constraint
    G = _graph(V, F)
    # the middle third of the longest interior chain, away from the circle and the rectangle
    # (the whole chain with both also ends flip-free: tests/test_arap_flipfree.py)
    full = interior_chain(V, F)
    chain = full[len(full) // 3: 2 * len(full) // 3]
    size = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    radius = 0.09 * size
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    E, count = np.unique(E, axis=0, return_counts=True)
    boundary = np.unique(E[count == 1])
    # keep-away distance: from the boundary and the line, then from each disc placed
    away = dijkstra(G, indices=np.concatenate([boundary, full]), min_only=True)
    loops = []
    for _ in range(2):
        order = np.argsort(-away)
        for c in order[:200]:
            dist = dijkstra(G, indices=int(c), limit=2 * radius)
            if away[c] < 2.2 * radius:
                break
            loop = disc_loop(F, dist, radius)
            if loop is not None and len(loop) >= 16:
                loops.append(loop)
                away = np.minimum(away, dijkstra(G, indices=loop, min_only=True))
                break
        else:
            raise ValueError("no room for a circle and a rectangle on this mesh")
    if len(loops) < 2:
        raise ValueError("no room for a circle and a rectangle on this mesh")
    circle, ring = loops
    k = len(ring)
    cut = [round(i * k / 4) for i in range(4)] + [k]
    closed = np.concatenate([ring, ring[:1]])
    sides = [closed[cut[i]:cut[i + 1] + 1] for i in range(4)]
    return [Constraint("line", "line", vertices=chain),
            Constraint("circle", "circle", vertices=circle),
            Constraint("rectangle", "rectangle", sides=sides)]


def constraint_polylines(c) -> list[np.ndarray]:
    """Vertex index paths to draw for a constraint (closed loops repeat their first)."""
    if c.type == "line":
        return [np.asarray(c.vertices)]
    if c.type == "circle":
        return [np.concatenate([c.vertices, c.vertices[:1]])]
    return [np.asarray(s) for s in c.sides]


def normalised(UV: np.ndarray, F: np.ndarray) -> np.ndarray:
    """UV moved and scaled (no rotation) to a UV area of 0.5 centred at (0.5, 0.5): both
    layouts at the same texel density for the checker, drawn at the same scale."""
    t = UV[F]
    area = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                        - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0])).sum()
    s = np.sqrt(0.5 / area)
    centre = 0.5 * (UV.min(axis=0) + UV.max(axis=0))
    return (UV - centre) * s + 0.5


def measure(V, F, UV, constraints) -> dict:
    from constrained_unwrap.constraints.verify import constraint_checks
    from constrained_unwrap.solvers.metrics import distortion
    m = distortion(V, F, UV)
    row = {r.type: r.residual for r in constraint_checks(V, F, UV, constraints)}
    row.update(conformal_mean=float(m["conformal_mean"]),
               area_distortion_mean=float(m["area_distortion_mean"]),
               flipped=int(m["flipped"]))
    return row


# ---------------------------------------------------------------------------------- pictures
def _font(size: int):
    from PIL import ImageFont
    return ImageFont.load_default(size=size)


def layout_picture(V, F, UV, constraints, title: str):
    """A PIL image: the layout shaded by conformal distortion (``bridge.layout_png``), the
    constraints on top in their colours, the title above."""
    from PIL import Image, ImageDraw
    from constrained_unwrap.bridge.layout_png import render_layout
    lo, hi = UV.min(axis=0), UV.max(axis=0)
    span = float((hi - lo).max()) * 1.06
    mid = 0.5 * (lo + hi)
    bounds = (mid[0] - span / 2, mid[1] - span / 2, mid[0] + span / 2, mid[1] + span / 2)
    img = Image.fromarray(render_layout(UV, F, V, size=LAYOUT_SIZE, edges=False,
                                        bounds=bounds))
    draw = ImageDraw.Draw(img)
    pad, scale = 4, (LAYOUT_SIZE - 1 - 8) / span

    def px(points):
        return [(pad + (u - bounds[0]) * scale, LAYOUT_SIZE - 1 - pad - (v - bounds[1]) * scale)
                for u, v in points]
    for c in constraints:
        for path in constraint_polylines(c):
            draw.line(px(UV[path]), fill=COLOURS[c.type], width=3)
    out = Image.new("RGB", (LAYOUT_SIZE, LAYOUT_SIZE + 30), "white")
    out.paste(img, (0, 30))
    ImageDraw.Draw(out).text((8, 6), title, fill="black", font=_font(16))
    return out


def legend(width: int):
    """The key: the distortion grey ramp (as ``layout_png`` shades, sigma1/sigma2 from 1 to
    3 and beyond), flipped triangles, the constraint colours."""
    from PIL import Image, ImageDraw
    img = Image.new("RGB", (width, 64), "white")
    draw = ImageDraw.Draw(img)
    font = _font(13)
    x0, x1 = 12, 212
    for x in range(x0, x1):
        t = (x - x0) / (x1 - x0)
        g = int(245 - 155 * t)
        draw.line([(x, 8), (x, 26)], fill=(g, g, g))
    draw.rectangle([x0, 8, x1, 26], outline=(120, 120, 120))
    for value in (1, 2, 3):
        x = x0 + (value - 1) / 2 * (x1 - x0)
        draw.line([(x, 26), (x, 31)], fill="black")
        draw.text((x - 4, 32), f"{value}{'+' if value == 3 else ''}", fill="black", font=font)
    draw.text((x0, 47), "conformal distortion sigma1/sigma2", fill="black", font=font)
    x = 250
    draw.rectangle([x, 10, x + 16, 24], fill=(220, 30, 30))
    draw.text((x + 22, 10), "flipped", fill="black", font=font)
    x = 340
    for name, colour in COLOURS.items():
        draw.line([(x, 17), (x + 26, 17)], fill=colour, width=4)
        draw.text((x + 32, 10), name, fill="black", font=font)
        x += 32 + 9 * len(name) + 24
    return img


def side_by_side(images, gap: int = 8):
    from PIL import Image
    w = sum(i.width for i in images) + gap * (len(images) - 1)
    h = max(i.height for i in images)
    out = Image.new("RGB", (w, h), "white")
    x = 0
    for i in images:
        out.paste(i, (x, 0))
        x += i.width + gap
    return out


def stacked(images):
    from PIL import Image
    w = max(i.width for i in images)
    out = Image.new("RGB", (w, sum(i.height for i in images)), "white")
    y = 0
    for i in images:
        out.paste(i, (0, y))
        y += i.height
    return out


# ------------------------------------------------------------------------------ Cycles render
RENDER_SIZE = (320, 240)
RENDER_SAMPLES = 16


def _view(V: np.ndarray):
    """(centre, view, up, radius): the camera looks at the mesh's centre along its middle
    principal axis (the camel head's profile), its longest axis across the picture."""
    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    axes = np.linalg.svd(V - V.mean(axis=0), full_matrices=False)[2]
    radius = float(np.linalg.norm(V - centre, axis=1).max())
    return centre, axes[1], axes[2], radius


def render_checker(V, F, layouts, folder: Path, normal_sign: float = 1.0):
    """Cycles (CPU) renders of the mesh with a checker through each UV layout.

    layouts : [(name, UV (n,2))]; returns [PIL image] in that order (files kept in
    ``folder``).
    """
    import bpy
    from mathutils import Vector
    from PIL import Image
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    me = bpy.data.meshes.new("model")
    me.from_pydata([tuple(p) for p in V], [], [tuple(int(i) for i in f) for f in F])
    me.update()
    me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), dtype=bool))
    corner_vertex = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("vertex_index", corner_vertex)
    for name, UV in layouts:
        layer = me.uv_layers.new(name=name)
        me.uv_layers[layer.name].data.foreach_set(
            "uv", np.asarray(UV, np.float32)[corner_vertex].ravel())
    ob = bpy.data.objects.new("model", me)
    scene.collection.objects.link(ob)
    mat = bpy.data.materials.new("checker")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    uvmap = nodes.new("ShaderNodeUVMap")
    checker = nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = 24.0
    checker.inputs["Color1"].default_value = (0.9, 0.9, 0.9, 1)
    checker.inputs["Color2"].default_value = (0.08, 0.08, 0.08, 1)
    links.new(uvmap.outputs["UV"], checker.inputs["Vector"])
    links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.8
    me.materials.append(mat)

    centre, view, up, radius = _view(V)
    cam_data = bpy.data.cameras.new("camera")
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    from mathutils import Matrix
    z = normal_sign * view                   # the camera looks down its -Z
    x = np.cross(up, z)
    cam.matrix_world = Matrix.Translation(Vector(centre + z * 2.9 * radius)) @ Matrix(
        [[x[0], up[0], z[0]], [x[1], up[1], z[1]], [x[2], up[2], z[2]]]).to_4x4()
    scene.camera = cam
    sun_data = bpy.data.lights.new("sun", type='SUN')
    sun_data.energy = 4.0
    sun = bpy.data.objects.new("sun", sun_data)
    sun.matrix_world = cam.matrix_world
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.8
    scene.world = world

    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = RENDER_SAMPLES
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = RENDER_SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    images = []
    folder.mkdir(parents=True, exist_ok=True)
    for name, _ in layouts:
        uvmap.uv_map = name
        path = folder / f"render_{name}.png"
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        images.append(Image.open(path).convert("RGB"))
    return images


# ------------------------------------------------------------------------------------ driver
def markdown(rows: dict) -> str:
    head = ("| layout | line residual | circle residual | rectangle residual | conformal mean "
            "| area distortion mean | flips | time s (wall / CPU) |")
    lines = [head, "|" + "---|" * 8]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['line']:.2e} | {r['circle']:.2e} | {r['rectangle']:.2e} "
                     f"| {r['conformal_mean']:.3f} | {r['area_distortion_mean']:.3f} "
                     f"| {r['flipped']} | {r['wall_s']:.2f} / {r['cpu_s']:.2f} |")
    return "\n".join(lines)


def run(out: Path, docs: Path | None = None) -> dict:
    """Solve both layouts, measure them, write ``out/demo_constraints_layout.png`` and
    ``out/demo_constraints_render.png`` (copied to ``docs`` when given); returns the rows."""
    import time
    sys.path.insert(0, str(REPO / "benchmarks"))
    from straighten import blender_straighten
    from constrained_unwrap.solve import solve_island
    from constrained_unwrap.solvers.methods import METHODS
    V, F = read_demo_mesh()
    constraints = demo_constraints(V, F)
    method = next(iter(METHODS))
    t0, c0 = time.perf_counter(), time.process_time()
    _, blender = blender_straighten(V, F, constraints[0].vertices, method="ANGLE_BASED")
    t1, c1 = time.perf_counter(), time.process_time()
    ours, _ = solve_island(method, V, F, constraints=constraints)
    t2, c2 = time.perf_counter(), time.process_time()
    rows = {"Blender ANGLE_BASED unwrap + Straighten": {**measure(V, F, blender, constraints),
                                                       "wall_s": t1 - t0, "cpu_s": c1 - c0},
            f"ours {method}, 3 hard constraints": {**measure(V, F, ours, constraints),
                                                   "wall_s": t2 - t1, "cpu_s": c2 - c1}}
    layouts = [("blender", normalised(blender, F)), ("ours", normalised(ours, F))]
    titles = ["Blender unwrap + Straighten", f"Constrained Unwrap ({method})"]
    pics = [layout_picture(V, F, UV, constraints, t) for (_, UV), t in zip(layouts, titles)]
    top = side_by_side(pics)
    layout_png = stacked([top, legend(top.width)])
    renders = render_checker(V, F, layouts, out / "renders")
    from PIL import Image, ImageDraw
    labelled = []
    for img, t in zip(renders, titles):
        canvas = Image.new("RGB", (img.width, img.height + 24), "white")
        canvas.paste(img, (0, 24))
        ImageDraw.Draw(canvas).text((6, 4), t, fill="black", font=_font(14))
        labelled.append(canvas)
    render_png = side_by_side(labelled)
    out.mkdir(parents=True, exist_ok=True)
    for folder in [out] + ([docs] if docs else []):
        layout_png.save(folder / "demo_constraints_layout.png", optimize=True)
        render_png.save(folder / "demo_constraints_render.png", optimize=True)
    return rows


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "demo_out"))
    ap.add_argument("--docs", action="store_true", help="also write the pictures to docs/")
    a = ap.parse_args()
    sys.path.insert(0, str(REPO.parent))
    print(markdown(run(Path(a.out), REPO / "docs" if a.docs else None)))
