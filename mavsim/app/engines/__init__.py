"""Where tasks run: ``local`` (a ``spawn`` process pool on this machine) or ``ray`` (actors on
a Ray instance: a fresh one on loopback, or a cluster at ``address``).

A task is a plain dict and a result a JSON-able dict; the function that runs a task is named
by its import path (``"module:function"``), so nothing of ours is pickled across processes or
machines beyond dicts, lists, strings and numbers. ``run_tasks`` is the one entry point both
engines implement; results come back in the order of the tasks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mavsim.errors import UserError

ENGINES: tuple[str, ...] = ("local", "ray")
DEFAULT_ENGINE = "local"

OnDone = Callable[[dict[str, Any]], None]


def check_engine(engine: str, address: str | None = None) -> None:
    """Raise ``UserError`` for an unknown engine or an ``address`` without Ray."""
    if engine not in ENGINES:
        raise UserError(f"--engine {engine!r}: allowed: {', '.join(ENGINES)}")
    if address is not None and engine != "ray":
        raise UserError(f"--address {address!r}: only with --engine ray")
    if address is not None:
        from mavsim.app.engines.ray_engine import check_address

        check_address(address)


def run_tasks(
    tasks: list[dict[str, Any]],
    fn: str,
    *,
    engine: str = DEFAULT_ENGINE,
    workers: int | None = None,
    on_done: OnDone | None = None,
    address: str | None = None,
    catch_errors: bool = False,
) -> list[dict[str, Any]]:
    """Run ``fn`` (``"module:function"``, taking one task dict) over ``tasks``.

    Args:
        tasks: plain-dict tasks.
        fn: import path of the task function (``mavsim.app.*`` only).
        engine: ``local`` or ``ray``.
        workers: worker processes (default: this machine's cores, or the Ray cluster's CPUs).
        on_done: called with each finished result, in completion order.
        address: Ray only: ``auto`` or ``HOST:PORT`` of a running cluster (default: start a
            private instance on loopback for this call).
        catch_errors: a failing task gives ``{"task", "error", "wall_s"}`` instead of raising.

    Returns:
        One result per task, in the order of ``tasks``.
    """
    check_engine(engine, address)
    if engine == "ray":
        from mavsim.app.engines.ray_engine import run_ray

        return run_ray(tasks, fn, workers, on_done, address, catch_errors)
    from mavsim.app.engines.local import run_local

    return run_local(tasks, fn, workers, on_done, catch_errors)
