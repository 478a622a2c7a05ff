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
