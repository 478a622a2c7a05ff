"""Constraints stored on a Blender mesh, and their conversion to ``constraints.model``.

Storage, chosen so that the constraints travel with the mesh (saved in the .blend, restored by
undo, copied by duplicate and append) and follow ordinary edits:

* membership is a mesh attribute per constraint, named ``cu_<8 hex digits>`` once at creation
  and never renamed (renaming a constraint only changes its list entry): an EDGE BOOLEAN for a
  chain (line, circle, keep_shape) and for each of a rectangle's four sides, a FACE BOOLEAN for
  a kept region, a POINT BOOLEAN for a pin;
* the list is ``mesh.constrained_unwrap.constraints``, a collection of
  :class:`CU_ConstraintItem` (type, name, attribute, parameters). Angle constraints refer to
  their two lines by the lines' *attribute* names, which are stable, so renaming a line does
  not break the angles built on it.

Blender interpolates boolean edge attributes through edits: an edge split by Subdivide or a
loop cut gives two marked halves; edges removed by Delete or Dissolve take their flags with
them, and a merged edge is marked only when both merged edges were. Nothing here repairs a
chain: :func:`read_constraints` hands the edges as they are to ``constraints.chains``, which
raises a ConstraintError naming the constraint when they no longer form one path or loop.
"""
from __future__ import annotations

import uuid

import numpy as np

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from .. import compat
from ..constraints.chains import order_chain
from ..constraints.model import RECTANGLE_SIDES, Constraint
from ..solvers.errors import ConstraintError

ATTRIBUTE_PREFIX = "cu_"

TYPE_ITEMS = [
    ("line", "Straight", "An open edge chain that stays a straight line"),
    ("circle", "Circle", "A closed edge loop that becomes a circle"),
    ("keep_shape", "Keep Shape", "An edge chain that keeps its (planar) shape"),
    ("keep_region", "Keep Region", "Faces that keep their shape up to scale"),
    ("angle", "Angle", "A fixed angle between two straight lines"),
    ("rectangle", "Rectangle", "Four chains forming a rectangle: bottom, right, top, left"),
    ("pin", "Pin", "A vertex fixed at a UV position"),
]
TYPE_LABELS = {key: label for key, label, _ in TYPE_ITEMS}
MODE_ITEMS = [
    ("similar", "Similar", "Shape kept up to scale (all methods)"),
    ("exact", "Exact", "Lengths kept too (ARAP; conformal methods report it unsupported)"),
]
DIRECTION_ITEMS = [
    ("FREE", "Free", "The solver chooses the line's direction"),
    ("U", "Horizontal (U)", "The line runs along U"),
    ("V", "Vertical (V)", "The line runs along V"),
    ("ANGLE", "Angle", "The line runs at a given angle from the U axis"),
]
# Domain of the membership attribute of each type ("" for types without one).
DOMAINS = {"line": "EDGE", "circle": "EDGE", "keep_shape": "EDGE", "keep_region": "FACE",
           "pin": "POINT", "angle": "", "rectangle": ""}
SIDE_PROPERTIES = tuple(f"side_{s}" for s in RECTANGLE_SIDES)


