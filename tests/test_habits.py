"""Blender habits (bpy module, background): the mark operators in the UV editor's context
menu, the optional keymap (off by default, added only when enabled, removed on unregister),
ARAP Handles as a UV editor tool, the operator's automatic seams."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytestmark = pytest.mark.blender

import constrained_unwrap  # noqa: E402
from constrained_unwrap.operators import preferences  # noqa: E402

from meshgen import stored_uv  # noqa: E402
from test_operator import _nonmanifold, edit, make_object, report  # noqa: E402

OURS = {"uv.constrained_unwrap", "uv.cu_mark_straight", "uv.cu_arap_handles"}


def our_key_items():
    """(keymap, operator, key, shift, alt) of every add-on key item naming our operators."""
    kc = bpy.context.window_manager.keyconfigs.addon
    names = {name for name, *_ in preferences.KEYS}   # not the tool's own keymap
    return sorted((km.name, k.idname, k.type, k.shift, k.alt)
                  for km in kc.keymaps if km.name in names
                  for k in km.keymap_items if k.idname in OURS)


def tool_key_items():
    kc = bpy.context.window_manager.keyconfigs.addon
    km = kc.keymaps.get("Image Editor Tool: Uv, ARAP Handles")
    return [] if km is None else [k.idname for k in km.keymap_items]


class _Recorder:
    """A stand-in for a menu's ``self``: records what the draw function adds."""

    def __init__(self):
        self.calls = []
        self.layout = self

    def separator(self):
        self.calls.append("---")

    def operator(self, idname, **kw):
        self.calls.append(idname)


def test_mark_operators_in_the_uv_context_menu(scene):
    from constrained_unwrap.operators.constraints import MARK_OPERATORS, context_menu_func
    menu = bpy.types.IMAGE_MT_uvs_context_menu
    assert context_menu_func in menu._dyn_ui_initialize()
    rec = _Recorder()
    context_menu_func(rec, bpy.context)
    assert rec.calls == ["---"] + [cls.bl_idname for cls in MARK_OPERATORS]
    assert "uv.cu_mark_straight" in rec.calls and "uv.cu_mark_rectangle" in rec.calls
    for idname in rec.calls[1:]:                   # every entry is a registered operator
        group, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, group), name)
    constrained_unwrap.unregister()
    assert context_menu_func not in menu._dyn_ui_initialize()
    constrained_unwrap.register()


def test_keymap_only_when_enabled_and_removed_on_unregister(scene):
    assert our_key_items() == []                   # off by default
    assert preferences.enable_keymap() == len(preferences.KEYS)
    assert preferences.enable_keymap() == len(preferences.KEYS)   # once only
    assert our_key_items() == sorted([
        ("Mesh", "uv.constrained_unwrap", "U", True, True),
        ("UV Editor", "uv.constrained_unwrap", "U", True, True),
        ("UV Editor", "uv.cu_arap_handles", "H", True, True),
        ("UV Editor", "uv.cu_mark_straight", "L", True, True)])
    preferences.disable_keymap()
    assert our_key_items() == []
    preferences.enable_keymap()
    constrained_unwrap.unregister()
    assert our_key_items() == [] and not preferences.keymap_enabled()
    constrained_unwrap.register()


def test_keymap_through_the_addon_preferences():
    """Enabled as an add-on, the preference switches the keys on and off; disabling the
    add-on removes them; enabling it again with the preference on brings them back."""
    import addon_utils
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(preferences.ADDON, default_set=True)
    try:
        prefs = preferences.preferences()
        assert prefs is not None and prefs.use_keymap is False and our_key_items() == []
        prefs.use_keymap = True
        assert len(our_key_items()) == len(preferences.KEYS)
        prefs.use_keymap = False
        assert our_key_items() == []
        prefs.use_keymap = True
        addon_utils.disable(preferences.ADDON, default_set=False)
        assert our_key_items() == []
        addon_utils.enable(preferences.ADDON, default_set=False)
        assert len(our_key_items()) == len(preferences.KEYS)
    finally:
        addon_utils.disable(preferences.ADDON, default_set=True)
    assert our_key_items() == []


