"""Where the agents think: in this process (``LocalAgents``) or in workers (mavsim.app.distributed).

A host turns the observations of a step into the agents' actions, the detections each agent's
detector produced and the ego's report of what it did (``agents.behaviour.ego.EgoStep``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from mavsim.app import registry
from mavsim.scene.schema import Scene
from mavsim.seeding import seed_streams

EGO = "ego"


def load_class(name: str, what: str, group: str | None = None) -> type:
    """A registered name (``ego``, ``tiny_centernet``) -> its class, through the entry points
    of ``group`` (default: ``mavsim.detectors`` when ``what`` names a detector, else
    ``mavsim.agents``); a one-line UserError listing the registered names otherwise."""
    if group is None:
        group = registry.DETECTORS if "detector" in what else registry.AGENTS
    return registry.load_registered(group, name, what)


def make_behaviours(scene: Scene, agents: list[str], all_agents: list[str]) -> dict[str, Any]:
    """The scene's behaviour objects for ``agents``; agent i of ``all_agents`` gets the i-th
    child of the "policy" seed stream wherever it runs, so one process or many agree."""
    spec = scene.episode.agents
    ego_cls = load_class(spec.ego, "episode.agents.ego")
    helper_cls = load_class(spec.helper, "episode.agents.helper")
    streams = seed_streams(scene.seed)["policy"].spawn(len(all_agents))
    out = {}
    for i, a in enumerate(all_agents):
        if a in agents:
            out[a] = (ego_cls if a == EGO else helper_cls)(
                a, scene, np.random.default_rng(streams[i])
            )
    return out


@dataclass
class HostStep:
    """One step of thinking: actions, per-agent detections (in asked order), the ego's report."""

    actions: dict[str, Any]
    detections: dict[str, list[Any]]
    ego: Any
    images: int = 0
    detect_s: float = 0.0
    think_s: float = 0.0


class AgentHost(Protocol):
    """What the episode needs from wherever the agents run."""

    lost: dict[str, int]
    """Agent -> the step from which it was lost (its process died or stayed late)."""

    def reset(self) -> None: ...

    def act(self, env: Any, obs: dict[str, Any], infos: dict[str, Any]) -> HostStep: ...

    def close(self) -> None: ...


@dataclass
class LocalAgents:
    """Every agent in this process; one detector call per step on everyone's images."""

    behaviours: dict[str, Any]
    detector: Any
    lost: dict[str, int] = field(default_factory=dict)

    def reset(self) -> None:
        for b in self.behaviours.values():
            b.reset()

    def act(self, env: Any, obs: dict[str, Any], infos: dict[str, Any]) -> HostStep:
        return think(self.behaviours, self.detector, list(env.agents), obs, infos)

    def close(self) -> None:
        pass


def think(
    behaviours: dict[str, Any],
    detector: Any,
    agents: list[str],
    obs: dict[str, Any],
    infos: dict[str, Any],
) -> HostStep:
    """Ask each behaviour for its images, detect them in one batch, let each act."""
    agents = [a for a in agents if a in behaviours and a in obs]
    c0 = time.perf_counter()
    wanted = [behaviours[a].images_to_detect(obs[a], infos[a]) for a in agents]
    batch = [im for w in wanted for im in w]
    c1 = time.perf_counter()
    if batch and getattr(detector, "uses_blur", False):
        # each camera's motion blur (metadata a blur-aware detector takes; NaN: unknown)
        blur: list[float] = []
        for a, w in zip(agents, wanted, strict=True):
            b = (
                behaviours[a].blur_of_images(obs[a])
                if hasattr(behaviours[a], "blur_of_images")
                else None
            )
            blur += list(b) if b is not None and len(b) == len(w) else [math.nan] * len(w)
        dets = detector.detect(batch, blur_px=blur)
    else:
        dets = detector.detect(batch) if batch else []
    c2 = time.perf_counter()
    per_agent: dict[str, list[Any]] = {}
    i = 0
    for a, w in zip(agents, wanted, strict=True):
        per_agent[a] = list(dets[i : i + len(w)])
        i += len(w)
    actions = {a: behaviours[a].act(obs[a], infos[a], per_agent[a]) for a in agents}
    c3 = time.perf_counter()
    ego = behaviours[EGO].last if EGO in behaviours else None
    return HostStep(actions, per_agent, ego, len(batch), c2 - c1, (c1 - c0) + (c3 - c2))
