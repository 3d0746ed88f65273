"""Pedestrian detection: the interface, the built-in TinyCenterNet, an external adapter.

The names below load on first use (PEP 562), so that ``agents.perception.data`` (renders and
labels, no torch) imports without torch: a training-frame child process starts in a second
instead of six.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "FAST_WEIGHTS_PATH": "agents.perception.centernet",
    "WEIGHTS_PATH": "agents.perception.centernet",
    "TinyCenterNetBalancedDetector": "agents.perception.centernet",
    "TinyCenterNetDetector": "agents.perception.centernet",
    "TinyCenterNetFastDetector": "agents.perception.centernet",
    "TinyCenterNetFp32Detector": "agents.perception.centernet",
    "WeightsError": "agents.perception.centernet",
    "Detections": "agents.perception.detector",
    "Detector": "agents.perception.detector",
    "DetectorInputError": "agents.perception.detector",
    "ExternalDetectorError": "agents.perception.external",
    "UltralyticsDetector": "agents.perception.external",
}

__all__ = [
    "FAST_WEIGHTS_PATH",
    "WEIGHTS_PATH",
    "Detections",
    "Detector",
    "DetectorInputError",
    "ExternalDetectorError",
    "TinyCenterNetBalancedDetector",
    "TinyCenterNetDetector",
    "TinyCenterNetFastDetector",
    "TinyCenterNetFp32Detector",
    "UltralyticsDetector",
    "WeightsError",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])


if TYPE_CHECKING:
    from agents.perception.centernet import (
        FAST_WEIGHTS_PATH,
        WEIGHTS_PATH,
        TinyCenterNetBalancedDetector,
        TinyCenterNetDetector,
        TinyCenterNetFastDetector,
        TinyCenterNetFp32Detector,
        WeightsError,
    )
    from agents.perception.detector import Detections, Detector, DetectorInputError
    from agents.perception.external import ExternalDetectorError, UltralyticsDetector
