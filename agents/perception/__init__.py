"""Pedestrian detection: the interface, the built-in TinyCenterNet, an external adapter."""

from agents.perception.centernet import WEIGHTS_PATH, TinyCenterNetDetector, WeightsError
from agents.perception.detector import Detections, Detector, DetectorInputError
from agents.perception.external import ExternalDetectorError, UltralyticsDetector

__all__ = [
    "WEIGHTS_PATH",
    "Detections",
    "Detector",
    "DetectorInputError",
    "ExternalDetectorError",
    "TinyCenterNetDetector",
    "UltralyticsDetector",
    "WeightsError",
]
