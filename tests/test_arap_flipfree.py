"""Hard lines that ARAP's straightening crushes end flip-free (paper ch. 6.2-6.3).

The cases where the constrained global phase straightens a line by crushing part of it and
overlap prevention leaves flips (measured before the continuation start: lion 24 flipped,
camelhead 5 flipped and, from the old slit start, 62 crushed):
- lion with the benchmark's set (`arap_bench.constraint_set`: a 48-edge interior shortest
  path made a straight line, a fifth of the boundary kept);
- camelhead with the `make demo` line (`tools/demo_constraints.py`: the middle third, 33
  edges, of its interior chain);
- camelhead with that whole chain (98 edges) plus the demo's circle and rectangle (264 flips
  before the continuation start; flip-free on numpy 1.26 and 2.5 since the continuation's
  metric weights faces by s^-3.5, `arap.PROXY_EXPONENT`).
Every continuation here factors its metric with CHOLMOD: no 'CHOLMOD could not factor' note
(with s^-4 weights they passed 1e20 and SuperLU's answer decided the outcome).
The continuation start (`ARAPSolver.continuation_start`: the slit layout of the line,
moved towards the ARAP map, carried onto the other rows by a flip-free penalty continuation
of the symmetric Dirichlet energy) replaces the folded map, so the stored layout has no
flipped and no crushed triangle (`verify.crushed_triangles`), the rows hold and the island
is `ok`.

Bounds: rows 1e-9 of the UV diameter (`constrained.CONSISTENCY_TOL`, the solver's own
acceptance; measured 2e-15). SD: at most SD_FACTOR times the free ARAP map's symmetric
Dirichlet mean on the same mesh. A hard line costs distortion that has no a-priori bound,
but a layout with slivers is far above any such factor (the crushed layouts measured before:
SD means 1.3e7 on camelhead, 1.9e3 on face-50k), while the flip-free results measured are
1.08x (lion, 1.80 / 1.66) and 0.97x (camelhead, 1.89 / 1.94; 1.18x and 2.0x before the
continuation's metric was rebuilt every iteration on the rows): 3 separates the two by
orders of magnitude with room for rounding and ordering effects.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.constraints.verify import check_island, crushed_triangles
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.metrics import distortion

from meshgen import real_mesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tools"))
import arap_bench  # noqa: E402

SD_FACTOR = 3.0


def _lion():
    V, F = real_mesh("lion.off")
    return V, F, arap_bench.constraint_set(V, F)


def _camelhead_demo_line():
    from demo_constraints import demo_constraints, read_demo_mesh
    V, F = read_demo_mesh()
    return V, F, demo_constraints(V, F)[:1]


def _camelhead_chain_circle_rectangle():
    from demo_constraints import demo_constraints, read_demo_mesh
    from straighten import interior_chain
    from constrained_unwrap.constraints.model import Constraint
    V, F = read_demo_mesh()
    line = Constraint("line", "line", vertices=interior_chain(V, F))
    return V, F, [line] + demo_constraints(V, F)[1:]


@pytest.mark.parametrize("case", [_lion, _camelhead_demo_line], ids=["lion", "camelhead-33"])
def test_crushed_line_ends_flip_free_on_its_rows_and_ok(case):
    _assert_flip_free_on_rows_and_ok(*case())


def _assert_flip_free_on_rows_and_ok(V, F, cons):
    UV_free, _ = solve_island("ARAP", V, F)
    UV, info = solve_island("ARAP", V, F, constraints=cons)
    m = distortion(V, F, UV)
    assert m["flipped"] == 0 and info.flipped == 0
    assert crushed_triangles(V, F, UV) == 0
    diam = float(np.abs(UV - UV.mean(axis=0)).max())
    for r in info.residuals:
        assert r.satisfied and abs(r.residual) <= 1e-9 * diam, (r.name, r.residual)
    assert any("carried onto the constraints without flips" in w for w in info.warnings)
    assert not any("CHOLMOD could not factor" in w for w in info.warnings), info.warnings
    sd_free = distortion(V, F, UV_free)["symmetric_dirichlet_mean"]
    assert m["symmetric_dirichlet_mean"] <= SD_FACTOR * sd_free, (
        m["symmetric_dirichlet_mean"], sd_free)
    check = check_island(V, F, UV[F.ravel()].astype(np.float32), F.ravel(), cons)
    assert check.status == "ok", check.problems


@pytest.mark.slow
def test_the_whole_chain_with_a_circle_and_a_rectangle_ends_flip_free_and_ok():
    """camelhead's 98-edge chain with the demo's circle and rectangle: the continuation
    reaches the rows flip-free on numpy 1.26 and 2.5 (with the s^-4 metric it stalled on
    2.5, misfit about 1e-2 of the diameter after its 50 steps, 240 flips, the matrix refused
    by CHOLMOD), so the island is ok like the single-line cases."""
    _assert_flip_free_on_rows_and_ok(*_camelhead_chain_circle_rectangle())


def _prevention_start(V, F, cons):
    """An ARAPSolver on (V, F, cons) after its 10 local-global iterations, the layout and
    rotations overlap prevention starts from (as `ARAPSolver.solve` runs them)."""
    from constrained_unwrap.constraints.compile import compile_island
    from constrained_unwrap.solvers.arap import ARAPSolver
    from test_overlap_rounds import iterated
    return iterated(ARAPSolver(V, F, rows=compile_island(V, F, cons)))


def test_prevention_in_blocks_is_the_single_run_until_it_stalls():
    """Blocks of WATCH_ROUNDS rounds continue one another: with the stop rule off and one
    preconditioner (refresh=False), the 30 rounds in blocks give the single call's layout
    and weights (the same CG iterates on the same preconditioner; only the edge weights are
    summed anew per block, rounding 1e-16, amplified by at most the CG tolerance 1e-5
    relative to the layout's size)."""
    from constrained_unwrap.solvers import arap_core
    from constrained_unwrap.solvers.arap import WATCH_ROUNDS
    V, F, cons = _lion()
    solver, z, r = _prevention_start(V, F, cons)
    weight0 = solver.weight.copy()
    frozen = solver._frozen()
    settings = arap_core.OverlapSettings(rounds=30, cg_tolerance=1e-5, round_cg=0)
    one = arap_core.prevent_overlaps(solver.core, z, r, weight0, frozen, settings)
    solver._compression_note = lambda z, faces: ""          # never stalls
    z_blocks, rounds, _ = solver._watched_rounds(z, r, frozen, settings, None,
                                                  refresh=False)
    assert rounds == one.rounds == 30 and not solver.stalled
    assert len(solver.flip_counts) == 30 // WATCH_ROUNDS + 1
    size = float(np.abs(one.z - one.z.mean()).max())
    assert np.abs(z_blocks - one.z).max() <= 1e-5 * size
    assert np.array_equal(solver.weight, one.weight)


def test_prevention_stops_when_flips_next_to_a_crushed_line_stop_halving():
    """Lion with the bench set: flips after rounds 0, 3, 6, 9 measured 466, 101, 25, 22 next
    to the line crushed to < 25 % (`_compression_note`): the block 6-9 does not halve the
    count, so prevention stops after 9 rounds. The solve itself tries the continuation
    start first on such flips (`arap.CONTINUATION_FIRST`): no round runs and it ends ok
    from that start (the first test). A free island never takes the watched path."""
    from constrained_unwrap.solvers.arap import WATCH_ROUNDS
    V, F, cons = _lion()
    solver, z, r = _prevention_start(V, F, cons)
    _, rounds, _ = solver.prevent_overlaps(z, r)
    counts = solver.flip_counts
    assert solver.stalled and rounds < 30 and rounds % WATCH_ROUNDS == 0
    assert 2 * counts[-1] > counts[-2] > 0 and all(
        2 * b <= a for a, b in zip(counts[:-2], counts[1:-1]))
    _, info = solve_island("ARAP", V, F, constraints=cons)
    assert info.reweight_rounds == 0 and "overlap prevention" not in info.timings
    assert any(w.startswith("the ARAP map has") for w in info.warnings), info.warnings
    from constrained_unwrap.solvers.arap import ARAPSolver
    free = ARAPSolver(V, F)
    UV, free_info = free.solve()
    assert not free.stalled and free.flip_counts == [] and free_info.flipped == 0


def test_refreshed_preconditioner_takes_fewer_steps_to_the_same_tolerance():
    """The preconditioner refactored for the weights each block starts from: every round is
    still solved to the relative residual 1e-5, so the flips after the same rounds agree
    with the exact rounds' (solved to 1e-9) up to the faces that tolerance leaves
    undecided (lion + bench set, measured: 24 refreshed, 24 exact, 22 with the stale
    factor after 9 rounds; a face within 1e-5 of the layout's size of det = 0 can go
    either way, 2 of the 24 here), in fewer conjugate-gradient steps (a block multiplies
    the stiffened weights by up to 8, the stale factor's spectrum drifts with them:
    measured 45 against 84 steps)."""
    from constrained_unwrap.solvers import arap_core
    V, F, cons = _lion()
    counts, steps = {}, {}
    for refresh in (False, True):
        solver, z, r = _prevention_start(V, F, cons)
        settings = arap_core.OverlapSettings(rounds=30, cg_tolerance=1e-5, round_cg=0)
        _, rounds, steps[refresh] = solver._watched_rounds(z, r, solver._frozen(), settings,
                                                           None, refresh=refresh)
        counts[refresh] = solver.flip_counts
    solver, z, r = _prevention_start(V, F, cons)
    exact = arap_core.OverlapSettings(rounds=rounds, cg_tolerance=1e-9, round_cg=0)
    _, _, _ = solver._watched_rounds(z, r, solver._frozen(), exact, None)
    assert len(counts[True]) == len(solver.flip_counts)
    assert abs(counts[True][-1] - solver.flip_counts[-1]) <= 2
    assert steps[True] < steps[False]


def test_resumed_prevention_keeps_the_fewest_flips():
    """When no flip-free start applies, the rounds the stop rule skipped run on
    (`ARAPSolver.resume_prevention`) and the block with the fewest flips is kept: its
    layout has exactly that many flips, no more than at the stop, and the rounds reach the
    bound unless the flips are gone (lion + bench set, stopped after 9 rounds)."""
    V, F, cons = _lion()
    solver, z, r = _prevention_start(V, F, cons)
    z_stop, rounds, _ = solver.prevent_overlaps(z, r)
    assert solver.stalled
    stop = len(solver.flip_counts) - 1
    z_best, total, _ = solver.resume_prevention()
    after = solver.flip_counts[stop:]
    assert int(solver.flipped(z_best).sum()) == min(after) <= after[0]
    assert total == 30 or min(after) == 0
    assert total > rounds and solver.resumed and not solver.stalled
