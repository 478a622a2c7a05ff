"""STEP export through OpenCascade (``cadquery-ocp``) when it is installed (no bpy).

OpenCascade is an optional dependency: never bundled with the extension. The trimmed surface
goes to STEP by reading our own IGES (`bridge.iges`) into an OpenCascade shape and writing
that shape as an AP214 STEP file, so both files describe the same face.
"""
from __future__ import annotations

from pathlib import Path


def occ_available() -> bool:
    """True when OpenCascade's Python bindings (module ``OCP``) import."""
    try:
        import OCP.IGESControl  # noqa: F401
        import OCP.STEPControl  # noqa: F401
    except ImportError:
        return False
    return True


def _occ_shape(path):
    """The shape of an IGES file in OpenCascade's session unit, millimetres (it converts
    from the file's unit, metres for ours)."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.IGESControl import IGESControl_Reader
    reader = IGESControl_Reader()
    if reader.ReadFile(str(path)) != IFSelect_RetDone or reader.TransferRoots() < 1:
        raise OSError(f"OpenCascade could not read {path}")
    return reader.OneShape()


def read_iges_shape(path):
    """The OpenCascade shape of one of our IGES files with its coordinates in the file's
    metres (Blender units), to compare with the mesh."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Transform
    from OCP.gp import gp_Pnt, gp_Trsf
    scale = gp_Trsf()
    scale.SetScale(gp_Pnt(0.0, 0.0, 0.0), 1e-3)      # millimetres -> metres
    return BRepBuilderAPI_Transform(_occ_shape(path), scale, True).Shape()


def write_step_from_iges(iges_path, step_path) -> None:
    """Write DIR/NAME.step with the shape of DIR/NAME.igs (OpenCascade writes millimetres,
    converted from the IGES file's metres)."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.STEPControl import STEPControl_AsIs, STEPControl_Writer
    writer = STEPControl_Writer()
    writer.Transfer(_occ_shape(iges_path), STEPControl_AsIs)
    if writer.Write(str(Path(step_path))) != IFSelect_RetDone:
        raise OSError(f"OpenCascade could not write {step_path}")
