"""Blender operators (thin): the unwrap, marking / managing constraints, enforcing them on
the current layout, and ARAP handles."""
from . import constraints, enforce, handles, unwrap

_modules = [unwrap, constraints, enforce, handles]


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
