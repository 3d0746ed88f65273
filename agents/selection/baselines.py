"""The paper's baselines (random, proximity, min-velocity) and the references all / none.

Baselines pick min(M, N) helpers (the paper's comparison is at equal M). ``all`` takes every
volunteer and ``none`` is the ego alone: references that may violate the cardinality.
"""

from __future__ import annotations

import numpy as np

from agents.selection.problem import SelectionError, SelectionProblem


def _top(order: np.ndarray, k: int, n: int) -> np.ndarray:
    mask = np.zeros(n, bool)
    mask[order[:k]] = True
    return mask


def random_selection(p: SelectionProblem, rng: np.random.Generator | None) -> np.ndarray:
    """M helpers uniformly at random from the caller's generator (never a global RNG)."""
    if not isinstance(rng, np.random.Generator):
        raise SelectionError("solver 'random' needs rng=np.random.Generator (seeded by the caller)")
    k = min(p.M, p.n)
    return _top(rng.permutation(p.n), k, p.n)


def proximity(p: SelectionProblem) -> np.ndarray:
    """The M helpers nearest the ego at the start of the interval (|x_i0 - x0_0|)."""
    d = np.abs(p.x[:, 0] - p.x0[0]) if p.n else np.zeros(0)
    return _top(np.argsort(d, kind="stable"), min(p.M, p.n), p.n)


def min_velocity(p: SelectionProblem) -> np.ndarray:
    """The M slowest helpers (least motion blur)."""
    return _top(np.argsort(p.v, kind="stable"), min(p.M, p.n), p.n)


def all_helpers(p: SelectionProblem) -> np.ndarray:
    """Every volunteer (a reference; infeasible when N > M)."""
    return np.ones(p.n, bool)


def no_helpers(p: SelectionProblem) -> np.ndarray:
    """The ego alone (a reference; infeasible under ``exactly``)."""
    return np.zeros(p.n, bool)
