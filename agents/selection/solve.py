"""``solve(problem, solver=...)``: one interface over every selection solver."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.selection import baselines
from agents.selection.coverage import Coverage, enumerate_coverage, exact_coverage, lazy_greedy
from agents.selection.exact import MAX_ENUM, enumerate_exact, solve_exact
from agents.selection.objectives import separable
from agents.selection.paper import solve_paper
from agents.selection.problem import SelectionError, SelectionProblem

SOLVER_NAMES: tuple[str, ...] = (
    "paper",
    "exact",
    "enumerate",
    "greedy",
    "random",
    "proximity",
    "min-velocity",
    "all",
    "none",
)
HORIZONS: tuple[str, ...] = ("interval", "snapshot")
REFERENCE = ("all", "none")


@dataclass(frozen=True)
class SelectionResult:
    """What a solver returns.

    Attributes:
        selected: 0-based indices of the selected helpers, ascending.
        mask: the same as a boolean vector (N,).
        objective: the objective at the selection, over the whole interval (+inf when the
            paper's f2 has no range to divide by).
        lower_bound: a certified lower bound (minimised objectives), else None.
        upper_bound: a certified upper bound (coverage, maximised), else None.
        status: ``optimal`` (certified), ``feasible`` (heuristic), ``fallback`` (paper solver
            without its SDP), ``node_limit`` (exact search stopped early), ``reference``
            (``all`` / ``none`` breaking the cardinality).
        iterations: Dinkelbach iterations, branch-and-bound nodes or gain evaluations.
        time_s: wall time of the solve.
        solver, objective_name, sense ("min" or "max"), horizon, feasible, info.
    """

    selected: tuple[int, ...]
    mask: np.ndarray
    objective: float
    lower_bound: float | None
    upper_bound: float | None
    status: str
    iterations: int
    time_s: float
    solver: str
    objective_name: str
    sense: str
    horizon: str
    feasible: bool
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def gap(self) -> float | None:
        """|objective - bound| relative to max(1, |objective|), when a bound exists."""
        b = self.lower_bound if self.sense == "min" else self.upper_bound
        if b is None or not (math.isfinite(b) and math.isfinite(self.objective)):
            return None
        return abs(self.objective - b) / max(1.0, abs(self.objective))

    def to_json(self) -> dict[str, Any]:
        """The CLI's JSON (non-finite numbers become null)."""

        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "selected": list(self.selected),
            "objective": num(self.objective),
            "lower_bound": num(self.lower_bound),
            "status": self.status,
            "time_ms": round(self.time_s * 1e3, 3),
            "solver": self.solver,
            "upper_bound": num(self.upper_bound),
            "objective_name": self.objective_name,
            "iterations": self.iterations,
            "feasible": self.feasible,
        }


def evaluate(problem: SelectionProblem, mask: np.ndarray) -> float:
    """The problem's objective at a selection (minimised for paper/normalized, maximised for
    coverage)."""
    mask = np.asarray(mask, bool)
    if mask.shape != (problem.n,):
        raise SelectionError(f"selection: shape {mask.shape}, expected ({problem.n},)")
    if problem.objective == "coverage":
        return Coverage.from_problem(problem).value(mask)
    return separable(problem).value(mask)


def solve(
    problem: SelectionProblem,
    solver: str = "exact",
    *,
    rng: np.random.Generator | None = None,
    horizon: str = "interval",
) -> SelectionResult:
    """Select helpers.

    Args:
        problem: a validated instance.
        solver: one of ``SOLVER_NAMES``.
        rng: the caller's seeded generator (``random`` only).
        horizon: ``interval`` (the time-averaged objective, t = 0..T) or ``snapshot`` (choose
            on t0 alone; the objective is still reported over the interval, the snapshot value
            in ``info["objective_snapshot"]``).

    Raises:
        SelectionError: unknown solver or horizon, or a request the solver cannot meet.
    """
    if not isinstance(problem, SelectionProblem):
        raise SelectionError("problem: expected a SelectionProblem (see SelectionProblem.create)")
    if solver not in SOLVER_NAMES:
        raise SelectionError(f"solver: {solver!r}; allowed: {', '.join(SOLVER_NAMES)}")
    if horizon not in HORIZONS:
        raise SelectionError(f"horizon: {horizon!r}; allowed: {', '.join(HORIZONS)}")
    work = problem.snapshot() if horizon == "snapshot" else problem
    t0 = time.perf_counter()
    mask, lb, ub, status, iters, info = _dispatch(work, solver, rng)
    elapsed = time.perf_counter() - t0
    feasible = problem.is_feasible(mask)
    if not feasible and solver not in REFERENCE:
        raise AssertionError(f"solver {solver} returned an infeasible selection")  # a bug
    if solver in REFERENCE and not feasible:
        status = "reference"
    value = evaluate(problem, mask)
    if horizon == "snapshot":
        info["objective_snapshot"] = evaluate(work, mask)
        lb = ub = None
        if status == "optimal":
            status = "optimal_snapshot"
    return SelectionResult(
        tuple(int(i) for i in np.flatnonzero(mask)),
        mask,
        value,
        lb,
        ub,
        status,
        iters,
        elapsed,
        solver,
        problem.objective,
        "max" if problem.objective == "coverage" else "min",
        horizon,
        feasible,
        info,
    )


