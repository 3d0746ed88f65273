"""The scene's injected radio faults (``radio.faults``) as the radio and its links take them."""

from __future__ import annotations

from mavsim.env.radio import DelayOf
from mavsim.scene.schema import Scene
from transport.faults import ANY, ForcedDrop, LinkFaults


def link_faults(scene: Scene) -> LinkFaults | None:
    """Dead radios and forced drops for every ``LossyLink``; None when there are none."""
    f = scene.radio.faults
    if not (f.dead or f.drops):
        return None
    drops = tuple(ForcedDrop(d.cause, d.sender, d.receiver, d.probability) for d in f.drops)
    return LinkFaults(frozenset(f.dead), drops)


def radio_delay(scene: Scene) -> DelayOf | None:
    """(sender, receiver) -> the extra delay in steps (the first matching entry); None: none."""
    delays = scene.radio.faults.delays
    if not delays:
        return None

    def delay_of(sender: str, receiver: str) -> int:
        for d in delays:
            if d.sender in (ANY, sender) and d.receiver in (ANY, receiver):
                return d.steps
        return 0

    return delay_of
