"""Struct-of-arrays containers for everything that stands on the road."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

VEHICLE_KINDS: tuple[str, ...] = ("car", "van", "truck")
PLACEMENTS: tuple[str, ...] = ("roadside", "shoulder", "crossing", "incident")
ROADSIDE_KINDS: tuple[str, ...] = ("pole", "sign", "tree")


@dataclass(frozen=True)
class Vehicles:
    """All vehicles; index 0 is the ego. Positions at t = 0; constant velocity."""

    s0_m: np.ndarray
    lane: np.ndarray
    l_m: np.ndarray
    speed_mps: np.ndarray
    kind: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    height_m: np.ndarray
    color_rgb: np.ndarray
    stopped: np.ndarray

    def __len__(self) -> int:
        return int(self.s0_m.shape[0])

    def s_at(self, t_s: float | np.ndarray) -> np.ndarray:
        """Arc length of every vehicle at time t (shape (..., n)): x_it = x_i0 + v_i t."""
        t = np.asarray(t_s, dtype=float)[..., None]
        return self.s0_m + self.speed_mps * t


@dataclass(frozen=True)
class Pedestrians:
    """Pedestrians as articulated figures; positions at t = 0, constant walking velocity."""

    s0_m: np.ndarray
    l0_m: np.ndarray
    vs_mps: np.ndarray
    vl_mps: np.ndarray
    height_m: np.ndarray
    walking: np.ndarray
    phase_rad: np.ndarray
    placement: np.ndarray
    skin_rgb: np.ndarray
    shirt_rgb: np.ndarray
    trousers_rgb: np.ndarray

    def __len__(self) -> int:
        return int(self.s0_m.shape[0])

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Road coordinates (s, l) in m at time t."""
        return self.s0_m + self.vs_mps * t_s, self.l0_m + self.vl_mps * t_s


@dataclass(frozen=True)
class Roadside:
    """Static distractors: poles, signs, trees."""

    s_m: np.ndarray
    l_m: np.ndarray
    kind: np.ndarray
    height_m: np.ndarray
    width_m: np.ndarray
    color_rgb: np.ndarray
    extra: np.ndarray = field(default_factory=lambda: np.empty(0))

    def __len__(self) -> int:
        return int(self.s_m.shape[0])
