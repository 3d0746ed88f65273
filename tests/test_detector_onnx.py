"""The detector on ONNX Runtime (the default backend) against torch: real renders, real
sessions, the export cache, the numpy glue."""

from __future__ import annotations

import shutil

import numpy as np
import onnx
import pytest
import torch

from agents.perception import (
    FAST_WEIGHTS_PATH,
    WEIGHTS_PATH,
    TinyCenterNetBalancedDetector,
    TinyCenterNetDetector,
    TinyCenterNetFastDetector,
    glue,
    onnx_backend,
)
from agents.perception.data import TRAIN_SEED_BASE, evaluation_set
from agents.perception.detector import Detections, box_iou


@pytest.fixture(scope="module")
def frames():
    """Real renders: a crowded scene in 100 m fog and a clear one (4 views each)."""
    return evaluation_set([0], 100.0, 4) + evaluation_set([3], None, 4)


def _batch(frames) -> tuple[np.ndarray, np.ndarray]:
    return np.stack([f.image for f in frames]), np.array([f.blur_px for f in frames])


def _same_boxes(a: list[Detections], b: list[Detections], score_atol: float) -> int:
    """Assert every box of one backend has its twin in the other (IoU >= 0.99, score within
    ``score_atol``), image by image; the number of boxes."""
    for da, db in zip(a, b, strict=True):
        assert len(da) == len(db)
        if not len(da):
            continue
        iou = box_iou(da.boxes_xyxy_px, db.boxes_xyxy_px)
        j = iou.argmax(1)
        assert iou.max(1).min() >= 0.99
        assert np.abs(da.scores - db.scores[j]).max() <= score_atol
    return sum(len(d) for d in a)


@pytest.mark.parametrize(
    "cls", [TinyCenterNetDetector, TinyCenterNetFastDetector, TinyCenterNetBalancedDetector]
)
def test_backends_give_the_same_boxes_on_real_renders(frames, cls) -> None:
    imgs, blur = _batch(frames)
    torch.set_num_threads(2)
    ort_det, torch_det = cls(), cls(backend="torch", precision="fp32")
    assert ort_det.backend == "onnx" and torch_det.backend == "torch"
    n = _same_boxes(ort_det.detect(imgs, blur_px=blur), torch_det.detect(imgs, blur_px=blur), 1e-3)
    assert n >= 8, "too few boxes to compare"


def test_onnx_boxes_do_not_depend_on_batch_or_threads(frames) -> None:
    """Each image's boxes bit for bit alone, in a batch, on one thread or two (a distributed
    worker with one thread gives the in-process boxes)."""
    imgs, blur = _batch(frames)
    two = TinyCenterNetDetector(threads=2).detect(imgs, blur_px=blur)
    one = TinyCenterNetDetector(threads=1).detect(imgs, blur_px=blur)
    alone = [TinyCenterNetDetector().detect(imgs[i], blur_px=blur[i])[0] for i in (0, 5)]
    for a, b in zip((*one, *alone), (*two, two[0], two[5]), strict=True):
        assert np.array_equal(a.boxes_xyxy_px, b.boxes_xyxy_px)
        assert np.array_equal(a.scores, b.scores)


def test_graphs_are_cached_by_checksum_outside_the_package(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(onnx_backend.CACHE_ENV, str(tmp_path / "cache"))
    weights = tmp_path / "w.pt"
    shutil.copy(FAST_WEIGHTS_PATH, weights)
    dense = onnx_backend.graph_path(weights, "dense")
    assert not dense.exists()
    TinyCenterNetDetector(weights)
    assert dense.is_file() and dense.parent == tmp_path / "cache" / "onnx"
    model = onnx.load(str(dense))
    assert model.opset_import[0].version >= 17
    ops = {node.op_type for node in model.graph.node}
    assert "Conv" in ops and "BatchNormalization" not in ops  # folded before the export
    stamp = dense.stat().st_mtime_ns
    TinyCenterNetDetector(weights)  # the second load reads the cache
    assert dense.stat().st_mtime_ns == stamp
    # other weights, other graphs
    blob = torch.load(weights, weights_only=True)
    blob["state_dict"]["head.bias"] += 0.5
    torch.save(blob, weights)
    assert onnx_backend.graph_path(weights, "dense") != dense
    # the shipped weights' graphs never go next to them
    assert not list(WEIGHTS_PATH.parent.glob("*.onnx"))


def test_an_unwritable_cache_still_runs(tmp_path, monkeypatch, frames) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv(onnx_backend.CACHE_ENV, str(blocked))
    weights = tmp_path / "w.pt"
    shutil.copy(FAST_WEIGHTS_PATH, weights)
    imgs, _ = _batch(frames[:2])
    got = TinyCenterNetDetector(weights).detect(imgs)
    want = TinyCenterNetFastDetector().detect(imgs)
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a.boxes_xyxy_px, b.boxes_xyxy_px)


