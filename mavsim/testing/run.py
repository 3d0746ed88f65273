"""``run_episode``: one episode in memory, with a per-step trace for assertions.

The real env, radio, behaviours, detector and score (``mavsim.app.episode.Episode``); only
the host is wrapped to keep what each step did. The detector of a class is built once per
process and reused (the shipped ones hold no state between calls).
"""

from __future__ import annotations

import contextvars
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavsim.app.hosts import LocalAgents, load_class
from mavsim.scene import Scene, load_scene, parse_scene
from mavsim.seeding import seed_streams

EGO = "ego"
_DETECTORS: dict[type, Any] = {}
RECORD_DIR: contextvars.ContextVar[Callable[[], Path] | None] = contextvars.ContextVar(
    "mavsim_testing_record_dir", default=None
)
"""Where ``record=True`` writes: set per test by the pytest plugin (the test's ``tmp_path``)."""


@dataclass(frozen=True)
class StepTrace:
    """What happened at step ``k``.

    Attributes:
        k, t_s: the step and its time.
        actions: every agent's action.
        detections: agent -> the detector's ``Detections`` of the images it asked for.
        messages: the radio's ``MessageFate`` of every message sent at this step (delivered,
            or the cause of its first lost packet; ``delay_steps`` under a delay fault).
        selection: when the ego decided at this step: solver, volunteers, selected,
            objective, status; else None.
        grants: helper -> (power_dbm, rbs) the ego granted at this step (empty if none).
        received: helpers whose detections reached the ego and were fused this step.
        fused_xy_m: the ego's fused detections on the ground (n, 2) in world m.
        ego: the ego's raw report (``agents.behaviour.ego.EgoStep``).
    """

    k: int
    t_s: float
    actions: dict[str, Any]
    detections: dict[str, list[Any]]
    messages: tuple[Any, ...]
    selection: dict[str, Any] | None
    grants: dict[str, tuple[float, int]]
    received: tuple[str, ...]
    fused_xy_m: np.ndarray
    ego: Any

    def fates(
        self, *, sender: str | None = None, receiver: str | None = None, kind: str | None = None
    ) -> list[Any]:
        """The message fates matching every given filter."""
        return [
            f
            for f in self.messages
            if (sender is None or f.sender == sender)
            and (receiver is None or f.receiver == receiver)
            and (kind is None or f.kind == kind)
        ]


@dataclass
class EpisodeRun:
    """``run_episode``'s result: ``summary`` (the summary JSON's dict), ``steps`` (one
    ``StepTrace`` per step), ``recording`` (the .rrd, with ``record=True``), timing."""

    scene: Scene
    summary: dict[str, Any]
    steps: list[StepTrace]
    recording: Path | None
    wall_s: float
    timing_s: dict[str, float] = field(default_factory=dict)

    def fates(self, **filters: str) -> list[Any]:
        """Every step's message fates matching ``sender`` / ``receiver`` / ``kind``."""
        return [f for s in self.steps for f in s.fates(**filters)]

    def lost_by_cause(self, **filters: str) -> Counter[str]:
        """Lost messages by cause (``dead_radio``, ``sensing``, ``late``, ...)."""
        return Counter(f.cause for f in self.fates(**filters) if not f.delivered)

    @property
    def selections(self) -> list[dict[str, Any]]:
        """The ego's decisions, in order (each with its ``step``)."""
        return [{"step": s.k, **s.selection} for s in self.steps if s.selection is not None]


def detector_for(detector: Any, scene: Scene) -> Any:
    """A ready detector: an instance as given, a class built once per process, or the
    scene's ``episode.agents.detector`` (None)."""
    if detector is not None and not isinstance(detector, type):
        return detector
    if detector is None:
        detector = load_class(scene.episode.agents.detector, "episode.agents.detector")
    if detector not in _DETECTORS:
        _DETECTORS[detector] = detector()
    return _DETECTORS[detector]


def make_behaviours(scene: Scene, agents: list[str], ego: type | None, helper: type | None):
    """The behaviour objects, seeded as ``mavsim.app.hosts.make_behaviours`` seeds them
    (agent i: the i-th child of the "policy" stream); ``ego`` / ``helper``: classes that
    replace the scene's."""
    spec = scene.episode.agents
    ego_cls = ego or load_class(spec.ego, "episode.agents.ego")
    helper_cls = helper or load_class(spec.helper, "episode.agents.helper")
    streams = seed_streams(scene.seed)["policy"].spawn(len(agents))
    return {
        a: (ego_cls if a == EGO else helper_cls)(a, scene, np.random.default_rng(streams[i]))
        for i, a in enumerate(agents)
    }


