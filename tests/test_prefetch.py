"""Training frames rendered in a child process: the same items, errors that say what failed,
and the same trained weights as rendering in line."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from agents.perception.prefetch import Prefetched


def test_prefetched_yields_the_iterators_items_in_order() -> None:
    # 10 items in chunks of 4: two whole chunks, a remainder, then the end
    with Prefetched(iter, (range(10),), chunk=4, depth=1) as items:
        assert list(items) == list(range(10))


def test_child_errors_name_the_exception() -> None:
    with (
        Prefetched(int, ("not a number",)) as items,
        pytest.raises(
            RuntimeError, match="training-frame process failed: ValueError: invalid literal"
        ),
    ):
        next(items)


def test_close_stops_the_child() -> None:
    items = Prefetched(iter, (range(1000),), chunk=1, depth=1)
    assert next(items) == 0
    items.close()
    assert not items._proc.is_alive()


def test_bad_chunk_is_refused() -> None:
    with pytest.raises(ValueError, match="chunk and depth must be >= 1"):
        Prefetched(iter, (range(3),), chunk=0)


def test_dense_training_gives_the_same_weights_with_and_without_prefetch() -> None:
    """A few real steps of the dense network: frames rendered in a child process train the
    same weights, bit for bit, as frames rendered in line (and the loss is finite)."""
    from agents.perception.train import preset_config, train

    cfg = preset_config("fast", steps=3, batch=4, shuffle_buffer=8, threads=1)
    inline, info = train(cfg, prefetch=False)
    child, info_child = train(cfg, prefetch=True)
    assert info["steps_done"] == info_child["steps_done"] == 3
    assert np.isfinite(info["history"][-1]["loss"])
    assert info["history"] == info_child["history"]
    for name, value in inline.state_dict().items():
        assert torch.equal(value, child.state_dict()[name]), name
    # and the frames do matter: another seed trains other weights
    other, _ = train(dataclasses.replace(cfg, seed=1), prefetch=False)
    assert not torch.equal(other.head.weight, inline.head.weight)


def _gone(pid: int) -> bool:
    """Whether process ``pid`` has exited (a zombie waiting to be reaped counts)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return any(line.startswith("State:") and "Z" in line for line in f)
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_child_exits_when_its_parent_dies_without_closing() -> None:
    """A trainer killed outright leaves no renderer running: the orphaned child, blocked on a
    full queue, notices its parent is gone and exits (without waiting to flush its queue)."""
    script = (
        "import itertools, os\n"
        "from agents.perception.prefetch import Prefetched\n"
        "if __name__ == '__main__':\n"
        # items bigger than a pipe's buffer: the child's queue thread blocks writing them
        "    items = Prefetched(itertools.repeat, (bytes(1_000_000),), chunk=1, depth=1)\n"
        "    next(items)\n"
        "    print(items._proc.pid, flush=True)\n"
        "    os._exit(0)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    pid = int(out.stdout.split()[-1])
    deadline = time.monotonic() + 20.0
    while not _gone(pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _gone(pid), f"the orphaned training-frame process {pid} is still running"
