"""Gridify's line builder on arrays (constraints/presets.py: the breadth-first family
propagation one level at a time, paths cut at poles found as graph components, boundary
edges by integer keys) gives exactly the lines of the loop-by-loop version
(tests/gridify_reference.py): same names, directions and vertex order, same notes, same
errors, on halftunnel patches with poles and triangles, random selections of halftunnel's
quads (holes, pieces, lassos), the collapsed grid and a quad grid with holes."""
import numpy as np
import pytest

from constrained_unwrap.constraints.presets import grid_lines
from constrained_unwrap.solvers.errors import ConstraintError

from gridify_meshes import collapsed_grid, halftunnel_quads, ring_patch
from gridify_reference import reference_grid_lines


def quad_grid(n):
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    q = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    return np.full(len(q), 4), q.ravel()


def cases():
    _, fs, cv = halftunnel_quads()
    out = [(f"halftunnel {f}/{r}", fs, cv, ring_patch(fs, cv, f, r))
           for f, r in [(37, 5), (0, 5), (259, 5), (481, 5), (111, 3), (592, 3), (300, 12)]]
    out.append(("halftunnel all", fs, cv, np.ones(len(fs), bool)))
    for seed in range(4):
        keep = np.random.default_rng(seed).random(len(fs)) < 0.3 + 0.2 * seed
        out.append((f"halftunnel random {seed}", fs, cv, keep))
    _, polys = collapsed_grid()
    out.append(("collapsed grid", np.array([len(p) for p in polys]), np.concatenate(polys),
                np.ones(len(polys), bool)))
    gfs, gcv = quad_grid(40)
    out.append(("grid 40 with holes", gfs, gcv,
                np.random.default_rng(7).random(len(gfs)) < 0.9))
    return out


@pytest.mark.parametrize("name,fs,cv,mask", cases(), ids=lambda x: x if isinstance(x, str)
                         else "")
def test_lines_identical_to_the_loop_version(name, fs, cv, mask):
    uv = np.random.default_rng(len(name)).random((len(cv), 2))
    for corner_uv in (None, uv):
        got, notes = grid_lines(fs, cv, mask, corner_uv)
        want, want_notes = reference_grid_lines(fs, cv, mask, corner_uv)
        assert notes == want_notes
        assert [(c.name, c.direction) for c in got] == [(c.name, c.direction) for c in want]
        for a, b in zip(got, want):
            assert np.array_equal(a.vertices, b.vertices), a.name
        assert len(got) > 0


def test_no_quads_same_named_error():
    fs, cv = np.array([3, 3]), np.array([0, 1, 2, 1, 3, 2])
    with pytest.raises(ConstraintError, match="no quads") as new:
        grid_lines(fs, cv, np.ones(2, bool))
    with pytest.raises(ConstraintError) as old:
        reference_grid_lines(fs, cv, np.ones(2, bool))
    assert str(new.value) == str(old.value)
