"""Training frames rendered in a child process while this one trains on the previous ones.

Rendering a training frame costs about 8 ms on one core (a new world and renderer every 12
views), a fifth of a dense-network step's time when it runs in line. In a child process the
renders overlap the torch work (a thread would not: the renderer's Python parts hold the GIL).
The frames and their order are the iterator's own, so training gives the same weights either
way. The child is this package's own (``spawn``: no torch state forked); items cross in
``multiprocessing`` queues between the two processes only, never over a network.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

T = TypeVar("T")

POLL_S = 1.0  # how often a blocked side checks that the other is still there


def _put(out: Any, item: tuple[str, Any], parent_pid: int) -> bool:
    """Put ``item``, waiting while the queue is full; False if the parent is gone."""
    while True:
        try:
            out.put(item, timeout=POLL_S)
            return True
        except queue.Full:
            if os.getppid() != parent_pid:  # orphaned: nobody will read
                out.cancel_join_thread()  # exit without flushing into a pipe nobody reads
                return False


def _produce(
    factory: Callable[..., Iterator[Any]], args: tuple, chunk: int, out: Any, parent_pid: int
) -> None:
    """The child: ``factory(*args)``'s items, ``chunk`` at a time, until the parent goes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        block: list[Any] = []
        for item in factory(*args):
            block.append(item)
            if len(block) == chunk:
                if not _put(out, ("items", block), parent_pid):
                    return
                block = []
        if block and not _put(out, ("items", block), parent_pid):
            return
        _put(out, ("end", None), parent_pid)
    except BaseException as exc:  # reported to the parent, which raises it there
        _put(out, ("error", f"{type(exc).__name__}: {exc}"), parent_pid)


class Prefetched(Generic[T]):
    """Iterate ``factory(*args)`` computed in a child process, up to ``depth`` chunks ahead.

    ``factory`` must be a module-level function (the child imports it by name). Use as a
    context manager, or call ``close()``: the child is stopped either way. As with any
    ``spawn`` child, a script that starts one must do so under ``if __name__ == "__main__":``.

    Raises:
        RuntimeError: the child failed (its exception's type and message) or died.
    """

    def __init__(
        self,
        factory: Callable[..., Iterator[T]],
        args: tuple = (),
        chunk: int = 32,
        depth: int = 3,
    ) -> None:
        if chunk < 1 or depth < 1:
            raise ValueError(f"chunk and depth must be >= 1, got {chunk}, {depth}")
        ctx = mp.get_context("spawn")
        self._queue = ctx.Queue(maxsize=depth)
        self._buffer: deque[T] = deque()
        self._done = False
        self._proc = ctx.Process(
            target=_produce,
            args=(factory, args, chunk, self._queue, os.getpid()),
            name="mavsim-training-frames",
            daemon=True,
        )
        self._proc.start()

    def __iter__(self) -> Iterator[T]:
        return self

    def __next__(self) -> T:
        while not self._buffer:
            if self._done:
                raise StopIteration
            try:
                kind, payload = self._queue.get(timeout=POLL_S)
            except queue.Empty:
                if not self._proc.is_alive():
                    raise RuntimeError(
                        f"the training-frame process died (exit code {self._proc.exitcode}); "
                        "a script that trains must start it under `if __name__ == "
                        "'__main__':` (the child imports the script), or pass prefetch=False"
                    ) from None
                continue
            if kind == "error":
                raise RuntimeError(f"the training-frame process failed: {payload}")
            if kind == "end":
                self._done = True
                continue
            self._buffer.extend(payload)
        return self._buffer.popleft()

    def close(self) -> None:
        """Stop the child and release the queue."""
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join(timeout=10.0)
        self._queue.close()
        self._queue.cancel_join_thread()

    def __enter__(self) -> Prefetched[T]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
