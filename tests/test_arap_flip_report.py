"""Flips a hard line forces on ARAP are counted and reported, never hidden (paper ch. 6.3).

The benchmark's constraint set on lion (`arap_bench.constraint_set`: a 48-edge interior
shortest path made a straight line, a fifth of the boundary kept) is straightened by
crushing the line's end to about 3 % of its 3D length; overlap prevention cannot unfold the
triangles there, and neither the conformal nor the slit start applies. Measured: 24 flipped
triangles, rows to 1e-14. The bound 60 is a regression bound on that count (2.5x); the report
must give the exact count, name the line, say it is crushed, and the stored layout must be
`degraded`.
"""
import sys
from pathlib import Path

import numpy as np

from constrained_unwrap.constraints.verify import check_island
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.metrics import distortion

from meshgen import real_mesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import arap_bench  # noqa: E402

FLIP_BOUND = 60


def test_flips_next_to_a_crushed_line_are_counted_named_and_degraded():
    V, F = real_mesh("lion.off")
    cons = arap_bench.constraint_set(V, F)
    UV, info = solve_island("ARAP", V, F, constraints=cons)
    flipped = distortion(V, F, UV)["flipped"]
    assert 0 < flipped <= FLIP_BOUND
    assert info.flipped == flipped
    for r in info.residuals:
        assert r.satisfied and abs(r.residual) <= 1e-6, (r.name, r.residual)
    report = [w for w in info.warnings if "still flipped" in w]
    assert len(report) == 1
    assert report[0].startswith(f"{flipped} triangles still flipped")
    assert "line 'chain'" in report[0] and "crushed" in report[0]
    check = check_island(V, F, UV[F.ravel()].astype(np.float32), F.ravel(), cons)
    assert check.status == "degraded"
    assert f"{flipped} flipped triangles" in check.problems
