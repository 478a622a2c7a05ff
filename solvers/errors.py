"""User-facing errors raised by solvers and the bridge.

Every error that can reach an artist derives from :class:`UnwrapError` and carries a message
that says what is wrong and what to do ("island has 0 boundary loops: mark seams"). Operators
and the batch command catch exactly this type; anything else is a bug and keeps its traceback.
"""


class UnwrapError(ValueError):
    """A problem with the input that the user can fix (bad mesh, bad selection, bad option)."""


class MeshError(UnwrapError):
    """The mesh (or an island of it) cannot be parameterized as given."""


class ConstraintError(UnwrapError):
    """Constraints that cannot be resolved or satisfied together (bad chain, contradiction).

    names : the constraints involved, in the order they are reported.
    """

    def __init__(self, message: str, names=()):
        super().__init__(message)
        self.names = tuple(names)


class ConstraintInputError(ConstraintError):
    """Constraints that do not fit the mesh they are given for (an index out of range, a
    chain that is not a path of mesh edges, a malformed file): bad input, not a failed solve.
    The batch command exits 2 for these."""


def listing(items, limit: int = 5) -> str:
    """'a, b, c' of the first `limit` items, then 'and k more': messages stay readable when
    sixty constraints or faces are involved."""
    items = [str(x) for x in items]
    head = ", ".join(items[:limit])
    return head if len(items) <= limit else f"{head} and {len(items) - limit} more"


def quoted(names, limit: int = 5) -> str:
    """"'a', 'b' and 3 more": constraint names for a message (`listing` of their reprs)."""
    return listing([repr(str(n)) for n in names], limit)


def contradiction(names, miss: float, n_pins: int = 0, exact: bool = False
                  ) -> ConstraintError:
    """The error for hard constraints whose rows cannot all hold: names them (capped), says
    how far the nearest layout is (`miss`, a fraction of the island's size) and what to do.
    n_pins: UV pins of the island (they may be part of the contradiction); exact: one of
    the constraints has mode exact (lengths that cannot close)."""
    names = list(names)
    what = "cannot all hold at once" + (" with the UV pins" if n_pins else "")
    advice = ["remove one of them", "make one soft (give it a weight)"]
    if n_pins:
        advice.append("unpin the UV vertices on them")
    if exact:
        advice.append("set mode similar (exact lengths that cannot close)")
    return ConstraintError(
        f"constraints {quoted(names)} {what}: the nearest layout still misses them by "
        f"{miss:.2g} of the island's size; {', '.join(advice[:-1])} or {advice[-1]}", names)


def collapse(names) -> ConstraintError:
    """The error for hard constraints that only hold when they shrink to a point."""
    names = list(names)
    return ConstraintError(
        f"constraints {quoted(names)} can only hold by shrinking to a point, so they "
        "contradict each other (angles that cannot close, one chain marked both line and "
        "circle, a rectangle side locked to another direction than the rectangle): remove "
        "one of them or make one soft (give it a weight)", names)


def non_finite(names, what: str = "positions") -> ConstraintError:
    """The error for a solve with constraints that produced NaN or infinite `what`."""
    names = sorted(set(names))
    return ConstraintError(f"the solve with constraints {quoted(names)} gave NaN or infinite "
                           f"{what}: they ask for a degenerate layout; remove or soften one of "
                           "them", names)
