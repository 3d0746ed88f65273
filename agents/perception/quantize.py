"""int8 graphs of the detector's networks: ONNX Runtime static quantisation, calibrated on
training scenes.

The float32 graphs (``onnx_backend``) are quantised with ``onnxruntime.quantization.
quantize_static``: QDQ format, weights signed 8-bit per output channel, activations unsigned
8-bit per tensor, ranges from min / max over the calibration data. The calibration data are
``CALIBRATION_SCENES`` training scenes (seeds from ``data.TRAIN_SEED_BASE``: never the held-out
evaluation seeds), ``CALIBRATION_VIEWS`` views each, fog cycling through ``CALIBRATION_FOGS``;
the refiner is calibrated on the windows the float32 detector cuts around its own candidates in
those frames (both passes), each with its blur feature. The result depends on the weights, these
constants, the renderer (which draws the calibration frames) and the ONNX Runtime version;
``onnx_backend`` caches it by the weights' SHA-256, ``INT8_VERSION`` and that version, so a
change to the renderer's pixels must bump ``INT8_VERSION``.
"""

from __future__ import annotations

import logging
import tempfile
import warnings
from pathlib import Path

import numpy as np

CALIBRATION_SCENES = 12
CALIBRATION_VIEWS = 4
CALIBRATION_FOGS: tuple[float | None, ...] = (None, None, 200.0, 100.0, 50.0, 35.0)
CALIBRATION_CHUNK = 16  # refiner windows per calibration batch
INT8_VERSION = 2  # bump when the recipe above (or KEEP_FP32) changes


def calibration_frames() -> tuple[np.ndarray, np.ndarray]:
    """The calibration images (n, H, W, 3) uint8 and their cameras' blur lengths (n,) px."""
    from agents.perception.data import TRAIN_SEED_BASE, frames_for_seed

    frames = []
    for k in range(CALIBRATION_SCENES):
        fog = CALIBRATION_FOGS[k % len(CALIBRATION_FOGS)]
        frames += frames_for_seed(TRAIN_SEED_BASE + k, fog, CALIBRATION_VIEWS, False)
    return np.stack([f.image for f in frames]), np.array([f.blur_px for f in frames])


# layers kept in float32: the first convolution (3 input channels: little to gain) and the
# output layers, whose outputs are the heatmap logits and box offsets themselves
KEEP_FP32 = {
    "dense": ("/stage4/stage4.0/stage4.0.0/Conv", "/head/Conv"),
    "refiner": ("/refiner/features/features.0/features.0.0/Conv", "/refiner/fc.3/Gemm"),
}


def quantize(
    graph: bytes, feeds: list[dict[str, np.ndarray]], keep_fp32: tuple[str, ...] = ()
) -> bytes:
    """``graph`` (float32 ONNX bytes) quantised to int8 (QDQ) on the calibration ``feeds``,
    the nodes named in ``keep_fp32`` left in float32."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter(feeds)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self._it, None)

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        quiet = logging.getLogger().level
        logging.getLogger().setLevel(logging.ERROR)
        try:
            src, pre, out = (Path(tmp) / n for n in ("fp32.onnx", "pre.onnx", "int8.onnx"))
            src.write_bytes(graph)
            quant_pre_process(str(src), str(pre))
            quantize_static(
                str(pre),
                str(out),
                Reader(),
                quant_format=QuantFormat.QDQ,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                per_channel=True,
                nodes_to_exclude=list(keep_fp32),
            )
        finally:
            logging.getLogger().setLevel(quiet)
        return out.read_bytes()


def dense_feeds(images: np.ndarray) -> list[dict[str, np.ndarray]]:
    """One calibration feed per image for the dense network."""
    from agents.perception import glue

    x = glue.to_input(images)
    return [{"images": x[i : i + 1]} for i in range(x.shape[0])]


def refiner_feeds(detector, images: np.ndarray, blur_px: np.ndarray) -> list[dict[str, np.ndarray]]:
    """Calibration feeds for the refiner: the windows the float32 ``detector`` (ONNX Runtime
    backend, with its refiner) cuts in ``images``, in chunks of ``CALIBRATION_CHUNK``."""
    crops: list[np.ndarray] = []
    feats: list[np.ndarray] = []
    run = detector._ort_refiner

    def record(c: np.ndarray, f: np.ndarray) -> np.ndarray:
        crops.append(np.array(c, np.float32))
        feats.append(np.array(f, np.float32))
        return run(c, f)

    detector._ort_refiner, split = record, detector.split_batch
    detector.split_batch = False  # one thread: the windows in a fixed order
    try:
        detector.detect(images, blur_px=blur_px)
    finally:
        detector._ort_refiner, detector.split_batch = run, split
    c, f = np.concatenate(crops), np.concatenate(feats)
    step = CALIBRATION_CHUNK
    return [{"crops": c[i : i + step], "blur": f[i : i + step]} for i in range(0, len(c), step)]
