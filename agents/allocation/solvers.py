"""The allocation solvers: paper (Algorithm 1), reference (SLSQP), global (grid DP), baselines.

Each returns a continuous or integer (w, P) plus status, iterations and info; ``solve`` rounds
w by largest remainder and makes P exactly feasible.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from agents.allocation.exact import exact_allocation
from agents.allocation.kernel import dinkelbach_frank_wolfe
from agents.allocation.problem import MIN_Q, AllocationProblem

Raw = tuple[NDArray[np.float64], NDArray[np.float64], str, int, dict[str, Any]]

PAPER_TOL = 1e-4  # FW duality gap / objective
PAPER_EPS = 1e-9  # Dinkelbach F(eta) / objective
PAPER_MAX_INNER = 500
PAPER_MAX_OUTER = 20
GLOBAL_GRID = 200
EXACT_GRID = 256
EXACT_TOL = 1e-9
EXACT_MAX_NODES = 4000


# --- rounding and feasibility ---


def largest_remainder(w: NDArray[np.float64], w_min: Any, w_total: int) -> NDArray[np.int64]:
    """Integers >= w_min (a number or one per helper) summing to w_total, nearest to w by the
    largest-remainder rule."""
    w = np.asarray(w, dtype=np.float64)
    wm = np.broadcast_to(np.asarray(w_min, dtype=np.int64), w.shape)
    w = np.maximum(w, wm.astype(np.float64))
    base = np.maximum(np.floor(w + 1e-9), wm).astype(np.int64)
    rest = w_total - int(base.sum())
    frac = w - base
    if rest > 0:
        order = np.lexsort((np.arange(w.size), -frac))  # largest remainder, then lowest index
        k = 0
        while rest > 0:
            base[order[k % w.size]] += 1
            rest -= 1
            k += 1
    elif rest < 0:
        order = np.lexsort((np.arange(w.size), frac))
        k = 0
        while rest < 0:
            i = order[k % w.size]
            if base[i] > wm[i]:
                base[i] -= 1
                rest += 1
            k += 1
    return base


def feasible_power(p: AllocationProblem, power_mw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Clip to the bounds and scale the part above p_min so that sum P <= P_T holds exactly."""
    lo, hi = p.p_min_mw, p.p_max_mw
    x = np.clip(np.asarray(power_mw, dtype=np.float64), lo, hi)
    total = float(np.sum(x))
    if total > p.P_T_mw:
        room = max(p.P_T_mw - float(np.sum(lo)), 0.0)
        extra = x - lo
        x = lo + extra * (room / float(np.sum(extra)))
        for _ in range(64):
            over = float(np.sum(x)) - p.P_T_mw
            if over <= 0:
                break
            i = int(np.argmax(x - lo))
            x[i] = max(lo[i], x[i] - max(over, abs(x[i]) * 1e-15))
        x = np.clip(x, lo, hi)
    return x


# --- paper: Algorithm 1 ---


def _kernel_args(p: AllocationProblem) -> tuple[Any, ...]:
    c = p.channel
    offset = -p.pathloss_db - p.shadowing_db - c.P_SEN_dbm
    return (
        offset,
        float(c.sigma_db),
        0 if c.erf == "exact" else 1,
        int(c.taylor_terms),
        float(p.delta_col),
        0 if c.combination == "paper" else 1,
        float(p.R_ch),
        p.w_floor.astype(np.float64),
        float(p.w_T),
        p.p_min_mw,
        p.p_max_mw,
        float(p.P_T_mw),
        0 if p.objective == "sum" else 1,
    )