class CU_ConstraintItem(bpy.types.PropertyGroup):
    """One constraint on the mesh (``name`` is the built-in collection item name)."""
    type: EnumProperty(name="Type", items=TYPE_ITEMS, default="line")
    attribute: StringProperty(name="Attribute",
                              description="Mesh attribute holding the members (never renamed)")
    enabled: BoolProperty(name="Enabled", default=True,
                          description="Use this constraint when unwrapping")
    mode: EnumProperty(name="Mode", items=MODE_ITEMS, default="similar")
    scale: FloatProperty(name="Scale", default=1.0, min=1e-6, soft_min=0.01, soft_max=100.0,
                         description="Mode Exact: lengths are the 3D lengths times this "
                         "factor (ARAP)")
    hard: BoolProperty(name="Hard", default=True,
                       description="Enforce exactly; otherwise a weighted soft term")
    weight: FloatProperty(name="Weight", default=1.0, min=0.0, soft_max=100.0,
                          description="Weight of a soft constraint")
    direction: EnumProperty(name="Direction", items=DIRECTION_ITEMS, default="FREE")
    direction_degrees: FloatProperty(name="Direction Angle", default=0.0, soft_min=-180.0,
                                     soft_max=180.0, description="Degrees from the U axis")
    degrees: FloatProperty(name="Angle", default=90.0, soft_min=-180.0, soft_max=180.0,
                           description="Angle from line A to line B, counter-clockwise")
    a: StringProperty(name="Line A", description="Attribute name of the first line")
    b: StringProperty(name="Line B", description="Attribute name of the second line")
    axis_aligned: BoolProperty(name="Axis Aligned", default=False,
                               description="Rectangle sides along U and V")
    use_size: BoolProperty(name="Custom Size", default=False,
                           description="Give the rectangle's width and height; otherwise the "
                           "means of the 3D lengths of opposite sides")
    size: FloatVectorProperty(name="Size", size=2, default=(1.0, 1.0), min=1e-6,
                              description="Rectangle width (bottom, top) and height (left, "
                              "right) in 3D units")
    side_bottom: StringProperty(name="Bottom", description="Edge attribute of the bottom side")
    side_right: StringProperty(name="Right", description="Edge attribute of the right side")
    side_top: StringProperty(name="Top", description="Edge attribute of the top side")
    side_left: StringProperty(name="Left", description="Edge attribute of the left side")
    uv: FloatVectorProperty(name="UV", size=2, default=(0.0, 0.0), description="Pin position")
    color: FloatVectorProperty(name="Colour", subtype='COLOR', size=3, min=0.0, max=1.0,
                               default=(1.0, 0.5, 0.0), description="Overlay colour")


class CU_MeshConstraints(bpy.types.PropertyGroup):
    constraints: CollectionProperty(type=CU_ConstraintItem)
    active_index: IntProperty(name="Active Constraint", default=0, min=0)


classes = (CU_ConstraintItem, CU_MeshConstraints)


def is_registered() -> bool:
    return hasattr(bpy.types.Mesh, "constrained_unwrap")


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Mesh.constrained_unwrap = PointerProperty(type=CU_MeshConstraints)


def unregister():
    del bpy.types.Mesh.constrained_unwrap
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)


# ----------------------------------------------------------------------------------------------
# attribute access (Object-Mode mesh data)


def edge_vertices(mesh) -> np.ndarray:
    """(E,2) int64 vertex pair of every mesh edge."""
    ev = np.zeros(2 * len(mesh.edges), dtype=np.int32)
    mesh.edges.foreach_get("vertices", ev)
    return ev.reshape(-1, 2).astype(np.int64)


def _domain_size(mesh, domain: str) -> int:
    return {"EDGE": len(mesh.edges), "FACE": len(mesh.polygons),
            "POINT": len(mesh.vertices)}[domain]


