"""Trimmed B-spline surface of a mesh patch (paper ch. 8.4): parameterize, fit, trim; no bpy.

    patch + rectangle (sides of one or several boundary chains)
      -> solve.solve_island (ARAP by default)     the labelled boundary on the rectangle,
                                                  the rest of the boundary free inside it
      -> the layout turned into [0, W] x [0, H]   (rectangle_frame: a similarity)
      -> solvers.bspline.fit_surface              least squares + thin plate, grid by tolerance
      -> preview (the patch's vertices moved onto the surface at their parameters),
         deviation per vertex, trimmed area, trim loops (outer, and one per hole) in
         parameter space and in 3D.

Blender cannot trim a surface, so the preview mesh is the trimmed result inside Blender
(`bridge.surface_object`); IGES (`bridge.iges`) carries the real trimmed surface.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .constraints.model import Constraint
from .constraints.rectangle import rectangle_frame, side_chains
from .solve import solve_island
from .solvers.bspline import (DEFAULT_DEGREE, DEFAULT_SMOOTHING, DEFAULT_TOLERANCE,
                              SurfaceFit, SurfaceFitError, fit_surface)
from .solvers.mesh import MeshGeometry, as_mesh


@dataclass
class PatchFit:
    """A fitted trimmed surface of one patch.

    fit : `solvers.bspline.SurfaceFit` (surface on [0,1]^2, deviation per vertex, rounds)
    uv : (n,2) the layout in the rectangle [0, W] x [0, H]; domain : (W, H)
    preview : (n,3) the vertices moved onto the surface at their parameters; F : (m,3)
    trimmed_area : area of the preview mesh
    trim : (k,) int the patch's outer boundary loop (counter-clockwise), whose parameters
        fit.st[trim] are the trim curve in parameter space and preview[trim] on the surface
    holes : list of (k_i,) int inner boundary loops (clockwise): the inner trim loops
    warnings : of the parameterization and the fit
    """
    fit: SurfaceFit
    uv: np.ndarray
    domain: tuple
    preview: np.ndarray
    F: np.ndarray
    trimmed_area: float
    trim: np.ndarray
    warnings: list = field(default_factory=list)
    holes: list = field(default_factory=list)

    def loops(self) -> list[np.ndarray]:
        """The outer trim loop, then the inner ones."""
        return [self.trim, *self.holes]

    @property
    def status(self) -> str:
        return self.fit.status

    def summary(self) -> dict:
        """The batch report's `surface` entry."""
        f = self.fit
        return {"degree": f.surface.degree, "control_grid": list(f.surface.grid),
                "smoothing": f.smoothing, "rms_deviation": f.rms, "max_deviation": f.max,
                "diagonal": f.diagonal, "trimmed_area": self.trimmed_area,
                "status": f.status, "rounds": [list(r) for r in f.rounds]}


def triangle_area(P, F) -> float:
    """Total area of triangles F over points P."""
    e1, e2 = P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]]
    return float(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1).sum())


def into_frame(V, uv, rect: Constraint) -> tuple[np.ndarray, tuple]:
    """The layout moved by the similarity that best puts the rectangle's labelled vertices on
    their `rectangle_frame` places (the identity for sides of several chains, which are
    fixed there; sides of one chain come out turned and scaled in mode similar)."""
    verts, target, (W, H) = rectangle_frame(V, side_chains(rect), rect.size)
    z = uv[:, 0] + 1j * uv[:, 1]
    w = target[:, 0] + 1j * target[:, 1]
    zc, wc = z[verts] - z[verts].mean(), w - w.mean()
    a = np.vdot(zc, wc) / np.vdot(zc, zc).real
    out = a * (z - z[verts].mean()) + w.mean()
    return np.column_stack([out.real, out.imag]), (W, H)


# Free boundary vertices may leave the rectangle a little (the side estimates of ch. 8.4 are
# heuristics): up to this share of the rectangle's longer side they are moved onto it (the
# fit's deviation then includes the move), beyond it the rectangle is too small.
MAX_EXCURSION = 0.05


def _inside(uv, domain, name: str) -> tuple[np.ndarray, list[str]]:
    """The layout with vertices slightly outside the rectangle moved onto it, and a note."""
    W, H = domain
    over = np.maximum(np.maximum(-uv, uv - [W, H]), 0.0).max(axis=1)
    if not (over > 0).any():
        return uv, []
    worst = float(over.max() / max(W, H))
    if worst > MAX_EXCURSION:
        raise SurfaceFitError(
            f"rectangle '{name}': the free boundary leaves the rectangle by {100 * worst:.3g} % "
            f"of its size (at most {100 * MAX_EXCURSION:g} % is moved onto it): label more of "
            "the boundary as sides or give a larger size")
    return np.clip(uv, 0.0, [W, H]), [
        f"{int((over > 0).sum())} free boundary vertices were up to {100 * worst:.2g} % of the "
        "rectangle outside it and were moved onto it"]


