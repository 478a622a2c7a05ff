"""Blender operators (thin): the unwrap, marking / managing constraints, enforcing them on
the current layout, ARAP handles, and fitting a trimmed surface to a patch."""
from . import constraints, enforce, gridify, handles, surface, unwrap

_modules = [unwrap, constraints, enforce, handles, surface, gridify]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
