"""`python benchmarks/substitution_bench.py [--sizes 50000 200000]`: the constrained quadratic
of ARAP's global phase with the arap_bench constraint set (an interior line and a kept
boundary part), by substitution against the multiplier path and the free system.

Per face-ladder size (`meshes.face_ladder`), on the cotangent Laplacian with one pin:

- ``free``: `ConstrainedQuadratic(L, pin)` (factor of L_ff) and 5 solves;
- ``substitution``: the same with the line's rows (direction 0.3 rad, sparse columns unless
  ``--dense-columns``) and the kept part's rows eliminated (`solvers.substitution`): setup
  (elimination, the reduced matrix, its ordering and one factorization) and 5 solves;
- ``multipliers``: the path before substitution (Schur complement, or KKT beyond
  `constrained.SCHUR_MAX_ROWS`), forced by refusing every component.

Wall and CPU seconds (OpenBLAS pinned to one thread), ratios against ``free``, and the
largest row residual and the difference between the two constrained solutions relative
to the layout's size.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

SOLVES = 5


def _clock(f):
    t, c = time.perf_counter(), time.process_time()
    out = f()
    return out, time.perf_counter() - t, time.process_time() - c


def measure(label, V, F, multipliers: bool = True, dense: bool = False) -> list[dict]:
    from arap_bench import constraint_set
    from constrained_unwrap.constraints.compile import compile_island
    from constrained_unwrap.solvers import substitution
    from constrained_unwrap.solvers.assemble import collinear_rows, constraint_rows
    from constrained_unwrap.solvers.constrained import ConstrainedQuadratic
    from constrained_unwrap.solvers.mesh import MeshGeometry
    geom = MeshGeometry(V, F)
    rows = compile_island(V, F, constraint_set(V, F))
    n = len(V)
    C, src, hard, _ = constraint_rows(rows, n, F)
    # the line rows as sparse columns (two entries each), as constrained LSCM passes them;
    # --dense-columns: the (n, K) dense block, as ARAP's global rows still do
    W = collinear_rows(rows, {nm: 0.3 for nm, _, _ in rows.collinear}, n, sparse=not dense)
    src = list(src[hard]) + [nm for nm, p, _ in rows.collinear for _ in p[1:]]
    L = geom.edge_matrix(geom.cotangent_edge_weights())
    r = np.random.default_rng(0).standard_normal(n) * (1 + 1j)
    out = []
    cases = [("free", lambda: ConstrainedQuadratic(L, [0])),
             ("substitution", lambda: ConstrainedQuadratic(L, [0], C[hard], W, src))]
    if multipliers:
        def plain():
            keep = substitution.MAX_COMPONENT_WORK
            substitution.MAX_COMPONENT_WORK = -1
            try:
                return ConstrainedQuadratic(L, [0], C[hard], W, src)
            finally:
                substitution.MAX_COMPONENT_WORK = keep
        cases.append(("multipliers", plain))
    z = {}
    for name, build in cases:
        quad, w0, c0 = _clock(build)
        zs, w1, c1 = _clock(lambda: [quad.solve(r * (s + 1)) for s in range(SOLVES)])
        z[name] = zs[0]
        diam = float(np.abs(zs[0] - zs[0].mean()).max())
        res = quad.row_residuals(zs[0]).max(initial=0.0) / diam
        out.append(dict(mesh=label, n=n, case=name, rows=f"{C[hard].shape[0]} + {W.shape[1]}",
                        setup=(w0, c0), solves=(w1, c1), residual=res))
    if "multipliers" in z:
        ref = z["multipliers"]
        out[1]["difference"] = float(np.abs(z["substitution"] - ref).max() /
                                     np.abs(ref - ref.mean()).max())
    return out


def table(rows) -> str:
    head = ["mesh", "n", "rows (complex + real)", "case", "setup wall / cpu s",
            f"{SOLVES} solves wall / cpu s", "setup cpu x free", "max residual / diam"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    free = {}
    for r in rows:
        if r["case"] == "free":
            free[r["mesh"]] = r["setup"][1]
        ratio = r["setup"][1] / max(free[r["mesh"]], 1e-9)
        lines.append("| " + " | ".join([
            r["mesh"], str(r["n"]), r["rows"] if r["case"] != "free" else "—", r["case"],
            f"{r['setup'][0]:.2f} / {r['setup'][1]:.2f}",
            f"{r['solves'][0]:.2f} / {r['solves'][1]:.2f}", f"{ratio:.2f}",
            f"{r['residual']:.1e}"]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50000, 200000])
    parser.add_argument("--no-multipliers", action="store_true",
                        help="skip the multiplier path (minutes at 200k)")
    parser.add_argument("--dense-columns", action="store_true",
                        help="pass the line rows as a dense (n, K) block")
    args = parser.parse_args(argv)
    from meshes import face_ladder
    rows = []
    for label, (V, F) in face_ladder(args.sizes).items():
        part = measure(label, V, F, not args.no_multipliers, args.dense_columns)
        rows += part
        if "difference" in part[1]:
            print(f"{label}: substitution - multipliers = {part[1]['difference']:.1e} of the "
                  "layout's size", flush=True)
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
