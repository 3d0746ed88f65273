"""Payload-aware floors: the blocks and power each helper needs to carry its messages.

A helper's payload per CP step is a list of messages (its Detections message, or its frame's
JPEG stripes). A message of b bytes over a grant of w blocks is ceil(b / TB(w)) packets and
arrives whole with probability PDR(d, P)^packets (packets fail independently in the link
model). The floors of helper i are the fewest blocks w_i with which every message can reach
``target`` at some power within the bounds, the step's packets fit in its subframes, and the
lowest power P_i (on a 0.1 dB grid) that then reaches ``target``.

When the floors cannot all be met (a helper cannot reach the target even alone with every
block at p_max, or the floors add up to more than w_T or P_T), the rule is **fewer helpers**:
a helper that cannot reach the target alone is dropped; then, while the floors do not fit,
the helper with the largest block floor (ties: the larger power floor, then the later one) is
dropped. A grant is never given that cannot carry its message at the target.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from transport.cv2x.transport_block import transport_block_bytes
from transport.units import dbm_to_mw

POWER_STEP_DB = 0.1

MessageSizes = Callable[[int], list[int]]
"""w (blocks granted) -> the byte sizes of one helper's messages in one CP step."""


@dataclass(frozen=True)
class PayloadFloors:
    """Per helper (M,): kept, block floor, power floor (dBm), packets per step, why dropped."""

    kept: NDArray[np.bool_]
    w_floor: NDArray[np.int64]
    p_floor_dbm: NDArray[np.float64]
    packets: NDArray[np.int64]
    dropped_because: tuple[str | None, ...]


def packets_per_message(sizes_bytes: list[int], rbs: int) -> list[int]:
    """Transport blocks each message needs over ``rbs`` blocks (at least one each)."""
    tb = transport_block_bytes(rbs)
    return [max(1, math.ceil(b / tb)) for b in sizes_bytes]


def payload_floors(
    distances_m: NDArray[np.float64],
    message_sizes: list[MessageSizes],
    pdr_at: Callable[[float, NDArray[np.float64]], NDArray[np.float64]],
    target: float,
    w_total: int,
    p_total_mw: float,
    p_min_dbm: float,
    p_max_dbm: float,
    step_subframes: int,
) -> PayloadFloors:
    """The floors of every helper and which helpers the fewer-helpers rule keeps.

    Args:
        distances_m: helper-ego distances (M,).
        message_sizes: per helper, w -> its messages' sizes in bytes for one step.
        pdr_at: (distance, powers in dBm) -> packet delivery ratio of the link at each power.
        target: delivery probability every message must reach (0 < target < 1).
        w_total, p_total_mw, p_min_dbm, p_max_dbm: the ego's budget and power bounds.
        step_subframes: subframes in one CP step (a step's packets must fit in them).
    """
    m = len(distances_m)
    powers = np.arange(p_min_dbm, p_max_dbm + 1e-9, POWER_STEP_DB)
    if powers.size == 0 or powers[-1] < p_max_dbm - 1e-9:
        powers = np.append(powers, p_max_dbm)
    w_floor = np.zeros(m, dtype=np.int64)
    p_floor = np.full(m, np.nan)
    packets = np.zeros(m, dtype=np.int64)
    why: list[str | None] = [None] * m
    for i in range(m):
        pdr = np.asarray(pdr_at(float(distances_m[i]), powers), dtype=np.float64)
        found = False
        for w in range(1, w_total + 1):
            n = packets_per_message(message_sizes[i](w), w)
            if sum(n) > step_subframes:
                continue
            ok = pdr ** max(n) >= target
            if not np.any(ok):
                continue
            k = int(np.argmax(ok))
            w_floor[i], p_floor[i], packets[i] = w, float(powers[k]), sum(n)
            found = True
            break
        if not found:
            why[i] = "cannot reach the delivery target alone"
    kept = np.array([w is None for w in why])

    def fits() -> bool:
        used_w = int(w_floor[kept].sum())
        used_p = float(np.sum(dbm_to_mw(p_floor[kept]))) if kept.any() else 0.0
        return used_w <= w_total and used_p <= p_total_mw

    while kept.any() and not fits():
        idx = np.flatnonzero(kept)
        order = sorted(idx, key=lambda j: (w_floor[j], p_floor[j], j))
        drop = order[-1]
        kept[drop] = False
        why[drop] = "floors of the kept helpers exceed w_T or P_T"
    return PayloadFloors(kept, w_floor, p_floor, packets, tuple(why))
