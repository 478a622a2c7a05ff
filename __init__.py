"""Constrained Unwrap: UV unwrapping with geometric constraints.

The package root is the Blender extension. Everything that needs Blender (`bpy`) is imported
inside :func:`register`, so ``constrained_unwrap.solvers`` and ``constrained_unwrap.constraints``
import (and are tested) without Blender.
"""

# Ordered list of UI modules; registered in order, unregistered in reverse.
_ui_modules = []


def register():
    global _ui_modules
    from . import operators, overlay, panels
    from .bridge import constraint_storage
    # constraint storage first: operators, panels and the overlay use the Mesh property
    _ui_modules = [constraint_storage, operators, panels, overlay]
    for module in _ui_modules:
        module.register()
    # once per session: which factorization backend runs, and why CHOLMOD does not if so
    from .solvers.linalg import describe_backend
    print(f"Constrained Unwrap: {describe_backend()}")


def unregister():
    for module in reversed(_ui_modules):
        module.unregister()
