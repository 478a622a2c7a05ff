"""`python benchmarks/flipfree_bench.py [cases...]`: constrained ARAP where a hard line is
crushed (the flip-free homotopy start of `solvers/arap.py`). `--rows [cases...]` (default
face-200k): the global rows with dense against sparse line columns instead.

Cases: lion and face-50k / face-200k with `arap_bench.constraint_set` (an interior shortest
path as a hard line + a kept fifth of the boundary), camelhead with the middle third of its
interior chain as a hard line (`tools/demo_constraints.py`'s line, alone and with the demo's
circle and rectangle) and with the whole chain (alone, and with the circle and rectangle:
camelhead-98-demo). Per case: wall and CPU seconds
(time.process_time) of `solve_island("ARAP", ...)`, flipped triangles
(`metrics.distortion`), crushed ones (`verify.crushed_triangles`), the symmetric Dirichlet
mean, the largest constraint residual the solve reports, `check_island`'s status, and the
fallback the solver took (its timings' keys); overlap prevention's rounds, and the wall
seconds of prevention and of the continuation start (the solver's timings).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))
sys.path.insert(0, str(HERE.parent / "tools"))


def cases(names):
    from meshgen import real_mesh
    import arap_bench
    from straighten import interior_chain
    from constrained_unwrap.constraints.model import Constraint
    out = {}
    for name in names:
        if name == "lion":
            V, F = real_mesh("lion.off")
            out[name] = (V, F, arap_bench.constraint_set(V, F))
        elif name.startswith("camelhead"):
            from demo_constraints import demo_constraints, read_demo_mesh
            V, F = read_demo_mesh()
            if name == "camelhead-33":
                cons = demo_constraints(V, F)[:1]
            elif name == "camelhead-demo":
                cons = demo_constraints(V, F)
            elif name == "camelhead-98-demo":
                cons = [Constraint("line", "line", vertices=interior_chain(V, F))]
                cons += demo_constraints(V, F)[1:]
            else:
                cons = [Constraint("line", "line", vertices=interior_chain(V, F))]
            out[name] = (V, F, cons)
        elif name.startswith("face-"):
            from meshes import face_ladder
            size = int(name[5:-1]) * 1000
            (_, (V, F)), = face_ladder([size]).items()
            out[name] = (V, F, arap_bench.constraint_set(V, F))
    return out


def measure(name, V, F, cons) -> dict:
    from constrained_unwrap.constraints.verify import check_island, crushed_triangles
    from constrained_unwrap.solve import solve_island
    from constrained_unwrap.solvers.metrics import distortion
    t0, c0 = time.perf_counter(), time.process_time()
    UV, info = solve_island("ARAP", V, F, constraints=cons)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    d = distortion(V, F, UV)
    check = check_island(V, F, UV[F.ravel()].astype(np.float32), F.ravel(), cons)
    return dict(case=name, n=len(V), wall=wall, cpu=cpu, flipped=d["flipped"],
                crushed=crushed_triangles(V, F, UV), sd=d["symmetric_dirichlet_mean"],
                conformal=d["conformal_mean"],
                residual=max(abs(r.residual) for r in info.residuals),
                rounds=info.reweight_rounds,
                prevention=info.timings.get("overlap prevention", 0.0),
                continuation=info.timings.get("continuation start", 0.0),
                status=check.status, path=",".join(k for k in info.timings
                                                   if k.endswith("start")) or "-")


def rows_cost(name, V, F, cons) -> None:
    """The global rows with dense and with sparse line columns, same run: CPU and wall s of
    `ARAPSolver.initial_rotations` (builds `GlobalRows`) and of the first global phase
    (factors the system), and the bytes of the W block."""
    from constrained_unwrap.constraints.compile import compile_island
    from constrained_unwrap.solvers import assemble
    from constrained_unwrap.solvers.arap import ARAPSolver
    rows = compile_island(V, F, cons)
    shipped = assemble.collinear_rows
    for mode in ("dense", "sparse"):
        assemble.collinear_rows = (lambda red, dirs, n, sparse=False: shipped(
            red, dirs, n, mode == "sparse"))
        try:
            solver = ARAPSolver(V, F, rows=rows)
            t0, c0 = time.perf_counter(), time.process_time()
            r = solver.initial_rotations()
            t1, c1 = time.perf_counter(), time.process_time()
            solver.global_phase(r)
            t2, c2 = time.perf_counter(), time.process_time()
        finally:
            assemble.collinear_rows = shipped
        W = solver.rows.W
        size = (W.data.nbytes + W.indices.nbytes + W.indptr.nbytes) if hasattr(W, "data") \
            and not isinstance(W, np.ndarray) else W.nbytes
        print(f"| {name} rows {mode} | rows {c1 - c0:.2f} CPU s / {t1 - t0:.2f} s | system "
              f"{c2 - c1:.2f} CPU s / {t2 - t1:.2f} s | W {size / 2 ** 20:.1f} MiB |",
              flush=True)


def main(argv):
    if argv and argv[0] == "--rows":
        for name, (V, F, cons) in cases(argv[1:] or ["face-200k"]).items():
            rows_cost(name, V, F, cons)
        return
    names = argv or ["lion", "camelhead-33", "camelhead-98", "camelhead-demo", "face-50k"]
    print("| case | n | wall s | CPU s | rounds | prevention s | continuation s | flipped | "
          "crushed | SD mean | conformal mean | max residual | status | start |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, (V, F, cons) in cases(names).items():
        r = measure(name, V, F, cons)
        print(f"| {r['case']} | {r['n']} | {r['wall']:.2f} | {r['cpu']:.2f} | {r['rounds']} | "
              f"{r['prevention']:.2f} | {r['continuation']:.2f} | {r['flipped']} | "
              f"{r['crushed']} | {r['sd']:.4g} | {r['conformal']:.4g} | {r['residual']:.2g} | "
              f"{r['status']} | {r['path']} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
