"""The ego's region of interest: points ahead of its camera within a range window."""

from __future__ import annotations

import math

import numpy as np

from mavsim.world.world import CameraPose


def in_roi(xy_m: np.ndarray, pose: CameraPose, range_m: tuple[float, float]) -> np.ndarray:
    """Mask of world points (n, 2) in front of the camera (positive forward component) whose
    horizontal distance to it lies in ``[range_m[0], range_m[1]]`` metres."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    dx, dy = xy[:, 0] - pose.x_m, xy[:, 1] - pose.y_m
    forward = dx * math.cos(pose.yaw_rad) + dy * math.sin(pose.yaw_rad)
    dist = np.hypot(dx, dy)
    lo, hi = range_m
    return (forward > 0) & (dist >= lo) & (dist <= hi)