def uniform_start(p: AllocationProblem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    w = p.w_floor + p.free_rbs / p.m
    share = p.P_T_mw / p.m
    return w, feasible_power(p, np.full(p.m, share))


def run_paper(
    p: AllocationProblem,
    w0: NDArray[np.float64],
    p0: NDArray[np.float64],
    fix_w: bool,
    tol: float = PAPER_TOL,
    eps: float = PAPER_EPS,
    max_inner: int = PAPER_MAX_INNER,
    max_outer: int = PAPER_MAX_OUTER,
    j0: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int, int, float, float]:
    return dinkelbach_frank_wolfe(
        *_kernel_args(p),
        bool(fix_w),
        np.asarray(w0, dtype=np.float64),
        np.asarray(p0, dtype=np.float64),
        float(tol),
        float(eps),
        int(max_inner),
        int(max_outer),
        int(j0),
    )


def paper_starts(p: AllocationProblem, which: str) -> list[tuple[Any, Any]]:
    w0, p0 = uniform_start(p)
    out = [(w0, p0)]
    if which in ("bounds", "grid"):
        out.append((w0, p.p_min_mw.copy()))
        out.append((w0, feasible_power(p, p.p_max_mw.copy())))
    if which == "grid":
        # per helper the best of 16 log-spaced powers for its own ratio q^2 / P, into the budget
        grid = np.geomspace(p.p_min_mw, p.p_max_mw, 16)  # (16, M)
        q = np.stack([1.0 - _delta_one(p, i, grid[:, i]) for i in range(p.m)], axis=1)
        h = (q**2 / grid) if p.objective == "sum" else q / grid
        out.append((w0, feasible_power(p, grid[np.argmax(h, axis=0), np.arange(p.m)])))
    return out


def solve_paper(p: AllocationProblem, starts: str = "uniform", **kw: Any) -> Raw:
    """Algorithm 1 on the relaxation, then again on P with the rounded blocks fixed.

    ``starts``: "uniform" (chi_1 = equal blocks, equal power), "bounds" (also p_min and
    p_max), "grid" (also a per-helper coarse power grid); the best end point is kept."""
    best = None
    outer = inner = 0
    for w0, p0 in paper_starts(p, starts):
        w_, pw_, o_, i_, _, _ = run_paper(p, w0, p0, False, **kw)
        outer += o_
        inner += i_
        val = p.evaluate(w_, pw_).objective
        if best is None or val > best[0]:
            best = (val, w_, pw_)
    assert best is not None
    _, w, pw = best
    wi = largest_remainder(w, p.w_floor, p.w_T).astype(np.float64)
    w2, pw2, outer2, inner2, gap2, f2 = run_paper(p, wi, feasible_power(p, pw), True, **kw)
    converged = gap2 <= kw.get("tol", PAPER_TOL) or f2 < kw.get("eps", PAPER_EPS)
    info = {
        "relaxed_rbs": w.tolist(),
        "dinkelbach_iterations": outer + outer2,
        "frank_wolfe_iterations": inner + inner2,
        "fw_gap": gap2,
        "dinkelbach_F": f2,
    }
    return w2, pw2, "converged" if converged else "max_iter", outer + outer2, info


# --- reference: SLSQP with seeded multistarts ---


def _unpacker(p: AllocationProblem, wmask: NDArray[np.float64] | None):
    pmax = p.p_max_mw
    wt = float(p.w_T)

    def unpack(z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if wmask is not None:
            return wmask, np.maximum(z * pmax, 1e-300)
        return z[: p.m] * wt, np.maximum(z[p.m :] * pmax, 1e-300)

    return unpack


def solve_reference(
    p: AllocationProblem, rng: np.random.Generator | None, starts: int = 8, **_: Any
) -> Raw:
    """SLSQP from the uniform point and ``starts - 1`` random points (caller's generator)."""
    if rng is None:
        rng = np.random.default_rng(0)
    m, pmin, pmax, wt = p.m, p.p_min_mw, p.p_max_mw, float(p.w_T)
    w_u, p_u = uniform_start(p)
    f0 = max(p.evaluate(w_u, p_u).objective, 1e-300)
    lo_w = p.w_floor / wt
    iters = 0

    def local(w_fixed: NDArray[np.float64] | None, z0: NDArray[np.float64]):
        nonlocal iters
        unpack = _unpacker(p, w_fixed)

        def fun(z: NDArray[np.float64]) -> float:
            w, pw = unpack(z)
            return -p.evaluate(w, pw).objective / f0

        npw = m
        cons = [{"type": "ineq", "fun": lambda z: (p.P_T_mw - np.sum(z[-npw:] * pmax)) / pmax[0]}]
        bounds = [(pmin[i] / pmax[i], 1.0) for i in range(m)]
        if w_fixed is None:
            cons.append({"type": "eq", "fun": lambda z: np.sum(z[:m]) - 1.0})
            bounds = [(float(lo_w[i]), 1.0) for i in range(m)] + bounds
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                fun,
                z0,
                method="SLSQP",
                bounds=bounds,
                constraints=cons,
                options={"maxiter": 200, "ftol": 1e-12},
            )
        iters += int(getattr(res, "nit", 0))
        return res.x

    best: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None
    for s in range(max(starts, 1)):
        if s == 0:
            w0, p0 = w_u, p_u
        else:
            w0 = p.w_floor + p.free_rbs * rng.dirichlet(np.ones(m))
            p0 = feasible_power(p, rng.uniform(pmin, pmax))
        z = local(None, np.concatenate([w0 / wt, p0 / pmax]))
        w, pw = z[:m] * wt, feasible_power(p, z[m:] * pmax)
        wi = largest_remainder(w, p.w_floor, p.w_T).astype(np.float64)
        # the LP in w at this P: every free block to the best helper (if that is better)
        q = 1.0 - p.delta_er(pw)
        per_block = q**2 / pw if p.objective == "sum" else q
        vertex = p.w_floor.astype(np.float64)
        vertex[int(np.argmax(per_block))] += p.free_rbs
        if p.evaluate(vertex, pw).objective > p.evaluate(wi, pw).objective:
            wi = vertex
        pz = local(wi, pw / pmax)
        pw = feasible_power(p, pz * pmax)
        val = p.evaluate(wi, pw).objective
        if best is None or val > best[0]:
            best = (val, wi, pw)
    assert best is not None
    return best[1], best[2], "local_optimum", iters, {"starts": max(starts, 1)}


# --- global: vertex enumeration over blocks, exact DP over a power grid, local polish ---


def _maxplus(a: NDArray[np.float64], v: NDArray[np.float64]):
    """c[b] = max_k a[b - k] + v[k] for b < len(a) (and the arg k)."""
    nb, nk = a.size, v.size
    idx = np.arange(nb)[:, None] - np.arange(nk)[None, :]
    vals = np.where(idx >= 0, a[np.clip(idx, 0, None)] + v[None, :], -np.inf)
    arg = np.argmax(vals, axis=1)
    return vals[np.arange(nb), arg], arg


def _grid(p: AllocationProblem, points: int):
    lo, hi = p.p_min_mw, p.p_max_mw
    room = max(p.P_T_mw - float(np.sum(lo)), 0.0)
    span = np.minimum(hi - lo, room)
    step = float(np.max(span)) / points if float(np.max(span)) > 0 else 1.0
    ks = np.floor(span / step + 1e-9).astype(int)
    budget = int(min(np.floor(room / step + 1e-9), int(ks.sum())))
    levels = [lo[i] + step * np.arange(ks[i] + 1) for i in range(p.m)]
    return levels, budget


def _dp(values: list[NDArray[np.float64]], budget: int) -> tuple[float, list[int]]:
    """max sum_i values[i][k_i] s.t. sum k_i <= budget (exact), with the chosen k_i."""
    free = [int(np.argmax(v[: budget + 1])) for v in values]
    if sum(free) <= budget:  # the budget does not bind: each helper at its own best level
        return float(sum(v[k] for v, k in zip(values, free, strict=True))), free
    acc = np.full(budget + 1, -np.inf)
    acc[0] = 0.0
    args = []
    for v in values:
        acc, arg = _maxplus(acc, v[: budget + 1])
        args.append(arg)
    b = int(np.argmax(acc))
    best = float(acc[b])
    ks = [0] * len(values)
    for i in range(len(values) - 1, -1, -1):
        ks[i] = int(args[i][b])
        b -= ks[i]
    return best, ks


def solve_global(p: AllocationProblem, grid_points: int = GLOBAL_GRID, **_: Any) -> Raw:
    """Blocks: for fixed P the objective is linear in w (both forms), so an optimum lies at a
    vertex of {w >= w_min, sum w = w_T}: one helper takes every free block. Each of the M
    vertices (one if no block is free) gets an exact DP over the power grid (Dinkelbach on the
    grid for "ee"); the best is polished by SLSQP on P. Optimal up to the grid."""
    levels, budget = _grid(p, grid_points)
    q_levels = [1.0 - _delta_one(p, i, lv) for i, lv in enumerate(levels)]
    q_levels = [np.maximum(q, MIN_Q) for q in q_levels]
    vertices = [None] if p.free_rbs == 0 else list(range(p.m))
    best: tuple[float, NDArray[np.float64], NDArray[np.float64]] | None = None
    nodes = 0
    for j in vertices:
        w = p.w_floor.astype(np.float64)
        if j is not None:
            w[j] += p.free_rbs
        if p.objective == "sum":
            vals = [p.R_ch * w[i] * q_levels[i] ** 2 / levels[i] for i in range(p.m)]
            _, ks = _dp(vals, budget)
            nodes += 1
        else:
            eta = 0.0
            ks = [0] * p.m
            for _ in range(50):
                vals = [
                    p.R_ch * w[i] * q_levels[i] - eta * levels[i] / q_levels[i] for i in range(p.m)
                ]
                fval, ks = _dp(vals, budget)
                nodes += 1
                pw = np.array([levels[i][ks[i]] for i in range(p.m)])
                new = p.evaluate(w, pw).objective
                if fval <= 1e-12 * max(abs(new), 1e-300) or new <= eta:
                    break
                eta = new
        pw = feasible_power(p, np.array([levels[i][ks[i]] for i in range(p.m)]))
        val = p.evaluate(w, pw).objective
        if best is None or val > best[0]:
            best = (val, w, pw)
    assert best is not None
    val, w, pw = best
    # polish on P with the vertex's blocks fixed (accept only an improvement)
    polished = _polish(p, w, pw)
    if polished is not None and p.evaluate(w, polished).objective > val:
        pw = polished
    info = {"grid_points": grid_points, "vertices": len(vertices), "dp_solves": nodes}
    return w, pw, "optimal_grid", nodes, info


def _delta_one(p: AllocationProblem, i: int, power_mw: NDArray[np.float64]) -> NDArray[np.float64]:
    """delta_Er of helper i at several powers."""
    return p.delta_er(power_mw, helper=i)


def _polish(p: AllocationProblem, w: NDArray[np.float64], pw: NDArray[np.float64]):
    pmax = p.p_max_mw
    f0 = max(p.evaluate(w, pw).objective, 1e-300)

    def fun(z: NDArray[np.float64]) -> float:
        return -p.evaluate(w, np.maximum(z * pmax, 1e-300)).objective / f0

    cons = [{"type": "ineq", "fun": lambda z: (p.P_T_mw - np.sum(z * pmax)) / pmax[0]}]
    bounds = [(p.p_min_mw[i] / pmax[i], 1.0) for i in range(p.m)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = minimize(
            fun,
            pw / pmax,
            method="SLSQP",
            bounds=bounds,
            constraints=cons,
            options={"maxiter": 100, "ftol": 1e-14},
        )
    if not np.all(np.isfinite(res.x)):
        return None
    return feasible_power(p, res.x * pmax)


# --- exact: vertex enumeration, envelope Lagrangian on the budget, certified bound ---


def solve_exact(
    p: AllocationProblem,
    grid: int = EXACT_GRID,
    tol: float = EXACT_TOL,
    max_nodes: int = EXACT_MAX_NODES,
    polish: bool = True,
    **_: Any,
) -> Raw:
    """The global optimum on a log power grid with a certified upper bound (``exact.py``)."""
    c = p.channel
    w, pw, grid_val, bound, cont, val, visited, solves = exact_allocation(
        -p.pathloss_db - p.shadowing_db - c.P_SEN_dbm,
        float(c.sigma_db),
        0 if c.erf == "exact" else 1,
        int(c.taylor_terms),
        float(p.delta_col),
        0 if c.combination == "paper" else 1,
        float(p.R_ch),
        p.w_floor.astype(np.float64),
        float(p.w_T),
        p.p_min_mw,
        p.p_max_mw,
        float(p.P_T_mw),
        0 if p.objective == "sum" else 1,
        int(grid),
        float(tol),
        int(max_nodes),
        bool(polish),
    )
    gap = (bound - grid_val) / max(abs(grid_val), 1e-300)
    info = {
        "bound": float(max(bound, val)),
        "grid_optimum": float(grid_val),
        "polish_gain": float((val - grid_val) / max(abs(grid_val), 1e-300)),
        "relative_gap": float(gap),
        "continuous_bound": float(cont),
        "continuous_gap": float((cont - val) / max(abs(val), 1e-300)),
        "grid_points": int(grid),
        "vertices_solved": int(visited),
        "nodes": int(solves),
    }
    return w, pw, "optimal" if gap <= tol else "bounded", int(solves), info


# --- baselines ---


def solve_uniform(p: AllocationProblem, **_: Any) -> Raw:
    """Equal blocks (largest remainder) and equal power P_T / M (clipped to the bounds)."""
    w, pw = uniform_start(p)
    return w, pw, "baseline", 0, {}


def solve_random(p: AllocationProblem, rng: np.random.Generator | None, **_: Any) -> Raw:
    """Random blocks (each free block to a helper drawn uniformly), equal power."""
    if rng is None:
        raise ValueError("solver 'random' needs the caller's np.random.Generator (rng=...)")
    extra = rng.multinomial(p.free_rbs, np.full(p.m, 1.0 / p.m))
    w = (p.w_floor + extra).astype(np.float64)
    _, pw = uniform_start(p)
    return w, pw, "baseline", 0, {}
