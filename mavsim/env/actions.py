"""The agents' actions of one step as messages on the radio (``Outbox``), and the step's log.

The ego's ``request`` becomes a RequestForHelp to every helper; its ``decide`` a Selection and
one Grant per chosen helper (made physical by ``sanitize_grants``). A helper's ``volunteer``
answers a pending request with a Volunteer (with a thumbnail of its frame); its ``share`` sends
Detections or its frame as JPEG stripes, only while it holds a valid grant.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from mavsim.env import spaces as sp
from mavsim.env.names import EGO
from mavsim.env.radio import MessageFate, Radio
from mavsim.env.state import GrantState
from mavsim.scene.schema import Scene
from mavsim.sensors.renderer import Frame
from mavsim.world import World
from mavsim.world.world import CameraPose
from transport.cv2x.link import LinkModel
from transport.cv2x.transport_block import transport_block_bytes
from transport.frames import frame_to_chunks
from transport.messages import (
    CameraState,
    ChannelState,
    Detections,
    Grant,
    ImageBox,
    Message,
    RequestForHelp,
    Selection,
    Volunteer,
    WorldObject,
)

THUMBNAIL_PX = (80, 48)
FRAME_CHUNK_OVERHEAD_BYTES = 160
MIN_STRIPE_BYTES = 4096
LABEL = "pedestrian"


@dataclass
class StepLog:
    """What happened on the radio at one step (for the runner, recorder and tests)."""

    step: int
    fates: list[MessageFate] = field(default_factory=list)
    sent: dict[str, list[tuple[str, float, int, int]]] = field(default_factory=dict)
    """agent -> [(kind, tx_power_dbm, resource_blocks, packets)] of the messages it sent."""
    shared: dict[str, Detections] = field(default_factory=dict)
    """helper -> the Detections message it sent (delivered or not)."""
    refused: dict[str, str] = field(default_factory=dict)
    """helper -> why its share action was not carried out (no grant)."""
    grants_clipped: bool = False
    cp_share: float = 0.0
    """The CP agents' share of the channel (RBs x subframes) in the previous step, the
    scheduled load the link model's collision term used for this step's packets."""


class Outbox:
    """Turns one episode's actions into messages on its radio.

    Args:
        scene: the experiment (radio and CP settings).
        world: the episode's world.
        radio: the agents' sidelinks.
        vehicle: agent -> its vehicle index in the world.
        pathloss: the link model (a Volunteer reports the RSSI it implies).
        grants: helper -> its ``GrantState`` (the env's, updated as messages arrive).
        frame: agent -> its camera frame at the current step (rendered on demand).
        interval_steps: the CP interval in steps (a grant lasts one interval).
        helpers: the ego's possible helpers, in the order of its action's rows.
    """

    def __init__(
        self,
        scene: Scene,
        world: World,
        radio: Radio,
        vehicle: dict[str, int],
        pathloss: LinkModel,
        grants: dict[str, GrantState],
        frame: Callable[[str], Frame],
        interval_steps: int,
        helpers: tuple[str, ...],
    ) -> None:
        self.scene = scene
        self.world = world
        self._radio = radio
        self._vehicle = vehicle
        self._pathloss = pathloss
        self._grants = grants
        self.frame = frame
        self.interval_steps = interval_steps
        self._helpers = helpers
        self._frame_ids = 0
        self._poses: dict[str, CameraPose] = {}
        self.step_count = 0
        self.t_s = 0.0

    def act(
        self,
        k: int,
        t_s: float,
        poses: dict[str, CameraPose],
        agents: list[str],
        actions: dict[str, Any],
        log: StepLog,
    ) -> None:
        """Send the messages of every live agent's action at step ``k`` (time ``t_s``, camera
        ``poses``), noting them in ``log``."""
        self.step_count, self.t_s, self._poses = k, t_s, poses
        for a in agents:
            act = actions.get(a)
            if act is None:
                continue
            if a == EGO:
                self._act_ego(k, act, log)
            else:
                self._act_helper(k, a, act, log)

    def _send(
        self,
        log: StepLog,
        agent: str,
        topic: str,
        build: Callable[[int], Message],
        receivers: tuple[str, ...],
        power_dbm: float,
        rbs: int,
    ) -> None:
        radio = self._radio
        msg = build(radio.next_seq(agent))
        pose = self._poses[agent]
        packets = radio.send(
            agent,
            topic,
            msg,
            step=self.step_count,
            position_m=(pose.x_m, pose.y_m),
            tx_power_dbm=power_dbm,
            resource_blocks=rbs,
            receivers=receivers,
        )
        log.sent.setdefault(agent, []).append((type(msg).__name__, power_dbm, rbs, packets))

    def _act_ego(self, k: int, act: dict[str, Any], log: StepLog) -> None:
        r, cp = self.scene.radio, self.scene.cp
        pose = self._poses[EGO]
        t = self.t_s
        helpers = self._helpers
        if int(act.get("request", 0)) == 1:
            self._send(
                log,
                EGO,
                "rfh",
                lambda seq: RequestForHelp(
                    EGO, seq, k, t, pose.x_m, pose.y_m, cp.select, cp.interval_s
                ),
                helpers,
                r.control_power_dbm,
                r.control_rbs,
            )
        if int(act.get("decide", 0)) != 1:
            return
        select = np.asarray(act["select"]).astype(bool).reshape(-1)[: len(helpers)]
        chosen = [i for i in np.flatnonzero(select)]
        rbs, power, clipped = sanitize_grants(
            np.asarray(act["rbs"], dtype=np.int64)[chosen],
            np.asarray(act["power_dbm"], dtype=np.float64)[chosen],
            r.total_rbs,
            r.total_power_mw,
            r.p_min_dbm,
            r.p_max_dbm,
        )
        log.grants_clipped = clipped
        names = tuple(helpers[i] for i in chosen)
        objective = float(np.asarray(act.get("objective", [0.0])).reshape(-1)[0])
        self._send(
            log,
            EGO,
            "selection",
            lambda seq: Selection(EGO, seq, k, t, names, objective),
            helpers,
            r.control_power_dbm,
            r.control_rbs,
        )
        until = k + self.interval_steps + self.scene.episode.volunteer_deadline_steps + 1
        for name, w, p in zip(names, rbs, power, strict=True):
            self._send(
                log,
                EGO,
                "grant",
                lambda seq, name=name, w=w, p=p: Grant(
                    EGO, seq, k, t, name, float(p), int(w), until
                ),
                (name,),
                r.control_power_dbm,
                r.control_rbs,
            )

    def _act_helper(self, k: int, a: str, act: dict[str, Any], log: StepLog) -> None:
        world = self.world
        r = self.scene.radio
        g = self._grants[a]
        pose = self._poses[a]
        t = self.t_s
        if (
            int(act.get("volunteer", 0)) == 1
            and g.request_step >= 0
            and g.answered_step < g.request_step
        ):
            g.answered_step = g.request_step
            v = self._vehicle[a]
            ego_pose = self._poses[EGO]
            d = math.hypot(pose.x_m - ego_pose.x_m, pose.y_m - ego_pose.y_m)
            rssi = r.control_power_dbm - float(self._pathloss.pathloss_db(np.array([d]))[0])
            thumb = thumbnail_jpeg(self.frame(a).image)
            vr = float(world.visual_range_m(np.array([t]))[0, v])
            self._send(
                log,
                a,
                "volunteer",
                lambda seq: Volunteer(
                    a,
                    seq,
                    k,
                    t,
                    pose.x_m,
                    pose.y_m,
                    pose.s_m,
                    pose.l_m,
                    float(world.vehicles.speed_mps[v]),
                    int(world.vehicles.lane[v]),
                    vr,
                    ChannelState(0.0, r.control_power_dbm, rssi),
                    thumb,
                ),
                (EGO,),
                r.control_power_dbm,
                r.control_rbs,
            )
        share = int(act.get("share", 0))
        if share == sp.SHARE_NOTHING:
            return
        if not g.valid(k):
            log.refused[a] = "no valid grant"
            return
        cam = CameraState(pose.x_m, pose.y_m, pose.z_m, pose.yaw_rad, pose.pitch_rad)
        if share == sp.SHARE_DETECTIONS:
            msg_objects, msg_boxes = self._message_rows(
                sp.boxes_from_action(act["boxes"], int(act["n_boxes"])),
                sp.objects_from_action(act["objects"], int(act["n_objects"])),
            )
            det_holder: list[Detections] = []

            def build(seq: int) -> Detections:
                det = Detections(a, seq, k, t, k, cam, msg_objects, msg_boxes)
                det_holder.append(det)
                return det

            self._send(log, a, "detections", build, (EGO,), g.power_dbm, g.rbs)
            log.shared[a] = det_holder[0]
        elif share == sp.SHARE_FRAME:
            # a stripe fills one transport block when the grant allows (a lost packet then masks
            # one stripe); with few blocks a stripe spans several packets
            budget = max(
                MIN_STRIPE_BYTES, transport_block_bytes(g.rbs) - FRAME_CHUNK_OVERHEAD_BYTES
            )
            chunks = frame_to_chunks(
                self.frame(a).image,
                sender=a,
                seq=0,
                step=k,
                time_s=t,
                frame_id=self._frame_ids,
                max_jpeg_bytes=budget,
                quality=r.jpeg_quality,
                camera=cam,
            )
            self._frame_ids += 1
            for c in chunks:
                self._send(
                    log,
                    a,
                    "frame",
                    lambda seq, c=c: type(c)(**{**_fields(c), "seq": seq}),
                    (EGO,),
                    g.power_dbm,
                    g.rbs,
                )

    @staticmethod
    def _message_rows(
        boxes: np.ndarray, objects: np.ndarray
    ) -> tuple[tuple[WorldObject, ...], tuple[ImageBox, ...]]:
        """A helper's shared rows as the message's world objects and image boxes."""
        objs = tuple(
            WorldObject(LABEL, float(o[0]), float(o[1]), float(o[2]), float(o[3]), float(o[4]))
            for o in objects
        )
        imgs = tuple(
            ImageBox(LABEL, float(b[0]), float(b[1]), float(b[2]), float(b[3]), float(b[4]))
            for b in boxes
        )
        return objs, imgs


def _fields(obj: Any) -> dict[str, Any]:
    return {name: getattr(obj, name) for name in obj.__slots__}


def sanitize_grants(
    rbs: np.ndarray,
    power_dbm: np.ndarray,
    total_rbs: int,
    total_power_mw: float,
    p_min_dbm: float,
    p_max_dbm: float,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Make grants physical: powers within bounds and their sum within P_T (scaled in mW),
    blocks non-negative and their sum within w_T (scaled down, largest remainder).
    Returns (rbs, power_dbm, clipped)."""
    from transport.units import dbm_to_mw, mw_to_dbm

    rbs = np.maximum(np.asarray(rbs, dtype=np.int64), 0)
    p = np.clip(np.nan_to_num(np.asarray(power_dbm, float), nan=p_min_dbm), p_min_dbm, p_max_dbm)
    clipped = bool(np.any(p != np.asarray(power_dbm, float)))
    total = int(rbs.sum())
    if total > total_rbs:
        share = rbs * (total_rbs / total)
        base = np.floor(share).astype(np.int64)
        rest = total_rbs - int(base.sum())
        order = np.argsort(-(share - base), kind="stable")[:rest]
        base[order] += 1
        rbs, clipped = base, True
    p_mw = dbm_to_mw(p)
    if p_mw.sum() > total_power_mw * (1 + 1e-9):
        p_mw = p_mw * (total_power_mw / p_mw.sum())
        p = np.clip(mw_to_dbm(p_mw), p_min_dbm, p_max_dbm)
        clipped = True
    return rbs, p, clipped


def thumbnail_jpeg(image: np.ndarray, quality: int = 60) -> bytes:
    """A small JPEG of a frame (the Volunteer's thumbnail)."""
    small = cv2.resize(image, THUMBNAIL_PX, interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    return buf.tobytes() if ok else b""
