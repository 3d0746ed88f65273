"""mavsim's on-disk cache of derived numbers (one folder per kind), and float64 tables in it.

The folder is ``$MAVSIM_CACHE_DIR``, else ``$XDG_CACHE_HOME/mavsim``, else ``~/.cache/mavsim``.
A table is stored under a key that names everything it was computed from; a file that cannot
be read back exactly as written (truncated, another shape or dtype, an object array) is
ignored and computed again, and a cache that cannot be written is skipped: the cache changes
how fast a result comes, never the result.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import platform
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from transport.atomic import write_bytes_atomic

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


def load_table(kind: str, key: str, shape: tuple[int, int]) -> NDArray[np.float64] | None:
    """The float64 table of ``shape`` stored under ``key``, or None where there is none that
    reads back whole (the header is checked against ``shape`` and the file's size before any
    data is read)."""
    path = cache_root() / kind / f"{key}.npy"
    try:
        size = path.stat().st_size
        if size > MAX_TABLE_BYTES:
            return None
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                header = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                header = np.lib.format.read_array_header_2_0(f)
            else:
                return None
            got_shape, fortran, dtype = header
            count = int(np.prod(shape))
            if (
                tuple(got_shape) != tuple(shape)
                or fortran
                or dtype != np.dtype("<f8")
                or f.tell() + 8 * count != size
            ):
                return None
            data = f.read(8 * count)
    except (OSError, ValueError, EOFError):
        return None
    if len(data) != 8 * count:
        return None
    return np.frombuffer(data, dtype="<f8").reshape(shape).copy()


def save_table(kind: str, key: str, table: NDArray[np.float64]) -> None:
    """Store ``table`` under ``key`` (``write_bytes_atomic``: readers in other processes never
    see half a file); a cache that cannot be written is skipped."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(table, dtype="<f8"), allow_pickle=False)
    try:
        write_bytes_atomic(cache_root() / kind / f"{key}.npy", buf.getvalue())
    except OSError:
        return


def host_features() -> list[str]:
    """The machine and the SIMD features numpy runs on: numpy picks its float64 exp / log
    kernels by CPU, so a table is only exact on a host like the one that computed it."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # another numpy layout: the machine alone
        features = {}
    return [platform.machine(), *sorted(k for k, v in features.items() if v)]
