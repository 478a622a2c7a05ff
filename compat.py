"""The one place for differences between Blender versions (4.2 LTS .. 5.x).

Known differences handled here:

* UV selection. Blender 4.x stores it per UV map as corner attributes ``.vs.<map>`` /
  ``.es.<map>`` exposed as ``MeshUVLoopLayer.vertex_selection`` / ``edge_selection``.
  Blender 5.0 moved it to mesh-level attributes ``.uv_select_vert``, ``.uv_select_edge``
  (corner domain) and ``.uv_select_face`` (face domain), shared by all UV maps.
* UV pins. Since 3.5 a bool corner attribute ``.pn.<map>`` exposed as
  ``MeshUVLoopLayer.pin``. In 4.x that collection creates the attribute on first access (even
  a read); 5.0 returns an empty collection until ``pin_ensure()``. Reading goes through the
  attribute so that it never adds a pin layer to the user's mesh.
* Blender's packer ``bpy.ops.uv.pack_islands``: 4.2, 5.0 and 5.3 have the same options used
  here (rotate, rotate_method, scale, margin_method, margin, pin, pin_method, shape_method);
  5.0 added ``udim_source='CUSTOM_REGION'``, not used. ``pack_islands_options`` drops any
  option the running Blender lacks, so an older or newer release degrades to its defaults.
* Boolean attributes in Edit Mode. Blender 4.3+ exposes them as BMesh layers
  (``bm.edges.layers.bool``); 4.2 has no such layer collection.

Selection rules are predicates (``mesh -> (P,) bool``) so callers never test versions.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

import bpy

FacePredicate = Callable[["bpy.types.Mesh"], np.ndarray]

_UV_SELECT_ATTRIBUTES_50 = (".uv_select_vert", ".uv_select_edge", ".uv_select_face")


def blender_version() -> tuple[int, int, int]:
    return tuple(bpy.app.version)


def selected_faces(mesh: "bpy.types.Mesh") -> np.ndarray:
    """(P,) bool polygon selection flags of Object-Mode mesh data (all versions)."""
    mask = np.zeros(len(mesh.polygons), dtype=bool)
    mesh.polygons.foreach_get("select", mask)
    return mask


def all_faces(mesh: "bpy.types.Mesh") -> np.ndarray:
    """(P,) bool all polygons (for headless use on whole meshes)."""
    return np.ones(len(mesh.polygons), dtype=bool)


def _pin_attribute_name(uv_layer) -> str:
    return f".pn.{uv_layer.name}"


def read_uv_pins(mesh: "bpy.types.Mesh", uv_layer) -> np.ndarray:
    """(L,) bool pin flags of the UV map's corners; all False when the map has no pins.

    Reads the ``.pn.<map>`` attribute directly: in Blender 4.x merely reading
    ``uv_layer.pin`` creates that attribute (a stray pin layer on the user's mesh).
    """
    pins = np.zeros(len(mesh.loops), dtype=bool)
    if uv_layer is None:
        return pins
    attr = mesh.attributes.get(_pin_attribute_name(uv_layer))
    if attr is not None and len(attr.data) == len(mesh.loops):
        attr.data.foreach_get("value", pins)
    return pins


def write_uv_pins(mesh: "bpy.types.Mesh", uv_layer, pins: np.ndarray) -> None:
    """Set the pin flags (L,) bool of a UV map, creating its pin attribute if needed."""
    if hasattr(uv_layer, "pin_ensure"):           # Blender 5.0+
        uv_layer.pin_ensure()
    uv_layer.pin.foreach_set("value", np.ascontiguousarray(pins, dtype=bool))  # 4.x: lazily


def uv_selection_state(mesh: "bpy.types.Mesh", uv_layer) -> dict[str, bytes]:
    """Raw bytes of every UV-selection attribute of the map (to prove nothing changed).

    Keys are attribute names; missing attributes are simply absent.
    """
    state: dict[str, bytes] = {}
    names: list[str]
    # Version test rather than hasattr(uv_layer, "vertex_selection"): in 4.x touching that
    # collection can create the attribute being inspected.
    if blender_version() < (5, 0, 0):             # per UV map
        names = [f".vs.{uv_layer.name}", f".es.{uv_layer.name}"]
    else:                                          # mesh level, shared by all UV maps
        names = list(_UV_SELECT_ATTRIBUTES_50)
    for name in names:
        attr = mesh.attributes.get(name)
        if attr is None:
            continue
        buf = np.zeros(len(attr.data), dtype=bool)
        attr.data.foreach_get("value", buf)
        state[name] = buf.tobytes()
    return state


def read_uv_vertex_selection(mesh: "bpy.types.Mesh", uv_layer) -> np.ndarray:
    """(L,) bool UV vertex selection of the active map's corners (Object-Mode data): 4.x
    keeps it per map in ``.vs.<map>``, 5.0 mesh-wide in ``.uv_select_vert``; all False when
    the attribute is absent (nothing selected yet)."""
    return _uv_selection(mesh, uv_layer, ".uv_select_vert", ".vs.")


def write_uv_vertex_selection(mesh: "bpy.types.Mesh", uv_layer, flags: np.ndarray) -> None:
    """Set the UV vertex selection (L,) bool of the active map's corners (Object-Mode data):
    4.x per map through ``uv_layer.vertex_selection``, 5.0 mesh-wide ``.uv_select_vert``
    (created when absent; ``attributes.new`` on an existing name would add a ``.001`` twin)."""
    flags = np.ascontiguousarray(flags, dtype=bool)
    if blender_version() < (5, 0, 0):
        uv_layer.vertex_selection.foreach_set("value", flags)
        return
    attr = mesh.attributes.get(".uv_select_vert") or \
        mesh.attributes.new(".uv_select_vert", 'BOOLEAN', 'CORNER')
    attr.data.foreach_set("value", flags)


def read_uv_edge_selection(mesh: "bpy.types.Mesh", uv_layer) -> np.ndarray:
    """(L,) bool UV edge selection of the active map's corners (the edge from each corner to
    the next; Object-Mode data): 4.x keeps it per map in ``.es.<map>``, 5.0 mesh-wide in
    ``.uv_select_edge``; all False when the attribute is absent."""
    return _uv_selection(mesh, uv_layer, ".uv_select_edge", ".es.")


def _uv_selection(mesh, uv_layer, name_5x: str, prefix_4x: str) -> np.ndarray:
    """A corner bool attribute named `name_5x` on 5.0+, `prefix_4x` + the map's name on 4.x."""
    values = np.zeros(len(mesh.loops), dtype=bool)
    if blender_version() >= (5, 0, 0):
        name = name_5x
    elif uv_layer is not None:
        name = prefix_4x + uv_layer.name
    else:
        return values
    attr = mesh.attributes.get(name)
    if attr is not None and attr.domain == 'CORNER' and len(attr.data) == len(mesh.loops):
        attr.data.foreach_get("value", values)
    return values


