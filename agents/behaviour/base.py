"""The behaviour protocol the runner drives (one object per agent).

Each step the runner asks every agent which images it wants detected, runs the detector once
on all of them (one batch), and hands each agent its detections to choose an action.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from agents.perception.detector import Detections
from mavsim.env.spaces import STATE_FIELDS
from mavsim.scene.schema import Scene
from mavsim.sensors.camera import blur_length_px
from mavsim.world.world import CameraPose


class AgentBehaviour(ABC):
    """One agent's decisions.

    Args:
        name: the agent id (``ego``, ``vehicle_3``).
        scene: the experiment.
        rng: this agent's generator (from the scene's "policy" stream).
    """

    def __init__(self, name: str, scene: Scene, rng: np.random.Generator) -> None:
        self.name, self.scene, self.rng = name, scene, rng

    def reset(self) -> None:  # noqa: B027 - optional hook, most behaviours keep no state
        """Forget the previous episode."""

    @abstractmethod
    def images_to_detect(self, obs: dict[str, Any], info: dict[str, Any]) -> list[np.ndarray]:
        """Images (uint8 RGB) this agent wants the detector to run on at this step."""

    @abstractmethod
    def act(
        self, obs: dict[str, Any], info: dict[str, Any], detections: list[Detections]
    ) -> dict[str, Any]:
        """The action (a sample of the env's action space) given the detections of the images
        asked for, in the same order."""

    def blur_of_images(self, obs: dict[str, Any]) -> list[float] | None:
        """The motion blur (px) of each image the last ``images_to_detect`` returned, as the
        cameras know it (NaN where unknown); None: unknown for all. The detector estimates what
        is unknown from the pixels."""
        return None

    def own_blur_px(self, obs: dict[str, Any]) -> float:
        """This agent's camera blur now (px), from its observed speed and the scene's camera."""
        speed_mps = float(obs["state"][STATE_FIELDS.index("speed_mps")])
        return float(blur_length_px(self.scene.camera, speed_mps))

    def own_pose(self, obs: dict[str, Any]) -> CameraPose:
        """This agent's camera pose from its observed state and the scene's camera mount."""
        st = obs["state"]
        cam = self.scene.camera
        return CameraPose(
            float(st[0]),
            float(st[1]),
            cam.mount_height_m,
            float(st[2]),
            float(np.radians(cam.pitch_deg)),
            float(st[5]),
            0.0,
        )


def agent_index(name: str) -> int:
    """Agent index: 0 for the ego, k for ``vehicle_k``."""
    return 0 if name == "ego" else int(name.rsplit("_", 1)[1])
