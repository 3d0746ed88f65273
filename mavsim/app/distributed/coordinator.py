"""The env side of a distributed run: agents live in worker processes, reached over zenoh only.

``DistributedAgents`` is an ``AgentHost`` (mavsim/app/hosts.py): each step it publishes every
live worker's observation bundle, renders the next step's frames while the workers think
(frames depend on world time only), and waits for the replies of every live worker: lockstep,
so a slow worker never changes the result. A worker whose liveliness token disappears is dead
from that step on (its agents send nothing and the ego re-selects among the volunteers still
answering); a worker slower than ``step_deadline_s`` is only noted (``late_steps``); a step
that waits longer than ``stall_limit_s`` fails the run loudly (``RunFailed``).

Every payload is sealed with the run's secret (``transport.seal``) and bound to its key; a
reply's sender is the key it arrives on. Bytes that do not open or decode are counted and
ignored. Packet fates are a function of the seed, so a run gives the in-process summary.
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
from mavsim.errors import RunFailed, UserError
from mavsim.scene.schema import Scene
from transport.seal import SECRET_ENV, Sealer, SealError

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
        sealer: seals and opens every payload with the run's secret.
        step_deadline_s: a worker slower than this is noted late (a diagnostic; the step
            still waits for it).
        stall_limit_s: a step that waits this long for a live worker fails the run.
        start_timeout_s: how long ``start`` waits for every agent to have a live worker.
    """

    def __init__(
        self,
        scene: Scene,
        run: str,
        session: Any,
        assignment: dict[str, list[str]] | None,
        *,
        sealer: Sealer,
        step_deadline_s: float = 10.0,
        stall_limit_s: float = 600.0,
        start_timeout_s: float = 60.0,
    ) -> None:
        self.scene, self.run, self.session = scene, keys.check_name(run, "run id"), session
        self.all_agents = ["ego", *(f"vehicle_{k + 1}" for k in range(scene.cp.volunteers))]
        self.assignment = assignment
        self.sealer = sealer
        self.step_deadline_s = step_deadline_s
        self.stall_limit_s = stall_limit_s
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
        self._decls.append(s.declare_queryable(keys.scene_pattern(self.run), self._on_query))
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
            key = keys.ctl_key(self.run)
            self.session.put(key, self.sealer.seal(key, b"end"))
        except Exception:
            pass
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:
                pass
        self._decls = []

    # ---- zenoh callbacks (zenoh threads) ----------------------------------------------------
    def _answer(self, query: Any, body: dict[str, Any]) -> None:
        key = str(query.key_expr)
        sealed = self.sealer.seal(keys.answer_aad(key), json.dumps(body).encode())
        query.reply(key, sealed)

    def _on_query(self, query: Any) -> None:
        key = str(query.key_expr)
        try:
            worker = keys.check_name(keys.last_chunk(key), "worker")
            raw = query.payload.to_bytes() if query.payload is not None else b""
            ask = json.loads(self.sealer.open(key, raw, MAX_QUERY_BYTES))
            wanted = ask.get("agents")
        except (ValueError, KeyError, TypeError, AttributeError, UserError, SealError):
            with self._lock:
                self.diag.malformed += 1
            return  # no answer: a peer without the secret learns nothing, not even the scene
        if self.assignment is not None:
            mine = self.assignment.get(worker)
            if mine is None:
                self._answer(query, {"error": f"unknown worker {worker}"})
                return
        else:
            if (
                not isinstance(wanted, list)
                or not wanted
                or not all(a in self.all_agents for a in wanted)
            ):
                self._answer(query, {"error": f"agents must be among {', '.join(self.all_agents)}"})
                return
            mine = list(wanted)
        with self._cond:
            self._agents_of[worker] = mine
            self.diag.workers[worker] = mine
            self._cond.notify_all()
        self._answer(query, {"scene": self.scene.model_dump(mode="json"), "agents": mine})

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
        key = str(sample.key_expr)
        worker = keys.last_chunk(key)  # the sender is the key, never the payload
        try:
            data = self.sealer.open(key, sample.payload.to_bytes())
            reply = decode_reply(data, self._action_spaces)
        except (WireError, SealError):
            with self._lock:
                self.diag.malformed += 1
            return
        with self._cond:
            owned = set(self._agents_of.get(worker, []))
            if (
                reply.worker != worker
                or worker not in self._alive
                or not set(reply.actions) <= owned
            ):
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
            key = keys.obs_key(self.run, w)
            self.session.put(key, self.sealer.seal(key, encode_observations(k, obs, infos, mine)))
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
        late_at, stall_at = t1 + self.step_deadline_s, t1 + self.stall_limit_s
        with self._cond:
            noted_late = False
            while True:
                # lockstep: every live worker answers; only its death (liveliness) excuses it
                waiting = [w for w in live if w in self._alive and w not in self._replies]
                if not waiting:
                    break
                now = time.perf_counter()
                if now >= late_at and not noted_late:
                    noted_late = True
                    for w in waiting:
                        self.diag.late.setdefault(w, []).append(k)
                if now >= stall_at:
                    raise RunFailed(
                        f"run {self.run}: step {k}: no reply from live worker(s) "
                        f"{', '.join(waiting)} within the stall limit of "
                        f"{self.stall_limit_s:g} s (--stall-limit-s); the run stops rather "
                        "than change its result"
                    )
                wake = stall_at if noted_late else min(late_at, stall_at)
                self._cond.wait(timeout=max(1e-3, wake - now))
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
    run: str,
    endpoint: str,
    assignment: dict[str, list[str]],
    record_dir: Path | None,
    secret: bytes,
) -> list[subprocess.Popen]:
    """Start ``mavsim agent`` processes for the assignment (same interpreter, own sessions);
    the run's secret goes through their environment (readable by this user only), never
    their command line (readable by every local user in ``ps``)."""
    procs = []
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "PYTHONUNBUFFERED": "1",
        SECRET_ENV: secret.hex(),
    }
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
