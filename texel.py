"""Texel density: read it and set it on the current layout (arrays in, arrays out).

Texel density of a piece of surface textured with an N x N pixel image is

    density = sqrt(A_uv * N² / A_3d)     (pixels per 3D unit)

with A_uv its UV area and A_3d its 3D area. In the paper's exact mode (ch. 6.2.2) lengths are
the 3D lengths times the constraint's ``scale``, so a uniform layout at density d has
``scale = d / N`` (UV units per 3D unit, ``exact_scale``): setting the density is scaling the
island by ``exact_scale / sqrt(A_uv / A_3d)``, a similarity, so the shape and every
constraint that holds up to scale still holds.

Islands are the UV islands of the selected faces (``enforce.uv_islands``: split at seams and
where the stored UVs of an edge's two corners differ). Each island is scaled about the centre
of its UV bounding box, so it stays where it was. ``mode``:

* ``ISLAND``: every island gets the density;
* ``SELECTION``: one factor for all selected islands, so that the selection as a whole
  (total UV area over total 3D area) has the density; relative sizes are kept.

Nothing is written here; ``set_density_arrays`` returns the new corner UVs and the mask of
corners that change, like the unwrap and enforce solutions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import pipeline
from .solvers.errors import UnwrapError
from .solvers.mesh import cross2

MODES = ("ISLAND", "SELECTION")


class TexelDensityError(UnwrapError):
    """A density or texture size that no layout can have (zero, negative, not finite)."""


@dataclass
class DensitySolution:
    loop_uv: np.ndarray          # (L,2) float64: new UVs on masked corners, stored elsewhere
    loop_mask: np.ndarray        # (L,) bool corners that are written
    before: list[float]          # density of each island before, pixels per 3D unit
    after: list[float]           # the same after (float64, before float32 storage)
    warnings: list[str]


def check_density(density: float, texture_size: int) -> None:
    """TexelDensityError unless 0 < density < inf and texture_size is a positive integer."""
    if not (np.isfinite(density) and density > 0):
        raise TexelDensityError(f"texel density {density} is not positive: give the pixels "
                                "per 3D unit wanted (e.g. 512 for 512 px/m)")
    if int(texture_size) != texture_size or texture_size < 1:
        raise TexelDensityError(f"texture size {texture_size} is not a positive whole "
                                "number of pixels")


def exact_scale(density: float, texture_size: int) -> float:
    """UV units per 3D unit of a layout at ``density`` on a ``texture_size`` texture: the
    exact-mode ``scale`` (ch. 6.2.2) that gives that density."""
    check_density(density, texture_size)
    return float(density) / float(texture_size)


def uv_area(UV: np.ndarray, F: np.ndarray) -> float:
    """Unsigned UV area of the triangles F (m,3) of a layout UV (n,2)."""
    a, b, c = UV[F[:, 0]], UV[F[:, 1]], UV[F[:, 2]]
    return 0.5 * float(np.abs(cross2(b - a, c - a)).sum())


def density(a_uv: float, a_3d: float, texture_size: int) -> float:
    """sqrt(A_uv N² / A_3d) in pixels per 3D unit (0 when the 3D area is 0)."""
    return float(texture_size) * float(np.sqrt(a_uv / a_3d)) if a_3d > 0 else 0.0


def islands_with_areas(arrays, face_mask):
    """(islands, per-island UV (n,2), UV areas, 3D areas) of the masked faces."""
    from .enforce import island_uv, uv_islands
    mask = pipeline.face_mask_of(arrays, face_mask)
    if not mask.any():
        raise UnwrapError("no faces selected: select the islands to measure or scale")
    islands = uv_islands(arrays, mask).islands
    loop_uv = arrays.uv.astype(np.float64)
    uvs = [island_uv(isl, loop_uv) for isl in islands]
    a_uv = [uv_area(UV, isl.F) for UV, isl in zip(uvs, islands)]
    a_3d = [pipeline.area3d(isl) for isl in islands]
    return islands, uvs, a_uv, a_3d


def measure_arrays(arrays, texture_size: int, face_mask=None) -> dict:
    """Texel density of the masked faces' UV islands on ``bridge.arrays.MeshArrays``.

    Returns {"islands": [density of each island], "selection": density of all together,
    "min", "max"} in pixels per 3D unit, and "a_uv", "a_3d" the total areas. Raises UnwrapError (no selection, no UV map,
    mesh problems) and TexelDensityError for a bad texture size.
    """
    check_density(1.0, texture_size)
    islands, _, a_uv, a_3d = islands_with_areas(arrays, face_mask)
    per = [density(u, a, texture_size) for u, a in zip(a_uv, a_3d)]
    return {"islands": per, "selection": density(sum(a_uv), sum(a_3d), texture_size),
            "min": min(per), "max": max(per), "a_uv": sum(a_uv), "a_3d": sum(a_3d)}


def set_density_arrays(arrays, target: float, texture_size: int, face_mask=None,
                       mode: str = "ISLAND") -> DensitySolution:
    """Scale the masked faces' UV islands to texel density ``target``. Writes nothing.

    Parameters
    ----------
    arrays : ``bridge.arrays.MeshArrays`` with a UV map
    target : pixels per 3D unit, > 0
    texture_size : N, the texture's width (= height) in pixels
    face_mask : (P,) bool, default the selected faces
    mode : "ISLAND" (each island) or "SELECTION" (one factor for all, module docstring)

    Raises TexelDensityError for a bad target or size or an island with no UV or 3D area
    (it has no density to scale from); UnwrapError for no selection or no UV map.
    """
    check_density(target, texture_size)
    if mode not in MODES:
        raise UnwrapError(f"unknown texel density mode {mode!r}; use ISLAND or SELECTION")
    islands, uvs, a_uv, a_3d = islands_with_areas(arrays, face_mask)
    for i, (u, a) in enumerate(zip(a_uv, a_3d)):
        if not (u > 0 and a > 0):
            raise TexelDensityError(f"island {i} (face {int(islands[i].face_index.min())}) "
                                    f"has no area (UV {u:g}, 3D {a:g}): unwrap it first")
    scale = exact_scale(target, texture_size)
    if mode == "SELECTION":
        factors = [scale / np.sqrt(sum(a_uv) / sum(a_3d))] * len(islands)
    else:
        factors = [scale / np.sqrt(u / a) for u, a in zip(a_uv, a_3d)]
    loop_uv = arrays.uv.astype(np.float64)
    mask = np.zeros(len(loop_uv), dtype=bool)
    after = []
    for isl, UV, k, u, a in zip(islands, uvs, factors, a_uv, a_3d):
        centre = 0.5 * (UV.min(axis=0) + UV.max(axis=0))
        new = centre + k * (UV - centre)
        loop_uv[isl.corners] = new[isl.corner_vertex]
        mask[isl.corners] = True
        after.append(density(u * k * k, a, texture_size))
    before = [density(u, a, texture_size) for u, a in zip(a_uv, a_3d)]
    return DensitySolution(loop_uv, mask, before, after, [])


def write_solution(mesh, solution: DensitySolution) -> None:
    """Write the masked corners' UVs (``pipeline.write_solution``)."""
    pipeline.write_solution(mesh, solution)
