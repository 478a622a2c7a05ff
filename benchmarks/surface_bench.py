"""`python benchmarks/surface_bench.py`: trimmed B-spline surface fits (paper ch. 8.4) against
the two naive parameterizations the paper argues against.

Cases (each a disc-like patch with its four labelled sides):

- (a) ``analytic``: a patch cut from a known bicubic B-spline surface (a random 6 x 5 control
  net over 3 x 2), triangulated on a 24 x 16 parameter grid with the top-right corner trimmed
  away and a notch in the bottom side, so the bottom is two chains; without noise and with
  Gaussian noise of 1e-3 of the diagonal per coordinate. ``true dist`` is the distance of the
  fitted surface at the patch's vertices to the true surface (foot points by Newton);
- (b) ``fandisk``: the largest curved face of fandisk (faces joined across edges with a
  dihedral angle below 20 degrees; 3093 triangles, normals spread over 59 degrees), its
  boundary split into four sides at its four sharpest turns (`split_rectangle`), each side
  cut at its "ears" (boundary triangles with two edges on one side: their middle vertex is
  left free, so each side is several chains);
  ``ours (free corners)`` labels only the middle 80 % of every side, so the corners are free;
- (c) ``scan``: a jittered 36 x 24 grid on z = 0.3 sin x + 0.2 y^2 over 3 x 2 with a trimmed
  corner and a notch, noise 1e-3 of the diagonal; ``true dist`` is the vertical distance to
  the height field.

Parameterizations, each fitted the same way (`solvers.bspline.fit_surface`, degree 3,
smoothing 1e-8):

- ``ours``: ARAP with the rectangle constraint, sides of one or several chains, the rest of
  the boundary free inside the rectangle (`surface.fit_patch`), grid chosen for a max
  deviation of 1e-3 of the diagonal (2e-3 for the noisy cases);
- ``(i) free ARAP + bbox``: ARAP without constraints, turned to its principal axes and
  scaled into its bounding box, fitted with ours' grid;
- ``(ii) boundary on rectangle``: the whole boundary loop forced onto the rectangle (the loop
  split at the labelled sides' outer ends), fitted with ours' grid. Forced literally it is
  refused on these patches (a boundary triangle with two edges on one side would collapse),
  so the ears' middle vertices are left free, as for fandisk's sides.

``ours + 3 corrections`` adds three parameter-correction rounds at ours' grid; the other
rows use ours' grid too, so the columns compare parameterizations at equal control points.

Deviations are distances of the patch's vertices to the surface at their parameters, divided
by the bounding-box diagonal; wall and CPU seconds cover parameterization and fit.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import Clock, save  # noqa: E402

from constrained_unwrap.constraints.model import Constraint as C  # noqa: E402
from constrained_unwrap.constraints.rectangle import split_rectangle  # noqa: E402
from constrained_unwrap.solve import solve_island  # noqa: E402
from constrained_unwrap.solvers.bspline import (BSplineSurface, clamped_knots,  # noqa: E402
                                                fit_surface, project)
from constrained_unwrap.solvers.errors import UnwrapError  # noqa: E402
from constrained_unwrap.solvers.mesh import MeshGeometry  # noqa: E402
from constrained_unwrap.surface import fit_patch  # noqa: E402
from meshgen import grid, real_mesh, trimmed_patch  # noqa: E402


def analytic_surface():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(6, 5, 3)) * 0.2
    P[..., 0] += np.linspace(0, 3, 6)[:, None]
    P[..., 1] += np.linspace(0, 2, 5)[None, :]
    return BSplineSurface(P, clamped_knots(6, 3), clamped_knots(5, 3), 3)


def case_analytic(noise: float):
    S = analytic_surface()
    _, F, xy, sides = trimmed_patch(24, 16)
    st = xy / [3.0, 2.0]
    V = S.evaluate(st[:, 0], st[:, 1])
    if noise:
        diag = np.linalg.norm(np.ptp(V, axis=0))
        V = V + np.random.default_rng(1).normal(scale=noise * diag, size=V.shape)

    def true_distance(P):
        foot = project(S, P, st, iterations=20)
        return np.linalg.norm(S.evaluate(foot[:, 0], foot[:, 1]) - P, axis=1)
    return V, F, sides, true_distance


def case_scan():
    rng = np.random.default_rng(2)
    V, F, xy, sides = trimmed_patch(36, 24)
    inner = np.ones(len(V), bool)
    for s in sides:
        for ch in s:
            inner[ch] = False
    inner &= (xy[:, 0] > 0) & (xy[:, 1] > 0)
    xy = xy.copy()
    xy[inner] += rng.uniform(-0.3, 0.3, (inner.sum(), 2)) * [3 / 36, 2 / 24]
    h = lambda x, y: 0.3 * np.sin(x) + 0.2 * y ** 2  # noqa: E731
    V = np.column_stack([xy, h(xy[:, 0], xy[:, 1])])
    diag = np.linalg.norm(np.ptp(V, axis=0))
    V = V + rng.normal(scale=1e-3 * diag, size=V.shape)
    return V, F, sides, lambda P: np.abs(P[:, 2] - h(P[:, 0], P[:, 1]))


def fandisk_face():
    """The largest curved region of fandisk between its sharp edges (dihedral >= 20 deg)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    V, F = real_mesh("fandisk.obj")
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = np.linalg.norm(N, axis=1) / 2
    N /= np.linalg.norm(N, axis=1)[:, None]
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    fid = np.tile(np.arange(len(F)), 3)
    key = np.minimum(he[:, 0], he[:, 1]) * len(V) + np.maximum(he[:, 0], he[:, 1])
    order = np.argsort(key)
    same = key[order][1:] == key[order][:-1]
    a, b = fid[order][:-1][same], fid[order][1:][same]
    keep = np.einsum("ij,ij->i", N[a], N[b]) > np.cos(np.radians(20))
    _, lab = connected_components(coo_matrix((np.ones(keep.sum()), (a[keep], b[keep])),
                                             shape=(len(F), len(F))), directed=False)
    spread = []
    for r in range(lab.max() + 1):
        n = N[lab == r]
        m = n.mean(axis=0)
        spread.append(np.arccos(np.clip(n @ m / np.linalg.norm(m), -1, 1)).max())
    areas = np.bincount(lab, area)
    curved = [r for r in np.argsort(-areas) if spread[r] > np.radians(20)]
    faces = F[lab == curved[0]]
    used = np.unique(faces)
    new = -np.ones(len(V), dtype=np.int64)
    new[used] = np.arange(len(used))
    return V[used], new[faces]


