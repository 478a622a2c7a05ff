"""B-spline surface fitting (paper ch. 8.4): basis, least squares, thin plate, grid choice,
parameter correction, bad input, and the whole patch fit on a trimmed patch.

Bounds: basis values against scipy's BSpline are rounding (1e-14 measured; 1e-12 allowed);
an exact surface is recovered up to the fit's 1e-12 relative Tikhonov share (3.5e-11
measured; 1e-8 allowed).
"""
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import BSpline

from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.solvers.bspline import (BSplineSurface, SurfaceFitError, basis_matrix,
                                                clamped_knots, fit_surface, least_squares,
                                                thin_plate)
from constrained_unwrap.surface import fit_patch, triangle_area

sys.path.insert(0, str(Path(__file__).parent))
from meshgen import trimmed_patch  # noqa: E402


def _random_surface(seed=0, grid=(6, 5), degree=3):
    rng = np.random.default_rng(seed)
    nu, nv = grid
    P = rng.normal(size=(nu, nv, 3)) * 0.2
    P[..., 0] += np.linspace(0, 3, nu)[:, None]
    P[..., 1] += np.linspace(0, 2, nv)[None, :]
    return BSplineSurface(P, clamped_knots(nu, degree), clamped_knots(nv, degree), degree)


@pytest.mark.parametrize("degree", [1, 2, 3, 4])
def test_basis_and_derivatives_match_scipy(degree):
    knots = clamped_knots(7, degree)
    x = np.r_[0.0, 1.0, np.random.default_rng(degree).uniform(0, 1, 40), knots[degree + 1]]
    for d in range(min(2, degree) + 1):
        B = basis_matrix(x, knots, degree, d).toarray()
        ref = np.column_stack([BSpline(knots, np.eye(7)[i], degree).derivative(d)(x) if d
                               else BSpline(knots, np.eye(7)[i], degree)(x) for i in range(7)])
        assert np.abs(B - ref).max() <= 1e-12
    assert np.allclose(basis_matrix(x, knots, degree).sum(axis=1), 1.0, atol=1e-14)


def test_an_exact_surface_is_recovered():
    S = _random_surface()
    st = np.random.default_rng(1).uniform(0, 1, (400, 2))
    X = S.evaluate(st[:, 0], st[:, 1])
    f = fit_surface(X, st * [3, 2], (3, 2), grid=(6, 5), smoothing=0.0)
    assert np.abs(f.surface.control - S.control).max() <= 1e-8
    assert f.max <= 1e-8 * f.diagonal and f.status == "ok"


def test_thin_plate_energy_of_a_parabola():
    """S = (s, t, s^2 + s t) on [0,1]^2: S_ss = 2, S_st = 1, S_tt = 0, energy 4 + 2 = 6 (exact:
    the surface lies in the bicubic space and the Gram matrices are exact quadratures)."""
    g = np.linspace(0, 1, 15)
    s, t = (a.ravel() for a in np.meshgrid(g, g))
    X = np.column_stack([s, t, s * s + s * t])
    surf = least_squares(X, np.column_stack([s, t]), (5, 5), 3, 0.0)
    E = thin_plate(surf.knots_u, surf.knots_v, 3)
    P = surf.control.reshape(-1, 3)
    assert abs(np.einsum("ic,ij,jc->", P, E.toarray(), P) - 6.0) <= 1e-9


def test_automatic_grid_reaches_the_tolerance():
    S = _random_surface()
    st = np.random.default_rng(2).uniform(0, 1, (600, 2))
    X = S.evaluate(st[:, 0], st[:, 1])
    f = fit_surface(X, st * [3, 2], (3, 2), tolerance=1e-3)
    assert f.status == "ok" and f.max <= 1e-3 * f.diagonal
    assert min(f.surface.grid) >= 4


def test_parameter_correction_never_raises_the_rms():
    """Foot points lower every residual and the refit the sum of squares (the previous
    surface is a candidate), so without smoothing the RMS cannot grow from round to round."""
    S = _random_surface()
    rng = np.random.default_rng(3)
    st = rng.uniform(0, 1, (400, 2))
    X = S.evaluate(st[:, 0], st[:, 1])
    noisy = np.clip(st + rng.normal(scale=0.01, size=st.shape), 0, 1)
    f = fit_surface(X, noisy * [3, 2], (3, 2), grid=(6, 5), smoothing=0.0, corrections=4)
    rms = [r[0] for r in f.rounds]
    assert len(rms) == 5
    assert all(b <= a * (1 + 1e-9) for a, b in zip(rms, rms[1:]))
    assert rms[-1] <= rms[0] / 3


