"""One free line group solved from one factorization (`lscm._rotated_solution`, ch. 4.2).

Turning a free group by psi is the problem at psi = 0 with the pins turned back by
e^{-i psi}; its minimiser is real-linear in the pins, so x(psi) = cos(psi) x1 + sin(psi) x2
and the energy is a quadratic form in (cos psi, sin psi), least at the smallest eigenvector
of a 2 x 2 matrix.

Tolerances. Every compared quantity is the energy (or layout) of a backward-stable solve of
a positive definite system: rounding leaves a relative error of a few eps times its
condition, measured 1e-13 to 1e-11 on these meshes, so 1e-10 bounds the agreement of the
quadratic-form prediction with a direct solve. The old path's directions come from a
quasi-Newton descent polished by Newton steps to a gradient of 1e-11 of the energy scale
(`line_rows.GRADIENT_TOL`): its energy then exceeds the exact minimum by O(gradient^2),
far below the 1e-8 relative bound of the brief; the exact minimum can only be lower, so
new <= old (1 + 1e-10) and |new - old| <= 1e-8 old.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.constraints.model import Constraint
from constrained_unwrap.solve import solve_island
from constrained_unwrap.solvers import lscm as lscm_module
from constrained_unwrap.solvers.constrained import ConstrainedQuadratic
from constrained_unwrap.solvers.lscm import _rotated_solution, conformal_energy_matrix
from constrained_unwrap.solvers.mesh import MeshGeometry

from meshgen import Walker, grid, real_mesh

AGREE = 1e-10
OLD_PATH = 1e-8


def _curved_grid(nx, ny):
    V, F = grid(nx, ny)
    x, y = 3 * V[:, 0], 2 * V[:, 1]
    V = np.column_stack([x, y, 0.3 * np.sin(x) + 0.2 * y ** 2])
    return V, F, np.arange((nx + 1) * (ny + 1)).reshape(ny + 1, nx + 1)


def _line_columns(path, psi, n):
    """(n, len(path)-1) the rows Im(e^{-i psi}(z_j - z_0)) = 0 as columns of W."""
    W = np.zeros((n, len(path) - 1), dtype=np.complex128)
    q = 1j * np.exp(1j * psi) / np.sqrt(2)
    for k, v in enumerate(path[1:]):
        W[v, k], W[path[0], k] = q, -q
    return W


def _energy(H, z):
    return float(np.real(np.vdot(z, H @ z)))


def test_energy_is_the_quadratic_form_and_its_minimum_is_global():
    """On a curved 31 x 25 grid with one diagonal line and two pins: the energy of the
    substituted solve at each of 24 directions equals the 2 x 2 form's prediction to
    AGREE of the form's norm (x1, x2 carry the solves' relative rounding, so E does, in
    the scale of |E|: the energy itself is a cancellation of entries 600 times bigger
    here), and the chosen direction's energy is below every one of them."""
    V, F, idx = _curved_grid(30, 24)
    geom = MeshGeometry(V, F)
    H = conformal_energy_matrix(geom)
    path = np.array([idx[k, k + 2] for k in range(20)])
    pins, zc = np.array([idx[0, 0], idx[-1, -1]]), np.array([0.0, 3.0 + 2.5j])
    quad = ConstrainedQuadratic(H, pins, W=_line_columns(path, 0.0, len(V)),
                                sources=["L"] * (len(path) - 1))
    z, psi = _rotated_solution(quad, H, zc, 0)
    best = _energy(H, z)
    x1, x2 = quad.solve(zc=zc), quad.solve(zc=-1j * zc)
    E = np.array([[np.real(np.vdot(a, H @ b)) for b in (x1, x2)] for a in (x1, x2)])
    for t in np.linspace(0, np.pi, 24, endpoint=False):
        direct = ConstrainedQuadratic(H, pins, W=_line_columns(path, t, len(V)),
                                      sources=["L"] * (len(path) - 1)).solve(zc=zc)
        cs = np.array([np.cos(t), np.sin(t)])
        scale = np.linalg.norm(E, 2)
        assert abs(_energy(H, direct) - cs @ E @ cs) <= AGREE * scale
        assert best <= _energy(H, direct) + AGREE * scale
    # the rows hold turned by psi, the pins as given
    rows = _line_columns(path, psi[0], len(V))
    assert np.abs(np.real(rows.conj().T @ z)).max() <= AGREE * np.ptp(z.real)
    np.testing.assert_allclose(z[pins], zc, atol=1e-12)


