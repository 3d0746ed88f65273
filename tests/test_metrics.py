"""Detection metrics (mavsim.metrics): hand-made cases with known answers, and properties."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mavsim.metrics import (
    DetectionTally,
    Match,
    MetricsError,
    average_precision,
    best_iou_per_truth,
    bev_box_iou,
    bev_gate_m,
    box_iou_matrix,
    match_bev,
    match_boxes,
)


# ---------------------------------------------------------------------------- IoU
def test_box_iou_known_values():
    a = np.array([[0.0, 0.0, 10.0, 10.0], [0.0, 0.0, 0.0, 5.0]])
    b = np.array([[5.0, 0.0, 15.0, 10.0], [0.0, 0.0, 10.0, 10.0], [20.0, 20.0, 30.0, 30.0]])
    iou = box_iou_matrix(a, b)
    np.testing.assert_allclose(iou[0], [50 / 150, 1.0, 0.0])
    np.testing.assert_allclose(iou[1], [0.0, 0.0, 0.0])  # zero area
    np.testing.assert_allclose(box_iou_matrix(b, a), iou.T)
    assert box_iou_matrix(np.zeros((0, 4)), b).shape == (0, 3)


def test_bev_box_iou_known_value():
    # 0.5 m squares offset by 0.25 m: intersection 0.125, union 0.375
    iou = bev_box_iou(np.array([[0.0, 0.0]]), np.array([[0.25, 0.0], [0.5, 0.0]]))
    np.testing.assert_allclose(iou, [[1 / 3, 0.0]])
    np.testing.assert_allclose(bev_box_iou([[0.0, 0.0]], [[0.5, 0.0]], footprint_m=1.0), [[1 / 3]])


def test_metric_input_errors():
    with pytest.raises(MetricsError, match=r"expected shape \(n, 4\)"):
        box_iou_matrix(np.zeros((2, 3)), np.zeros((1, 4)))
    with pytest.raises(MetricsError, match="expected 2 scores"):
        match_boxes(np.zeros((2, 4)), np.zeros(3), np.zeros((1, 4)))
    with pytest.raises(MetricsError, match=r"iou_threshold: must be in \(0, 1\]"):
        match_boxes(np.zeros((0, 4)), np.zeros(0), np.zeros((0, 4)), iou_threshold=0.0)
    with pytest.raises(MetricsError, match="origin_xy_m"):
        match_bev(np.zeros((1, 2)), np.ones(1), np.zeros((1, 2)), origin_xy_m=[0.0])
    with pytest.raises(ValueError, match="gate_m and gate_rel"):
        bev_gate_m(10.0, gate_m=-1.0)


# ---------------------------------------------------------------------------- matching
def test_match_boxes_is_greedy_by_score():
    gt = np.array([[0.0, 0.0, 10.0, 10.0]])
    pred = np.array([[0.0, 0.0, 10.0, 9.0], [1.0, 0.0, 10.0, 7.0]])  # IoU 0.9 and 0.63
    # the lower-IoU prediction has the higher score: it takes the truth, the better box is a FP
    m = match_boxes(pred, np.array([0.6, 0.9]), gt)
    assert m.tp.tolist() == [False, True]
    assert m.gt_index.tolist() == [-1, 0]
    np.testing.assert_allclose(m.iou, [0.0, 0.63])
    # swap the scores and the better box wins
    m = match_boxes(pred, np.array([0.9, 0.6]), gt)
    assert m.tp.tolist() == [True, False]


def test_match_boxes_takes_best_free_truth_and_threshold():
    gt = np.array([[0.0, 0.0, 10.0, 10.0], [2.0, 0.0, 12.0, 10.0]])
    pred = np.array([[1.0, 0.0, 11.0, 10.0], [2.0, 0.0, 12.0, 10.0], [50.0, 50.0, 60.0, 60.0]])
    m = match_boxes(pred, np.array([0.9, 0.8, 0.7]), gt)
    # first prediction ties on both truths (IoU 9/11): the lower index; the second gets the other
    assert m.gt_index.tolist() == [0, 1, -1]
    np.testing.assert_allclose(m.iou, [9 / 11, 1.0, 0.0])
    strict = match_boxes(pred, np.array([0.9, 0.8, 0.7]), gt, iou_threshold=0.95)
    assert strict.gt_index.tolist() == [-1, 1, -1]
    np.testing.assert_allclose(m.iou_per_truth(2), [9 / 11, 1.0])
    np.testing.assert_allclose(strict.iou_per_truth(3), [0.0, 1.0, 0.0])


def test_match_bev_gate_is_range_dependent():
    origin = np.array([0.0, 0.0])
    gt = np.array([[10.0, 0.0], [50.0, 0.0]])
    pred = np.array([[10.0, 2.0], [50.0, 2.0]])  # both 2 m off
    m = match_bev(pred, np.array([0.9, 0.8]), gt, origin)
    # gate at 10 m: max(1.5, 0.8) = 1.5 < 2 -> FP; at 50 m: max(1.5, 4.0) = 4.0 -> TP
    assert m.gt_index.tolist() == [-1, 1]
    np.testing.assert_allclose(m.error_m, [np.nan, 2.0])
    # a fixed gate (gate_rel 0) misses the far one too
    assert not match_bev(pred, np.array([0.9, 0.8]), gt, origin, gate_rel=0.0).tp.any()
    np.testing.assert_allclose(bev_gate_m([10.0, 50.0]), [1.5, 4.0])


def test_match_bev_greedy_nearest_unmatched():
    origin = np.array([0.0, 0.0])
    gt = np.array([[20.0, 0.0], [20.0, 1.0]])
    pred = np.array([[20.0, 0.9], [20.0, 0.95], [20.0, 0.1]])
    m = match_bev(pred, np.array([0.5, 0.9, 0.7]), gt, origin)
    # by score: p1 (0.9) takes its nearest truth 1; p2 (0.7) takes truth 0; p0 is left
    assert m.gt_index.tolist() == [-1, 1, 0]
    np.testing.assert_allclose(m.error_m, [np.nan, 0.05, 0.1])
    assert m.iou[0] == 0.0 and m.iou[1] > 0.8


# ---------------------------------------------------------------------------- AP
def reference_ap(scores, tp, n_gt):
    """COCO 101-point AP written out literally (one recall point at a time)."""
    order = sorted(range(len(scores)), key=lambda i: -scores[i])
    tps = fps = 0
    prec, rec = [], []
    for i in order:
        tps += bool(tp[i])
        fps += not tp[i]
        prec.append(tps / (tps + fps))
        rec.append(tps / n_gt)
    for i in range(len(prec) - 2, -1, -1):
        prec[i] = max(prec[i], prec[i + 1])
    total = 0.0
    for j in range(101):
        r = j / 100
        k = next((i for i, x in enumerate(rec) if x >= r - 1e-9), None)
        total += prec[k] if k is not None else 0.0
    return total / 101


def test_ap_of_perfect_ranking_is_one():
    assert average_precision(np.array([0.9, 0.8, 0.1]), np.array([True, True, True]), 3) == 1.0
    # TPs ranked above every FP: still perfect
    assert average_precision(np.array([0.9, 0.8, 0.1]), np.array([True, True, False]), 2) == 1.0


def test_ap_of_known_pr_curve():
    # ranks TP, FP, TP, FP with 3 truths: recall 1/3, 1/3, 2/3, 2/3; envelope 1, 2/3, 2/3, 1/2.
    # recall points 0..0.33 (34) -> 1, 0.34..0.66 (33) -> 2/3, 0.67..1 (34) -> 0
    ap = average_precision(np.array([0.9, 0.8, 0.7, 0.6]), np.array([1, 0, 1, 0], bool), 3)
    assert ap == pytest.approx((34 + 33 * 2 / 3) / 101, abs=1e-12)
    assert ap == pytest.approx(56 / 101, abs=1e-12)


def test_ap_edge_cases():
    assert average_precision(np.zeros(0), np.zeros(0, bool), 0) is None
    assert average_precision(np.zeros(0), np.zeros(0, bool), 4) == 0.0
    assert average_precision(np.array([0.5, 0.4]), np.array([False, False]), 2) == 0.0
    with pytest.raises(MetricsError, match="less than the 2 true positives"):
        average_precision(np.array([0.5, 0.4]), np.array([True, True]), 1)


@settings(max_examples=80, deadline=None)
@given(
    data=st.data(),
    n=st.integers(0, 25),
    extra_gt=st.integers(0, 5),
)
def test_ap_matches_literal_reference(data, n, extra_gt):
    # distinct scores, so the ranking does not depend on how ties are broken
    scores = data.draw(
        hnp.arrays(np.float64, n, elements=st.floats(0, 1), unique=True), label="scores"
    )
    tp = data.draw(hnp.arrays(np.bool_, n), label="tp")
    n_gt = int(tp.sum()) + extra_gt
    if n_gt == 0:
        assert average_precision(scores, tp, n_gt) is None
        return
    ap = average_precision(scores, tp, n_gt)
    assert 0.0 <= ap <= 1.0
    assert ap == pytest.approx(reference_ap(scores.tolist(), tp.tolist(), n_gt), abs=1e-12)


# ---------------------------------------------------------------------------- tally
def test_tally_pools_frames():
    tally = DetectionTally()
    gt1 = np.array([[0.0, 0.0, 10.0, 10.0], [20.0, 0.0, 30.0, 10.0]])
    p1 = np.array([[0.0, 0.0, 10.0, 10.0], [50.0, 50.0, 60.0, 60.0]])
    s1 = np.array([0.9, 0.8])
    tally.add(match_boxes(p1, s1, gt1), len(gt1), s1)
    gt2 = np.array([[0.0, 0.0, 10.0, 10.0]])
    p2 = np.array([[0.0, 0.0, 10.0, 8.0]])
    s2 = np.array([0.3])
    tally.add(match_boxes(p2, s2, gt2), len(gt2), s2)
    out = tally.summary()
    # pooled ranking TP (0.9), FP (0.8), TP (0.3); 3 truths
    assert (out["tp"], out["fp"], out["fn"], out["n_gt"], out["n_pred"]) == (2, 1, 1, 3, 3)
    assert out["precision"] == pytest.approx(2 / 3)
    assert out["recall"] == pytest.approx(2 / 3)
    assert out["f1"] == pytest.approx(2 / 3)
    assert out["mean_iou"] == pytest.approx((1.0 + 0.8) / 2)
    assert out["ap"] == pytest.approx(56 / 101)
    hi = tally.summary(score_threshold=0.5)
    assert (hi["tp"], hi["fp"], hi["fn"]) == (1, 1, 2)
    assert hi["precision"] == pytest.approx(0.5) and hi["recall"] == pytest.approx(1 / 3)
    assert hi["f1"] == pytest.approx(2 * 1 / (2 * 1 + 1 + 2))
    assert hi["mean_iou"] == pytest.approx(1.0)
    assert hi["ap"] == out["ap"]  # AP ranks every prediction, whatever the threshold


def test_tally_conventions_are_json_safe():
    empty = DetectionTally().summary()
    assert empty == {
        "precision": None,
        "recall": None,
        "f1": None,
        "ap": None,
        "mean_iou": None,
        "tp": 0,
        "fp": 0,
        "fn": 0,
        "n_gt": 0,
        "n_pred": 0,
        "ignored": 0,
    }
    tally = DetectionTally()
    tally.add(Match(np.zeros(0, bool), np.zeros(0, np.int64), np.zeros(0)), 2, np.zeros(0))
    missed = tally.summary()
    assert missed["precision"] is None and missed["recall"] == 0.0 and missed["f1"] == 0.0
    assert missed["ap"] == 0.0 and missed["fn"] == 2
    tally = DetectionTally()
    m = match_boxes(np.array([[0.0, 0.0, 1.0, 1.0]]), np.array([0.7]), np.zeros((0, 4)))
    tally.add(m, 0, np.array([0.7]))
    ghost = tally.summary()
    assert ghost["precision"] == 0.0 and ghost["recall"] is None and ghost["f1"] == 0.0
    for out in (empty, missed, ghost):
        json.dumps(out, allow_nan=False)


def test_tally_rejects_inconsistent_frames():
    m = Match(np.array([True]), np.array([0]), np.array([1.0]))
    with pytest.raises(MetricsError, match="expected 1 scores"):
        DetectionTally().add(m, 1, np.zeros(2))
    with pytest.raises(MetricsError, match="less than the frame's 1 true positives"):
        DetectionTally().add(m, 0, np.ones(1))


# ---------------------------------------------------------------------------- paper's rule
def test_best_iou_per_truth():
    ego = np.array([0.4, 0.0, np.nan, 0.9])
    helper = np.array([0.7, 0.5, 0.6, np.nan])
    np.testing.assert_allclose(best_iou_per_truth(ego, helper), [0.7, 0.5, 0.6, 0.9])
    helpers = np.array([[0.7, 0.5, 0.6, np.nan], [0.2, 0.8, np.nan, np.nan]])
    np.testing.assert_allclose(best_iou_per_truth(ego, helpers), [0.7, 0.8, 0.6, 0.9])
    assert best_iou_per_truth(np.array([np.nan]), np.array([np.nan])).tolist() == [0.0]
    with pytest.raises(MetricsError, match="do not line up"):
        best_iou_per_truth(np.zeros(3), np.zeros(2))