def _uv_tools():
    from bl_ui.space_toolsystem_common import ToolDef, ToolSelectPanelHelper
    cls = ToolSelectPanelHelper._tool_class_from_space_type('IMAGE_EDITOR')

    def flat(seq):
        for t in seq:
            if isinstance(t, ToolDef):
                yield t
            elif isinstance(t, tuple):
                yield from flat(t)
    return {t.idname: t for t in flat(cls._tools['UV'])}


def test_arap_handles_tool_registered_and_removed(scene):
    tool = _uv_tools().get("constrained_unwrap.arap_handles")
    assert tool is not None and tool.label == "ARAP Handles"
    km = bpy.context.window_manager.keyconfigs.addon.keymaps[
        "Image Editor Tool: Uv, ARAP Handles"]
    drag = km.keymap_items[0]
    assert (drag.idname, drag.type, drag.value) == ("uv.cu_arap_handles", 'LEFTMOUSE',
                                                    'CLICK_DRAG')
    assert drag.properties.release_confirm is True
    assert tool_key_items() == ["uv.cu_arap_handles", "uv.select", "uv.select"]
    constrained_unwrap.unregister()
    assert "constrained_unwrap.arap_handles" not in _uv_tools()
    assert tool_key_items() == []
    assert "builtin.transform" in _uv_tools()
    constrained_unwrap.register()


def test_release_confirms_only_a_tool_drag():
    from constrained_unwrap.operators.handles import TransformState
    tool = TransformState((0.5, 0.5), (0.5, 0.5), release_confirm=True)
    menu = TransformState((0.5, 0.5), (0.5, 0.5))
    assert tool.event("LEFTMOUSE", "RELEASE") == "CONFIRM"
    assert menu.event("LEFTMOUSE", "RELEASE") is None
    assert menu.event("LEFTMOUSE", "PRESS") == "CONFIRM"


def _sphere(name):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8)
    ob = bpy.context.active_object
    ob.name = name
    return ob


def _seams(ob):
    flags = np.zeros(len(ob.data.edges), dtype=bool)
    ob.data.edges.foreach_get("use_seam", flags)
    return flags


def test_automatic_seams_unwrap_a_closed_mesh(scene):
    ob = _sphere("ball")
    edit(ob)
    with pytest.raises(RuntimeError, match="closed"):
        bpy.ops.uv.constrained_unwrap()
    assert not _seams(ob).any()
    assert bpy.ops.uv.constrained_unwrap(auto_seams=True) == {'FINISHED'}
    bpy.ops.object.mode_set(mode='OBJECT')
    assert _seams(ob).any()
    uv = stored_uv(ob)
    assert uv.min() >= 0 and uv.max() <= 1
    assert report().startswith("ok: ")


def test_automatic_seams_taken_back_when_another_object_fails(scene):
    ball = _sphere("ball")
    bad = make_object(*_nonmanifold(), name="bad")
    edit(ball, bad)
    before = (stored_uv(ball).tobytes(), stored_uv(bad).tobytes())
    with pytest.raises(RuntimeError, match="bad: "):
        bpy.ops.uv.constrained_unwrap(auto_seams=True)
    bpy.ops.object.mode_set(mode='OBJECT')
    assert not _seams(ball).any()
    assert (stored_uv(ball).tobytes(), stored_uv(bad).tobytes()) == before


def test_modal_job_takes_automatic_seams_back_on_esc(scene):
    """The Esc path of the interactive unwrap (the job its timer steps): seams added when it
    started are removed again when it is abandoned, and kept when it is written."""
    from constrained_unwrap.operators.unwrap import ModalUnwrap
    from constrained_unwrap.unwrap import UnwrapSettings
    ob = _sphere("ball")
    edit(ob)
    job = ModalUnwrap(bpy.context, UnwrapSettings(), auto_seams=True)
    bpy.ops.object.mode_set(mode='OBJECT')
    assert _seams(ob).any()                       # cut at the start, in Object Mode
    bpy.ops.object.mode_set(mode='EDIT')
    job.step()
    job.close()
    bpy.ops.object.mode_set(mode='OBJECT')
    assert not _seams(ob).any()
    edit(ob)
    job = ModalUnwrap(bpy.context, UnwrapSettings(), auto_seams=True)
    while job.step() is not None:
        pass
    solutions = job.write(None, bpy.context)
    assert any("automatic seams" in w for w in solutions[0][1].warnings)
    bpy.ops.object.mode_set(mode='OBJECT')
    assert _seams(ob).any()