def _solve_both(monkeypatch, V, F, cons):
    """(UV new path, UV Schur path) of plain constrained LSCM (no reweighting rounds)."""
    new, info = solve_island("LSCM", V, F, constraints=cons, reweight_iterations=0)
    monkeypatch.setattr(lscm_module, "ROTATED_MIN_WORK", np.inf)
    old, info_old = solve_island("LSCM", V, F, constraints=cons, reweight_iterations=0)
    monkeypatch.undo()
    for i in (info, info_old):
        assert all(r.satisfied for r in i.residuals)
    return new, old


@pytest.mark.parametrize("kept", [False, True])
def test_camelhead_line_energy_equals_the_schur_optimum(monkeypatch, kept):
    """Camelhead with one interior line (and a kept boundary part): the conformal energy at
    the directions chosen from one factorization is the Schur path's optimum to OLD_PATH,
    never above it by more than AGREE, and the layouts agree to 1e-7 of their extent (the
    directions agree to about sqrt(OLD_PATH))."""
    V, F = real_mesh("camelhead.off")
    w = Walker(V, F)
    cons = [Constraint("line", "spine", vertices=w.chord(18))]
    if kept:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
        from arap_bench import constraint_set
        cons = constraint_set(V, F)
    new, old = _solve_both(monkeypatch, V, F, cons)
    H = conformal_energy_matrix(MeshGeometry(V, F))
    zn, zo = new[:, 0] + 1j * new[:, 1], old[:, 0] + 1j * old[:, 1]
    en, eo = _energy(H, zn), _energy(H, zo)
    assert en <= eo * (1 + AGREE), (en, eo)
    assert abs(en - eo) <= OLD_PATH * eo, (en, eo)
    assert np.abs(new - old).max() <= 1e-7 * np.ptp(old), np.abs(new - old).max()


def test_several_free_groups_stay_on_the_schur_path(monkeypatch):
    """The rotation argument needs every row in one group: two free lines on the grid keep
    the joint descent (`line_rows`), and `_rotated_solution` is not called."""
    V, F, idx = _curved_grid(10, 8)
    cons = [Constraint("line", "A", vertices=idx[4, 1:10]),
            Constraint("line", "B", vertices=idx[1:8, 3])]
    called = []
    monkeypatch.setattr(lscm_module, "_rotated_solution",
                        lambda *a: called.append(1) or (_ for _ in ()).throw(AssertionError))
    UV, info = solve_island("LSCM", V, F, constraints=cons)
    assert not called and all(r.satisfied for r in info.residuals)


@pytest.mark.parametrize("case", ["camelhead line", "grid 20 lines"])
def test_rounds_on_the_plain_free_layout_change_only_the_factorizations(monkeypatch, case):
    """Reweighting rounds that take the plain solve's free layout as their reference
    (`lscm._needs_reweighted_free` false) give the layout of rounds that each solve their
    own, to 1e-9 of the extent (the free layout only feeds the checks and notes): on the
    substituted path (camelhead, one line) and on the Schur path (20 free lines, whose
    rounds must factor their own weights' H_ff)."""
    if case == "camelhead line":
        V, F = real_mesh("camelhead.off")
        cons = [Constraint("line", "spine", vertices=Walker(V, F).chord(18))]
    else:
        V, F, idx = _curved_grid(10, 8)
        cons = [Constraint("line", f"L{i}", vertices=p) for i, p in
                enumerate([idx[r, :] for r in range(idx.shape[0])] +
                          [idx[:, c] for c in range(idx.shape[1])])]
    UV, info = solve_island("LSCM", V, F, constraints=cons)
    monkeypatch.setattr(lscm_module, "_needs_reweighted_free", lambda problem: True)
    ref, info_ref = solve_island("LSCM", V, F, constraints=cons)
    assert info.reweight_rounds == info_ref.reweight_rounds >= 1
    assert np.abs(UV - ref).max() <= 1e-9 * np.ptp(ref)
