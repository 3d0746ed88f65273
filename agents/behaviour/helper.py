"""A volunteer: answers a RequestForHelp, and while it holds a valid grant shares each step."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agents.behaviour.base import AgentBehaviour, agent_index
from agents.fusion import WorldDetections
from agents.perception.detector import Detections
from mavsim.env.spaces import SHARE_DETECTIONS, SHARE_FRAME, SHARE_NOTHING, pack_boxes


class HelperAgent(AgentBehaviour):
    """Volunteers whenever asked; shares detections (late fusion) or frames (the scene's
    ``episode.share``) while selected and granted, nothing otherwise. Its detector runs only on
    the steps it shares detections."""

    def _sharing(self, obs: dict[str, Any]) -> bool:
        return bool(obs["status"][1] > 0)

    def images_to_detect(self, obs: dict[str, Any], info: dict[str, Any]) -> list[np.ndarray]:
        if self._sharing(obs) and self.scene.episode.share == "detections":
            return [obs["image"]]
        return []

    def blur_of_images(self, obs: dict[str, Any]) -> list[float] | None:
        return [self.own_blur_px(obs)]

    def act(
        self, obs: dict[str, Any], info: dict[str, Any], detections: list[Detections]
    ) -> dict[str, Any]:
        share = SHARE_NOTHING
        if self._sharing(obs):
            share = SHARE_DETECTIONS if self.scene.episode.share == "detections" else SHARE_FRAME
        rows = np.zeros((0, 5), np.float32)
        world = WorldDetections.empty()
        if detections:
            d = detections[0]
            cam = self.scene.camera
            b = d.boxes_xyxy_px.astype(np.float64).copy()
            b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0.0, cam.width_px)
            b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0.0, cam.height_px)
            rows = np.concatenate([b, d.scores[:, None]], axis=1)
            ep = self.scene.episode
            world = WorldDetections.from_boxes(
                b,
                d.scores,
                self.own_pose(obs),
                cam,
                agent_index(self.name),
                pose_noise_m=ep.pose_noise_m,
                pose_noise_rad=math.radians(ep.pose_noise_deg),
                rng=self.rng,
                height_prior_m=ep.height_prior_m,
            )
        boxes, n = pack_boxes(rows)
        objects, n_obj = pack_boxes(world_rows(world))
        return {
            "volunteer": int(obs["status"][0] > 0),
            "share": share,
            "n_boxes": n,
            "boxes": boxes,
            "n_objects": n_obj,
            "objects": objects,
        }


def world_rows(wd: WorldDetections) -> np.ndarray:
    """(n, 5) rows foot x_m, y_m, height_m, width_m, score within the action space's bounds."""
    rows = np.concatenate(
        [wd.foot_xy_m, wd.height_m[:, None], wd.width_m[:, None], wd.score[:, None]], axis=1
    )
    rows[:, 2:4] = np.clip(rows[:, 2:4], 0.0, 5.0)
    rows[:, 4] = np.clip(rows[:, 4], 0.0, 1.0)
    return rows
