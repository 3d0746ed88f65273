"""Where scene files are: names resolve in ``./scenes`` first, then in the shipped scenes.

The shipped scenes are the repository's ``scenes/*.yaml``; a wheel carries them as package data
in ``mavsim/shipped/scenes`` (``setup.py``'s build step), a source checkout (or an editable
install) reads them from ``scenes/`` beside the package. Light on purpose: no pydantic, no yaml,
so ``mavsim scene list`` and ``mavsim --help`` start fast.
"""

from __future__ import annotations

from pathlib import Path

from mavsim.errors import UserError
from mavsim.resources import shipped_dir
from mavsim.scene.names import DEFAULT_SCENE

__all__ = ["DEFAULT_SCENE", "SceneError", "resolve_scene_path", "scene_dirs", "shipped_scenes"]


class SceneError(UserError):
    """A scene file that cannot be used; the message is one line naming file, field, value."""


def shipped_scenes_dir() -> Path:
    """The folder of the shipped scenes: the wheel's package data, else the checkout's
    ``scenes/`` (``mavsim.resources``)."""
    return shipped_dir("scenes")


def shipped_scenes() -> list[Path]:
    """The shipped scene files, sorted by name."""
    return sorted(shipped_scenes_dir().glob("*.yaml"))


def scene_dirs() -> list[Path]:
    """Where a scene name is looked up, in order: ``./scenes``, then the shipped scenes."""
    return [Path.cwd() / "scenes", shipped_scenes_dir()]


def known_scene_names() -> list[str]:
    """Every name ``resolve_scene_path`` accepts (``./scenes`` and the shipped ones)."""
    return sorted({q.stem for base in scene_dirs() for q in base.glob("*.yaml")})


def resolve_scene_path(name_or_path: str | Path) -> Path:
    """Map a scene name (``foggy_highway``) or a path to an existing file path."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    for base in scene_dirs():
        for cand in (base / f"{name_or_path}.yaml", base / str(name_or_path)):
            if cand.is_file():
                return cand
    known = known_scene_names()
    raise SceneError(
        f"{name_or_path}: no such scene file; give a path to a .yaml file"
        + (f" or one of: {', '.join(known)}" if known else "")
    )
