"""What a solver reports about one island (shared by every method)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SolveInfo:
    """What a solver reports about one island.

    method : name of the method that ran.
    time_s : wall time of the solve in seconds.
    pins : (k,) int64 island-vertex indices that were held fixed (chosen or user-given).
    warnings : human-readable notes for the report (never errors: those raise).
    timings : seconds per phase (for profiles in benchmarks and reports).
    residuals : one `constraints.model.Residual` per high-level constraint of the island,
        measured by the caller on the result (`solve.solve_island`; empty without
        constraints).
    flipped : number of triangles of the island whose UV signed area is <= 0 relative to
        the island's orientation (`metrics.flipped_triangles`); a warning names them when
        there are any (ARAP: reversed triangles, see `arap.ARAPInfo`).
    backend : the factorization backends that ran ('cholmod', 'superlu' or
        'cholmod+superlu': the KKT path and fallbacks are SuperLU; 'dense' for systems
        below `linalg.DENSE_BELOW` unknowns under the automatic choice; 'none'), filled by
        `linalg.records_backend`.
    reweight_rounds : reweighting rounds run after the plain solve (constrained LSCM:
        `lscm._reweighted`; ARAP: overlap prevention).
    """
    method: str
    time_s: float
    pins: np.ndarray
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    residuals: list = field(default_factory=list)
    flipped: int = 0
    backend: str = ""
    reweight_rounds: int = 0


def joined_backends(infos) -> str:
    """The factorization backends of several solves (`SolveInfo.backend` of each) as one
    name, in order of first use: 'cholmod', 'superlu', 'cholmod+superlu', 'dense+cholmod';
    '' for none."""
    names: list[str] = []
    for info in infos:
        for name in str(getattr(info, "backend", "") or "").split("+"):
            if name and name != "none" and name not in names:
                names.append(name)
    return "+".join(names)
