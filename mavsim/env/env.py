"""``CooperativePerceptionEnv``: the PettingZoo ``ParallelEnv`` of one CP episode.

Agents are ``ego`` and its volunteers ``vehicle_1`` .. ``vehicle_N``; other traffic is part of
the world. One ``step`` is one dt: the agents' actions at step k become messages on the C-V2X
radio (positions and grants of step k), the radio settles (lockstep), time advances to k + 1,
and every agent observes its own camera frame and what it received. Rewards (documented in
docs/EPISODE.md): every agent gets the team reward, the F1 of the ego's fused detections on the
step against the pedestrians in the ego's region of interest (bird's-eye-view matching).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

import cv2
import numpy as np
from pettingzoo import ParallelEnv

from mavsim.env import spaces as sp
from mavsim.env.radio import MessageFate, Radio
from mavsim.env.roi import in_roi
from mavsim.metrics import match_bev
from mavsim.scene.schema import Scene
from mavsim.seeding import rng_for
from mavsim.sensors import Renderer
from mavsim.sensors.renderer import Frame
from mavsim.world import World
from mavsim.world.world import CameraPose
from transport.bus.base import Bus
from transport.bus.inprocess import InProcessBus
from transport.cv2x.link import FixedPdrLinkModel, LinkModel
from transport.cv2x.params import Cv2xParams
from transport.cv2x.transport_block import transport_block_bytes
from transport.frames import frame_to_chunks
from transport.lossy import LossyLink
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

EGO = "ego"
THUMBNAIL_PX = (80, 48)
FRAME_CHUNK_OVERHEAD_BYTES = 160
MIN_STRIPE_BYTES = 4096
LABEL = "pedestrian"


@dataclass
class GrantState:
    """A helper's radio state as its received messages left it."""

    request_step: int = -1
    answered_step: int = -1
    selected: bool = False
    power_dbm: float = 0.0
    rbs: int = 0
    until_step: int = -1

    def valid(self, step: int) -> bool:
        return self.selected and self.rbs > 0 and step <= self.until_step


@dataclass
class StepLog:
    """What happened on the radio at one step (for the runner, recorder and tests)."""

    step: int
    fates: list[MessageFate] = field(default_factory=list)
    sent: dict[str, list[tuple[str, float, int]]] = field(default_factory=dict)
    """agent -> [(kind, tx_power_dbm, resource_blocks)] of the messages it sent."""
    shared: dict[str, Detections] = field(default_factory=dict)
    """helper -> the Detections message it sent (delivered or not)."""
    refused: dict[str, str] = field(default_factory=dict)
    """helper -> why its share action was not carried out (no grant)."""
    grants_clipped: bool = False


