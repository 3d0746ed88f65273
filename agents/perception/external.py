"""Adapter for an external detector loaded from a local file the user provides.

``UltralyticsDetector("yolov8n.pt")`` wraps an Ultralytics YOLO model (the paper's detector
family) behind the ``Detector`` interface when the ``ultralytics`` package is installed; mavsim
never downloads weights: the file must exist locally.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import numpy as np

from agents.perception.detector import Detections, Detector

COCO_PERSON = 0


class ExternalDetectorError(ValueError):
    """The external package or weights file is unavailable; the message says how to fix it."""


class UltralyticsDetector(Detector):
    """An Ultralytics YOLO ``.pt`` file as a pedestrian detector (COCO class 0, person).

    Args:
        weights: path to a local ``.pt`` file.
        score_threshold: confidence threshold.
        nms_iou: NMS IoU threshold passed to the model.
        person_class: class index that means pedestrian in that model.
    """

    def __init__(
        self,
        weights: str | os.PathLike[str],
        score_threshold: float = 0.35,
        nms_iou: float = 0.5,
        person_class: int = COCO_PERSON,
    ) -> None:
        super().__init__(score_threshold, nms_iou)
        path = Path(weights)
        if not path.is_file():
            raise ExternalDetectorError(
                f"{path}: no such weights file (mavsim never downloads weights)"
            )
        try:
            ultralytics = importlib.import_module("ultralytics")
        except ImportError:
            raise ExternalDetectorError(
                "the ultralytics package is not installed; `pip install ultralytics` to use "
                f"{path}, or use the built-in detector"
            ) from None
        self.model = ultralytics.YOLO(str(path))
        self.person_class = int(person_class)

    def _detect(self, batch: np.ndarray) -> list[Detections]:
        results = self.model.predict(
            list(batch), conf=self.score_threshold, iou=self.nms_iou, verbose=False
        )
        out = []
        for r in results:
            cls = r.boxes.cls.cpu().numpy().astype(np.int64)
            keep = cls == self.person_class
            boxes = r.boxes.xyxy.cpu().numpy()[keep].astype(np.float32)
            scores = r.boxes.conf.cpu().numpy()[keep].astype(np.float32)
            out.append(Detections(boxes, scores, np.zeros(len(scores), np.int64)))
        return out
