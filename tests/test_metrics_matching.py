"""The vectorised matchers (mavsim.metrics, mavsim.metrics_bev) against literal references of
the greedy rule: the same matches, indices and values, ties and contested truth included."""

from __future__ import annotations

import numpy as np

from mavsim.metrics import (
    box_iou_matrix,
    crowd_overlap,
    footprint_boxes,
    greedy_best,
    greedy_nearest,
    match_bev,
    match_bev_iou,
    match_boxes,
)
from mavsim.metrics_bev import BevTruth, match_bev_rules

SEEDS = range(300)


def reference_nearest(cost: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """The greedy rule written out: by descending score (ties: earlier first), the free column
    of least finite cost (ties: the lower column)."""
    n, m = cost.shape
    out = np.full(n, -1)
    free = [True] * m
    for k in sorted(range(n), key=lambda i: (-scores[i], i)):
        best, bj = np.inf, -1
        for j in range(m):
            if free[j] and cost[k, j] < best:
                best, bj = cost[k, j], j
        if bj >= 0:
            free[bj], out[k] = False, bj
    return out


def reference_best(score: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """The same for similarities: the free column of highest score if >= ``threshold``."""
    n, m = score.shape
    out = np.full(n, -1)
    free = [True] * m
    for k in sorted(range(n), key=lambda i: (-scores[i], i)):
        best, bj = -np.inf, -1
        for j in range(m):
            if free[j] and score[k, j] > best:
                best, bj = score[k, j], j
        if bj >= 0 and best >= threshold:
            free[bj], out[k] = False, bj
    return out


def reference_ignored_bev(pred, gt_index, ign, origin, k_depth) -> np.ndarray:
    """An unmatched prediction is ignored when it alone matches some ignore point."""
    out = np.zeros(len(pred), bool)
    for k in np.flatnonzero(gt_index < 0):
        alone = match_bev(pred[k : k + 1], [1.0], ign, origin, depth_gate_per_m2=k_depth)
        out[k] = bool(alone.tp[0])
    return out


def _case(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Predictions, scores (with ties), truth and seen flags on a coarse grid (equal
    distances and contested truth are common)."""
    rng = np.random.default_rng(seed)
    n, p = int(rng.integers(0, 9)), int(rng.integers(0, 12))
    truth = rng.integers(0, 12, (p, 2)).astype(float) * 0.5 + [20.0, 0.0]
    near = truth[rng.integers(0, max(p, 1), n)] if p else np.zeros((n, 2)) + 20.0
    pred = near + rng.integers(-2, 3, (n, 2)) * 0.25
    if seed % 3 == 0:  # off the grid: distances and overlaps in full precision
        truth = truth + rng.normal(0.0, 0.3, truth.shape)
        pred = pred + rng.normal(0.0, 0.4, pred.shape)
    scores = rng.integers(0, 4, n) / 4.0
    seen = rng.random(p) < 0.6
    return pred, scores, truth, seen


def test_greedy_matchers_equal_the_literal_rule() -> None:
    contested = 0
    for seed in SEEDS:
        contested += _check_greedy(seed)
    assert contested > 30  # the cases exercise the loop, not only the uncontested shortcut


def _check_greedy(seed: int) -> bool:
    pred, scores, truth, _seen = _case(seed)
    order = np.argsort(-scores, kind="stable")
    dist = np.hypot(pred[:, None, 0] - truth[None, :, 0], pred[:, None, 1] - truth[None, :, 1])
    cost = np.where(dist <= 1.0, dist, np.inf)
    gi, err = greedy_nearest(cost, order)
    np.testing.assert_array_equal(gi, reference_nearest(cost, scores))
    hit = gi >= 0
    np.testing.assert_array_equal(err[hit], cost[np.flatnonzero(hit), gi[hit]])
    assert np.isnan(err[~hit]).all()
    iou = box_iou_matrix(footprint_boxes(pred, 1.0), footprint_boxes(truth, 1.0))
    gi, val = greedy_best(iou, order, 0.3)
    np.testing.assert_array_equal(gi, reference_best(iou, scores, 0.3))
    np.testing.assert_array_equal(val[gi >= 0], iou[np.flatnonzero(gi >= 0), gi[gi >= 0]])
    best = np.argmin(cost, axis=1) if cost.size else np.zeros(0, int)
    wants = best[np.isfinite(cost.min(axis=1))] if cost.size else best
    return len(set(wants.tolist())) < wants.size


def test_bev_rules_equal_the_separate_matches() -> None:
    for seed in SEEDS:
        _check_rules(seed)


def _check_rules(seed: int) -> None:
    pred, scores, truth, seen = _case(seed)
    origin = np.array([0.0, 0.5])
    k_depth = 0.01 if seed % 2 else 0.0
    prepared = BevTruth.prepare(truth, seen, origin, depth_gate_per_m2=k_depth)
    got = match_bev_rules(pred, scores, prepared, (0.5, 0.7))
    gt, ign = truth[seen], truth[~seen]
    primary = match_bev(pred, scores, gt, origin, ignore_xy_m=ign, depth_gate_per_m2=k_depth)
    every = match_bev(pred, scores, truth, origin, depth_gate_per_m2=k_depth)
    for a, b in ((got.primary, primary), (got.all, every)):
        for f in ("tp", "gt_index", "iou", "error_m"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert (a.ignored is None) == (b.ignored is None)
        if a.ignored is not None:
            np.testing.assert_array_equal(a.ignored, b.ignored)
    np.testing.assert_array_equal(
        primary.ignored, reference_ignored_bev(pred, primary.gt_index, ign, origin, k_depth)
    )
    for t in (0.5, 0.7):
        ref = match_bev_iou(pred, scores, gt, t, ignore_xy_m=ign)
        for f in ("tp", "gt_index", "iou", "ignored"):
            np.testing.assert_array_equal(getattr(got.by_iou[t], f), getattr(ref, f))


def test_match_boxes_equals_the_literal_rule() -> None:
    for seed in range(100):
        _check_boxes(seed)


def _check_boxes(seed: int) -> None:
    pred, scores, truth, seen = _case(seed)
    pb, tb = footprint_boxes(pred, 1.5), footprint_boxes(truth, 1.5)
    m = match_boxes(pb, scores, tb[seen], 0.4, ignore_boxes=tb[~seen])
    np.testing.assert_array_equal(
        m.gt_index, reference_best(box_iou_matrix(pb, tb[seen]), scores, 0.4)
    )
    left = m.gt_index < 0
    want = np.zeros(len(pb), bool)
    if left.any() and (~seen).any():
        want[left] = crowd_overlap(pb[left], tb[~seen]).max(axis=1) >= 0.4
    np.testing.assert_array_equal(m.ignored, want)
