"""IGES 5.3 export of a trimmed B-spline surface (paper ch. 8.4), written by our own code (no bpy).

Entities (IGES 5.3 specification, section 4):

- 128 rational B-spline surface: the fitted surface, clamped knots on [0, 1], unit weights
  (PROP3 = 1: polynomial);
- 126 rational B-spline curve, degree 1: the trim loop once in the surface's parameter space
  (z = 0) and once in model space (the loop's points on the surface);
- 142 curve on a parametric surface: ties both curves to the surface (preferred: the
  parameter-space curve);
- 144 trimmed surface: the surface cut by that outer boundary and one inner boundary (126,
  126, 142 again) per hole of the patch.

The file has the five fixed-format sections (Start, Global, Directory Entry, Parameter Data,
Terminate) of 80-column records.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

_PARAM_WIDTH = 64


def _real(x: float) -> str:
    """An IGES real: always a decimal point, 15 significant digits."""
    return f"{float(x):.15E}"


def _hollerith(text: str) -> str:
    return f"{len(text)}H{text}"


def _pack(tokens: list[str], width: int) -> list[str]:
    """Tokens joined by ',' ending in ';', as lines of at most `width` characters, no token
    split across lines."""
    lines, cur = [], ""
    for k, tok in enumerate(tokens):
        piece = tok + (";" if k == len(tokens) - 1 else ",")
        if len(cur) + len(piece) > width:
            lines.append(cur)
            cur = ""
        cur += piece
    lines.append(cur)
    return lines


def _records(tokens: list[str], de: int, start: int) -> list[str]:
    """Parameter-data records of one entity: columns 65-72 the entity's DE pointer, 73-80
    'P' and the sequence."""
    return [f"{line:<64}{de:>8}P{start + i:>7}"
            for i, line in enumerate(_pack(tokens, _PARAM_WIDTH))]


def _wrap(tokens: list[str], width: int, letter: str) -> list[str]:
    """Global-section records."""
    return [f"{line:<{width}}{letter}{i + 1:>7}" for i, line in enumerate(_pack(tokens, width))]


def _directory(entity: int, pointer: int, count: int, seq: int, status: str,
               form: int = 0, label: str = "") -> list[str]:
    """The two Directory Entry records of an entity at DE sequence number `seq`."""
    f1 = [entity, pointer, 0, 0, 0, 0, 0, 0]
    line1 = "".join(f"{v:>8}" for v in f1) + f"{status:>8}" + f"D{seq:>7}"
    f2 = [entity, 0, 0, count, form]
    line2 = "".join(f"{v:>8}" for v in f2) + " " * 16 + f"{label:>8.8}" + f"{0:>8}" + \
        f"D{seq + 1:>7}"
    return [line1, line2]


def _knots(knots) -> list[str]:
    return [_real(k) for k in knots]


def surface_tokens(control: np.ndarray, knots_u, knots_v, degree: int) -> list[str]:
    """Entity 128 parameters: control (nu, nv, 3), clamped knots on [0, 1]."""
    nu, nv, _ = control.shape
    tok = ["128", str(nu - 1), str(nv - 1), str(degree), str(degree), "0", "0", "1", "0", "0"]
    tok += _knots(knots_u) + _knots(knots_v)
    tok += [_real(1.0)] * (nu * nv)
    # control points with the first index fastest: P(i, j) at i + nu * j
    for j in range(nv):
        for i in range(nu):
            tok += [_real(c) for c in control[i, j]]
    return tok + [_real(0.0), _real(1.0), _real(0.0), _real(1.0)]


def polyline_tokens(points: np.ndarray, planar: bool) -> list[str]:
    """Entity 126 parameters of a closed degree-1 curve through (k, 2 or 3) points (the
    first repeated at the end), parameterized by chord length on [0, 1]."""
    P = np.zeros((len(points) + 1, 3))
    P[:-1, :points.shape[1]] = points
    P[-1] = P[0]
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    t = chord / chord[-1]
    n = len(P)
    tok = ["126", str(n - 1), "1", "1" if planar else "0", "1", "1", "0"]
    tok += _knots(np.concatenate([[0.0], t, [1.0]]))
    tok += [_real(1.0)] * n
    for p in P:
        tok += [_real(c) for c in p]
    tok += [_real(0.0), _real(1.0)]
    return tok + ([_real(0.0), _real(0.0), _real(1.0)] if planar else
                  [_real(0.0), _real(0.0), _real(0.0)])


def _global(name: str, max_coord: float, resolution: float) -> list[str]:
    stamp = time.strftime("%Y%m%d.%H%M%S", time.gmtime())
    fields = [_hollerith(","), _hollerith(";"), _hollerith(name), _hollerith(f"{name}.igs"),
              _hollerith("Constrained Unwrap"), _hollerith("1.0"), "32", "38", "6", "308",
              "15", _hollerith(name), _real(1.0), "6", _hollerith("M"), "1", _real(1.0),
              _hollerith(stamp), _real(resolution), _real(max_coord), _hollerith(""),
              _hollerith(""), "11", "0", _hollerith(stamp)]
    return fields


def write_iges(path, surface, trim_st: np.ndarray, trim_xyz: np.ndarray,
               name: str = "patch", holes=()) -> None:
    """Write the trimmed surface as IGES.

    Parameters
    ----------
    path : the .igs file
    surface : `solvers.bspline.BSplineSurface` (control (nu, nv, 3), knots on [0, 1])
    trim_st : (k, 2) the trim loop in parameter space, counter-clockwise
    trim_xyz : (k, 3) the same loop on the surface
    name : product name in the Global section
    holes : (st (k_i, 2), xyz (k_i, 3)) per inner trim loop (clockwise in parameter space)
    """
    control = np.asarray(surface.control, dtype=np.float64)
    entities = [  # (type, tokens, status, form); entity k has DE number 2 k + 1
        (128, surface_tokens(control, surface.knots_u, surface.knots_v, surface.degree),
         "00010000", 0)]
    boundaries = []           # DE numbers of the 142 entities, outer first
    for st, xyz in [(trim_st, trim_xyz), *holes]:
        de = 2 * len(entities) + 1
        entities += [(126, polyline_tokens(np.asarray(st), True), "00010500", 0),
                     (126, polyline_tokens(np.asarray(xyz), False), "00010000", 0),
                     (142, ["142", "0", "1", str(de), str(de + 2), "1"], "00010000", 0)]
        boundaries.append(str(de + 4))
    entities.append((144, ["144", "1", "1", str(len(boundaries) - 1), *boundaries],
                     "00000000", 0))
    d_lines, p_lines = [], []
    for k, (etype, tok, status, form) in enumerate(entities):
        de = 2 * k + 1
        rec = _records(tok, de, len(p_lines) + 1)
        d_lines += _directory(etype, len(p_lines) + 1, len(rec), de, status, form)
        p_lines += rec
    s_lines = [f"{'Trimmed B-spline surface fitted by Constrained Unwrap (paper ch. 8.4)':<72}"
               f"S{1:>7}"]
    size = float(np.abs(control).max())
    g_lines = _wrap(_global(name, size, 1e-9 * max(size, 1e-30)), 72, "G")
    t_line = (f"S{len(s_lines):>7}G{len(g_lines):>7}D{len(d_lines):>7}P{len(p_lines):>7}"
              f"{'':<40}T{1:>7}")
    Path(path).write_text("\n".join(s_lines + g_lines + d_lines + p_lines + [t_line]) + "\n",
                          encoding="ascii")
