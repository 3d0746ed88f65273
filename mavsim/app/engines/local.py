"""The local engine: a ``spawn`` process pool on this machine (this process with one worker)."""

from __future__ import annotations

import multiprocessing as mp
import os
from typing import Any

from mavsim.app.engines.worker import call, call_packed, init_worker


def run_local(
    tasks: list[dict[str, Any]],
    fn: str,
    workers: int | None,
    on_done: Any,
    catch_errors: bool,
    pool_of_one: bool = False,
) -> list[dict[str, Any]]:
    """Run ``tasks`` over ``workers`` spawned processes (one worker runs in this process
    unless ``pool_of_one``); results in task order."""
    n = max(1, min(workers or os.cpu_count() or 1, len(tasks) or 1))
    out: list[dict[str, Any] | None] = [None] * len(tasks)
    indexed = [{**t, "_index": i} for i, t in enumerate(tasks)]
    if n == 1 and not pool_of_one:  # in this process (task functions scope their warnings)
        results = (call(fn, t, catch_errors) for t in indexed)
        for r in results:
            out[r["task"]["_index"]] = r
            if on_done is not None:
                on_done(r)
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(n, initializer=init_worker) as pool:
            args = [(fn, t, catch_errors) for t in indexed]
            for r in pool.imap_unordered(call_packed, args, chunksize=1):
                out[r["task"]["_index"]] = r
                if on_done is not None:
                    on_done(r)
    return [r for r in out if r is not None]
