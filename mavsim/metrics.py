"""Detection metrics against ground truth: IoU, greedy matching, AP, precision / recall / F1.

Plain arrays in, plain numbers out (no ``agents`` import), so the episode loop, the detector's
evaluation and the tests all score detections one way.

Conventions:

* Boxes are continuous (x1, y1, x2, y2) in px with no +1 (the renderer's convention); a box of
  zero area has IoU 0 with everything.
* Matching is COCO's greedy rule: predictions in descending score (ties: the earlier
  prediction first) each take the still-unmatched ground truth they overlap best (image IoU
  >= threshold) or lie nearest to (BEV, within the range-dependent gate).
* BEV gate: ``max(gate_m, gate_rel * range)`` with range the horizontal distance from the
  observer (``origin_xy_m``) to the ground truth: monocular back-projection error grows along
  the viewing ray roughly with range^2 / (f * camera height) per pixel, so a fixed gate either
  misses far matches or merges near neighbours.
* AP is COCO's 101-point interpolated average precision of all predictions ever added, pooled
  and ranked by score (the operating threshold does not cut the ranking).
* Ignore regions (COCO's crowd rule, which is how pycocotools ignores ground truth): a
  prediction that matches no ground truth but overlaps an ignore region (image: intersection
  over its own area >= the threshold; BEV: within the region's gate) is neither a true nor a
  false positive (``Match.ignored``; ``DetectionTally.add`` drops it); a region absorbs any
  number of predictions.
* Undefined ratios are ``None`` (JSON ``null``), never NaN: precision with no prediction at the
  threshold, recall and AP with no ground truth, F1 = 2 TP / (2 TP + FP + FN) with neither,
  mean IoU with no true positive.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mavsim.errors import UserError

RECALL_POINTS = np.linspace(0.0, 1.0, 101)
RECALL_EPS = 1e-9  # recall k / n_gt equal to a recall point up to rounding counts as reaching it
DEFAULT_FOOTPRINT_M = 0.5  # side of a pedestrian's square footprint in BEV (shoulder width)


class MetricsError(UserError):
    """Arrays of the wrong shape, length or value given to a metric."""


def _boxes(name: str, value: np.ndarray) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 4))
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise MetricsError(f"{name}: expected shape (n, 4) boxes x1, y1, x2, y2, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise MetricsError(f"{name}: boxes must be finite, got NaN or inf")
    return arr


def _points(name: str, value: np.ndarray) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise MetricsError(f"{name}: expected shape (n, 2) points x, y in m, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise MetricsError(f"{name}: points must be finite, got NaN or inf")
    return arr


def _scores(name: str, value: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape[0] != n:
        raise MetricsError(f"{name}: expected {n} scores (one per prediction), got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        raise MetricsError(f"{name}: scores must be finite, got NaN or inf")
    return arr


def box_iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of boxes ``a`` (n, 4) and ``b`` (m, 4), continuous x1, y1, x2, y2: (n, m).

    Raises:
        MetricsError: not (n, 4) finite arrays.
    """
    a, b = _boxes("a", a), _boxes("b", b)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0.0, None) * np.clip(y2 - y1, 0.0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0.0, None) * np.clip(a[:, 3] - a[:, 1], 0.0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0.0, None) * np.clip(b[:, 3] - b[:, 1], 0.0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-300), 0.0)