def with_run_settings(
    scene: Scene | Any, policy: str | None, steps: int | None, seed: int | None
) -> Scene:
    """``scene`` (a Scene, a ``Scenario`` or a scene name) with the given settings."""
    if isinstance(scene, str):
        scene = load_scene(scene)
    elif not isinstance(scene, Scene):
        scene = scene.build()  # a Scenario
    over: dict[str, Any] = {}
    if policy is not None:
        over["episode.policy"] = policy
    if steps is not None:
        over["episode.steps"] = steps
    if seed is not None:
        over["seed"] = seed
    return parse_scene(scene.model_dump(mode="json"), scene.name, over) if over else scene


def run_episode(
    scene: Scene | Any,
    policy: str | None = "proposed",
    steps: int | None = 10,
    seed: int | None = 0,
    record: bool = False,
    *,
    ego: type | None = None,
    helper: type | None = None,
    detector: Any = None,
    behaviours: dict[str, Any] | None = None,
    record_dir: Path | None = None,
) -> EpisodeRun:
    """Run one episode in this process and trace it.

    Args:
        scene: a ``Scene``, a ``Scenario`` or a scene name.
        policy, steps, seed: override the scene's (None: keep the scene's).
        record: write a Rerun recording: into ``record_dir``, else the current test's
            ``tmp_path`` (the pytest plugin), else a fresh temporary directory.
        ego, helper: behaviour classes replacing the scene's ``episode.agents``.
        detector: a detector instance or class (default: the scene's, built once).
        behaviours: ready behaviour objects by agent (the rest built as usual).
    """
    from mavsim.app.episode import Episode
    from mavsim.env import CooperativePerceptionEnv

    scene = with_run_settings(scene, policy, steps, seed)
    det = detector_for(detector, scene)
    agents = CooperativePerceptionEnv(scene).possible_agents
    made = make_behaviours(scene, agents, ego, helper)
    made.update(behaviours or {})
    host = _TracingAgents(made, det)
    path, recorder = None, None
    if record:
        from mavsim.recorder import Recorder

        path = _record_dir(record_dir) / f"{scene.name}_{scene.episode.policy}_seed{scene.seed}.rrd"
        recorder = Recorder(path, recording_id=path.stem)
    trace: list[StepTrace] = []
    episode = Episode(scene, recorder=recorder, detector=det, host=host)

    def observer(k: int, env: Any, actions: dict[str, Any], ego_step: Any) -> None:
        trace.append(_trace(k, scene, env, actions, ego_step, host.last_detections))

    try:
        result = episode.run(observer=observer)
    finally:
        if recorder is not None:
            recorder.close()
    return EpisodeRun(scene, result.summary, trace, path, result.wall_s, dict(result.timing_s))


def _record_dir(given: Path | None) -> Path:
    if given is not None:
        given.mkdir(parents=True, exist_ok=True)
        return given
    from_test = RECORD_DIR.get()
    if from_test is not None:
        return from_test()
    return Path(tempfile.mkdtemp(prefix="mavsim-testing-"))


def _trace(
    k: int, scene: Scene, env: Any, actions: dict[str, Any], ego_step: Any, dets: dict
) -> StepTrace:
    selection = None
    grants: dict[str, tuple[float, int]] = {}
    decided = ego_step is not None and int(actions.get(EGO, {}).get("decide", 0)) == 1
    if decided and ego_step.selection is not None:
        res = ego_step.selection
        selection = {
            "solver": res.solver,
            "volunteers": list(ego_step.candidates),
            "selected": list(ego_step.selected),
            "objective": float(res.objective),
            "status": res.status,
        }
        if ego_step.allocation is not None:
            alloc = ego_step.allocation
            grants = {
                h: (float(p), int(w))
                for h, w, p in zip(ego_step.selected, alloc.rbs, alloc.power_dbm, strict=True)
            }
    log = env.last_log
    return StepTrace(
        k=k,
        t_s=k * scene.cp.dt_s,
        actions=actions,
        detections=dets,
        messages=tuple(log.fates) if log is not None else (),
        selection=selection,
        grants=grants,
        received=tuple(ego_step.received) if ego_step is not None else (),
        fused_xy_m=np.asarray(ego_step.fused.foot_xy_m) if ego_step is not None else np.zeros(0),
        ego=ego_step,
    )


class _TracingAgents(LocalAgents):
    """``LocalAgents`` that keeps each step's per-agent detections."""

    def __init__(self, behaviours: dict[str, Any], detector: Any) -> None:
        super().__init__(behaviours, detector)
        self.last_detections: dict[str, list[Any]] = {}

    def act(self, env: Any, obs: dict[str, Any], infos: dict[str, Any]) -> Any:
        step = super().act(env, obs, infos)
        self.last_detections = step.detections
        return step
