"""Foggy, motion-blurred forward camera with exact per-pixel depth and pedestrian ground truth.

How a frame is made:

1. ``snapshot.SnapshotBuilder`` turns the world at time t into a world-space polygon soup shared
   by every camera: vehicles as 3D boxes with windows, pedestrians as articulated figures (head,
   torso, arms, legs, with a gait), distractors (poles, signs, trees).
2. Per camera, numpy adds the road (terrain, shoulders, carriageway, edge lines, dashed lane
   dividers) in camera coordinates, and one compiled call (``raster.render_frame``) transforms,
   culls back faces, clips against the near plane, projects, orders objects back to front
   (exact for disjoint road-aligned footprints), scanline-fills a surface-id buffer and shades
   every pixel: depth from each surface's plane ``1/z = A xn + B yn + C``, then fog by the
   atmospheric scattering (Koschmieder) model ``I = J t + A (1 - t)``, ``t = exp(-beta d)``
   from the Euclidean depth ``d``.
3. Motion blur: a horizontal box filter of the paper's length ``L`` (``camera.blur_length_px``).
4. Sensor noise: a crop of a pre-drawn Gaussian noise bank at a seeded offset per frame key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mavsim.sensors import raster
from mavsim.sensors.camera import blur_kernel_px, blur_length_px, rotation_world_to_camera
from mavsim.sensors.raster import SKY_DEPTH_M
from mavsim.sensors.snapshot import Snapshot, SnapshotBuilder
from mavsim.world.road import TABLE_STEP_M
from mavsim.world.world import CameraPose, World

ID_SKY, ID_TERRAIN, ID_SHOULDER, ID_ROAD, ID_PAINT = 0, 1, 2, 3, 4
FIRST_OBJECT_ID = 8
NOISE_KEYS = 4096
T_LUT_SIZE = 8192
FOG_CUTOFF_OPTICAL_DEPTH = 40.0  # exp(-40) ~ 4e-18: fully fogged beyond this optical depth

SKY_RGB = np.array([172, 196, 226], np.float64)
TERRAIN_RGB = np.array([92, 104, 70], np.float64)
SHOULDER_RGB = np.array([128, 126, 120], np.float64)
ROAD_RGB = np.array([78, 78, 82], np.float64)
PAINT_RGB = np.array([228, 228, 222], np.float64)


@dataclass(frozen=True)
class PedestrianTruth:
    """Ground truth of the pedestrians in front of one camera (arrays, one row each).

    Attributes:
        index: pedestrian index in ``world.pedestrians``.
        box_xyxy_px: 2D box of the whole figure clipped to the image (x1, y1, x2, y2), px.
        position_m: world position of the feet (x, y, z), m.
        distance_m: Euclidean distance camera to the body centre, m.
        visible_fraction: visible pixels / all pixels of the figure (out-of-image counts as
            hidden), from the surface-id buffer.
        transmission: fog transmission exp(-beta d) at the body centre.
        height_px: unclipped projected figure height, px.
    """

    index: np.ndarray
    box_xyxy_px: np.ndarray
    position_m: np.ndarray
    distance_m: np.ndarray
    visible_fraction: np.ndarray
    transmission: np.ndarray
    height_px: np.ndarray

    def __len__(self) -> int:
        return int(self.index.shape[0])


@dataclass(frozen=True)
class Frame:
    """One rendered camera frame."""

    image: np.ndarray  # (H, W, 3) uint8 RGB
    depth_m: np.ndarray  # (H, W) float32 Euclidean depth; sky = SKY_DEPTH_M
    surface_ids: np.ndarray  # (H, W) uint16 surface id: 0 sky, 1-4 ground, 8+ snapshot surfaces
    pedestrians: PedestrianTruth
    blur_px: float
    pose: CameraPose
    vehicles_in_view: np.ndarray  # indices of vehicles whose box reaches the image


class Renderer:
    """Renders any vehicle's forward camera in a ``World``.

    Args:
        world: the world to render.
        rng: generator for the fixed surface grain, the noise bank and the per-key noise offsets
            (the scene's ``render`` stream). A frame is a pure function of (pose, time, speed,
            frame_key), whatever the call order.
    """

    def __init__(self, world: World, rng: np.random.Generator) -> None:
        self.world = world
        cam = world.scene.camera
        self.cam = cam
        self.width, self.height = cam.width_px, cam.height_px
        self.f = cam.focal_px
        self.cx, self.cy = 0.5 * (self.width - 1), 0.5 * (self.height - 1)
        self.xn = (np.arange(self.width, dtype=np.float64) - self.cx) / self.f
        self.yn = (np.arange(self.height, dtype=np.float64) - self.cy) / self.f
        self.ray = np.sqrt(1.0 + self.xn[None, :] ** 2 + self.yn[:, None] ** 2)
        weather = world.scene.weather
        self.beta = float(weather.beta_per_m)
        self.airlight = 255.0 * weather.airlight
        self.daylight = float(weather.daylight)
        if self.beta > 0:
            d_max = FOG_CUTOFF_OPTICAL_DEPTH / self.beta
            self.t_lut = np.exp(-self.beta * np.linspace(0.0, d_max, T_LUT_SIZE + 1))
            self.t_lut[-1] = 0.0
            self.lut_per_m = T_LUT_SIZE / d_max
        else:
            self.t_lut, self.lut_per_m = np.ones(2), 0.0
        self.grain = (1.0 + rng.normal(0.0, 0.035, (self.height, self.width))).astype(np.float32)
        pad = 64
        sigma = cam.noise_std_dn
        if sigma > 0:
            noise = np.clip(
                np.round(rng.normal(0.0, sigma, (self.height + pad, self.width + pad, 3))),
                -127,
                127,
            )
            self.noise_pos = np.ascontiguousarray(np.maximum(noise, 0).astype(np.uint8))
            self.noise_neg = np.ascontiguousarray(np.maximum(-noise, 0).astype(np.uint8))
        else:
            self.noise_pos = self.noise_neg = None
        self.noise_offsets = rng.integers(0, pad, (NOISE_KEYS, 2))
        spec = world.scene.road
        self.half_w = world.road.half_width_m
        self.shoulder = spec.shoulder_width_m
        self.lane_w = spec.lane_width_m
        self.lanes = spec.lanes
        self.ground_steps = np.concatenate(
            [
                np.array([-3.0, 0.0]),
                np.geomspace(1.0, 30.0, 12),
                np.linspace(33.0, 150.0, 14),
                np.geomspace(160.0, cam.max_range_m + 100.0, 10),
            ]
        )
        self._ground_cache: dict[tuple[float, float, float], tuple[np.ndarray, ...]] = {}
        self._ground_template()
        self._builder = SnapshotBuilder(world)
        self._blur_cache: dict[float, float] = {}
        self._snapshot: Snapshot | None = None

    # ------------------------------------------------------------------ public API
    def blur_px(self, speed_mps: float) -> float:
        """Blur length in px that this renderer applies for a camera moving at ``speed_mps``."""
        blur = self._blur_cache.get(speed_mps)
        if blur is None:
            blur = self._blur_cache[speed_mps] = float(blur_length_px(self.cam, speed_mps))
        return blur

    def snapshot(self, t_s: float) -> Snapshot:
        """The world's polygon soup at ``t_s`` (the last one is cached for the other cameras)."""
        if self._snapshot is None or self._snapshot.t_s != float(t_s):
            self._snapshot = self._builder.at(t_s)
        return self._snapshot

    def render_vehicle(self, vehicle: int, t_s: float, frame_key: int | None = None) -> Frame:
        """Render vehicle ``vehicle``'s camera at time ``t_s`` (its own body is not drawn).

        ``frame_key`` picks the sensor-noise realisation; by default it derives from the vehicle
        and the time so that every (vehicle, time) has its own noise.
        """
        pose = self.world.camera_pose(vehicle, t_s)
        if frame_key is None:
            frame_key = vehicle * 7919 + round(t_s * 1000.0)
        speed = float(self.world.vehicles.speed_mps[vehicle])
        return self.render(pose, t_s, speed, exclude_vehicle=vehicle, frame_key=frame_key)

    def render(
        self,
        pose: CameraPose,
        t_s: float,
        speed_mps: float,
        exclude_vehicle: int | None = None,
        frame_key: int = 0,
    ) -> Frame:
        """Render a camera at ``pose`` moving at ``speed_mps`` at world time ``t_s``."""
        snap = self.snapshot(t_s)
        rot = rotation_world_to_camera(pose.yaw_rad, pose.pitch_rad)
        origin = np.array([pose.x_m, pose.y_m, pose.z_m])
        base_ids, base_albedo, ground_depth, ground_t, ground_plane = self._ground_static(
            rot, pose.z_m
        )
        n_ids = FIRST_OBJECT_ID + snap.surf_color.shape[0]
        plane = np.zeros((n_ids, 3))
        color = np.zeros((FIRST_OBJECT_ID, 3))
        for i, rgb in (
            (ID_TERRAIN, TERRAIN_RGB),
            (ID_SHOULDER, SHOULDER_RGB),
            (ID_ROAD, ROAD_RGB),
            (ID_PAINT, PAINT_RGB),
        ):
            plane[i] = ground_plane
            color[i] = np.minimum(rgb * self.daylight, 255.0)
        color[ID_SKY] = np.minimum(SKY_RGB * self.daylight, 255.0)
        owner = np.full(n_ids, -1, np.int64)
        g_verts, g_start, g_ids = self._ground(rot, origin, pose)
        rect = snap.obj_rect
        active = (rect[:, 1] > pose.s_m - 30.0) & (rect[:, 0] < pose.s_m + self.cam.max_range_m)
        if exclude_vehicle is not None:
            active &= snap.obj_vehicle != exclude_vehicle
        h, w = self.height, self.width
        ids = np.empty((h, w), np.uint16 if n_ids <= 65535 else np.uint32)
        depth = np.empty((h, w), np.float32)
        image = np.empty((h, w, 3), np.uint8)
        n_obj = rect.shape[0]
        bbox = np.zeros((n_obj, 4))
        total = np.full(n_obj, -1, np.int64)
        seen = np.zeros(n_obj, np.int64)
        live = np.zeros(n_obj, np.bool_)
        raster.render_frame(
            snap.verts_w,
            snap.poly_start,
            snap.poly_surface,
            snap.poly_obj,
            snap.poly_cull,
            snap.surf_color,
            rect,
            active,
            snap.obj_ped,
            rot,
            origin,
            pose.s_m,
            pose.l_m,
            g_verts,
            g_start,
            g_ids,
            plane,
            color,
            owner,
            FIRST_OBJECT_ID,
            base_ids,
            base_albedo,
            self.xn,
            self.yn,
            self.ray,
            ground_depth,
            ground_t,
            self.t_lut,
            self.lut_per_m,
            self.f,
            self.cx,
            self.cy,
            self.airlight,
            self.grain,
            self.daylight,
            ids,
            depth,
            image,
            bbox,
            live,
            total,
            seen,
        )
        blur = self.blur_px(speed_mps)
        k = int(blur_kernel_px(blur))
        if k > 1:
            image = cv2.blur(image, (k, 1), borderType=cv2.BORDER_REPLICATE)
        if self.noise_pos is not None:
            oy, ox = self.noise_offsets[frame_key % NOISE_KEYS]
            sl = (slice(oy, oy + h), slice(ox, ox + w))
            cv2.add(image, self.noise_pos[sl], dst=image)
            cv2.subtract(image, self.noise_neg[sl], dst=image)
        in_view = snap.obj_vehicle[live & (snap.obj_vehicle >= 0)]
        return Frame(
            image, depth, ids, self._truth(snap, origin, bbox, total, seen), blur, pose, in_view
        )

    # ------------------------------------------------------------------ helpers
    def _ground_static(self, rot: np.ndarray, height_m: float):
        """Sky/terrain ids, depth and fog transmission of the bare ground plane (cached)."""
        plane = -(rot @ np.array([0.0, 0.0, 1.0])) / height_m
        key = (round(float(plane[0]), 12), round(float(plane[1]), 12), round(float(plane[2]), 12))
        hit = self._ground_cache.get(key)
        if hit is None:
            inv = plane[0] * self.xn[None, :] + plane[1] * self.yn[:, None] + plane[2]
            ground = inv > 1.0 / SKY_DEPTH_M
            base = np.where(ground, ID_TERRAIN, ID_SKY).astype(np.uint8)
            depth = np.where(ground, self.ray / np.maximum(inv, 1e-12), SKY_DEPTH_M)
            trans = np.exp(-self.beta * depth)
            albedo = np.zeros((self.height, self.width, 3), np.uint8)
            albedo[ground] = np.minimum(TERRAIN_RGB * self.daylight, 255).astype(np.uint8)
            albedo[~ground] = np.minimum(SKY_RGB * self.daylight, 255).astype(np.uint8)
            hit = (base, albedo, depth.astype(np.float32), trans.astype(np.float32), plane)
            self._ground_cache[key] = hit
        return hit

    def _ground_template(self) -> None:
        """Road-relative sample points of the ground polygons, computed once.

        Strips (shoulders, carriageway, two edge lines) are sampled at ``ground_steps`` ahead of
        the camera; dashed dividers (3 m of paint every 12 m) are anchored to the road, so their
        arc lengths are relative to the first dash at or behind the camera.
        """
        hw, sh = self.half_w, self.shoulder
        offsets = np.array(
            [-(hw + sh), hw + sh, -hw, hw, -hw + 0.1, -hw + 0.25, hw - 0.25, hw - 0.1]
        )
        steps = self.ground_steps
        n = steps.size
        ds, dl = np.repeat(steps, offsets.size), np.tile(offsets, n)
        grid = np.arange(n * offsets.size).reshape(n, offsets.size)
        order = [
            np.concatenate([grid[:, a], grid[::-1, b]]) for a, b in ((0, 1), (2, 3), (4, 5), (6, 7))
        ]
        sizes = [2 * n] * 4
        ids = [ID_SHOULDER, ID_ROAD, ID_PAINT, ID_PAINT]
        dash_s = np.zeros(0)
        if self.lanes > 1:
            period, dash = 12.0, 3.0
            k = np.arange(int(156.0 // period) + 2) * period
            div = (np.arange(1, self.lanes) - 0.5 * self.lanes) * self.lane_w
            sa, la = np.repeat(k, div.size), np.tile(div, k.size)
            dash_s = np.stack([sa, sa, sa + dash, sa + dash], axis=1).ravel()
            dash_l = np.stack([la - 0.08, la + 0.08, la + 0.08, la - 0.08], axis=1).ravel()
            order.append(ds.size + np.arange(dash_s.size))
            ds, dl = np.concatenate([ds, dash_s]), np.concatenate([dl, dash_l])
            sizes += [4] * sa.size
            ids += [ID_PAINT] * sa.size
        self._g_rel_s = ds
        self._g_lat = dl
        self._g_is_dash = np.arange(ds.size) >= n * offsets.size
        self._g_order = np.concatenate(order)
        self._g_start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._g_ids = np.array(ids, np.int64)
        self._dash_period = 12.0

    def _ground(self, rot, origin, pose: CameraPose):
        """Shoulders, carriageway, edge lines and dashed dividers in camera coordinates."""
        road = self.world.road
        first_dash = math.floor(pose.s_m / self._dash_period) * self._dash_period
        verts = np.empty((self._g_order.size, 3))
        raster.ground_vertices(
            self._g_rel_s,
            self._g_is_dash,
            self._g_lat,
            self._g_order,
            pose.s_m,
            first_dash,
            TABLE_STEP_M,
            road.x_table_m,
            road.y_table_m,
            road.heading_table_rad,
            rot,
            origin,
            verts,
        )
        return verts, self._g_start, self._g_ids

    def _truth(self, snap: Snapshot, origin, bbox, total, seen) -> PedestrianTruth:
        objs, boxes, dist, vis, trans, hpx = raster.pedestrian_truth(
            total,
            seen,
            bbox,
            snap.ped_feet_w,
            snap.ped_height_m,
            origin,
            self.beta,
            float(self.width),
            float(self.height),
        )
        return PedestrianTruth(
            index=snap.obj_ped[objs],
            box_xyxy_px=boxes,
            position_m=snap.ped_feet_w[objs],
            distance_m=dist,
            visible_fraction=vis,
            transmission=trans,
            height_px=hpx,
        )
