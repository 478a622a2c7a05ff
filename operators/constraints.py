"""Operators that mark, relate, select and remove constraints (Edit Mode, active mesh).

Each operator leaves Edit Mode for the duration of the call (so the mesh data holds the Edit
Mode state and attributes can be written in bulk) and returns to it. Chains are checked when
they are marked, with the same messages the unwrap would give later.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import registration
from .. import overlay
from ..bridge import constraint_storage as storage
from ..constraints.model import Constraint
from ..constraints.rectangle import split_rectangle
from ..solvers.errors import UnwrapError


def _uv_selection(context) -> bool:
    """True in the UV editor without sync selection: UV edges are what the user selected."""
    space = context.space_data
    return (space is not None and space.type == 'IMAGE_EDITOR'
            and not context.scene.tool_settings.use_uv_select_sync)


@contextmanager
def _object_mode():
    """Object Mode for the block (Edit-Mode changes flushed to the mesh), Edit Mode after."""
    bpy.ops.object.mode_set(mode='OBJECT')
    try:
        yield
    finally:
        bpy.ops.object.mode_set(mode='EDIT')


class _EditMeshOperator:
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return registration.poll_edit_mesh(cls, context)

    # subclasses define run(context, mesh) -> the INFO report line, on Object-Mode data

    def execute(self, context):
        mesh = context.active_object.data
        uv_sel = _uv_selection(context)
        try:
            with _object_mode():
                self.uv_sel = uv_sel
                text = self.run(context, mesh)
                overlay.remember_masks(mesh)
        except UnwrapError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        self.report({'INFO'}, text)
        return {'FINISHED'}


def _chain_edges(mesh, uv_sel: bool) -> np.ndarray:
    mask = storage.selected_edges(mesh, uv_sel)
    if not mask.any():
        raise UnwrapError("no edges selected: select the edge chain to mark")
    return mask


class _MarkChain(_EditMeshOperator):
    chain_type = "line"

    constraint_name: StringProperty(name="Name", default="",
                                    description="Name of the new constraint (default: the type)")
    mode: EnumProperty(name="Mode", items=storage.MODE_ITEMS, default="similar")

    def params(self) -> dict:
        return {}

    def run(self, context, mesh):
        mask = _chain_edges(mesh, self.uv_sel)
        name = storage.unique_name(mesh, self.constraint_name or
                                   storage.TYPE_LABELS[self.chain_type])
        c = Constraint(type=self.chain_type, name=name,
                       edges=storage.edge_vertices(mesh)[mask], **self.params())
        notes = storage.validate(mesh, [c])
        storage.add_constraint(mesh, self.chain_type, name, mask, mode=self.mode,
                               **self.params())
        extra = f" ({'; '.join(notes)})" if notes else ""
        return f"Marked {storage.TYPE_LABELS[self.chain_type]} '{name}': {int(mask.sum())} edges{extra}"


class UV_OT_cu_mark_straight(_MarkChain, bpy.types.Operator):
    """Mark the selected edge chain to unwrap as a straight line"""
    bl_idname = "uv.cu_mark_straight"
    bl_label = "Mark Straight"
    chain_type = "line"

    direction: EnumProperty(name="Direction", items=storage.DIRECTION_ITEMS, default="FREE")
    direction_degrees: FloatProperty(name="Angle", default=0.0, soft_min=-180.0,
                                     soft_max=180.0, description="Degrees from the U axis")

    def params(self):
        return {"direction": self.direction, "direction_degrees": self.direction_degrees}

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "constraint_name")
        layout.prop(self, "mode")
        layout.prop(self, "direction")
        if self.direction == 'ANGLE':
            layout.prop(self, "direction_degrees")


class UV_OT_cu_mark_circle(_MarkChain, bpy.types.Operator):
    """Mark the selected edge loop to unwrap as a circle"""
    bl_idname = "uv.cu_mark_circle"
    bl_label = "Mark Circle"
    chain_type = "circle"


class UV_OT_cu_mark_keep_shape(_MarkChain, bpy.types.Operator):
    """Mark the selected edge chain to keep its shape in UV space"""
    bl_idname = "uv.cu_mark_keep_shape"
    bl_label = "Mark Keep Shape"
    chain_type = "keep_shape"


class UV_OT_cu_mark_keep_region(_EditMeshOperator, bpy.types.Operator):
    """Mark the selected faces to keep their shape in UV space (up to scale)"""
    bl_idname = "uv.cu_mark_keep_region"
    bl_label = "Mark Keep Region"

    constraint_name: StringProperty(name="Name", default="")
    mode: EnumProperty(name="Mode", items=storage.MODE_ITEMS, default="similar")

    def run(self, context, mesh):
        mask = storage.selected_polygons(mesh, self.uv_sel)
        if not mask.any():
            raise UnwrapError("no faces selected: select the faces of the region to keep")
        name = storage.unique_name(mesh, self.constraint_name or "Keep Region")
        notes = storage.validate(mesh, [Constraint(type="keep_region", name=name,
                                                   faces=np.flatnonzero(mask))])
        storage.add_constraint(mesh, "keep_region", name, mask, mode=self.mode)
        extra = f" ({'; '.join(notes)})" if notes else ""
        return f"Marked Keep Region '{name}': {int(mask.sum())} faces{extra}"


RELATION_ITEMS = [
    ("PARALLEL", "Parallel", "The two lines are parallel (0°)"),
    ("PERPENDICULAR", "Perpendicular", "The two lines are perpendicular (90°)"),
    ("ANGLE", "Angle", "Line B at a given angle from line A, counter-clockwise"),
]


def _find(mesh, name: str):
    for k, item in enumerate(mesh.constrained_unwrap.constraints):
        if item.name == name:
            return k, item
    raise UnwrapError(f"no constraint named '{name}' on mesh '{mesh.name}'")


class UV_OT_cu_relate(_EditMeshOperator, bpy.types.Operator):
    """Fix the angle between two straight-line constraints (parallel, perpendicular, angle)"""
    bl_idname = "uv.cu_relate"
    bl_label = "Relate Lines"

    a: StringProperty(name="Line A", description="Name of the first straight line")
    b: StringProperty(name="Line B", description="Name of the second straight line")
    relation: EnumProperty(name="Relation", items=RELATION_ITEMS, default="PERPENDICULAR")
    degrees: FloatProperty(name="Angle", default=45.0, soft_min=-180.0, soft_max=180.0,
                           description="Angle from line A to line B, counter-clockwise")
    constraint_name: StringProperty(name="Name", default="")

    def invoke(self, context, event):
        lines = [it.name for it in context.active_object.data.constrained_unwrap.constraints
                 if it.type == "line"]
        if not self.a and len(lines) >= 1:
            self.a = lines[-2] if len(lines) >= 2 else lines[0]
        if not self.b and len(lines) >= 2:
            self.b = lines[-1]
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        store = context.active_object.data.constrained_unwrap
        layout.prop_search(self, "a", store, "constraints")
        layout.prop_search(self, "b", store, "constraints")
        layout.prop(self, "relation")
        if self.relation == 'ANGLE':
            layout.prop(self, "degrees")

    def run(self, context, mesh):
        if not self.a or not self.b or self.a == self.b:
            raise UnwrapError("choose two different straight-line constraints (A and B)")
        (_, line_a), (_, line_b) = _find(mesh, self.a), _find(mesh, self.b)
        for line in (line_a, line_b):
            if line.type != "line":
                raise UnwrapError(f"'{line.name}' is a {storage.TYPE_LABELS[line.type]} "
                                  "constraint: angles relate straight lines only")
        degrees = {"PARALLEL": 0.0, "PERPENDICULAR": 90.0}.get(self.relation, self.degrees)
        name = storage.unique_name(mesh, self.constraint_name or
                                   f"{self.relation.title()} {line_a.name}/{line_b.name}")
        lines = [storage.read_item(mesh, line_a), storage.read_item(mesh, line_b)]
        angle = Constraint(type="angle", name=name, a=line_a.name, b=line_b.name,
                           degrees=degrees)
        notes = storage.validate(mesh, lines + [angle])
        storage.add_constraint(mesh, "angle", name, a=line_a.attribute, b=line_b.attribute,
                               degrees=degrees)
        extra = f" ({'; '.join(notes)})" if notes else ""
        return f"'{line_b.name}' at {degrees:g}° from '{line_a.name}' ('{name}'){extra}"


RECTANGLE_SOURCES = [
    ("SELECTION", "Selected Loop", "Split the selected edge loop into four sides at its "
                                   "corners, labelled by UV position (lowest V is bottom)"),
    ("CONSTRAINTS", "Four Constraints", "Use four chain constraints as bottom, right, top, "
                                        "left (they become the rectangle's sides)"),
]


SIDE_ITEMS = [(s.upper(), s.capitalize(), f"Add the selected boundary chains to the "
                f"rectangle's {s} side") for s in ("bottom", "right", "top", "left")]


class UV_OT_cu_mark_rectangle_side(_EditMeshOperator, bpy.types.Operator):
    """Add the selected boundary chains to one side of a rectangle (paper ch. 8.4): a side may
    be several chains, the boundary between them stays free inside the rectangle"""
    bl_idname = "uv.cu_mark_rectangle_side"
    bl_label = "Mark Rectangle Side"

    side: EnumProperty(name="Side", items=SIDE_ITEMS, default="BOTTOM")
    constraint_name: StringProperty(
        name="Rectangle", default="",
        description="The rectangle to add to (default: the active list entry when it is a "
                    "rectangle, else a new one)")

    def run(self, context, mesh):
        mask = _chain_edges(mesh, self.uv_sel)
        store = mesh.constrained_unwrap
        item = None
        if self.constraint_name:
            item = next((it for it in store.constraints if it.name == self.constraint_name),
                        None)
        elif 0 <= store.active_index < len(store.constraints) and \
                store.constraints[store.active_index].type == "rectangle":
            item = store.constraints[store.active_index]
        if item is not None and item.type != "rectangle":
            raise UnwrapError(f"'{item.name}' is a {storage.TYPE_LABELS[item.type]}, not a "
                              "rectangle")
        boundary = storage.boundary_edges(mesh)
        if (mask & ~boundary).any():
            k = int(np.flatnonzero(mask & ~boundary)[0])
            raise UnwrapError(f"edge {k} is not on the mesh boundary: a rectangle's side "
                              "chains are boundary chains")
        k_side = [s[0] for s in SIDE_ITEMS].index(self.side)
        if item is None:
            empty = np.zeros(len(mesh.edges), dtype=bool)
            sides = [mask if k == k_side else empty for k in range(4)]
            item = storage.add_constraint(mesh, "rectangle",
                                          self.constraint_name or "Rectangle", sides=sides)
        else:
            prop = storage.SIDE_PROPERTIES[k_side]
            taken = np.zeros(len(mesh.edges), dtype=bool)
            for p in storage.SIDE_PROPERTIES:
                if p != prop:
                    taken |= storage.read_mask(mesh, getattr(item, p), "EDGE")
            if (mask & taken).any():
                raise UnwrapError(f"edge {int(np.flatnonzero(mask & taken)[0])} is already on "
                                  f"another side of '{item.name}'")
            current = storage.read_mask(mesh, getattr(item, prop), "EDGE")
            storage.write_mask(mesh, getattr(item, prop), "EDGE", current | mask)
        store.active_index = next(k for k, it in enumerate(store.constraints)
                                  if it.name == item.name)
        label = self.side.lower()
        return (f"Rectangle '{item.name}': {int(mask.sum())} edges added to the {label} side")


class UV_OT_cu_mark_rectangle(_EditMeshOperator, bpy.types.Operator):
    """Mark four chains as the sides of a rectangle (bottom, right, top, left)"""
    bl_idname = "uv.cu_mark_rectangle"
    bl_label = "Mark Rectangle"

    source: EnumProperty(name="From", items=RECTANGLE_SOURCES, default="SELECTION")
    bottom: StringProperty(name="Bottom")
    right: StringProperty(name="Right")
    top: StringProperty(name="Top")
    left: StringProperty(name="Left")
    axis_aligned: BoolProperty(name="Axis Aligned", default=False,
                               description="Sides along U and V")
    constraint_name: StringProperty(name="Name", default="")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "source")
        if self.source == 'CONSTRAINTS':
            store = context.active_object.data.constrained_unwrap
            for side in ("bottom", "right", "top", "left"):
                layout.prop_search(self, side, store, "constraints")
        layout.prop(self, "axis_aligned")

    def run(self, context, mesh):
        name = storage.unique_name(mesh, self.constraint_name or "Rectangle")
        consumed = []
        if self.source == 'SELECTION':
            mask = _chain_edges(mesh, self.uv_sel)
            loop, closed = storage.order_chain(storage.edge_vertices(mesh)[mask], name)
            if not closed:
                raise UnwrapError(f"rectangle '{name}': the selected edges must form one "
                                  "closed loop")
            uv = storage.vertex_uvs(mesh)
            if uv is None:
                raise UnwrapError("the mesh has no UV map to tell bottom from top: unwrap "
                                  "first or mark from four constraints")
            positions = np.zeros(3 * len(mesh.vertices), dtype=np.float32)
            mesh.vertices.foreach_get("co", positions)
            paths = split_rectangle(loop, positions.reshape(-1, 3).astype(np.float64),
                                            uv, name)
            sides = [storage.path_mask(mesh, p) for p in paths]
        else:
            names = [self.bottom, self.right, self.top, self.left]
            if not all(names) or len(set(names)) != 4:
                raise UnwrapError("choose four different chain constraints: bottom, right, "
                                  "top, left")
            store = mesh.constrained_unwrap.constraints
            sides = []
            for n in names:
                k, item = _find(mesh, n)
                if item.type not in ("line", "keep_shape"):
                    raise UnwrapError(f"'{n}' is a {storage.TYPE_LABELS[item.type]}: "
                                      "rectangle sides are open chains (Straight or Keep "
                                      "Shape)")
                users = [it.name for it in store if it.type == "angle"
                         and item.attribute in (it.a, it.b)]
                if users:
                    raise UnwrapError(f"line '{n}' is used by angle '{users[0]}': remove "
                                      "the angle first")
                sides.append(storage.read_mask(mesh, item.attribute, "EDGE"))
                consumed.append(n)
            ev = storage.edge_vertices(mesh)
            paths = [storage.order_path(ev[s], f"{name} ({side} side)")
                     for s, side in zip(sides, ("bottom", "right", "top", "left"))]
        paths = storage.orient_sides(paths, name)
        rect = Constraint(type="rectangle", name=name, sides=paths,
                          axis_aligned=self.axis_aligned)
        notes = storage.validate(mesh, [rect])
        storage.add_constraint(mesh, "rectangle", name, sides=sides,
                               axis_aligned=self.axis_aligned)
        for n in consumed:
            k, _ = _find(mesh, n)
            storage.remove_constraint(mesh, k)
        store = mesh.constrained_unwrap.constraints
        store_index = next(k for k, it in enumerate(store) if it.name == name)
        mesh.constrained_unwrap.active_index = store_index
        extra = f", replacing {', '.join(consumed)}" if consumed else ""
        extra += f" ({'; '.join(notes)})" if notes else ""
        lengths = "/".join(str(len(p) - 1) for p in paths)
        return f"Marked Rectangle '{name}': sides of {lengths} edges{extra}"


def _target_index(mesh, index: int) -> int:
    store = mesh.constrained_unwrap
    k = store.active_index if index < 0 else index
    if not 0 <= k < len(store.constraints):
        raise UnwrapError("no constraint chosen: the mesh has "
                          f"{len(store.constraints)} constraints")
    return k


class UV_OT_cu_select_members(_EditMeshOperator, bpy.types.Operator):
    """Select the edges, faces or vertex of a constraint (replacing the selection)"""
    bl_idname = "uv.cu_select_members"
    bl_label = "Select Members"

    index: IntProperty(name="Index", default=-1, description="Constraint (-1: the active one)")

    def run(self, context, mesh):
        k = _target_index(mesh, self.index)
        item = mesh.constrained_unwrap.constraints[k]
        domain = storage.DOMAINS[item.type]
        if item.type == "angle":
            store = mesh.constrained_unwrap.constraints
            lines = [it for it in store if it.attribute in (item.a, item.b)]
            edges = np.zeros(len(mesh.edges), dtype=bool)
            for line in lines:
                edges |= storage.member_edges(mesh, line)
            storage.select_members(mesh, edges=edges)
            return f"Selected the {int(edges.sum())} edges of the lines of '{item.name}'"
        if domain in ("", "EDGE"):
            edges = storage.member_edges(mesh, item)
            storage.select_members(mesh, edges=edges)
            return f"Selected {int(edges.sum())} edges of '{item.name}'"
        mask = storage.read_mask(mesh, item.attribute, domain)
        if mask is None:
            raise UnwrapError(f"'{item.name}': its member attribute '{item.attribute}' is "
                              "missing from the mesh")
        if domain == "FACE":
            storage.select_members(mesh, faces=mask)
            return f"Selected {int(mask.sum())} faces of '{item.name}'"
        storage.select_members(mesh, vertices=mask)
        return f"Selected the vertex of '{item.name}'"


class UV_OT_cu_remove(_EditMeshOperator, bpy.types.Operator):
    """Remove a constraint and its mesh attributes (angles on a removed line go too)"""
    bl_idname = "uv.cu_remove"
    bl_label = "Remove Constraint"

    index: IntProperty(name="Index", default=-1, description="Constraint (-1: the active one)")

    def run(self, context, mesh):
        removed = storage.remove_constraint(mesh, _target_index(mesh, self.index))
        return "Removed " + ", ".join(f"'{n}'" for n in removed)


class UV_OT_cu_clear_all(_EditMeshOperator, bpy.types.Operator):
    """Remove every constraint of the active mesh and their attributes"""
    bl_idname = "uv.cu_clear_all"
    bl_label = "Clear All Constraints"

    def run(self, context, mesh):
        return f"Removed {storage.clear_constraints(mesh)} constraints"


classes = (UV_OT_cu_mark_straight, UV_OT_cu_mark_circle, UV_OT_cu_mark_keep_shape,
           UV_OT_cu_mark_keep_region, UV_OT_cu_relate, UV_OT_cu_mark_rectangle,
           UV_OT_cu_mark_rectangle_side,
           UV_OT_cu_select_members, UV_OT_cu_remove, UV_OT_cu_clear_all)
MARK_OPERATORS = classes[:7]


class UV_MT_cu_constraints(bpy.types.Menu):
    bl_idname = "UV_MT_cu_constraints"
    bl_label = "Constraints"

    def draw(self, context):
        layout = self.layout
        for cls in classes:
            layout.operator(cls.bl_idname)
        from . import gridify
        layout.separator()
        for idname in gridify.MENU_IDS:
            layout.operator(idname)


def menu_func(self, context):
    self.layout.menu(UV_MT_cu_constraints.bl_idname)


def context_menu_func(self, context):
    """The mark operators in the UV editor's right-click menu, where Blender's own Mark
    Seam and Pin are."""
    layout = self.layout
    layout.separator()
    for cls in MARK_OPERATORS:
        layout.operator(cls.bl_idname)


_menus = ("VIEW3D_MT_uv_map", "IMAGE_MT_uvs")
_context_menus = ("IMAGE_MT_uvs_context_menu",)


def register():
    registration.register(classes + (UV_MT_cu_constraints,), _menus, menu_func)
    registration.register((), _context_menus, context_menu_func)


def unregister():
    registration.unregister((), _context_menus, context_menu_func)
    registration.unregister(classes + (UV_MT_cu_constraints,), _menus, menu_func)