def read_mask(mesh, name: str, domain: str) -> np.ndarray | None:
    """(n,) bool values of the boolean attribute ``name`` on ``domain``; None when missing."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.domain != domain or attr.data_type != 'BOOLEAN':
        return None
    values = np.zeros(_domain_size(mesh, domain), dtype=bool)
    if len(values):
        attr.data.foreach_get("value", values)
    return values


def write_mask(mesh, name: str, domain: str, values: np.ndarray) -> None:
    """Create (or overwrite) the boolean attribute ``name`` with ``values`` (n,) bool."""
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.domain != domain or attr.data_type != 'BOOLEAN'):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, 'BOOLEAN', domain)
    attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=bool))


def new_attribute_name(mesh) -> str:
    """A fresh ``cu_<8 hex>`` name not used by any attribute of the mesh."""
    while True:
        name = ATTRIBUTE_PREFIX + uuid.uuid4().hex[:8]
        if mesh.attributes.get(name) is None:
            return name


def unique_name(mesh, base: str) -> str:
    """``base``, or ``base.001`` ... when a constraint of the mesh already has that name."""
    taken = {item.name for item in mesh.constrained_unwrap.constraints}
    if base not in taken:
        return base
    k = 1
    while f"{base}.{k:03d}" in taken:
        k += 1
    return f"{base}.{k:03d}"


def owned_attributes(item) -> list[str]:
    """Names of the mesh attributes the list entry ``item`` owns."""
    names = [item.attribute] if item.attribute else []
    if item.type == "rectangle":
        names += [getattr(item, p) for p in SIDE_PROPERTIES if getattr(item, p)]
    return names


# Colours for the overlay, distinct and readable on grey; cycled by creation order.
_PALETTE = ((0.95, 0.35, 0.2), (0.2, 0.7, 0.95), (0.4, 0.9, 0.3), (0.95, 0.8, 0.2),
            (0.8, 0.4, 0.95), (0.2, 0.9, 0.8), (0.95, 0.5, 0.7), (0.6, 0.6, 1.0))


def add_constraint(mesh, type: str, name: str | None = None, mask: np.ndarray | None = None,
                   sides: list[np.ndarray] | None = None, **params):
    """Append a constraint to the mesh's list and write its member attribute(s).

    Parameters
    ----------
    mesh : bpy.types.Mesh in Object Mode
    type : one of ``model.TYPES``
    name : list name (made unique); default the type's label
    mask : (n,) bool members on the type's domain (edges, faces or vertices)
    sides : four (E,) bool edge masks, bottom, right, top, left (rectangle)
    params : values of CU_ConstraintItem properties (mode, direction, a, b, ...)

    Returns
    -------
    the new CU_ConstraintItem
    """
    store = mesh.constrained_unwrap
    item = store.constraints.add()
    item.name = unique_name(mesh, name or TYPE_LABELS[type])
    item.type = type
    item.color = _PALETTE[(len(store.constraints) - 1) % len(_PALETTE)]
    domain = DOMAINS[type]
    if domain:
        item.attribute = new_attribute_name(mesh)
        write_mask(mesh, item.attribute, domain, mask)
    if type == "rectangle":
        for prop, side in zip(SIDE_PROPERTIES, sides):
            setattr(item, prop, new_attribute_name(mesh))
            write_mask(mesh, getattr(item, prop), "EDGE", side)
    for key, value in params.items():
        setattr(item, key, value)
    store.active_index = len(store.constraints) - 1
    return item


def remove_constraint(mesh, index: int) -> list[str]:
    """Remove entry ``index`` and its attributes; angles that referred to it go too.

    Returns the names of all removed constraints (the entry first).
    """
    store = mesh.constrained_unwrap
    item = store.constraints[index]
    ref = item.attribute
    doomed = [index]
    if item.type == "line":
        doomed += [k for k, other in enumerate(store.constraints)
                   if other.type == "angle" and ref in (other.a, other.b)]
    removed = [store.constraints[k].name for k in doomed]
    for k in sorted(doomed, reverse=True):
        for attr_name in owned_attributes(store.constraints[k]):
            attr = mesh.attributes.get(attr_name)
            if attr is not None:
                mesh.attributes.remove(attr)
        store.constraints.remove(k)
    store.active_index = min(store.active_index, max(len(store.constraints) - 1, 0))
    return removed


def clear_constraints(mesh) -> int:
    """Remove every constraint and its attributes; returns how many entries went."""
    n = len(mesh.constrained_unwrap.constraints)
    for k in reversed(range(n)):
        for attr_name in owned_attributes(mesh.constrained_unwrap.constraints[k]):
            attr = mesh.attributes.get(attr_name)
            if attr is not None:
                mesh.attributes.remove(attr)
        mesh.constrained_unwrap.constraints.remove(k)
    mesh.constrained_unwrap.active_index = 0
    return n


def member_edges(mesh, item) -> np.ndarray:
    """(E,) bool edges drawn / selected for ``item`` (a rectangle: all four sides)."""
    names = ([item.attribute] if DOMAINS[item.type] == "EDGE" else
             [getattr(item, p) for p in SIDE_PROPERTIES] if item.type == "rectangle" else [])
    mask = np.zeros(len(mesh.edges), dtype=bool)
    for name in names:
        values = read_mask(mesh, name, "EDGE")
        if values is not None:
            mask |= values
    return mask


# ----------------------------------------------------------------------------------------------
# chains at the mesh level (rectangle sides)


def order_path(edges: np.ndarray, what: str) -> np.ndarray:
    """Order an edge set (k,2) into one open path of vertices (k+1,); a loop is an error.

    ``what`` names the chain in messages, e.g. "Rectangle (bottom side)".
    """
    path, closed = order_chain(edges, what)
    if closed:
        raise ConstraintError(f"constraint '{what}' is a closed loop: it must be an open path",
                              [what])
    return path


def orient_sides(paths: list[np.ndarray], name: str) -> list[np.ndarray]:
    """Orient four open paths (bottom, right, top, left) so each starts at the previous end.

    Raises ConstraintError naming the rectangle when consecutive sides share no corner.
    """
    out = [np.asarray(p) for p in paths]
    for k in range(4):
        cur, nxt = out[k], out[(k + 1) % 4]
        shared = {int(cur[0]), int(cur[-1])} & {int(nxt[0]), int(nxt[-1])}
        if len(shared) != 1:
            raise ConstraintError(
                f"rectangle '{name}': sides {RECTANGLE_SIDES[k]} and "
                f"{RECTANGLE_SIDES[(k + 1) % 4]} must meet at exactly one corner "
                f"(they share {len(shared)} end vertices)")
        corner = shared.pop()
        if k == 0 and cur[-1] != corner:
            out[0] = cur = cur[::-1]
        if cur[-1] != corner:
            raise ConstraintError(f"rectangle '{name}': side {RECTANGLE_SIDES[k]} does not "
                                  "continue the previous side: the four sides must go round")
        if nxt[0] != corner:
            out[(k + 1) % 4] = nxt[::-1]
    if out[3][-1] != out[0][0]:
        raise ConstraintError(f"rectangle '{name}': the left side does not end where the "
                              "bottom side starts")
    return out


# ----------------------------------------------------------------------------------------------
# mesh -> model


def read_constraints(mesh) -> tuple[list[Constraint], list[str]]:
    """The mesh's enabled constraints as ``model.Constraint`` (mesh-level indices).

    Chains come as ``edges`` (k,2) mesh-vertex pairs, regions as polygon ``faces``, rectangle
    ``sides`` as four ordered vertex paths, a pin as ``vertex``; angles name their lines.
    Disabled constraints are left out; an angle on a disabled line is left out with a note.

    Returns
    -------
    constraints : list[Constraint]
    notes : list[str] for the report

    Raises
    ------
    ConstraintError naming the constraint: its members are empty (all its edges were
    deleted), duplicate names, an angle on a line that does not exist, a pin that is not
    exactly one vertex. An entry whose attribute is gone (an undone mark) is skipped with a
    note instead.
    """
    if not is_registered():
        return [], []
    items = list(mesh.constrained_unwrap.constraints)
    names = [it.name for it in items]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConstraintError(f"two constraints are named '{sorted(dup)[0]}': rename one")
    by_attr = {it.attribute: it for it in items if it.attribute}
    ev = edge_vertices(mesh)
    out, notes = [], []
    # An entry whose member attribute is gone was most often undone: Edit-Mode undo restores
    # mesh attributes but not the Mesh's property list, so undoing a mark leaves the entry
    # behind. It then takes no part in the unwrap (as after undo it should) and the report
    # says so, by name; marking again or removing it clears the note.
    orphans = set()
    for it in items:
        if it.enabled and DOMAINS[it.type] and not all(
                read_mask(mesh, name, DOMAINS[it.type]) is not None
                for name in owned_attributes(it)):
            orphans.add(it.attribute)
            notes.append(f"{TYPE_LABELS[it.type].lower()} '{it.name}' skipped: its member "
                         "attribute is gone (the mark was undone or the attribute deleted); "
                         "mark it again or remove it")
    for it in items:
        if not it.enabled or it.attribute in orphans:
            continue
        if it.type == "angle" and any(ref in orphans for ref in (it.a, it.b)):
            notes.append(f"angle '{it.name}' skipped: one of its lines is skipped")
            continue
        if it.type == "angle":
            lines = [by_attr.get(ref) for ref in (it.a, it.b)]
            if any(line is None or line.type != "line" for line in lines):
                raise ConstraintError(f"angle '{it.name}' refers to a straight line that no "
                                      "longer exists: remove the angle or relate two lines "
                                      "again")
            off = [ln.name for ln in lines if not ln.enabled]
            if off:
                notes.append(f"angle '{it.name}' skipped: line '{off[0]}' is disabled")
                continue
        out.append(read_item(mesh, it, ev, by_attr))
    return out, notes


def read_item(mesh, it, ev: np.ndarray | None = None, by_attr: dict | None = None) -> Constraint:
    """One list entry as a mesh-level ``Constraint`` (see :func:`read_constraints`).

    ev : (E,2) edge vertices when already read; by_attr : entries by attribute name (angles).
    """
    ev = edge_vertices(mesh) if ev is None else ev
    c = Constraint(type=it.type, name=it.name, enabled=bool(it.enabled), mode=it.mode,
                   hard=bool(it.hard), weight=float(it.weight), scale=float(it.scale))
    domain = DOMAINS[it.type]
    if domain:
        mask = _members(mesh, it, it.attribute, domain)
        if domain == "EDGE":
            c.edges = ev[mask]
        elif domain == "FACE":
            c.faces = np.flatnonzero(mask)
        else:
            vertex = np.flatnonzero(mask)
            if len(vertex) != 1:
                raise ConstraintError(f"pin '{it.name}' marks {len(vertex)} vertices: it must "
                                      "be exactly one")
            c.vertex, c.uv = int(vertex[0]), (float(it.uv[0]), float(it.uv[1]))
    if it.type == "line":
        c.direction, c.direction_degrees = it.direction, float(it.direction_degrees)
    elif it.type == "rectangle":
        c.sides = _rectangle_sides(mesh, it, ev)
        c.axis_aligned = bool(it.axis_aligned)
        if it.use_size:
            c.size = (float(it.size[0]), float(it.size[1]))
    elif it.type == "angle":
        if by_attr is None:
            by_attr = {x.attribute: x for x in mesh.constrained_unwrap.constraints if x.attribute}
        lines = [by_attr.get(ref) for ref in (it.a, it.b)]
        if any(line is None for line in lines):
            raise ConstraintError(f"angle '{it.name}' refers to a straight line that no "
                                  "longer exists")
        c.a, c.b, c.degrees = lines[0].name, lines[1].name, float(it.degrees)
    return c


def _rectangle_sides(mesh, it, ev: np.ndarray) -> list:
    """Four ordered sides of a stored rectangle: one chain each, meeting at the corners (as
    marked from a loop), or (ch. 8.4) each one or more boundary chains."""
    masks = [read_mask(mesh, getattr(it, p), "EDGE") for p in SIDE_PROPERTIES]
    for mask in masks:
        if mask is None:
            _members(mesh, it, "", "EDGE")             # the missing-attribute error
    edges = [ev[m] for m in masks]
    from ..constraints.rectangle import boundary_halfedges, edge_components, order_side_chains
    if all(len(e) and len(edge_components(e)) == 1 for e in edges):
        paths = [order_path(e, f"{it.name} ({side} side)")
                 for e, side in zip(edges, RECTANGLE_SIDES)]
        try:
            return orient_sides(paths, it.name)
        except ConstraintError:
            pass                                       # sides that do not meet: chains
    n = len(mesh.polygons)
    sizes, start = np.zeros(n, dtype=np.int32), np.zeros(n, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    mesh.polygons.foreach_get("loop_start", start)
    corner = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner)
    return order_side_chains(edges, boundary_halfedges(sizes, corner, start), it.name,
                             order_chain)


def _members(mesh, item, attr_name: str, domain: str) -> np.ndarray:
    """(n,) bool members of one attribute of ``item``; raises when it vanished or is empty."""
    mask = read_mask(mesh, attr_name, domain) if attr_name else None
    if mask is None:
        raise ConstraintError(f"{TYPE_LABELS[item.type].lower()} '{item.name}': its member "
                              f"attribute '{attr_name}' is missing from the mesh (deleted?): "
                              "remove the constraint or mark it again")
    if not mask.any():
        raise ConstraintError(f"{TYPE_LABELS[item.type].lower()} '{item.name}' has no members "
                              "left (its edges or faces were deleted): remove it or mark it "
                              "again")
    return mask


# ----------------------------------------------------------------------------------------------
# selection (Object-Mode data)


def _flags(collection, n: int) -> np.ndarray:
    values = np.zeros(n, dtype=bool)
    if n:
        collection.foreach_get("select", values)
    return values


def selected_edges(mesh, uv_selection: bool = False) -> np.ndarray:
    """(E,) bool selected edges.

    ``uv_selection``: the UV editor without sync selection, where the user selects UV edges
    of the faces shown (the selected ones): an edge counts when one of its corners on a
    selected face has its UV edge selected.
    """
    if not uv_selection:
        return _flags(mesh.edges, len(mesh.edges))
    face_sel = _flags(mesh.polygons, len(mesh.polygons))
    sizes = np.zeros(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    corner_edges = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("edge_index", corner_edges)
    uv_edges = compat.read_uv_edge_selection(mesh, mesh.uv_layers.active)
    on = np.repeat(face_sel, sizes) & uv_edges
    mask = np.zeros(len(mesh.edges), dtype=bool)
    mask[corner_edges[on]] = True
    return mask


def selected_polygons(mesh, uv_selection: bool = False) -> np.ndarray:
    """(P,) bool selected faces; in the UV editor without sync, faces whose UV edges are all
    selected (the faces the user sees selected there)."""
    face_sel = _flags(mesh.polygons, len(mesh.polygons))
    if not uv_selection:
        return face_sel
    sizes = np.zeros(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    corner_face = np.repeat(np.arange(len(sizes)), sizes)
    flags = compat.read_uv_edge_selection(mesh, mesh.uv_layers.active)
    unselected = np.zeros(len(sizes), dtype=bool)
    unselected[corner_face[~flags]] = True
    return face_sel & ~unselected


def select_members(mesh, edges: np.ndarray | None = None, faces: np.ndarray | None = None,
                   vertices: np.ndarray | None = None) -> None:
    """Replace the mesh selection by the given members (Object-Mode data).

    Edges select their two vertices; faces select their edges and vertices; a face is also
    selected when all its edges are (as Edit Mode's selection flush does).
    """
    ev = edge_vertices(mesh)
    nv, ne, npoly = len(mesh.vertices), len(mesh.edges), len(mesh.polygons)
    sizes = np.zeros(npoly, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    corner_edges = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("edge_index", corner_edges)
    corner_face = np.repeat(np.arange(npoly), sizes)
    e_sel = np.zeros(ne, dtype=bool) if edges is None else np.asarray(edges, dtype=bool).copy()
    f_sel = np.zeros(npoly, dtype=bool) if faces is None else np.asarray(faces, dtype=bool).copy()
    e_sel[corner_edges[f_sel[corner_face]]] = True
    v_sel = np.zeros(nv, dtype=bool) if vertices is None else np.asarray(vertices, dtype=bool).copy()
    v_sel[ev[e_sel].ravel()] = True
    missing = np.zeros(npoly, dtype=bool)
    missing[corner_face[~e_sel[corner_edges]]] = True
    f_sel |= ~missing
    mesh.vertices.foreach_set("select", v_sel)
    mesh.edges.foreach_set("select", e_sel)
    mesh.polygons.foreach_set("select", f_sel)


# ----------------------------------------------------------------------------------------------
# validation at mark time and rectangle sides from one loop


def whole_mesh_topology(mesh):
    """The whole mesh as one ``chains.IslandTopology`` (mesh vertices = island vertices).

    Used to check a chain's shape when it is marked, before there are islands.
    """
    from . import mesh_data
    from ..constraints.chains import IslandTopology
    arrays = mesh_data.read_mesh(mesh)
    return IslandTopology(F=arrays.corner_verts[arrays.corner_tris],
                          mesh_vertex=np.arange(len(arrays.positions), dtype=np.int64),
                          face_index=arrays.tri_faces)


def validate(mesh, constraints: list[Constraint]) -> list[str]:
    """Check constraints against the whole mesh as ``chains.resolve`` will; returns its notes.

    Raises ConstraintError naming the constraint.
    """
    from ..constraints.chains import resolve
    _, notes = resolve(constraints, [whole_mesh_topology(mesh)])
    return notes


def vertex_uvs(mesh) -> np.ndarray | None:
    """(nv,2) float64 mean UV of each vertex's corners in the active map, None without one."""
    from . import mesh_data
    uv = mesh_data.read_uv(mesh)
    if uv is None:
        return None
    corner_verts = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner_verts)
    nv = len(mesh.vertices)
    total = np.zeros((nv, 2))
    np.add.at(total, corner_verts, uv.astype(np.float64))
    count = np.bincount(corner_verts, minlength=nv)[:, None]
    return total / np.maximum(count, 1)


def boundary_edges(mesh) -> np.ndarray:
    """(E,) bool the edges of exactly one polygon (Object-Mode data)."""
    corner_edges = np.zeros(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("edge_index", corner_edges)
    return np.bincount(corner_edges, minlength=len(mesh.edges)) == 1


def path_mask(mesh, path: np.ndarray) -> np.ndarray:
    """(E,) bool the edges between consecutive vertices of ``path``."""
    ev = np.sort(edge_vertices(mesh), axis=1)
    want = np.sort(np.stack([path[:-1], path[1:]], axis=1), axis=1)
    key = ev[:, 0] * (len(mesh.vertices) + 1) + ev[:, 1]
    return np.isin(key, want[:, 0] * (len(mesh.vertices) + 1) + want[:, 1])
