"""Solvers: exact equals brute force, every selection is feasible, the paper solver's fallback."""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from agents.selection import SOLVER_NAMES, SelectionError, SelectionFallbackWarning, solve
from agents.selection.instances import random_instance

CARDS = ("at_most", "exactly")


def _instances(count: int, seed: int, objective: str, max_n: int = 11):
    rng = np.random.default_rng(seed)
    for i in range(count):
        n = int(rng.integers(1, max_n + 1))
        m = int(rng.integers(1, 6))
        card = CARDS[i % 2] if n >= m else "at_most"
        yield random_instance(
            rng,
            n,
            m,
            objective=objective,
            cardinality=card,
            delivery=bool(i % 3 == 0),
            gap_mean_m=float(rng.choice([5.0, 50.0, 300.0])),
        )


def _same(a: float, b: float) -> bool:
    return a == b or abs(a - b) <= 1e-9 * max(1.0, abs(b))


@pytest.mark.parametrize("objective", ["paper", "normalized"])
def test_exact_equals_brute_force_200(objective: str) -> None:
    for p in _instances(200, 10, objective):
        ex, bf = solve(p, "exact"), solve(p, "enumerate")
        assert _same(ex.objective, bf.objective), (p.n, p.M, p.cardinality)
        assert ex.status == "optimal"
        if math.isfinite(ex.objective):
            assert ex.lower_bound is not None
            assert ex.lower_bound <= ex.objective + 1e-12
            assert ex.objective - ex.lower_bound <= 1e-8 * max(1.0, abs(ex.objective))


def test_coverage_exact_and_greedy_against_brute_force() -> None:
    for p in _instances(60, 11, "coverage", max_n=9):
        ex, bf, gr = solve(p, "exact"), solve(p, "enumerate"), solve(p, "greedy")
        assert _same(ex.objective, bf.objective)
        assert ex.status == "optimal" and ex.upper_bound == pytest.approx(ex.objective)
        assert gr.objective >= (1 - 1 / math.e) * bf.objective - 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("objective", ["paper", "normalized"])
def test_exact_equals_brute_force_exhaustive(objective: str) -> None:
    for p in _instances(2000, 12, objective, max_n=14):
        assert _same(solve(p, "exact").objective, solve(p, "enumerate").objective)


def test_exact_scales_and_certifies() -> None:
    rng = np.random.default_rng(5)
    for card in CARDS:
        p = random_instance(rng, 200, 5, cardinality=card)
        r = solve(p, "exact")
        assert r.status == "optimal" and r.gap is not None and r.gap <= 1e-8
        assert r.time_s < 2.0  # generous here; the benchmark measures the floor


@pytest.mark.parametrize("objective", ["paper", "normalized", "coverage"])
def test_every_solver_is_feasible(objective: str) -> None:
    for p in _instances(6, 20 + len(objective), objective, max_n=8):
        for s in SOLVER_NAMES:
            if s == "paper" and objective == "coverage":
                with pytest.raises(SelectionError, match="paper"):
                    solve(p, s)
                continue
            r = solve(p, s, rng=np.random.default_rng(0))
            assert not math.isnan(r.objective)
            if s in ("all", "none"):
                assert r.feasible or r.status == "reference"
            else:
                assert r.feasible and p.is_feasible(r.mask), (s, p.n, p.M, p.cardinality)
            assert list(r.selected) == list(np.flatnonzero(r.mask))


def test_random_needs_a_generator_and_is_reproducible() -> None:
    p = random_instance(np.random.default_rng(0), 20, 3)
    with pytest.raises(SelectionError, match="Generator"):
        solve(p, "random")
    a = solve(p, "random", rng=np.random.default_rng(7))
    b = solve(p, "random", rng=np.random.default_rng(7))
    assert a.selected == b.selected and len(a.selected) == 3


def test_paper_solver_is_feasible_and_never_beats_exact() -> None:
    for p in _instances(8, 30, "normalized", max_n=9):
        r, ex = solve(p, "paper"), solve(p, "exact")
        assert p.is_feasible(r.mask) and r.status in ("feasible", "optimal")
        assert r.objective >= ex.objective - 1e-9 * max(1.0, abs(ex.objective))
        if r.lower_bound is not None:
            assert r.lower_bound <= ex.objective + 1e-5 * max(1.0, abs(ex.objective))


def test_forced_cvxpy_failure_falls_back_with_a_warning(monkeypatch) -> None:
    def broken(self, *args, **kwargs):
        raise cp.error.SolverError("forced failure")

    monkeypatch.setattr(cp.Problem, "solve", broken)
    p = random_instance(np.random.default_rng(4), 12, 3, cardinality="exactly")
    with pytest.warns(SelectionFallbackWarning, match="forced failure"):
        r = solve(p, "paper")
    assert r.status == "fallback" and r.lower_bound is None and p.is_feasible(r.mask)
    assert math.isfinite(r.objective)


def test_inaccurate_status_counts_as_failure(monkeypatch) -> None:
    def inaccurate(self, *args, **kwargs):
        self._status = cp.OPTIMAL_INACCURATE
        return 0.0

    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    p = random_instance(np.random.default_rng(4), 6, 2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = solve(p, "paper")
    assert r.status == "fallback"
    assert any(issubclass(w.category, SelectionFallbackWarning) for w in caught)


def test_snapshot_versus_interval() -> None:
    rng = np.random.default_rng(8)
    worse = 0
    for _ in range(20):
        p = random_instance(rng, 15, 3, cardinality="exactly", t1=21, dt_s=0.5)
        snap, full = solve(p, "exact", horizon="snapshot"), solve(p, "exact")
        assert snap.objective >= full.objective - 1e-9 * abs(full.objective)
        assert "objective_snapshot" in snap.info and snap.lower_bound is None
        worse += snap.objective > full.objective * (1 + 1e-9)
    assert worse > 0  # over a 10 s interval the snapshot choice stops being optimal


def test_unknown_solver_and_horizon() -> None:
    p = random_instance(np.random.default_rng(0), 3, 1)
    with pytest.raises(SelectionError, match="solver"):
        solve(p, "magic")
    with pytest.raises(SelectionError, match="horizon"):
        solve(p, "exact", horizon="later")
