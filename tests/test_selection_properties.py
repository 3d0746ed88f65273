"""Property tests with degenerate inputs: a clear error or a valid answer, never NaN."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.selection import SelectionError, SelectionProblem, solve

CAMERA = {"e": 0.005, "r": 3.6e-3, "u": 13e-6, "z": 10.0, "Q": 0.0, "phi": 0.0}
FAST = ("exact", "enumerate", "greedy", "proximity", "min-velocity", "random", "all", "none")

big = st.sampled_from([0.0, 1.0, 1e3, 1e8, 1e9, 1e12, 1e300, -1.0, float("nan"), float("inf")])
val = st.one_of(st.floats(-1e3, 1e4, allow_nan=False), big)


@st.composite
def instances(draw):
    n = draw(st.integers(0, 6))
    t1 = draw(st.integers(1, 3))
    degenerate = draw(st.sampled_from(["none", "equal_speeds", "zero_ranges", "huge", "wild"]))
    x = draw(
        st.lists(st.lists(st.floats(0, 500), min_size=t1, max_size=t1), min_size=n, max_size=n)
    )
    r = draw(
        st.lists(st.lists(st.floats(0, 400), min_size=t1, max_size=t1), min_size=n, max_size=n)
    )
    v = draw(st.lists(st.floats(0, 40), min_size=n, max_size=n))
    if degenerate == "equal_speeds":
        v = [27.0] * n
    elif degenerate == "zero_ranges":
        r = [[0.0] * t1 for _ in range(n)]
    elif degenerate == "huge" and n:
        x[0][0] = draw(big)
        r[-1][-1] = draw(big)
    elif degenerate == "wild" and n:
        v[0] = draw(val)
    return {
        "x": x,
        "x0": [0.0] * t1,
        "R": r,
        "v": v,
        "camera": CAMERA,
        "M": draw(st.integers(-1, 8)),
        "cardinality": draw(st.sampled_from(["at_most", "exactly"])),
        "objective": draw(st.sampled_from(["paper", "normalized", "coverage"])),
    }


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(), st.sampled_from(FAST))
def test_clear_error_or_valid_answer(data, solver) -> None:
    try:
        p = SelectionProblem.from_dict(data)
    except SelectionError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    try:
        r = solve(p, solver, rng=np.random.default_rng(0))
    except SelectionError as exc:  # e.g. enumeration refused
        assert str(exc) and "\n" not in str(exc)
        return
    assert not math.isnan(r.objective)
    assert r.feasible or solver in ("all", "none")
    if p.objective == "coverage":
        assert 0.0 <= r.objective <= p.roi_m + 1e-6
    for b in (r.lower_bound, r.upper_bound):
        assert b is None or not math.isnan(b)
    if solver == "exact" and p.objective != "coverage":
        assert r.objective == solve(p, "enumerate").objective or math.isclose(
            r.objective, solve(p, "enumerate").objective, rel_tol=1e-9
        )


@settings(max_examples=15, deadline=None)
@given(instances())
def test_paper_solver_degenerate(data) -> None:
    data = {
        **data,
        "objective": "normalized" if data["objective"] == "coverage" else data["objective"],
    }
    try:
        p = SelectionProblem.from_dict(data)
    except SelectionError:
        return
    r = solve(p, "paper")
    assert r.feasible and not math.isnan(r.objective)


def test_n_zero_and_n_below_m() -> None:
    p = SelectionProblem.create(x=[], x0=[0.0, 1.0], R=[], v=[], camera=CAMERA, M=3)
    for s in FAST:
        r = solve(p, s, rng=np.random.default_rng(0))
        assert r.selected == () and math.isinf(r.objective)
    q = SelectionProblem.create(
        x=[[5.0], [9.0]], x0=[0.0], R=[[10.0], [20.0]], v=[20.0, 25.0], camera=CAMERA, M=5
    )
    assert len(solve(q, "random", rng=np.random.default_rng(1)).selected) == 2
    assert solve(q, "exact").feasible
