"""Blender operators (thin): the unwrap, marking / managing constraints, enforcing them on
the current layout, ARAP handles, fitting a trimmed surface to a patch, the grid presets
(gridify, rectify, unfold along one axis), texel density and trims; the add-on preferences
(optional keymap) last, as their keys name these operators."""
from . import constraints, enforce, gridify, handles, preferences, surface, texel, unwrap

_modules = [unwrap, constraints, enforce, handles, surface, gridify, texel, preferences]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