def test_session_options() -> None:
    import onnxruntime as ort

    so = onnx_backend.session_options()
    assert so.intra_op_num_threads == 1 and so.inter_op_num_threads == 1
    assert so.execution_mode == ort.ExecutionMode.ORT_SEQUENTIAL
    assert so.graph_optimization_level == ort.GraphOptimizationLevel.ORT_ENABLE_ALL


def test_backend_choice_is_checked() -> None:
    from agents.perception.centernet import TinyCenterNetTorchDetector

    assert TinyCenterNetDetector().backend == "onnx"
    assert TinyCenterNetTorchDetector(FAST_WEIGHTS_PATH).backend == "torch"
    with pytest.raises(ValueError, match="backend must be one of"):
        TinyCenterNetDetector(backend="tensorrt")
    with pytest.raises(ValueError, match="bf16 needs backend torch"):
        TinyCenterNetDetector(precision="bf16")


def _random_windows(
    rng: np.random.Generator, n: int, h: int, w: int, min_wh: tuple[float, float]
) -> np.ndarray:
    """(n, 4) float32 windows (centre x, centre y, width, height px) in and beyond an h x w
    image: centres up to 10 px outside, widths from ``min_wh[0]`` to 40, heights to 80."""
    return np.stack(
        [
            rng.uniform(-10, w + 10, n),
            rng.uniform(-10, h + 10, n),
            rng.uniform(min_wh[0], 40, n),
            rng.uniform(min_wh[1], 80, n),
        ],
        1,
    ).astype(np.float32)


def test_numpy_crops_match_grid_sample(frames) -> None:
    from agents.perception.refine import crop_windows_batch

    imgs, _ = _batch(frames)
    rng = np.random.default_rng(0)
    n = 200
    image = np.sort(rng.integers(0, len(imgs), n))
    h, w = imgs.shape[1:3]
    win = _random_windows(rng, n, h, w, min_wh=(3, 6))
    got = glue.crop_windows(imgs, image, win)
    x = torch.from_numpy(glue.to_input(imgs))[:, :, :h, :w]
    want = crop_windows_batch(x, [win[image == i] for i in range(len(imgs))]).numpy()
    levels = np.abs(got - want) * 255
    assert levels.max() <= 1.0 + 1e-4  # at most one 8-bit level, where a sample sits on a half
    assert (levels > 0.5).mean() < 1e-3


def test_compiled_glue_matches_numpy_bit_for_bit(frames) -> None:
    """The compiled kernels (``agents/perception/kernels.py``) give the numpy reference's values
    exactly: network input, window crops (windows in and beyond the image) and NMS."""
    from agents.perception.detector import nms_xyxy

    imgs, _ = _batch(frames)
    assert np.array_equal(glue.to_input(imgs), glue.to_input_numpy(imgs))
    odd = np.ascontiguousarray(imgs[:, :37, :51])  # padded to multiples of 8
    assert np.array_equal(glue.to_input(odd), glue.to_input_numpy(odd))
    rng = np.random.default_rng(1)
    n = 300
    image = rng.integers(0, len(imgs), n)
    h, w = imgs.shape[1:3]
    win = _random_windows(rng, n, h, w, min_wh=(1, 2))
    assert np.array_equal(
        glue.crop_windows(imgs, image, win), glue.crop_windows_numpy(imgs, image, win)
    )
    assert glue.crop_windows(imgs, image[:0], win[:0]).shape == (0, 3, *glue.CROP_SHAPE)
    for _trial in range(20):
        k = int(rng.integers(0, 60))
        xy = rng.uniform(0, 300, (k, 2))
        wh = rng.uniform(2, 40, (k, 2))
        boxes = np.concatenate([xy, xy + wh], 1).astype(np.float32)
        scores = rng.choice(np.linspace(0.1, 1.0, 7), k).astype(np.float32)  # ties
        for thr in (0.3, 0.5, 0.8):
            assert glue.nms(boxes, scores, thr).tolist() == nms_xyxy(boxes, scores, thr).tolist()


