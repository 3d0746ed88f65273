"""World-space polygon soup of everything standing on the road at one instant.

One snapshot serves every camera at that time step: the per-camera work is a transform, a
cull and the compiled rasteriser. Billboards (pedestrians, poles, signs, trees) stand in the
vertical plane across the road at their position, so they face the traffic on both sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavsim.sensors.shapes import (
    BOX_CORNERS,
    BOX_FACES,
    FACE_SHADE,
    face_window,
    pedestrian_parts,
    roadside_parts,
)
from mavsim.world.world import World

WINDOW_RGB = np.array([38, 44, 56], np.float64)
TRUNK_RGB = np.array([92, 64, 42], np.float64)
POST_RGB = np.array([120, 120, 120], np.float64)
GAIT_RAD_PER_S = 2 * np.pi * 0.9
GAIT_SWING_RAD = 0.38
PED_PART_SIZES = np.array([4, 4, 4, 4, 4, 12])  # legs x2, torso, arms x2, head
PED_PART_SURFACE = np.array([2, 2, 1, 1, 1, 0])  # skin 0, shirt 1, trousers 2
PED_FOOTPRINT_M = 0.25


@dataclass(frozen=True)
class Snapshot:
    """Polygons (world coordinates) grouped by object, with surfaces and footprints.

    Attributes:
        t_s: world time in s.
        verts_w: (V, 3) vertices in m.
        poly_start: (P + 1,) vertex offsets of each polygon.
        poly_surface: (P,) surface index of each polygon.
        poly_obj: (P,) owning object, non-decreasing.
        poly_cull: (P,) back-face cull this polygon (box faces) or not (billboards).
        surf_color: (S, 3) surface colour (RGB 0-255, before daylight).
        obj_rect: (O, 4) footprint (s0, s1, l0, l1) in road coordinates, m.
        obj_vehicle: (O,) vehicle index or -1.
        obj_ped: (O,) pedestrian index or -1.
        ped_feet_w: (O, 3) feet position of pedestrian objects (zeros for others), m.
        ped_height_m: (O,) pedestrian height (0 for others), m.
    """

    t_s: float
    verts_w: np.ndarray
    poly_start: np.ndarray
    poly_surface: np.ndarray
    poly_obj: np.ndarray
    poly_cull: np.ndarray
    surf_color: np.ndarray
    obj_rect: np.ndarray
    obj_vehicle: np.ndarray
    obj_ped: np.ndarray
    ped_feet_w: np.ndarray
    ped_height_m: np.ndarray


@dataclass
class _Parts:
    verts: list[np.ndarray]
    sizes: list[np.ndarray]
    surf: list[np.ndarray]
    obj: list[np.ndarray]
    cull: list[np.ndarray]
    colors: list[np.ndarray]
    rects: list[np.ndarray]
    vehicle: list[np.ndarray]
    ped: list[np.ndarray]
    feet: list[np.ndarray]
    height: list[np.ndarray]
    n_obj: int = 0
    n_surf: int = 0

    def add(
        self,
        verts,
        sizes,
        surf_local,
        obj_local,
        cull,
        colors,
        rects,
        vehicle=None,
        ped=None,
        feet=None,
        height=None,
    ) -> None:
        n = len(rects)
        self.verts.append(np.asarray(verts, np.float64).reshape(-1, 3))
        self.sizes.append(np.asarray(sizes, np.int64))
        self.surf.append(np.asarray(surf_local, np.int64) + self.n_surf)
        self.obj.append(np.asarray(obj_local, np.int64) + self.n_obj)
        self.cull.append(np.broadcast_to(np.asarray(cull, bool), (len(sizes),)).copy())
        self.colors.append(np.asarray(colors, np.float64).reshape(-1, 3))
        self.rects.append(np.asarray(rects, np.float64).reshape(n, 4))
        self.vehicle.append(
            np.full(n, -1, np.int64) if vehicle is None else np.asarray(vehicle, np.int64)
        )
        self.ped.append(np.full(n, -1, np.int64) if ped is None else np.asarray(ped, np.int64))
        self.feet.append(np.zeros((n, 3)) if feet is None else np.asarray(feet, np.float64))
        self.height.append(np.zeros(n) if height is None else np.asarray(height, np.float64))
        self.n_obj += n
        self.n_surf += len(self.colors[-1])


def _across_road(world: World, s: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Feet positions (n, 3) and the horizontal unit vector across the road (to the right)."""
    x, y, h = world.road.to_world(s, lat)
    feet = np.stack([x, y, np.zeros_like(x)], 1)
    side = np.stack([np.sin(h), -np.cos(h), np.zeros_like(h)], 1)
    return feet, side


def _billboard(feet: np.ndarray, side: np.ndarray, ah: np.ndarray) -> np.ndarray:
    """World coordinates of billboard polygons ``ah`` (n, q, 2) standing at ``feet``."""
    w = feet[:, None, :] + ah[..., :1] * side[:, None, :]
    w[..., 2] += ah[..., 1]
    return w


