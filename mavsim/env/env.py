"""``CooperativePerceptionEnv``: the PettingZoo ``ParallelEnv`` of one CP episode.

Agents are ``ego`` and its volunteers ``vehicle_1`` .. ``vehicle_N``; other traffic is part of
the world. One ``step`` is one dt: the agents' actions at step k become messages on the C-V2X
radio (positions and grants of step k; ``actions.Outbox``), the radio settles (lockstep;
``radio.Radio``), time advances to k + 1, what each agent received updates the radio state
(``state.RadioState``) and every agent observes its own camera frame and that state
(``observe.observations``). Rewards (documented in docs/EPISODE.md): every agent gets the team
reward, the F1 of the ego's fused detections on the step against the pedestrians in the ego's
region of interest (bird's-eye-view matching; ``truth``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from pettingzoo import ParallelEnv

from mavsim.env import spaces as sp
from mavsim.env.actions import Outbox, StepLog, sanitize_grants, thumbnail_jpeg
from mavsim.env.faults import link_faults, radio_delay
from mavsim.env.names import EGO, helper_names
from mavsim.env.observe import observations
from mavsim.env.radio import Radio, cp_channel_share, link_params
from mavsim.env.state import GrantState, RadioState
from mavsim.env.truth import roi_truth, team_reward
from mavsim.env.view import bird_eye_view, vehicle_roles
from mavsim.scene.schema import Scene
from mavsim.seeding import rng_for
from mavsim.sensors import Renderer
from mavsim.sensors.renderer import Frame
from mavsim.world import World
from mavsim.world.world import CameraPose
from transport.bus.base import Bus
from transport.bus.inprocess import InProcessBus
from transport.cv2x.link import FixedPdrLinkModel, LinkModel
from transport.lossy import LossyLink
from transport.messages import Message

POSITION_CACHE_SIZE = 4096
"""Receiver positions kept by (agent, step) before the cache starts over."""

__all__ = [
    "EGO",
    "CooperativePerceptionEnv",
    "GrantState",
    "StepLog",
    "bird_eye_view",
    "sanitize_grants",
    "thumbnail_jpeg",
    "vehicle_roles",
]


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
        self.possible_agents = [EGO, *helper_names(n)]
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
        self._positions: dict[tuple[str, int], tuple[float, float]] = {}
        self._roi: tuple[int, dict[str, np.ndarray]] | None = None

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
        self._positions, self._roi = {}, None
        scene = self.scene.model_copy(update={"seed": self._seed})
        self.world = World.from_scene(scene)
        self._renderer = Renderer(self.world, rng_for(self._seed, "render"))
        self._vehicle = {a: self.world.agent_vehicle(a) for a in self.possible_agents}
        self._pathloss = self._link_model()
        self._cp_share = 0.0  # the CP agents' share of the channel in the last step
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
            delay_steps=radio_delay(self.scene),
        )
        self.agents = list(self.possible_agents)
        self.step_count = 0
        self._state = RadioState(self.possible_agents[1:], self.scene.cp.volunteers)
        self._outbox = Outbox(
            self.scene,
            self.world,
            self._radio,
            self._vehicle,
            self._pathloss,
            self._state.grants,
            self.frame,
            self.interval_steps,
            tuple(self.possible_agents[1:]),
        )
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
        log.cp_share = self._pathloss.set_reserved_share(self._cp_share)
        self._act(k, actions, log)
        self._radio.settle()
        inbox, log.fates = self._radio.collect()
        # what the CP agents sent now is busy on the channel the next step's packets see
        self._cp_share = cp_channel_share(
            log.sent, self._pathloss.params.total_rbs, self._subframes_per_step()
        )
        reward = team_reward(self.roi_truth(), actions.get(EGO), self._poses[EGO])
        self.last_log = log
        self.step_count = k + 1
        self._state.absorb(inbox)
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

    def truth_frame(self, agent: str) -> Frame:
        """``agent``'s camera frame at the current step for ground truth, rendered without
        keeping it (``frame`` keeps what it renders, and the env's own use of its frames must
        not depend on whether the score looked)."""
        f = self.frames.get(agent)
        if f is not None:
            return f
        assert self.world is not None
        return self._renderer.render_vehicle(self._vehicle[agent], self.t_s)

    def vehicle_of(self, agent: str) -> int:
        return self._vehicle[agent]

    def grant_state(self, helper: str) -> GrantState:
        return self._state.grants[helper]

    def radio_counts(self) -> dict[str, int]:
        return self._radio.counts() if self._radio is not None else {}

    def roi_truth(self) -> dict[str, np.ndarray]:
        """Pedestrians in the ego's region of interest at the current step, whether or not
        anyone sees them (``truth.roi_truth``: ``index``, ``feet_xy_m``, ``height_m``,
        ``range_m``, ``image_box_xyxy_px``)."""
        assert self.world is not None
        if self._roi is None or self._roi[0] != self.step_count:  # asked twice a step
            truth = roi_truth(
                self.world, self.t_s, self.frames[EGO], self.scene.episode.roi_ahead_m
            )
            self._roi = (self.step_count, truth)
        return dict(self._roi[1])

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
            from transport.seal import new_secret

            # sealed with a secret of this process: a local peer can neither read nor forge
            return ZenohBus(secret=new_secret())
        return InProcessBus()

    def _link_model(self) -> LinkModel:
        sc = self.scene
        return LinkModel(link_params(sc.radio, sc.traffic, sc.road.lanes))

    def _make_link(self, agent: str) -> LossyLink:
        model = self._shared_model
        seed = int(rng_for(self._seed, "channel").integers(0, 2**63 - 1))
        return LossyLink(
            self._bus,
            f"run{self._seed}",
            agent,
            model,
            seed,
            n_transmitters=self._m_tx(),
            faults=link_faults(self.scene),
        )

    def _subframes_per_step(self) -> int:
        return max(1, round(self.scene.cp.dt_s * 1000.0))

    def _m_tx(self) -> int:
        return max(1, self.scene.cp.select + 1)

    def _position_at(self, agent: str, step: int) -> tuple[float, float]:
        """``agent``'s camera x, y at ``step`` (kept: every packet a receiver takes asks)."""
        key = (agent, step)
        pos = self._positions.get(key)
        if pos is None:
            assert self.world is not None
            pose = self.world.camera_pose(self._vehicle[agent], step * self.scene.cp.dt_s)
            if len(self._positions) >= POSITION_CACHE_SIZE:
                self._positions.clear()
            pos = self._positions[key] = (pose.x_m, pose.y_m)
        return pos

    def _close_radio(self) -> None:
        if self._radio is not None:
            self._radio.close()
            self._radio = None
        if self._bus is not None:
            self._bus.close()
            self._bus = None

    def _observe(self, inbox: dict[str, list[Message]]) -> dict[str, Any]:
        """Take (or render) this step's frames and poses, then build the observations."""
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
        return observations(
            world,
            self.agents,
            self._vehicle,
            self._poses,
            self.frames,
            self._state,
            self.step_count,
            t,
        )

    def _info(self, inbox: dict[str, list[Message]]) -> dict[str, dict[str, Any]]:
        return {
            a: {"inbox": inbox.get(a, []), "step": self.step_count, "t_s": self.t_s}
            for a in self.agents
        }

    def _act(self, k: int, actions: dict[str, Any], log: StepLog) -> None:
        """The actions of step ``k`` as messages on the radio."""
        self._outbox.act(k, self.t_s, self._poses, self.agents, actions, log)
