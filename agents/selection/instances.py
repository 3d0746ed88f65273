"""Random PPP instances (benchmarks, tests): independent of the world, same traffic model."""

from __future__ import annotations

import numpy as np
from scipy.stats import truncnorm

from agents.selection.problem import SelectionProblem

BENCH_CAMERA = {"e": 0.005, "r": 3.6e-3, "u": 13e-6, "z": 10.0, "Q": 0.0, "phi": 0.0}


def random_instance(
    rng: np.random.Generator,
    n: int,
    m: int,
    *,
    objective: str = "normalized",
    cardinality: str = "at_most",
    lanes: int = 3,
    gap_mean_m: float = 50.0,
    t1: int = 11,
    dt_s: float = 0.2,
    cap_m: float = 400.0,
    fog_mor_m: float = 80.0,
    delivery: bool = False,
) -> SelectionProblem:
    """N helpers ahead of the ego: per lane exponential gaps (a PPP), truncated-Gaussian speeds
    (27 +- 3 m/s in [20, 33]), R_it = gap to the next vehicle ahead in the lane (capped),
    R_eff = min(R, MOR); the ego at x = 0 with 25 m/s."""
    lane = rng.integers(0, lanes, n)
    x_start = np.empty(n)
    for ln in range(lanes):
        idx = np.flatnonzero(lane == ln)
        x_start[idx] = np.cumsum(rng.exponential(gap_mean_m * lanes / 1.0, idx.size))
    x_start /= lanes  # keep about gap_mean_m between consecutive helpers overall
    v = truncnorm.rvs(-7 / 3, 2.0, loc=27.0, scale=3.0, size=n, random_state=rng)
    t = np.arange(t1) * dt_s
    x = x_start[:, None] + v[:, None] * t[None, :]
    r = np.full((n, t1), cap_m)
    for ln in range(lanes):
        idx = np.flatnonzero(lane == ln)
        for k in range(t1):
            order = idx[np.argsort(x[idx, k])]
            gaps = np.minimum(np.diff(x[order, k]), cap_m)
            r[order[:-1], k] = np.maximum(gaps, 0.0)
    return SelectionProblem.create(
        x=x,
        x0=25.0 * t,
        R=r,
        R_eff=np.minimum(r, fog_mor_m),
        v=v,
        camera=BENCH_CAMERA,
        M=m,
        cardinality=cardinality,
        objective=objective,
        delivery=rng.uniform(0.5, 1.0, n) if delivery else None,
    )
