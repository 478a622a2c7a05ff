"""pipeline: the shared residual summary of the operators and the batch (pure)."""
from constrained_unwrap.pipeline import residual_summary


def r(name, residual, satisfied=True):
    return {"name": name, "type": "line", "residual": residual, "satisfied": satisfied}


def test_summary_names_the_worst_and_caps_the_unsatisfied():
    assert residual_summary([]) == ""
    assert residual_summary([r("a", 2.1e-9)]) == ", 1 constraint, worst residual 2.10e-09 (a)"
    many = [r(f"c{k}", 10.0 ** -k, satisfied=k > 6) for k in range(1, 10)]
    assert residual_summary(many) == (
        ", 9 constraints, worst residual 1.00e-01 (c1), not satisfied: c1, c2, c3, c4, c5 "
        "and 1 more")


def test_a_residual_that_is_not_finite_is_the_worst():
    # the batch's JSON null and a NaN from the operators' solutions
    assert residual_summary([r("a", 0.5), r("b", None, False)]) == (
        ", 2 constraints, worst residual n/a (b), not satisfied: b")
    assert "worst residual nan (b)" in residual_summary([r("a", 0.5), r("b", float("nan"))])
