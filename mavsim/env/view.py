"""A bird's-eye view of the road around the ego, vehicles coloured by their radio role."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from mavsim.env.names import EGO

if TYPE_CHECKING:
    from mavsim.env.env import CooperativePerceptionEnv

ROLE_RGB = {
    "ego": (230, 40, 40),
    "helper": (40, 200, 40),
    "volunteer": (240, 160, 40),
    "other": (150, 150, 150),
}


def vehicle_roles(env: CooperativePerceptionEnv) -> list[str]:
    """Per vehicle: ego, helper (holding a valid grant), volunteer, other."""
    assert env.world is not None
    roles = ["other"] * len(env.world.vehicles)
    for a in env.possible_agents:
        v = env.vehicle_of(a)
        if a == EGO:
            roles[v] = "ego"
        else:
            roles[v] = "helper" if env.grant_state(a).valid(env.step_count) else "volunteer"
    return roles


def bird_eye_view(env: CooperativePerceptionEnv, width_px: int, height_px: int) -> np.ndarray:
    """Road coordinates around the ego, 40 m behind to 260 m ahead (s up, lateral l to the
    left, stretched 4x): vehicles by role (ego red, helpers green, volunteers orange, others
    grey), pedestrians yellow. RGB."""
    world = env.world
    assert world is not None
    t = env.t_s
    img = np.full((height_px, width_px, 3), (60, 90, 50), np.uint8)
    ego_s = float(world.vehicles.s_at(t)[0])
    back, ahead = 40.0, 260.0
    scale = height_px / (back + ahead)
    half = world.road.half_width_m + world.scene.road.shoulder_width_m

    def to_px(s: np.ndarray, lat: np.ndarray) -> np.ndarray:
        col = width_px / 2 - np.asarray(lat) * scale * 4.0
        row = height_px - (np.asarray(s) - ego_s + back) * scale
        return np.stack([col, row], axis=-1)

    road = to_px(np.array([ego_s - back, ego_s + ahead]), np.array([half, -half]))
    cv2.rectangle(
        img, tuple(int(v) for v in road[0]), tuple(int(v) for v in road[1]), (85, 85, 85), -1
    )
    roles = vehicle_roles(env)
    veh = world.vehicles
    s = veh.s_at(t)
    for i in range(len(veh)):
        p0 = to_px(s[i] - veh.length_m[i] / 2, veh.l_m[i] + veh.width_m[i] / 2)
        p1 = to_px(s[i] + veh.length_m[i] / 2, veh.l_m[i] - veh.width_m[i] / 2)
        cv2.rectangle(
            img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), ROLE_RGB[roles[i]], -1
        )
    ps, pl = world.pedestrians.at(t)
    for q in to_px(ps, pl):
        cv2.circle(img, (int(q[0]), int(q[1])), 2, (250, 220, 60), -1)
    return img
