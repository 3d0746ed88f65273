"""One cooperative-perception episode: env + agent behaviours + detector + metrics + recording.

This is the composition root that wires the three packages: the env (``mavsim.env``), the
behaviours and detector named in the scene (``episode.agents``), the score
(``mavsim.app.scoring`` over ``mavsim.metrics``) and the recorder (``mavsim.recorder``).
``run_episode`` is what ``mavsim run`` and ``mavsim bench episode`` call.

A step is five named parts: observe (the truth the score needs, before the env moves on),
think (the host turns observations into actions), act (the env steps the radio and the
world), score and record (step k is scored while the agents think step k + 1).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavsim.app.hosts import AgentHost, HostStep, LocalAgents, load_class, make_behaviours
from mavsim.app.scoring import (
    EpisodeScore,
    PlayedStep,
    StepScore,
    Tallies,
    contiguous_reach_m,
    view_visible,
    visible_mask,
)
from mavsim.env import EGO, CooperativePerceptionEnv, vehicle_roles
from mavsim.recorder.records import CameraRecord, MessageRecord, StepRecord
from mavsim.scene.schema import Scene
from transport.bus.base import Bus

__all__ = ["Episode", "EpisodeResult", "Tallies", "contiguous_reach_m"]

PHASES = ("detect", "agents", "env", "metrics", "record")
HINDSIGHT_POLICIES = ("oracle", "anti-oracle")


@dataclass
class EpisodeResult:
    """The summary (JSON-ready), the recording path, timing."""

    summary: dict[str, Any]
    recording: Path | None
    wall_s: float
    per_step: list[dict[str, float]]
    timing_s: dict[str, float] = field(default_factory=dict)
    """Seconds by phase: detect, agents (behaviours, fusion, optimisers), env (radio and
    rendering), metrics, record."""
    steps_done: int = 0
    """Steps played: ``scene.episode.steps`` unless ``should_stop`` cut the episode short."""


@dataclass
class _Observed:
    """The state of step k that the score needs, taken before the env moves on."""

    truth: dict[str, np.ndarray]
    ego_pose: Any
    ranges: tuple[np.ndarray, np.ndarray]


class Episode:
    """Everything one episode needs, built from a scene.

    Args:
        scene: the experiment (its seed, policy, steps, transport...).
        recorder: a ``mavsim.recorder.Recorder`` or None.
        bus_factory: the env's bus (default from ``scene.episode.transport``).
        detector: a ready detector (default: the scene's class, built once).
        host: where the agents think (default: this process, ``LocalAgents``).
        lazy_frames: render a camera only when something asks for its frame.
    """

    def __init__(
        self,
        scene: Scene,
        recorder: Any = None,
        bus_factory: Callable[[], Bus] | None = None,
        detector: Any = None,
        host: AgentHost | None = None,
        lazy_frames: bool = False,
    ) -> None:
        self.scene = scene
        self.env = CooperativePerceptionEnv(scene, bus_factory=bus_factory, lazy_frames=lazy_frames)
        if host is None:
            spec = scene.episode.agents
            det = detector if detector is not None else load_class(spec.detector, "detector")()
            agents = list(self.env.possible_agents)
            host = LocalAgents(make_behaviours(scene, agents, agents), det)
        self.host = host
        self.recorder = recorder
        self.timing: dict[str, float] = dict.fromkeys(PHASES, 0.0)

    def run(
        self,
        progress: Callable[[int], None] | None = None,
        observer: Callable[[int, CooperativePerceptionEnv, dict[str, Any], Any], None]
        | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> EpisodeResult:
        """Run the episode. ``progress(k)`` is called after each step; ``observer(k, env,
        actions, ego_step)`` right after ``env.step`` (``env.last_log`` holds the step's radio
        log) for tests and tools. The summary holds no timing, so equal seeds give equal
        summaries; timing is in ``EpisodeResult.wall_s``. ``should_stop()`` is asked before
        each step: True ends the episode there (a signal), and the summary covers the steps
        played (``EpisodeResult.steps_done``)."""
        t0 = time.perf_counter()
        self.timing = dict.fromkeys(PHASES, 0.0)
        if self.scene.episode.policy in HINDSIGHT_POLICIES:
            from mavsim.app.oracle import prepare

            prepare(self)  # the hindsight pass (mavsim/app/oracle.py)
        obs, infos = self._start()
        score = EpisodeScore(self.scene, self.env.vehicle_of)
        dispatch = getattr(self.host, "dispatch", None)
        pending: PlayedStep | None = None
        images = 0
        steps_done = 0
        # the next step's frames render on a thread while a LocalAgents host thinks (it reads
        # only the observations; a host of another kind may use the env meanwhile)
        renderer = (
            ThreadPoolExecutor(1, thread_name_prefix="prefetch")
            if type(self.host) is LocalAgents
            else None
        )
        try:
            for k in range(self.scene.episode.steps):
                if should_stop is not None and should_stop():
                    break
                seen = self._observe()
                if dispatch is not None:
                    dispatch(self.env, obs, infos)  # the agents start thinking elsewhere...
                if pending is not None:
                    self._score_and_record(score, pending)  # ...while this process scores
                thought = self._think_while_rendering(obs, infos, renderer)
                images += thought.images
                frames = self._frames_to_record(thought)
                obs, infos, log = self._act(thought)
                if observer is not None:
                    observer(k, self.env, thought.actions, thought.ego)
                pending = PlayedStep(
                    k, thought, seen.truth, seen.ego_pose, frames, log, seen.ranges
                )
                steps_done = k + 1
                if progress is not None:
                    progress(k)
        finally:
            if renderer is not None:
                renderer.shutdown()
        if pending is not None:
            self._score_and_record(score, pending)
        counts = self.env.radio_counts()
        self.env.close()
        summary = score.summary(counts, self.host.lost)
        timing = dict(self.timing, images_detected=float(images))
        wall_s = time.perf_counter() - t0
        return EpisodeResult(summary, None, wall_s, score.per_step, timing, steps_done)

    # ---- the named steps -----------------------------------------------------------------
    def _start(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """Reset the env (with the scene's seed) and the host; log the recording's invariants."""
        obs, infos = self.env.reset(seed=self.scene.seed)
        self.host.reset()
        if self.recorder is not None:
            self._log_static()
        return obs, infos

    def _observe(self) -> _Observed:
        """The ego's region-of-interest truth, its pose and every vehicle's visual range.

        The truth marks which ROI pedestrians the ego sees (``visible_ego``) and which some
        participating camera (the ego's or any volunteer's) sees (``visible_any``, the
        cooperative truth; the rest are ignore regions), with each camera's view for IoU_s."""
        env = self.env
        truth = dict(env.roi_truth())
        ct = self.scene.weather.contrast_threshold
        views: dict[str, dict[str, np.ndarray]] = {}
        flags = []
        for a in env.possible_agents:
            frame = env.frames.get(a) or env.truth_frame(a)
            idx, ok = view_visible(frame, ct)
            views[a] = {"index": idx, "ok": ok, "boxes": frame.pedestrians.box_xyxy_px}
            flags.append((idx, ok))
        truth["visible_ego"] = visible_mask(truth["index"], flags[:1])
        truth["visible_any"] = visible_mask(truth["index"], flags)
        truth["views"] = views  # type: ignore[assignment]
        return _Observed(truth, env.pose(EGO), env.visual_ranges())

    def _think_while_rendering(
        self, obs: dict[str, Any], infos: dict[str, Any], renderer: ThreadPoolExecutor | None
    ) -> HostStep:
        """``_think``, with the next step's camera frames rendered on ``renderer`` (a thread)
        meanwhile: they depend on world time only, not on the actions (``env.prefetch_frames``),
        the renderer's kernels release the GIL, and the detector's networks leave a core idle
        part of the time (an odd batch, the work between the calls). The host does not touch
        the env while it thinks; the frames are the same whichever thread renders them (each
        camera's noise is keyed by its vehicle and time)."""
        if renderer is None:
            return self._think(obs, infos)
        rendering = renderer.submit(self._render_ahead)
        try:
            thought = self._think(obs, infos)
        except BaseException:
            wait([rendering])  # the host's error is the one to raise, the env left idle
            raise
        rendering.result()
        return thought

    def _render_ahead(self) -> None:
        """``env.prefetch_frames``, its time counted in the env phase (on the render thread,
        so the phases can add up to more than the wall time)."""
        c0 = time.perf_counter()
        self.env.prefetch_frames()
        self.timing["env"] += time.perf_counter() - c0

    def _think(self, obs: dict[str, Any], infos: dict[str, Any]) -> HostStep:
        """The host turns the observations into actions (detector batch, behaviours)."""
        thought = self.host.act(self.env, obs, infos)
        self.timing["detect"] += thought.detect_s
        self.timing["agents"] += thought.think_s
        return thought

    def _frames_to_record(self, thought: HostStep) -> dict[str, Any]:
        """The camera frames the recording shows at this step (none without a recorder)."""
        if self.recorder is None:
            return {}
        shown = {EGO, *thought.ego.selected}
        shown |= {a for a, d in thought.detections.items() if d}
        return {a: self.env.frame(a) for a in self.env.agents if a in shown}

    def _act(self, thought: HostStep) -> tuple[dict[str, Any], dict[str, Any], Any]:
        """Step the env with the actions; returns the next observations, infos and the radio
        log of the step."""
        c0 = time.perf_counter()
        obs, _rew, _term, _trunc, infos = self.env.step(thought.actions)
        self.timing["env"] += time.perf_counter() - c0
        log = self.env.last_log
        assert log is not None
        return obs, infos, log

    def _score_and_record(self, score: EpisodeScore, step: PlayedStep) -> None:
        """Score a played step, then stream it to the recording."""
        c0 = time.perf_counter()
        scored = score.score(step)
        c1 = time.perf_counter()
        self.timing["metrics"] += c1 - c0
        if self.recorder is not None:
            self._log_step(step, scored)
            self.timing["record"] += time.perf_counter() - c1

    # ---- recording -----------------------------------------------------------------------
    def _log_static(self) -> None:
        """The recording's invariants: the road, the cameras, the agents, the run's metadata."""
        env, scene = self.env, self.scene
        world = env.world
        assert world is not None
        road = world.road
        s = np.linspace(0.0, scene.road.length_m, 400)
        half = road.half_width_m
        lines = []
        for lat in (
            -half,
            half,
            *(road.lane_center_m(np.arange(scene.road.lanes)) - scene.road.lane_width_m / 2)[1:],
        ):
            x, y, _ = road.to_world(s, np.full_like(s, lat))
            lines.append(np.stack([x, y, np.zeros_like(x)], axis=1))
        self.recorder.log_static(
            road_polylines_m=lines,
            camera_width_px=scene.camera.width_px,
            camera_height_px=scene.camera.height_px,
            focal_px=scene.camera.focal_px,
            agents=list(env.possible_agents),
            scene_name=scene.name,
            seed=scene.seed,
            meta={
                "policy": scene.episode.policy,
                "fog_mor_m": scene.weather.fog_mor_m,
                "steps": scene.episode.steps,
                "share": scene.episode.share,
            },
        )

    def _log_step(self, step: PlayedStep, scored: StepScore) -> None:
        """Stream one played step to the recording."""
        k, frames, log = step.k, step.frames, step.log
        per_agent, ego_step = step.thought.detections, step.thought.ego
        fused_boxes, link_ok, row = scored.fused_boxes, scored.link_ok, scored.row
        env = self.env
        world = env.world
        assert world is not None
        t = k * self.scene.cp.dt_s
        veh = world.vehicles
        s = veh.s_at(t)
        x, y, h = world.road.to_world(s, veh.l_m)
        centers = np.stack([x, y, veh.height_m / 2], axis=1)
        sizes = np.stack([veh.length_m, veh.width_m, veh.height_m], axis=1)
        ps, pl = world.pedestrians.at(t)
        px, py, _ = world.road.to_world(ps, pl)
        cams = []
        participating = {EGO, *ego_step.selected}
        for a, frame in frames.items():
            d = per_agent.get(a) or []
            if a not in participating and not d:
                continue
            det = d[0] if d else None
            gt = frame.pedestrians
            ok = gt.visible_fraction >= 0.3
            cams.append(
                CameraRecord(
                    a,
                    frame.image,
                    frame.pose,
                    det.boxes_xyxy_px if det is not None else np.zeros((0, 4)),
                    det.scores if det is not None else np.zeros(0),
                    gt.box_xyxy_px[ok],
                    gt.index[ok],
                )
            )
        roles = vehicle_roles(env)
        sel = None
        if ego_step.selection is not None:
            res = ego_step.selection
            sel = {
                "solver": res.solver,
                "objective": float(res.objective),
                "selected": list(ego_step.selected),
                "volunteers": list(ego_step.candidates),
                "scores": {a: v for a, v in ego_step.scores.items() if math.isfinite(v)},
            }
        grants = None
        if ego_step.allocation is not None:
            grants = {
                n: (float(p), int(w))
                for n, w, p in zip(
                    ego_step.selected,
                    ego_step.allocation.rbs,
                    ego_step.allocation.power_dbm,
                    strict=True,
                )
            }
        msgs = tuple(
            MessageRecord(
                f.sender, f.receiver, f.kind, f.seq, f.packets, f.delivered, f.cause, f.lost_packets
            )
            for f in log.fates
        )
        self.recorder.log_step(
            StepRecord(
                step=k,
                t_s=t,
                vehicle_centers_m=centers,
                vehicle_sizes_m=sizes,
                vehicle_yaw_rad=h,
                vehicle_roles=tuple(roles),
                vehicle_agents={env.vehicle_of(a): a for a in env.possible_agents},
                pedestrian_feet_m=np.stack([px, py, np.zeros_like(px)], axis=1),
                pedestrian_heights_m=world.pedestrians.height_m,
                cameras=tuple(cams),
                fused_bev_xy_m=ego_step.fused.foot_xy_m,
                fused_scores=ego_step.fused.score,
                fused_ego_image_xyxy_px=fused_boxes,
                links={a: float(np.mean(v)) for a, v in link_ok.items()},
                messages=msgs,
                selection=sel,
                grants=grants,
                metrics={k2: float(v) for k2, v in row.items()},
            )
        )
