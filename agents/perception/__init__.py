"""Pedestrian detection: the interface, the built-in TinyCenterNet, an external adapter."""

from agents.perception.centernet import (
    WEIGHTS_PATH,
    TinyCenterNetDetector,
    TinyCenterNetFp32Detector,
    WeightsError,
)
from agents.perception.detector import Detections, Detector, DetectorInputError
from agents.perception.external import ExternalDetectorError, UltralyticsDetector

__all__ = [
    "WEIGHTS_PATH",
    "Detections",
    "Detector",
    "DetectorInputError",
    "ExternalDetectorError",
    "TinyCenterNetDetector",
    "TinyCenterNetFp32Detector",
    "UltralyticsDetector",
    "WeightsError",
]
