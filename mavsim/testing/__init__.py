"""``mavsim.testing``: pytest on agent behaviours (docs/TESTING.md).

- ``Scenario``: place an ego, helpers, trucks, pedestrians, incidents; get a valid ``Scene``.
- ``run_episode(scene, policy=, steps=, seed=, record=)``: an in-memory episode with
  ``.summary`` and ``.steps`` (selections, grants, message fates, detections).
- Radio faults for a scene: ``dead_radio``, ``forced_drops``, ``extra_delay``.
- Conformance checks that say what to fix: ``check_agent_behaviour``, ``check_detector``,
  ``check_selection_solver``, ``check_allocation_solver``.
- The pytest plugin (``mavsim.testing.plugin``, entry point ``pytest11``): fixtures
  ``mavsim_scene``, ``mavsim_scenario``, ``dead_radio``, ``forced_drops``, ``extra_delay``.

Importing this package starts nothing: the episode machinery (torch, Rerun, zenoh when a scene
asks for it) loads on the first ``run_episode`` or check.
"""

from __future__ import annotations

from typing import Any

from mavsim.testing.faults import RadioFault, apply_faults, dead_radio, extra_delay, forced_drops
from mavsim.testing.scenario import Scenario, ScenarioError

_LAZY = {
    "run_episode": "mavsim.testing.run",
    "EpisodeRun": "mavsim.testing.run",
    "StepTrace": "mavsim.testing.run",
    "ConformanceError": "mavsim.testing.conformance",
    "check_agent_behaviour": "mavsim.testing.conformance",
    "check_detector": "mavsim.testing.conformance",
    "check_selection_solver": "mavsim.testing.conformance",
    "check_allocation_solver": "mavsim.testing.conformance",
}

__all__ = [
    "ConformanceError",
    "EpisodeRun",
    "RadioFault",
    "Scenario",
    "ScenarioError",
    "StepTrace",
    "apply_faults",
    "check_agent_behaviour",
    "check_allocation_solver",
    "check_detector",
    "check_selection_solver",
    "dead_radio",
    "extra_delay",
    "forced_drops",
    "run_episode",
]


def __getattr__(name: str) -> Any:
    """The episode runner and the checks, imported on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mavsim.testing' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)
