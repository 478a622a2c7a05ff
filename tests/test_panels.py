"""The sidebar panels' draw code, run against a recording layout.

Background mode has no UI, so Blender never calls `draw`; this drives it directly with a
layout stand-in that checks every property and operator it is given against Blender's RNA, so a
misspelt property or operator fails here instead of in an artist's sidebar.
"""
import bpy
import numpy as np
import pytest

from test_operator import edit, grid, make_object  # noqa: F401

pytestmark = pytest.mark.blender


class Layout:
    """Records what a panel draws; every sub-layout is another recorder."""

    def __init__(self, log):
        self.log = log

    def _sub(self, *args, **kwargs):
        return Layout(self.log)

    column = row = box = split = column_flow = grid_flow = _sub

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no property {name!r}"
        self.log.append(("prop", name))

    def operator(self, idname, **kwargs):
        category, name = idname.split(".")
        assert getattr(getattr(bpy.ops, category), name).get_rna_type() is not None
        self.log.append(("operator", idname))
        return type("Props", (), {})()

    def template_list(self, list_type, list_id, data, prop, active_data, active_prop, **kw):
        assert hasattr(bpy.types, list_type)
        assert prop in data.bl_rna.properties and active_prop in active_data.bl_rna.properties
        self.log.append(("list", prop))

    def label(self, **kwargs):
        self.log.append(("label", kwargs.get("text", "")))

    def separator(self, **kwargs):
        pass

    def __setattr__(self, key, value):   # enabled, active, alignment, ...
        object.__setattr__(self, key, value)


@pytest.mark.parametrize("space", ["IMAGE", "VIEW3D"])
def test_panels_draw_their_settings_and_constraints(scene, space):
    from constrained_unwrap.bridge import constraint_storage
    ob = make_object(*grid())
    ev = constraint_storage.edge_vertices(ob.data)
    row = np.arange(1, 5) + 6                              # an interior row of the 5x4 grid
    constraint_storage.add_constraint(ob.data, "line", name="row",
                                      mask=np.isin(ev, row).all(axis=1))
    edit(ob)
    bpy.ops.uv.constrained_unwrap()
    store = ob.data.constrained_unwrap
    log = []
    for name in (f"{space}_PT_constrained_unwrap", f"{space}_PT_cu_constraints"):
        panel = getattr(bpy.types, name)
        assert panel.bl_space_type == ("IMAGE_EDITOR" if space == "IMAGE" else "VIEW_3D")
        fake = type("PanelSelf", (), {"layout": Layout(log)})()
        panel.draw(fake, bpy.context)
    props = {n for kind, n in log if kind == "prop"}
    assert {"method", "placement", "margin", "use_pins", "show_overlay"} <= props
    assert ("list", "constraints") in log
    assert ("operator", "uv.constrained_unwrap") in log
    assert any(kind == "label" and "island" in text for kind, text in log)    # last report
    assert any(kind == "label" and text == "Ok" for kind, text in log)        # its status
    assert len(store.constraints) == 1
    assert {"mode", "hard", "direction"} <= props                   # the active constraint
    assert any(kind == "label" and text == "row" for kind, text in log)   # its residual


def test_list_rows_mark_entries_whose_members_are_gone(scene):
    from constrained_unwrap.bridge import constraint_storage
    ob = make_object(*grid())
    ev = constraint_storage.edge_vertices(ob.data)
    constraint_storage.add_constraint(ob.data, "line", name="row",
                                      mask=np.isin(ev, np.arange(1, 5) + 6).all(axis=1))
    store = ob.data.constrained_unwrap
    item = store.constraints[0]
    ui_list = bpy.types.CU_UL_constraints

    class IconLayout(Layout):
        def _sub(self, *args, **kwargs):
            return IconLayout(self.log)
        column = row = box = split = _sub

        def label(self, **kwargs):
            self.log.append(("label", kwargs.get("icon", "NONE")))

    def labels():
        log = []
        ui_list.draw_item(None, bpy.context, IconLayout(log), store, item, 0, store,
                          "active_index")
        return [icon for kind, icon in log if kind == "label"]

    assert labels() == ["NONE"]
    ob.data.attributes.remove(ob.data.attributes[item.attribute])   # as after an undone mark
    assert labels() == ["ERROR"]
