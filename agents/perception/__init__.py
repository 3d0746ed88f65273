"""Pedestrian detection: the interface, the built-in TinyCenterNet, an external adapter."""

from agents.perception.centernet import (
    FAST_WEIGHTS_PATH,
    WEIGHTS_PATH,
    TinyCenterNetDetector,
    TinyCenterNetFastDetector,
    TinyCenterNetFp32Detector,
    WeightsError,
)
from agents.perception.detector import Detections, Detector, DetectorInputError
from agents.perception.external import ExternalDetectorError, UltralyticsDetector

__all__ = [
    "FAST_WEIGHTS_PATH",
    "WEIGHTS_PATH",
    "Detections",
    "Detector",
    "DetectorInputError",
    "ExternalDetectorError",
    "TinyCenterNetDetector",
    "TinyCenterNetFastDetector",
    "TinyCenterNetFp32Detector",
    "UltralyticsDetector",
    "WeightsError",
]
