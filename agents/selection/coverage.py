"""Coverage-aware objective (ours): expected length of the ego's region of interest seen.

At time t the ego's region of interest is [x0_t, x0_t + roi_m]; helper i covers
[x_it, x_it + Reff_it] of it (Reff: the fog-limited effective range, R when not given) and
delivers a usable view with probability pi_i = p_i q_i: p_i the delivery probability,
q_i = 1 / (1 + L_i / L_half) a blur-quality factor. A point y is seen with probability
1 - prod_{i in S covering y} (1 - pi_i), so

    F(S) = 1/(T+1) sum_t integral over the ROI of (1 - prod (1 - pi_i)) dy   (m),

a weighted probabilistic coverage: monotone and submodular, so greedy is within (1 - 1/e).
Intervals on a line split the ROI into at most 2N + 1 elementary segments per t.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass

import numpy as np

from agents.selection.problem import SelectionProblem

MAX_NODES = 200_000


@dataclass(frozen=True)
class Coverage:
    """Segments (all t stacked): length/(T+1) each, and which helpers cover which segment."""

    seg_len: np.ndarray  # (S,)
    cover: np.ndarray  # (N, S) bool
    pi: np.ndarray  # (N,)

    @classmethod
    def from_problem(cls, p: SelectionProblem) -> Coverage:
        """Build the segment structure of a problem."""
        reff = p.R if p.R_eff is None else p.R_eff
        lens, covers = [], []
        for t in range(p.t1):
            a, b = p.x0[t], p.x0[t] + p.roi_m
            lo = np.clip(p.x[:, t], a, b)
            hi = np.clip(p.x[:, t] + reff[:, t], a, b)
            bps = np.unique(np.concatenate([[a, b], lo, hi]))
            mids = 0.5 * (bps[:-1] + bps[1:])
            lens.append(np.diff(bps) / p.t1)
            covers.append(
                (lo[:, None] <= mids[None, :]) & (hi[:, None] >= mids[None, :]) & (hi > lo)[:, None]
            )
        seg_len = np.concatenate(lens) if lens else np.zeros(0)
        cover = np.concatenate(covers, axis=1) if covers else np.zeros((p.n, 0), bool)
        q = 1.0 / (1.0 + p.blur_px / p.blur_half_px)
        return cls(seg_len, cover, p.p * q)

    def value(self, mask: np.ndarray) -> float:
        """F(S) in m."""
        mask = np.asarray(mask, bool)
        miss = np.prod(np.where(self.cover[mask], 1.0 - self.pi[mask][:, None], 1.0), axis=0)
        return float(self.seg_len @ (1.0 - miss))

    def gain(self, i: int, miss: np.ndarray) -> float:
        """Marginal gain of helper i given the current miss probabilities."""
        return float(self.pi[i] * (self.seg_len[self.cover[i]] @ miss[self.cover[i]]))


def lazy_greedy(cov: Coverage, k_max: int, exactly: bool) -> tuple[np.ndarray, int]:
    """Lazy greedy (Minoux): a stale gain is only recomputed when it reaches the top of the heap
    (gains only shrink); ``exactly`` keeps adding zero-gain helpers up to k_max. Returns the mask
    and the number of gain evaluations."""
    n = cov.pi.shape[0]
    miss = np.ones(cov.seg_len.shape[0])
    heap = [(-cov.gain(i, miss), i, 0) for i in range(n)]
    heapq.heapify(heap)
    evals, size = n, 0
    mask = np.zeros(n, bool)
    while size < min(k_max, n):
        neg, i, stamp = heapq.heappop(heap)
        if stamp != size:
            heapq.heappush(heap, (-cov.gain(i, miss), i, size))
            evals += 1
            continue
        if -neg <= 0 and not exactly:
            break
        mask[i] = True
        miss = np.where(cov.cover[i], miss * (1.0 - cov.pi[i]), miss)
        size += 1
    return mask, evals


def exact_coverage(
    cov: Coverage, k_max: int, exactly: bool, max_nodes: int = MAX_NODES
) -> tuple[np.ndarray, float, float, int, bool]:
    """Branch and bound for max F(S), |S| <= k_max (or = k_max), seeded with lazy greedy.

    Upper bound of a node: F(S) + the sum of the k_max - |S| largest marginal gains over its
    candidates (valid by submodularity); children take candidates in decreasing gain, each child
    excluding the ones before it. Returns mask, value, upper bound, nodes and whether the
    optimum is certified (False when ``max_nodes`` was hit).
    """
    n = cov.pi.shape[0]
    k_max = min(k_max, n)
    best_mask, _ = lazy_greedy(cov, k_max, exactly)
    best = cov.value(best_mask)
    tol = 1e-9 * max(1.0, best)
    state = {"nodes": 0, "open": -math.inf}

    def rec(chosen: list[int], cand: np.ndarray, miss: np.ndarray, val: float) -> None:
        nonlocal best, best_mask
        state["nodes"] += 1
        room = k_max - len(chosen)
        if room == 0 or cand.size == 0:
            return
        gains = cov.pi[cand] * ((cov.cover[cand] * miss[None, :]) @ cov.seg_len)
        order = np.argsort(-gains, kind="stable")
        cand, gains = cand[order], gains[order]
        if val + gains[:room].sum() <= best + tol:
            return
        if state["nodes"] >= max_nodes:
            state["open"] = max(state["open"], val + float(gains[:room].sum()))
            return
        for j in range(cand.size):
            if exactly and cand.size - j < room:
                break
            if val + gains[j : j + room].sum() <= best + tol:
                break  # gains are sorted: no later child can do better
            i = int(cand[j])
            new_miss = np.where(cov.cover[i], miss * (1.0 - cov.pi[i]), miss)
            new_val = float(cov.seg_len @ (1.0 - new_miss))
            if new_val > best + tol and (not exactly or len(chosen) + 1 == k_max):
                best = new_val
                best_mask = np.zeros(n, bool)
                best_mask[[*chosen, i]] = True
            rec([*chosen, i], cand[j + 1 :], new_miss, new_val)

    rec([], np.arange(n), np.ones(cov.seg_len.shape[0]), 0.0)
    certified = state["open"] == -math.inf
    ub = best if certified else max(best, state["open"])
    return best_mask, best, ub, state["nodes"], certified


def enumerate_coverage(cov: Coverage, sizes: range) -> tuple[np.ndarray, float, int]:
    """Brute force max F over every subset with a size in ``sizes`` (small N only)."""
    n = cov.pi.shape[0]
    best_mask, best, count = np.zeros(n, bool), -math.inf, 0
    for k in sizes:
        for combo in itertools.combinations(range(n), k):
            mask = np.zeros(n, bool)
            mask[list(combo)] = True
            val = cov.value(mask)
            count += 1
            if val > best:
                best, best_mask = val, mask
    return best_mask, best, count
