"""The env side of a distributed run: agents live in worker processes, reached over zenoh only.

``DistributedAgents`` is an ``AgentHost`` (mavsim/app/hosts.py): each step it publishes every
live worker's observation bundle, renders the next step's frames while the workers think
(frames depend on world time only), and waits for the replies until the step deadline. A worker
whose liveliness token disappears is dead from that step on; a worker that misses the deadline
is silent for that step; either way its agents send nothing, and the ego re-selects among the
volunteers still answering at its next decision. Malformed bytes on the run's key space are
counted and ignored. Packet fates are a function of the seed, so a run without losses gives
the in-process summary exactly.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.behaviour.ego import EgoStep
from mavsim.app.distributed import keys
from mavsim.app.distributed.wire import WireError, decode_reply, encode_observations
from mavsim.app.hosts import EGO, HostStep
from mavsim.errors import UserError
from mavsim.scene.schema import Scene

MAX_QUERY_BYTES = 4096


def free_loopback_port() -> int:
    """An unused TCP port on 127.0.0.1 (for the env's zenoh listener)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def assign(agents: list[str], workers: int) -> list[list[str]]:
    """Agents per worker: the ego on worker 0, helpers round-robin."""
    out: list[list[str]] = [[] for _ in range(workers)]
    out[0].append(EGO)
    for i, a in enumerate(x for x in agents if x != EGO):
        out[i % workers].append(a)
    return out


@dataclass
class Diagnostics:
    """What the distributed machinery saw (written next to the summary, not into it)."""

    workers: dict[str, list[str]] = field(default_factory=dict)
    dead: dict[str, int] = field(default_factory=dict)
    late: dict[str, list[int]] = field(default_factory=dict)
    malformed: int = 0
    stale_replies: int = 0
    wait_s: list[float] = field(default_factory=list)
    worker_busy_s: list[float] = field(default_factory=list)
    publish_s: list[float] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        overhead = np.maximum(np.array(self.wait_s) - np.array(self.worker_busy_s), 0.0)

        def pct(a: np.ndarray, q: float) -> float | None:
            return round(float(np.percentile(a, q)) * 1e3, 3) if a.size else None

        return {
            "workers": self.workers,
            "dead_workers": self.dead,
            "late_steps": self.late,
            "malformed_messages": self.malformed,
            "stale_replies": self.stale_replies,
            "lockstep_overhead_ms_p50": pct(overhead, 50),
            "lockstep_overhead_ms_p99": pct(overhead, 99),
            "wait_ms_p50": pct(np.array(self.wait_s), 50),
            "publish_ms_p50": pct(np.array(self.publish_s), 50),
        }


class DistributedAgents:
    """Agents in worker processes (see the module docstring).

    Args:
        scene: the experiment (sent to the workers on request).
        run: the run id (key space ``mavsim/<run>/``).
        session: an open zenoh session listening where the workers connect.
        assignment: worker id -> its agents, or None to accept hand-started workers that name
            their agents (``mavsim agent --agents ...``).
        step_deadline_s: how long a step waits for replies (the first step waits
            ``first_step_deadline_s``: workers warm up their detector).
        start_timeout_s: how long ``start`` waits for every agent to have a live worker.
    """

    def __init__(
        self,
        scene: Scene,
        run: str,
        session: Any,
        assignment: dict[str, list[str]] | None,
        *,
        step_deadline_s: float = 10.0,
        first_step_deadline_s: float = 60.0,
        start_timeout_s: float = 60.0,
    ) -> None:
        self.scene, self.run, self.session = scene, keys.check_name(run, "run id"), session
        self.all_agents = ["ego", *(f"vehicle_{k + 1}" for k in range(scene.cp.volunteers))]
        self.assignment = assignment
        self.step_deadline_s = step_deadline_s
        self.first_step_deadline_s = first_step_deadline_s
        self.start_timeout_s = start_timeout_s
        self.lost: dict[str, int] = {}
        self.diag = Diagnostics()
        self._agents_of: dict[str, list[str]] = {}
        self._alive: set[str] = set()
        self._ever_alive: set[str] = set()
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._replies: dict[str, Any] = {}
        self._current_step = -1
        self._next_step = 0
        self._action_spaces: dict[str, Any] = {}
        self._decls: list[Any] = []
        self._closed = False
        self._dispatched: tuple[int, list[str], float, float] | None = None
        self._arrival: dict[str, float] = {}

    # ---- lifecycle ------------------------------------------------------------------------
    def start(self, procs: list[subprocess.Popen] | None = None) -> None:
        """Declare the scene queryable, the reply subscriber and the env's liveliness token;
        wait until every agent has a live worker (UserError after ``start_timeout_s``)."""
        import zenoh

        from mavsim.env import spaces as sp

        self._action_spaces = {a: sp.action_space(self.scene, a == EGO) for a in self.all_agents}
        s = self.session
        self._decls.append(s.declare_queryable(keys.scene_key(self.run), self._on_query))
        self._decls.append(s.declare_subscriber(keys.act_pattern(self.run), self._on_reply))
        self._decls.append(
            s.liveliness().declare_subscriber(
                keys.alive_pattern(self.run), self._on_alive, history=True
            )
        )
        self._decls.append(s.liveliness().declare_token(keys.alive_key(self.run, keys.ENV)))
        deadline = time.monotonic() + self.start_timeout_s
        with self._cond:
            while True:
                missing = self._uncovered()
                if not missing:
                    break
                dead = [p.args for p in procs or [] if p.poll() is not None]
                left = deadline - time.monotonic()
                if left <= 0 or dead:
                    why = (
                        f"a worker process exited with code {procs[0].poll()}"
                        if dead and procs
                        else f"no worker started within {self.start_timeout_s:.0f} s"
                    )
                    raise UserError(
                        f"run {self.run}: {why}; agents without a live worker: {', '.join(missing)}"
                    )
                self._cond.wait(timeout=min(left, 0.2))
        del zenoh

    def _uncovered(self) -> list[str]:
        covered = {a for w in self._alive for a in self._agents_of.get(w, [])}
        return [a for a in self.all_agents if a not in covered]

    def reset(self) -> None:
        pass

    def close(self) -> None:
        """Tell the workers to leave, undeclare everything (before the session closes)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.session.put(keys.ctl_key(self.run), b"end")
        except Exception:
            pass
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:
                pass
        self._decls = []

    # ---- zenoh callbacks (zenoh threads) ----------------------------------------------------
    def _on_query(self, query: Any) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b"{}"
            if len(raw) > MAX_QUERY_BYTES:
                raise ValueError("oversized")
            ask = json.loads(raw)
            worker = keys.check_name(str(ask["worker"]), "worker")
            wanted = ask.get("agents")
        except (ValueError, KeyError, TypeError, UserError):
            with self._lock:
                self.diag.malformed += 1
            query.reply(keys.scene_key(self.run), json.dumps({"error": "malformed request"}))
            return
        if self.assignment is not None:
            mine = self.assignment.get(worker)
            if mine is None:
                query.reply(
                    keys.scene_key(self.run), json.dumps({"error": f"unknown worker {worker}"})
                )
                return
        else:
            if (
                not isinstance(wanted, list)
                or not wanted
                or not all(a in self.all_agents for a in wanted)
            ):
                query.reply(
                    keys.scene_key(self.run),
                    json.dumps({"error": f"agents must be among {', '.join(self.all_agents)}"}),
                )
                return
            mine = list(wanted)
        with self._cond:
            self._agents_of[worker] = mine
            self.diag.workers[worker] = mine
            self._cond.notify_all()
        body = {"scene": self.scene.model_dump(mode="json"), "agents": mine}
        query.reply(keys.scene_key(self.run), json.dumps(body))

    def _on_alive(self, sample: Any) -> None:
        import zenoh

        who = str(sample.key_expr).rsplit("/", 1)[-1]
        if who == keys.ENV or self._closed:  # workers leave when the run ends: not deaths
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(who)
                self._ever_alive.add(who)
            else:
                self._alive.discard(who)
                # the step being played, or the next one between steps
                step = self._current_step if self._current_step >= 0 else self._next_step
                self.diag.dead.setdefault(who, step)
                for a in self._agents_of.get(who, []):
                    self.lost.setdefault(a, step)
            self._cond.notify_all()

    def _on_reply(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        try:
            reply = decode_reply(data, self._action_spaces)
        except WireError:
            with self._lock:
                self.diag.malformed += 1
            return
        with self._cond:
            owned = set(self._agents_of.get(reply.worker, []))
            if reply.worker not in self._alive or not set(reply.actions) <= owned:
                self.diag.malformed += 1
                return
            if reply.step != self._current_step:
                self.diag.stale_replies += 1
                return
            self._replies[reply.worker] = reply
            self._arrival[reply.worker] = time.perf_counter()
            self._cond.notify_all()

    # ---- one step ---------------------------------------------------------------------------
    def dispatch(self, env: Any, obs: dict[str, Any], infos: dict[str, Any]) -> None:
        """Publish every live worker's bundle for the current step and render the next step's
        frames; the caller may then do its own work before ``act`` waits for the replies."""
        k = int(env.step_count)
        with self._cond:
            self._current_step = k
            self._replies = {}
            self._arrival = {}
            live = sorted(self._alive)
        t0 = time.perf_counter()
        for w in live:
            mine = [a for a in self._agents_of.get(w, []) if a in obs]
            self.session.put(keys.obs_key(self.run, w), encode_observations(k, obs, infos, mine))
        t1 = time.perf_counter()
        self._dispatched = (k, live, t0, t1)
        env.prefetch_frames()  # the next frames, while the workers think

    def act(self, env: Any, obs: dict[str, Any], infos: dict[str, Any]) -> HostStep:
        k = int(env.step_count)
        if self._dispatched is None or self._dispatched[0] != k:
            self.dispatch(env, obs, infos)
        assert self._dispatched is not None
        _k, live, t0, t1 = self._dispatched
        self._dispatched = None
        deadline = t1 + (self.first_step_deadline_s if k == 0 else self.step_deadline_s)
        with self._cond:
            while True:
                waiting = [w for w in live if w in self._alive and w not in self._replies]
                if not waiting:
                    break
                left = deadline - time.perf_counter()
                if left <= 0:
                    for w in waiting:
                        self.diag.late.setdefault(w, []).append(k)
                    break
                self._cond.wait(timeout=left)
            replies = dict(self._replies)
            last = max(self._arrival.values(), default=time.perf_counter())
            self._current_step = -1
            self._next_step = k + 1
        self.diag.publish_s.append(t1 - t0)
        self.diag.wait_s.append(last - t0)  # publish to the last reply
        self.diag.worker_busy_s.append(max((r.detect_s for r in replies.values()), default=0.0))
        actions: dict[str, Any] = {}
        dets: dict[str, list[Any]] = {a: [] for a in obs}
        ego = None
        images = 0
        for r in replies.values():
            actions.update(r.actions)
            dets.update(r.detections)
            images += r.images
            if r.ego is not None:
                ego = r.ego
        if ego is None:
            hosts = [w for w, agents in self._agents_of.items() if EGO in agents]
            if not any(w in self._alive for w in hosts):
                raise UserError(
                    f"run {self.run}: the ego's worker ({', '.join(hosts) or 'none'}) died "
                    f"before step {k}; the episode cannot go on without the ego"
                )
            ego = EgoStep()  # late this step: the ego saw nothing and sent nothing
        busy = max((r.detect_s for r in replies.values()), default=0.0)
        return HostStep(actions, dets, ego, images, 0.0, busy)


def spawn_workers(
    run: str, endpoint: str, assignment: dict[str, list[str]], record_dir: Path | None
) -> list[subprocess.Popen]:
    """Start ``mavsim agent`` processes for the assignment (same interpreter, own sessions)."""
    procs = []
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    for worker, agents in assignment.items():
        cmd = [
            sys.executable,
            "-m",
            "mavsim",
            "agent",
            "--run",
            run,
            "--worker-id",
            worker,
            "--agents",
            ",".join(agents),
            "--connect",
            endpoint,
            "--quiet",
        ]
        if record_dir is not None:
            cmd += ["--record", str(record_dir / f"{worker}.rrd")]
        procs.append(
            subprocess.Popen(
                cmd,
                env=env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
    return procs


def stop_workers(procs: list[subprocess.Popen], timeout_s: float = 10.0) -> None:
    """Wait for the workers to leave; kill the ones that do not (no stray processes)."""
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)
