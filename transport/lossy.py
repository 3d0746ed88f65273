"""``LossyLink``: messages over a bus, split into transport blocks, lost as a C-V2X link loses them.

The sender publishes every packet (the radio broadcasts); each receiver's link evaluates the
link model at the sender's position and grant (carried in the packet) and its own position,
and drops packet ``i`` of message ``seq`` when ``drop_uniform(seed, step, sender, receiver,
seq, i) < 1 - PDR``. The cause is where that same draw falls among the causes' loss shares, so
drops and causes are the same in one process or many. A message is delivered only when all its
packets arrive (every kind: detections too); every dropped packet is recorded with its cause.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from transport.bus.base import Bus, Subscription
from transport.bus.keys import topic_key
from transport.codec import DecodeError, decode, encode
from transport.cv2x.link import LinkModel
from transport.cv2x.transport_block import DEFAULT_MCS, split_payload, transport_block_bytes
from transport.drops import drop_uniform, drop_uniform_one
from transport.faults import LinkFaults
from transport.messages import Message, Packet

PositionFn = Callable[[int], tuple[float, float]]
"""The receiver's own position (x_m, y_m) at a simulation step."""
MessageHandler = Callable[[str, Message], None]
"""Called with (key, message) for each message delivered whole."""
MAX_PENDING_MESSAGES = 10_000
LINK_CACHE_SIZE = 4096
DELIVERED = "delivered"


@dataclass(frozen=True, slots=True)
class DropRecord:
    """One lost packet and why."""

    step: int
    sender: str
    receiver: str
    seq: int
    packet_index: int
    packet_count: int
    cause: str
    distance_m: float
    pdr: float


