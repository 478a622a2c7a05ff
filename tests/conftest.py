"""Fixtures shared by several test files."""
import pytest


@pytest.fixture
def cholmod_calls(monkeypatch):
    """{"symbolic": n, "numeric": m}: the CHOLMOD analyses and numeric factorizations made
    while the test runs (cvxopt.cholmod wrapped; needs cvxopt)."""
    cm = pytest.importorskip("cvxopt.cholmod")
    calls = {"symbolic": 0, "numeric": 0}

    def counted(name, function):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return function(*args, **kwargs)
        return wrapper
    monkeypatch.setattr(cm, "symbolic", counted("symbolic", cm.symbolic))
    monkeypatch.setattr(cm, "numeric", counted("numeric", cm.numeric))
    return calls


@pytest.fixture
def scene():
    """An empty factory scene with the add-on registered (unregistered after, back in Object
    Mode); files with their own set-up define their own `scene`."""
    import bpy
    import constrained_unwrap
    bpy.ops.wm.read_factory_settings(use_empty=True)
    constrained_unwrap.register()
    yield bpy.context.scene
    if bpy.context.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    constrained_unwrap.unregister()
