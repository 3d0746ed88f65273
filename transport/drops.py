"""Counter-based drop draws: a uniform in [0, 1) that is a pure function of its keys.

``u = mix(seed, step, sender, receiver, seq, packet_index)`` with the splitmix64 finaliser;
agent names hash to 64 bits with BLAKE2b. No global RNG, no state: any process that knows the
keys draws the same number.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

_M64 = 0xFFFFFFFFFFFFFFFF
# splitmix64's constants, shared by the numpy and the Python-int versions
_GOLDEN_INT, _MUL1_INT, _MUL2_INT = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
_GOLDEN = np.uint64(_GOLDEN_INT)


def name_hash(name: str | int) -> int:
    """A stable 64-bit id of an agent name (ints pass through)."""
    if isinstance(name, int):
        return name & _M64
    return _str_hash(name)


@lru_cache(maxsize=4096)
def _str_hash(name: str) -> int:
    return int.from_bytes(hashlib.blake2b(name.encode(), digest_size=8).digest(), "little")


def _splitmix_int(x: int) -> int:
    """``_splitmix`` on one Python int (the same 64-bit arithmetic, without numpy's overhead)."""
    x = (x + _GOLDEN_INT) & _M64
    x = ((x ^ (x >> 30)) * _MUL1_INT) & _M64
    x = ((x ^ (x >> 27)) * _MUL2_INT) & _M64
    return x ^ (x >> 31)


def drop_uniform_one(
    seed: int, step: int, sender: str | int, receiver: str | int, seq: int, packet_index: int
) -> float:
    """``drop_uniform`` for one packet, as a float: the same number, about 7x sooner."""
    h = _splitmix_int(seed & _M64)
    for k in (name_hash(sender), name_hash(receiver), step & _M64, seq & _M64, packet_index & _M64):
        h = _splitmix_int(h ^ k)
    return (h >> 11) * (1.0 / 9007199254740992.0)


def _splitmix(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    x = x + _GOLDEN
    x = (x ^ (x >> np.uint64(30))) * np.uint64(_MUL1_INT)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(_MUL2_INT)
    return x ^ (x >> np.uint64(31))


def drop_uniform(
    seed: int,
    step: ArrayLike,
    sender: str | int,
    receiver: str | int,
    seq: ArrayLike,
    packet_index: ArrayLike,
) -> NDArray[np.float64]:
    """Uniform draws in [0, 1), one per broadcast element of (step, seq, packet_index)."""
    keys = [np.asarray(k, dtype=np.int64).astype(np.uint64) for k in (step, seq, packet_index)]
    shape = np.broadcast_shapes(*(k.shape for k in keys))
    h = np.full(shape, np.uint64(seed & 0xFFFFFFFFFFFFFFFF), dtype=np.uint64)
    with np.errstate(over="ignore"):
        h = _splitmix(h)
        for k in (np.uint64(name_hash(sender)), np.uint64(name_hash(receiver)), *keys):
            h = _splitmix(h ^ k)
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)