def test_bad_input_is_named():
    S = _random_surface()
    st = np.random.default_rng(4).uniform(0, 1, (50, 2))
    X = S.evaluate(st[:, 0], st[:, 1])
    uv = st * [3, 2]
    for kwargs, message in [
            (dict(degree=0), "degree must be an integer >= 1"),
            (dict(grid=(3, 8)), "degree 3 needs at least 4 control points"),
            (dict(grid=(60, 5)), "larger than the data supports: at most 50 in U, 50 in V"),
            (dict(grid=(10, 10)), "and 50 control points in all"),
            (dict(smoothing=-1.0), "smoothing must be a finite number >= 0")]:
        with pytest.raises(SurfaceFitError, match=re.escape(message)):
            fit_surface(X, uv, (3, 2), **kwargs)
    with pytest.raises(SurfaceFitError, match="outside the rectangle"):
        fit_surface(X, uv * 1.5, (3, 2))
    bad = X.copy()
    bad[0, 0] = np.nan
    with pytest.raises(SurfaceFitError, match="finite"):
        fit_surface(bad, uv, (3, 2))


def _true_height(P):
    return 0.3 * np.sin(P[:, 0]) + 0.2 * P[:, 1] ** 2


def test_patch_fit_recovers_the_surface_of_a_trimmed_patch():
    """The trimmed, notched patch of z = 0.3 sin x + 0.2 y^2: the labelled sides on the
    rectangle, the fit within its tolerance, the preview within the tolerance of the true
    surface (a height field: compared in z at the preview's x, y), its area within 1 % of the
    mesh's, and the trim loop the patch's boundary."""
    V, F, _, sides = trimmed_patch(24, 16)
    pf = fit_patch(V, F, C("rectangle", "R", sides=sides), tolerance=1e-3)
    f = pf.fit
    assert f.status == "ok" and f.max <= 1e-3 * f.diagonal
    assert np.abs(pf.preview[:, 2] - _true_height(pf.preview)).max() <= 1e-3 * f.diagonal
    assert abs(pf.trimmed_area / triangle_area(V, F) - 1) <= 0.01
    assert len(pf.trim) == len(np.unique(pf.trim)) and np.isfinite(pf.preview).all()
    W, H = pf.domain
    assert (pf.uv >= -1e-9).all() and (pf.uv <= [W + 1e-9, H + 1e-9]).all()


def test_a_hole_becomes_an_inner_trim_loop():
    """The hole's boundary is the inner trim loop (clockwise in parameter space, as the
    patch's faces leave it); the fit and the area as without the hole."""
    V, F, _, sides = trimmed_patch(24, 16, hole=0.1)
    pf = fit_patch(V, F, C("rectangle", "R", sides=sides), tolerance=1e-3)
    assert len(pf.holes) == 1 and pf.fit.status == "ok"
    st = pf.fit.st[pf.holes[0]]
    signed = 0.5 * np.sum(st[:, 0] * np.roll(st[:, 1], -1) - np.roll(st[:, 0], -1) * st[:, 1])
    assert signed < 0
    assert abs(pf.trimmed_area / triangle_area(V, F) - 1) <= 0.01


def test_a_folded_patch_reports_finite_deviation():
    V, F, _, sides = trimmed_patch(24, 16)
    rect = C("rectangle", "R", sides=sides)
    folded = V.copy()          # folded back over itself along x = 1.5, 0.05 above
    back = folded[:, 0] > 1.5
    folded[back, 0] = 3.0 - folded[back, 0]
    folded[back, 2] += 0.05 * np.minimum(1.0, 10 * (V[back, 0] - 1.5))
    pf = fit_patch(folded, F, rect, grid=(8, 6))
    assert np.isfinite(pf.fit.deviation).all() and np.isfinite(pf.preview).all()
    assert pf.fit.max > 0 and np.isfinite(pf.trimmed_area)
