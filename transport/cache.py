"""mavsim's on-disk cache of derived numbers (one folder per kind), and float64 tables in it.

The folder is ``$MAVSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/mavsim``, else ``~/.cache/mavsim``.
A table is stored under a key that names everything it was computed from; a file that cannot
be read back exactly as written (truncated, another shape or dtype, an object array) is
ignored and computed again, and a cache that cannot be written is skipped: the cache changes
how fast a result comes, never the result.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

CACHE_ENV = "MAVSIM_CACHE_DIR"
MAX_TABLE_BYTES = 64 << 20  # a cached table larger than this is not read


def cache_root() -> Path:
    """``$MAVSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/mavsim``, else ``~/.cache/mavsim``."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg) / "mavsim" if xdg else Path.home() / ".cache" / "mavsim"


def table_key(**parts: object) -> str:
    """A hex key for the JSON of ``parts`` (sorted; floats as ``repr``, so exact)."""
    text = json.dumps(parts, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


def load_table(kind: str, key: str, rows: int) -> NDArray[np.float64] | None:
    """The float64 table (``rows`` rows) stored under ``key``, or None where there is none that
    reads back whole."""
    path = cache_root() / kind / f"{key}.npy"
    try:
        if path.stat().st_size > MAX_TABLE_BYTES:
            return None
        table = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if table.dtype != np.float64 or table.ndim != 2 or table.shape[0] != rows:
        return None
    return table


def save_table(kind: str, key: str, table: NDArray[np.float64]) -> None:
    """Store ``table`` under ``key`` (written to a temporary file, then renamed: readers in
    other processes never see half a file); a cache that cannot be written is skipped."""
    folder = cache_root() / kind
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    except OSError:
        return
    try:
        with os.fdopen(fd, "wb") as f:
            np.save(f, np.ascontiguousarray(table, dtype=np.float64), allow_pickle=False)
        os.replace(tmp, folder / f"{key}.npy")
    except OSError:
        Path(tmp).unlink(missing_ok=True)
