"""The agents' observations at one step (fields documented in ``mavsim.env.spaces``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mavsim.env.names import EGO
from mavsim.env.state import RadioState
from mavsim.sensors.renderer import Frame
from mavsim.world import World
from mavsim.world.world import CameraPose


def observations(
    world: World,
    agents: list[str],
    vehicle: dict[str, int],
    poses: dict[str, CameraPose],
    frames: dict[str, Frame],
    state: RadioState,
    step: int,
    t_s: float,
) -> dict[str, Any]:
    """Every agent's ``image`` (None where its frame was not rendered) and ``state``; the
    ego's ``volunteers`` table and each helper's grant ``status``."""
    vr = world.visual_range_m(np.array([t_s]))[0]
    obs: dict[str, Any] = {}
    for a in agents:
        v = vehicle[a]
        pose = poses[a]
        own = np.array(
            [
                pose.x_m,
                pose.y_m,
                pose.yaw_rad,
                world.vehicles.speed_mps[v],
                world.vehicles.lane[v],
                pose.s_m,
                vr[v],
                t_s,
            ],
            np.float32,
        )
        f = frames.get(a)
        o: dict[str, Any] = {"image": None if f is None else f.image, "state": own}
        if a == EGO:
            o["volunteers"] = state.ego_volunteers(step)
        else:
            o["status"] = state.helper_status(a, step)
        obs[a] = o
    return obs
