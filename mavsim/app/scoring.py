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
from mavsim.metrics import DetectionTally, box_iou_matrix, match_boxes
from mavsim.metrics_bev import BevMatches, BevTruth, match_bev_rules
from mavsim.scene.schema import Scene
from mavsim.sensors.geometry import project_pedestrians
from transport.units import dbm_to_mw

DATA_KINDS = ("Detections", "FrameChunk")
SUBFRAME_S = 1e-3  # one transport block per subframe
SCORE_THRESHOLD = 0.0  # the detector's own threshold already applies
VISIBLE_MIN_FRACTION = 0.3
"""A view sees a pedestrian when this fraction of its figure is unoccluded and in the image (the
detector's evaluation rule, agents/perception/data.py) ..."""
DEPTH_GATE_PX = 1.0
"""The scoring gate along the ego's line of sight: this many pixels of box-bottom error in
depth, ``DEPTH_GATE_PX * r^2 / (f * camera height)`` (the fusion's clustering rule)."""
BEV_IOU_THRESHOLDS = (0.5, 0.7)
"""Footprint-box IoU thresholds of the OpenCOOD-style BEV AP (``ap_bev_iou50``, ``_iou70``)."""


def view_visible(frame: Any, contrast_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(pedestrian indices, visible flags) of one camera frame: visible fraction >=
    ``VISIBLE_MIN_FRACTION`` and fog transmission >= the scene's contrast threshold (the
    meteorological optical range's own definition: beyond it the figure's contrast is under
    the threshold)."""
    gt = frame.pedestrians
    ok = (gt.visible_fraction >= VISIBLE_MIN_FRACTION) & (gt.transmission >= contrast_threshold)
    return np.asarray(gt.index, np.int64), ok


def visible_mask(index: np.ndarray, views: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """(p,) bool: pedestrian ``index[j]`` is visible in at least one of ``views``."""
    seen = [idx[ok] for idx, ok in views]
    pool = np.concatenate(seen) if seen else np.zeros(0, np.int64)
    return np.isin(np.asarray(index, np.int64), pool)


@dataclass
class Tallies:
    """One detection source's tallies, all in bird's-eye view unless named ``image``.

    Primary (``precision``, ``recall``, ``f1``, ``ap``): greedy matching within the
    range-dependent gate (``mavsim.metrics.match_bev``) against the *cooperative truth* (ROI
    pedestrians some participating camera sees); the other ROI pedestrians are ignore regions.
    ``ap_bev_iou50`` / ``ap_bev_iou70``: the same truth, OpenCOOD's footprint-box IoU rule.
    ``all_pedestrians``: the gate rule against every ROI pedestrian, seen or not (no ignores).
    ``image`` (the ego alone): its own image, IoU >= 0.5, truth the pedestrians it sees, the
    rest of the ROI's figures in its image ignore regions.
    """

    bev: DetectionTally = field(default_factory=DetectionTally)
    bev_iou: dict[float, DetectionTally] = field(
        default_factory=lambda: {t: DetectionTally() for t in BEV_IOU_THRESHOLDS}
    )
    all_peds: DetectionTally = field(default_factory=DetectionTally)
    image: DetectionTally | None = None
    steps: int = 0

    def add(
        self,
        matches: BevMatches,
        truth: BevTruth,
        scores: np.ndarray,
        image: tuple[np.ndarray, dict[str, Any]] | None = None,
    ) -> dict[str, float]:
        """Add one step's ground-plane detections, matched against the step's ``truth`` by
        ``match_bev_rules`` (and, for the ego alone, ``image``: its image boxes and the truth
        dict); returns the step's primary precision / recall / F1."""
        n_gt = truth.n_seen
        m = matches.primary
        self.bev.add(m, n_gt, scores)
        for t, tally in self.bev_iou.items():
            tally.add(matches.by_iou[t], n_gt, scores)
        self.all_peds.add(matches.all, len(truth), scores)
        if image is not None:
            self._add_image(image[0], scores, image[1])
        self.steps += 1
        kept = m.kept()
        tp = int(np.count_nonzero(m.tp))
        n_pred = int(kept.sum())
        return {
            "precision": tp / n_pred if n_pred else 1.0,
            "recall": tp / n_gt if n_gt else 1.0,
            "f1": 2 * tp / (n_pred + n_gt) if n_pred + n_gt else 1.0,
        }

    def _add_image(self, boxes: np.ndarray, scores: np.ndarray, truth: dict[str, Any]) -> None:
        if self.image is None:
            self.image = DetectionTally()
        ib = truth["image_box_xyxy_px"]
        in_image = np.isfinite(ib).all(axis=1)
        own = truth["visible_ego"] & in_image
        ok = np.isfinite(boxes).all(axis=1)
        m = match_boxes(boxes[ok], scores[ok], ib[own], ignore_boxes=ib[in_image & ~own])
        self.image.add(m, int(own.sum()), scores[ok])

    def summary(self) -> dict[str, Any]:
        main = self.bev.summary(SCORE_THRESHOLD)
        out: dict[str, Any] = {
            k: main[k] for k in ("precision", "recall", "f1", "ap", "tp", "fp", "fn", "n_gt")
        }
        out["ignored"] = main["ignored"]
        for t, tally in self.bev_iou.items():
            out[f"ap_bev_iou{round(t * 100)}"] = tally.summary(SCORE_THRESHOLD)["ap"]
        allp = self.all_peds.summary(SCORE_THRESHOLD)
        out["all_pedestrians"] = {
            k: allp[k] for k in ("precision", "recall", "f1", "ap", "tp", "fp", "fn", "n_gt")
        }
        if self.image is not None:
            img = self.image.summary(SCORE_THRESHOLD)
            out["image"] = {
                k: img[k]
                for k in ("precision", "recall", "f1", "ap", "mean_iou", "tp", "fp", "fn", "n_gt")
            }
        out["steps"] = self.steps
        return out


