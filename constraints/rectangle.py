"""Rectangle constraints marked from one closed loop: the loop split into its four sides
(pure numpy; the mark operator calls it with the mesh's positions and UVs)."""
from __future__ import annotations

import numpy as np

from ..solvers.errors import ConstraintError

# A loop vertex is a rectangle corner candidate when the chain turns there by more than this.
_MIN_CORNER_TURN_DEGREES = 20.0


def split_rectangle(loop: np.ndarray, positions: np.ndarray, vertex_uv: np.ndarray,
                    name: str) -> list[np.ndarray]:
    """Split a closed vertex loop into four sides at its corners, labelled by UV position.

    Parameters
    ----------
    loop : (k,) int mesh vertices of a closed loop (first not repeated)
    positions : (nv,3) float64 vertex positions; corners are the four vertices where the loop
        turns most sharply in 3D
    vertex_uv : (nv,2) float64 current UV of every vertex (mean of its corners)
    name : the rectangle's name, for messages

    Returns
    -------
    four (k_i,) int paths bottom, right, top, left: counter-clockwise in UV, each starting at
    the previous one's last vertex; bottom is the side of lowest mean V.
    """
    loop = np.asarray(loop, dtype=np.int64)
    if len(loop) < 4:
        raise ConstraintError(f"rectangle '{name}' needs a loop of at least 4 edges")
    uv = vertex_uv[loop]
    signed = 0.5 * np.sum(uv[:, 0] * np.roll(uv[:, 1], -1) - np.roll(uv[:, 0], -1) * uv[:, 1])
    if signed < 0:                  # walk counter-clockwise in UV
        loop, uv = loop[::-1], uv[::-1]
    p = positions[loop]
    d_in = p - np.roll(p, 1, axis=0)
    d_out = np.roll(p, -1, axis=0) - p
    cos = np.einsum("ij,ij->i", d_in, d_out) / (
        np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1))
    turn = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    corners = np.sort(np.argsort(-turn, kind="stable")[:4])
    if turn[corners].min() < _MIN_CORNER_TURN_DEGREES:
        raise ConstraintError(
            f"rectangle '{name}': the selected loop has fewer than four corners (turns above "
            f"{_MIN_CORNER_TURN_DEGREES:g}°): select a loop with four corners or mark from "
            "four constraints")
    closed = np.concatenate([loop, loop])
    k = len(loop)
    sides = [closed[corners[s]: (corners[(s + 1) % 4] + (k if s == 3 else 0)) + 1]
             for s in range(4)]
    mean_v = [vertex_uv[side, 1].mean() for side in sides]
    first = int(np.argmin(mean_v))
    return sides[first:] + sides[:first]
