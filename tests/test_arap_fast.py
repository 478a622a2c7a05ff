"""The free ARAP path's cheaper arithmetic (solvers/arap_core.py, refine.py, rotation_field.py)
computes the same quantities as the plain formulas: each rewrite is checked against the
formula it replaces, to rounding."""
import numpy as np
import pytest

from constrained_unwrap.solvers.arap import ARAPSolver
from constrained_unwrap.solvers.arap_core import _assembled, _block_gather

from meshgen import real_mesh

# rounding of sums of a few dozen float64 terms, relative to the largest entry
ROUNDING = 1e-12


@pytest.fixture(scope="module")
def lion():
    V, F = real_mesh("lion.off")
    return ARAPSolver(V, F)


def test_assembled_blocks_equal_the_sliced_weighted_laplacian(lion):
    """Overlap prevention keeps L_w[free][:, free] and L_w[free][:, held] assembled with a
    fixed pattern (`_block_gather`) and refills their values from the edge weights each
    round: they must equal the slices of the assembled Laplacian for any face weights."""
    core = lion.core
    rng = np.random.default_rng(3)
    n = core.n
    held = np.sort(rng.choice(n, size=40, replace=False))
    free = np.setdiff1d(np.arange(n), held)
    weight = rng.uniform(0.5, 64.0, size=core.m)
    L = core.laplacian(weight).tocsr()
    ew = core.edge_weights(weight)
    scale = np.abs(L.data).max()
    for rows, cols in ((free, free), (free, held)):
        block = _assembled(_block_gather(core.geom.edges, rows, cols, n), ew)
        assert abs(block - L[rows][:, cols]).max() <= ROUNDING * scale
