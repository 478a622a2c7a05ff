"""Corner UVs of an .obj file (``vt`` lines and the ``v/vt`` face references).

``bridge.meshio.read_mesh`` reads the geometry only; the batch ``--enforce`` needs the layout
the file already has. Faces and corners come in the same order as ``read_mesh`` gives them
(every ``f`` line, every reference), so the result lines up with its ``corner_verts``.
"""
from __future__ import annotations

import os

import numpy as np

from ..solvers.errors import UnwrapError


def read_obj_corner_uv(path: str | os.PathLike) -> np.ndarray | None:
    """(L,2) float64 UV of every face corner, or None when no face references a ``vt``.

    Raises UnwrapError for a face that mixes corners with and without UVs, a reference to a
    ``vt`` that does not exist, or a bad ``vt`` line.
    """
    path = str(path)
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    vts: list[tuple[float, float]] = []
    refs: list[int] = []
    with_uv = without_uv = 0
    for lineno, raw in enumerate(text.splitlines(), start=1):
        tokens = raw.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        if tokens[0] == "vt":
            try:
                vts.append((float(tokens[1]), float(tokens[2]) if len(tokens) > 2 else 0.0))
            except (IndexError, ValueError):
                raise UnwrapError(f"{path}: line {lineno}: bad texture coordinate: "
                                  f"{raw!r}") from None
        elif tokens[0] == "f":
            for ref in tokens[1:]:
                parts = ref.split("/")
                if len(parts) < 2 or parts[1] == "":
                    without_uv += 1
                    refs.append(0)
                    continue
                try:
                    k = int(parts[1])
                except ValueError:
                    raise UnwrapError(f"{path}: line {lineno}: bad texture reference "
                                      f"{ref!r}") from None
                # negative references count back from the vt lines read so far
                k = k - 1 if k > 0 else len(vts) + k
                if not 0 <= k < len(vts):
                    raise UnwrapError(f"{path}: line {lineno}: face references texture "
                                      f"coordinate {parts[1]}, but {len(vts)} precede it")
                with_uv += 1
                refs.append(k)
    if with_uv == 0:
        return None
    if without_uv:
        raise UnwrapError(f"{path}: {without_uv} face corners have no texture coordinate "
                          f"(and {with_uv} have one): every corner needs a UV")
    return np.asarray(vts, dtype=np.float64)[np.asarray(refs, dtype=np.int64)]
