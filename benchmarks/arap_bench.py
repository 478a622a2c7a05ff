"""`python benchmarks/arap_bench.py [--full]`: our ARAP against Blender's SLIM and libigl's ARAP.

Every row is measured in this run on this machine, on the same arrays, with
the same metrics (`solvers.metrics.distortion`, which rescales each map to the 3D area first,
so maps of any scale compare). Methods per mesh:

- ``ours ARAP``: `solvers.arap.arap(V, F)` end to end (checks, rotation field, 10 local-global
  iterations, overlap prevention, symmetric-Dirichlet refinement; paper ch. 6);
- ``ours ARAP + line + kept``: the same with two hard constraints of the paper's kind
  (ch. 6.2.1): an interior straight line (`straighten.interior_chain`, a shortest path of at
  least 30 edges touching no boundary vertex) and a kept boundary part (keep_shape on the
  first fifth of the outer boundary loop). Its ``max residual`` column is the largest
  constraint residual the solver reports;
- ``ours ARAP, libigl's work``: our ARAP doing what the libigl row does, for a like-for-like
  time: the rotation-field start and 10 local-global iterations (``tolerance=0``: no early
  stop while the energy falls), no overlap prevention (``max_reweight=0``), no refinement
  (``refine=False``), through the same `solve.solve_island`; its flips are its own too.
  ``x libigl`` is its time divided by the libigl row's (below 1: we are faster);
- ``Blender MINIMUM_STRETCH``: Blender's SLIM through ``bpy.ops.uv.unwrap`` (its time includes
  Blender's packing);
- ``libigl ARAP``: libigl's ARAP parameterization as its tutorial 503 sets it up (harmonic map
  with the boundary on the unit circle, then `arap_precomputation`/`arap_solve` with dynamic
  regularisation and no fixed vertex), 10 iterations. One change: the mesh is scaled to the
  unit circle's area (pi) first, as the tutorial's camelhead (area 1.3) nearly is. The
  regularisation term M (U - U0) is in absolute units, so it is only the weak pull the
  tutorial relies on when mesh and initial map have the same size (unscaled, face.obj, of
  area 1850, ends with far more flipped triangles). Scaling the mesh changes nothing else in
  ARAP (the metrics rescale), and it is timed. libigl's ARAP has no overlap prevention, so
  its flips are its own. It and ``ours ARAP, libigl's work`` run alternately `--repeat`
  times (default 3) and each keeps its least CPU time (with that run's wall time): on a
  shared machine one run of a sub-second solve is mostly the neighbours' noise.

``x ours`` is the row's time divided by ours unconstrained on the same mesh (above 1: we are
faster); ``SD / SLIM`` is the row's symmetric Dirichlet mean divided by SLIM's on that mesh
(target for ours unconstrained: at most 1.10). Below the table: the fitted scaling exponents
of our time over the face ladder (log-log least squares), and a profile per size from
`ARAPInfo.timings` ("setup": the solver's construction, the rest of the wall time).

Quick mode runs SLIM only up to 50k vertices (ours with constraints at every size: the
line's and the kept part's rows are eliminated by substitution, no KKT path), so it stays
under about 10 minutes; `--full` runs every row at every size
and adds an 800k rung, measured in a subprocess that reports its peak memory, without SLIM
(its time grows like n^1.8: about two hours at 800k).

OpenBLAS is pinned to one thread (before numpy loads) unless `--blas-threads`, as in
`abf_bench.py`: SuperLU calls level-2 BLAS per supernode, and threaded OpenBLAS on a loaded
two-core machine made the same factorization vary by two orders of magnitude (measured there).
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

from meshes import bench_cases  # noqa: E402
from timing import Clock, backend  # noqa: E402

REAL = ["lion.off", "camelhead.off", "face.obj"]
SIZES = [10_000, 25_000, 50_000, 100_000, 200_000]
FULL_EXTRA = 800_000
SLIM_QUICK_LIMIT = 51_000          # face-50k has 50 044 vertices
CONSTRAINED_QUICK_LIMIT = 210_000  # face-200k has 200 093
ITERATIONS = 10
KEPT_FRACTION = 0.2
SD_TARGET = 1.10
OURS, OURS_C, SLIM, IGL = ("ours ARAP", "ours ARAP + line + kept", "Blender MINIMUM_STRETCH",
                           "libigl ARAP")
OURS_IGL = "ours ARAP, libigl's work"
# `ARAPSolver.solve`'s options for the plain local-global method (libigl's work)
LIBIGL_WORK = dict(tolerance=0.0, max_reweight=0, refine=False)
REPEAT = 3
KEYS = ("symmetric_dirichlet_mean", "conformal_mean", "flipped")


# ----------------------------------------------------------------------------------------------
# the constraint set


def kept_boundary_part(V, F, fraction: float = KEPT_FRACTION) -> np.ndarray:
    """(k,) int64 consecutive vertices of the outer (longest) boundary loop covering
    `fraction` of its vertices, from the loop's first vertex."""
    from constrained_unwrap.solvers.mesh import MeshGeometry
    loop = max(MeshGeometry(V, F).boundary_loops, key=len)
    return np.asarray(loop[: max(3, int(fraction * len(loop)) + 1)], dtype=np.int64)


