"""The Ray engine: one actor per worker process, each loading its models once, fed one task
at a time from this process (so a slow task never holds a queue of others behind it).

With no ``address`` it starts a private Ray instance for the call, bound to loopback with the
dashboard off, and shuts it down afterwards; with ``auto`` or ``HOST:PORT`` it joins a running
cluster and leaves it running. Only plain data crosses: the task function's import path and
the task dict go in, the result dict comes out.
"""

from __future__ import annotations

import os
import re
import time
from collections import deque
from typing import Any

from mavsim.errors import UserError

LOOPBACK_ENV = {
    # Ray binds its servers to all interfaces unless the node's address is loopback; on Linux
    # it only keeps 127.0.0.1 as the node address when "clusters" are off (as on macOS).
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RAY_USAGE_STATS_ENABLED": "0",
}
_ADDRESS = re.compile(r"^(auto|ray://[A-Za-z0-9.\-]+:\d{1,5}|[A-Za-z0-9.\-]+:\d{1,5})$")
_ACTOR: Any = None
_POOL: list[Any] = []
_POOL_JOB: list[str] = []
"""Actors kept between calls while this process stays connected to a cluster it joined (their
processes have loaded their models already); a private instance takes its actors down."""


def check_address(address: str) -> None:
    """``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``, else ``UserError``."""
    if len(address) > 300 or not _ADDRESS.match(address):
        raise UserError(f"--address {address!r}: expected auto or HOST:PORT (e.g. 10.0.0.5:6379)")


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UserError("--engine ray needs Ray: pip install 'mavsim[ray]' (ray 2.61)") from None
    return ray


def _actor_class() -> Any:
    """The worker actor (defined on first use, so importing this module does not import Ray)."""
    global _ACTOR
    if _ACTOR is None:
        ray = _ray()

        @ray.remote(num_cpus=1)
        class TaskWorker:
            """One worker process: set up once, then run task after task."""

            def __init__(self) -> None:
                from mavsim.app.engines.worker import init_worker

                init_worker()
                self.tasks_run = 0

            def run(self, fn: str, task: dict[str, Any], catch_errors: bool) -> dict[str, Any]:
                from mavsim.app.engines.worker import call

                self.tasks_run += 1
                return call(fn, task, catch_errors)

            def where(self) -> dict[str, Any]:
                """This worker's process, node and how many tasks it ran (for tests, tools)."""
                return {
                    "pid": os.getpid(),
                    "node_id": ray.get_runtime_context().get_node_id(),
                    "tasks_run": self.tasks_run,
                }

        _ACTOR = TaskWorker
    return _ACTOR


def start_local(num_cpus: int, temp_dir: str | None = None) -> None:
    """Start a private Ray instance on loopback (dashboard off, no usage stats, quiet)."""
    for k, v in LOOPBACK_ENV.items():
        os.environ.setdefault(k, v)
    ray = _ray()
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False  # in case Ray was imported before the env was set
    kwargs: dict[str, Any] = {"_temp_dir": temp_dir} if temp_dir else {}
    ray.init(
        num_cpus=num_cpus,
        include_dashboard=False,
        configure_logging=False,
        log_to_driver=False,
        **kwargs,
    )


def _connect(address: str | None, workers: int | None) -> bool:
    """Connect (or start); True when this call started Ray and must shut it down."""
    ray = _ray()
    if ray.is_initialized():
        return False
    if address is None:
        start_local(workers or os.cpu_count() or 1)
        return True
    try:
        ray.init(address=address, configure_logging=False, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise UserError(f"--address {address!r}: cannot join the Ray cluster: {exc}") from None
    return True


def cluster_cpus() -> int:
    """Whole CPUs the connected Ray cluster offers."""
    return int(_ray().cluster_resources().get("CPU", 1))


def _dead_actor_result(task: dict[str, Any], exc: BaseException, wall_s: float) -> dict[str, Any]:
    from mavsim.app.engines.worker import error_result

    return error_result(task, exc, wall_s)


def run_ray(
    tasks: list[dict[str, Any]],
    fn: str,
    workers: int | None,
    on_done: Any,
    address: str | None,
    catch_errors: bool,
) -> list[dict[str, Any]]:
    """Run ``tasks`` on ``workers`` actors (default: every CPU of the cluster)."""
    if not tasks:
        return []
    ray = _ray()
    started = _connect(address, workers)
    try:
        # at most one actor per CPU: an actor that cannot be placed would hold its cell forever
        n = max(1, min(workers or cluster_cpus(), cluster_cpus(), len(tasks)))
        return _dispatch(ray, tasks, fn, actors(n), on_done, catch_errors)
    finally:
        if started:
            release()
            ray.shutdown()


def actors(n: int) -> list[Any]:
    """``n`` worker actors, reusing the ones this process started before."""
    cls = _actor_class()
    job = _ray().get_runtime_context().get_job_id()
    if _POOL_JOB != [job]:  # another connection: the old handles are gone with it
        _POOL.clear()
        _POOL_JOB[:] = [job]
    while len(_POOL) < n:
        _POOL.append(cls.remote())
    return _POOL[:n]


def release() -> None:
    """Kill the kept actors (their processes end)."""
    ray = _ray()
    while _POOL:
        a = _POOL.pop()
        if ray.is_initialized():
            ray.kill(a)


def _dispatch(
    ray: Any,
    tasks: list[dict[str, Any]],
    fn: str,
    workers: list[Any],
    on_done: Any,
    catch_errors: bool,
) -> list[dict[str, Any]]:
    todo = deque({**t, "_index": i} for i, t in enumerate(tasks))
    out: list[dict[str, Any] | None] = [None] * len(tasks)
    running: dict[Any, tuple[Any, dict[str, Any], float]] = {}

    def submit(actor: Any) -> None:
        if todo:
            t = todo.popleft()
            running[actor.run.remote(fn, t, catch_errors)] = (actor, t, time.perf_counter())

    for a in workers:
        submit(a)
    while running:
        ready, _ = ray.wait(list(running), num_returns=1)
        ref = ready[0]
        actor, task, t0 = running.pop(ref)
        try:
            r = ray.get(ref)
        except ray.exceptions.RayActorError as exc:  # the process died: replace it
            if not catch_errors:
                raise
            r = _dead_actor_result(task, exc, time.perf_counter() - t0)
            _POOL[_POOL.index(actor)] = actor = _actor_class().remote()
        except ray.exceptions.RayTaskError as exc:
            if not catch_errors:
                raise exc.as_instanceof_cause() from None
            r = _dead_actor_result(task, exc, time.perf_counter() - t0)
        out[task["_index"]] = r
        if on_done is not None:
            on_done(r)
        submit(actor)
    return [r for r in out if r is not None]
