"""Blender operators (thin): the unwrap, marking / managing constraints, enforcing them on
the current layout, ARAP handles, fitting a trimmed surface to a patch, and texel density
and trims."""
from . import constraints, enforce, handles, surface, texel, unwrap

_modules = [unwrap, constraints, enforce, handles, surface, texel]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
