"""Crash-safe outputs of ``mavsim run``: names, checks before the episode, atomic JSON, signals.

- Default names carry what distinguishes a run: ``SCENE_POLICY_seedN_HASH`` where HASH is a
  short hash of the fully resolved scene (steps and every override included), and a default
  name that is taken gets a fresh suffix (``-2``, ``-3``...); an explicit path that exists is
  refused unless ``--overwrite``.
- Every output path is checked (folder creatable, writable, not a folder) before the episode.
- Summaries are written atomically (temporary file, then rename), without NaN or infinity.
- SIGINT / SIGTERM end the episode at the next step; the caller writes a partial summary.
"""

from __future__ import annotations

import hashlib
import json
import math
import signal
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mavsim.errors import UserError

if TYPE_CHECKING:
    from mavsim.scene.schema import Scene

MAX_FRESH_NAMES = 1000


def scene_hash(scene: Scene) -> str:
    """8 hex digits of the SHA-256 of the resolved scene (canonical JSON)."""
    text = json.dumps(scene.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:8]


def default_stem(scene: Scene) -> str:
    """``SCENE_POLICY_seedN_HASH``: two runs that differ in anything get different names."""
    return f"{scene.name}_{scene.episode.policy}_seed{scene.seed}_{scene_hash(scene)}"


def fresh_stem(folder: Path, stem: str, suffixes: tuple[str, ...]) -> str:
    """``stem``, or ``stem-2``, ``stem-3``... the first with no file of any of ``suffixes``."""
    for i in range(1, MAX_FRESH_NAMES + 1):
        cand = stem if i == 1 else f"{stem}-{i}"
        if not any((folder / f"{cand}{s}").exists() for s in suffixes):
            return cand
    raise UserError(f"{folder}: {MAX_FRESH_NAMES} runs named {stem}-N already; clean up")


def check_output(path: Path, what: str, *, overwrite: bool) -> None:
    """Refuse (one line) an output path that cannot be written, or exists without overwrite."""
    if path.is_dir():
        raise UserError(f"{what}: {path} is a folder; give a file path")
    if path.exists() and not overwrite:
        raise UserError(f"{what}: {path} exists; pass --overwrite or choose another path")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".mavsim-check-"):
            pass
    except OSError as exc:
        raise UserError(f"{what}: cannot write to {parent} ({exc.strerror or exc})") from None


def finite_json(obj: Any) -> Any:
    """``obj`` with every NaN / infinity replaced by None (JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    return obj


def non_finite_paths(obj: Any, prefix: str = "") -> list[str]:
    """Paths of the NaN / infinite floats in ``obj`` (``a.b[2]``)."""
    if isinstance(obj, float):
        return [] if math.isfinite(obj) else [prefix or "(top level)"]
    out: list[str] = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += non_finite_paths(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            out += non_finite_paths(v, f"{prefix}[{i}]")
    return out


def dumps_summary(summary: dict[str, Any]) -> str:
    """The summary as ``mavsim run`` writes it; a NaN / infinity becomes null and is listed
    under ``non_finite`` (never invalid JSON)."""
    bad = non_finite_paths(summary)
    if bad:
        summary = {**finite_json(summary), "non_finite": bad}
    return json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file in the same folder and a
    rename (``transport.atomic.write_bytes_atomic``; imported here: the light commands that
    import this module load no ``transport``)."""
    from transport.atomic import write_bytes_atomic

    write_bytes_atomic(path, text.encode("utf-8"))


class StopSignal:
    """Set by the first SIGINT / SIGTERM; a second one interrupts at once."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name


@contextmanager
def stop_on_signals() -> Iterator[StopSignal]:
    """Within the block, SIGINT and SIGTERM ask the episode to stop at the next step."""
    stop = StopSignal()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def handler(signum: int, _frame: Any) -> None:
        if stop.signum is not None:
            raise KeyboardInterrupt
        stop.signum = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in old.items():
            signal.signal(s, h)
