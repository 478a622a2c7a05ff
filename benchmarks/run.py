"""`make bench` / `make bench-full`: our LSCM against libigl's, Blender's unwrap methods and xatlas.

Every row is measured in this run on this machine; `x ours` is the row's time divided by
ours (above 1: we are faster), in wall and in CPU seconds. Rows:

- ``ours LSCM``: `solvers.lscm.lscm` end to end (checks, pins, assembly, factorization,
  solve) on the arrays; the backend that factored is named in the row;
- ``ours LSCM + line + kept``: `solve.solve_island("LSCM", ...)` with the constraint set of
  `arap_bench.constraint_set` (an interior hard line of at least 30 edges and a kept part of
  the boundary), plain constrained LSCM plus its reweighting rounds; its ``x ours`` is the
  cost of the constraints against the free solve (target 1.3); ``max residual`` the
  largest constraint residual reported;
- ``libigl LSCM (same pins)``: `igl.lscm` with our two pins at our UVs (its backend is
  Eigen's sparse Cholesky); the largest UV difference to ours is printed below the table
  (they solve the same problem);
- ``Blender CONFORMAL / ANGLE_BASED / MINIMUM_STRETCH`` through `bpy.ops.uv.unwrap` on the
  same mesh (their time includes Blender's own packing), and ``xatlas``.

Metrics come from `solvers.metrics.distortion` for everyone. After the table, two constrained
cases against their free solve: camelhead with one interior line (`straighten.interior_chain`)
and the 11 x 9 curved grid with each of its 20 rows and columns a hard line (the case of
`tests/test_solver_regressions.py`, where the old per-line direction search took over 60 s). Below the table: per method the
scaling exponent, the slope of log(time) against log(vertices) by least squares over the
face ladder (10k to 200k; with ``--full`` to 800k for ours and libigl), and our profile.

`make bench` skips the peers at the sizes where they take minutes (Blender's ANGLE_BASED and
MINIMUM_STRETCH above 50k vertices, xatlas above 50k, ours with constraints above 110k) so it
finishes in under 10 minutes;
`--full` runs every method at every size, and ours and libigl at 800k in a subprocess that
reports its peak memory. OpenBLAS is pinned to one thread (before numpy loads) unless
`--blas-threads`, as in `arap_bench.py`.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

if "--blas-threads" not in sys.argv:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from meshes import REAL, bench_cases  # noqa: E402
from timing import Clock, backend  # noqa: E402

BLENDER_METHODS = ["CONFORMAL", "ANGLE_BASED", "MINIMUM_STRETCH"]
QUICK_LIMIT = {"CONFORMAL": 10**9, "ANGLE_BASED": 60_000, "MINIMUM_STRETCH": 30_000,
               "xatlas": 60_000}
# ours with constraints above this size only with --full: at 200k its Schur blocks are
# 200k x ~330 complex (1 GB each) and every reweighting round recomputes them
CONSTRAINED_QUICK_LIMIT = 110_000
KEYS = ["conformal_mean", "area_distortion_mean", "symmetric_dirichlet_mean", "flipped",
        "boundary_overlap"]


OURS, OURS_C, IGL = "ours LSCM", "ours LSCM + line + kept", "libigl LSCM (same pins)"


def ours(V, F):
    from constrained_unwrap.solvers.lscm import lscm
    with Clock() as clock:
        UV, info = lscm(V, F)
    return UV, clock.wall, clock.cpu, info


def ours_constrained(V, F):
    """Constrained LSCM with `arap_bench.constraint_set`: (UV, wall, cpu, info)."""
    from arap_bench import constraint_set
    from constrained_unwrap.solve import solve_island
    cons = constraint_set(V, F)
    with Clock() as clock:
        UV, info = solve_island("LSCM", V, F, constraints=cons)
    return UV, clock.wall, clock.cpu, info, len(cons[0].vertices) - 1, len(cons[1].vertices)


def libigl_lscm(V, F, pins, UV):
    """`igl.lscm` with our pins `pins` at our UVs: (UV, wall, cpu); None without libigl."""
    try:
        import igl
    except ImportError:
        return None
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    b = np.ascontiguousarray(pins, dtype=np.int64)
    bc = np.ascontiguousarray(UV[b], dtype=np.float64)
    with Clock() as clock:
        UVi, _ = igl.lscm(V, F, b, bc)
    return np.asarray(UVi), clock.wall, clock.cpu


def best_of(repeat, call):
    """`call()` -> (result, wall, cpu, *rest) run `repeat` times: the last result with the
    least wall and the least CPU seconds of the runs (noisy shared machines)."""
    runs = [call() for _ in range(max(1, repeat))]
    out = list(runs[-1])
    out[1], out[2] = min(r[1] for r in runs), min(r[2] for r in runs)
    return tuple(out)


def run_case(label, V, F, full, rows, profiles, blender=True, repeat=1):
    from blender_peers import blender_unwrap, xatlas_unwrap
    from constrained_unwrap.solvers.metrics import distortion
    n = len(V)
    UV, t_ours, c_ours, info = best_of(repeat, lambda: ours(V, F))

    def row(method, UVr, t, c, backend_name, mesh=(V, F), island=None, **extra):
        m = distortion(*mesh, UVr, island=island) if island is not None else \
            distortion(*mesh, UVr)
        rows.append(dict(mesh=label, n=n, method=method, backend=backend_name, time_s=t,
                         cpu_s=c, ratio=t / t_ours, cpu_ratio=c / c_ours,
                         **{k: m[k] for k in KEYS}, **extra))
    row(OURS, UV, t_ours, c_ours, info.backend)
    profiles[label] = info.timings
    try:
        if not full and n > CONSTRAINED_QUICK_LIMIT:
            raise ValueError(f"not run above {CONSTRAINED_QUICK_LIMIT} vertices without --full")
        UVc, t, c, cinfo, edges, kept = ours_constrained(V, F)
        row(OURS_C, UVc, t, c, cinfo.backend, chain_edges=edges, kept_vertices=kept,
            max_residual=max(abs(r.residual) for r in cinfo.residuals),
            reweight_rounds=cinfo.reweight_rounds)
        profiles[label + " +c"] = cinfo.timings
    except ValueError as exc:   # no interior chain of 30 edges on a small mesh: say so
        print(f"  {label}: no constrained row ({exc})")
    peer = libigl_lscm(V, F, info.pins, UV)
    if peer is not None:
        UVi, t, c = best_of(repeat, lambda: libigl_lscm(V, F, info.pins, UV))
        row(IGL, UVi, t, c, "Eigen", uv_difference=float(np.abs(UVi - UV).max()
                                                         / np.ptp(UV, axis=0).max()))
    for method in BLENDER_METHODS if blender else ():
        if not full and n > QUICK_LIMIT[method]:
            continue
        UVb, t, c = blender_unwrap(V, F, method)
        row(f"Blender {method}", UVb, t, c, "Blender")
    if blender and (full or n <= QUICK_LIMIT["xatlas"]):
        Vx, Fx, UVx, charts, t, c = xatlas_unwrap(V, F)
        row("xatlas", UVx, t, c, "xatlas", mesh=(Vx, Fx), island=charts)


def warm_up(V, F):
    """One untimed solve of each kind (imports, first-call set-up of scipy, cvxopt and
    libigl), so the first mesh of the run is timed like the others."""
    UV, _, _, info = ours(V, F)
    libigl_lscm(V, F, info.pins, UV)
    try:
        ours_constrained(V, F)
    except ValueError:
        pass


def line_grid():
    """(V, F, constraints): the 11 x 9 vertex grid bent into z = 0.3 sin(x) + 0.2 y^2 over
    [0,3] x [0,2], each of its 9 rows and 11 columns a hard line (20 lines)."""
    from constrained_unwrap.constraints.model import Constraint
    from meshgen import grid
    V, F = grid(10, 8)
    x, y = 3 * V[:, 0], 2 * V[:, 1]
    V = np.column_stack([x, y, 0.3 * np.sin(x) + 0.2 * y ** 2])
    idx = np.arange(11 * 9).reshape(9, 11)
    paths = [idx[r, :] for r in range(9)] + [idx[:, c] for c in range(11)]
    return V, F, [Constraint(type="line", name=f"L{i}", vertices=p) for i, p in enumerate(paths)]


def constrained_cases() -> list[dict]:
    """Free and constrained LSCM (`solve.solve_island`) on camelhead with one interior line
    and on the 20-line grid: wall and CPU seconds of each, their ratio, rounds, residual."""
    from constrained_unwrap.constraints.model import Constraint
    from constrained_unwrap.solve import solve_island
    from meshes import load_real
    from straighten import interior_chain
    V, F = load_real("camelhead.off")
    cases = [("camelhead, 1 line", V, F,
              [Constraint(type="line", name="line", vertices=interior_chain(V, F))]),
             ("grid, 20 lines", *line_grid())]
    out = []
    for label, V, F, cons in cases:
        solve_island("LSCM", V, F)     # warm: imports and caches out of the timings
        with Clock() as free:
            solve_island("LSCM", V, F)
        with Clock() as con:
            _, info = solve_island("LSCM", V, F, constraints=cons)
        out.append(dict(case=label, n=len(V), lines=len(cons), free_s=free.wall,
                        free_cpu_s=free.cpu, time_s=con.wall, cpu_s=con.cpu,
                        ratio=con.wall / free.wall, cpu_ratio=con.cpu / free.cpu,
                        reweight_rounds=info.reweight_rounds, backend=info.backend,
                        max_residual=max(abs(r.residual) for r in info.residuals)))
    return out


def constrained_only(cases, repeat=1) -> list[dict]:
    """`--constrained-only`: per case ours free and ours + line + kept (every size, no
    peers), then the camelhead and grid cases; prints and returns the rows."""
    out = []
    print(f"{'mesh':<14}{'verts':>8}{'free wall':>11}{'free cpu':>10}{'con wall':>10}"
          f"{'con cpu':>9}{'x wall':>8}{'x cpu':>7}{'rounds':>8}{'max res':>9}")
    for label, V, F in cases:
        _, t, c, _ = best_of(repeat, lambda: ours(V, F))
        try:
            _, tc, cc, info, edges, kept = best_of(repeat, lambda: ours_constrained(V, F))
        except ValueError as exc:
            print(f"  {label}: no constrained row ({exc})")
            continue
        res = max(abs(r.residual) for r in info.residuals)
        out.append(dict(mesh=label, n=len(V), free_s=t, free_cpu_s=c, time_s=tc, cpu_s=cc,
                        reweight_rounds=info.reweight_rounds, max_residual=res,
                        timings=info.timings))
        print(f"{label:<14}{len(V):>8}{t:>11.3f}{c:>10.3f}{tc:>10.3f}{cc:>9.3f}"
              f"{tc / t:>8.2f}{cc / c:>7.2f}{info.reweight_rounds:>8d}{res:>9.1e}", flush=True)
    for r in constrained_cases():
        print(f"  {r['case']:<20}{r['n']:>7} vertices  free {r['free_s']:.3f} s "
              f"(cpu {r['free_cpu_s']:.3f})  constrained {r['time_s']:.3f} s "
              f"(cpu {r['cpu_s']:.3f})  x {r['ratio']:.1f} (cpu x {r['cpu_ratio']:.1f})  "
              f"{r['reweight_rounds']} rounds, max residual {r['max_residual']:.1e}")
        out.append(r)
    return out


def print_table(rows):
    head = f"{'mesh':<14}{'verts':>8}  {'method':<25}{'backend':<9}{'wall s':>9}{'cpu s':>9}" \
           f"{'x ours':>8}{'x cpu':>7}{'conf':>8}{'area':>8}{'symDir':>10}{'flips':>7}" \
           f"{'overlap':>8}{'max res':>9}"
    print(head)
    print("-" * len(head))
    for r in rows:
        res = f"{r['max_residual']:>9.1e}" if "max_residual" in r else f"{'':>9}"
        print(f"{r['mesh']:<14}{r['n']:>8}  {r['method']:<25}{r['backend']:<9}"
              f"{r['time_s']:>9.3f}{r['cpu_s']:>9.3f}{r['ratio']:>8.2f}{r['cpu_ratio']:>7.2f}"
              f"{r['conformal_mean']:>8.4g}{r['area_distortion_mean']:>8.4g}"
              f"{r['symmetric_dirichlet_mean']:>10.4g}{r['flipped']:>7d}"
              f"{'yes' if r['boundary_overlap'] else 'no':>8}" + res)


def memory_probe(size: int) -> dict:
    """Our LSCM and libigl's (same pins) at `size` vertices in a fresh process; returns
    their wall and CPU seconds and the peak RSS after ours (libigl runs after it)."""
    code = (
        "import sys, time, resource, json; sys.path.insert(0, %r)\n"
        "from meshes import face_ladder\n"
        "from run import ours, libigl_lscm\n"
        "(V, F), = face_ladder([%d]).values()\n"
        "UV, t, c, info = ours(V, F)\n"
        "peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20\n"
        "peer = libigl_lscm(V, F, info.pins, UV)\n"
        "print(json.dumps(dict(n=len(V), time_s=t, cpu_s=c, timings=info.timings,\n"
        "    backend=info.backend, peak_gib=peak, igl_time_s=peer and peer[1],\n"
        "    igl_cpu_s=peer and peer[2])))\n"
    ) % (str(HERE), size)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def fit_exponents(rows, probe=None) -> dict:
    """{method: slope of log(wall time) against log(vertices)} by least squares over the
    face ladder, for every method with at least two rungs (the 800k probe included)."""
    pts: dict = {}
    for r in rows:
        if r["mesh"].startswith("face-"):
            pts.setdefault(r["method"], []).append((r["n"], r["time_s"]))
    if probe is not None:
        pts.setdefault(OURS, []).append((probe["n"], probe["time_s"]))
        if probe.get("igl_time_s"):
            pts.setdefault(IGL, []).append((probe["n"], probe["igl_time_s"]))
    out = {}
    for method, p in pts.items():
        if len(p) >= 2:
            n, t = np.log(np.array(p, dtype=np.float64)).T
            out[method] = (float(np.polyfit(n, t, 1)[0]), int(np.exp(n.min()).round()),
                           int(np.exp(n.max()).round()))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="every method at every size, and 800k")
    ap.add_argument("--sizes", type=int, nargs="*", default=[10_000, 50_000, 200_000])
    ap.add_argument("--no-real", action="store_true", help="skip the real meshes (tests/meshes)")
    ap.add_argument("--no-blender", action="store_true",
                    help="skip Blender's methods and xatlas (ours and libigl only)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="time ours and libigl's free LSCM this many times, keep the least")
    ap.add_argument("--blas-threads", action="store_true",
                    help="leave OpenBLAS threading as the environment sets it")
    ap.add_argument("--out", default=str(HERE.parent / "bench_out" / "bench.json"))
    ap.add_argument("--constrained-only", action="store_true",
                    help="ours free and constrained at every size, no peers (quick check)")
    args = ap.parse_args(argv)
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rows, profiles = [], {}
    t_start = time.perf_counter()
    cases = bench_cases([] if args.no_real else REAL, args.sizes)
    warm_up(*cases[0][1:])
    if args.constrained_only:
        out = constrained_only(cases, args.repeat)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=1, default=float))
        return
    for label, V, F in cases:
        run_case(label, V, F, args.full, rows, profiles, not args.no_blender, args.repeat)
        print(f"  done {label} ({len(V)} vertices)", flush=True)
    print()
    probe = memory_probe(800_000) if args.full else None
    print_table(rows)
    if probe is not None:
        print(f"\nours at {probe['n']} vertices ({probe['backend']}): {probe['time_s']:.1f} s "
              f"wall, {probe['cpu_s']:.1f} s CPU, peak memory {probe['peak_gib']:.2f} GiB; "
              f"libigl {probe['igl_time_s'] or float('nan'):.1f} s wall")
    exponents = fit_exponents(rows, probe)
    print("\nscaling exponents (time ~ n^e over the face ladder):")
    for method, (e, lo, hi) in exponents.items():
        print(f"  {method:<28} e = {e:.2f}  ({lo} to {hi} vertices)")
    igl_rows = [r for r in rows if r["method"] == IGL]
    if igl_rows:
        print("\nlibigl against ours, same pins: largest UV difference / UV extent "
              + ", ".join(f"{r['mesh']} {r['uv_difference']:.1e}" for r in igl_rows))
    extra = constrained_cases()
    print("\nconstrained LSCM against the free solve (same run):")
    for r in extra:
        print(f"  {r['case']:<20}{r['n']:>7} vertices  free {r['free_s']:.3f} s "
              f"(cpu {r['free_cpu_s']:.3f})  constrained {r['time_s']:.3f} s "
              f"(cpu {r['cpu_s']:.3f})  x {r['ratio']:.1f} (cpu x {r['cpu_ratio']:.1f})  "
              f"{r['reweight_rounds']} reweighting rounds, max residual "
              f"{r['max_residual']:.1e} ({r['backend']})")
    print("\nprofile of ours (seconds per phase):")
    for label, t in profiles.items():
        print(f"  {label:<18}" + "  ".join(f"{k} {v:.3f}" for k, v in t.items()))
    print(f"\nbenchmark wall time {time.perf_counter() - t_start:.0f} s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(dict(rows=rows, profiles=profiles,
                                              exponents=exponents, memory_probe=probe,
                                              constrained_cases=extra),
                                         indent=1))


if __name__ == "__main__":
    main()
