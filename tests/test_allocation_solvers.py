"""Allocation solvers: exact feasibility, direct evaluation, FW gap, degenerate inputs, gaps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.allocation import (
    SOLVER_NAMES,
    AllocationError,
    AllocationProblem,
    largest_remainder,
    solve,
)
from agents.allocation.kernel import frank_wolfe_concave
from agents.allocation.solvers import _kernel_args
from transport.cv2x.paper import paper_energy_j, paper_throughput
from transport.units import mw_to_dbm


def _random(
    rng: np.random.Generator,
    m: int,
    combination: str = "paper",
    objective: str = "sum",
    w_min: int = 1,
) -> AllocationProblem:
    return AllocationProblem.create(
        distances_m=rng.uniform(10.0, 400.0, m),
        P_T_mw=float(rng.uniform(m * 1.0, m * 200.0)),
        w_T=int(rng.integers(m * w_min + 1, m * w_min + 40)),
        w_min=w_min,
        channel={"combination": combination},
        objective=objective,
    )


def _solve(p: AllocationProblem, solver: str, seed: int = 0):
    opts = {"starts": 2} if solver == "reference" else {}
    return solve(p, solver, rng=np.random.default_rng(seed), **opts)


@pytest.mark.parametrize("combination", ["paper", "independent"])
@pytest.mark.parametrize("objective", ["sum", "ee"])
def test_constraints_exact_and_objective_is_direct(combination: str, objective: str) -> None:
    rng = np.random.default_rng(1)
    for _ in range(6):
        p = _random(rng, int(rng.integers(1, 7)), combination, objective, int(rng.integers(0, 3)))
        for solver in SOLVER_NAMES:
            r = _solve(p, solver)
            assert p.violation(r.rbs, r.power_mw) is None
            assert r.rbs.dtype.kind == "i" and int(r.rbs.sum()) == p.w_T
            assert np.all(r.rbs >= p.w_min) and float(np.sum(r.power_mw)) <= p.P_T_mw
            assert np.all(r.power_mw >= p.p_min_mw) and np.all(r.power_mw <= p.p_max_mw)
            np.testing.assert_allclose(r.power_dbm, mw_to_dbm(r.power_mw))
            # direct evaluation with transport's throughput and energy (J, P in W)
            de = p.delta_er(r.power_mw)
            zeta = paper_throughput(p.R_ch, r.rbs, de)
            energy = paper_energy_j(r.power_dbm, p.T_s, de)
            if objective == "sum":
                direct = float(np.sum(zeta / energy)) * p.T_s / 1000.0
            else:
                direct = float(np.sum(zeta)) / float(np.sum(energy)) * p.T_s / 1000.0
            assert r.objective == pytest.approx(direct, rel=1e-12)
            assert r.throughput == pytest.approx(float(np.sum(zeta)), rel=1e-12)
            assert r.energy == pytest.approx(float(np.sum(energy)), rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 50.0), min_size=1, max_size=12),
    st.integers(0, 3),
    st.integers(0, 40),
)
def test_largest_remainder_keeps_every_constraint(w, w_min, extra) -> None:
    m = len(w)
    total = m * w_min + extra
    share = np.asarray(w) + 1e-3
    raw = w_min + share * (extra / np.sum(share))  # a relaxed point: >= w_min, sums to total
    out = largest_remainder(raw, w_min, total)
    assert int(out.sum()) == total and np.all(out >= w_min)
    assert np.all(np.abs(out - raw) < 1.0 + 1e-9)


def test_kernel_errors_match_transport() -> None:
    from agents.allocation.kernel import _errors

    for comb in ("paper", "independent"):
        for erf in ("exact", "taylor"):
            p = AllocationProblem.create(
                distances_m=[5.0, 80.0, 250.0, 600.0],
                P_T_mw=400.0,
                w_T=20,
                channel={"combination": comb, "erf": erf, "taylor_terms": 3, "CBR": 0.5},
                shadowing_db=[0.0, 2.0, -3.0, 1.0],
            )
            a = _kernel_args(p)
            pw = np.array([1.0, 10.0, 50.0, 199.0])
            q, dq = np.empty(4), np.empty(4)
            _errors(pw, a[0], a[1], a[2], a[3], a[4], a[5], q, dq)
            np.testing.assert_allclose(1.0 - q, p.delta_er(pw), rtol=0, atol=1e-12)
            h = 1e-6 * pw
            num = -(p.delta_er(pw + h) - p.delta_er(pw - h)) / (2 * h)
            np.testing.assert_allclose(dq, num, rtol=1e-5, atol=1e-12)


def test_frank_wolfe_gap_on_concave_case() -> None:
    # sum c_i w_i + a_i log P_i: concave; optimum w at argmax c, P_i = a_i P_T / sum a
    c = np.array([1.0, 3.0, 2.0])
    a = np.array([1.0, 2.0, 3.0])
    pmin, pmax = np.full(3, 1.0), np.full(3, 200.0)
    w0, p0 = np.full(3, 4.0), np.full(3, 20.0)
    w, pw, it, gap = frank_wolfe_concave(c, a, 1.0, 12.0, pmin, pmax, 120.0, w0, p0, 1e-3, 100000)
    assert gap <= 1e-3 and it < 100000
    np.testing.assert_allclose(w, [1.0, 10.0, 1.0], atol=1e-3)
    np.testing.assert_allclose(pw, a * 120.0 / a.sum(), rtol=2e-2)
    # and Algorithm 1's own inner loop reports its duality gap below tolerance
    p = AllocationProblem.create(distances_m=[20.0, 50.0, 90.0], P_T_mw=300.0, w_T=30)
    r = solve(p, "paper")
    assert r.status == "converged" and r.info["fw_gap"] <= 1e-4


def test_degenerate_inputs() -> None:
    with pytest.raises(AllocationError, match=r"P_T = 0 mW < sum of minimum powers"):
        AllocationProblem.create(distances_m=[50.0, 80.0], P_T_mw=0.0, w_T=10)
    with pytest.raises(AllocationError, match=r"w_T = 5 < sum of per-helper minimum blocks 6"):
        AllocationProblem.create(distances_m=[50.0, 80.0, 90.0], P_T_mw=100.0, w_T=5, w_min=2)
    # P_T = 0 with p_min = -inf is impossible: bounds must be finite; tiny p_min works
    p = AllocationProblem.create(distances_m=[50.0], P_T_mw=1e-6, w_T=4, p_min_dbm=-60.0)
    for solver in SOLVER_NAMES:
        r = _solve(p, solver)
        assert math.isfinite(r.objective) and r.rbs.tolist() == [4]
    # budget exactly M p_min: everyone at p_min
    p = AllocationProblem.create(distances_m=[50.0, 80.0], P_T_mw=2.0, w_T=6)
    for solver in SOLVER_NAMES:
        r = _solve(p, solver)
        np.testing.assert_allclose(r.power_mw, 1.0)
    # w_T = M w_min: the blocks are fixed
    p = AllocationProblem.create(distances_m=[50.0, 80.0, 90.0], P_T_mw=100.0, w_T=6, w_min=2)
    for solver in SOLVER_NAMES:
        assert _solve(p, solver).rbs.tolist() == [2, 2, 2]
    # M = 1 takes every block
    p = AllocationProblem.create(distances_m=[120.0], P_T_mw=100.0, w_T=9)
    for solver in SOLVER_NAMES:
        assert _solve(p, solver).rbs.tolist() == [9]


@pytest.mark.parametrize("combination", ["paper", "independent"])
@pytest.mark.parametrize("objective", ["sum", "ee"])
def test_helper_beyond_radio_range(combination: str, objective: str) -> None:
    p = AllocationProblem.create(
        distances_m=[40.0, 1e6],
        P_T_mw=100.0,
        w_T=10,
        channel={"combination": combination},
        objective=objective,
    )
    assert p.delta_sen(np.array([200.0, 200.0]))[1] == pytest.approx(1.0)
    for solver in SOLVER_NAMES:
        r = _solve(p, solver)
        assert np.all(np.isfinite(r.power_mw)) and math.isfinite(r.objective)
        assert not np.any(np.isnan(r.delta_er)) and math.isfinite(r.throughput)
        assert r.rbs[1] == 1 or solver in ("uniform", "random")
        if combination == "independent":
            assert r.info["unreachable"] == [1] and r.energy == math.inf
        if solver in ("paper", "global"):
            assert r.power_mw[1] == pytest.approx(1.0)  # no power wasted on it


def test_pure_paper_form_gives_one_helper_everything_at_min_power() -> None:
    rng = np.random.default_rng(3)
    for _ in range(5):
        p = _random(rng, 4, w_min=0)
        g, r = _solve(p, "global"), _solve(p, "paper")
        assert sorted(g.rbs.tolist())[:-1] == [0, 0, 0]  # linear in w: one helper takes all
        # delta_COL * delta_SEN: the optimum of throughput per energy is the minimum power
        np.testing.assert_allclose(g.power_mw, p.p_min_mw, rtol=1e-6)
        np.testing.assert_allclose(r.power_mw, p.p_min_mw, rtol=1e-3)
        # near-ties between helpers at p_min may split paper's blocks, at no cost
        assert r.objective >= g.objective * (1 - 1e-4)


@pytest.mark.parametrize("objective", ["sum", "ee"])
def test_paper_close_to_global_on_small_instances(objective: str) -> None:
    rng = np.random.default_rng(7)
    gaps = []
    for _ in range(25):
        p = _random(rng, int(rng.integers(1, 7)), "paper", objective)
        g, r = _solve(p, "global"), _solve(p, "paper")
        gaps.append((g.objective - r.objective) / g.objective)
        ref = _solve(p, "reference")
        assert ref.objective <= g.objective * (1 + 1e-6)
    assert np.mean(gaps) <= 0.005 and max(gaps) <= 0.02


def test_seeded_solvers_are_reproducible_and_need_a_generator() -> None:
    p = _random(np.random.default_rng(2), 5)
    a = solve(p, "random", rng=np.random.default_rng(11))
    b = solve(p, "random", rng=np.random.default_rng(11))
    assert a.rbs.tolist() == b.rbs.tolist()
    with pytest.raises(AllocationError, match="rng"):
        solve(p, "random")
    with pytest.raises(AllocationError, match="allowed"):
        solve(p, "magic")
    r1 = solve(p, "reference", rng=np.random.default_rng(5), starts=3)
    r2 = solve(p, "reference", rng=np.random.default_rng(5), starts=3)
    assert r1.power_mw.tolist() == r2.power_mw.tolist()
