"""Scene files: schema and loader."""

from mavsim.scene.loader import (
    DEFAULT_SCENE,
    SceneError,
    load_scene,
    parse_scene,
    resolve_scene_path,
    scene_to_yaml,
)
from mavsim.scene.schema import Scene

__all__ = [
    "DEFAULT_SCENE",
    "Scene",
    "SceneError",
    "load_scene",
    "parse_scene",
    "resolve_scene_path",
    "scene_to_yaml",
]
