"""The hindsight reference policies' subset search, the Holm correction, the effective-range
objective and the paper solver's start (small, synthetic: no episode)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.fusion import WorldDetections
from agents.selection import SelectionProblem, evaluate, solve
from agents.selection.objectives import effective_separable, normalized_separable
from mavsim.app.oracle import _ProbeStep, best_subset
from mavsim.app.reproduce.aggregate import comparisons
from mavsim.app.reproduce.stats import holm, paired_test


def _wd(xy, source):
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    return WorldDetections(
        xy, np.full(n, 1.7), np.full(n, 0.5), np.full(n, 0.8), np.full(n, source)
    )


def _steps():
    """Truth at 20..60 m; vehicle_1 sees two truths, vehicle_2 one truth and two phantoms,
    vehicle_3 only phantoms, vehicle_4 one truth."""
    truth = np.array([[20.0, 0.0], [30.0, 5.0], [40.0, -5.0], [50.0, 3.0], [60.0, -3.0]])
    received = {
        "vehicle_1": _wd([[30.0, 5.0], [40.0, -5.0]], 1),
        "vehicle_2": _wd([[50.0, 3.0], [45.0, 20.0], [70.0, 20.0]], 2),
        "vehicle_3": _wd([[35.0, 25.0], [55.0, 25.0]], 3),
        "vehicle_4": _wd([[60.0, -3.0]], 4),
    }
    st = _ProbeStep(
        k=5,
        own=_wd([[20.0, 0.0]], 0),
        received=received,
        truth_xy=truth,
        ignore_xy=np.zeros((0, 2)),
        ego_xy=np.zeros(2),
        decided=False,
        candidates=(),
    )
    return [st, st]


NAMES = ("vehicle_1", "vehicle_2", "vehicle_3", "vehicle_4")


def test_oracle_and_anti_oracle_bound_every_subset():
    best, f_best, how = best_subset(_steps(), NAMES, 2, "nms", maximise=True)
    worst, f_worst, _ = best_subset(_steps(), NAMES, 2, "nms", maximise=False)
    assert how == "exact"
    assert set(best) == {"vehicle_1", "vehicle_4"}
    assert "vehicle_3" in worst
    assert f_best > f_worst
    # greedy (forced by a tiny exact limit) agrees here
    import mavsim.app.oracle as oracle

    old = oracle.EXACT_MAX_SUBSETS
    try:
        oracle.EXACT_MAX_SUBSETS = 1
        _g, f_g, how_g = best_subset(_steps(), NAMES, 2, "nms", maximise=True)
    finally:
        oracle.EXACT_MAX_SUBSETS = old
    assert how_g == "greedy" and f_g <= f_best + 1e-12


def test_holm_adjusts_and_keeps_order():
    adj = holm({"a": 0.01, "b": 0.04, "c": 0.03, "d": None})
    assert adj["a"] == pytest.approx(0.03)
    assert adj["c"] == pytest.approx(0.06)
    assert adj["b"] == pytest.approx(0.06)  # running maximum
    assert adj["d"] is None
    t = paired_test([0.5, 0.6, 0.7, 0.55], [0.4, 0.45, 0.5, 0.5])
    assert t["mean"] == pytest.approx(0.125) and 0 < t["p"] < 0.05
    c = comparisons({"oracle": [0.6, 0.7, 0.65], "anti-oracle": [0.3, 0.35, 0.3]})
    assert list(c) == ["oracle - anti-oracle"] and c["oracle - anti-oracle"]["lo"] > 0


def _problem(objective: str) -> SelectionProblem:
    t = np.arange(3) * 1.0
    x = np.array([[30.0], [60.0], [120.0]]) + 25.0 * t[None, :]
    r = np.array([[300.0] * 3, [80.0] * 3, [60.0] * 3])
    return SelectionProblem.create(
        x=x,
        x0=25.0 * t,
        R=r,
        R_eff=np.minimum(r, 80.0),
        v=np.array([25.0, 25.0, 25.0]),
        camera={"e": 0.005, "r": 3.6e-3, "u": 13e-6, "z": 10.0, "Q": 0.0, "phi": 0.0},
        M=1,
        cardinality="exactly",
        objective=objective,
    )


def test_effective_range_does_not_reward_gaps_beyond_the_fog():
    p = _problem("effective")
    eff, norm = effective_separable(p), normalized_separable(_problem("normalized"))
    # in 80 m fog a 300 m gap and an 80 m gap see the same: equal range terms
    assert eff.rho[0] == pytest.approx(eff.rho[1])
    assert norm.rho[0] > 3 * norm.rho[1]
    assert math.isfinite(evaluate(p, np.array([True, False, False])))


def test_paper_solver_reports_whether_its_start_survived():
    res = solve(_problem("effective"), "paper")
    assert isinstance(res.info["start_survived"], bool)
