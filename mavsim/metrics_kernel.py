"""The episode score's BEV rules in one numba call (``mavsim.metrics_bev.match_bev_rules``).

The same arithmetic as the numpy functions of ``mavsim.metrics`` (each pair's distance, gates,
footprint intersection and IoU with the same operations in the same order, no fast-math) and
the same greedy rule (predictions in the given order, each taking the free column of least cost
or highest IoU, ties to the lower column), so the matches are those of ``match_bev`` and
``match_bev_iou`` element for element (tests/test_metrics_matching.py). One call per detection
set replaces about a hundred small numpy calls.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _cost(pred, txy, gate, u, gate_along, has_depth):  # pragma: no cover - compiled
    """(n, p) distance where the pair lies within the truth point's gates, inf elsewhere."""
    n, p = pred.shape[0], txy.shape[0]
    cost = np.empty((n, p))
    for i in range(n):
        for j in range(p):
            dx = pred[i, 0] - txy[j, 0]
            dy = pred[i, 1] - txy[j, 1]
            dist = math.hypot(dx, dy)
            if has_depth:
                along = abs(dx * u[j, 0] + dy * u[j, 1])
                across = abs(dx * u[j, 1] - dy * u[j, 0])
                ok = across <= gate[j] and along <= gate_along[j]
            else:
                ok = dist <= gate[j]
            cost[i, j] = dist if ok else np.inf
    return cost


@njit(cache=True)
def _nearest(cost, order, cols):  # pragma: no cover - compiled
    """Greedy: by ``order``, each row takes the free column of ``cols`` of least finite cost
    (ties: the earlier column). Returns (position in ``cols`` or -1, cost or NaN)."""
    n = cost.shape[0]
    gi = np.full(n, -1, np.int64)
    err = np.full(n, np.nan)
    free = np.ones(cols.size, np.bool_)
    for k in order:
        best, bj = np.inf, -1
        for c in range(cols.size):
            v = cost[k, cols[c]]
            if free[c] and v < best:
                best, bj = v, c
        if bj >= 0:
            free[bj] = False
            gi[k], err[k] = bj, best
    return gi, err


@njit(cache=True)
def _pair_iou(ax, ay, half, box):  # pragma: no cover - compiled
    """``metrics._pair_iou`` of the footprint at (ax, ay) and ``box``."""
    a0, a1, a2, a3 = ax - half, ay - half, ax + half, ay + half
    w = max(min(a2, box[2]) - max(a0, box[0]), 0.0)
    h = max(min(a3, box[3]) - max(a1, box[1]), 0.0)
    inter = w * h
    union = (a2 - a0) * (a3 - a1) + (box[2] - box[0]) * (box[3] - box[1])
    union -= inter
    return inter / max(union, 1e-300) if union > 0 else 0.0


@njit(cache=True)
def _bev(pred, order, cost, cols, half, tboxes):  # pragma: no cover - compiled
    """``match_bev``'s fields against the truth columns ``cols``: (gt index, distance,
    footprint IoU)."""
    gi, err = _nearest(cost, order, cols)
    iou = np.zeros(pred.shape[0])
    for i in range(pred.shape[0]):
        if gi[i] >= 0:
            iou[i] = _pair_iou(pred[i, 0], pred[i, 1], half, tboxes[cols[gi[i]]])
    return gi, err, iou


@njit(cache=True)
def _overlaps(pred, half, tboxes, tarea, gt_cols, ign_cols):  # pragma: no cover - compiled
    """Footprint IoU with the seen truth (``box_iou_matrix``) and intersection over the
    prediction's area with the unseen truth (``crowd_overlap``)."""
    n = pred.shape[0]
    iou = np.zeros((n, gt_cols.size))
    crowd = np.zeros((n, ign_cols.size))
    for i in range(n):
        a0, a1 = pred[i, 0] - half, pred[i, 1] - half
        a2, a3 = pred[i, 0] + half, pred[i, 1] + half
        area = max(a2 - a0, 0.0) * max(a3 - a1, 0.0)
        for c in range(gt_cols.size):
            b = tboxes[gt_cols[c]]
            inter = max(min(a2, b[2]) - max(a0, b[0]), 0.0) * max(
                min(a3, b[3]) - max(a1, b[1]), 0.0
            )
            union = area + tarea[gt_cols[c]] - inter
            iou[i, c] = inter / max(union, 1e-300) if union > 0 else 0.0
        for c in range(ign_cols.size):
            b = tboxes[ign_cols[c]]
            inter = max(min(a2, b[2]) - max(a0, b[0]), 0.0) * max(
                min(a3, b[3]) - max(a1, b[1]), 0.0
            )
            crowd[i, c] = inter / max(area, 1e-300) if area > 0 else 0.0
    return iou, crowd


@njit(cache=True)
def _best(iou, crowd, order, threshold):  # pragma: no cover - compiled
    """``match_boxes`` on prepared overlaps: (gt index, IoU, ignored)."""
    n, m = iou.shape
    gi = np.full(n, -1, np.int64)
    val = np.zeros(n)
    free = np.ones(m, np.bool_)
    for k in order:
        best, bj = -np.inf, -1
        for c in range(m):
            if free[c] and iou[k, c] > best:
                best, bj = iou[k, c], c
        if bj >= 0 and best >= threshold:
            free[bj] = False
            gi[k], val[k] = bj, best
    ignored = np.zeros(n, np.bool_)
    for i in range(n):
        if gi[i] < 0:
            for c in range(crowd.shape[1]):
                if crowd[i, c] >= threshold:
                    ignored[i] = True
                    break
    return gi, val, ignored


@njit(cache=True)
def bev_rules(
    pred, order, txy, gate, u, gate_along, has_depth, gt_cols, ign_cols, half, tboxes, tarea, thr
):  # pragma: no cover - compiled
    """Every rule at once; see ``mavsim.metrics_bev.match_bev_rules`` for the fields."""
    cost = _cost(pred, txy, gate, u, gate_along, has_depth)
    p_gi, p_err, p_iou = _bev(pred, order, cost, gt_cols, half, tboxes)
    p_ign = np.zeros(pred.shape[0], np.bool_)
    for i in range(pred.shape[0]):
        if p_gi[i] < 0:
            for c in ign_cols:
                if cost[i, c] < np.inf:
                    p_ign[i] = True
                    break
    all_cols = np.arange(txy.shape[0])
    a_gi, a_err, a_iou = _bev(pred, order, cost, all_cols, half, tboxes)
    k = thr.size
    n = pred.shape[0]
    t_gi = np.full((k, n), -1, np.int64)
    t_val = np.zeros((k, n))
    t_ign = np.zeros((k, n), np.bool_)
    if k:
        iou, crowd = _overlaps(pred, half, tboxes, tarea, gt_cols, ign_cols)
        for t in range(k):
            t_gi[t], t_val[t], t_ign[t] = _best(iou, crowd, order, thr[t])
    return p_gi, p_err, p_iou, p_ign, a_gi, a_err, a_iou, t_gi, t_val, t_ign
