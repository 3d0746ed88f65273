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


FLOOR_CASES = [(comb, obj) for comb in ("paper", "independent") for obj in ("sum", "ee")]


@pytest.mark.parametrize(("comb", "obj"), FLOOR_CASES)
def test_gap_zero_with_payload_floors_per_helper(comb, obj):
    """Per-helper block and power floors (the payload allocation's form), budget binding."""
    rng = np.random.default_rng(11)
    m = 3
    p_floor = rng.uniform(0.0, 12.0, m).round(1)
    need = float(np.sum(10 ** (p_floor / 10)))
    prob = AllocationProblem.create(
        rng.uniform(150, 420, m),
        need * 1.6,
        9,
        p_min_dbm=p_floor,
        w_floor=[1, 3, 2],
        channel={"combination": comb},
        objective=obj,
    )
    r = solve(prob, "exact", grid=7, polish=False)
    ref = exhaustive(prob, 7)
    assert r.status == "optimal"
    assert r.objective == pytest.approx(ref, rel=1e-9, abs=0)
    assert r.bound <= ref * (1 + 1e-9)
    assert np.all(r.power_dbm >= p_floor - 1e-9) and np.all(r.rbs >= [1, 3, 2])


def continuous_reference(prob: AllocationProblem, points: int) -> float:
    """M = 2: every block split x a dense continuous power mesh (points^2), budget enforced."""
    lo, hi = prob.p_min_mw, prob.p_max_mw
    p0 = np.linspace(lo[0], hi[0], points)
    p1 = np.linspace(lo[1], hi[1], points)
    a, b = np.meshgrid(p0, p1, indexing="ij")
    pts = np.stack([a.ravel(), b.ravel()], axis=1)
    pts = pts[pts.sum(axis=1) <= prob.P_T_mw]
    best = -np.inf
    for x in range(prob.free_rbs + 1):
        w = prob.w_floor + np.array([x, prob.free_rbs - x])
        best = max(best, max(prob.evaluate(w, p).objective for p in pts))
    return best


@pytest.mark.parametrize(("comb", "obj"), FLOOR_CASES)
def test_continuous_bound_holds_over_a_dense_mesh(comb, obj):
    """The bound on the continuous problem is above every continuous point tried, the
    polished result and the continuous solvers', and not far above the grid optimum."""
    prob = AllocationProblem.create(
        [180.0, 330.0],
        30.0,
        6,
        channel={"combination": comb},
        objective=obj,
    )
    r = solve(prob, "exact")
    cb = r.info["continuous_bound"]
    assert cb >= continuous_reference(prob, 120) * (1 - 1e-12)
    assert cb >= r.objective * (1 - 1e-12)
    assert cb >= solve(prob, "reference", rng=np.random.default_rng(0)).objective
    assert r.info["continuous_gap"] < 0.1


def test_bound_stays_valid_when_the_node_limit_stops_the_search():
    rng = np.random.default_rng(3)
    prob = AllocationProblem.create(
        rng.uniform(150, 400, 3),
        12.0,
        6,
        channel={"combination": "independent"},
        objective="ee",
    )
    ref = exhaustive(prob, 9)
    for nodes in (1, 3, 4000):
        r = solve(prob, "exact", grid=9, polish=False, max_nodes=nodes)
        assert r.bound >= ref * (1 - 1e-12), nodes
        assert r.objective <= ref * (1 + 1e-12), nodes
        assert (r.status == "optimal") == (r.info["relative_gap"] <= 1e-9)
