"""A volunteer: answers a RequestForHelp, and while it holds a valid grant shares each step."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.behaviour.base import AgentBehaviour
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

    def act(
        self, obs: dict[str, Any], info: dict[str, Any], detections: list[Detections]
    ) -> dict[str, Any]:
        share = SHARE_NOTHING
        if self._sharing(obs):
            share = SHARE_DETECTIONS if self.scene.episode.share == "detections" else SHARE_FRAME
        rows = np.zeros((0, 5), np.float32)
        if detections:
            d = detections[0]
            rows = np.concatenate([d.boxes_xyxy_px, d.scores[:, None]], axis=1)
        boxes, n = pack_boxes(rows)
        return {
            "volunteer": int(obs["status"][0] > 0),
            "share": share,
            "n_boxes": n,
            "boxes": boxes,
        }
