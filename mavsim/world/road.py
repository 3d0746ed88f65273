"""Road centreline in arc-length coordinates: straight, one bend, or winding.

A point on the road is (s, l): arc length s along the centreline in m and lateral offset l in m
(positive to the left of the driving direction). Lane 0 is the rightmost lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavsim.scene.schema import Road as RoadSpec

TABLE_STEP_M = 0.5


@dataclass(frozen=True)
class Road:
    """Tabulated centreline with heading; vectorised (s, l) -> world (x, y, heading)."""

    spec: RoadSpec
    s_table_m: np.ndarray
    x_table_m: np.ndarray
    y_table_m: np.ndarray
    heading_table_rad: np.ndarray

    @classmethod
    def from_spec(cls, spec: RoadSpec) -> Road:
        """Tabulate the centreline every ``TABLE_STEP_M`` m.

        The heading is the exact integral of the piecewise-constant curvature (so bends that
        start or end between table points, or at s = 0, turn by exactly bend_length / radius);
        each table segment has length ``TABLE_STEP_M`` along the heading at its midpoint.
        """
        s = np.arange(0.0, spec.length_m + TABLE_STEP_M, TABLE_STEP_M)
        heading = heading_integral_rad(spec, s)
        mid = heading_integral_rad(spec, s[:-1] + 0.5 * TABLE_STEP_M)
        x = np.concatenate([[0.0], np.cumsum(np.cos(mid) * TABLE_STEP_M)])
        y = np.concatenate([[0.0], np.cumsum(np.sin(mid) * TABLE_STEP_M)])
        return cls(spec, s, x, y, heading)

    @property
    def half_width_m(self) -> float:
        """Half the carriageway width (lanes only) in m."""
        return 0.5 * self.spec.lanes * self.spec.lane_width_m

    def lane_center_m(self, lane: np.ndarray | int) -> np.ndarray:
        """Lateral offset of a lane centre in m (lane 0 rightmost)."""
        lane = np.asarray(lane, dtype=float)
        return (lane - 0.5 * (self.spec.lanes - 1)) * self.spec.lane_width_m

    def heading_rad(self, s_m: np.ndarray) -> np.ndarray:
        """Centreline heading at arc length s (clamped to the road)."""
        s_m = np.clip(np.asarray(s_m, dtype=float), 0.0, self.s_table_m[-1])
        return heading_integral_rad(self.spec, s_m)

    def point(self, s_m: float, l_m: float) -> tuple[float, float, float]:
        """Scalar fast path of ``to_world`` for one point: (x, y, heading)."""
        last = self.s_table_m.size - 1
        if not 0.0 <= s_m <= self.s_table_m[-1]:
            x, y, h = self.to_world(np.array([s_m]), np.array([l_m]))
            return float(x[0]), float(y[0]), float(h[0])
        q = s_m / TABLE_STEP_M
        i = min(int(q), last - 1)
        w = q - i
        x = self.x_table_m[i] + (self.x_table_m[i + 1] - self.x_table_m[i]) * w
        y = self.y_table_m[i] + (self.y_table_m[i + 1] - self.y_table_m[i]) * w
        h = float(heading_integral_rad(self.spec, np.array(s_m)))
        return float(x - l_m * math.sin(h)), float(y + l_m * math.cos(h)), h

    def to_world(
        self, s_m: np.ndarray, l_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World (x, y) in m and heading in rad for road coordinates (s, l)."""
        s_m = np.asarray(s_m, dtype=float)
        x = np.interp(s_m, self.s_table_m, self.x_table_m)
        y = np.interp(s_m, self.s_table_m, self.y_table_m)
        h = self.heading_rad(s_m)
        # beyond either end the road continues straight
        over = s_m - self.s_table_m[-1]
        under = s_m
        x = x + np.where(over > 0, over * np.cos(self.heading_table_rad[-1]), 0.0)
        y = y + np.where(over > 0, over * np.sin(self.heading_table_rad[-1]), 0.0)
        x = x + np.where(under < 0, under, 0.0)
        l_m = np.asarray(l_m, dtype=float)
        return x - l_m * np.sin(h), y + l_m * np.cos(h), h


def curvature_per_m(spec: RoadSpec, s_m: np.ndarray) -> np.ndarray:
    """Signed curvature in 1/m (positive turns left) along the road."""
    s_m = np.asarray(s_m, dtype=float)
    if spec.kind == "straight":
        return np.zeros_like(s_m)
    sign = 1.0 if spec.curve_direction == "left" else -1.0
    k = sign / spec.curve_radius_m
    rel = s_m - spec.curve_start_m
    if spec.kind == "curved":
        return np.where((rel >= 0) & (rel < spec.bend_length_m), k, 0.0)
    bend = np.floor(rel / spec.bend_length_m)
    return np.where(rel >= 0, k * np.where(bend % 2 == 0, 1.0, -1.0), 0.0)


def heading_integral_rad(spec: RoadSpec, s_m: np.ndarray) -> np.ndarray:
    """Heading in rad at arc length s: the exact integral of ``curvature_per_m`` from 0 to s."""
    s_m = np.asarray(s_m, dtype=float)
    if spec.kind == "straight":
        return np.zeros_like(s_m)
    sign = 1.0 if spec.curve_direction == "left" else -1.0
    k = sign / spec.curve_radius_m
    b = spec.bend_length_m
    rel = np.maximum(s_m - spec.curve_start_m, 0.0)
    if spec.kind == "curved":
        return k * np.minimum(rel, b)
    # winding: +k for one bend, -k for the next, ...: a triangle wave between 0 and k b
    m = np.mod(rel, 2.0 * b)
    return k * (b - np.abs(m - b))
