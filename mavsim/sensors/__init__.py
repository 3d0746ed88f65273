"""Sensors: the foggy, motion-blurred forward camera."""

from mavsim.sensors.camera import blur_length_px, extinction_per_m, fog_transmission
from mavsim.sensors.renderer import Frame, PedestrianTruth, Renderer

__all__ = [
    "Frame",
    "PedestrianTruth",
    "Renderer",
    "blur_length_px",
    "extinction_per_m",
    "fog_transmission",
]