def split_at_ears(side, F):
    """A side's chain cut at every "ear" vertex (the middle of two consecutive side edges of
    one triangle): the ear vertex is left free, which a side of several chains allows."""
    tris = {frozenset(map(int, f)) for f in F}
    chains, cur = [], [int(side[0])]
    for k in range(1, len(side)):
        v = int(side[k])
        if k + 1 < len(side) and frozenset((int(side[k - 1]), v, int(side[k + 1]))) in tris:
            chains.append(cur)
            cur = []
            continue
        cur.append(v)
    chains.append(cur)
    return [np.array(c) for c in chains if len(c) >= 2]


def case_fandisk():
    V, F = fandisk_face()
    loop = MeshGeometry(V, F).boundary_loops[0]
    UV, _ = solve_island("LSCM", V, F)
    sides = split_rectangle(loop, V, UV, "face")
    return V, F, [split_at_ears(s, F) for s in sides], None


def free_arap_frame(V, F):
    UV, _ = solve_island("ARAP", V, F)
    c = UV - UV.mean(axis=0)
    _, _, axes = np.linalg.svd(c, full_matrices=False)
    uv = c @ axes.T
    uv -= uv.min(axis=0)
    return uv, tuple(uv.max(axis=0))


def whole_boundary(V, F, sides):
    """The boundary loop split at the first vertex of each side's first chain."""
    loop = MeshGeometry(V, F).boundary_loops[0]
    pos = {int(v): k for k, v in enumerate(loop)}
    cuts = [pos[int(side[0][0])] for side in sides]
    start = cuts[0]
    ring = np.roll(loop, -start)
    cuts = [(c - start) % len(loop) for c in cuts] + [len(loop)]
    ring = np.concatenate([ring, ring[:1]])
    return [ring[cuts[k]:cuts[k + 1] + 1] for k in range(4)]