def fit_patch(V, F, rect: Constraint, others=(), method: str = "ARAP",
              degree: int = DEFAULT_DEGREE, grid=None, smoothing: float = DEFAULT_SMOOTHING,
              tolerance: float = DEFAULT_TOLERANCE, corrections: int = 0) -> PatchFit:
    """Fit a trimmed B-spline surface to one patch (one island) with its rectangle.

    Parameters
    ----------
    V : (n,3) float64, F : (m,3) int the patch
    rect : its island-level rectangle constraint; others : more island-level constraints
    method : the parameterization (`solvers.methods.METHODS`; ARAP is the paper's)
    degree, grid, smoothing, tolerance, corrections : `solvers.bspline.fit_surface`

    Holes (inner boundary loops) become inner trim loops. Raises SurfaceFitError for a
    layout leaving the rectangle and everything `fit_surface` refuses;
    ConstraintError / MeshError from the parameterization.
    """
    V, F = as_mesh(V, F)
    if not (isinstance(degree, (int, np.integer)) and degree >= 1):
        raise SurfaceFitError(f"degree must be an integer >= 1, got {degree!r}")
    if rect.type != "rectangle":
        raise SurfaceFitError(f"'{rect.name}' is a {rect.type}, not a rectangle: a surface fit "
                              "needs the patch's four sides")
    loops = MeshGeometry(V, F).boundary_loops
    first = int(side_chains(rect)[0][0][0])
    outer = [k for k, loop in enumerate(loops) if first in set(loop.tolist())]
    if not outer:
        raise SurfaceFitError(f"rectangle '{rect.name}' is not on the patch's boundary")
    UV, info = solve_island(method, V, F, constraints=[rect, *others])
    uv, domain = into_frame(V, UV, rect)
    uv, clamped = _inside(uv, domain, rect.name)
    fit = fit_surface(V, uv, domain, degree, grid, smoothing, tolerance, corrections)
    preview = fit.surface.evaluate(fit.st[:, 0], fit.st[:, 1])
    warnings = list(info.warnings) + clamped + list(fit.notes)
    holes = [loop for k, loop in enumerate(loops) if k != outer[0]]
    return PatchFit(fit, uv, domain, preview, F, triangle_area(preview, F), loops[outer[0]],
                    warnings, holes)


@dataclass
class SurfaceSettings:
    """The fit's options (operator and batch): `solvers.bspline.fit_surface`."""
    method: str = "ARAP"
    degree: int = DEFAULT_DEGREE
    grid: tuple | None = None
    smoothing: float = DEFAULT_SMOOTHING
    tolerance: float = DEFAULT_TOLERANCE
    corrections: int = 0


def fit_arrays(arrays, settings: SurfaceSettings, face_mask=None, constraints=None,
               mesh=None):
    """Fit the surface of the masked faces of a mesh (one island with one rectangle).

    Parameters
    ----------
    arrays : `bridge.arrays.MeshArrays`; face_mask : (P,) bool, default the selection flags
    constraints : mesh-level constraints, or None for the ones stored on `mesh`

    Returns (PatchFit, island): the island (`bridge.islands.Island`) maps the fit's vertices
    to mesh vertices (`vert_index`). Writes nothing.

    Raises SurfaceFitError when the faces are not one island or it has no (or several)
    rectangles, plus what `fit_patch` raises.
    """
    from . import pipeline
    from .bridge.islands import build_islands
    mask = pipeline.face_mask_of(arrays, face_mask)
    islands = build_islands(arrays.positions, arrays.face_sizes, arrays.corner_verts,
                            arrays.corner_edges, arrays.seams, mask,
                            arrays.corner_tris, arrays.tri_faces).islands
    if len(islands) != 1:
        raise SurfaceFitError(f"the selected faces form {len(islands)} islands: a surface is "
                              "fitted to one patch (one island) at a time")
    warnings: list[str] = []
    cons = pipeline.island_constraints(islands, constraints, len(arrays.positions),
                                       len(arrays.face_sizes), warnings, mesh)[0]
    rects = [c for c in cons if c.type == "rectangle" and c.enabled]
    if len(rects) != 1:
        raise SurfaceFitError(
            f"the patch has {len(rects)} rectangle constraints: mark exactly one, whose four "
            "sides (each one or more boundary chains) are the untrimmed surface's sides")
    others = [c for c in cons if c is not rects[0]]
    s = settings
    pf = fit_patch(islands[0].V, islands[0].F, rects[0], others, s.method, s.degree, s.grid,
                   s.smoothing, s.tolerance, s.corrections)
    pf.warnings[:0] = warnings
    return pf, islands[0]


def mesh_preview(positions, island, patch_fit) -> np.ndarray:
    """(nv,3) the mesh's vertices, those of the patch moved onto the surface (a mesh vertex
    on a seam inside the patch takes its first island copy)."""
    out = np.array(positions, dtype=np.float64, copy=True)
    idx = np.asarray(island.vert_index)
    first = np.unique(idx, return_index=True)[1]
    out[idx[first]] = patch_fit.preview[first]
    return out
