"""Injected link faults: a dead radio, forced drops by cause (``LossyLink(faults=...)``).

A fault is decided by the receiver's link like any loss, from seeded draws only, so a faulty
run loses the same packets in one process or many. A forced drop takes an independent draw
(the channel seed with ``FAULT_SALT``), before the link model's own: a packet survives a forced
drop of probability p and a link of PDR q with probability (1 - p) q.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from transport.drops import drop_uniform, drop_uniform_one

DEAD_RADIO = "dead_radio"
ANY = "*"
FAULT_SALT = 0x5EED_FA17_0DD5_0001  # separates forced-drop draws from the channel's own


@dataclass(frozen=True, slots=True)
class ForcedDrop:
    """Packets from ``sender`` to ``receiver`` (``*``: any) lost to ``cause`` with
    ``probability``."""

    cause: str
    sender: str = ANY
    receiver: str = ANY
    probability: float = 1.0

    def applies(self, sender: str, receiver: str) -> bool:
        return self.sender in (ANY, sender) and self.receiver in (ANY, receiver)


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """The faults every link of a run shares: dead radios and forced drops."""

    dead: frozenset[str] = frozenset()
    drops: tuple[ForcedDrop, ...] = ()

    def forced_cause(
        self, seed: int, step: int, sender: str, receiver: str, seq: int, packet_index: int
    ) -> str | None:
        """The fault that loses this packet, or None (then the link model decides)."""
        if sender in self.dead or receiver in self.dead:
            return DEAD_RADIO
        for k, d in enumerate(self.drops):
            if d.applies(sender, receiver):
                if d.probability >= 1.0:
                    return d.cause
                u = drop_uniform_one(
                    (seed ^ FAULT_SALT) + k, step, sender, receiver, seq, packet_index
                )
                if u < d.probability:
                    return d.cause
        return None

    def forced_causes(
        self,
        seed: int,
        step: ArrayLike,
        sender: str,
        receiver: str,
        seq: ArrayLike,
        packet_index: ArrayLike,
    ) -> NDArray[np.object_]:
        """``forced_cause`` on broadcast arrays: the cause per packet, None where no fault."""
        shape = np.broadcast_shapes(*(np.shape(a) for a in (step, seq, packet_index)))
        out = np.full(shape, None, dtype=object)
        if sender in self.dead or receiver in self.dead:
            out[...] = DEAD_RADIO
            return out
        for k, d in reversed(list(enumerate(self.drops))):  # the first matching fault wins
            if d.applies(sender, receiver):
                u = drop_uniform((seed ^ FAULT_SALT) + k, step, sender, receiver, seq, packet_index)
                out[np.broadcast_to(u, shape) < d.probability] = d.cause
        return out
