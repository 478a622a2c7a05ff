"""`python benchmarks/abf_bench.py [--full]`: our LinABF against Blender's ANGLE_BASED.

Rows are measured in this run on this machine, same meshes, same metrics
(`solvers.metrics.distortion`); `x ours` is Blender's time divided by ours (above 1: we are
faster). Blender's ABF++ runs through `bpy.ops.uv.unwrap(method="ANGLE_BASED")` (its time
includes Blender's packing); ours is `linabf` end to end (checks, vertex ordering, angle
system, factorization, rebuild). The profile below the table names each size's limiting
phase.

Quick mode runs Blender up to 60k vertices (it takes about 170 s at 200k) and stays under
about 4 minutes; `--full` runs Blender at every size.

OpenBLAS is pinned to one thread (before numpy loads) unless `--blas-threads`: SuperLU calls
level-2 BLAS per supernode, and threaded OpenBLAS on a loaded machine made the same 11k
factorization take between 0.4 s and 45 s (measured); one thread gives 0.43 s every time.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

if "--blas-threads" not in sys.argv:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from run import KEYS, print_table  # noqa: E402  (the `make bench` table)
from meshes import bench_cases  # noqa: E402
from timing import backend  # noqa: E402

# every size the LSCM table has: the fixed costs show on the small meshes
REAL = ["halftunnel.off", "lion.off", "camelhead.off", "face.obj"]
SIZES = [10_000, 50_000, 200_000]
BLENDER_QUICK_LIMIT = 60_000


def ours(V, F):
    from constrained_unwrap.solvers.linabf import linabf
    t0, c0 = time.perf_counter(), time.process_time()
    UV, info = linabf(V, F)
    return UV, time.perf_counter() - t0, time.process_time() - c0, info


def run_case(label, V, F, full, rows, profiles, repeat=1):
    from blender_peers import blender_unwrap
    from constrained_unwrap.solvers.metrics import distortion
    n = len(V)
    runs = [ours(V, F) for _ in range(max(1, repeat))]
    UV, _, _, info = runs[-1]
    t_ours, cpu = min(r[1] for r in runs), min(r[2] for r in runs)
    rows.append(dict(mesh=label, n=n, method="ours LinABF", backend=info.backend or backend(),
                     time_s=t_ours, cpu_s=cpu, ratio=1.0, cpu_ratio=1.0,
                     **{k: distortion(V, F, UV)[k] for k in KEYS}))
    profiles[label] = dict(info.timings, cpu=cpu)
    if full or n <= BLENDER_QUICK_LIMIT:
        UVb, t, c = blender_unwrap(V, F, "ANGLE_BASED")
        rows.append(dict(mesh=label, n=n, method="Blender ANGLE_BASED", backend="Blender",
                         time_s=t, cpu_s=c,
                         ratio=t / t_ours, cpu_ratio=c / cpu,
                         **{k: distortion(V, F, UVb)[k] for k in KEYS}))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="Blender at every size (minutes)")
    ap.add_argument("--sizes", type=int, nargs="*", default=SIZES)
    ap.add_argument("--repeat", type=int, default=1,
                    help="time ours this many times, keep the least wall and CPU seconds")
    ap.add_argument("--blas-threads", action="store_true",
                    help="leave OpenBLAS threading as the environment sets it")
    args = ap.parse_args(argv)
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    t_start = time.perf_counter()
    cases = bench_cases(REAL, args.sizes)
    rows, profiles = [], {}
    for label, V, F in cases:
        run_case(label, V, F, args.full, rows, profiles, args.repeat)
        print(f"  done {label} ({len(V)} vertices)", flush=True)
    print()
    print_table(rows)
    print("\nprofile of ours (seconds per phase; cpu: process CPU time; limiting phase last):")
    for label, t in profiles.items():
        phases = {k: v for k, v in t.items() if k not in ("cpu", "abf_angles")}
        worst = max(phases, key=phases.get)
        print(f"  {label:<14}" + "  ".join(f"{k} {v:.2f}" for k, v in t.items())
              + f"  | limiting: {worst}")
    print(f"\nOpenBLAS threads: {os.environ.get('OPENBLAS_NUM_THREADS', 'default')}; "
          f"benchmark wall time {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
