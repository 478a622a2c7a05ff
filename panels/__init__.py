"""Blender UI panels and the scene settings they show."""
from . import constraints, sidebar, texel

_modules = [sidebar, constraints, texel]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
