"""What a worker runs for one sweep cell: the episode of a resolved scene dict, its summary."""

from __future__ import annotations

import time
import warnings
from typing import Any

_DETECTORS: dict[str, Any] = {}
_LOADS = [0]


def detector(path: str) -> Any:
    """One detector per worker process and class (its weights loaded once)."""
    if path not in _DETECTORS:
        from mavsim.app.hosts import load_class

        _DETECTORS[path] = load_class(path, "detector")()
        _LOADS[0] += 1
    return _DETECTORS[path]


def loaded_detectors(_task: dict[str, Any]) -> dict[str, Any]:
    """How many detectors this worker process has built, and which classes (a task for tests
    and tools: each worker should build each detector class once)."""
    return {"loads": _LOADS[0], "classes": list(_DETECTORS)}


def run_cell(task: dict[str, Any]) -> dict[str, Any]:
    """``{"key", "scene": resolved scene dict}`` -> ``{"task", "summary", "wall_s"}``.

    The scene dict is validated again here (it may come over the network); the detector is
    built once per worker process (``detector``).
    """
    from mavsim.app.episode import Episode
    from mavsim.scene import parse_scene

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = parse_scene(task["scene"], f"sweep cell {task['key']}")
        res = Episode(scene, detector=detector(scene.episode.agents.detector)).run()
    light = {k: v for k, v in task.items() if k != "scene"}  # the scene need not travel back
    return {"task": light, "summary": res.summary, "wall_s": time.perf_counter() - t0}
