"""`python benchmarks/batch_throughput.py [--count N] [--keep DIR]`: batch throughput.

Generates N (default 200) meshes from the real meshes of tests/meshes (each decimated by
Blender's Decimate modifier to 300-3000 vertices, cut to a patch grown from a random face,
perturbed by vertex noise, a rotation and a scale; written as .obj/.ply/.off) into a
temporary folder, then runs the batch command on the folder, in one run:

- `--jobs 1`, `--jobs 2` and `--dask local:2` (and `--jobs 1|2 --no-png`), each a fresh `python -m constrained_unwrap.batch`
  process: wall seconds, CPU seconds (the batch process and every worker it waited for),
  assets per minute, speed-up over `--jobs 1`, the peak memory of the largest process
  (a worker, or the batch itself), and the summed solve time the reports give;
- the per-asset overhead a process per asset would pay: a fresh interpreter, importing the
  batch, importing bpy (mean of 3 runs each), and the peak memory of a worker that has
  imported bpy (what each .blend-handling worker holds).

Outputs of the three runs are compared byte for byte (meshes, pictures). Every figure is of
this run on this machine; wall seconds of a shared machine are noisy, CPU seconds less so.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HERE = Path(__file__).resolve().parent

BASES = ["lion.off", "camelhead.off", "face.obj", "halftunnel.off"]
FORMATS = [".obj", ".ply", ".off"]


def patch(V, F, fraction: float, rng):
    """Faces of a patch: those connected (over shared edges) to a random face whose
    centroids lie within the radius, around it, that holds ``fraction`` of the faces (a
    smooth cut line, unlike a breadth-first patch's zigzag)."""
    from collections import defaultdict
    import numpy as np
    C = V[F].mean(axis=1)
    start = int(rng.integers(len(F)))
    dist = np.linalg.norm(C - C[start], axis=1)
    inside = dist <= np.quantile(dist, fraction)
    edge_faces = defaultdict(list)
    for f in np.flatnonzero(inside):
        tri = F[f]
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            edge_faces[(min(a, b), max(a, b))].append(f)
    seen, queue, head = {start}, [start], 0
    while head < len(queue):
        tri = F[queue[head]]
        head += 1
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            for g in edge_faces[(min(a, b), max(a, b))]:
                if g not in seen:
                    seen.add(g)
                    queue.append(g)
    return F[np.array(sorted(queue))]


def generate(folder: Path, count: int, seed: int = 0) -> list[Path]:
    """Called in a process of its own (``--generate-into``): the measuring process never
    imports numpy or bpy, since a child's peak memory counts its parent's at fork."""
    sys.path.insert(0, str(HERE))
    from meshes import decimate, load_real
    from constrained_unwrap.bridge import meshio
    import numpy as np
    rng = np.random.default_rng(seed)
    bases = {name: load_real(name) for name in BASES}
    paths = []
    for i in range(count):
        V, F = bases[BASES[i % len(BASES)]]
        Vd, Fd = decimate(V, F, int(rng.integers(300, 3000)))
        Fp = patch(Vd, Fd, rng.uniform(0.3, 1.0), rng)
        used, Fc = np.unique(Fp, return_inverse=True)
        Vc = Vd[used]
        edge = np.linalg.norm(Vc[Fc.reshape(-1, 3)[:, 0]] - Vc[Fc.reshape(-1, 3)[:, 1]],
                              axis=1).mean()
        Vc = Vc + rng.normal(scale=0.03 * edge, size=Vc.shape)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        Vc = (Vc @ q.T) * rng.uniform(0.1, 10.0)
        path = folder / f"gen{i:04d}{FORMATS[i % len(FORMATS)]}"
        sizes = np.full(len(Fc) // 3, 3)
        if path.suffix == ".obj":
            meshio.write_obj(path, Vc, sizes, Fc.ravel())
        elif path.suffix == ".ply":
            meshio.write_ply(path, Vc, sizes, Fc.ravel(), binary=True)
        else:
            meshio.write_off(path, Vc, sizes, Fc.ravel())
        paths.append(path)
    return paths


# Runs a command and reports its children's resource use: measured from a fresh, small
# process, since a child's peak memory starts from its parent's at fork and RUSAGE_CHILDREN
# keeps the largest child of the whole run.
_WRAP = ("import resource, subprocess, sys, json; p = subprocess.run(sys.argv[1:], "
         "capture_output=True, text=True); r = resource.getrusage(resource.RUSAGE_CHILDREN); "
         "print(json.dumps([p.returncode, r.ru_utime + r.ru_stime, r.ru_maxrss, "
         "p.stderr[-2000:]]))")


def timed(cmd: list[str]) -> dict:
    """Wall and CPU seconds of a command (with every descendant it waited for) and the
    peak resident memory of the largest of them (MB)."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", _WRAP, *cmd], capture_output=True, text=True,
                         check=True).stdout
    wall = time.perf_counter() - t0
    rc, cpu, maxrss, stderr = json.loads(out.splitlines()[-1])
    return {"wall": wall, "cpu": cpu, "rc": rc, "maxrss_mb": maxrss / 1024, "stderr": stderr}


def probe_memory(code: str) -> float:
    """Peak resident memory (MB) of a fresh interpreter running ``code``."""
    out = subprocess.run([sys.executable, "-c", code + "; import resource; print(resource."
                          "getrusage(resource.RUSAGE_SELF).ru_maxrss)"],
                         capture_output=True, text=True, check=True).stdout
    return int(out.split()[-1]) / 1024


def startup_costs(repeats: int = 3) -> dict:
    rows = {}
    for label, code in [("interpreter", "pass"),
                        ("interpreter + batch import", "import constrained_unwrap.batch"),
                        ("interpreter + batch + bpy import",
                         "import constrained_unwrap.batch, bpy")]:
        runs = [timed([sys.executable, "-c", code]) for _ in range(repeats)]
        rows[label] = {"wall": statistics.mean(r["wall"] for r in runs),
                       "cpu": statistics.mean(r["cpu"] for r in runs)}
    return rows


def same_outputs(a: Path, b: Path) -> bool:
    files = sorted(p.name for p in a.iterdir() if p.suffix in (".obj", ".png"))
    return files == sorted(p.name for p in b.iterdir() if p.suffix in (".obj", ".png")) and \
        all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--keep", default=None, help="generate into this folder and keep it")
    ap.add_argument("--generate-into", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.generate_into:
        generate(Path(args.generate_into), args.count)
        return 0
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="cu_batch_bench_"))
    inputs = root / "in"
    inputs.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, __file__, "--count", str(args.count), "--generate-into",
                    str(inputs)], check=True)
    paths = sorted(inputs.iterdir())
    print(f"generated {len(paths)} meshes in {time.perf_counter() - t0:.1f} s into {inputs}")
    runs = {}
    base = [sys.executable, "-m", "constrained_unwrap.batch", str(inputs)]
    for label, extra in [("--jobs 1", ["--jobs", "1"]), ("--jobs 2", ["--jobs", "2"]),
                         ("--dask local:2", ["--dask", "local:2"]),
                         ("--jobs 1 --no-png", ["--jobs", "1", "--no-png"]),
                         ("--jobs 2 --no-png", ["--jobs", "2", "--no-png"])]:
        out = root / label.replace("--", "").replace(" ", "_").replace(":", "")
        r = timed(base + ["--out", str(out)] + extra)
        doc = json.loads((out / "summary.json").read_text())
        r["counts"] = doc["counts"]
        r["solve_s"] = sum(o.get("time_s") or 0.0 for e in doc["inputs"]
                           for o in json.loads(Path(e["report"]).read_text())["objects"])
        r["out"] = out
        runs[label] = r
    n = len(paths)
    j1 = runs["--jobs 1"]
    print(f"\n{n} assets, {os.cpu_count()} cores (shared with other work: wall times are "
          f"noisy, CPU seconds less so)\n")
    print(f"{'engine':<20}{'wall s':>9}{'CPU s':>9}{'assets/min':>12}{'speed-up':>10}"
          f"{'peak MB':>9}{'solve s':>9}  statuses")
    for label, r in runs.items():
        print(f"{label:<20}{r['wall']:>9.1f}{r['cpu']:>9.1f}{60 * n / r['wall']:>12.1f}"
              f"{j1['wall'] / r['wall']:>10.2f}{r['maxrss_mb']:>9.0f}{r['solve_s']:>9.1f}  "
              f"{r['counts']} rc={r['rc']}")
    print(f"\noverhead per asset inside one --jobs 1 run (wall - summed solve time) / n: "
          f"{(j1['wall'] - j1['solve_s']) / n * 1000:.0f} ms")
    print("\na process per asset would pay each time (mean of 3 fresh processes):")
    for label, c in startup_costs().items():
        print(f"  {label:<36}{c['wall']:>7.2f} s wall {c['cpu']:>7.2f} s CPU")
    print(f"\npeak memory of a fresh worker: batch imported "
          f"{probe_memory('import constrained_unwrap.batch'):.0f} MB, with bpy "
          f"{probe_memory('import constrained_unwrap.batch, bpy'):.0f} MB")
    same = [same_outputs(j1["out"], runs[k]["out"]) for k in ("--jobs 2", "--dask local:2")]
    print(f"outputs byte-identical to --jobs 1: --jobs 2 {same[0]}, --dask local:2 {same[1]}")
    print("(--no-png rows: the same, without drawing DIR/NAME.png; speed-up against --jobs 1)")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