def as_result(
    problem: SelectionProblem,
    selected: Any,
    solver: str = "custom",
    *,
    status: str = "feasible",
    iterations: int = 0,
    time_s: float = 0.0,
) -> SelectionResult:
    """A ``SelectionResult`` for a selection made elsewhere (a boolean mask (N,) or helper
    indices), with the problem's objective at it; for policies outside ``solve``.

    Raises:
        SelectionError: not a mask or distinct indices of the problem, or infeasible.
    """
    arr = np.asarray(selected)
    if arr.dtype == bool:
        mask = arr
    else:
        idx = arr.astype(np.int64).reshape(-1)
        if (idx < 0).any() or (idx >= problem.n).any() or np.unique(idx).size != idx.size:
            raise SelectionError(f"selected: {idx.tolist()} must be distinct indices < {problem.n}")
        mask = np.zeros(problem.n, bool)
        mask[idx] = True
    if not problem.is_feasible(mask):
        raise SelectionError(
            f"selected: {int(mask.sum())} helpers; allowed sizes {list(problem.sizes())}"
        )
    coverage = problem.objective == "coverage"
    return SelectionResult(
        tuple(int(i) for i in np.flatnonzero(mask)),
        mask,
        evaluate(problem, mask),
        None,
        None,
        status,
        iterations,
        time_s,
        solver,
        problem.objective,
        "max" if coverage else "min",
        "interval",
        True,
    )


def _dispatch(p: SelectionProblem, solver: str, rng: np.random.Generator | None):
    simple = {
        "proximity": baselines.proximity,
        "min-velocity": baselines.min_velocity,
        "all": baselines.all_helpers,
        "none": baselines.no_helpers,
    }
    if solver in simple:
        return simple[solver](p), None, None, "feasible", 0, {}
    if solver == "random":
        return baselines.random_selection(p, rng), None, None, "feasible", 0, {}
    if p.objective == "coverage":
        return _coverage(p, solver)
    form = separable(p)
    if solver == "exact":
        out = solve_exact(form, p.sizes())
        status = (
            "optimal"
            if out.value - out.bound <= 1e-8 * max(1.0, abs(out.value)) or (math.isinf(out.value))
            else "feasible"
        )
        return out.mask, out.bound, None, status, out.nodes, {}
    if solver == "enumerate":
        out = _enumerate(form, p)
        return out.mask, out.bound, None, "optimal", out.nodes, {}
    if solver == "paper":
        # the paper's chi_1 is arbitrary: start from the M best by w_i / rho_i (cost per unit
        # of range), not from proximity, so agreeing with proximity is the solver's finding;
        # info["start_survived"] says whether Dinkelbach moved away from it
        start = _ratio_start(form, p.M)
        out = solve_paper(form, p.M, p.sizes(), start)
        info = dict(out.info, start_survived=bool(np.array_equal(out.mask, start)))
        return out.mask, out.bound, None, out.status, out.iterations, info
    # greedy on a separable objective: add the helper that lowers f most, while it does
    return _greedy_separable(form, p)


def _ratio_start(form, m: int) -> np.ndarray:
    """The M helpers of least w_i / rho_i (helpers with rho_i = 0 last), ties by index."""
    rho = np.asarray(form.rho, float)
    key = np.where(rho > 0, np.asarray(form.w, float) / np.where(rho > 0, rho, 1.0), np.inf)
    mask = np.zeros(rho.size, bool)
    mask[np.argsort(key, kind="stable")[: min(m, rho.size)]] = True
    return mask


def _enumerate(form, p: SelectionProblem):
    try:
        return enumerate_exact(form, p.sizes())
    except ValueError as exc:
        raise SelectionError(f"solver 'enumerate': {exc}; use 'exact'") from exc


def _greedy_separable(form, p: SelectionProblem):
    n = p.n
    mask = np.zeros(n, bool)
    cur = form.value(mask)
    evals = 0
    k_max, exactly = min(p.M, n), p.cardinality == "exactly"
    for _ in range(k_max):
        cand = np.flatnonzero(~mask)
        trial = np.repeat(mask[None, :], cand.size, axis=0)
        trial[np.arange(cand.size), cand] = True
        vals = form.values(trial)
        lins = trial.astype(float) @ form.w
        j = int(np.lexsort((lins, vals))[0])
        evals += cand.size
        if not exactly and not vals[j] < cur and mask.any():
            break
        mask, cur = trial[j], float(vals[j])
    return mask, None, None, "feasible", evals, {}


def _coverage(p: SelectionProblem, solver: str):
    cov = Coverage.from_problem(p)
    exactly = p.cardinality == "exactly"
    if solver == "enumerate":
        if sum(math.comb(p.n, k) for k in p.sizes()) > MAX_ENUM // 10:
            raise SelectionError("solver 'enumerate': too many subsets; use 'exact'")
        mask, val, count = enumerate_coverage(cov, p.sizes())
        return mask, None, val, "optimal", count, {}
    if solver == "exact":
        mask, _val, ub, nodes, certified = exact_coverage(cov, p.M, exactly)
        return mask, None, ub, "optimal" if certified else "node_limit", nodes, {}
    if solver == "paper":
        raise SelectionError(
            "solver 'paper' solves the paper's objective; use objective 'paper', 'normalized' "
            "or 'effective'"
        )
    mask, evals = lazy_greedy(cov, p.M, exactly)
    return mask, None, None, "feasible", evals, {"guarantee": "1 - 1/e"}
