"""Interactive ARAP handle deformation (paper ch. 7.2): time per update at 5k, 20k, 100k.

The interactive path is `solvers.deform.Deformer.update`: the handles move, k local/global
rounds run warm-started from the previous state, reusing the factor of L_ff made once per set
of fixed vertices. Target: <= 33 ms per update (30 frames/s) at 20k vertices.

Meshes: jittered triangulated grids (irregular triangles, the layout is the grid itself) at
about each vertex count; with ``--face`` the face.obj ladder (`meshes.face_ladder`, cached in
bench_out/meshes, Blender needed to build a missing rung) with our LSCM as the layout.
Handles: the bottom row (anchored) and a cluster of about 0.2 % of the vertices near the top
centre, dragged by a small offset per update like a mouse move.

Reported per size: the factor time (once per handle set), the median time per update for
k = 1, 3, 5 rounds, and the fraction of the 33 ms budget used at the default k.

Run: ``.venv/bin/python benchmarks/deform_bench.py [--sizes 5000 20000 100000] [--face]``;
prints a Markdown table and writes ``bench_out/deform.json``.

``--enforce``: Enforce Constraints on real meshes instead (lion, camelhead from
tests/meshes, our LSCM layout as the existing UVs): an interior chain (the longest deep
shortest path, `straighten.interior_chain`) straightened and the outer boundary made round,
in 1 and 5 gradual steps. Reported: worst residual before / after, flips, conformal mean
before / after, time; written to ``bench_out/enforce.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from timing import save  # noqa: E402

ROUNDS = (1, 3, 5)
DEFAULT_ROUNDS = 3            # Deformer.update's default
UPDATES = 15
BUDGET_MS = 33.0


def jittered_grid(n_vertices: int, seed: int = 0):
    """(UV (n,2), F (m,3)) a triangulated square grid of about n_vertices, inner vertices
    jittered by up to 0.3 of the spacing (irregular, never flipped)."""
    from meshes import jittered_quads
    P, q = jittered_quads(n_vertices, seed)
    return P, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def handles(UV: np.ndarray):
    """(anchored vertices, dragged vertices): the lowest 1 % in v, and the 0.2 % nearest the
    top centre."""
    n = len(UV)
    order = np.argsort(UV[:, 1])
    anchored = order[: max(2, n // 100)]
    top = np.array([np.median(UV[:, 0]), UV[:, 1].max()])
    dragged = np.argsort(np.linalg.norm(UV - top, axis=1))[: max(1, n // 500)]
    return anchored, np.setdiff1d(dragged, anchored)


def measure(label: str, UV: np.ndarray, F: np.ndarray, V=None) -> dict:
    from constrained_unwrap.solvers.deform import Deformer
    anchored, dragged = handles(UV)
    b = np.union1d(anchored, dragged)
    t0 = time.perf_counter()
    d = Deformer(UV, F, b, V)
    setup = time.perf_counter() - t0
    moving = np.isin(d.fixed, dragged)
    step = np.array([0.004, -0.006]) * np.ptp(UV, axis=0).max()
    row = dict(mesh=label, n=len(UV), m=len(F), handles=len(b), setup_s=setup,
               factor_s=d.factor_time)
    for k in ROUNDS:
        d.reset()
        T = UV[d.fixed].copy()
        times = []
        for _ in range(UPDATES):
            T[moving] += step
            t = time.perf_counter()
            out = d.update(T, iterations=k)
            times.append(time.perf_counter() - t)
        if not np.isfinite(out).all():
            raise RuntimeError(f"{label}: non-finite layout after updates")
        row[f"update_ms_k{k}"] = 1000 * float(np.median(times))
    row["budget_used"] = row[f"update_ms_k{DEFAULT_ROUNDS}"] / BUDGET_MS
    return row


def table(rows) -> str:
    head = ["mesh", "n", "handles", "setup s", "factor s"] + \
        [f"update ms (k={k})" for k in ROUNDS] + [f"of 33 ms (k={DEFAULT_ROUNDS})"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["mesh"], f"{r['n']}", f"{r['handles']}", f"{r['setup_s']:.3f}",
                 f"{r['factor_s']:.3f}"] + [f"{r[f'update_ms_k{k}']:.1f}" for k in ROUNDS] + \
            [f"{100 * r['budget_used']:.0f} %"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def enforce_rows(names=("lion.off", "camelhead.off"), steps=(1, 5)) -> list[dict]:
    """Enforce a straight interior chain and a round boundary on the LSCM layout of real
    meshes (module docstring)."""
    from constrained_unwrap.constraints.model import Constraint
    from constrained_unwrap.constraints.reduce import reduce_island
    from constrained_unwrap.constraints.residuals import constraint_residuals
    from constrained_unwrap.solve import enforce_constraints
    from constrained_unwrap.solvers.lscm import lscm
    from constrained_unwrap.solvers.mesh import MeshGeometry
    from constrained_unwrap.solvers.metrics import distortion
    from meshes import load_real
    from straighten import interior_chain
    rows = []
    for name in names:
        V, F = load_real(name)
        UV, _ = lscm(V, F)
        geom = MeshGeometry(V, F)
        cons = [Constraint("line", "chain", vertices=interior_chain(V, F)),
                Constraint("circle", "boundary", vertices=geom.boundary_loops[geom.outer_loop])]
        before = constraint_residuals(UV, F, cons, reduce_island(V, F, cons))
        m0 = distortion(V, F, UV)
        for k in steps:
            t = time.perf_counter()
            out, info = enforce_constraints(V, F, UV, cons, steps=k)
            dt = time.perf_counter() - t
            m1 = distortion(V, F, out)
            res = {r.name: r.residual for r in info.residuals}
            rows.append(dict(mesh=name.split(".")[0], n=len(V), steps=k,
                             chain_before=next(r.residual for r in before if r.name == "chain"),
                             circle_before=next(r.residual for r in before
                                                if r.name == "boundary"),
                             chain_after=res["chain"], circle_after=res["boundary"],
                             flips_before=int(m0["flipped"]), flips_after=int(m1["flipped"]),
                             conformal_before=float(m0["conformal_mean"]),
                             conformal_after=float(m1["conformal_mean"]),
                             reweight_rounds=info.reweight_rounds, time_s=dt))
    return rows


def enforce_table(rows) -> str:
    head = ["mesh", "n", "steps", "line before", "line after", "circle before",
            "circle after", "flips before/after", "conformal before/after", "time s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([
            r["mesh"], f"{r['n']}", f"{r['steps']}", f"{r['chain_before']:.2e}",
            f"{r['chain_after']:.1e}", f"{r['circle_before']:.2e}", f"{r['circle_after']:.1e}",
            f"{r['flips_before']} / {r['flips_after']}",
            f"{r['conformal_before']:.4f} / {r['conformal_after']:.4f}",
            f"{r['time_s']:.2f}"]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5000, 20000, 100000])
    parser.add_argument("--face", action="store_true",
                        help="face.obj ladder with our LSCM layout instead of grids")
    parser.add_argument("--enforce", action="store_true",
                        help="Enforce Constraints on lion and camelhead instead")
    args = parser.parse_args(argv)
    if args.enforce:
        rows = enforce_rows()
        print(enforce_table(rows))
        save("enforce.json", rows)
        return 0
    rows = []
    if args.face:
        from constrained_unwrap.solvers.lscm import lscm
        from meshes import face_ladder
        for label, (V, F) in face_ladder(args.sizes).items():
            UV, _ = lscm(V, F)
            rows.append(measure(label, UV, F, V))
    else:
        for size in args.sizes:
            UV, F = jittered_grid(size)
            rows.append(measure(f"grid-{size // 1000}k", UV, F))
    print(table(rows))
    save("deform.json", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
