"""ARAP's collapse check without the rows-free solve (`ARAPSolver.collapse_reference`).

The check refuses a hard constraint whose UV size fell below COLLAPSE_TOL (1e-6) of its size
in the layout without the rows. That layout costs one more factorization of L, so it is
solved only when some hard constraint's UV size is below COLLAPSE_GATE (1e-2) of its 3D
size: above it a collapse would need the rows-free layout to be 1e4 times the 3D size.
"""
import numpy as np
import pytest

from constrained_unwrap.constraints.compile import compile_island
from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers.arap import ARAPSolver
from constrained_unwrap.solvers.constrained import ConstrainedQuadratic
from constrained_unwrap.solvers.errors import ConstraintError
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import real_mesh


def _lion_case():
    V, F = real_mesh("lion.off")
    loop = MeshGeometry(V, F).boundary_loops[0]
    cuts = np.linspace(0, int(0.8 * len(loop)), 5).astype(int)
    kept, line = loop[cuts[0]:cuts[1] + 1], loop[cuts[2]:cuts[3] + 1]
    return V, F, [C("keep_shape", "K", vertices=kept), C("line", "S", vertices=line)]


def test_constrained_arap_solves_no_rows_free_layout(monkeypatch):
    V, F, cons = _lion_case()
    calls = []
    plain = ConstrainedQuadratic.unconstrained

    def counted(self, *args, **kwargs):
        calls.append(1)
        return plain(self, *args, **kwargs)
    monkeypatch.setattr(ConstrainedQuadratic, "unconstrained", counted)
    UV, info = solve_island("ARAP", V, F, constraints=cons, refine=False)
    assert calls == []
    assert all(r.satisfied and abs(r.residual) <= 1e-6 for r in info.residuals)


def test_a_collapsed_constraint_is_still_refused():
    V, F, cons = _lion_case()
    solver = ARAPSolver(V, F, rows=compile_island(V, F, cons))
    r = solver.initial_rotations()
    z = solver.global_phase(r)
    assert solver.collapse_reference(z, r) is z
    solver.check_rows(z, z)
    # the kept part shrunk to 1e-9 of its size about its centroid: its similarity rows
    # still hold (they are homogeneous in the part's own vertices), the line's are untouched
    vs = np.asarray(solver.reduction.support["K"])
    zc = z.copy()
    zc[vs] = zc[vs].mean() + 1e-9 * (zc[vs] - zc[vs].mean())
    ref = solver.collapse_reference(zc, r)
    assert ref is not zc
    free = solver._system.unconstrained(solver.divergence(r), solver.zc)
    assert np.abs(ref - free).max() <= 1e-12 * np.abs(free).max()
    with pytest.raises(ConstraintError) as err:
        solver.check_rows(zc, ref)
    assert "'K'" in str(err.value)