def test_numpy_decode_matches_torch(frames) -> None:
    from agents.perception import centernet

    assert (glue.STRIDE, glue.TOP_K) == (centernet.STRIDE, centernet.TOP_K)
    imgs, _ = _batch(frames)
    det = TinyCenterNetDetector(precision="fp32", backend="torch")
    with torch.inference_mode():
        out = det.model(centernet.to_tensor(imgs))
    h, w = imgs.shape[1:3]
    want = centernet.decode(out, 0.25, 0.8, h, w)
    got = glue.decode(out.numpy(), 0.25, 0.8, h, w)
    for a, b in zip(got, want, strict=True):
        assert np.allclose(a.boxes_xyxy_px, b.boxes_xyxy_px, rtol=0, atol=1e-3)
        assert np.allclose(a.scores, b.scores, rtol=0, atol=1e-6)


def test_default_evaluation_seeds_are_160_held_out_and_never_tuned_on() -> None:
    """The 160 seeds the model card and docs/DETECTOR.md report (the card's record names them)."""
    import json

    from mavsim.app.commands.detector import DEFAULT_EVAL_SEEDS, parse_seeds

    seeds = parse_seeds(DEFAULT_EVAL_SEEDS)
    assert len(seeds) == 160
    card = json.loads(WEIGHTS_PATH.with_name("tiny_centernet_eval.json").read_text())
    assert card["eval_seeds"] == [seeds[0], seeds[-1]]
    assert card["eval"]["clear"]["scenes"] == 160
    used = set(range(0, 12)) | set(range(100, 160))  # earlier evaluation / validation seeds
    assert not used & set(seeds)
    assert max(seeds) < TRAIN_SEED_BASE


def test_int8_graphs_are_quantised_cached_and_close(tmp_path, monkeypatch, frames) -> None:
    """``precision="int8"``: both networks quantised (QDQ) at first load into the cache, and
    the int8 detector finds the float32 one's pedestrians (a small calibration set here; the
    shipped recipe's AP is in docs/DETECTOR.md)."""
    from agents.perception import quantize

    monkeypatch.setenv(onnx_backend.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(quantize, "CALIBRATION_SCENES", 2)
    monkeypatch.setattr(quantize, "CALIBRATION_VIEWS", 3)
    onnx_backend._net.cache_clear()
    try:
        d8 = TinyCenterNetDetector(precision="int8")
        d32 = TinyCenterNetDetector(precision="fp32")
        files = {p.name.split("-")[2]: p for p in (tmp_path / "onnx").iterdir()}
        assert {"dense_int8", "refiner_int8"} <= set(files)
        for part in ("dense_int8", "refiner_int8"):
            ops = {n.op_type for n in onnx.load(files[part]).graph.node}
            assert {"QuantizeLinear", "DequantizeLinear"} <= ops
        imgs, blur = _batch(frames)
        a, b = d32.detect(imgs, blur_px=blur), d8.detect(imgs, blur_px=blur)
        total = matched = 0
        for da, db in zip(a, b, strict=True):
            total += len(da)
            if len(da) and len(db):
                iou = box_iou(da.boxes_xyxy_px, db.boxes_xyxy_px)
                matched += int((iou.max(axis=1) >= 0.7).sum())
        assert total >= 5 and matched >= 0.8 * total, (matched, total)
    finally:
        onnx_backend._net.cache_clear()
    with pytest.raises(ValueError, match="int8 needs backend onnx"):
        TinyCenterNetDetector(precision="int8", backend="torch")