def crowd_overlap(pred: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """(n, m) intersection of each prediction with each region over the prediction's area
    (COCO's IoU with a crowd region); 0 for a prediction of zero area."""
    p, r = _boxes("pred", pred), _boxes("regions", regions)
    w = np.clip(
        np.minimum(p[:, None, 2], r[None, :, 2]) - np.maximum(p[:, None, 0], r[None, :, 0]), 0, None
    )
    h = np.clip(
        np.minimum(p[:, None, 3], r[None, :, 3]) - np.maximum(p[:, None, 1], r[None, :, 1]), 0, None
    )
    area = np.clip(p[:, 2] - p[:, 0], 0, None) * np.clip(p[:, 3] - p[:, 1], 0, None)
    return np.where(area[:, None] > 0, w * h / np.maximum(area[:, None], 1e-300), 0.0)


def _pair_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise IoU of equal-length box arrays a[i], b[i] (no validation)."""
    w = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0.0, None)
    h = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0.0, None)
    inter = w * h
    union = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union -= inter
    return np.where(union > 0, inter / np.maximum(union, 1e-300), 0.0)


def footprint_boxes(xy_m: np.ndarray, footprint_m: float = DEFAULT_FOOTPRINT_M) -> np.ndarray:
    """Axis-aligned square footprints (x1, y1, x2, y2) in m of side ``footprint_m`` at ``xy_m``."""
    xy = _points("xy_m", xy_m)
    if not footprint_m > 0:
        raise MetricsError(f"footprint_m: must be > 0, got {footprint_m}")
    half = 0.5 * footprint_m
    return np.concatenate([xy - half, xy + half], axis=1)


def bev_box_iou(
    a_xy_m: np.ndarray, b_xy_m: np.ndarray, footprint_m: float = DEFAULT_FOOTPRINT_M
) -> np.ndarray:
    """Pairwise BEV IoU (n, m) of square pedestrian footprints of side ``footprint_m``.

    Two squares of side s whose centres are dx, dy apart have IoU
    ``(s - |dx|)(s - |dy|) / (2 s^2 - (s - |dx|)(s - |dy|))``, zero once either offset reaches s.
    With the 0.5 m default a 10 cm error already drops it to 0.67, so it only grades near-range
    localisation; ``match_bev``'s range-dependent gate is the matching rule.
    """
    return box_iou_matrix(
        footprint_boxes(a_xy_m, footprint_m), footprint_boxes(b_xy_m, footprint_m)
    )


def bev_gate_m(range_m: np.ndarray, gate_m: float = 1.5, gate_rel: float = 0.08) -> np.ndarray:
    """Range-dependent BEV association gate ``max(gate_m, gate_rel * range_m)``, m.

    Raises:
        MetricsError: ``gate_m`` < 0 or ``gate_rel`` < 0.
    """
    if not (gate_m >= 0 and gate_rel >= 0):
        raise MetricsError(f"gate_m and gate_rel: must be >= 0, got {gate_m}, {gate_rel}")
    return np.maximum(gate_m, gate_rel * np.asarray(range_m, dtype=np.float64))


@dataclass(frozen=True)
class Match:
    """Result of matching n predictions to ground truth, in prediction order.

    Attributes:
        tp: (n,) bool, the prediction matched a ground truth.
        gt_index: (n,) int, index of the matched ground truth, -1 for a false positive.
        iou: (n,) IoU of the matched pair (image IoU for ``match_boxes``, footprint BEV IoU for
            ``match_bev``), 0 for a false positive.
        error_m: (n,) BEV distance of the matched pair for ``match_bev`` (NaN for false
            positives); None for ``match_boxes``.
    """

    tp: np.ndarray
    gt_index: np.ndarray
    iou: np.ndarray
    error_m: np.ndarray | None = None
    ignored: np.ndarray | None = None
    """(n,) bool, an unmatched prediction that matched an ignore region; None: no regions."""

    def kept(self) -> np.ndarray:
        """(n,) bool, the predictions that count (not ``ignored``)."""
        if self.ignored is None:
            return np.ones(len(self), bool)
        return ~self.ignored

    def __len__(self) -> int:
        return int(self.tp.shape[0])

    def iou_per_truth(self, n_gt: int) -> np.ndarray:
        """(n_gt,) IoU of each ground truth's matched prediction, 0 where it was missed."""
        out = np.zeros(n_gt)
        hit = self.gt_index >= 0
        if hit.any() and int(self.gt_index[hit].max()) >= n_gt:
            raise MetricsError(f"n_gt: {n_gt} is less than a matched ground-truth index")
        out[self.gt_index[hit]] = self.iou[hit]
        return out


def _score_order(scores: np.ndarray) -> np.ndarray:
    """Indices by descending score, ties in prediction order."""
    return np.argsort(-scores, kind="stable")


def _distinct(cols: np.ndarray) -> bool:
    """True when no column index repeats."""
    return len(set(cols.tolist())) == cols.size


def greedy_nearest(cost: np.ndarray, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy assignment on a cost matrix (n, m), inf where a pair may not match: predictions
    in ``order`` each take the free column of least cost (ties: the lower column).

    Returns:
        (gt_index (n,) int, -1 where unmatched; cost (n,) of the matched pair, NaN where not).
    """
    n, m = cost.shape
    gt_index = np.full(n, -1, np.int64)
    err = np.full(n, np.nan)
    if n == 0 or m == 0:
        return gt_index, err
    best = np.argmin(cost, axis=1)
    val = cost[np.arange(n), best]
    hit = np.isfinite(val)
    if _distinct(best[hit]):  # nobody wants another's column: greedy takes each row's best
        gt_index[hit], err[hit] = best[hit], val[hit]
        return gt_index, err
    free = np.ones(m, bool)
    for k in order:
        cand = np.where(free, cost[k], np.inf)
        j = int(np.argmin(cand))
        if np.isfinite(cand[j]):
            free[j] = False
            gt_index[k], err[k] = j, cand[j]
    return gt_index, err


def greedy_best(
    score: np.ndarray, order: np.ndarray, threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy assignment on a similarity matrix (n, m) >= 0: predictions in ``order`` each take
    the free column of highest score if it is >= ``threshold`` (ties: the lower column).

    Returns:
        (gt_index (n,) int, -1 where unmatched; score (n,) of the matched pair, 0 where not).
    """
    n, m = score.shape
    gt_index = np.full(n, -1, np.int64)
    out = np.zeros(n)
    if n == 0 or m == 0:
        return gt_index, out
    best = np.argmax(score, axis=1)
    val = score[np.arange(n), best]
    hit = val >= threshold
    if _distinct(best[hit]):  # nobody wants another's column: greedy takes each row's best
        gt_index[hit], out[hit] = best[hit], val[hit]
        return gt_index, out
    free = np.ones(m, bool)
    for k in order:  # one pass per prediction; vectorised over ground truth
        cand = np.where(free, score[k], -1.0)
        j = int(np.argmax(cand))
        if cand[j] >= threshold:
            free[j] = False
            gt_index[k], out[k] = j, cand[j]
    return gt_index, out


def match_boxes(
    pred_boxes: np.ndarray,
    pred_scores: np.ndarray,
    gt_boxes: np.ndarray,
    iou_threshold: float = 0.5,
    ignore_boxes: np.ndarray | None = None,
) -> Match:
    """COCO-style greedy matching of predicted to ground-truth boxes.

    Predictions in descending score each take the unmatched ground truth of highest IoU, if that
    IoU is >= ``iou_threshold`` (ties: the lower ground-truth index). With ``ignore_boxes``, a
    prediction left unmatched then takes the free ignore region of highest IoU >= the
    threshold and is marked ``ignored``: COCO's crowd rule (``iscrowd``, which is how
    pycocotools ignores ground truth): the overlap is the intersection over the prediction's
    own area, and a region absorbs any number of predictions.

    Args:
        pred_boxes: (n, 4) predicted boxes, px.
        pred_scores: (n,) their scores.
        gt_boxes: (m, 4) ground-truth boxes, px.
        iou_threshold: least IoU of a true positive, in (0, 1].

    Returns:
        ``Match`` in prediction order.

    Raises:
        MetricsError: bad shapes, non-finite values or a threshold outside (0, 1].
    """
    if not 0.0 < iou_threshold <= 1.0:
        raise MetricsError(f"iou_threshold: must be in (0, 1], got {iou_threshold}")
    pred, gt = _boxes("pred_boxes", pred_boxes), _boxes("gt_boxes", gt_boxes)
    scores = _scores("pred_scores", pred_scores, pred.shape[0])
    n, m = pred.shape[0], gt.shape[0]
    if n and m:
        gt_index, iou_out = greedy_best(
            box_iou_matrix(pred, gt), _score_order(scores), iou_threshold
        )
    else:
        gt_index, iou_out = np.full(n, -1, np.int64), np.zeros(n)
    ignored = None
    if ignore_boxes is not None:
        ign = _boxes("ignore_boxes", ignore_boxes)
        ignored = np.zeros(n, bool)
        left = np.flatnonzero(gt_index < 0)
        if left.size and ign.shape[0]:
            ignored[left] = crowd_overlap(pred[left], ign).max(axis=1) >= iou_threshold
    return Match(tp=gt_index >= 0, gt_index=gt_index, iou=iou_out, ignored=ignored)


def match_bev(
    pred_xy_m: np.ndarray,
    pred_scores: np.ndarray,
    gt_xy_m: np.ndarray,
    origin_xy_m: np.ndarray,
    gate_m: float = 1.5,
    gate_rel: float = 0.08,
    footprint_m: float = DEFAULT_FOOTPRINT_M,
    ignore_xy_m: np.ndarray | None = None,
    depth_gate_per_m2: float = 0.0,
) -> Match:
    """Greedy BEV matching: by descending score, each prediction takes the nearest unmatched
    ground truth within ``bev_gate_m(range of that ground truth from origin_xy_m)``; with
    ``depth_gate_per_m2`` > 0 the gate along the line of sight from the origin is
    ``max(that gate, depth_gate_per_m2 * range^2)`` (a monocular camera's depth error grows
    with range^2, its bearing error does not: the fusion's own gate, agents/fusion); with
    ``ignore_xy_m``, one left unmatched that lies within an ignore region's gate is marked
    ``ignored`` (a region absorbs any number, COCO's crowd rule).

    Args:
        pred_xy_m: (n, 2) predicted foot points, m.
        pred_scores: (n,) their scores.
        gt_xy_m: (m, 2) true foot points, m.
        origin_xy_m: (2,) the observer (ego camera) x, y, m: ranges are measured from here.
        gate_m: least gate, m.
        gate_rel: gate per metre of range.
        footprint_m: footprint side for the ``iou`` field (``bev_box_iou``).

    Returns:
        ``Match`` in prediction order, with ``error_m`` the matched distance.

    Raises:
        MetricsError: bad shapes, non-finite values or negative gates.
    """
    pred, gt = _points("pred_xy_m", pred_xy_m), _points("gt_xy_m", gt_xy_m)
    origin = _origin(origin_xy_m)
    scores = _scores("pred_scores", pred_scores, pred.shape[0])
    ign = None if ignore_xy_m is None else _points("ignore_xy_m", ignore_xy_m)
    truth = gt if ign is None else np.concatenate([gt, ign])
    cost = _gated_cost(pred, truth, *_gates(truth, origin, gate_m, gate_rel, depth_gate_per_m2))
    m = gt.shape[0]
    ign_cols = None if ign is None else np.arange(m, truth.shape[0])
    return _bev_match(pred, _score_order(scores), truth, cost, np.arange(m), ign_cols, footprint_m)


def _origin(origin_xy_m: np.ndarray) -> np.ndarray:
    origin = np.asarray(origin_xy_m, dtype=np.float64).reshape(-1)
    if origin.shape != (2,) or not np.isfinite(origin).all():
        raise MetricsError(f"origin_xy_m: expected 2 finite numbers x, y in m, got {origin}")
    return origin


def _gates(
    truth: np.ndarray, origin: np.ndarray, gate_m: float, gate_rel: float, depth_gate_per_m2: float
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """``match_bev``'s gates of truth points: (gate (m,), unit line of sight (m, 2) and gate
    along it (m,), the last two None without a depth gate)."""
    rel = truth - origin
    gate = bev_gate_m(np.hypot(*rel.T), gate_m, gate_rel)
    if not depth_gate_per_m2 > 0:
        return gate, None, None
    rng = np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 1e-9)
    u = np.stack([rel[:, 0] / rng, rel[:, 1] / rng], axis=1)
    return gate, u, np.maximum(gate, depth_gate_per_m2 * rng**2)


def _gated_cost(
    pred: np.ndarray,
    truth: np.ndarray,
    gate: np.ndarray,
    u: np.ndarray | None,
    gate_along: np.ndarray | None,
) -> np.ndarray:
    """(n, m) BEV distance of each prediction to each truth point where the pair lies within
    that point's gates (``_gates``), inf elsewhere."""
    dx = pred[:, None, 0] - truth[None, :, 0]
    dy = pred[:, None, 1] - truth[None, :, 1]
    dist = np.hypot(dx, dy)
    if u is not None and gate_along is not None:
        ux, uy = u[:, 0], u[:, 1]
        along = np.abs(dx * ux[None, :] + dy * uy[None, :])
        across = np.abs(dx * uy[None, :] - dy * ux[None, :])
        ok = (across <= gate[None, :]) & (along <= gate_along[None, :])
    else:
        ok = dist <= gate[None, :]
    return np.where(ok, dist, np.inf)


def _bev_match(
    pred: np.ndarray,
    order: np.ndarray,
    truth: np.ndarray,
    cost: np.ndarray,
    gt_cols: np.ndarray,
    ign_cols: np.ndarray | None,
    footprint_m: float,
) -> Match:
    """``match_bev`` on a prepared cost matrix: the ground truth is ``truth[gt_cols]``, the
    ignore regions ``truth[ign_cols]`` (None: none). A prediction left unmatched is ignored
    iff some ignore point lies within its gate (a region absorbs any number)."""
    gt_index, err = greedy_nearest(cost[:, gt_cols], order)
    tp = gt_index >= 0
    iou = np.zeros(pred.shape[0])
    if tp.any():
        a = footprint_boxes(pred[tp], footprint_m)
        b = footprint_boxes(truth[gt_cols[gt_index[tp]]], footprint_m)
        iou[tp] = _pair_iou(a, b)
    ignored = None
    if ign_cols is not None:
        ignored = ~tp & np.isfinite(cost[:, ign_cols]).any(axis=1)
    return Match(tp=tp, gt_index=gt_index, iou=iou, error_m=err, ignored=ignored)


def match_bev_iou(
    pred_xy_m: np.ndarray,
    pred_scores: np.ndarray,
    gt_xy_m: np.ndarray,
    iou_threshold: float,
    footprint_m: float = DEFAULT_FOOTPRINT_M,
    ignore_xy_m: np.ndarray | None = None,
) -> Match:
    """OpenCOOD's BEV rule: greedy matching on the IoU of the footprint boxes (side
    ``footprint_m``) at ``iou_threshold`` (OpenCOOD reports AP at 0.5 and 0.7)."""
    return match_boxes(
        footprint_boxes(pred_xy_m, footprint_m),
        pred_scores,
        footprint_boxes(gt_xy_m, footprint_m),
        iou_threshold,
        ignore_boxes=None if ignore_xy_m is None else footprint_boxes(ignore_xy_m, footprint_m),
    )


def average_precision(scores: np.ndarray, tp: np.ndarray, n_gt: int) -> float | None:
    """COCO 101-point interpolated AP of ranked predictions; None when ``n_gt`` is 0.

    Precision is made monotone (running maximum from the right); at each recall point r in
    0, 0.01, ..., 1 it takes the envelope at the first rank whose recall reaches r, 0 past the
    last recall reached. Ties in score keep their given order (COCO's stable sort).

    Raises:
        MetricsError: lengths differ or ``n_gt`` is less than the true positives.
    """
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    t = np.asarray(tp, dtype=bool).reshape(-1)
    if s.shape != t.shape:
        raise MetricsError(f"scores and tp: need equal lengths, got {s.shape[0]} and {t.shape[0]}")
    if n_gt < int(t.sum()):
        raise MetricsError(f"n_gt: {n_gt} is less than the {int(t.sum())} true positives")
    if n_gt == 0:
        return None
    t = t[_score_order(s)]
    tp_c = np.cumsum(t)
    recall = tp_c / n_gt
    precision = tp_c / np.arange(1, t.size + 1)
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    k = np.searchsorted(recall, RECALL_POINTS - RECALL_EPS, side="left")
    padded = np.concatenate([envelope, [0.0]])
    return float(padded[k].mean())


def best_iou_per_truth(iou_ego: np.ndarray, iou_helper: np.ndarray) -> np.ndarray:
    """The paper's fusion score per ground truth, ``IoU_s = max(IoU_e, IoU_h)``.

    Args:
        iou_ego: (g,) IoU of the ego's detection of each ground truth (0 if missed, NaN if the
            ego cannot see it).
        iou_helper: (g,) or (k, g) the same for one or k helpers.

    Returns:
        (g,) the best IoU per ground truth over the ego and the helpers; NaN entries count as
        missing, and a truth nobody reports gets 0.

    Raises:
        MetricsError: the shapes do not line up.
    """
    e = np.asarray(iou_ego, dtype=np.float64)
    h = np.asarray(iou_helper, dtype=np.float64)
    if e.ndim != 1 or h.ndim not in (1, 2) or h.shape[-1] != e.shape[0]:
        raise MetricsError(
            f"iou_ego (g,) and iou_helper (g,) or (k, g): shapes {e.shape} and {h.shape} "
            "do not line up"
        )
    stack = np.concatenate([e[None, :], h.reshape(-1, e.shape[0])], axis=0)
    return np.nan_to_num(stack, nan=0.0).max(axis=0) if stack.size else np.zeros(0)


def _ratio(num: float, den: float) -> float | None:
    return float(num / den) if den > 0 else None


@dataclass
class DetectionTally:
    """Accumulates matches over frames or steps; ``summary`` pools them into one set of numbers.

    Example:
        >>> tally = DetectionTally()
        >>> tally.add(match_boxes(pred, scores, gt), len(gt), scores)  # doctest: +SKIP
        >>> tally.summary(score_threshold=0.3)  # doctest: +SKIP
    """

    scores: list[np.ndarray] = field(default_factory=list)
    tp: list[np.ndarray] = field(default_factory=list)
    iou: list[np.ndarray] = field(default_factory=list)
    n_gt: int = 0

    ignored: int = 0

    def add(self, match: Match, n_gt: int, scores: np.ndarray) -> None:
        """Add one frame: its ``Match``, its number of ground truths and the predictions' scores;
        predictions the match marks ``ignored`` are left out (counted in ``ignored``).

        Raises:
            MetricsError: lengths differ, ``n_gt`` < 0 or less than the frame's true positives.
        """
        s = _scores("scores", scores, len(match))
        keep = match.kept()
        self.ignored += int(np.count_nonzero(~keep))
        s = s[keep]
        n_tp = int(np.count_nonzero(match.tp))
        if int(n_gt) < n_tp:
            raise MetricsError(f"n_gt: {n_gt} is less than the frame's {n_tp} true positives")
        self.scores.append(s)
        self.tp.append(np.asarray(match.tp, bool)[keep].copy())
        self.iou.append(np.asarray(match.iou, np.float64)[keep].copy())
        self.n_gt += int(n_gt)

    def summary(self, score_threshold: float = 0.0) -> dict[str, float | int | None]:
        """Pooled metrics; predictions with score >= ``score_threshold`` form the operating point.

        Returns:
            precision, recall, f1, ap (101-point, all predictions), mean_iou (of true positives
            at the threshold), tp, fp, fn, n_gt, n_pred (at the threshold). Undefined ratios are
            None (see the module docstring), so the dict is JSON-safe.
        """
        scores = np.concatenate(self.scores) if self.scores else np.zeros(0)
        tp = np.concatenate(self.tp) if self.tp else np.zeros(0, bool)
        iou = np.concatenate(self.iou) if self.iou else np.zeros(0)
        op = scores >= score_threshold
        n_tp = int(np.count_nonzero(tp & op))
        n_fp = int(np.count_nonzero(~tp & op))
        n_fn = self.n_gt - n_tp
        return {
            "precision": _ratio(n_tp, n_tp + n_fp),
            "recall": _ratio(n_tp, self.n_gt),
            "f1": _ratio(2 * n_tp, 2 * n_tp + n_fp + n_fn),
            "ap": average_precision(scores, tp, self.n_gt),
            "mean_iou": float(iou[tp & op].mean()) if n_tp else None,
            "tp": n_tp,
            "fp": n_fp,
            "fn": n_fn,
            "n_gt": self.n_gt,
            "n_pred": int(np.count_nonzero(op)),
            "ignored": self.ignored,
        }
