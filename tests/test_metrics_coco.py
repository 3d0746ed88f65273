"""The episode's image-plane AP against the reference COCO implementation (pycocotools) on the
same detections, with and without ignore regions (COCO crowd
regions); and the ignore rule in BEV."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from mavsim import metrics
from mavsim.metrics import DetectionTally, match_bev, match_boxes

pytest.importorskip("pycocotools")
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval


def _frames(seed: int, n_frames: int = 12):
    """Random frames: truth boxes, some marked ignore, and noisy detections with spurious ones."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_frames):
        g = int(rng.integers(0, 7))
        xy = rng.uniform(0, 280, (g, 2))
        wh = rng.uniform(6, 40, (g, 2))
        gt = np.concatenate([xy, xy + wh], axis=1)
        ignore = rng.random(g) < 0.25
        keep = rng.random(g) < 0.8
        det = gt[keep] + rng.normal(0, 3.0, (int(keep.sum()), 4))
        det[:, 2:] = np.maximum(det[:, 2:], det[:, :2] + 1.0)
        k = int(rng.integers(0, 3))
        fxy = rng.uniform(0, 280, (k, 2))
        det = np.concatenate([det, np.concatenate([fxy, fxy + rng.uniform(6, 30, (k, 2))], 1)])
        scores = rng.uniform(0.05, 1.0, len(det))
        out.append((gt, ignore, det, scores))
    return out


def _coco_ap(frames) -> float:
    images, anns, dets = [], [], []
    for i, (gt, ignore, det, scores) in enumerate(frames):
        images.append({"id": i, "width": 320, "height": 320})
        for b, ig in zip(gt, ignore, strict=True):
            w, h = b[2] - b[0], b[3] - b[1]
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i,
                    "category_id": 1,
                    "bbox": [b[0], b[1], w, h],
                    "area": w * h,
                    "iscrowd": int(ig),
                }
            )
        for b, s in zip(det, scores, strict=True):
            dets.append(
                {
                    "image_id": i,
                    "category_id": 1,
                    "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]],
                    "score": float(s),
                }
            )
    with contextlib.redirect_stdout(io.StringIO()):
        gt_api = COCO()
        gt_api.dataset = {"images": images, "annotations": anns, "categories": [{"id": 1}]}
        gt_api.createIndex()
        dt_api = gt_api.loadRes(dets)
        ev = COCOeval(gt_api, dt_api, "bbox")
        ev.params.iouThrs = np.array([0.5])
        ev.params.maxDets = [100]
        ev.params.areaRng = [[0, 1e10]]
        ev.params.areaRngLbl = ["all"]
        ev.evaluate()
        ev.accumulate()
    return float(ev.eval["precision"][0, :, 0, 0, 0].mean())


def _ours(frames, with_ignore: bool) -> float | None:
    tally = DetectionTally()
    for gt, ignore, det, scores in frames:
        if with_ignore:
            m = match_boxes(det, scores, gt[~ignore], ignore_boxes=gt[ignore])
            tally.add(m, int((~ignore).sum()), scores)
        else:
            tally.add(match_boxes(det, scores, gt), len(gt), scores)
    return tally.summary()["ap"]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_ignore", [False, True])
def test_image_ap_matches_pycocotools(seed: int, with_ignore: bool, monkeypatch) -> None:
    frames = _frames(seed)
    if not with_ignore:
        frames = [(g, np.zeros(len(g), bool), d, s) for g, _i, d, s in frames]
    coco = _coco_ap(frames)
    ours = _ours(frames, with_ignore)
    assert ours is not None
    # mavsim counts a recall k / n_gt equal to a recall point up to rounding as reaching it
    # (RECALL_EPS); pycocotools compares the floats as they are (9 / 30 < 0.3 there). With
    # that tolerance off the two agree exactly; with it, ours is never below COCO's.
    assert ours >= coco - 1e-12
    monkeypatch.setattr(metrics, "RECALL_EPS", 0.0)
    assert _ours(frames, with_ignore) == pytest.approx(coco, abs=1e-9)


def test_ignore_region_is_neither_tp_nor_fp() -> None:
    gt = np.array([[0.0, 0.0, 10.0, 20.0]])
    ign = np.array([[50.0, 0.0, 60.0, 20.0]])
    det = np.array([[0.0, 0.0, 10.0, 20.0], [50.0, 0.0, 60.0, 20.0], [100.0, 0, 110, 20]])
    m = match_boxes(det, np.array([0.9, 0.8, 0.7]), gt, ignore_boxes=ign)
    assert m.tp.tolist() == [True, False, False]
    assert m.ignored.tolist() == [False, True, False]
    tally = DetectionTally()
    tally.add(m, 1, np.array([0.9, 0.8, 0.7]))
    s = tally.summary()
    assert (s["tp"], s["fp"], s["fn"], s["ignored"]) == (1, 1, 0, 1)
    # BEV: a detection near an unseen pedestrian is ignored, a far one is a false positive
    mb = match_bev(
        np.array([[30.0, 0.0], [60.0, 0.0], [90.0, 9.0]]),
        np.array([0.9, 0.8, 0.7]),
        np.array([[30.2, 0.0]]),
        origin_xy_m=np.zeros(2),
        ignore_xy_m=np.array([[60.5, 0.3]]),
    )
    assert mb.tp.tolist() == [True, False, False]
    assert mb.ignored.tolist() == [False, True, False]


def test_depth_gate_follows_the_line_of_sight() -> None:
    gt = np.array([[80.0, 0.0]])
    along = np.array([[88.0, 0.0]])  # 8 m deeper: a monocular depth error at 80 m
    across = np.array([[80.0, 8.0]])  # 8 m sideways: another pedestrian
    k = 1.0 / (277.0 * 1.4)  # 16.5 m along the sight at 80 m
    s = np.array([0.9])
    assert match_bev(along, s, gt, np.zeros(2), depth_gate_per_m2=k).tp.all()
    assert not match_bev(across, s, gt, np.zeros(2), depth_gate_per_m2=k).tp.any()
    assert not match_bev(along, s, gt, np.zeros(2)).tp.any()