@dataclass
class IouS:
    """The paper's IoU_s for the ego with one helper: per pedestrian that either camera sees,
    the better of IoU_e (the ego's best detection in its own image against its own truth box)
    and IoU_h (the same in the helper's image), 0 when neither overlaps; averaged."""

    total: float = 0.0
    n: int = 0

    def add(self, ego_view: dict[str, np.ndarray], helper_view: dict[str, np.ndarray]) -> None:
        ids = np.union1d(ego_view["index"][ego_view["ok"]], helper_view["index"][helper_view["ok"]])
        if ids.size == 0:
            return
        best = np.maximum(_view_iou(ego_view, ids), _view_iou(helper_view, ids))
        self.total += float(best.sum())
        self.n += int(ids.size)

    def value(self) -> float | None:
        return self.total / self.n if self.n else None


def _view_iou(view: dict[str, np.ndarray], ids: np.ndarray) -> np.ndarray:
    """Per pedestrian id: the best IoU of the view's detections with its truth box in that view
    (0 where the view does not see it or nothing overlaps)."""
    out = np.zeros(ids.size)
    det = view["det_boxes"]
    if len(det) == 0:
        return out
    pos = {int(p): i for i, p in enumerate(view["index"])}
    rows = [
        (j, pos[int(p)]) for j, p in enumerate(ids) if int(p) in pos and view["ok"][pos[int(p)]]
    ]
    if rows:
        js, ii = (np.array(x) for x in zip(*rows, strict=True))
        out[js] = box_iou_matrix(det, view["boxes"][ii]).max(axis=0)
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
        cam = scene.camera
        self.depth_gate_per_m2 = DEPTH_GATE_PX / (cam.focal_px * cam.mount_height_m)
        self.ego_t, self.coop_t = self._tally(), self._tally()
        self.helper_t: dict[str, Tallies] = {}
        self.pair_t: dict[str, Tallies] = {}
        self.pair_ego_t: dict[str, Tallies] = {}
        self.iou_s: dict[str, IouS] = {}
        self.truth_n = {"roi": 0, "cooperative": 0, "ego": 0}
        self.selections: list[dict[str, Any]] = []
        self.lost: dict[str, int] = {}
        self.fates_total = self.fates_ok = 0
        self.data_bytes = 0
        self.energy_j = 0.0
        self.granted_steps = self.granted_steps_ok = 0
        self.granted_messages = self.granted_messages_ok = 0
        self.helpers_ever: set[str] = set()
        self.vr_ego: list[float] = []
        self.vr_coop: list[float] = []
        self.per_step: list[dict[str, float]] = []

    def _tally(self) -> Tallies:
        return Tallies()

    def _bev_truth(self, step: PlayedStep) -> BevTruth:
        """The step's cooperative truth, prepared once for every source's matches."""
        truth, pose = step.truth, step.ego_pose
        return BevTruth.prepare(
            truth["feet_xy_m"],
            truth["visible_any"],
            (pose.x_m, pose.y_m),
            depth_gate_per_m2=self.depth_gate_per_m2,
        )

    @staticmethod
    def _match(xy: np.ndarray, scores: np.ndarray, bt: BevTruth) -> BevMatches:
        return match_bev_rules(xy, scores, bt, BEV_IOU_THRESHOLDS)

    def _add(self, tallies: Tallies, xy: np.ndarray, scores: np.ndarray, bt: BevTruth) -> None:
        tallies.add(self._match(xy, scores, bt), bt, scores)

    # ---- one step ------------------------------------------------------------------------
    def score(self, step: PlayedStep) -> StepScore:
        """Score one played step; returns its row (also kept in ``per_step``)."""
        bt = self._bev_truth(step)
        row, fused_boxes = self._detections(step, bt)
        self._selection(step)
        self._helpers_alone(step, bt)
        delivery = self._radio(step)
        link_ok = self._data_links(step)
        row.update(self._visual_range(step))
        row.update(delivery)
        row["helpers"] = float(len(step.thought.ego.selected))
        row["energy_j"] = self.energy_j
        self.per_step.append(row)
        return StepScore(row, fused_boxes, link_ok)

    def _detections(self, step: PlayedStep, bt: BevTruth) -> tuple[dict[str, float], np.ndarray]:
        """The ego alone, the fused set, and the ego with each helper whose data arrived (the
        ego alone also on exactly those steps, so Table 1's pairs share their steps)."""
        ego_step, truth, pose = step.thought.ego, step.truth, step.ego_pose
        ego_xy = (pose.x_m, pose.y_m)
        own = ego_step.own_world
        self.truth_n["roi"] += len(truth["feet_xy_m"])
        self.truth_n["cooperative"] += int(np.count_nonzero(truth["visible_any"]))
        self.truth_n["ego"] += int(np.count_nonzero(truth["visible_ego"]))
        own_boxes = own.box_xyxy_px if own.box_xyxy_px is not None else np.zeros((len(own), 4))
        own_m = self._match(own.foot_xy_m, own.score, bt)
        ego_row = self.ego_t.add(own_m, bt, own.score, image=(own_boxes, truth))
        row = {f"ego_only/{m}": v for m, v in ego_row.items()}
        fused = ego_step.fused
        fused_boxes = self.in_ego_image(fused, pose)
        coop = self.coop_t.add(self._match(fused.foot_xy_m, fused.score, bt), bt, fused.score)
        row.update({f"cooperative/{m}": v for m, v in coop.items()})
        # the ego with each helper whose detections arrived (the paper's EGO+Hk rows)
        for h, wd in ego_step.received.items():
            pair = fuse([own, wd], self.scene.episode.fusion, ego_xy_m=np.array(ego_xy))
            self._add(self.pair_t.setdefault(h, self._tally()), pair.foot_xy_m, pair.score, bt)
            self.pair_ego_t.setdefault(h, self._tally()).add(own_m, bt, own.score)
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

    def _helpers_alone(self, step: PlayedStep, bt: BevTruth) -> None:
        """Each helper alone: what it sent this step, seen from the ego (shared frames: what
        the ego detected on the frame it received from that helper)."""
        ego_step, log, truth, pose = step.thought.ego, step.log, step.truth, step.ego_pose
        if self.scene.episode.share == "frames":
            for h, wd in ego_step.received.items():
                self._add(self.helper_t.setdefault(h, self._tally()), wd.foot_xy_m, wd.score, bt)
            for a, sends in log.sent.items():
                if any(kind == "FrameChunk" for kind, _p, _w, _n in sends):
                    self.helpers_ever.add(a)
        delivered = {
            f.sender
            for f in log.fates
            if f.kind == "Detections" and f.receiver == EGO and f.delivered
        }
        views = truth.get("views", {})
        own = ego_step.own
        for h, msg in log.shared.items():
            self.helpers_ever.add(h)
            wd = from_message(msg, agent_index(h), cam=self.scene.camera)
            if h in delivered and EGO in views and h in views:
                # IoU_s: each camera in its own image, this step's frames
                ego_view = dict(views[EGO], det_boxes=_boxes_of(own))
                hb = wd.box_xyxy_px if wd.box_xyxy_px is not None else np.zeros((0, 4))
                hb = hb[np.isfinite(hb).all(axis=1)]
                self.iou_s.setdefault(h, IouS()).add(ego_view, dict(views[h], det_boxes=hb))
            wd = wd.take(np.flatnonzero(in_roi(wd.foot_xy_m, pose, self.scene.episode.roi_ahead_m)))
            self._add(self.helper_t.setdefault(h, self._tally()), wd.foot_xy_m, wd.score, bt)

    def _radio(self, step: PlayedStep) -> dict[str, float]:
        """Energy of the helpers' data (P times the subframes its packets used), message fates,
        the bytes that reached the ego and the delivery of the granted data."""
        for a, sends in step.log.sent.items():
            if a == EGO:
                continue
            for kind, p_dbm, _rbs, packets in sends:
                if kind in DATA_KINDS:
                    self.energy_j += float(dbm_to_mw(p_dbm)) * 1e-3 * packets * SUBFRAME_S
        self._granted(step)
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

    def _granted(self, step: PlayedStep) -> None:
        """Granted helper-steps (a helper sent data under its grant) and whether every data
        message of that step reached the ego whole; the same per message."""
        whole: dict[str, bool] = {}
        for f in step.log.fates:
            if f.kind in DATA_KINDS and f.receiver == EGO:
                whole[f.sender] = whole.get(f.sender, True) and f.delivered
                self.granted_messages += 1
                self.granted_messages_ok += int(f.delivered)
        self.granted_steps += len(whole)
        self.granted_steps_ok += sum(whole.values())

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
    def _pair_summary(self, h: str, t: Tallies) -> dict[str, Any]:
        """EGO+Hk: the pair's tallies, the ego alone on the same steps, the gain, IoU_s."""
        out = t.summary()
        ego = self.pair_ego_t[h].summary()
        out["ego_same_steps"] = {k: ego[k] for k in ("precision", "recall", "f1", "ap", "steps")}
        out["f1_gain"] = None if out["f1"] is None or ego["f1"] is None else out["f1"] - ego["f1"]
        iou_s = self.iou_s.get(h)
        out["iou_s"] = None if iou_s is None else iou_s.value()
        return out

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
            "ego_plus": {h: self._pair_summary(h, t) for h, t in _by_agent(self.pair_t)},
            "truth": {
                "rule": "visible fraction >= 0.3 and fog transmission >= the contrast threshold",
                **self.truth_n,
            },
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
            # None when no step was played (a signal before step 0)
            "throughput_bps": _r(self.data_bytes * 8 / duration_s, 1) if duration_s else None,
            "energy_j": _r(self.energy_j, 6),
            "granted_delivery": {
                "helper_steps": self.granted_steps,
                "helper_steps_whole": self.granted_steps_ok,
                "ratio": _r(self.granted_steps_ok / self.granted_steps)
                if self.granted_steps
                else None,
                "messages": self.granted_messages,
                "messages_whole": self.granted_messages_ok,
                "message_ratio": _r(self.granted_messages_ok / self.granted_messages)
                if self.granted_messages
                else None,
            },
            "lost_messages_by_cause": dict(sorted(self.lost.items())),
            "packets": {k: int(v) for k, v in sorted(counts.items())},
            "selections": self.selections,
            "helpers_used": sorted(self.helpers_ever, key=agent_key),
            "lost_agents": dict(sorted(lost_agents.items(), key=lambda kv: agent_key(kv[0]))),
        }


def _boxes_of(det: Any) -> np.ndarray:
    """The ego's own detector boxes in its image ((0, 4) without any)."""
    if det is None or len(det.boxes_xyxy_px) == 0:
        return np.zeros((0, 4))
    return np.asarray(det.boxes_xyxy_px, np.float64).reshape(-1, 4)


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
