"""Scene files: schema and loader.

Finding scene files (``DEFAULT_SCENE``, ``SceneError``, ``resolve_scene_path``) is light; the
schema and the loader (pydantic, yaml) are imported on first use of ``Scene``, ``load_scene``,
``parse_scene`` or ``scene_to_yaml``, so commands that only name scenes start fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mavsim.scene.files import DEFAULT_SCENE, SceneError, resolve_scene_path

if TYPE_CHECKING:
    from mavsim.scene.loader import load_scene, parse_scene, scene_to_yaml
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

_LAZY = {
    "Scene": "mavsim.scene.schema",
    "load_scene": "mavsim.scene.loader",
    "parse_scene": "mavsim.scene.loader",
    "scene_to_yaml": "mavsim.scene.loader",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mavsim.scene' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value
