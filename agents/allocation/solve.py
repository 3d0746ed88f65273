"""``solve(problem, solver=...)``: one interface over every allocation solver."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.allocation import solvers
from agents.allocation.problem import AllocationError, AllocationProblem
from transport.units import mw_to_dbm

SOLVER_NAMES: tuple[str, ...] = ("paper", "exact", "reference", "global", "uniform", "random")


@dataclass(frozen=True)
class AllocationResult:
    """What a solver returns (always integer blocks and exactly feasible powers).

    Attributes:
        power_mw, power_dbm: per-helper transmit power (M,).
        rbs: integer resource blocks (M,), sum = w_T, each >= w_min.
        objective: the problem's objective at (rbs, power) (``sum``: sum_i R w_i q_i^2 / P_i,
            P in mW; ``ee``: sum zeta / sum (P / q), P in mW).
        throughput: sum_i zeta_i (bit/s); energy: sum_i E_i (J; inf if a helper's
            delta_Er is 1).
        delta_er: per-helper total error.
        status: ``converged`` / ``max_iter`` (paper), ``local_optimum`` (reference),
            ``optimal_grid`` (global), ``optimal`` / ``bounded`` (exact: its certified bound
            within 1e-9 of the value, or not), ``baseline`` (uniform, random).
        iterations: Dinkelbach iterations (paper), SLSQP iterations (reference), DP solves
            (global), 0 (baselines).
        time_s, solver, objective_name, info (``unreachable``: helpers with delta_Er > 0.999).
        bound: a certified upper bound on the objective (``exact``), else None.
    """

    power_mw: np.ndarray
    power_dbm: np.ndarray
    rbs: np.ndarray
    objective: float
    throughput: float
    energy: float
    delta_er: np.ndarray
    status: str
    iterations: int
    time_s: float
    solver: str
    objective_name: str
    info: dict[str, Any] = field(default_factory=dict)
    bound: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The CLI's JSON (non-finite numbers become null)."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "power_dbm": [num(x) for x in self.power_dbm],
            "power_mw": [num(x) for x in self.power_mw],
            "rbs": [int(x) for x in self.rbs],
            "objective": num(self.objective),
            "throughput": num(self.throughput),
            "energy": num(self.energy),
            "status": self.status,
            "time_ms": round(self.time_s * 1e3, 4),
            "solver": self.solver,
            "iterations": self.iterations,
            "objective_name": self.objective_name,
            "delta_er": [num(x) for x in self.delta_er],
            "bound": None if self.bound is None else num(self.bound),
        }


def solve(
    problem: AllocationProblem,
    solver: str = "paper",
    *,
    rng: np.random.Generator | None = None,
    **options: Any,
) -> AllocationResult:
    """Allocate blocks and power.

    Args:
        problem: a validated instance.
        solver: one of ``SOLVER_NAMES``.
        rng: the caller's seeded generator (``random``; ``reference``'s extra starts).
        options: solver options (``paper``: tol, eps, max_inner, max_outer, j0 (FW step
            2/(j + j0 + 2), 0 = Algorithm 1), starts ("uniform" = Algorithm 1, "bounds",
            "grid"); ``reference``: starts (int); ``global``: grid_points; ``exact``: grid, tol).

    Raises:
        AllocationError: unknown solver, or ``random`` without a generator.
    """
    if not isinstance(problem, AllocationProblem):
        raise AllocationError("problem: expected an AllocationProblem (AllocationProblem.create)")
    if solver not in SOLVER_NAMES:
        raise AllocationError(f"solver: {solver!r}; allowed {', '.join(SOLVER_NAMES)}")
    if solver == "random" and rng is None:
        raise AllocationError("solver 'random': pass rng=np.random.default_rng(seed)")
    t0 = time.perf_counter()
    if solver == "paper":
        w, pw, status, iters, info = solvers.solve_paper(problem, **options)
    elif solver == "reference":
        w, pw, status, iters, info = solvers.solve_reference(problem, rng, **options)
    elif solver == "global":
        w, pw, status, iters, info = solvers.solve_global(problem, **options)
    elif solver == "exact":
        w, pw, status, iters, info = solvers.solve_exact(problem, **options)
    elif solver == "uniform":
        w, pw, status, iters, info = solvers.solve_uniform(problem)
    else:
        w, pw, status, iters, info = solvers.solve_random(problem, rng)
    rbs = solvers.largest_remainder(w, problem.w_floor, problem.w_T)
    # a helper without blocks sends nothing: its power goes to the bound (objective unchanged)
    power = solvers.feasible_power(problem, np.where(rbs == 0, problem.p_min_mw, pw))
    elapsed = time.perf_counter() - t0
    bad = problem.violation(rbs, power)
    if bad is not None:  # a bug, never the user's input
        raise AssertionError(f"solver {solver} returned an infeasible allocation: {bad}")
    ev = problem.evaluate(rbs, power)
    unreachable = [int(i) for i in np.flatnonzero(ev.delta_er > 0.999)]
    if unreachable:
        info["unreachable"] = unreachable
    return AllocationResult(
        power,
        mw_to_dbm(power),
        rbs,
        ev.objective,
        ev.throughput,
        ev.energy_j,
        ev.delta_er,
        status,
        int(iters),
        elapsed,
        solver,
        problem.objective,
        info,
        info.get("bound"),
    )
