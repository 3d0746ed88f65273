"""The PettingZoo environment of a cooperative-perception episode (see docs/EPISODE.md)."""

from __future__ import annotations

from typing import Any

from mavsim.env.env import CooperativePerceptionEnv
from mavsim.env.names import EGO
from mavsim.env.spaces import MAX_BOXES, pack_boxes
from mavsim.env.view import bird_eye_view, vehicle_roles
from mavsim.scene import DEFAULT_SCENE, Scene, load_scene

__all__ = [
    "EGO",
    "MAX_BOXES",
    "CooperativePerceptionEnv",
    "bird_eye_view",
    "make_aec_env",
    "make_env",
    "pack_boxes",
    "vehicle_roles",
]


def _scene(scene: str | Scene, overrides: dict[str, Any]) -> Scene:
    nested = {key.replace("__", "."): value for key, value in overrides.items()}
    if isinstance(scene, Scene):
        from mavsim.scene.loader import parse_scene

        return parse_scene(scene.model_dump(mode="json"), f"scene {scene.name}", nested)
    return load_scene(scene, nested)


def make_env(scene: str | Scene = DEFAULT_SCENE, **overrides: Any) -> CooperativePerceptionEnv:
    """The ``ParallelEnv`` of a scene (name, path or ``Scene``); keyword overrides set scene
    fields by dotted or double-underscore path, e.g. ``make_env("foggy_highway",
    episode__steps=20, weather={"fog_mor_m": 50.0})``."""
    return CooperativePerceptionEnv(_scene(scene, overrides))


def make_aec_env(scene: str | Scene = DEFAULT_SCENE, **overrides: Any):
    """The same env in PettingZoo's AEC form (``parallel_to_aec``)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(make_env(scene, **overrides))
