"""The detector interface: a batch of uint8 images in, per image boxes, scores and classes."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

PEDESTRIAN = 0
CLASS_NAMES: tuple[str, ...] = ("pedestrian",)
MAX_IMAGE_SIDE_PX = 4096
MAX_BLUR_INPUT_PX = 256.0  # the longest motion blur ``detect`` accepts as camera metadata


class DetectorInputError(ValueError):
    """Images of the wrong type or shape; the message says what is allowed."""


@dataclass(frozen=True)
class Detections:
    """Detections in one image: boxes (n, 4) as x1, y1, x2, y2 in px, scores (n,), classes (n,)."""

    boxes_xyxy_px: np.ndarray
    scores: np.ndarray
    classes: np.ndarray

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64))


def as_batch(images: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
    """Validate and stack images into a (B, H, W, 3) uint8 array.

    Raises:
        DetectorInputError: wrong dtype, shape, channel count or mixed sizes.
    """
    if isinstance(images, np.ndarray):
        batch = images[None] if images.ndim == 3 else images
    else:
        items = list(images)
        if not items:
            return np.zeros((0, 1, 1, 3), np.uint8)
        shapes = {getattr(im, "shape", None) for im in items}
        if len(shapes) != 1:
            raise DetectorInputError(
                f"images in a batch must share one shape, got {sorted(map(str, shapes))}"
            )
        batch = np.stack([np.asarray(im) for im in items])
    if batch.dtype != np.uint8:
        raise DetectorInputError(f"images must be uint8 RGB, got dtype {batch.dtype}")
    if batch.ndim != 4 or batch.shape[-1] != 3:
        raise DetectorInputError(
            f"images must be (H, W, 3) or (B, H, W, 3) uint8 RGB, got shape {batch.shape}"
        )
    if max(batch.shape[1:3]) > MAX_IMAGE_SIDE_PX:
        raise DetectorInputError(
            f"image sides must be <= {MAX_IMAGE_SIDE_PX} px, got {batch.shape[1:3]}"
        )
    return batch


def nms_xyxy(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy non-maximum suppression; returns kept indices, highest score first.

    One IoU matrix for all boxes, then a pass in score order (a box suppresses the later boxes
    it overlaps by more than ``iou_threshold``): the same result as the textbook loop, without
    an IoU call per kept box.
    """
    order = np.argsort(-scores, kind="stable")
    n = order.size
    if n <= 1:
        return order.astype(np.int64)
    b = np.asarray(boxes, np.float64)[order]
    over = box_iou(b, b) > iou_threshold
    alive = np.ones(n, bool)
    keep: list[int] = []
    for k in range(n):
        if alive[k]:
            keep.append(k)
            alive[k + 1 :] &= ~over[k, k + 1 :]
    return order[keep].astype(np.int64)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of boxes a (n, 4) and b (m, 4) in x1, y1, x2, y2: (n, m)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def as_blur(blur_px: float | Sequence[float] | np.ndarray | None, n: int) -> np.ndarray | None:
    """Validate per-image motion-blur lengths (px) into a (n,) float64 array (None stays None;
    NaN marks an image whose blur is unknown).

    Raises:
        DetectorInputError: not one value in [0, MAX_BLUR_INPUT_PX] (or NaN) per image.
    """
    if blur_px is None:
        return None
    try:
        blur = np.asarray(blur_px, np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise DetectorInputError(f"blur_px must be numbers (px), got {blur_px!r}") from None
    if np.ndim(blur_px) == 0:
        blur = np.full(n, float(blur[0]))
    if blur.shape != (n,):
        raise DetectorInputError(f"blur_px needs one value per image ({n}), got {blur.size}")
    known = blur[~np.isnan(blur)]
    if not ((known >= 0).all() and (known <= MAX_BLUR_INPUT_PX).all()):
        raise DetectorInputError(
            f"blur_px must be in [0, {MAX_BLUR_INPUT_PX:g}] px (NaN: unknown), got {blur.tolist()}"
        )
    return blur


class Detector(ABC):
    """Pedestrian detector: ``detect(images)`` -> one ``Detections`` per image.

    Args:
        score_threshold: operating threshold on scores (0..1).
        nms_iou: IoU above which lower-scored boxes are suppressed.

    A detector whose class sets ``uses_blur`` also takes each image's motion-blur length
    (camera metadata, ``detect(images, blur_px=...)``); the others ignore it.
    """

    uses_blur = False

    def __init__(self, score_threshold: float = 0.35, nms_iou: float = 0.5) -> None:
        if not 0.0 <= score_threshold <= 1.0:
            raise ValueError(f"score_threshold must be in [0, 1], got {score_threshold}")
        if not 0.0 < nms_iou <= 1.0:
            raise ValueError(f"nms_iou must be in (0, 1], got {nms_iou}")
        self.score_threshold = float(score_threshold)
        self.nms_iou = float(nms_iou)

    def detect(
        self,
        images: np.ndarray | Sequence[np.ndarray],
        blur_px: float | Sequence[float] | np.ndarray | None = None,
    ) -> list[Detections]:
        """Detect pedestrians in a batch (B, H, W, 3) uint8 RGB, or a list of such images.

        Args:
            images: the batch.
            blur_px: each image's horizontal motion-blur length in px, as its camera knows it
                (speed x exposure: ``mavsim.sensors.camera.blur_length_px``, ``Frame.blur_px``);
                one number for all. None (or NaN for one image): a detector that uses it
                estimates it from the pixels.
        """
        batch = as_batch(images)
        blur = as_blur(blur_px, batch.shape[0])
        if batch.shape[0] == 0:
            return []
        if self.uses_blur:
            return self._detect(batch, blur)  # type: ignore[call-arg]
        return self._detect(batch)

    @abstractmethod
    def _detect(self, batch: np.ndarray) -> list[Detections]:
        """Detect in a validated (B, H, W, 3) uint8 batch (with ``uses_blur``, also the
        validated (B,) blur lengths or None: ``_detect(batch, blur_px)``)."""