class CooperativePerceptionEnv(ParallelEnv):
    """The ego, its volunteers, the world, their cameras and the C-V2X radio.

    Args:
        scene: the experiment; ``reset(seed=...)`` overrides its seed.
        bus_factory: makes the message bus for an episode (default: in-process, or a loopback
            zenoh peer when ``scene.episode.transport`` is zenoh).
        render_mode: ``rgb_array`` (a bird's-eye view) or None.
        lazy_frames: render only the ego's camera every step and the others' when the env
            needs them (thumbnails, shared frames, ``frame(agent)``); observations then carry
            ``image=None`` for the other agents. For hosts whose agents render their own camera
            (distributed workers); not for PettingZoo users, whose observations must hold
            every image.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "mavsim_cp_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scene: Scene,
        bus_factory: Callable[[], Bus] | None = None,
        render_mode: str | None = "rgb_array",
        lazy_frames: bool = False,
    ) -> None:
        self.scene = scene
        self.lazy_frames = lazy_frames
        self.render_mode = render_mode
        self._bus_factory = bus_factory
        n = scene.cp.volunteers
        self.possible_agents = [EGO, *(f"vehicle_{k + 1}" for k in range(n))]
        self.agents: list[str] = []
        self._obs_spaces = {a: sp.observation_space(scene, a == EGO) for a in self.possible_agents}
        self._act_spaces = {a: sp.action_space(scene, a == EGO) for a in self.possible_agents}
        self.interval_steps = max(1, round(scene.cp.interval_s / scene.cp.dt_s))
        self._seed = scene.seed
        self._resets = 0
        self._bus: Bus | None = None
        self._radio: Radio | None = None
        self.world: World | None = None
        self.step_count = 0
        self.frames: dict[str, Frame] = {}
        self.last_log: StepLog | None = None
        self._prefetched: tuple[int, dict[str, Frame]] | None = None
        self._poses: dict[str, CameraPose] = {}

    # ---- PettingZoo API ------------------------------------------------------------------
    def observation_space(self, agent: str) -> sp.spaces.Dict:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> sp.spaces.Dict:
        return self._act_spaces[agent]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Start an episode: the world of ``seed`` (default: the scene's, then seed + 1, ...)."""
        if seed is None:
            seed = self.scene.seed + self._resets
        if not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        self._resets += 1
        self._seed = int(seed)
        self._close_radio()
        scene = self.scene.model_copy(update={"seed": self._seed})
        self.world = World.from_scene(scene)
        self._renderer = Renderer(self.world, rng_for(self._seed, "render"))
        self._vehicle = {a: self.world.agent_vehicle(a) for a in self.possible_agents}
        self._pathloss = self._link_model()
        # one model for every link, its tables built here (not lazily on a bus thread, where
        # eleven links would race to build them while a step waits)
        self._pathloss.evaluate(np.array([100.0]), n_transmitters=self._m_tx())
        self._shared_model: Any = (
            FixedPdrLinkModel(1.0) if self.scene.radio.ideal else self._pathloss
        )
        self._bus = self._make_bus()
        self._radio = Radio(
            self._bus,
            f"run{self._seed}",
            self.possible_agents,
            self._make_link,
            self._position_at,
            hub=EGO,
        )
        self.agents = list(self.possible_agents)
        self.step_count = 0
        self._grants = {a: GrantState() for a in self.possible_agents[1:]}
        self._volunteer_table = np.zeros(
            (self.scene.cp.volunteers, len(sp.VOLUNTEER_FIELDS)), np.float32
        )
        self._volunteer_step = np.full(self.scene.cp.volunteers, -1)
        self._frame_ids = 0
        self._prefetched = None
        self.last_log = StepLog(0)
        inbox: dict[str, list[Message]] = {a: [] for a in self.agents}
        obs = self._observe(inbox)
        return obs, self._info(inbox)

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, Any],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Carry out the actions of step k, deliver, advance to k + 1 and observe."""
        if self._radio is None or not self.agents:
            raise RuntimeError("step() before reset() or after the episode ended: call reset()")
        k = self.step_count
        log = StepLog(k)
        self._act(k, actions, log)
        self._radio.settle()
        inbox, log.fates = self._radio.collect()
        reward = self._reward(actions.get(EGO))
        self.last_log = log
        self.step_count = k + 1
        self._absorb(inbox)
        obs = self._observe(inbox)
        done = self.step_count >= self.scene.episode.steps
        rewards = {a: reward for a in self.agents}
        terms = {a: False for a in self.agents}
        truncs = {a: done for a in self.agents}
        infos = self._info(inbox)
        if done:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def render(self) -> np.ndarray | None:
        """A bird's-eye view (rgb_array) of the road ahead of the ego at the current step."""
        if self.render_mode is None or self.world is None:
            return None
        return bird_eye_view(self, 480, 320)

    def close(self) -> None:
        self._close_radio()

    # ---- accessors for the runner, recorder and tests -----------------------------------
    @property
    def seed(self) -> int:
        return self._seed

    @property
    def t_s(self) -> float:
        """Simulation time of the current step."""
        return self.step_count * self.scene.cp.dt_s

    def prefetch_frames(self) -> None:
        """Render the next step's camera frames now (they depend on world time only, not on the
        actions), e.g. while the agents think in other processes; ``step`` then uses them."""
        if self.world is None or not self.agents:
            return
        k = self.step_count + 1
        t = k * self.scene.cp.dt_s
        who = [EGO] if self.lazy_frames else self.agents
        self._prefetched = (
            k,
            {a: self._renderer.render_vehicle(self._vehicle[a], t) for a in who},
        )

    def frame(self, agent: str) -> Frame:
        """``agent``'s camera frame at the current step (rendered now if not yet)."""
        f = self.frames.get(agent)
        if f is None:
            f = self._renderer.render_vehicle(self._vehicle[agent], self.t_s)
            self.frames[agent] = f
        return f

    def vehicle_of(self, agent: str) -> int:
        return self._vehicle[agent]

    def grant_state(self, helper: str) -> GrantState:
        return self._grants[helper]

    def radio_counts(self) -> dict[str, int]:
        return self._radio.counts() if self._radio is not None else {}

    def roi_truth(self) -> dict[str, np.ndarray]:
        """Pedestrians in the ego's region of interest at the current step (``in_roi``: ahead of
        its camera, at a distance within ``episode.roi_ahead_m``), whether or not anyone sees
        them: ``index``, ``feet_xy_m`` (p, 2), ``height_m``, ``range_m`` (from the
        ego's camera), and in the ego's image ``image_box_xyxy_px`` (NaN rows when outside it)."""
        world = self.world
        assert world is not None
        t = self.t_s
        pose = world.camera_pose(0, t)
        s, lat = world.pedestrians.at(t)
        x, y, _ = world.road.to_world(s, lat)
        all_feet = np.stack([x, y], axis=1)
        idx = np.flatnonzero(in_roi(all_feet, pose, self.scene.episode.roi_ahead_m))
        feet = all_feet[idx]
        boxes = np.full((idx.size, 4), np.nan)
        truth = self.frames[EGO].pedestrians
        where = {int(p): i for i, p in enumerate(truth.index)}
        for j, p in enumerate(idx):
            i = where.get(int(p))
            if i is not None:
                boxes[j] = truth.box_xyxy_px[i]
        rng = np.hypot(feet[:, 0] - pose.x_m, feet[:, 1] - pose.y_m)
        return {
            "index": idx,
            "feet_xy_m": feet,
            "height_m": world.pedestrians.height_m[idx],
            "range_m": rng,
            "image_box_xyxy_px": boxes,
        }

    def visual_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """Arc length x_m and effective visual range min(R_it, MOR) in m of every vehicle at the
        current step (the paper's quantities)."""
        assert self.world is not None
        t = np.array([self.t_s])
        return self.world.positions_m(t)[0], self.world.effective_visual_range_m(t)[0]

    def pose(self, agent: str) -> CameraPose:
        assert self.world is not None
        return self.world.camera_pose(self._vehicle[agent], self.t_s)

    # ---- template methods ---------------------------------------------------------------
    def _make_bus(self) -> Bus:
        if self._bus_factory is not None:
            return self._bus_factory()
        if self.scene.episode.transport == "zenoh":
            from transport.bus.zenoh_bus import ZenohBus

            return ZenohBus()
        return InProcessBus()

    def _link_model(self) -> LinkModel:
        r = self.scene.radio
        return LinkModel(
            Cv2xParams(
                combination=r.combination,
                collision_model=r.collision_model,
                pathloss_model=r.pathloss_model,
            )
        )

    def _make_link(self, agent: str) -> LossyLink:
        model = self._shared_model
        seed = int(rng_for(self._seed, "channel").integers(0, 2**63 - 1))
        return LossyLink(
            self._bus, f"run{self._seed}", agent, model, seed, n_transmitters=self._m_tx()
        )

    def _m_tx(self) -> int:
        return max(1, self.scene.cp.select + 1)

    def _position_at(self, agent: str, step: int) -> tuple[float, float]:
        assert self.world is not None
        pose = self.world.camera_pose(self._vehicle[agent], step * self.scene.cp.dt_s)
        return pose.x_m, pose.y_m

    def _close_radio(self) -> None:
        if self._radio is not None:
            self._radio.close()
            self._radio = None
        if self._bus is not None:
            self._bus.close()
            self._bus = None

    def _observe(self, inbox: dict[str, list[Message]]) -> dict[str, Any]:
        world = self.world
        assert world is not None
        t = self.t_s
        pre = self._prefetched
        self._prefetched = None
        eager = [EGO] if self.lazy_frames else self.agents
        if pre is not None and pre[0] == self.step_count:
            self.frames = {a: pre[1][a] for a in eager if a in pre[1]}
        else:
            self.frames = {}
        for a in eager:
            if a not in self.frames:
                self.frames[a] = self._renderer.render_vehicle(self._vehicle[a], t)
        self._poses = {a: world.camera_pose(self._vehicle[a], t) for a in self.agents}
        vr = world.visual_range_m(np.array([t]))[0]
        obs: dict[str, Any] = {}
        for a in self.agents:
            v = self._vehicle[a]
            pose = self._poses[a]
            state = np.array(
                [
                    pose.x_m,
                    pose.y_m,
                    pose.yaw_rad,
                    world.vehicles.speed_mps[v],
                    world.vehicles.lane[v],
                    pose.s_m,
                    vr[v],
                    t,
                ],
                np.float32,
            )
            f = self.frames.get(a)
            o: dict[str, Any] = {"image": None if f is None else f.image, "state": state}
            if a == EGO:
                table = self._volunteer_table.copy()
                answered = self._volunteer_step >= 0
                table[:, 1] = np.where(answered, self.step_count - self._volunteer_step, 0)
                o["volunteers"] = table
            else:
                g = self._grants[a]
                pending = g.request_step >= 0 and g.answered_step < g.request_step
                o["status"] = np.array(
                    [
                        float(pending),
                        float(g.valid(self.step_count)),
                        g.power_dbm,
                        g.rbs,
                        max(0, g.until_step - self.step_count + 1) if g.selected else 0,
                    ],
                    np.float32,
                )
            obs[a] = o
        return obs

    def _info(self, inbox: dict[str, list[Message]]) -> dict[str, dict[str, Any]]:
        return {
            a: {"inbox": inbox.get(a, []), "step": self.step_count, "t_s": self.t_s}
            for a in self.agents
        }

    def _absorb(self, inbox: dict[str, list[Message]]) -> None:
        """Update the radio state the observations expose from what each agent received."""
        for a, messages in inbox.items():
            if a == EGO:
                for m in messages:
                    if isinstance(m, Volunteer):
                        self._note_volunteer(m)
                continue
            g = self._grants[a]
            for m in messages:
                if isinstance(m, RequestForHelp) and m.sender == EGO:
                    g.request_step = m.step
                elif isinstance(m, Selection) and m.sender == EGO:
                    g.selected = a in m.helpers
                    if not g.selected:
                        g.rbs, g.until_step = 0, -1
                elif isinstance(m, Grant) and m.sender == EGO and m.helper == a:
                    g.selected = True
                    g.power_dbm, g.rbs, g.until_step = (
                        m.tx_power_dbm,
                        m.resource_blocks,
                        m.until_step,
                    )

    def _note_volunteer(self, m: Volunteer) -> None:
        name = m.sender
        if not name.startswith("vehicle_"):
            return
        try:
            k = int(name[8:]) - 1
        except ValueError:
            return
        if not 0 <= k < self.scene.cp.volunteers:
            return
        self._volunteer_table[k] = (
            1.0,
            0.0,
            m.s_m,
            m.l_m,
            m.speed_mps,
            m.visual_range_m,
            m.channel.rssi_dbm,
        )
        self._volunteer_step[k] = m.step

    # ---- actions into messages -----------------------------------------------------------
    def _act(self, k: int, actions: dict[str, Any], log: StepLog) -> None:
        for a in self.agents:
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
        assert radio is not None
        msg = build(radio.next_seq(agent))
        pose = self._poses[agent]
        radio.send(
            agent,
            topic,
            msg,
            step=self.step_count,
            position_m=(pose.x_m, pose.y_m),
            tx_power_dbm=power_dbm,
            resource_blocks=rbs,
            receivers=receivers,
        )
        log.sent.setdefault(agent, []).append((type(msg).__name__, power_dbm, rbs))

    def _act_ego(self, k: int, act: dict[str, Any], log: StepLog) -> None:
        r, cp = self.scene.radio, self.scene.cp
        pose = self._poses[EGO]
        t = self.t_s
        helpers = tuple(self.possible_agents[1:])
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
        assert world is not None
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
            radio = self._radio
            assert radio is not None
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

    def _reward(self, ego_action: dict[str, Any] | None) -> float:
        """F1 of the ego's fused detections vs its region of interest (BEV), on this step."""
        truth = self.roi_truth()
        if ego_action is None:
            fused = np.zeros((0, 5))
        else:
            n = int(ego_action.get("n_fused", 0))
            fused = np.asarray(ego_action.get("fused", np.zeros((0, 5))), np.float64)[:n]
        pose = self._poses[EGO]
        match = match_bev(
            fused[:, :2], fused[:, 4], truth["feet_xy_m"], origin_xy_m=(pose.x_m, pose.y_m)
        )
        tp = int(np.sum(match.tp))
        n_pred, n_gt = fused.shape[0], truth["index"].size
        if n_pred + n_gt == 0:
            return 1.0
        return 2.0 * tp / (n_pred + n_gt)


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


