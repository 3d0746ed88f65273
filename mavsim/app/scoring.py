"""An episode's score: per-step metrics against the ego's ground truth, and the summary.

``EpisodeScore.score(step)`` takes one played step (what the agents thought, the env's radio
log, the truth before the env moved on) and returns its metric row; ``summary()`` the blocks
of the summary JSON (``ego_only``, ``cooperative``, ``helpers``, ``ego_plus``, radio and
visual-range figures, the selections).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.behaviour.base import agent_index
from agents.fusion import WorldDetections, from_message, fuse
from mavsim.env import EGO
from mavsim.env.roi import in_roi
from mavsim.metrics import DetectionTally, box_iou_matrix, match_bev, match_boxes
from mavsim.scene.schema import Scene
from mavsim.sensors.geometry import project_pedestrians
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
class PlayedStep:
    """One played step, as the score and the recording need it.

    Attributes:
        k: the step index.
        thought: the host's ``HostStep`` (actions, detections, the ego's report).
        truth: the ego's region-of-interest ground truth at step k.
        ego_pose: the ego's camera pose at step k.
        frames: agent -> camera frame of step k (only the ones the recording shows).
        log: the env's radio log of the step.
        ranges: (positions along the road in m, effective visual ranges in m) per vehicle.
    """

    k: int
    thought: Any
    truth: dict[str, np.ndarray]
    ego_pose: Any
    frames: dict[str, Any]
    log: Any
    ranges: tuple[np.ndarray, np.ndarray]


@dataclass
class StepScore:
    """What scoring one step produced: its metric row, the fused boxes in the ego's image and
    each helper's data delivery this step (for the recording)."""

    row: dict[str, float]
    fused_boxes: np.ndarray
    link_ok: dict[str, list[int]]


def _r(x: Any, nd: int = 4) -> Any:
    return None if x is None else round(float(x), nd)


