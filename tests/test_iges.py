"""IGES export of the trimmed surface: the file's structure (always) and, with OpenCascade
(`cadquery-ocp`, marker `cad`), the face read back against the patch.

Bounds: the read-back face is the surface cut by the trim polygon in parameter space, the
mesh's area that of flat triangles near it, so the areas differ by the fit's deviation, the
chords of the trim polygon and the triangles' flatness: 0.03 % measured (5.86904 against
the mesh's 5.87096); the issue allows 1 %.
Distances of the patch's vertices to the face: at most the fit's max deviation (the face
contains each vertex's surface point), plus OpenCascade's 1e-7 tolerance.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from constrained_unwrap.bridge.iges import write_iges
from constrained_unwrap.bridge.step import occ_available
from constrained_unwrap.constraints.model import Constraint as C
from constrained_unwrap.surface import fit_patch, triangle_area

sys.path.insert(0, str(Path(__file__).parent))
from meshgen import trimmed_patch  # noqa: E402


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    V, F, _, sides = trimmed_patch(24, 16)
    pf = fit_patch(V, F, C("rectangle", "R", sides=sides))
    path = tmp_path_factory.mktemp("iges") / "patch.igs"
    f = pf.fit
    write_iges(path, f.surface, f.st[pf.trim], pf.preview[pf.trim])
    return V, F, pf, path


@pytest.fixture(scope="module")
def holed(tmp_path_factory):
    V, F, _, sides = trimmed_patch(24, 16, hole=0.1)
    pf = fit_patch(V, F, C("rectangle", "R", sides=sides))
    path = tmp_path_factory.mktemp("iges") / "holed.igs"
    f = pf.fit
    write_iges(path, f.surface, f.st[pf.trim], pf.preview[pf.trim],
               holes=[(f.st[h], pf.preview[h]) for h in pf.holes])
    return V, F, pf, path


def test_iges_records(fitted):
    """80-column records, sections in order, the terminate record's counts, five entities
    of types 128, 126, 126, 142, 144."""
    *_, path = fitted
    lines = path.read_text(encoding="ascii").splitlines()
    assert all(len(line) == 80 for line in lines)
    letters = [line[72] for line in lines]
    order = "".join(dict.fromkeys(letters))
    assert order == "SGDPT"
    counts = {k: letters.count(k) for k in "SGDP"}
    t = lines[-1]
    assert [int(t[i + 1:i + 8]) for i in range(0, 32, 8)] == [counts[k] for k in "SGDP"]
    d = [line for line in lines if line[72] == "D"]
    assert [int(d[k][:8]) for k in range(0, len(d), 2)] == [128, 126, 126, 142, 144]


@pytest.mark.cad
@pytest.mark.skipif(not occ_available(), reason="OpenCascade (pip install cadquery-ocp) is "
                    "not installed: the IGES read-back test needs it")
def test_opencascade_reads_the_trimmed_face(fitted, tmp_path):
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
    from OCP.BRepExtrema import BRepExtrema_DistShapeShape
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.gp import gp_Pnt
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from constrained_unwrap.bridge.step import read_iges_shape
    V, F, pf, path = fitted
    shape = read_iges_shape(path)
    faces = TopExp_Explorer(shape, TopAbs_FACE)
    n = 0
    while faces.More():
        n, _ = n + 1, faces.Next()
    assert n == 1
    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(shape, props)
    assert abs(props.Mass() / triangle_area(V, F) - 1) <= 0.01
    worst = 0.0
    for p in V[::7]:
        dist = BRepExtrema_DistShapeShape(
            BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, p))).Vertex(), shape)
        worst = max(worst, dist.Value())
    assert worst <= pf.fit.max + 1e-7


def test_a_hole_is_an_inner_boundary_of_the_trimmed_surface(holed):
    *_, path = holed
    lines = path.read_text(encoding="ascii").splitlines()
    d = [line for line in lines if line[72] == "D"]
    assert [int(d[k][:8]) for k in range(0, len(d), 2)] == [128] + [126, 126, 142] * 2 + [144]
    p = "".join(line[:64] for line in lines if line[72] == "P" and int(line[64:72]) == 15)
    assert p.replace(" ", "").startswith("144,1,1,1,7,13;")


@pytest.mark.cad
@pytest.mark.skipif(not occ_available(), reason="OpenCascade (pip install cadquery-ocp) is "
                    "not installed: the IGES read-back test needs it")
def test_opencascade_reads_the_holed_face(holed):
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_WIRE
    from OCP.TopExp import TopExp_Explorer
    from constrained_unwrap.bridge.step import read_iges_shape
    V, F, pf, path = holed
    shape = read_iges_shape(path)
    wires = TopExp_Explorer(shape, TopAbs_WIRE)
    n = 0
    while wires.More():
        n, _ = n + 1, wires.Next()
    assert n == 2
    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(shape, props)
    assert abs(props.Mass() / triangle_area(V, F) - 1) <= 0.01


@pytest.mark.cad
@pytest.mark.skipif(not occ_available(), reason="OpenCascade (pip install cadquery-ocp) is "
                    "not installed: the STEP read-back test needs it")
def test_step_has_the_same_face_in_millimetres(fitted, tmp_path):
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_Reader
    from constrained_unwrap.bridge.step import write_step_from_iges
    V, F, pf, path = fitted
    step = tmp_path / "patch.step"
    write_step_from_iges(path, step)
    reader = STEPControl_Reader()
    assert reader.ReadFile(str(step)) == IFSelect_RetDone and reader.TransferRoots() >= 1
    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(reader.OneShape(), props)
    # OpenCascade works in millimetres: 1 m^2 = 1e6 mm^2
    assert abs(props.Mass() / (1e6 * triangle_area(V, F)) - 1) <= 0.01