def middle_chains(sides, keep=0.8):
    """Each side's chains without the first and last (1 - keep) / 2 of its vertices."""
    out = []
    for side in sides:
        path = np.concatenate([side[0]] + [c[1:] if c[0] == p[-1] else c
                                           for p, c in zip(side, side[1:])])
        n = len(path)
        cut = max(1, int(round(n * (1 - keep) / 2)))
        lo, hi = path[cut], path[n - cut - 1]
        kept = []
        for c in side:
            pos = {int(v): k for k, v in enumerate(path)}
            keep_idx = [v for v in c if pos[int(v)] >= pos[int(lo)] and pos[int(v)] <= pos[int(hi)]]
            if len(keep_idx) >= 2:
                kept.append(np.array(keep_idx))
        out.append(kept)
    return out


def row(label, name, fit, seconds, true_distance, preview=None):
    diag = fit.diagonal
    td = None
    if true_distance is not None:
        P = preview if preview is not None else fit.surface.evaluate(fit.st[:, 0], fit.st[:, 1])
        td = float(true_distance(P).max() / diag)
    return {"case": label, "method": name, "grid": list(fit.surface.grid),
            "rms": fit.rms / diag, "max": fit.max / diag, "true_max": td,
            "wall": seconds[0], "cpu": seconds[1], "status": fit.status}


def run_case(label, V, F, sides, true_distance, tolerance):
    rows = []
    variants = [("ours", sides, 0), ("ours + 3 corrections", sides, 3)]
    if label == "fandisk":
        variants.append(("ours (free corners)", middle_chains(sides), 0))
    ours_grid = None
    for name, s, rounds in variants:
        with Clock() as c:
            pf = fit_patch(V, F, C("rectangle", "R", sides=s), tolerance=tolerance,
                           grid=ours_grid, corrections=rounds)
        ours_grid = ours_grid or pf.fit.surface.grid
        rows.append(row(label, name, pf.fit, (c.wall, c.cpu), true_distance, pf.preview))
    with Clock() as c:
        uv, dom = free_arap_frame(V, F)
        f = fit_surface(V, uv, dom, grid=ours_grid)
    rows.append(row(label, "(i) free ARAP + bbox", f, (c.wall, c.cpu), true_distance))
    if label != "fandisk":           # fandisk's four sides are already its whole boundary
        name = "(ii) boundary on rectangle"
        try:
            with Clock() as c:
                whole = [split_at_ears(side, F) for side in whole_boundary(V, F, sides)]
                pf = fit_patch(V, F, C("rectangle", "R", sides=whole), grid=ours_grid)
            rows.append(row(label, name, pf.fit, (c.wall, c.cpu), true_distance, pf.preview))
        except UnwrapError as err:       # the naive constraint itself can be unsatisfiable
            rows.append({"case": label, "method": name, "failed": str(err)})
    return rows


def main():
    rows = []
    for label, make, tol in [("analytic", lambda: case_analytic(0.0), 1e-3),
                             ("analytic + noise 1e-3", lambda: case_analytic(1e-3), 2e-3),
                             ("fandisk", case_fandisk, 1e-3),
                             ("scan (noise 1e-3)", case_scan, 2e-3)]:
        V, F, sides, td = make()
        rows += run_case(label, V, F, sides, td, tol)
    head = (f"{'case':<22} {'parameterization':<28} {'grid':>7} {'RMS/diag':>9} "
            f"{'max/diag':>9} {'true/diag':>9} {'wall s':>7} {'CPU s':>7} status")
    print(head)
    print("-" * len(head))
    for r in rows:
        if "failed" in r:
            print(f"{r['case']:<22} {r['method']:<28} failed: {r['failed'][:90]}...")
            continue
        g = f"{r['grid'][0]}x{r['grid'][1]}"
        td = f"{r['true_max']:.2e}" if r["true_max"] is not None else "-"
        print(f"{r['case']:<22} {r['method']:<28} {g:>7} {r['rms']:9.2e} {r['max']:9.2e} "
              f"{td:>9} {r['wall']:7.2f} {r['cpu']:7.2f} {r['status']}")
    print(f"saved {save('surface_bench.json', rows)}")


if __name__ == "__main__":
    main()