class SnapshotBuilder:
    """Builds snapshots of a world; static roadside geometry is built once."""

    def __init__(self, world: World) -> None:
        self.world = world
        self._roadside = self._roadside_parts()

    def at(self, t_s: float) -> Snapshot:
        """The world's polygon soup at time ``t_s``."""
        parts = _Parts([], [], [], [], [], [], [], [], [], [], [])
        self._vehicles(parts, t_s)
        self._pedestrians(parts, t_s)
        for args in self._roadside:
            parts.add(*args)
        sizes = np.concatenate(parts.sizes)
        return Snapshot(
            t_s=float(t_s),
            verts_w=np.ascontiguousarray(np.concatenate(parts.verts)),
            poly_start=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
            poly_surface=np.concatenate(parts.surf),
            poly_obj=np.concatenate(parts.obj),
            poly_cull=np.concatenate(parts.cull),
            surf_color=np.ascontiguousarray(np.concatenate(parts.colors)),
            obj_rect=np.ascontiguousarray(np.concatenate(parts.rects)),
            obj_vehicle=np.concatenate(parts.vehicle),
            obj_ped=np.concatenate(parts.ped),
            ped_feet_w=np.concatenate(parts.feet),
            ped_height_m=np.concatenate(parts.height),
        )

    def _vehicles(self, parts: _Parts, t_s: float) -> None:
        veh = self.world.vehicles
        n = len(veh)
        s = veh.s_at(t_s)
        x, y, h = self.world.road.to_world(s, veh.l_m)
        dims = np.stack([veh.length_m, veh.width_m, veh.height_m], 1)
        lc = BOX_CORNERS[None] * dims[:, None, :]
        ch, sh = np.cos(h)[:, None], np.sin(h)[:, None]
        corners = np.stack(
            [
                x[:, None] + lc[..., 0] * ch - lc[..., 1] * sh,
                y[:, None] + lc[..., 0] * sh + lc[..., 1] * ch,
                lc[..., 2],
            ],
            axis=-1,
        )
        faces = corners[:, BOX_FACES]  # (n, 5, 4, 3)
        windows = face_window(faces[:, :2])  # rear, front
        polys = np.concatenate([faces, windows], axis=1)  # (n, 7, 4, 3)
        keep = np.ones((n, 7), bool)
        keep[:, 5] = veh.kind != 2  # trucks: no rear window on the cargo box
        base = veh.color_rgb.astype(np.float64)
        shade = np.concatenate([FACE_SHADE, [1.0, 1.0]])
        colors = np.minimum(base[:, None, :] * shade[None, :, None], 255.0)
        colors[:, 5:] = WINDOW_RGB
        m = int(keep.sum())
        rects = np.stack(
            [
                s - dims[:, 0] / 2,
                s + dims[:, 0] / 2,
                veh.l_m - dims[:, 1] / 2,
                veh.l_m + dims[:, 1] / 2,
            ],
            1,
        )
        parts.add(
            polys[keep],
            np.full(m, 4),
            np.arange(m),
            np.repeat(np.arange(n), keep.sum(1)),
            True,
            colors[keep],
            rects,
            vehicle=np.arange(n),
        )

    def _pedestrians(self, parts: _Parts, t_s: float) -> None:
        peds = self.world.pedestrians
        n = len(peds)
        if n == 0:
            return
        s, lat = peds.at(t_s)
        feet, side = _across_road(self.world, s, lat)
        # crossing walkers are seen side-on by traffic: their gait scissors in the image plane
        side_on = np.abs(peds.vl_mps) / np.maximum(np.hypot(peds.vs_mps, peds.vl_mps), 1e-9)
        gait = np.sin(peds.phase_rad + GAIT_RAD_PER_S * t_s)
        swing = np.where(peds.walking, GAIT_SWING_RAD * gait * (0.25 + 0.75 * side_on), 0.0)
        fig = pedestrian_parts(peds.height_m, swing)
        ah = np.concatenate(
            [
                fig["legs"].reshape(n, 8, 2),
                fig["torso"].reshape(n, 4, 2),
                fig["arms"].reshape(n, 8, 2),
                fig["head"].reshape(n, 12, 2),
            ],
            axis=1,
        )
        verts = _billboard(feet, side, ah)
        colors = np.stack([peds.skin_rgb, peds.shirt_rgb, peds.trousers_rgb], 1).astype(np.float64)
        k = len(PED_PART_SIZES)
        r = PED_FOOTPRINT_M
        rects = np.stack([s - r, s + r, lat - r, lat + r], 1)
        parts.add(
            verts,
            np.tile(PED_PART_SIZES, n),
            (3 * np.arange(n)[:, None] + PED_PART_SURFACE).ravel(),
            np.repeat(np.arange(n), k),
            False,
            colors,
            rects,
            ped=np.arange(n),
            feet=feet,
            height=peds.height_m,
        )

    def _roadside_parts(self) -> list[tuple]:
        rs = self.world.roadside
        out = []
        for kind in (0, 1, 2):
            ks = np.flatnonzero(rs.kind == kind)
            if ks.size == 0:
                continue
            n = ks.size
            feet, side = _across_road(self.world, rs.s_m[ks], rs.l_m[ks])
            shapes = roadside_parts(kind, rs.height_m[ks], rs.width_m[ks])
            verts = np.concatenate([_billboard(feet, side, p) for p in shapes], axis=1)
            per = len(shapes)
            if kind == 0:
                colors = rs.color_rgb[ks].astype(np.float64)
            else:
                stem = POST_RGB if kind == 1 else TRUNK_RGB
                colors = np.stack(
                    [np.broadcast_to(stem, (n, 3)), rs.color_rgb[ks].astype(np.float64)], 1
                )
            r = 0.5 * rs.width_m[ks] if kind == 2 else np.full(n, 0.15)
            rects = np.stack([rs.s_m[ks] - r, rs.s_m[ks] + r, rs.l_m[ks] - r, rs.l_m[ks] + r], 1)
            sizes = np.tile([p.shape[1] for p in shapes], n)
            out.append(
                (
                    verts,
                    sizes,
                    np.arange(n * per),
                    np.repeat(np.arange(n), per),
                    False,
                    colors,
                    rects,
                )
            )
        return out