def bmesh_bool_layers(layers):
    """The boolean attribute layers of a BMesh element sequence's ``layers`` (e.g.
    ``bm.edges.layers``), or None on Blender 4.2, which has none."""
    return getattr(layers, "bool", None)


def objects_in_edit_mode(context) -> list:
    """Mesh objects in Edit Mode with unique mesh data (multi-object editing)."""
    objects = list(getattr(context, "objects_in_mode_unique_data", None) or [])
    active = context.active_object
    if not objects and active is not None and active.mode == 'EDIT':
        objects = [active]
    return [ob for ob in objects if ob.type == 'MESH']


def enable_material_nodes(material) -> None:
    """Give a material its node tree: `use_nodes` on 4.x; from 5.0 materials always have one
    and the property is deprecated."""
    if blender_version() < (5, 0, 0):
        material.use_nodes = True


def pack_islands_options(**options) -> dict:
    """``options`` restricted to the ones ``bpy.ops.uv.pack_islands`` has in this Blender
    (enum values it does not know are dropped too, leaving its default)."""
    rna = bpy.ops.uv.pack_islands.get_rna_type()
    known = {p.identifier: p for p in rna.properties}
    out = {}
    for key, value in options.items():
        prop = known.get(key)
        if prop is None:
            continue
        if prop.type == 'ENUM' and value not in {e.identifier for e in prop.enum_items}:
            continue
        out[key] = value
    return out
