"""What the solvers receive: low-level rows and one compiled record per island (ch. 3, 4.2).

The constraint compiler (`constraints.compile`) turns an island's high-level constraints into
an `IslandRows`; the solvers read only this record and arrays. Rows are linear in the complex
UV z = u + iv of the island's vertices:

- `EdgeRelation`: z_l - z_k = scale e^{i angle} (z_j - z_i), complex-linear;
- `SimilarTriangle`: triangle `face` maps onto `target` by a similarity (the Cauchy-Riemann
  row sum_k z_k e_k = 0 of ch. 4.2);
- `FixedVertex`: z_v = uv;
- hard straight lines (`collinear`) as real rows Im(e^{-i psi}(z_v - z_0)) = 0 with psi
  chosen by the solver (ch. 4.2) or locked;
- direction locks (`locks`), angles between hard lines (`links`).

Every row carries the name of the constraint it came from, so errors name constraints.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Soft rows are penalties w mu |c z|^2: the rows have unit norm and mu is the mean diagonal
# of the energy's matrix, so weight 1 weighs a row like one vertex's share of the energy,
# whatever the mesh's size or units. The weight is capped because the penalty adds up to
# w mu to the diagonal and the solve loses accuracy with it: from about 1e7 hard rows solved
# next to a stiff soft row miss their 1e-9 consistency bound, while at 1e6 a soft row
# already misses by only ~1e-6 of its free misfit (README, "Measured choices"). Heavier
# weights are used as this one (reported); hard holds exactly.
MAX_SOFT_WEIGHT = 1e6


@dataclass(frozen=True)
class EdgeRelation:
    """z_l - z_k = scale * exp(1j*angle) * (z_j - z_i), island-vertex indices."""
    i: int
    j: int
    k: int
    l: int
    angle: float
    scale: float
    source: str            # name of the high-level constraint
    hard: bool = True
    weight: float = 1.0


@dataclass(frozen=True)
class SimilarTriangle:
    """Island triangle `face` maps onto `target` ((3,2) flat corners) by a similarity."""
    face: int
    target: np.ndarray
    source: str
    hard: bool = True
    weight: float = 1.0


@dataclass(frozen=True)
class FixedVertex:
    vertex: int
    uv: tuple
    source: str


@dataclass(frozen=True)
class IslandRows:
    """The compiled constraints of one island: rows plus the facts solvers need about the
    constraints the rows came from (by name), never the constraints themselves.

    relations : EdgeRelation rows; triangles : SimilarTriangle rows; fixed : FixedVertex pins
    flippable : indices into `relations` defined modulo pi (relations between undirected
        lines): the solver takes angle or angle + pi, whichever its layout is nearer
    locks : (name, i, j, theta) per direction lock: edge (i, j) along theta modulo pi
    collinear : (name, path (k,) int, theta or None) per hard line
    links : (name, line a, line b, radians) per hard angle between two hard lines
    targets : name -> (k,) complex flat target of a kept shape
    planarity : name -> distance from the best-fit plane / size (kept shapes and regions)
    names : every constraint name, in the island's order
    hard : name -> bool; weight : name -> soft weight as given
    support : name -> (k,) int the vertices it constrains (empty for angles and pins)
    ties : hard angle name -> (line a, line b): an angle is part of any contradiction or
        collapse of its lines (it set their directions)
    lock_paths : name -> (k,) int chain whose fitted direction is the lock's (a line, a
        rectangle's bottom)
    exact : names in mode exact (lengths kept times `scale`), pins and angles excluded
    scale : name -> the exact-mode length factor
    anchors : (name, i, j, length) per hard exact circle, kept shape or rectangle: edge (i, j)
        has this 3D target length (times `scale`) (ch. 6.2.2)
    labels : name -> "type 'name'" for messages
    notes : method family -> messages about what it does not honour ("conformal": exact
        lengths; "angles": lengths along chains; "isometric": exact mode on soft rows)
    warnings : messages for every method (planarity, weights capped)
    """
    relations: tuple = ()
    triangles: tuple = ()
    fixed: tuple = ()
    flippable: tuple = ()
    locks: tuple = ()
    collinear: tuple = ()
    links: tuple = ()
    targets: dict = field(default_factory=dict)
    planarity: dict = field(default_factory=dict)
    names: tuple = ()
    hard: dict = field(default_factory=dict)
    weight: dict = field(default_factory=dict)
    support: dict = field(default_factory=dict)
    ties: dict = field(default_factory=dict)
    lock_paths: dict = field(default_factory=dict)
    exact: frozenset = frozenset()
    scale: dict = field(default_factory=dict)
    anchors: tuple = ()
    labels: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)
    warnings: tuple = ()
