"""`python benchmarks/ab_compare.py --before DIR [--method lscm|linabf] [--repeat N] MESH...`:
one solver of two checkouts of the package timed in one process, alternately.

A before/after comparison on a shared, loaded machine is only fair when both run under the
same load: here they alternate call by call (and libigl's LSCM with our pins after each pair,
for `lscm`), and each keeps the least CPU and the least wall seconds of `--repeat` runs after
one untimed warm-up. DIR is another checkout (a git worktree of an earlier commit); it is
imported as package ``cu_before``, this checkout as ``cu_after``, through symbolic links in a
temporary directory. MESH: a file of tests/meshes (``camelhead.off``) or a face ladder rung
(``face-50k``, made by `meshes.face_ladder`), a disc-like patch of about N vertices cut from a
real mesh (``lion.off@200``, `meshes.patch`) or a jittered k x k grid of about N (``grid@100``). The last column is the largest UV difference
of the two layouts over the UV extent.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
import tempfile
import time
from pathlib import Path

if "--blas-threads" not in sys.argv:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def _mesh(name):
    from meshes import face_ladder, load_real, patch
    if "@" in name:            # lion.off@200: a disc-like patch of about 200 vertices
        mesh, size = name.split("@")
        if mesh.startswith("grid"):
            from meshgen import grid
            k = max(1, int(round(np.sqrt(int(size)))) - 1)
            return grid(k, k, jitter=0.3)
        return patch(*load_real(mesh), int(size))
    if name.startswith("face-") and name.endswith("k"):
        size = int(name[5:-1]) * 1000
        return next(iter(face_ladder([size]).values()))
    return load_real(name)


def _clock(call):
    w, c = time.perf_counter(), time.process_time()
    out = call()
    return time.process_time() - c, time.perf_counter() - w, out


def compare(solvers, V, F, repeat, with_igl):
    """{label: (cpu s, wall s)} least of `repeat` runs, and the two layouts."""
    best = {k: (np.inf, np.inf) for k in [*solvers, "libigl"]}
    layouts = {}
    for r in range(repeat + 1):
        for label, solve in solvers.items():
            c, w, (UV, info) = _clock(lambda: solve(V, F))
            layouts[label] = (UV, info)
            if r:
                best[label] = (min(best[label][0], c), min(best[label][1], w))
        if with_igl:
            import igl
            UV, info = layouts["after"]
            b = np.asarray(info.pins, dtype=np.int64)
            bc = np.ascontiguousarray(UV[b])
            c, w, _ = _clock(lambda: igl.lscm(V, F.astype(np.int64), b, bc))
            if r:
                best["libigl"] = (min(best["libigl"][0], c), min(best["libigl"][1], w))
    return best, layouts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="+")
    ap.add_argument("--before", required=True, help="the other checkout's directory")
    ap.add_argument("--method", choices=("lscm", "linabf"), default="lscm")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--blas-threads", action="store_true",
                    help="leave OpenBLAS threading as the environment sets it")
    args = ap.parse_args(argv)
    sys.dont_write_bytecode = True      # leave the other checkout as it is
    links = Path(tempfile.mkdtemp(prefix="ab_compare_"))
    (links / "cu_before").symlink_to(Path(args.before).resolve())
    (links / "cu_after").symlink_to(HERE.parent)
    sys.path.insert(0, str(links))
    module = "lscm" if args.method == "lscm" else "linabf"
    solvers = {label: getattr(importlib.import_module(f"cu_{label}.solvers.{module}"),
                              args.method) for label in ("before", "after")}
    with_igl = args.method == "lscm" and importlib.util.find_spec("igl") is not None
    print(f"{'mesh':<15}{'verts':>8}  {'before cpu':>10} {'wall':>8}  {'after cpu':>10} "
          f"{'wall':>8}  {'after/before cpu':>16}" +
          (f"  {'libigl cpu':>10} {'wall':>8}  {'x ours cpu':>10} {'wall':>6}" if with_igl
           else "") + f"  {'UV diff':>8}")
    for name in args.meshes:
        V, F = _mesh(name)
        best, layouts = compare(solvers, V, F, args.repeat, with_igl)
        (bc, bw), (ac, aw) = best["before"], best["after"]
        UVb, UVa = layouts["before"][0], layouts["after"][0]
        diff = float(np.abs(UVa - UVb).max() / np.ptp(UVb, axis=0).max())
        label = name.replace(".off", "").replace(".obj", "")
        line = (f"{label:<15}{len(V):>8}  {bc:>10.4f} {bw:>8.4f}  {ac:>10.4f} "
                f"{aw:>8.4f}  {ac / bc:>16.2f}")
        if with_igl:
            ic, iw = best["libigl"]
            line += f"  {ic:>10.4f} {iw:>8.4f}  {ic / ac:>10.2f} {iw / aw:>6.2f}"
        print(line + f"  {diff:>8.1e}", flush=True)


if __name__ == "__main__":
    main()
