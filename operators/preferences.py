"""Add-on preferences: an optional keymap for the unwrap, marking a straight line and the
ARAP handles (off by default: the keys may clash with a user's own; once on, they can be
changed under Preferences > Keymap like any other add-on key)."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty

# the add-on's module name: "constrained_unwrap", or "bl_ext.<repository>.constrained_unwrap"
# when installed as an extension; AddonPreferences are found by it
ADDON = __package__.rpartition(".")[0]

# (keymap name, space type, operator, key, modifiers): the UV editor's keys and the same
# unwrap key in the 3D viewport's Edit Mode ("Mesh")
KEYS = (
    ("UV Editor", 'EMPTY', "uv.constrained_unwrap", 'U', {"shift": True, "alt": True}),
    ("UV Editor", 'EMPTY', "uv.cu_mark_straight", 'L', {"shift": True, "alt": True}),
    ("UV Editor", 'EMPTY', "uv.cu_arap_handles", 'H', {"shift": True, "alt": True}),
    ("Mesh", 'EMPTY', "uv.constrained_unwrap", 'U', {"shift": True, "alt": True}),
)

_added: list = []          # (keymap, keymap item) pairs this add-on created


def keymap_enabled() -> bool:
    return bool(_added)


def enable_keymap() -> int:
    """Add the KEYS to the add-on key configuration (once); returns how many are active.
    Without an add-on key configuration (some background runs) nothing is added."""
    if _added:
        return len(_added)
    kc = bpy.context.window_manager.keyconfigs.addon
    if kc is None:
        return 0
    for name, space, idname, key, mods in KEYS:
        km = kc.keymaps.new(name=name, space_type=space)
        _added.append((km, km.keymap_items.new(idname, key, 'PRESS', **mods)))
    return len(_added)


def disable_keymap() -> None:
    """Remove exactly the items ``enable_keymap`` added (the user's own stay)."""
    while _added:
        km, kmi = _added.pop()
        if kmi in km.keymap_items.values():
            km.keymap_items.remove(kmi)


def _use_keymap_update(self, context):
    if self.use_keymap:
        enable_keymap()
    else:
        disable_keymap()


class CU_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    use_keymap: BoolProperty(
        name="Keyboard Shortcuts", default=False, update=_use_keymap_update,
        description="Shift+Alt+U: Constrained Unwrap (UV editor and 3D viewport Edit Mode); "
                    "Shift+Alt+L: Mark Straight; Shift+Alt+H: ARAP Handles (UV editor)")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "use_keymap")
        if self.use_keymap:
            col = layout.column(align=True)
            for name, _, idname, key, _ in KEYS:
                col.label(text=f"{name}: Shift+Alt+{key}  {idname}")


def preferences():
    """This add-on's preferences, or None when it was registered without being enabled as an
    add-on (``constrained_unwrap.register()`` from a script or test)."""
    addon = bpy.context.preferences.addons.get(ADDON)
    return None if addon is None else addon.preferences


def register():
    bpy.utils.register_class(CU_AddonPreferences)
    prefs = preferences()
    if prefs is not None and prefs.use_keymap:
        enable_keymap()


def unregister():
    disable_keymap()
    bpy.utils.unregister_class(CU_AddonPreferences)
