"""What runs inside a worker process of either engine: one set-up, then task after task."""

from __future__ import annotations

import importlib
import time
import traceback
import warnings
from collections.abc import Callable
from typing import Any

ALLOWED_PREFIX = "mavsim.app."
MAX_ERROR_CHARS = 4000


def init_worker() -> None:
    """Process set-up: one torch thread per worker (the engine owns the cores)."""
    import torch

    torch.set_num_threads(1)
    warnings.simplefilter("ignore")


def resolve(fn: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """The function named ``"module:function"``; only modules under ``mavsim.app``."""
    module, sep, name = fn.partition(":")
    if not sep or not module.startswith(ALLOWED_PREFIX) or not name.isidentifier():
        raise ValueError(f"task function {fn!r}: expected mavsim.app.MODULE:FUNCTION")
    return getattr(importlib.import_module(module), name)


def error_result(task: dict[str, Any], exc: BaseException, wall_s: float) -> dict[str, Any]:
    """The result of a task that raised: its error as one line and the traceback's tail."""
    tb = "".join(traceback.format_exception(exc))[-MAX_ERROR_CHARS:]
    line = " ".join(f"{type(exc).__name__}: {exc}".split())[:MAX_ERROR_CHARS]
    return {"task": task, "error": line, "traceback": tb, "wall_s": wall_s}


def call(fn: str, task: dict[str, Any], catch_errors: bool = False) -> dict[str, Any]:
    """Run one task with ``fn``; with ``catch_errors`` an exception becomes an error result."""
    t0 = time.perf_counter()
    try:
        return resolve(fn)(task)
    except Exception as exc:
        if not catch_errors:
            raise
        return error_result(task, exc, time.perf_counter() - t0)


def call_packed(args: tuple[str, dict[str, Any], bool]) -> dict[str, Any]:
    """``call(*args)``, for ``Pool.imap_unordered``."""
    return call(*args)
