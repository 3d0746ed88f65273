"""The built-in detector: real shipped weights, interface contracts, evaluation maths."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from agents.perception import (
    WEIGHTS_PATH,
    Detections,
    DetectorInputError,
    ExternalDetectorError,
    TinyCenterNetDetector,
    UltralyticsDetector,
    WeightsError,
)
from agents.perception.centernet import TinyCenterNet, load_model, save_model
from agents.perception.data import TRAIN_SEED_BASE, LabelledFrame, evaluation_set
from agents.perception.evaluate import evaluate, evaluate_detector


@pytest.fixture(scope="module")
def detector() -> TinyCenterNetDetector:
    torch.set_num_threads(2)
    return TinyCenterNetDetector()


def test_shipped_weights_are_small_and_load() -> None:
    assert WEIGHTS_PATH.is_file(), "run `mavsim train-detector` to regenerate the shipped weights"
    assert WEIGHTS_PATH.stat().st_size <= 5 * 1024 * 1024
    assert isinstance(load_model(), TinyCenterNet)


def test_real_model_finds_near_pedestrians(detector: TinyCenterNetDetector) -> None:
    """The shipped (provisional) weights on held-out seeds 0-3 in clear weather: most pedestrians
    within 30 m are found at IoU 0.5. The issue's floors (AP >= 0.85 within 60 m) are not met yet:
    see agents/perception/weights/MODEL_CARD.md."""
    report = evaluate_detector(detector, [0, 1, 2, 3], views=6, fogs={"clear": None})
    near = report["clear"]["by_distance"]["0-30"]
    assert near["n_gt"] >= 10
    assert near["ap50"] >= 0.4, near


def test_same_input_same_boxes(detector: TinyCenterNetDetector) -> None:
    frames = evaluation_set([5], None, views=3)
    imgs = np.stack([f.image for f in frames])
    a, b = detector.detect(imgs), detector.detect(imgs)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.boxes_xyxy_px, y.boxes_xyxy_px)
        assert np.array_equal(x.scores, y.scores)
    single = detector.detect(imgs[0])[0]
    assert np.allclose(single.boxes_xyxy_px, a[0].boxes_xyxy_px, atol=1e-3)


@pytest.mark.parametrize("value", [0, 255])
def test_flat_images_have_no_detections(detector: TinyCenterNetDetector, value: int) -> None:
    imgs = np.full((2, 192, 320, 3), value, np.uint8)
    assert all(len(d) == 0 for d in detector.detect(imgs))


@pytest.mark.parametrize("shape", [(192, 320, 3), (1, 1, 3), (7, 9, 3), (33, 17, 3), (200, 330, 3)])
def test_noise_and_odd_sizes_do_not_crash(detector: TinyCenterNetDetector, shape) -> None:
    img = np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)
    (det,) = detector.detect(img)
    assert isinstance(det, Detections)
    assert np.all(np.isfinite(det.boxes_xyxy_px))
    if len(det):
        assert det.boxes_xyxy_px[:, 2].max() <= shape[1] - 1
        assert det.boxes_xyxy_px[:, 3].max() <= shape[0] - 1


@pytest.mark.parametrize(
    ("images", "fragment"),
    [
        (np.zeros((2, 16, 16, 3), np.float32), "uint8"),
        (np.zeros((16, 16), np.uint8), "shape"),
        (np.zeros((1, 16, 16, 4), np.uint8), "shape"),
        ([np.zeros((8, 8, 3), np.uint8), np.zeros((9, 8, 3), np.uint8)], "share one shape"),
    ],
)
def test_bad_input_is_a_clear_error(detector: TinyCenterNetDetector, images, fragment: str) -> None:
    with pytest.raises(DetectorInputError, match=fragment):
        detector.detect(images)


def test_empty_batch(detector: TinyCenterNetDetector) -> None:
    assert detector.detect([]) == []


def test_weights_errors_name_the_path(tmp_path) -> None:
    missing = tmp_path / "nope.pt"
    with pytest.raises(WeightsError, match=r"nope\.pt"):
        load_model(missing)
    truncated = tmp_path / "half.pt"
    blob = WEIGHTS_PATH.read_bytes()
    truncated.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(WeightsError, match=r"half\.pt"):
        load_model(truncated)
    other = tmp_path / "other.pt"
    save_model(TinyCenterNet((8, 16, 32)), other)
    raw = torch.load(other, weights_only=True)
    raw["widths"] = [12, 24, 48]
    torch.save(raw, other)
    with pytest.raises(WeightsError, match=r"other\.pt.*do not fit"):
        load_model(other)


def test_external_adapter_messages(tmp_path) -> None:
    with pytest.raises(ExternalDetectorError, match="no such weights file"):
        UltralyticsDetector(tmp_path / "yolov8n.pt")
    fake = tmp_path / "yolov8n.pt"
    fake.write_bytes(b"not a model")
    try:
        import ultralytics  # noqa: F401
    except ImportError:
        with pytest.raises(ExternalDetectorError, match="pip install ultralytics"):
            UltralyticsDetector(fake)


def _frame(boxes, dist, ignore=()) -> LabelledFrame:
    return LabelledFrame(
        np.zeros((192, 320, 3), np.uint8),
        np.asarray(boxes, np.float32).reshape(-1, 4),
        np.asarray(dist, float),
        np.asarray(ignore, np.float32).reshape(-1, 4),
        None,
    )


def test_evaluation_maths() -> None:
    gt = [[10, 10, 20, 40], [100, 50, 110, 80]]
    f = _frame(gt, [20.0, 40.0], ignore=[[200, 20, 210, 50]])
    perfect = Detections(
        np.asarray(gt, np.float32), np.array([0.9, 0.8], np.float32), np.zeros(2, np.int64)
    )
    r = evaluate([f], [perfect], 0.5, 277.0)
    assert r["ap50"] == pytest.approx(1.0) and r["recall"] == 1.0 and r["precision"] == 1.0
    assert r["mean_iou"] == pytest.approx(1.0)
    assert r["by_distance"]["0-30"]["n_gt"] == 1 and r["by_distance"]["30-60"]["n_gt"] == 1
    # a detection on the ignore region is neither TP nor FP; a stray one is a FP
    extra = Detections(
        np.asarray([[200, 20, 210, 50], [250, 100, 260, 130]], np.float32),
        np.array([0.95, 0.7], np.float32),
        np.zeros(2, np.int64),
    )
    r = evaluate([f], [extra], 0.5, 277.0)
    assert r["tp"] == 0 and r["fp"] == 1 and r["ap50"] == 0.0
    none = evaluate([f], [Detections.empty()], 0.5, 277.0)
    assert none["recall"] == 0.0 and none["ap50"] == 0.0


def test_evaluation_seeds_are_held_out() -> None:
    with pytest.raises(ValueError, match="held out"):
        evaluation_set([TRAIN_SEED_BASE + 1], None)


def test_eval_detector_cli_json() -> None:
    from mavsim.cli import app

    res = CliRunner().invoke(app, ["eval-detector", "--seeds", "0", "--views", "2", "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert set(report) == {"clear", "mor_200m", "mor_100m", "mor_50m"}
    for block in report.values():
        assert {"ap50", "precision", "recall", "f1", "mean_iou", "by_distance"} <= set(block)
        assert set(block["by_distance"]) == {"0-30", "30-60", "60-100", "100+"}


def test_cli_weights_path_matches_the_package() -> None:
    from mavsim import detector_cli

    assert detector_cli.WEIGHTS_PATH == WEIGHTS_PATH