ROLE_RGB = {
    "ego": (230, 40, 40),
    "helper": (40, 200, 40),
    "volunteer": (240, 160, 40),
    "other": (150, 150, 150),
}


def vehicle_roles(env: CooperativePerceptionEnv) -> list[str]:
    """Per vehicle: ego, helper (holding a valid grant), volunteer, other."""
    assert env.world is not None
    roles = ["other"] * len(env.world.vehicles)
    for a in env.possible_agents:
        v = env.vehicle_of(a)
        if a == EGO:
            roles[v] = "ego"
        else:
            roles[v] = "helper" if env.grant_state(a).valid(env.step_count) else "volunteer"
    return roles


def bird_eye_view(env: CooperativePerceptionEnv, width_px: int, height_px: int) -> np.ndarray:
    """Road coordinates around the ego, 40 m behind to 260 m ahead (s up, lateral l to the
    left, stretched 4x): vehicles by role (ego red, helpers green, volunteers orange, others
    grey), pedestrians yellow. RGB."""
    world = env.world
    assert world is not None
    t = env.t_s
    img = np.full((height_px, width_px, 3), (60, 90, 50), np.uint8)
    ego_s = float(world.vehicles.s_at(t)[0])
    back, ahead = 40.0, 260.0
    scale = height_px / (back + ahead)
    half = world.road.half_width_m + world.scene.road.shoulder_width_m

    def to_px(s: np.ndarray, lat: np.ndarray) -> np.ndarray:
        col = width_px / 2 - np.asarray(lat) * scale * 4.0
        row = height_px - (np.asarray(s) - ego_s + back) * scale
        return np.stack([col, row], axis=-1)

    road = to_px(np.array([ego_s - back, ego_s + ahead]), np.array([half, -half]))
    cv2.rectangle(
        img, tuple(int(v) for v in road[0]), tuple(int(v) for v in road[1]), (85, 85, 85), -1
    )
    roles = vehicle_roles(env)
    veh = world.vehicles
    s = veh.s_at(t)
    for i in range(len(veh)):
        p0 = to_px(s[i] - veh.length_m[i] / 2, veh.l_m[i] + veh.width_m[i] / 2)
        p1 = to_px(s[i] + veh.length_m[i] / 2, veh.l_m[i] - veh.width_m[i] / 2)
        cv2.rectangle(
            img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), ROLE_RGB[roles[i]], -1
        )
    ps, pl = world.pedestrians.at(t)
    for q in to_px(ps, pl):
        cv2.circle(img, (int(q[0]), int(q[1])), 2, (250, 220, 60), -1)
    return img