def constraint_set(V, F) -> list:
    """The paper's combination (ch. 6.2.1, 8.3): an interior straight line and a kept
    boundary part, both hard, mode similar."""
    from constrained_unwrap.constraints.model import Constraint
    from straighten import interior_chain
    chain = interior_chain(V, F)
    return [Constraint(type="line", name="chain", vertices=chain),
            Constraint(type="keep_shape", name="kept", vertices=kept_boundary_part(V, F))]


# ----------------------------------------------------------------------------------------------
# the methods: each returns (UV (n,2), seconds, extra dict)


def ours(V, F, constraints=None, **options):
    """Our ARAP through `solve.solve_island` (`options`: `ARAPSolver.solve`'s)."""
    from constrained_unwrap.solve import solve_island
    with Clock() as clock:
        UV, info = solve_island("ARAP", V, F, constraints=constraints, iterations=ITERATIONS,
                                **options)
    elapsed = clock.wall
    profile = dict(info.timings)
    profile["setup"] = elapsed - sum(info.timings.values())
    extra = {"profile": profile, "iterations": info.iterations,
             "reweight_rounds": info.reweight_rounds, "cg_iterations": info.cg_iterations,
             "flipped_report": info.flipped,
             "refine": dict(info.refine.timings, iterations=info.refine.iterations)
             if info.refine is not None else None}
    if constraints:
        extra["max_residual"] = max(abs(r.residual) for r in info.residuals)
        extra["satisfied"] = all(r.satisfied for r in info.residuals)
    return UV, elapsed, clock.cpu, extra


def libigl_arap(V, F, iterations: int = ITERATIONS):
    """libigl's ARAP parameterization (tutorial 503 set-up, module docstring); the time
    covers the harmonic initialisation, the precomputation and the iterations."""
    import igl
    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    t0, c0 = time.perf_counter(), time.process_time()
    # the tutorial's scale: mesh area = the unit circle's (module docstring)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area3 = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
    V = np.ascontiguousarray(V * np.sqrt(np.pi / area3))
    bnd = igl.boundary_loop(F)
    bnd_uv = igl.map_vertices_to_circle(np.asfortranarray(V), bnd.astype(np.int32))
    uv0 = np.ascontiguousarray(igl.harmonic(V, F, bnd.astype(np.int64), np.asarray(bnd_uv), 1))
    data = igl.ARAPData()
    data.with_dynamics = True
    data.max_iter = iterations
    igl.arap_precomputation(V, F, 2, np.zeros(0, dtype=np.int32), data)
    UV = igl.arap_solve(np.zeros((0, 2)), data, uv0)
    return np.asarray(UV), time.perf_counter() - t0, time.process_time() - c0, {}


def like_for_like(V, F, repeat: int = REPEAT):
    """(ours at libigl's work, libigl): each a method's (UV, wall, cpu, extra), the run of
    least CPU time of `repeat` alternating runs (module docstring)."""
    best = [None, None]
    for _ in range(repeat):
        for k, run in enumerate((lambda: ours(V, F, **LIBIGL_WORK), lambda: libigl_arap(V, F))):
            out = run()
            if best[k] is None or out[2] < best[k][2]:
                best[k] = out
    return best


def slim(V, F):
    from blender_peers import blender_unwrap
    UV, t, c = blender_unwrap(V, F, "MINIMUM_STRETCH")
    return UV, t, c, {}


# ----------------------------------------------------------------------------------------------
# running


