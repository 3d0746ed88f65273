"""The certified allocator: gap 0 to exhaustive enumeration, bounds, floors, speed (not timed)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from agents.allocation import AllocationError, AllocationProblem, solve


def exhaustive(prob: AllocationProblem, grid: int) -> float:
    """Every integer block split (with the floors) x every combination of grid powers."""
    m = prob.m
    levels = np.geomspace(prob.p_min_mw, prob.p_max_mw, grid)  # (grid, M), the solver's grid
    levels[0], levels[-1] = prob.p_min_mw, prob.p_max_mw
    best = -np.inf
    combos = np.array(list(itertools.product(range(grid), repeat=m)))
    pw = levels[combos, np.arange(m)]  # (grid^M, M)
    ok = pw.sum(axis=1) <= prob.P_T_mw
    pw = pw[ok]
    floors = prob.w_floor
    for extra in itertools.product(range(prob.free_rbs + 1), repeat=m):
        if sum(extra) != prob.free_rbs:
            continue
        w = floors + np.array(extra)
        vals = [prob.evaluate(w, p).objective for p in pw]
        best = max(best, max(vals))
    return best


CASES = [
    (comb, obj, seed)
    for comb in ("paper", "independent")
    for obj in ("sum", "ee")
    for seed in range(3)
]


@pytest.mark.parametrize(("comb", "obj", "seed"), CASES)
def test_gap_zero_to_exhaustive_enumeration(comb, obj, seed):
    rng = np.random.default_rng(seed)
    m = 2 if seed < 2 else 3
    grid = 12 if m == 2 else 7
    floors = rng.integers(1, 3, m)
    prob = AllocationProblem.create(
        rng.uniform(100, 450, m),
        float(rng.uniform(1.2 * m, 30 * m)),  # often binding
        int(floors.sum() + rng.integers(1, 5)),
        channel={"combination": comb},
        objective=obj,
        w_floor=floors,
    )
    r = solve(prob, "exact", grid=grid, polish=False)
    ref = exhaustive(prob, grid)
    assert r.status == "optimal"
    assert r.objective == pytest.approx(ref, rel=1e-9, abs=0)
    assert r.bound >= r.objective * (1 - 1e-12)
    assert r.bound <= ref * (1 + 1e-9)


def test_exact_never_below_the_other_solvers_and_polish_only_improves():
    rng = np.random.default_rng(7)
    for _ in range(30):
        m = int(rng.integers(1, 8))
        prob = AllocationProblem.create(
            rng.uniform(10, 400, m),
            float(rng.uniform(m, 200 * m)),
            int(rng.integers(m + 1, 50)),
            channel={"combination": "independent"},
        )
        r = solve(prob, "exact")
        grid_only = solve(prob, "exact", polish=False)
        assert r.objective >= grid_only.objective * (1 - 1e-12)
        for other in ("paper", "uniform"):
            # the grid is 0.09 dB: a continuous solver may be ahead by a hair, never more
            assert solve(prob, other).objective <= r.objective * (1 + 1e-3), other


def test_payload_floors_hold():
    prob = AllocationProblem.create(
        [50.0, 200.0, 300.0],
        300.0,
        30,
        p_min_dbm=[0.0, 10.0, 15.0],
        w_floor=[12, 8, 1],
        channel={"combination": "independent"},
    )
    r = solve(prob, "exact")
    assert np.all(r.rbs >= [12, 8, 1]) and int(r.rbs.sum()) == 30
    assert np.all(r.power_dbm >= np.array([0.0, 10.0, 15.0]) - 1e-9)
    for s in ("paper", "uniform", "global"):
        rr = solve(prob, s)
        assert np.all(rr.rbs >= [12, 8, 1]), s
    with pytest.raises(AllocationError, match="minimum blocks"):
        AllocationProblem.create([50.0, 60.0], 100.0, 10, w_floor=[6, 6])
