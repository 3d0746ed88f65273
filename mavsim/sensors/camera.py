"""Pinhole camera model, the paper's motion-blur length, and fog extinction."""

from __future__ import annotations

import math

import numpy as np

from mavsim.scene.schema import Camera, Weather


def blur_length_px(cam: Camera, speed_mps: float | np.ndarray) -> np.ndarray:
    """Motion-blur length in px (Cortes-Gallardo et al., the paper's f3 term).

    L = v e (r cos(phi) - u Q sin(phi)) / (v e u sin(phi) + z u), which is v e r / (z u) at
    phi = 0, with e exposure (s), r focal length (m), u pixel size (m), z object distance (m),
    Q start position (px) and phi the motion angle. Returned as a magnitude.
    """
    v = np.asarray(speed_mps, dtype=float)
    e, r, u = cam.exposure_s, cam.focal_length_mm * 1e-3, cam.pixel_size_um * 1e-6
    z, q, phi = cam.blur_object_distance_m, cam.blur_start_px, math.radians(cam.blur_angle_deg)
    num = v * e * (r * math.cos(phi) - u * q * math.sin(phi))
    den = v * e * u * math.sin(phi) + z * u
    return np.abs(num / den)


def blur_kernel_px(blur_px: float | np.ndarray) -> np.ndarray:
    """The box filter length (px) the renderer smears a frame of blur ``blur_px`` with: the
    length rounded (half to even), 1 for none (a blur under 1.5 px is not applied)."""
    return np.maximum(np.round(np.asarray(blur_px, dtype=float)), 1).astype(np.int64)


def extinction_per_m(weather: Weather) -> float:
    """beta in 1/m from the meteorological optical range: beta = -ln(threshold) / MOR.

    With the WMO 5 % threshold this is 2.996 / MOR (Koschmieder); 0 in clear weather.
    """
    return weather.beta_per_m


def fog_transmission(weather: Weather, distance_m: float | np.ndarray) -> np.ndarray:
    """Koschmieder transmission t = exp(-beta d)."""
    return np.exp(-extinction_per_m(weather) * np.asarray(distance_m, dtype=float))


def rotation_world_to_camera(yaw_rad: float, pitch_rad: float) -> np.ndarray:
    """Rows: camera right, down, forward in world coordinates (x east, y north, z up).

    Positive pitch looks down.
    """
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    # down = forward x right, written out (right has no z component)
    return np.array(
        [
            [sy, -cy, 0.0],
            [-sp * cy, -sp * sy, -cp * cy * cy - cp * sy * sy],
            [cp * cy, cp * sy, -sp],
        ]
    )


def horizontal_fov_deg(cam: Camera) -> float:
    """Horizontal field of view in degrees."""
    return math.degrees(2 * math.atan(0.5 * cam.width_px / cam.focal_px))
