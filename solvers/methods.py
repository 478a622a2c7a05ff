"""Registry of the unwrap methods that are implemented, and one entry point to run them.

Operators list exactly ``METHODS`` in their enum, so a method appears in the UI only once it
exists here. Every method takes one island as arrays and its compiled constraints
(`rows.IslandRows`, from `constraints.compile`); `solve.solve_island` is the entry point
that takes high-level constraints.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .info import SolveInfo  # noqa: F401  (re-exported: callers import it from here)


@dataclass(frozen=True)
class MethodInfo:
    identifier: str
    label: str
    description: str
    function: Callable
    keeps_lengths: bool = False     # honours mode exact (3D lengths times `scale`)


def _lscm(V, F, b, bc, rows=None, **options):
    from .lscm import lscm
    return lscm(V, F, b=b, bc=bc, rows=rows, **options)


def _arap(V, F, b, bc, rows=None, **options):
    from .arap import arap
    return arap(V, F, b=b, bc=bc, rows=rows, **options)


def _abf(V, F, b, bc, rows=None, **options):
    from .linabf import linabf
    return linabf(V, F, b=b, bc=bc, rows=rows, **options)


# The first entry is the default of the operator and the batch command.
METHODS: dict[str, MethodInfo] = {
    "ARAP": MethodInfo("ARAP", "Isometric (ARAP)",
                       "As-rigid-as-possible with constraints, rotation-field start, overlap "
                       "prevention and a flip-free distortion refinement (paper ch. 6)", _arap,
                       keeps_lengths=True),
    "LSCM": MethodInfo("LSCM", "Conformal (LSCM)",
                       "Least-squares conformal map with free boundary (paper ch. 4.1)", _lscm),
    "ABF": MethodInfo("ABF", "Angle based (LinABF)",
                      "Linearised angle-based flattening with angle constraints, positions by "
                      "an LSCM rebuild; lengths along chains are not controlled (paper ch. 5)",
                      _abf),
}


# Extents (largest side of the bounding box) within which the solvers run on the coordinates
# as given: lengths to the fourth power (squared areas, in the distortion energies) stay
# within 1e-77 .. 1e77, and the stiffest soft weight squared (1e24) on top within float64.
# Every real mesh (nanometres to light years) lies inside.
SAFE_EXTENT = (2.0 ** -64, 2.0 ** 64)


def normalising_scale(V: np.ndarray) -> float:
    """A power of two s that brings the island's extent into [0.5, 1), or 1 inside
    `SAFE_EXTENT`.

    Every method is covariant under scaling (ch. 4.1, 5, 6: LSCM and LinABF are conformal,
    ARAP's rotations and the constraint targets scale with the lengths), so solving
    ``s * V`` and dividing the UVs by s is the same layout; a power of two makes both
    multiplications exact. Beyond `SAFE_EXTENT` the squares of 1e150 coordinates overflow
    (and those of 1e-200 underflow to zero areas), so such islands are solved scaled.

    Parameters
    ----------
    V : (n,3) float64, finite

    Returns
    -------
    float : s, 1.0 for an extent inside `SAFE_EXTENT` (or a zero extent, which the mesh
        checks report)
    """
    # a quarter first: max - min of coordinates near +-1.8e308 would overflow; np.ptp and
    # np.max's own reductions, called directly (their wrappers cost a small island 7 us)
    Q = 0.25 * V
    extent = float(np.maximum.reduce(np.maximum.reduce(Q, 0) - np.minimum.reduce(Q, 0))) \
        if len(V) else 0.0
    if extent == 0.0 or SAFE_EXTENT[0] <= 4.0 * extent <= SAFE_EXTENT[1]:
        return 1.0
    return float(np.ldexp(1.0, -(int(np.frexp(extent)[1]) + 2)))
