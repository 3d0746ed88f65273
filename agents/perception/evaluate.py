"""COCO-style evaluation of pedestrian detectors on held-out mavsim renders.

Matching: per frame, detections in descending score take the unmatched ground-truth box of
highest IoU >= 0.5 (true positive); a detection that instead overlaps an ignore box (a partly
visible pedestrian, or one outside the distance band) by IoU >= 0.5 is ignored; the rest are
false positives. For a distance band, ground truth outside the band is ignored and false
positives are binned by the distance their box height implies (``f * 1.72 m / h``). AP@0.5 is
COCO's 101-point interpolated precision over the whole score range: ``evaluate_detector``
collects detections down to ``AP_SCORE_FLOOR`` (not only those above the operating threshold,
which would cut the precision-recall curve off at the operating recall); precision, recall, F1
and mean IoU are reported at the operating threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.perception.data import LabelledFrame
from agents.perception.detector import Detections, box_iou

IOU_MATCH = 0.5
AP_SCORE_FLOOR = 0.01  # detections down to this score enter AP (COCO keeps all, up to 100)
MEAN_HEIGHT_M = 1.72
BOOTSTRAP_RESAMPLES = 1000  # scene resamples for the AP interval
BOOTSTRAP_SEED = 2024
BANDS_M: dict[str, tuple[float, float]] = {
    "0-30": (0.0, 30.0),
    "30-60": (30.0, 60.0),
    "60-100": (60.0, 100.0),
    "100+": (100.0, float("inf")),
}


@dataclass
class _Tally:
    scores: list[float]
    tp: list[bool]
    ious: list[float]
    n_gt: int = 0


def _match_frame(
    frame: LabelledFrame, det: Detections, lo: float, hi: float, focal_px: float, tally: _Tally
) -> None:
    in_band = (frame.distance_m >= lo) & (frame.distance_m < hi)
    gt = frame.boxes[in_band]
    ignore = (
        np.concatenate([frame.ignore, frame.boxes[~in_band]]) if (~in_band).any() else frame.ignore
    )
    tally.n_gt += len(gt)
    order = np.argsort(-det.scores, kind="stable")
    boxes, scores = det.boxes_xyxy_px[order], det.scores[order]
    used = np.zeros(len(gt), bool)
    iou_gt = box_iou(boxes, gt) if len(gt) and len(boxes) else np.zeros((len(boxes), len(gt)))
    iou_ig = box_iou(boxes, ignore) if len(ignore) and len(boxes) else np.zeros((len(boxes), 0))
    for k in range(len(boxes)):
        cand = np.where(used, -1.0, iou_gt[k]) if len(gt) else np.zeros(0)
        j = int(np.argmax(cand)) if cand.size else -1
        if j >= 0 and cand[j] >= IOU_MATCH:
            used[j] = True
            tally.scores.append(float(scores[k]))
            tally.tp.append(True)
            tally.ious.append(float(cand[j]))
            continue
        if iou_ig.shape[1] and iou_ig[k].max() >= IOU_MATCH:
            continue
        h = max(float(boxes[k, 3] - boxes[k, 1]), 1.0)
        d_est = focal_px * MEAN_HEIGHT_M / h
        if lo <= d_est < hi:
            tally.scores.append(float(scores[k]))
            tally.tp.append(False)
            tally.ious.append(0.0)


def _ap(scores: np.ndarray, tp: np.ndarray, n_gt: int) -> float | None:
    """COCO 101-point interpolated AP; None without ground truth (JSON null, never NaN)."""
    if n_gt == 0:
        return None
    order = np.argsort(-scores, kind="stable")
    tp_c = np.cumsum(tp[order])
    fp_c = np.cumsum(~tp[order])
    recall = tp_c / n_gt
    precision = tp_c / np.maximum(tp_c + fp_c, 1)
    prec_env = np.maximum.accumulate(precision[::-1])[::-1] if precision.size else precision
    ap = 0.0
    for r in np.linspace(0, 1, 101):
        k = np.searchsorted(recall, r, side="left")
        ap += prec_env[k] if k < prec_env.size else 0.0
    return ap / 101


def _summarise(t: _Tally, threshold: float) -> dict[str, float | int]:
    scores = np.asarray(t.scores)
    tp = np.asarray(t.tp, bool)
    ious = np.asarray(t.ious)
    ap = _ap(scores, tp, t.n_gt)
    op = scores >= threshold
    n_tp, n_fp = int(tp[op].sum()), int((~tp[op]).sum())
    precision_op = n_tp / max(n_tp + n_fp, 1)
    recall_op = n_tp / t.n_gt if t.n_gt else None
    f1 = (
        2 * precision_op * recall_op / (precision_op + recall_op)
        if recall_op is not None and (precision_op + recall_op) > 0
        else 0.0
    )
    mean_iou = float(ious[op & tp].mean()) if (op & tp).any() else 0.0
    return {
        "ap50": None if ap is None else round(ap, 4),
        "precision": round(precision_op, 4),
        "recall": None if recall_op is None else round(recall_op, 4),
        "f1": round(f1, 4),
        "mean_iou": round(mean_iou, 4),
        "n_gt": t.n_gt,
        "tp": n_tp,
        "fp": n_fp,
    }


def _bootstrap_ap_ci(
    per_frame: list[_Tally], groups: np.ndarray, rng: np.random.Generator
) -> list[float] | None:
    """95 % interval of AP over scenes drawn with replacement (``BOOTSTRAP_RESAMPLES`` draws)."""
    names = np.unique(groups)
    parts = []
    for g in names:
        ts = [t for t, k in zip(per_frame, groups, strict=True) if k == g]
        parts.append(
            (
                np.asarray([s for t in ts for s in t.scores], np.float64),
                np.asarray([x for t in ts for x in t.tp], bool),
                sum(t.n_gt for t in ts),
            )
        )
    aps = []
    for _ in range(BOOTSTRAP_RESAMPLES):
        pick = rng.integers(len(parts), size=len(parts))
        n_gt = sum(parts[i][2] for i in pick)
        ap = _ap(
            np.concatenate([parts[i][0] for i in pick]),
            np.concatenate([parts[i][1] for i in pick]),
            n_gt,
        )
        if ap is not None:
            aps.append(ap)
    if not aps:
        return None
    lo, hi = np.percentile(aps, [2.5, 97.5])
    return [round(float(lo), 4), round(float(hi), 4)]


def ci_half_width(ci: list[float] | None) -> float | None:
    """Half the width of an ``ap50_ci95`` interval (None stays None)."""
    return None if ci is None else round((ci[1] - ci[0]) / 2, 4)


def evaluate(
    frames: list[LabelledFrame],
    detections: list[Detections],
    threshold: float,
    focal_px: float,
    groups: list[int] | None = None,
) -> dict:
    """Overall, within-60 m and per-distance-band metrics for one set of frames.

    With ``groups`` (the scene of each frame), the overall and within-60 m blocks also get
    ``ap50_ci95``: the 2.5-97.5 % range of AP over scenes resampled with replacement (seeded:
    the same frames give the same interval), the spread a different set of scenes would give.
    """

    def run(lo: float, hi: float, ci: bool = False) -> dict:
        per_frame = []
        for f, d in zip(frames, detections, strict=True):
            per_frame.append(_Tally([], [], []))
            _match_frame(f, d, lo, hi, focal_px, per_frame[-1])
        tally = _Tally(
            [s for t in per_frame for s in t.scores],
            [x for t in per_frame for x in t.tp],
            [x for t in per_frame for x in t.ious],
            sum(t.n_gt for t in per_frame),
        )
        out = _summarise(tally, threshold)
        if ci and groups is not None:
            rng = np.random.default_rng(BOOTSTRAP_SEED)
            out["ap50_ci95"] = _bootstrap_ap_ci(per_frame, np.asarray(groups), rng)
            out["ap50_ci95_half_width"] = ci_half_width(out["ap50_ci95"])
        return out

    out = run(0.0, float("inf"), ci=True)
    out["within_60m"] = run(0.0, 60.0, ci=True)
    out["by_distance"] = {name: run(lo, hi) for name, (lo, hi) in BANDS_M.items()}
    return out


def evaluate_detector(
    detector,
    seeds: list[int],
    views: int = 10,
    batch: int = 11,
    fogs: dict[str, float | None] | None = None,
) -> dict:
    """Evaluate ``detector`` per fog condition (``EVAL_FOGS``) on held-out scene seeds.

    The detector runs with its score threshold lowered to ``AP_SCORE_FLOOR`` (restored after),
    so that AP sees the whole precision-recall curve; the operating point is its own threshold.
    Each frame's camera blur (``LabelledFrame.blur_px``) is passed with it, as in an episode.
    """
    return evaluate_detectors({"_": detector}, seeds, views, batch, fogs)["_"]


def evaluate_detectors(
    detectors: dict,
    seeds: list[int],
    views: int = 10,
    batch: int = 11,
    fogs: dict[str, float | None] | None = None,
) -> dict[str, dict]:
    """``evaluate_detector`` for several detectors on the same frames, each fog's frames
    rendered once: name -> report."""
    from agents.perception.data import EVAL_FOGS, evaluation_set
    from mavsim.scene import parse_scene

    focal_px = parse_scene({}).camera.focal_px
    reports: dict[str, dict] = {name: {} for name in detectors}
    for fog, mor in (fogs or EVAL_FOGS).items():
        per_seed = [evaluation_set([s], mor, views) for s in seeds]
        frames = [f for fs in per_seed for f in fs]
        groups = [s for s, fs in zip(seeds, per_seed, strict=True) for _ in fs]
        for name, detector in detectors.items():
            operating = detector.score_threshold
            dets: list[Detections] = []
            try:
                detector.score_threshold = min(operating, AP_SCORE_FLOOR)
                for i in range(0, len(frames), batch):
                    part = frames[i : i + batch]
                    # the camera's blur goes with its frames, as in an episode (metadata)
                    dets += detector.detect(
                        np.stack([f.image for f in part]), blur_px=[f.blur_px for f in part]
                    )
            finally:
                detector.score_threshold = operating
            reports[name][fog] = {
                "fog_mor_m": mor,
                "frames": len(frames),
                "scenes": len(seeds),
                **evaluate(frames, dets, operating, focal_px, groups),
            }
    return reports
