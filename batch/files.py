"""The batch's files: a mesh file's own UVs in, the JSON report, the layout picture and the
UV'd OBJ out (numpy only, no bpy)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..bridge import layout_png, meshio
from ..solvers.errors import UnwrapError

PNG_SIZE = 1024


def file_uvs(path: Path, poly: meshio.PolyMesh, report) -> np.ndarray | None:
    """--enforce: (L,2) float32 corner UVs of the input (as a Blender UV map holds them), or
    None with ``report.error`` set when the file has none."""
    from ..bridge.obj_uv import read_obj_corner_uv
    if path.suffix.lower() != ".obj":
        report.error = f"{path}: --enforce needs the file's UVs: use .obj with vt or .blend"
        return None
    try:
        uv = read_obj_corner_uv(path)
    except UnwrapError as exc:
        report.error = str(exc)
        return None
    if uv is None or len(uv) != len(poly.corner_verts):
        report.error = f"{path}: no UVs (vt) to enforce constraints on: unwrap it first"
        return None
    return uv.astype(np.float32)


def write_mesh_outputs(out_dir: Path, name: str, poly: meshio.PolyMesh, method: str,
                       corner_uv: np.ndarray, baseline_uv: np.ndarray | None) -> None:
    """DIR/NAME.obj with the written UVs (and DIR/NAME.xatlas.obj with the baseline's), in
    the input's vertex and face order."""
    meshio.write_obj(out_dir / f"{name}.obj", poly.V, poly.face_sizes, poly.corner_verts,
                     corner_uv, header=f"{name}: unwrapped by constrained_unwrap ({method})")
    if baseline_uv is not None:
        meshio.write_obj(out_dir / f"{name}.xatlas.obj", poly.V, poly.face_sizes,
                         poly.corner_verts, baseline_uv,
                         header=f"{name}: xatlas baseline on the same islands")


def write_reports(path: Path, out_dir: Path, reports: list, with_baseline: bool,
                  picture: bool = True) -> None:
    """DIR/NAME.json (always) and DIR/NAME.png (when ``picture`` and any object has a
    layout)."""
    doc = {"input": str(path), "objects": [r.to_json(with_baseline) for r in reports]}
    with open(out_dir / f"{path.stem}.json", "w", encoding="utf-8") as fh:
        # allow_nan=False: every number was made finite or null above; never bare Infinity
        json.dump(doc, fh, indent=2, allow_nan=False)
        fh.write("\n")
    layouts = [r.layout for r in reports if r.layout is not None]
    if layouts and picture:
        layout_png.write_png(out_dir / f"{path.stem}.png", _tile_layouts(layouts))


def _tile_layouts(layouts: list[tuple]) -> np.ndarray:
    """One picture; several objects (a .blend) get a square grid of tiles, one each."""
    cols = int(np.ceil(np.sqrt(len(layouts))))
    rows = int(np.ceil(len(layouts) / cols))
    tile = max(PNG_SIZE // cols, 128)
    img = np.full((rows * tile, cols * tile, 3), 255, dtype=np.uint8)
    for k, (V, F, UV) in enumerate(layouts):
        r, c = divmod(k, cols)
        img[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile] = layout_png.render_layout(
            UV, F, V, size=tile)
    return img
