"""One cooperative-perception episode: env + agent behaviours + detector + metrics + recording.

This is the composition root that wires the three packages: the env (``mavsim.env``), the
behaviours and detector named by import path in the scene (``episode.agents``), the metrics
(``mavsim.metrics``) and the recorder (``mavsim.recorder``). ``run_episode`` is what
``mavsim run`` and ``mavsim bench episode`` call.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.behaviour.base import agent_index
from agents.fusion import WorldDetections, from_message, fuse
from mavsim.env import EGO, CooperativePerceptionEnv, vehicle_roles
from mavsim.env.roi import in_roi
from mavsim.hosts import AgentHost, LocalAgents, load_class, make_behaviours
from mavsim.metrics import DetectionTally, box_iou_matrix, match_bev, match_boxes
from mavsim.recorder.records import CameraRecord, MessageRecord, StepRecord
from mavsim.scene.schema import Scene
from mavsim.sensors.geometry import project_pedestrians
from transport.bus.base import Bus
from transport.units import dbm_to_mw

DATA_KINDS = ("Detections", "FrameChunk")
SCORE_THRESHOLD = 0.0  # the detector's own threshold already applies


@dataclass
class Tallies:
    """Image-plane (the ego's image) and bird's-eye-view tallies for one detection source."""

    image: DetectionTally = field(default_factory=DetectionTally)
    bev: DetectionTally = field(default_factory=DetectionTally)
    steps: int = 0
    best_iou_sum: float = 0.0
    best_iou_n: int = 0

    def add(
        self,
        boxes: np.ndarray,
        xy: np.ndarray,
        scores: np.ndarray,
        truth: dict[str, np.ndarray],
        ego_xy: tuple[float, float],
    ) -> dict[str, float]:
        """Add one step (``boxes`` in the ego's image, NaN rows outside it; ``xy`` on the
        ground); returns its image-plane precision / recall / F1."""
        in_image = np.isfinite(truth["image_box_xyxy_px"]).all(axis=1)
        gt_boxes = truth["image_box_xyxy_px"][in_image]
        visible = np.isfinite(boxes).all(axis=1)  # detections that land in the ego's image
        m = match_boxes(boxes[visible], scores[visible], gt_boxes)
        self.image.add(m, len(gt_boxes), scores[visible])
        mb = match_bev(xy, scores, truth["feet_xy_m"], origin_xy_m=ego_xy)
        self.bev.add(mb, len(truth["feet_xy_m"]), scores)
        # the paper's IoU column: per pedestrian the best overlap of any prediction (no
        # threshold; 0 when nothing overlaps), IoU_s = max(IoU_e, IoU_h) for ego + helper
        if len(gt_boxes):
            if visible.any():
                self.best_iou_sum += float(
                    box_iou_matrix(boxes[visible], gt_boxes).max(axis=0).sum()
                )
            self.best_iou_n += len(gt_boxes)
        self.steps += 1
        tp = int(np.count_nonzero(m.tp))
        n_pred, n_gt = int(visible.sum()), len(gt_boxes)
        return {
            "precision": tp / n_pred if n_pred else 1.0,
            "recall": tp / n_gt if n_gt else 1.0,
            "f1": 2 * tp / (n_pred + n_gt) if n_pred + n_gt else 1.0,
        }

    def summary(self) -> dict[str, Any]:
        img = self.image.summary(SCORE_THRESHOLD)
        out = {k: img[k] for k in ("precision", "recall", "f1", "ap", "mean_iou")}
        out.update({k: img[k] for k in ("tp", "fp", "fn", "n_gt")})
        bev = self.bev.summary(SCORE_THRESHOLD)
        out["bev"] = {k: bev[k] for k in ("precision", "recall", "f1", "ap", "mean_iou")}
        out["mean_best_iou"] = self.best_iou_sum / self.best_iou_n if self.best_iou_n else None
        out["steps"] = self.steps
        return out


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


def _r(x: Any, nd: int = 4) -> Any:
    return None if x is None else round(float(x), nd)


class Episode:
    """Everything one episode needs, built from a scene.

    Args:
        scene: the experiment (its seed, policy, steps, transport...).
        recorder: a ``mavsim.recorder.Recorder`` or None.
        bus_factory: the env's bus (default from ``scene.episode.transport``).
        detector: a ready detector (default: the scene's class, built once).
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

    def run(
        self,
        progress: Callable[[int], None] | None = None,
        observer: Callable[[int, CooperativePerceptionEnv, dict[str, Any], Any], None]
        | None = None,
    ) -> EpisodeResult:
        """Run the episode. ``progress(k)`` is called after each step; ``observer(k, env,
        actions, ego_step)`` right after ``env.step`` (``env.last_log`` holds the step's radio
        log) for tests and tools. The summary holds no timing, so equal seeds give equal
        summaries; timing is in ``EpisodeResult.wall_s``."""
        scene, env = self.scene, self.env
        t0 = time.perf_counter()
        obs, infos = env.reset(seed=scene.seed)
        self.host.reset()
        if self.recorder is not None:
            self._log_static()
        ego_t, coop_t = Tallies(), Tallies()
        helper_t: dict[str, Tallies] = {}
        pair_t: dict[str, Tallies] = {}
        selections: list[dict[str, Any]] = []
        lost: dict[str, int] = {}
        fates_total = fates_ok = 0
        data_bytes = 0
        energy_j = 0.0
        per_step: list[dict[str, float]] = []
        cam = scene.camera
        dt = scene.cp.dt_s
        helpers_ever: set[str] = set()
        roi = scene.episode.roi_ahead_m
        timing = dict.fromkeys(("detect", "agents", "env", "metrics", "record"), 0.0)
        vr_ego: list[float] = []
        vr_coop: list[float] = []
        images = 0
        pending: tuple[Any, ...] | None = None
        dispatch = getattr(self.host, "dispatch", None)

        def finish(item: tuple[Any, ...]) -> None:
            """Metrics and recording of a played step (run while the next one is thought)."""
            nonlocal fates_total, fates_ok, data_bytes, energy_j
            k, thought, truth, ego_pose, frames, log, ranges = item
            c3 = time.perf_counter()
            per_agent, ego_step = thought.detections, thought.ego
            ego_xy = (ego_pose.x_m, ego_pose.y_m)
            # ego alone: its own detections in its region of interest, boxes as they are
            own = ego_step.own_world
            row = {
                f"ego_only/{m}": v
                for m, v in ego_t.add(
                    self._in_ego_image(own, ego_pose), own.foot_xy_m, own.score, truth, ego_xy
                ).items()
            }
            fused = ego_step.fused
            fused_boxes = self._in_ego_image(fused, ego_pose)
            row.update(
                {
                    f"cooperative/{m}": v
                    for m, v in coop_t.add(
                        fused_boxes, fused.foot_xy_m, fused.score, truth, ego_xy
                    ).items()
                }
            )
            # the ego with each helper whose detections arrived (the paper's EGO+Hk rows)
            for h, wd in ego_step.received.items():
                pair = fuse([own, wd], scene.episode.fusion, ego_xy_m=np.array(ego_xy))
                pair_t.setdefault(h, Tallies()).add(
                    self._in_ego_image(pair, ego_pose), pair.foot_xy_m, pair.score, truth, ego_xy
                )
            if ego_step.selection is not None or ego_step.candidates:
                res = ego_step.selection
                selections.append(
                    {
                        "step": k,
                        "volunteers": list(ego_step.candidates),
                        "selected": list(ego_step.selected),
                        "objective": None if res is None else _r(res.objective, 6),
                        "status": None if res is None else res.status,
                        "allocation": None
                        if ego_step.allocation is None
                        else {
                            "rbs": [int(w) for w in ego_step.allocation.rbs],
                            "power_dbm": [_r(p, 3) for p in ego_step.allocation.power_dbm],
                            "throughput_bps": _r(ego_step.allocation.throughput, 1),
                            "status": ego_step.allocation.status,
                        },
                    }
                )
            # each helper alone: what it sent this step, seen from the ego (shared frames: what
            # the ego detected on the frame it received from that helper)
            if scene.episode.share == "frames":
                for h, wd in ego_step.received.items():
                    helper_t.setdefault(h, Tallies()).add(
                        self._in_ego_image(wd, ego_pose), wd.foot_xy_m, wd.score, truth, ego_xy
                    )
                for a, sends in log.sent.items():
                    if any(kind == "FrameChunk" for kind, _p, _w in sends):
                        helpers_ever.add(a)
            for h, msg in log.shared.items():
                helpers_ever.add(h)
                wd = from_message(msg, agent_index(h), cam=cam)
                wd = wd.take(np.flatnonzero(in_roi(wd.foot_xy_m, ego_pose, roi)))
                helper_t.setdefault(h, Tallies()).add(
                    self._in_ego_image(wd, ego_pose), wd.foot_xy_m, wd.score, truth, ego_xy
                )
            for a, sends in log.sent.items():
                if a == EGO:
                    continue
                for kind, p_dbm, _rbs in sends:
                    if kind in DATA_KINDS:
                        energy_j += float(dbm_to_mw(p_dbm)) * 1e-3 * dt
            ok_step = tot_step = 0
            link_ok: dict[str, list[int]] = {}
            for f in log.fates:
                fates_total += 1
                tot_step += 1
                if f.delivered:
                    fates_ok += 1
                    ok_step += 1
                    if f.kind in DATA_KINDS and f.receiver == EGO:
                        data_bytes += f.nbytes
                else:
                    lost[f.cause or "unknown"] = lost.get(f.cause or "unknown", 0) + 1
                if f.kind in DATA_KINDS and f.receiver == EGO:
                    link_ok.setdefault(f.sender, []).append(int(f.delivered))
            # visual range: the ego's own, and the contiguous stretch ahead that the ego and the
            # helpers whose data reached it this step cover together
            x_m, r_eff = ranges
            arrived = [env.vehicle_of(h) for h in ego_step.received]
            v0 = env.vehicle_of(EGO)
            own_r = float(r_eff[v0])
            coop_r = contiguous_reach_m(x_m[arrived] - x_m[v0], r_eff[arrived], own_r)
            vr_ego.append(own_r)
            vr_coop.append(coop_r)
            row["visual_range/ego_m"] = own_r
            row["visual_range/cooperative_m"] = coop_r
            row["message_delivery_ratio"] = ok_step / tot_step if tot_step else 1.0
            row["helpers"] = float(len(ego_step.selected))
            row["energy_j"] = energy_j
            per_step.append(row)
            c4 = time.perf_counter()
            timing["metrics"] += c4 - c3
            if self.recorder is not None:
                self._log_step(
                    k, frames, per_agent, truth, ego_step, fused_boxes, log, link_ok, row
                )
                timing["record"] += time.perf_counter() - c4

        for k in range(scene.episode.steps):
            # the state of step k that the metrics need, before the env moves on
            truth = env.roi_truth()
            ego_pose = env.pose(EGO)
            ranges = env.visual_ranges()
            if dispatch is not None:
                dispatch(env, obs, infos)  # the agents start thinking elsewhere...
            if pending is not None:
                finish(pending)  # ...while this process scores the previous step
                pending = None
            thought = self.host.act(env, obs, infos)
            frames = {}
            if self.recorder is not None:  # the cameras the recording shows at this step
                shown = {EGO, *thought.ego.selected}
                shown |= {a for a, d in thought.detections.items() if d}
                frames = {a: env.frame(a) for a in env.agents if a in shown}
            timing["detect"] += thought.detect_s
            timing["agents"] += thought.think_s
            images += thought.images
            c4 = time.perf_counter()
            obs, _rew, _term, _trunc, infos = env.step(thought.actions)
            timing["env"] += time.perf_counter() - c4
            log = env.last_log
            assert log is not None
            if observer is not None:
                observer(k, env, thought.actions, thought.ego)
            pending = (k, thought, truth, ego_pose, frames, log, ranges)
            if progress is not None:
                progress(k)
        if pending is not None:
            finish(pending)
        counts = env.radio_counts()
        env.close()
        wall = time.perf_counter() - t0
        duration_s = scene.episode.steps * dt
        received = counts.get("packets_received", 0)
        summary = {
            "scene": scene.name,
            "seed": scene.seed,
            "policy": scene.episode.policy,
            "share": scene.episode.share,
            "fusion": scene.episode.fusion,
            "fog_mor_m": scene.weather.fog_mor_m,
            "steps": scene.episode.steps,
            "dt_s": dt,
            "roi_ahead_m": list(scene.episode.roi_ahead_m),
            "ego_only": ego_t.summary(),
            "cooperative": coop_t.summary(),
            "helpers": {h: helper_t[h].summary() for h in sorted(helper_t, key=_agent_key)},
            "ego_plus": {h: pair_t[h].summary() for h in sorted(pair_t, key=_agent_key)},
            "visual_range_m": {
                "ego": _r(np.mean(vr_ego), 2) if vr_ego else None,
                "cooperative": _r(np.mean(vr_coop), 2) if vr_coop else None,
                "extension": _r(np.mean(np.subtract(vr_coop, vr_ego)), 2) if vr_ego else None,
            },
            "packet_delivery_ratio": _r(counts.get("packets_delivered", 0) / received)
            if received
            else None,
            "message_delivery_ratio": _r(fates_ok / fates_total) if fates_total else None,
            "throughput_bps": _r(data_bytes * 8 / duration_s, 1),
            "energy_j": _r(energy_j, 6),
            "lost_messages_by_cause": dict(sorted(lost.items())),
            "packets": {k: int(v) for k, v in sorted(counts.items())},
            "selections": selections,
            "helpers_used": sorted(helpers_ever, key=_agent_key),
            "lost_agents": dict(sorted(self.host.lost.items(), key=lambda kv: _agent_key(kv[0]))),
        }
        timing["images_detected"] = float(images)
        return EpisodeResult(summary, None, wall, per_step, timing)

    # ---- helpers -------------------------------------------------------------------------
    def _in_ego_image(self, wd: WorldDetections, ego_pose: Any) -> np.ndarray:
        """Detections as boxes in the ego's image (the ego's own keep their original boxes);
        NaN rows for those that fall outside it (evaluated in bird's-eye view only)."""
        if len(wd) == 0:
            return np.zeros((0, 4))
        boxes, valid = project_pedestrians(
            wd.foot_xy_m, wd.height_m, wd.width_m, ego_pose, self.scene.camera
        )
        boxes = np.where(valid[:, None], boxes, np.nan)
        if wd.box_xyxy_px is not None:
            own = (wd.source == 0) & np.isfinite(wd.box_xyxy_px).all(axis=1)
            boxes[own] = wd.box_xyxy_px[own]
        return boxes

    def _log_static(self) -> None:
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

    def _log_step(self, k, frames, per_agent, truth, ego_step, fused_boxes, log, link_ok, row):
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
            MessageRecord(f.sender, f.receiver, f.kind, f.seq, f.packets, f.delivered, f.cause)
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
                fused_ego_image_xyxy_px=fused_boxes[np.isfinite(fused_boxes).all(axis=1)],
                links={a: float(np.mean(v)) for a, v in link_ok.items()},
                messages=msgs,
                selection=sel,
                grants=grants,
                metrics={k2: float(v) for k2, v in row.items()},
            )
        )


def contiguous_reach_m(offsets_m: np.ndarray, ranges_m: np.ndarray, own_m: float) -> float:
    """How far ahead the ego sees, contiguously, with helpers ``offsets_m`` ahead of it that
    each see ``ranges_m`` further: the union of [0, own] and [offset_i, offset_i + range_i]
    grown from 0 while the intervals touch (a gap stops it), in m."""
    reach = float(own_m)
    order = np.argsort(offsets_m, kind="stable")
    for o, r in zip(np.asarray(offsets_m)[order], np.asarray(ranges_m)[order], strict=True):
        if o > reach:
            break
        reach = max(reach, float(o + r))
    return reach


def _agent_key(name: str) -> tuple[int, str]:
    return (0, "") if name == EGO else (int(name.rsplit("_", 1)[1]), name)
