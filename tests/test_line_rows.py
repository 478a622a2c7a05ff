"""The joint direction choice of `solvers/line_rows.py` against the search it replaced.

The old search (until the joint descent) chose each free line group's direction alone: a
grid of 24 directions over [0, pi), then 40 golden-section steps around the best grid
point (to ~2e-9 rad), one group after the other, twice. Here it is rebuilt on the same
reduced problem (`LineRows.evaluate`), captured from real constrained LSCM solves with 1, 2
and 20 free lines, and the joint choice must reach the same energy rise or a lower one.

Tolerance. Both energies are evaluated by the same code at two sets of directions; at a
common minimum they differ by rounding of r^T S^+ r, a few eps times the condition of the
K x K system (K <= 180 here), far below 1e-9 of the energy rise; the golden section's own
error, F'' (2e-9)^2 / 2, is below 1e-17 of it. 1e-9 of the rise is therefore the bound.
"""
import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers import line_rows

from meshgen import grid

REL_TOL = 1e-9


def _curved_grid(nx, ny):
    """grid(nx, ny) bent into z = 0.3 sin(x) + 0.2 y^2 over [0,3] x [0,2] (not
    developable) and its (ny+1, nx+1) vertex index table."""
    V, F = grid(nx, ny)
    x, y = 3 * V[:, 0], 2 * V[:, 1]
    V = np.column_stack([x, y, 0.3 * np.sin(x) + 0.2 * y ** 2])
    return V, F, np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)


def _old_search(rows, groups, fixed):
    """Per group: grid of 24 over [0, pi), golden section around the best; twice."""
    psi = {**fixed, **{g: 0.0 for g in groups}}
    phi = (np.sqrt(5) - 1) / 2
    for _ in range(2 if len(groups) > 1 else 1):
        for g in groups:
            def rise(p, g=g):
                return rows.evaluate({**psi, g: p})[2]
            grid_ = np.linspace(0, np.pi, 25)[:-1]
            best = grid_[int(np.argmin([rise(p) for p in grid_]))]
            lo, hi = best - np.pi / 24, best + np.pi / 24
            for _ in range(40):
                x1, x2 = hi - phi * (hi - lo), lo + phi * (hi - lo)
                if rise(x1) < rise(x2):
                    hi = x2
                else:
                    lo = x1
            psi[g] = (lo + hi) / 2
    return psi


def _captured(monkeypatch, V, F, cons):
    """Every `best_directions` call of one constrained LSCM solve (plain and reweighted):
    (rows, groups, fixed, active rows, the directions chosen)."""
    calls = []
    original = line_rows.LineRows.best_directions

    def spy(self, groups, fixed=None):
        psi = original(self, groups, fixed)
        calls.append((self, sorted(groups), dict(fixed or {}), self.active.copy(), psi))
        return psi
    monkeypatch.setattr(line_rows.LineRows, "best_directions", spy)
    solve_island("LSCM", V, F, constraints=cons)
    return calls


def _cases():
    V, F, idx = _curved_grid(10, 8)
    one = [C("line", "A", vertices=idx[4, 1:10])]
    two = one + [C("line", "B", vertices=idx[1:8, 3])]
    twenty = [C("line", f"L{i}", vertices=p) for i, p in
              enumerate([idx[r, :] for r in range(idx.shape[0])] +
                        [idx[:, c] for c in range(idx.shape[1])])]
    return {"1 line": (V, F, one), "2 lines": (V, F, two), "20 lines": (V, F, twenty)}


@pytest.mark.parametrize("case", ["1 line", "2 lines",
                                  pytest.param("20 lines", marks=pytest.mark.slow)])
def test_joint_directions_are_as_good_as_the_old_search(monkeypatch, case):
    V, F, cons = _cases()[case]
    calls = _captured(monkeypatch, V, F, cons)
    assert calls, "no free line directions were chosen"
    n_groups = {len(groups) for _, groups, _, _, _ in calls}
    assert n_groups == {int(case.split()[0])}, n_groups
    for rows, groups, fixed, active, psi in calls:
        rows.active = active
        new = rows.evaluate(psi)[2]
        old = rows.evaluate(_old_search(rows, groups, fixed))[2]
        assert new <= old + REL_TOL * abs(old), (case, new, old)


def test_polished_directions_are_stationary(monkeypatch):
    """After the descent the exact gradient is at the stationarity bound
    (`line_rows.GRADIENT_TOL` of the energy scale per radian) on every captured call: the
    Newton polish resolves the directions where BFGS's line search stopped on rounding
    (gradient ~1e-7 of the scale, directions to ~1e-8 rad)."""
    V, F, cons = _cases()["2 lines"]
    for rows, groups, fixed, active, psi in _captured(monkeypatch, V, F, cons):
        rows.active = active
        F0, grad = rows.gradient(psi, groups)
        start = rows.evaluate({**fixed, **rows.start(groups)})[2]
        scale = max(abs(start), 1e-300)
        assert np.abs(grad).max() <= 10 * line_rows.GRADIENT_TOL * scale, (grad, scale)
