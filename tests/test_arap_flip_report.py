"""A hard line that ARAP's straightening crushes ends flip-free (paper ch. 6.2-6.3).

The benchmark's constraint set on lion (`arap_bench.constraint_set`: a 48-edge interior
shortest path made a straight line, a fifth of the boundary kept) is straightened by the
constrained global phase by crushing the line's end to about 3 % of its 3D length; overlap
prevention leaves 24 flipped triangles there. The continuation start (`ARAPSolver.
continuation_start`: the slit layout of the line moved towards the ARAP map, carried onto
the kept part's rows by a flip-free penalty continuation of the symmetric Dirichlet energy)
replaces it, so the stored layout has no flipped and no crushed triangle, the rows hold to
rounding and the island is `ok`.

Bounds: rows 1e-9 of the UV diameter (`constrained.CONSISTENCY_TOL`, the solver's own
acceptance; measured 1e-15). SD: the constrained map must stay within SD_FACTOR of the free
ARAP map's symmetric Dirichlet mean on the same mesh: every step of the continuation and the
refinement is a flip-free descent, and the constraints cost what they cost (measured 1.96
against the free map's 1.66, ratio 1.18); 2.0 leaves room for the reweighting cadence while
still failing a sliver layout (SD in the thousands and up).
"""
import sys
from pathlib import Path

import numpy as np

from constrained_unwrap.constraints.verify import check_island, crushed_triangles
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.metrics import distortion

from meshgen import real_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import arap_bench  # noqa: E402

SD_FACTOR = 2.0


def test_crushed_line_ends_flip_free_on_its_rows_and_ok():
    V, F = real_mesh("lion.off")
    cons = arap_bench.constraint_set(V, F)
    UV_free, _ = solve_island("ARAP", V, F)
    UV, info = solve_island("ARAP", V, F, constraints=cons)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and info.flipped == 0
    assert crushed_triangles(V, F, UV) == 0
    diam = float(np.abs(UV - UV.mean(axis=0)).max())
    for r in info.residuals:
        assert r.satisfied and abs(r.residual) <= 1e-9 * diam, (r.name, r.residual)
    assert any("carried onto the constraints without flips" in w for w in info.warnings)
    sd_free = distortion(V, F, UV_free)["symmetric_dirichlet_mean"]
    assert m["symmetric_dirichlet_mean"] <= SD_FACTOR * sd_free, (
        m["symmetric_dirichlet_mean"], sd_free)
    check = check_island(V, F, UV[F.ravel()].astype(np.float32), F.ravel(), cons)
    assert check.status == "ok", check.problems
