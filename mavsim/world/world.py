"""The traffic world: road, vehicles (ego first), pedestrians, distractors, visual ranges."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavsim.errors import UserError
from mavsim.scene.schema import Scene
from mavsim.seeding import seed_streams
from mavsim.world.entities import Pedestrians, Roadside, Vehicles
from mavsim.world.populate import populate_pedestrians, populate_roadside, populate_vehicles
from mavsim.world.road import Road

EGO_INDEX = 0


@dataclass(frozen=True)
class CameraPose:
    """A camera's position (world x, y, z in m), yaw and pitch (rad), and road coordinates."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    pitch_rad: float
    s_m: float
    l_m: float


@dataclass(frozen=True)
class World:
    """Everything that exists in one scene; immutable, positions as functions of time."""

    scene: Scene
    road: Road
    vehicles: Vehicles
    volunteers: np.ndarray
    pedestrians: Pedestrians
    roadside: Roadside

    @classmethod
    def from_scene(cls, scene: Scene) -> World:
        """Build the world; vehicles, pedestrians and distractors have separate RNG streams."""
        streams = seed_streams(scene.seed)
        road = Road.from_spec(scene.road)
        vehicles, volunteers = populate_vehicles(
            scene, road, np.random.default_rng(streams["vehicles"])
        )
        peds = populate_pedestrians(scene, road, np.random.default_rng(streams["pedestrians"]))
        roadside = populate_roadside(scene, road, np.random.default_rng(streams["distractors"]))
        return cls(scene, road, vehicles, volunteers, peds, roadside)

    # ---- agents -------------------------------------------------------------------------
    def agent_names(self) -> list[str]:
        """PettingZoo-style agent names: ``ego`` then ``vehicle_1`` .. ``vehicle_N``."""
        return ["ego", *(f"vehicle_{k + 1}" for k in range(len(self.volunteers)))]

    def agent_vehicle(self, name: str) -> int:
        """Vehicle index of an agent name (``ego``, ``vehicle_K``) or of a plain index string."""
        if name == "ego":
            return EGO_INDEX
        n = len(self.volunteers)
        if name.startswith("vehicle_") and name[8:].isdigit() and 1 <= int(name[8:]) <= n:
            return int(self.volunteers[int(name[8:]) - 1])
        raise UserError(f"unknown agent {name!r}; allowed: ego, vehicle_1 .. vehicle_{n}")

    # ---- time ---------------------------------------------------------------------------
    def cp_times_s(self) -> np.ndarray:
        """Sample times t = 0, dt, ..., T of one CP interval in s."""
        cp = self.scene.cp
        n = round(cp.interval_s / cp.dt_s)
        return np.arange(n + 1) * cp.dt_s

    # ---- the paper's quantities ---------------------------------------------------------
    def positions_m(self, times_s: np.ndarray) -> np.ndarray:
        """Arc length x_it of every vehicle, shape (len(times), n_vehicles)."""
        return self.vehicles.s_at(np.asarray(times_s, dtype=float))

    def visual_range_m(self, times_s: np.ndarray) -> np.ndarray:
        """The paper's visual range R_it = x_(i+1)t - x_it, shape (len(times), n_vehicles).

        On a multi-lane road the vehicle (i+1) is the next one ahead in the same lane (the one
        that occludes the view); with none ahead the range is capped at camera.max_range_m.
        """
        x = np.atleast_2d(self.positions_m(times_s))
        cap = self.scene.camera.max_range_m
        out = np.full(x.shape, cap)
        for lane in np.unique(self.vehicles.lane):
            idx = np.flatnonzero(self.vehicles.lane == lane)
            xs = x[:, idx]
            order = np.argsort(xs, axis=1, kind="stable")
            sorted_x = np.take_along_axis(xs, order, axis=1)
            gaps = np.full(sorted_x.shape, cap)
            gaps[:, :-1] = np.minimum(np.diff(sorted_x, axis=1), cap)
            lane_out = np.empty_like(gaps)
            np.put_along_axis(lane_out, order, gaps, axis=1)
            out[:, idx] = lane_out
        return out

    def effective_visual_range_m(self, times_s: np.ndarray) -> np.ndarray:
        """min(occlusion gap R_it, fog optical range), shape (len(times), n_vehicles)."""
        r = self.visual_range_m(times_s)
        mor = self.scene.weather.fog_mor_m
        return r if mor is None else np.minimum(r, mor)

    def blur_length_px(self, vehicle: int | np.ndarray | None = None) -> np.ndarray:
        """The paper's motion-blur length per vehicle in px (see sensors.camera.blur_length_px)."""
        from mavsim.sensors.camera import blur_length_px

        v = self.vehicles.speed_mps if vehicle is None else self.vehicles.speed_mps[vehicle]
        return blur_length_px(self.scene.camera, v)

    # ---- geometry -----------------------------------------------------------------------
    def camera_pose(self, vehicle: int, t_s: float) -> CameraPose:
        """Pose of vehicle ``vehicle``'s forward camera (front bumper, mount height) at time t."""
        veh = self.vehicles
        s = float(veh.s0_m[vehicle] + veh.speed_mps[vehicle] * t_s + 0.5 * veh.length_m[vehicle])
        lat = float(veh.l_m[vehicle])
        x, y, h = self.road.point(s, lat)
        cam = self.scene.camera
        return CameraPose(x, y, cam.mount_height_m, h, math.radians(cam.pitch_deg), s, lat)