class LossyLink:
    """A C-V2X sidelink for one agent on top of a ``Bus``.

    Args:
        bus: the bus carrying packets.
        run: run id (the ``<run>`` of ``mavsim/<run>/<agent>/<topic>``).
        agent: this agent's id.
        model: the link model.
        seed: the channel seed (``mavsim.seeding`` concern "channel").
        mcs: modulation and coding of the transport blocks (``transport_block.MCS_TABLE``).
        n_transmitters: M of the paper's collision formula.
        faults: injected faults (dead radios, forced drops; ``transport.faults``), decided
            before the link model; None: none.
    """

    def __init__(
        self,
        bus: Bus,
        run: str,
        agent: str,
        model: LinkModel,
        seed: int,
        mcs: str = DEFAULT_MCS,
        n_transmitters: int = 1,
        faults: LinkFaults | None = None,
    ) -> None:
        self.bus, self.run, self.agent, self.model, self.seed = bus, run, agent, model, seed
        self.mcs, self.n_transmitters = mcs, n_transmitters
        self.faults = faults
        self.drops: list[DropRecord] = []
        self.counts: Counter[str] = Counter()
        self._seq = 0
        self._pending: dict[tuple[str, int], dict[int, bytes | None]] = {}
        self._lock = threading.Lock()
        self._link_cache: dict[
            tuple[float, float, float], tuple[list[str], list[float], float]
        ] = {}
        self.last_message_bytes = 0  # the encoded size of the last message ``send`` published

    @property
    def next_seq(self) -> int:
        """The link sequence number the next ``send`` uses (message and packets share it)."""
        return self._seq

    def send(
        self,
        topic: str,
        message: Message,
        *,
        step: int,
        position_m: tuple[float, float],
        tx_power_dbm: float,
        resource_blocks: int,
    ) -> int:
        """Publish ``message`` as transport blocks of the granted RBs; returns the packet count.

        Every message, detections included, is cut into blocks of the grant's capacity.
        """
        data = encode(message)
        self.last_message_bytes = len(data)
        blocks = split_payload(data, transport_block_bytes(resource_blocks, self.mcs))
        seq, self._seq = self._seq, self._seq + 1
        key = topic_key(self.run, self.agent, topic)
        for i, block in enumerate(blocks):
            pkt = Packet(
                self.agent,
                seq,
                step,
                i,
                len(blocks),
                float(position_m[0]),
                float(position_m[1]),
                float(tx_power_dbm),
                int(resource_blocks),
                block,
            )
            self.bus.publish(key, encode(pkt))
        self.counts["packets_sent"] += len(blocks)
        return len(blocks)

    def subscribe(
        self, pattern: str, handler: MessageHandler, position: PositionFn
    ) -> Subscription:
        """Deliver whole messages matching ``pattern`` that survive the link to ``handler``.

        ``counts["packets_processed"]`` counts the samples fully handled (the handler returned),
        which is what a lockstep barrier waits for on a bus that delivers from its own threads.
        """

        def on_bytes(key: str, payload: bytes) -> None:
            pkt = self._packet(payload)
            if pkt is None:
                return
            try:
                message = self._accept(pkt, position)
                if message is not None:
                    handler(key, message)
            finally:
                with self._lock:
                    self.counts["packets_processed"] += 1

        return self.bus.subscribe(pattern, on_bytes)

    def _receive(self, payload: bytes, position: PositionFn) -> Message | None:
        pkt = self._packet(payload)
        return None if pkt is None else self._accept(pkt, position)

    def _packet(self, payload: bytes) -> Packet | None:
        """The packet in ``payload`` if it is another agent's (own and undecodable: None)."""
        try:
            pkt = decode(payload)
        except DecodeError:
            with self._lock:
                self.counts["decode_errors"] += 1
            return None
        if not isinstance(pkt, Packet) or pkt.sender == self.agent:
            return None
        return pkt

    def _accept(self, pkt: Packet, position: PositionFn) -> Message | None:
        self.counts["packets_received"] += 1
        if not 0 <= pkt.index < pkt.count:
            self.counts["decode_errors"] += 1
            return None
        rx_x, rx_y = position(pkt.step)
        distance_m = float(np.hypot(pkt.x_m - rx_x, pkt.y_m - rx_y))
        cause, pdr = self.decide(
            pkt.step, pkt.sender, pkt.seq, pkt.index, distance_m, pkt.tx_power_dbm
        )
        with self._lock:
            if cause is not None:
                self.drops.append(
                    DropRecord(
                        pkt.step,
                        pkt.sender,
                        self.agent,
                        pkt.seq,
                        pkt.index,
                        pkt.count,
                        cause,
                        distance_m,
                        pdr,
                    )
                )
                self.counts[f"dropped_{cause}"] += 1
            else:
                self.counts["packets_delivered"] += 1
            slot = self._pending.setdefault((pkt.sender, pkt.seq), {})
            slot[pkt.index] = None if cause is not None else pkt.payload
            if len(slot) < pkt.count:
                if len(self._pending) > MAX_PENDING_MESSAGES:
                    self._pending.pop(next(iter(self._pending)))
                return None
            del self._pending[(pkt.sender, pkt.seq)]
        if any(slot.get(i) is None for i in range(pkt.count)):
            self.counts["messages_lost"] += 1
            return None
        try:
            message = decode(b"".join(slot[i] or b"" for i in range(pkt.count)))
        except DecodeError:
            self.counts["decode_errors"] += 1
            return None
        self.counts["messages_delivered"] += 1
        return message

    def decide(
        self,
        step: int,
        sender: str,
        seq: int,
        packet_index: int,
        distance_m: float,
        tx_power_dbm: float,
    ) -> tuple[str | None, float]:
        """The fate of one packet: (cause or None if delivered, PDR of the link).

        The same as ``decide_many`` on one packet; the link's cause shares are cached per
        (distance, power, the model's reserved share), since every packet of a message shares
        them (the share changes between steps: ``LinkModel.set_reserved_share``).
        """
        key = (float(distance_m), float(tx_power_dbm), getattr(self.model, "reserved_share", 0.0))
        link = self._link_cache.get(key)
        if link is None:
            errors = self.model.evaluate(
                np.atleast_1d(np.asarray(key[0], dtype=np.float64)),
                key[1],
                n_transmitters=self.n_transmitters,
            )
            shares = errors.loss_shares()
            edges, total = [], 0.0
            for v in shares.values():  # the running sum (cumsum) of the causes' shares
                total += float(np.reshape(v, -1)[0])
                edges.append(total)
            link = (list(shares), edges, float(np.reshape(errors.pdr, -1)[0]))
            if len(self._link_cache) >= LINK_CACHE_SIZE:
                self._link_cache.clear()
            self._link_cache[key] = link
        names, edges, pdr = link
        if self.faults is not None:
            forced = self.faults.forced_cause(
                self.seed, int(step), sender, self.agent, int(seq), int(packet_index)
            )
            if forced is not None:
                return forced, pdr
        u = drop_uniform_one(self.seed, int(step), sender, self.agent, int(seq), int(packet_index))
        which = sum(u >= e for e in edges)
        return (None if which == len(names) else names[which]), pdr

    def decide_many(
        self,
        step: ArrayLike,
        sender: str,
        seq: ArrayLike,
        packet_index: ArrayLike,
        distance_m: ArrayLike,
        tx_power_dbm: ArrayLike,
    ) -> tuple[NDArray[np.str_], NDArray[np.float64]]:
        """Vectorised fates: cause per packet (``DELIVERED`` if it arrives) and link PDRs."""
        errors = self.model.evaluate(
            np.atleast_1d(np.asarray(distance_m, dtype=np.float64)),
            tx_power_dbm,
            n_transmitters=self.n_transmitters,
        )
        u = drop_uniform(self.seed, step, sender, self.agent, seq, packet_index)
        shape = np.broadcast_shapes(u.shape, errors.pdr.shape)
        u = np.broadcast_to(u, shape)
        names = list(errors.loss_shares())
        edges = np.cumsum(
            np.stack([np.broadcast_to(v, shape) for v in errors.loss_shares().values()]), axis=0
        )
        which = np.sum(u[None] >= edges, axis=0)  # index of the first edge above u
        labels = np.array([*names, DELIVERED])
        causes = labels[which]
        if self.faults is not None:
            forced = self.faults.forced_causes(
                self.seed, step, sender, self.agent, seq, packet_index
            )
            forced = np.broadcast_to(forced, shape)
            hit = forced != None  # noqa: E711 - elementwise on an object array
            if hit.any():
                causes = np.where(hit, forced, causes).astype(np.str_)
        return causes, np.broadcast_to(errors.pdr, shape)