class EpisodeScore:
    """Accumulates an episode's metrics step by step.

    Args:
        scene: the experiment (camera, CP step, fusion rule, region of interest).
        vehicle_of: agent name -> vehicle index in the world.
    """

    def __init__(self, scene: Scene, vehicle_of: Any) -> None:
        self.scene = scene
        self.vehicle_of = vehicle_of
        self.ego_t, self.coop_t = Tallies(), Tallies()
        self.helper_t: dict[str, Tallies] = {}
        self.pair_t: dict[str, Tallies] = {}
        self.selections: list[dict[str, Any]] = []
        self.lost: dict[str, int] = {}
        self.fates_total = self.fates_ok = 0
        self.data_bytes = 0
        self.energy_j = 0.0
        self.helpers_ever: set[str] = set()
        self.vr_ego: list[float] = []
        self.vr_coop: list[float] = []
        self.per_step: list[dict[str, float]] = []

    # ---- one step ------------------------------------------------------------------------
    def score(self, step: PlayedStep) -> StepScore:
        """Score one played step; returns its row (also kept in ``per_step``)."""
        row, fused_boxes = self._detections(step)
        self._selection(step)
        self._helpers_alone(step)
        delivery = self._radio(step)
        link_ok = self._data_links(step)
        row.update(self._visual_range(step))
        row.update(delivery)
        row["helpers"] = float(len(step.thought.ego.selected))
        row["energy_j"] = self.energy_j
        self.per_step.append(row)
        return StepScore(row, fused_boxes, link_ok)

    def _detections(self, step: PlayedStep) -> tuple[dict[str, float], np.ndarray]:
        """The ego alone, the fused set, and the ego with each helper whose data arrived."""
        ego_step, truth, pose = step.thought.ego, step.truth, step.ego_pose
        ego_xy = (pose.x_m, pose.y_m)
        own = ego_step.own_world
        own_boxes = self.in_ego_image(own, pose)
        row = {
            f"ego_only/{m}": v
            for m, v in self.ego_t.add(own_boxes, own.foot_xy_m, own.score, truth, ego_xy).items()
        }
        fused = ego_step.fused
        fused_boxes = self.in_ego_image(fused, pose)
        coop = self.coop_t.add(fused_boxes, fused.foot_xy_m, fused.score, truth, ego_xy)
        row.update({f"cooperative/{m}": v for m, v in coop.items()})
        # the ego with each helper whose detections arrived (the paper's EGO+Hk rows)
        for h, wd in ego_step.received.items():
            pair = fuse([own, wd], self.scene.episode.fusion, ego_xy_m=np.array(ego_xy))
            self.pair_t.setdefault(h, Tallies()).add(
                self.in_ego_image(pair, pose), pair.foot_xy_m, pair.score, truth, ego_xy
            )
        return row, fused_boxes

    def _selection(self, step: PlayedStep) -> None:
        """Record the ego's selection and allocation when it made one this step."""
        ego_step = step.thought.ego
        if ego_step.selection is None and not ego_step.candidates:
            return
        res, alloc = ego_step.selection, ego_step.allocation
        self.selections.append(
            {
                "step": step.k,
                "volunteers": list(ego_step.candidates),
                "selected": list(ego_step.selected),
                "objective": None if res is None else _r(res.objective, 6),
                "status": None if res is None else res.status,
                "allocation": None
                if alloc is None
                else {
                    "rbs": [int(w) for w in alloc.rbs],
                    "power_dbm": [_r(p, 3) for p in alloc.power_dbm],
                    "throughput_bps": _r(alloc.throughput, 1),
                    "status": alloc.status,
                },
            }
        )

    def _helpers_alone(self, step: PlayedStep) -> None:
        """Each helper alone: what it sent this step, seen from the ego (shared frames: what
        the ego detected on the frame it received from that helper)."""
        ego_step, log, truth, pose = step.thought.ego, step.log, step.truth, step.ego_pose
        ego_xy = (pose.x_m, pose.y_m)
        if self.scene.episode.share == "frames":
            for h, wd in ego_step.received.items():
                self.helper_t.setdefault(h, Tallies()).add(
                    self.in_ego_image(wd, pose), wd.foot_xy_m, wd.score, truth, ego_xy
                )
            for a, sends in log.sent.items():
                if any(kind == "FrameChunk" for kind, _p, _w in sends):
                    self.helpers_ever.add(a)
        for h, msg in log.shared.items():
            self.helpers_ever.add(h)
            wd = from_message(msg, agent_index(h), cam=self.scene.camera)
            wd = wd.take(np.flatnonzero(in_roi(wd.foot_xy_m, pose, self.scene.episode.roi_ahead_m)))
            self.helper_t.setdefault(h, Tallies()).add(
                self.in_ego_image(wd, pose), wd.foot_xy_m, wd.score, truth, ego_xy
            )

    def _radio(self, step: PlayedStep) -> dict[str, float]:
        """Energy of the helpers' data, message fates and the bytes that reached the ego."""
        dt = self.scene.cp.dt_s
        for a, sends in step.log.sent.items():
            if a == EGO:
                continue
            for kind, p_dbm, _rbs in sends:
                if kind in DATA_KINDS:
                    self.energy_j += float(dbm_to_mw(p_dbm)) * 1e-3 * dt
        ok_step = tot_step = 0
        for f in step.log.fates:
            self.fates_total += 1
            tot_step += 1
            if f.delivered:
                self.fates_ok += 1
                ok_step += 1
                if f.kind in DATA_KINDS and f.receiver == EGO:
                    self.data_bytes += f.nbytes
            else:
                cause = f.cause or "unknown"
                self.lost[cause] = self.lost.get(cause, 0) + 1
        return {"message_delivery_ratio": ok_step / tot_step if tot_step else 1.0}

    @staticmethod
    def _data_links(step: PlayedStep) -> dict[str, list[int]]:
        """Helper -> the delivered flags of its data messages to the ego this step."""
        link_ok: dict[str, list[int]] = {}
        for f in step.log.fates:
            if f.kind in DATA_KINDS and f.receiver == EGO:
                link_ok.setdefault(f.sender, []).append(int(f.delivered))
        return link_ok

    def _visual_range(self, step: PlayedStep) -> dict[str, float]:
        """The ego's own visual range and the contiguous stretch ahead that the ego and the
        helpers whose data reached it this step cover together."""
        x_m, r_eff = step.ranges
        arrived = [self.vehicle_of(h) for h in step.thought.ego.received]
        v0 = self.vehicle_of(EGO)
        own_r = float(r_eff[v0])
        coop_r = contiguous_reach_m(x_m[arrived] - x_m[v0], r_eff[arrived], own_r)
        self.vr_ego.append(own_r)
        self.vr_coop.append(coop_r)
        return {"visual_range/ego_m": own_r, "visual_range/cooperative_m": coop_r}

    def in_ego_image(self, wd: WorldDetections, ego_pose: Any) -> np.ndarray:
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

    # ---- the summary ---------------------------------------------------------------------
    def summary(self, counts: dict[str, int], lost_agents: dict[str, int]) -> dict[str, Any]:
        """The summary JSON's blocks (no timing, so equal seeds give equal summaries)."""
        scene = self.scene
        dt = scene.cp.dt_s
        played = len(self.per_step)  # scene.episode.steps, unless a signal cut the episode
        duration_s = played * dt
        received = counts.get("packets_received", 0)
        vr_ego, vr_coop = self.vr_ego, self.vr_coop
        return {
            "scene": scene.name,
            "seed": scene.seed,
            "policy": scene.episode.policy,
            "share": scene.episode.share,
            "fusion": scene.episode.fusion,
            "fog_mor_m": scene.weather.fog_mor_m,
            "steps": played,
            "dt_s": dt,
            "roi_ahead_m": list(scene.episode.roi_ahead_m),
            "ego_only": self.ego_t.summary(),
            "cooperative": self.coop_t.summary(),
            "helpers": {h: t.summary() for h, t in _by_agent(self.helper_t)},
            "ego_plus": {h: t.summary() for h, t in _by_agent(self.pair_t)},
            "visual_range_m": {
                "ego": _r(np.mean(vr_ego), 2) if vr_ego else None,
                "cooperative": _r(np.mean(vr_coop), 2) if vr_coop else None,
                "extension": _r(np.mean(np.subtract(vr_coop, vr_ego)), 2) if vr_ego else None,
            },
            "packet_delivery_ratio": _r(counts.get("packets_delivered", 0) / received)
            if received
            else None,
            "message_delivery_ratio": _r(self.fates_ok / self.fates_total)
            if self.fates_total
            else None,
            "throughput_bps": _r(self.data_bytes * 8 / duration_s, 1),
            "energy_j": _r(self.energy_j, 6),
            "lost_messages_by_cause": dict(sorted(self.lost.items())),
            "packets": {k: int(v) for k, v in sorted(counts.items())},
            "selections": self.selections,
            "helpers_used": sorted(self.helpers_ever, key=agent_key),
            "lost_agents": dict(sorted(lost_agents.items(), key=lambda kv: agent_key(kv[0]))),
        }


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


def agent_key(name: str) -> tuple[int, str]:
    """Sort key: the ego first, then vehicle_1, vehicle_2, ... by number."""
    return (0, "") if name == EGO else (int(name.rsplit("_", 1)[1]), name)


def _by_agent(tallies: dict[str, Tallies]) -> list[tuple[str, Tallies]]:
    return [(h, tallies[h]) for h in sorted(tallies, key=agent_key)]