def run_case(label, V, F, run_slim: bool, run_constrained: bool = True,
             repeat: int = REPEAT) -> list[dict]:
    """Every method on one mesh (SLIM and ours with constraints only when asked); one row
    dict per method."""
    from constrained_unwrap.solvers.metrics import distortion
    n = len(V)
    rows = []

    def row(method, UV, t, cpu, extra):
        m = distortion(V, F, UV)
        rows.append(dict(mesh=label, n=n, method=method, time_s=t, cpu_s=cpu,
                         **{k: m[k] for k in KEYS}, **extra))

    row(OURS, *ours(V, F))
    if run_constrained:
        from constrained_unwrap.solvers.errors import ConstraintError
        cons = constraint_set(V, F)
        t0, c0 = time.perf_counter(), time.process_time()
        sizes = {"chain_edges": len(cons[0].vertices) - 1,
                 "kept_vertices": len(cons[1].vertices)}
        try:
            UV, t, cpu, extra = ours(V, F, cons)
            row(OURS_C, UV, t, cpu, {**extra, **sizes})
        except ConstraintError as exc:   # e.g. the dense blocks refused at 800k: say so
            rows.append(dict(mesh=label, n=n, method=OURS_C, time_s=time.perf_counter() - t0,
                             cpu_s=time.process_time() - c0, **{k: None for k in KEYS},
                             **sizes, error=str(exc)))
    if run_slim:
        row(SLIM, *slim(V, F))
    lean, igl = like_for_like(V, F, repeat)
    row(OURS_IGL, *lean)
    row(IGL, *igl)
    t_ours, c_ours = rows[0]["time_s"], rows[0]["cpu_s"]
    rows[-2]["vs_igl"] = rows[-2]["time_s"] / rows[-1]["time_s"]
    rows[-2]["cpu_vs_igl"] = rows[-2]["cpu_s"] / rows[-1]["cpu_s"]
    sd_slim = next((r["symmetric_dirichlet_mean"] for r in rows if r["method"] == SLIM), None)
    for r in rows:
        r["ratio"] = r["time_s"] / t_ours
        r["cpu_ratio"] = r["cpu_s"] / c_ours
        r["backend"] = backend() if r["method"] in (OURS, OURS_C, OURS_IGL) else ""
        sd = r["symmetric_dirichlet_mean"]
        r["sd_vs_slim"] = sd / sd_slim if sd_slim and sd is not None else None
    return rows


def child_case(size: int, run_slim: bool) -> dict:
    """One ladder rung in a fresh process (memory): its rows and the process's peak RSS."""
    code = (
        "import sys, json, resource; sys.path.insert(0, %r)\n"
        "import bpy; bpy.ops.wm.read_factory_settings(use_empty=True)\n"
        "from arap_bench import run_case\n"
        "from meshes import face_ladder\n"
        "(label, (V, F)), = face_ladder([%d]).items()\n"
        "rows = run_case(label, V, F, %r, True)\n"
        "print(json.dumps(dict(rows=rows,\n"
        "    peak_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)))\n"
    ) % (str(HERE), size, run_slim)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=os.environ.copy())
    return json.loads(out.stdout.strip().splitlines()[-1])


def fit_exponent(rows, method) -> float | None:
    """Slope of log(time) against log(n) over the face ladder (least squares)."""
    pts = [(r["n"], r["time_s"]) for r in rows
           if r["method"] == method and r["mesh"].startswith("face-") and not r.get("error")]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts, dtype=np.float64)).T
    return float(np.polyfit(n, t, 1)[0])


# ----------------------------------------------------------------------------------------------
# printing


def _g(x, fmt=".4g"):
    return "—" if x is None else format(x, fmt)


def markdown(rows) -> str:
    lines = ["| mesh | verts | method | backend | wall s | cpu s | x ours | x ours cpu | "
             "symmetric Dirichlet | SD / SLIM | conformal | flips | max residual | "
             "x libigl (cpu) |",
             "|" + "---|" * 14]
    for r in rows:
        head = (f"| {r['mesh']} | {r['n']} | {r['method']} | {r.get('backend', '')} | "
                f"{r['time_s']:.2f} | {r['cpu_s']:.2f} | {r['ratio']:.2f} | "
                f"{r['cpu_ratio']:.2f} | ")
        if r.get("error"):
            lines.append(head + f"error: {r['error']} | | | | |")
            continue
        vs = (f"{r['vs_igl']:.2f} ({r['cpu_vs_igl']:.2f})" if "vs_igl" in r else "")
        lines.append(head + f"{r['symmetric_dirichlet_mean']:.4g} | "
                     f"{_g(r['sd_vs_slim'], '.3f')} | {r['conformal_mean']:.4g} | "
                     f"{r['flipped']} | {_g(r.get('max_residual'), '.1e')} | {vs} |")
    return "\n".join(lines)


def profile_lines(rows) -> list[str]:
    out = []
    for r in rows:
        if "profile" not in r:
            continue
        p = r["profile"]
        worst = max(p, key=p.get)
        tag = {OURS: "ours", OURS_C: "ours+c", OURS_IGL: "igl's"}[r["method"]]
        s = (f"  {r['mesh']:<10}{tag:<7}{r['time_s']:7.2f} s = "
             + "  ".join(f"{k} {v:.2f}" for k, v in p.items())
             + f"  | {r['iterations']} iterations, {r['reweight_rounds']} reweighting rounds "
               f"({r['cg_iterations']} CG iterations)")
        if r.get("refine"):
            ref = r["refine"]
            s += (f", refinement {ref['iterations']} its (gradient {ref['gradient']:.2f}, "
                  f"proxy solve {ref['proxy solve']:.2f}, line search {ref['line search']:.2f})")
        out.append(s + f" | limiting: {worst}")
    return out


