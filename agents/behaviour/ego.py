"""The ego: detects; in fog asks for help every CP interval, selects and grants, fuses.

Timeline of one CP interval of ``n = T / dt`` steps starting at step k0 (the env delivers what
is sent at step k at step k + 1):
k0 broadcast RequestForHelp -> k0 + 1 volunteers answer -> k0 + 1 + deadline the ego selects
among the volunteers whose answers arrived (``agents.selection``), allocates blocks and power
to the selected (``agents.allocation``) and sends Selection + Grants -> helpers share from the
step they receive their grant until it expires or a later Selection releases them. Every step
the ego fuses its own detections with the helpers' that arrived (``agents.fusion``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.allocation import AllocationProblem, ChannelSpec
from agents.allocation import solve as allocate
from agents.allocation.payload import PayloadFloors, payload_floors
from agents.allocation.solve import AllocationResult
from agents.behaviour.base import AgentBehaviour, agent_index
from agents.behaviour.helper import world_rows
from agents.behaviour.policies import POLICY_SPECS
from agents.fusion import WorldDetections, from_message, fuse
from agents.fusion.messages import pose_from_camera_state
from agents.perception.detector import Detections
from agents.selection import SelectionProblem
from agents.selection import solve as select
from agents.selection.from_world import blur_constants
from agents.selection.solve import SelectionResult
from agents.selection.solve import evaluate as evaluate_selection
from mavsim.env.actions import FRAME_CHUNK_OVERHEAD_BYTES, MIN_STRIPE_BYTES
from mavsim.env.radio import link_params
from mavsim.env.roi import in_roi
from mavsim.env.spaces import MAX_BOXES, pack_boxes
from mavsim.errors import UserError
from mavsim.scene.schema import Scene
from mavsim.sensors.camera import blur_length_px
from mavsim.world.world import CameraPose
from transport.codec import encode
from transport.cv2x.link import LinkModel
from transport.cv2x.transport_block import transport_block_bytes
from transport.frames import assemble_frame, frame_to_chunks
from transport.messages import CameraState, FrameChunk, ImageBox, Volunteer, WorldObject
from transport.messages import Detections as DetectionsMessage
from transport.units import dbm_to_mw


@dataclass
class EgoStep:
    """What the ego did at one step (the runner's metrics and the recording read it)."""

    own: Detections | None = None
    own_world: WorldDetections = field(default_factory=WorldDetections.empty)
    received: dict[str, WorldDetections] = field(default_factory=dict)
    fused: WorldDetections = field(default_factory=WorldDetections.empty)
    selection: SelectionResult | None = None
    candidates: tuple[str, ...] = ()
    scores: dict[str, float] = field(default_factory=dict)
    """Each candidate's objective as the only helper (lower is better; coverage: higher)."""
    selected: tuple[str, ...] = ()
    allocation: AllocationResult | None = None
    floors: PayloadFloors | None = None
    """The payload floors of the selected helpers (allocation ``payload``)."""
    dropped: tuple[str, ...] = ()
    """Selected helpers the fewer-helpers rule dropped (their floors could not be met)."""
    requested: bool = False
    helper_frames: dict[str, np.ndarray] = field(default_factory=dict)


class EgoAgent(AgentBehaviour):
    """The ego vehicle's behaviour under the scene's ``episode.policy``."""

    def __init__(self, name: str, scene: Scene, rng: np.random.Generator) -> None:
        super().__init__(name, scene, rng)
        self.policy = POLICY_SPECS[scene.episode.policy]
        self.interval_steps = max(1, round(scene.cp.interval_s / scene.cp.dt_s))
        self.link = LinkModel(link_params(scene.radio, scene.traffic, scene.road.lanes))
        self.reset()

    HINDSIGHT_SOLVERS = ("oracle", "anti-oracle")
    """Policies whose selection comes from a hindsight schedule (``self.schedule``, set by the
    composition root from a first pass over the same seed; mavsim/app/oracle.py)."""

    schedule: dict[int, tuple[str, ...]] | None = None
    """Decision step -> the helpers the hindsight pass chose (oracle and anti-oracle only)."""

    def reset(self) -> None:
        self.volunteers: dict[str, Volunteer] = {}
        self.request_step = -1
        self.decided_for = -1
        self.selected: tuple[str, ...] = ()
        self.last = EgoStep()
        self._frames: list[tuple[str, list[FrameChunk]]] = []
        self._blur: list[float] = []
        self._speed_mps: dict[str, float] = {}  # each volunteer's last reported speed

    # ---- trigger ----------------------------------------------------------------------------
    def wants_help(self) -> bool:
        """The configured trigger: fog optical range below ``episode.trigger_fog_below_m``."""
        if self.policy.solver is None:
            return False
        below = self.scene.episode.trigger_fog_below_m
        mor = self.scene.weather.fog_mor_m
        return below is None or (mor is not None and mor < below)

    # ---- the step ---------------------------------------------------------------------------
    def images_to_detect(self, obs: dict[str, Any], info: dict[str, Any]) -> list[np.ndarray]:
        images = [obs["image"]]
        self._frames = self._collect_frames(info.get("inbox", []))
        cam = self.scene.camera
        self.last = EgoStep()
        self._blur = [self.own_blur_px(obs)]
        for sender, chunks in self._frames:
            image, _rows = assemble_frame(chunks, cam.height_px, cam.width_px)
            self.last.helper_frames[sender] = image
            images.append(image)
            # a helper's blur from the speed it last volunteered with (unknown: NaN, estimated)
            speed = self._speed_mps.get(sender)
            self._blur.append(math.nan if speed is None else float(blur_length_px(cam, speed)))
        return images

    def blur_of_images(self, obs: dict[str, Any]) -> list[float] | None:
        return list(self._blur)

    def act(
        self, obs: dict[str, Any], info: dict[str, Any], detections: list[Detections]
    ) -> dict[str, Any]:
        k = int(info["step"])
        step = self.last
        inbox = info.get("inbox", [])
        for m in inbox:
            if isinstance(m, Volunteer):
                self._speed_mps[m.sender] = m.speed_mps
                if m.step >= self.request_step >= 0:
                    self.volunteers[m.sender] = m
        n = self.scene.cp.volunteers
        action: dict[str, Any] = {
            "request": 0,
            "decide": 0,
            "select": np.zeros(n, np.int8),
            "rbs": np.zeros(n, np.int64),
            "power_dbm": np.full(n, self.scene.radio.p_min_dbm, np.float32),
            "objective": np.zeros(1, np.float32),
        }
        if self.wants_help():
            if k % self.interval_steps == 0:
                action["request"] = 1
                step.requested = True
                self.request_step = k
                self.volunteers = {}
            if k == self.request_step + 1 + self.scene.episode.volunteer_deadline_steps:
                self._decide(obs, action, step, k)
        # fusion: own detections plus what arrived from helpers
        pose = self.own_pose(obs)
        cam = self.scene.camera
        parts = []
        if detections:
            step.own = detections[0]
            step.own_world = self._roi(
                WorldDetections.from_boxes(
                    detections[0].boxes_xyxy_px,
                    detections[0].scores,
                    pose,
                    cam,
                    0,
                    height_prior_m=self.scene.episode.height_prior_m,
                ),
                pose,
            )
            parts.append(step.own_world)
        for m in inbox:
            if isinstance(m, DetectionsMessage) and m.sender in self.selected:
                wd = self._roi(from_message(m, agent_index(m.sender), cam=cam), pose)
                step.received[m.sender] = wd
                parts.append(wd)
        for j, (sender, chunks) in enumerate(self._frames, start=1):
            if j < len(detections) and sender in self.selected:
                d = detections[j]
                wd = self._roi(
                    WorldDetections.from_boxes(
                        d.boxes_xyxy_px,
                        d.scores,
                        pose_from_camera_state(chunks[0].camera),
                        cam,
                        agent_index(sender),
                        height_prior_m=self.scene.episode.height_prior_m,
                    ),
                    pose,
                )
                step.received[sender] = wd
                parts.append(wd)
        fused = fuse(
            parts or [WorldDetections.empty()],
            self.scene.episode.fusion,
            ego_xy_m=np.array([pose.x_m, pose.y_m]),
        )
        step.fused = fused
        action["fused"], action["n_fused"] = pack_boxes(world_rows(fused))
        step.selected = self.selected
        return action

    def _roi(self, wd: WorldDetections, pose: CameraPose) -> WorldDetections:
        """Only what lies in the ego's region of interest (``episode.roi_ahead_m``)."""
        return wd.take(np.flatnonzero(in_roi(wd.foot_xy_m, pose, self.scene.episode.roi_ahead_m)))

    # ---- selection and allocation -----------------------------------------------------------
    def _decide(
        self, obs: dict[str, Any], action: dict[str, Any], step: EgoStep, k: int = -1
    ) -> None:
        names = sorted(self.volunteers, key=agent_index)
        step.candidates = tuple(names)
        if not names:
            self.selected = ()
            action["decide"] = 1  # releases the previous helpers
            return
        problem = self._selection_problem(obs, names)
        if self.policy.solver in self.HINDSIGHT_SOLVERS:
            result = self._scheduled(problem, names, k)
        else:
            result = self.select_helpers(problem)
        chosen = [names[i] for i in result.selected]
        step.selection = result
        step.scores = {
            name: float(evaluate_selection(problem, np.arange(len(names)) == i))
            for i, name in enumerate(names)
        }
        self.selected = tuple(chosen)
        action["decide"] = 1
        objective = result.objective if math.isfinite(result.objective) else 0.0
        action["objective"] = np.array([np.clip(objective, -1e6, 1e6)], np.float32)
        if not chosen:
            return
        alloc, chosen = self._allocate(obs, chosen, step)
        self.selected = tuple(chosen)
        if alloc is None:
            return
        step.allocation = alloc
        for name, w, p in zip(chosen, alloc.rbs, alloc.power_dbm, strict=True):
            i = agent_index(name) - 1
            action["select"][i] = 1
            action["rbs"][i] = int(w)
            action["power_dbm"][i] = float(p)

    def select_helpers(self, problem: SelectionProblem) -> SelectionResult:
        """Choose among the volunteers that answered (``problem``'s helpers, in agent order):
        the scene's policy solver. Override it for a new selection policy (docs/TESTING.md);
        ``agents.selection.solve.as_result`` wraps a mask or indices in a result."""
        return select(problem, self.policy.solver, rng=self.rng)

    def _scheduled(self, problem: SelectionProblem, names: list[str], k: int) -> SelectionResult:
        """The hindsight schedule's helpers for the decision at step ``k`` (those of them that
        answered this time), as a ``SelectionResult`` of the policy's objective."""
        if self.schedule is None:
            raise UserError(
                f"episode.policy {self.policy.name}: needs the hindsight pass that mavsim run "
                "and mavsim reproduce make (mavsim/app/oracle.py); none was given"
            )
        t0 = time.perf_counter()
        want = set(self.schedule.get(k, ()))
        mask = np.array([n in want for n in names], bool)
        return SelectionResult(
            selected=tuple(int(i) for i in np.flatnonzero(mask)),
            mask=mask,
            objective=float(evaluate_selection(problem, mask)) if mask.any() else math.inf,
            lower_bound=None,
            upper_bound=None,
            status="hindsight",
            iterations=0,
            time_s=time.perf_counter() - t0,
            solver=self.policy.solver or "",
            objective_name=problem.objective,
            sense="min",
            horizon="interval",
            feasible=True,
        )

    def _selection_problem(self, obs: dict[str, Any], names: list[str]) -> SelectionProblem:
        cam, cp = self.scene.camera, self.scene.cp
        t = np.arange(self.interval_steps + 1) * cp.dt_s
        st = obs["state"]
        vols = [self.volunteers[n] for n in names]
        s = np.array([v.s_m for v in vols])
        speed = np.array([v.speed_mps for v in vols])
        r = np.array([v.visual_range_m for v in vols])
        x = s[:, None] + speed[:, None] * t[None, :]
        x0 = float(st[5]) + float(st[3]) * t
        rr = np.repeat(r[:, None], t.size, axis=1)
        mor = self.scene.weather.fog_mor_m
        r_eff = rr if mor is None else np.minimum(rr, mor)
        m = min(cp.select, len(names))
        return SelectionProblem.create(
            x=x,
            x0=x0,
            R=rr,
            R_eff=r_eff,
            v=speed,
            camera=blur_constants(cam),
            M=max(1, m),
            cardinality="exactly",
            objective=self.policy.objective,
            roi_m=float(self.scene.episode.roi_ahead_m[1]),
        )

    def _allocate(
        self, obs: dict[str, Any], chosen: list[str], step: EgoStep
    ) -> tuple[AllocationResult | None, list[str]]:
        """Blocks and power for the selected helpers, and the helpers kept.

        ``radio.allocation == "payload"``: floors from each helper's payload at the delivery
        target (``agents.allocation.payload``), the fewer-helpers rule, then the paper's
        objective by ``exact`` subject to the floors; otherwise the named solver (the paper's
        pure allocation)."""
        r = self.scene.radio
        st = obs["state"]
        d = np.array(
            [
                max(1.0, math.hypot(self.volunteers[n].x_m - st[0], self.volunteers[n].y_m - st[1]))
                for n in chosen
            ]
        )
        p_min = np.full(len(chosen), r.p_min_dbm)
        w_floor = None
        solver = r.allocation
        if solver == "payload":
            sizes = self._message_sizes(obs)
            floors = payload_floors(
                d,
                [sizes] * len(chosen),
                lambda dist, p: self.link.evaluate(np.full(p.shape, dist), p).pdr,
                r.delivery_target,
                r.total_rbs,
                r.total_power_mw,
                r.p_min_dbm,
                r.p_max_dbm,
                max(1, round(self.scene.cp.dt_s * 1000.0)),
            )
            step.floors = floors
            step.dropped = tuple(n for n, k in zip(chosen, floors.kept, strict=True) if not k)
            keep = np.flatnonzero(floors.kept)
            if keep.size == 0:
                return None, []
            chosen = [chosen[i] for i in keep]
            d, w_floor = d[keep], floors.w_floor[keep]
            p_min = np.maximum(p_min[keep], floors.p_floor_dbm[keep])
            solver = "exact"
        w_min = min(r.min_rbs, r.total_rbs // len(chosen))
        problem = AllocationProblem.create(
            distances_m=d,
            P_T_mw=max(r.total_power_mw, float(np.sum(dbm_to_mw(p_min))) * 1.001),
            w_T=r.total_rbs,
            p_min_dbm=p_min,
            p_max_dbm=r.p_max_dbm,
            w_min=w_min,
            channel=ChannelSpec(combination=r.combination),
            T_s=self.scene.cp.dt_s,
            w_floor=w_floor,
        )
        return allocate(problem, solver, rng=self.rng), chosen

    def _message_sizes(self, obs: dict[str, Any]) -> Any:
        """w -> the byte sizes of one helper's messages per step, estimated by the ego: its own
        frame cut into stripes as the env cuts a grant of w blocks (``episode.share: frames``),
        or a Detections message with as many objects as the ego detects itself (at least 8)."""
        ep, r = self.scene.episode, self.scene.radio
        if ep.share == "frames":
            image = obs["image"]
            cache: dict[int, list[int]] = {}

            def frame_sizes(w: int) -> list[int]:
                tb = transport_block_bytes(w)
                budget = max(MIN_STRIPE_BYTES, tb - FRAME_CHUNK_OVERHEAD_BYTES)
                if budget not in cache:
                    chunks = frame_to_chunks(
                        image,
                        sender="vehicle_99",
                        seq=0,
                        step=0,
                        time_s=0.0,
                        frame_id=0,
                        max_jpeg_bytes=budget,
                        quality=r.jpeg_quality,
                    )
                    cache[budget] = [len(encode(c)) for c in chunks]
                return cache[budget]

            return frame_sizes
        n = max(8, len(self.last.own_world) if self.last.own_world is not None else 0)
        cam = CameraState(0.0, 0.0, 0.0, 0.0, 0.0)
        msg = DetectionsMessage(
            "vehicle_99",
            2**31,
            2**31,
            1e6,
            2**31,
            cam,
            tuple(WorldObject("person", 1e3, 1e3, 1.7, 0.5, 0.99) for _ in range(n)),
            tuple(ImageBox("person", 1e3, 1e3, 1e3, 1e3, 0.99) for _ in range(n)),
        )
        nbytes = len(encode(msg))
        return lambda _w: [nbytes]

    def _collect_frames(self, inbox: list[Any]) -> list[tuple[str, list[FrameChunk]]]:
        groups: dict[tuple[str, int], list[FrameChunk]] = {}
        for m in inbox:
            if isinstance(m, FrameChunk):
                groups.setdefault((m.sender, m.frame_id), []).append(m)
        return sorted(((s, c) for (s, _f), c in groups.items()), key=lambda sc: agent_index(sc[0]))


__all__ = ["MAX_BOXES", "EgoAgent", "EgoStep"]
