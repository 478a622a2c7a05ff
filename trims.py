"""Fit UV islands into a trim: a rectangle of UV space (a strip of a trim sheet).

Each selected UV island (``enforce.uv_islands``) is moved into the rectangle by a similarity:

* direction: the island's long side follows the strip's long side. An island whose
  constraints fix a direction in UV space (a line locked to U, V or an angle, an axis-aligned
  rectangle; ``unwrap._fixes_orientation``) is not turned, so its locked lines keep their
  direction; any other island is turned to its minimum-area bounding rectangle
  (``solvers.placement.min_area_rotation``), laid along the strip (a quarter turn more for a
  vertical strip).
* size (``scale_mode``): ``FIT`` the largest size that fits; ``HEIGHT`` the island's
  extent across the strip equals the strip's height (shrunk to fit, with a warning, when it
  would then be longer than the strip); ``DENSITY`` a fixed texel density (``texel``: scale
  ``density / N`` UV units per 3D unit, exact mode of ch. 6.2.2), a named error when the
  island does not fit at that density.
* position: centred in the rectangle.

Several islands fitted to one trim overlap in it, as hotspotting wants (they share the strip).
Each island may have its own rectangle (``island_rects``): the Blender operator takes the
trim from the list of the material on most of the island's faces (``island_materials``),
falling back to the scene's list for materials without trims.
Every corner UV lies inside the rectangle after float32 storage: the rectangle is inset by
a few float32 ulps of its coordinates before fitting. Nothing is written here.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import pipeline
from .solvers.errors import UnwrapError

SCALE_MODES = ("FIT", "HEIGHT", "DENSITY")
# float32 ulp relative to the rectangle's coordinates (2^-23), times a few roundings
_INSET_ULPS = 4 * 2.0 ** -23


class TrimError(UnwrapError):
    """A trim rectangle that cannot hold an island (zero or negative size, not finite, or
    too small at the requested texel density)."""


@dataclass
class TrimSolution:
    loop_uv: np.ndarray          # (L,2) float64: new UVs on masked corners, stored elsewhere
    loop_mask: np.ndarray        # (L,) bool corners that are written
    scales: list[float]          # UV scale factor applied to each island
    turned: list[bool]           # whether each island was rotated
    warnings: list[str]


def check_rect(rect) -> tuple[float, float, float, float]:
    """(u_min, v_min, u_max, v_max) as floats; TrimError when the rectangle has no area."""
    try:
        u0, v0, u1, v1 = (float(x) for x in rect)
    except (TypeError, ValueError) as err:
        raise TrimError(f"trim rectangle {rect!r} is not four numbers "
                        "(u_min, v_min, u_max, v_max)") from err
    if not all(np.isfinite((u0, v0, u1, v1))):
        raise TrimError(f"trim rectangle {rect!r} has a coordinate that is not finite")
    if not (u1 > u0 and v1 > v0):
        raise TrimError(f"trim rectangle ({u0:g}, {v0:g}) - ({u1:g}, {v1:g}) has zero size: "
                        "give u_max > u_min and v_max > v_min")
    return u0, v0, u1, v1


def _inset(rect):
    u0, v0, u1, v1 = rect
    eps = _INSET_ULPS * max(1.0, abs(u0), abs(v0), abs(u1), abs(v1))
    if not (u1 - u0 > 4 * eps and v1 - v0 > 4 * eps):
        raise TrimError(f"trim rectangle ({u0:g}, {v0:g}) - ({u1:g}, {v1:g}) is below "
                        "float32 resolution")
    return u0 + eps, v0 + eps, u1 - eps, v1 - eps


def orient(UV: np.ndarray, horizontal: bool, locked: bool) -> np.ndarray:
    """(R (2,2), turned) the rotation laying the island along the strip (module docstring)."""
    from .solvers.placement import min_area_rotation
    if locked:
        return np.eye(2), False
    R = min_area_rotation(UV - UV.mean(axis=0))
    if not horizontal:
        R = np.array([[0.0, -1.0], [1.0, 0.0]]) @ R
    return R, True


def island_scale(extent, rect, scale_mode: str, density_scale: float, index: int,
                 warnings: list[str]) -> float:
    """The factor taking an island of bounding ``extent`` (w, h) into ``rect`` (inset)."""
    u0, v0, u1, v1 = rect
    W, H = u1 - u0, v1 - v0
    w, h = float(extent[0]), float(extent[1])
    if not (w > 0 and h > 0):
        raise TrimError(f"island {index} has no UV extent: unwrap it first")
    fit = min(W / w, H / h)
    if scale_mode == "FIT":
        return fit
    if scale_mode == "HEIGHT":
        across = h if W >= H else w        # the island's size across the strip
        s = (H if W >= H else W) / across
        if s > fit * (1 + 1e-12):
            warnings.append(f"island {index}: at the strip's height it is longer than the "
                            "trim; shrunk to fit")
            return fit
        return s
    if density_scale > fit * (1 + 1e-12):
        raise TrimError(f"island {index} at that texel density is {w * density_scale:.4g} x "
                        f"{h * density_scale:.4g} UV, larger than the trim "
                        f"({W:.4g} x {H:.4g}): lower the density or pick a larger trim")
    return density_scale


def fit_arrays(arrays, rect, face_mask=None, scale_mode: str = "FIT", density=None,
               texture_size: int = 1024, locked=None, island_rects=None) -> TrimSolution:
    """Fit every masked UV island into ``rect``. Writes nothing.

    Parameters
    ----------
    arrays : ``bridge.arrays.MeshArrays`` with a UV map
    rect : (u_min, v_min, u_max, v_max) of the trim in UV units
    face_mask : (P,) bool, default the selected faces
    scale_mode : "FIT" | "HEIGHT" | "DENSITY" (module docstring)
    density, texture_size : pixels per 3D unit and N (``DENSITY`` only)
    locked : (k,) bool per island, True to keep its rotation; default none locked
    island_rects : (k,) rectangles, one per island (``enforce.uv_islands`` order) in place of
        ``rect``; default ``rect`` for all

    Raises TrimError (zero-size rectangle, island too large at the density), TexelDensityError
    (bad density), UnwrapError (no selection, no UV map, unknown mode, wrong number of
    rectangles).
    """
    from . import texel
    if island_rects is None:
        check_rect(rect)
    if scale_mode not in SCALE_MODES:
        raise UnwrapError(f"unknown trim scale mode {scale_mode!r}; use FIT, HEIGHT or DENSITY")
    k_density = (texel.exact_scale(density, texture_size) if scale_mode == "DENSITY"
                 else 0.0)
    islands, uvs, a_uv, a_3d = texel.islands_with_areas(arrays, face_mask)
    rects = [rect] * len(islands) if island_rects is None else list(island_rects)
    if len(rects) != len(islands):
        raise UnwrapError(f"{len(rects)} trim rectangles for {len(islands)} islands")
    rects = [check_rect(r) for r in rects]
    locked = [False] * len(islands) if locked is None else list(locked)
    loop_uv = arrays.uv.astype(np.float64)
    mask = np.zeros(len(loop_uv), dtype=bool)
    scales, turned, warnings = [], [], []
    for i, (isl, UV, r) in enumerate(zip(islands, uvs, rects)):
        inner = _inset(r)
        centre = 0.5 * (np.array(inner[:2]) + np.array(inner[2:]))
        R, turn = orient(UV, (r[2] - r[0]) >= (r[3] - r[1]), locked[i])
        X = UV @ R.T
        lo, hi = X.min(axis=0), X.max(axis=0)
        # at the density, one UV unit of this island is k_density / sqrt(A_uv / A_3d)
        per_uv = k_density / np.sqrt(a_uv[i] / a_3d[i]) if a_uv[i] > 0 and a_3d[i] > 0 else 0
        s = island_scale(hi - lo, inner, scale_mode, per_uv, i, warnings)
        new = centre + s * (X - 0.5 * (lo + hi))
        loop_uv[isl.corners] = new[isl.corner_vertex]
        mask[isl.corners] = True
        scales.append(s)
        turned.append(turn)
    return TrimSolution(loop_uv, mask, scales, turned, warnings)


def island_materials(arrays, face_mask, face_material) -> list[int]:
    """Per UV island of the masked faces (``enforce.uv_islands`` order): the material index
    most of its faces use (the lowest index on a tie). face_material : (P,) int."""
    from .enforce import uv_islands
    face_material = np.asarray(face_material, dtype=np.int64)
    mask = pipeline.face_mask_of(arrays, face_mask)
    out = []
    for isl in uv_islands(arrays, mask).islands:
        counts = np.bincount(face_material[np.unique(isl.face_index)])
        out.append(int(np.argmax(counts)))
    return out


def locked_islands(arrays, face_mask, mesh) -> list[bool]:
    """Per UV island of the masked faces: do the mesh's stored constraints fix a direction?"""
    from .enforce import uv_islands
    from .unwrap import _fixes_orientation
    mask = pipeline.face_mask_of(arrays, face_mask)
    islands = uv_islands(arrays, mask).islands
    per_island = pipeline.island_constraints(islands, None, len(arrays.positions),
                                             len(arrays.face_sizes), [], mesh)
    return [_fixes_orientation(c) for c in per_island]


def write_solution(mesh, solution: TrimSolution) -> None:
    """Write the masked corners' UVs (``pipeline.write_solution``)."""
    pipeline.write_solution(mesh, solution)