def summary(rows) -> list[str]:
    out = []
    for method in (OURS, OURS_C):
        e = fit_exponent(rows, method)
        if e is not None:
            out.append(f"{method}: time ~ n^{e:.2f} over the face ladder (target <= 1.2)")
    for r in rows:
        if r["method"] == OURS_IGL:
            out.append(f"{r['mesh']}: ours at libigl's work takes {r['cpu_vs_igl']:.2f}x "
                       f"libigl's CPU time ({r['vs_igl']:.2f}x its wall time)")
    for r in rows:
        if r["method"] == OURS and r["sd_vs_slim"] is not None:
            ok = "within" if r["sd_vs_slim"] <= SD_TARGET else "NOT within"
            out.append(f"{r['mesh']}: ours SD / SLIM's = {r['sd_vs_slim']:.3f} ({ok} 10 %)")
    big = [r for r in rows if r["method"] == OURS_C and r["mesh"] == "face-200k"]
    if big:
        out.append(f"constrained ARAP at {big[0]['n']} vertices: {big[0]['time_s']:.1f} s, "
                   f"{big[0]['flipped']} flips (target 6 s, 0 flips)")
    elif any(r["mesh"] == "face-200k" for r in rows):
        out.append("constrained ARAP at 200k: not run in quick mode (--full runs it; "
                   "target 6 s)")
    for r in rows:
        if r["method"] == OURS_C and not r.get("error") and (r["flipped"]
                                                              or not r["satisfied"]):
            out.append(f"{r['mesh']}: ours with constraints ({r['chain_edges']}-edge line, "
                       f"{r['kept_vertices']} kept boundary vertices) leaves {r['flipped']} "
                       f"flips (constraints {'hold' if r['satisfied'] else 'NOT satisfied'}, "
                       f"max residual {r['max_residual']:.1e})")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true",
                    help="SLIM at every size (about 20 minutes more) and the 800k rung")
    ap.add_argument("--sizes", type=int, nargs="*", default=SIZES)
    ap.add_argument("--no-real", action="store_true", help="skip lion, camelhead and face")
    ap.add_argument("--repeat", type=int, default=REPEAT,
                    help="alternating runs of ours at libigl's work and libigl (least kept)")
    ap.add_argument("--blas-threads", action="store_true",
                    help="leave OpenBLAS threading as the environment sets it")
    ap.add_argument("--out", default=str(HERE.parent / "bench_out" / "arap_bench.json"))
    args = ap.parse_args(argv)
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    cases = bench_cases([] if args.no_real else REAL, args.sizes)
    rows, done = [], {}
    for label, V, F in cases:
        # face-25k is face.obj itself (25 905 vertices, no resampling): measure it once
        key = next((k for k, (V2, F2) in done.items()
                    if V2.shape == V.shape and F2.shape == F.shape
                    and np.array_equal(V2, V) and np.array_equal(F2, F)), None)
        if key is not None:
            rows += [dict(r, mesh=label) for r in rows if r["mesh"] == key]
            print(f"  {label}: same mesh as {key}, rows copied", flush=True)
            continue
        rows += run_case(label, V, F, args.full or len(V) <= SLIM_QUICK_LIMIT,
                         args.full or len(V) <= CONSTRAINED_QUICK_LIMIT, args.repeat)
        done[label] = (V, F)
        print(f"  done {label} ({len(V)} vertices, {time.perf_counter() - t_start:.0f} s)",
              flush=True)
    probe = None
    if args.full:
        probe = child_case(FULL_EXTRA, run_slim=False)
        rows += probe["rows"]
    print()
    print(markdown(rows))
    print()
    for line in summary(rows):
        print(line)
    if probe is not None:
        print(f"{FULL_EXTRA // 1000}k rung in a subprocess: peak memory "
              f"{probe['peak_gib']:.2f} GiB")
    print("\nprofile of ours (seconds per phase, from ARAPInfo.timings):")
    for line in profile_lines(rows):
        print(line)
    print(f"\nOpenBLAS threads: {os.environ.get('OPENBLAS_NUM_THREADS', 'default')}; "
          f"load average {load_start:.1f} at start, {os.getloadavg()[0]:.1f} at end; "
          f"benchmark wall time {time.perf_counter() - t_start:.0f} s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(dict(rows=rows, exponents={
        m: fit_exponent(rows, m) for m in (OURS, OURS_C)},
        peak_gib_800k=probe and probe["peak_gib"]), indent=1) + "\n")


if __name__ == "__main__":
    main()
