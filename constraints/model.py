"""The constraint model: what artists mark (high level) and what solvers enforce (low level).

High level (paper ch. 3, DESIGN.md table), one `Constraint` per marked feature:

| type         | members                              | parameters                              |
|--------------|--------------------------------------|-----------------------------------------|
| line         | an open chain of edges               | direction FREE / U / V / ANGLE (+angle) |
| circle       | a closed loop of edges               |                                         |
| keep_shape   | a chain, open or closed              |                                         |
| keep_region  | a set of faces                       |                                         |
| angle        | two *line* constraints (by name)     | degrees (0 parallel, 90 perpendicular)  |
| rectangle    | four chains: bottom, right, top, left| axis_aligned                            |
| pin          | one vertex                           | uv                                      |

Every constraint has a name, `enabled`, `mode` ("similar": shape up to scale, the default;
"exact": lengths kept, times `scale`, honoured by ARAP and reported as unsupported by
conformal methods) and
`hard` (else soft, with `weight`).

Low level (what `reduce` produces, in island-vertex indices):

- `EdgeRelation`: z_l - z_k = scale * exp(i*angle) * (z_j - z_i)  ("edge (k,l) equals edge
  (i,j) rotated by angle and scaled by scale"), complex-linear in z = u + iv;
- `SimilarTriangle`: triangle `face` maps onto `target` (3 flat corner positions) by a
  similarity (conformal methods) or a rotation (ARAP, mode exact);
- `FixedVertex`: z_v = uv.

Indices: at the *mesh* level (bridge, batch) chains hold mesh vertex indices and regions mesh
polygon indices; `constraints.chains` turns them into ordered island-vertex paths per island.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..solvers.rows import EdgeRelation, FixedVertex, SimilarTriangle  # noqa: F401

TYPES = ("line", "circle", "keep_shape", "keep_region", "angle", "rectangle", "pin")
CHAIN_TYPES = ("line", "circle", "keep_shape")
MODES = ("similar", "exact")
DIRECTIONS = ("FREE", "U", "V", "ANGLE")
RECTANGLE_SIDES = ("bottom", "right", "top", "left")


@dataclass
class Constraint:
    """One high-level constraint as the user marked it.

    type : one of TYPES
    name : unique within a mesh; used in every message and report
    edges : (k,2) int mesh-vertex pairs, the marked edges of a chain (line, circle,
        keep_shape) in any order (Blender storage), or empty when `vertices` is given
    vertices : (k,) int an ordered chain of mesh vertices (batch JSON); for a closed loop
        the first vertex is not repeated
    faces : (k,) int mesh polygon indices (keep_region)
    sides : four (k_i,) int ordered vertex chains, bottom, right, top, left (rectangle);
        each starts at the previous one's last vertex. Or (ch. 8.4) four lists of such
        chains, each counter-clockwise along the boundary, the sides not necessarily
        meeting (`constraints.rectangle.is_multi_chain`); the boundary between them is free
    a, b : names of the two line constraints related by an angle constraint
    degrees : the angle from line a to line b, counter-clockwise, in degrees
    direction : a line's direction: FREE (solver chooses), U (horizontal), V (vertical),
        ANGLE (`direction_degrees` from the U axis)
    axis_aligned : a rectangle's sides along U and V
    vertex, uv : a pin
    scale : mode exact: lengths are the 3D lengths times this factor (ARAP, ch. 6.2.2)
    size : rectangle (width, height) in 3D units, or () for the means of opposite sides
        (ch. 8.4)
    """
    type: str
    name: str
    enabled: bool = True
    mode: str = "similar"
    hard: bool = True
    weight: float = 1.0
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))
    vertices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    faces: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    sides: list = field(default_factory=list)
    a: str = ""
    b: str = ""
    degrees: float = 90.0
    direction: str = "FREE"
    direction_degrees: float = 0.0
    axis_aligned: bool = False
    vertex: int = -1
    uv: tuple = (0.0, 0.0)
    scale: float = 1.0
    size: tuple = ()


@dataclass
class Residual:
    """How well one high-level constraint holds on a result, normalised by its size.

    line: max distance to the fitted line / chain length; circle: max |r - r_mean| / r_mean;
    angle: |error| in degrees; keep_shape: Procrustes residual / size; keep_region: max
    per-triangle deviation from a similarity; rectangle: the worst of its sides and corners.
    """
    name: str
    type: str
    residual: float
    satisfied: bool
    note: str = ""
