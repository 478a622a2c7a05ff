"""`make bench` / `make bench-full`: our LSCM against Blender's unwrap methods and xatlas.

Every row is measured in this run on this machine; `x ours` is the peer's time divided by
ours (above 1: we are faster). Blender's methods run through `bpy.ops.uv.unwrap` on the same
mesh (their time includes Blender's own packing); ours is the solver end to end (checks,
geodesic pins, assembly, factorization, solve) on the same arrays. Metrics come from
`solvers.metrics.distortion` for everyone.

`make bench` skips the peers at the sizes where they take minutes (Blender's ANGLE_BASED and
MINIMUM_STRETCH above 50k vertices, xatlas above 50k) so it finishes in under 10 minutes;
`--full` runs every method at every size, and ours at 800k in a subprocess that reports its
peak memory.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from meshes import REAL, bench_cases  # noqa: E402
from timing import Clock, backend  # noqa: E402

BLENDER_METHODS = ["CONFORMAL", "ANGLE_BASED", "MINIMUM_STRETCH"]
QUICK_LIMIT = {"CONFORMAL": 10**9, "ANGLE_BASED": 60_000, "MINIMUM_STRETCH": 30_000,
               "xatlas": 60_000}
KEYS = ["conformal_mean", "area_distortion_mean", "symmetric_dirichlet_mean", "flipped",
        "boundary_overlap"]


def ours(V, F):
    from constrained_unwrap.solvers.lscm import lscm
    with Clock() as clock:
        UV, info = lscm(V, F)
    return UV, clock.wall, clock.cpu, info


def run_case(label, V, F, full, rows, profiles):
    from blender_peers import blender_unwrap, xatlas_unwrap
    from constrained_unwrap.solvers.metrics import distortion
    n = len(V)
    UV, t_ours, c_ours, info = ours(V, F)
    rows.append(dict(mesh=label, n=n, method=f"ours LSCM ({backend()})", time_s=t_ours,
                     cpu_s=c_ours, ratio=1.0, cpu_ratio=1.0,
                     **{k: distortion(V, F, UV)[k] for k in KEYS}))
    profiles[label] = info.timings
    for method in BLENDER_METHODS:
        if not full and n > QUICK_LIMIT[method]:
            continue
        UVb, t, c = blender_unwrap(V, F, method)
        rows.append(dict(mesh=label, n=n, method=f"Blender {method}", time_s=t, cpu_s=c,
                         ratio=t / t_ours, cpu_ratio=c / c_ours,
                         **{k: distortion(V, F, UVb)[k] for k in KEYS}))
    if full or n <= QUICK_LIMIT["xatlas"]:
        Vx, Fx, UVx, charts, t, c = xatlas_unwrap(V, F)
        rows.append(dict(mesh=label, n=n, method="xatlas", time_s=t, cpu_s=c,
                         ratio=t / t_ours, cpu_ratio=c / c_ours,
                         **{k: distortion(Vx, Fx, UVx, island=charts)[k] for k in KEYS}))


def print_table(rows):
    head = f"{'mesh':<14}{'verts':>8}  {'method':<28}{'wall s':>9}{'cpu s':>9}{'x ours':>8}" \
           f"{'x cpu':>7}{'conf':>8}{'area':>8}{'symDir':>10}{'flips':>7}{'overlap':>8}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['mesh']:<14}{r['n']:>8}  {r['method']:<28}{r['time_s']:>9.2f}"
              f"{r['cpu_s']:>9.2f}{r['ratio']:>8.1f}{r['cpu_ratio']:>7.1f}"
              f"{r['conformal_mean']:>8.4g}{r['area_distortion_mean']:>8.4g}"
              f"{r['symmetric_dirichlet_mean']:>10.4g}{r['flipped']:>7d}"
              f"{'yes' if r['boundary_overlap'] else 'no':>8}")


def memory_probe(size: int) -> dict:
    """Our LSCM at `size` vertices in a fresh process; returns time and peak RSS."""
    code = (
        "import sys, time, resource, json; sys.path.insert(0, %r)\n"
        "from meshes import face_ladder\n"
        "(V, F), = face_ladder([%d]).values()\n"
        "from constrained_unwrap.solvers.lscm import lscm\n"
        "t = time.perf_counter(); UV, info = lscm(V, F); t = time.perf_counter() - t\n"
        "print(json.dumps(dict(n=len(V), time_s=t, timings=info.timings,\n"
        "    peak_gib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20)))\n"
    ) % (str(HERE), size)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def fit_exponent(rows):
    pts = [(r["n"], r["time_s"]) for r in rows if r["method"].startswith("ours LSCM")
           and r["mesh"].startswith("face-")]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts)).T
    return float(np.polyfit(n, t, 1)[0])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="every method at every size, and 800k")
    ap.add_argument("--sizes", type=int, nargs="*", default=[10_000, 50_000, 200_000])
    ap.add_argument("--no-real", action="store_true", help="skip the real meshes (tests/meshes)")
    ap.add_argument("--out", default=str(HERE.parent / "bench_out" / "bench.json"))
    args = ap.parse_args(argv)
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rows, profiles = [], {}
    t_start = time.perf_counter()
    cases = bench_cases([] if args.no_real else REAL, args.sizes)
    for label, V, F in cases:
        run_case(label, V, F, args.full, rows, profiles)
        print(f"  done {label} ({len(V)} vertices)", flush=True)
    print()
    print_table(rows)
    exponent = fit_exponent(rows)
    if exponent is not None:
        print(f"\nours LSCM time ~ n^{exponent:.2f} over the face ladder")
    print("\nprofile of ours (seconds per phase):")
    for label, t in profiles.items():
        print(f"  {label:<14}" + "  ".join(f"{k} {v:.2f}" for k, v in t.items()))
    probe = None
    if args.full:
        probe = memory_probe(800_000)
        print(f"\nours at {probe['n']} vertices: {probe['time_s']:.1f} s, "
              f"peak memory {probe['peak_gib']:.2f} GiB")
    print(f"\nbenchmark wall time {time.perf_counter() - t_start:.0f} s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(dict(rows=rows, profiles=profiles, exponent=exponent,
                                              memory_probe=probe), indent=1))


if __name__ == "__main__":
    main()
