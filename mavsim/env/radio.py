"""The env's radio: one ``LossyLink`` per agent on one bus, lockstep delivery, a message log.

The CP agents' own load (``cp_channel_share``: their packets' blocks x subframes of one step
over the channel's) enters the link model's collision term for the next step's packets, the
way SPS senses the last 100 ms (docs/TRANSPORT.md).

Every agent's link publishes on ``mavsim/<run>/<agent>/<topic>`` and hears every other agent
(the sidelink is a broadcast medium); each receiver decides each packet's fate from the
sender's position and grant carried in the packet (``transport.lossy``), so the same seed loses
the same packets on any bus. ``settle`` waits until every link has seen every packet the others
published (immediate on the in-process bus; a short wait on zenoh), which makes a step
lockstep: what is sent at step k is in the receivers' inboxes before step k + 1.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from transport.bus.base import Bus, Subscription
from transport.cv2x.params import Cv2xParams
from transport.lossy import LossyLink
from transport.messages import Message


def link_params(radio: Any, traffic: Any, lanes: int) -> Cv2xParams:
    """The sidelink's parameters for a scene: its error model and the vehicle density of its
    road (``traffic.density_per_km_per_lane`` x lanes), which sets the collision term."""
    return Cv2xParams(
        combination=radio.combination,
        collision_model=radio.collision_model,
        pathloss_model=radio.pathloss_model,
        density_per_m=float(traffic.density_per_km_per_lane) * lanes / 1000.0,
        collision_at_link_power=True,
    )


def cp_channel_share(
    sent: Mapping[str, list[tuple[str, float, int, int]]], channel_rbs: int, subframes: int
) -> float:
    """The share of the channel the CP agents' own transmissions took in one step: every
    packet occupies its grant's blocks in one subframe, so sum(blocks x packets) over
    ``channel_rbs`` x ``subframes`` (the step's RBs x subframes). ``sent`` is a
    ``StepLog.sent`` (agent -> [(kind, power_dbm, blocks, packets)]); no agent sent: 0."""
    if channel_rbs < 1 or subframes < 1:
        raise ValueError("channel_rbs and subframes must be >= 1")
    used = sum(int(rbs) * int(n) for sends in sent.values() for _, _, rbs, n in sends)
    return used / float(channel_rbs * subframes)


PositionAt = Callable[[str, int], tuple[float, float]]
"""(agent, step) -> the agent's antenna position (x_m, y_m) at that step."""
DelayOf = Callable[[str, str], int]
"""(sender, receiver) -> extra delay in steps of a delivered message (an injected fault)."""


@dataclass(frozen=True, slots=True)
class SentMessage:
    """One message as it left its sender, and its fate at each intended receiver."""

    step: int
    sender: str
    kind: str
    seq: int
    packets: int
    nbytes: int
    receivers: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class MessageFate:
    """One message at one intended receiver: delivered, or the cause of its first lost packet;
    ``lost_packets``: how many of its ``packets`` were lost there, per cause (sorted by cause)."""

    step: int
    sender: str
    receiver: str
    kind: str
    seq: int
    packets: int
    nbytes: int
    delivered: bool
    cause: str | None
    delay_steps: int = 0
    """Extra steps a delivered message waits before its receiver sees it (a fault)."""
    lost_packets: tuple[tuple[str, int], ...] = ()


class Radio:
    """All agents' sidelinks.

    Args:
        bus: the bus (in-process or zenoh); the radio does not close it.
        run: run id of the key space.
        agents: agent ids.
        make_link: builds an agent's ``LossyLink`` on the bus.
        position_at: the receivers' positions by step.
        settle_timeout_s: how long ``settle`` waits for stragglers before giving up.
        hub: when set, the other agents listen to the hub only (helpers need nothing from
            each other: the protocol is ego <-> helper), which saves decoding every helper's
            packets at every other helper; None: everyone hears everyone.
        delay_steps: an injected fixed extra delay per (sender, receiver): a message
            delivered at step k reaches the inbox ``collect`` returns at step k + delay
            instead of k; None: no delay.
    """

    def __init__(
        self,
        bus: Bus,
        run: str,
        agents: list[str],
        make_link: Callable[[str], LossyLink],
        position_at: PositionAt,
        settle_timeout_s: float = 2.0,
        hub: str | None = None,
        delay_steps: DelayOf | None = None,
    ) -> None:
        self.bus, self.run, self.agents = bus, run, list(agents)
        self.links = {a: make_link(a) for a in self.agents}
        self.settle_timeout_s = settle_timeout_s
        self.hub = hub
        self._lock = threading.Lock()
        self._inbox: dict[str, list[Message]] = {a: [] for a in self.agents}
        self._delivered: set[tuple[str, str, int]] = set()  # (receiver, sender, seq)
        self._published: dict[str, int] = {a: 0 for a in self.agents}
        self._sent: list[SentMessage] = []
        self._drop_marks = {a: 0 for a in self.agents}
        self._delay_of = delay_steps
        self._round = 0  # how many times collect ran: the step being delivered
        self._held: list[tuple[int, str, Message]] = []  # (release round, receiver, message)
        self._subs: list[Subscription] = []
        for a in self.agents:
            heard = "*" if hub is None or a == hub else hub
            self._subs.append(
                self.links[a].subscribe(
                    f"mavsim/{run}/{heard}/**",
                    self._handler(a),
                    lambda step, a=a: position_at(a, step),
                )
            )

    def _handler(self, receiver: str) -> Callable[[str, Message], None]:
        def on_message(_key: str, message: Message) -> None:
            delay = self._delay_of(message.sender, receiver) if self._delay_of else 0
            with self._lock:
                if delay > 0:
                    self._held.append((self._round + delay, receiver, message))
                else:
                    self._inbox[receiver].append(message)
                self._delivered.add((receiver, message.sender, message.seq))

        return on_message

    def next_seq(self, agent: str) -> int:
        """The sequence number ``agent``'s next message gets (its link's)."""
        return self.links[agent].next_seq

    def send(
        self,
        agent: str,
        topic: str,
        message: Message,
        *,
        step: int,
        position_m: tuple[float, float],
        tx_power_dbm: float,
        resource_blocks: int,
        receivers: tuple[str, ...],
    ) -> int:
        """Broadcast ``message`` from ``agent``; ``receivers`` are the ones it is meant for (the
        message log reports its fate at those). Returns the packet count."""
        seq = self.links[agent].next_seq
        if message.seq != seq:
            raise ValueError(f"message seq {message.seq} != link seq {seq}: use Radio.next_seq")
        n = self.links[agent].send(
            topic,
            message,
            step=step,
            position_m=position_m,
            tx_power_dbm=tx_power_dbm,
            resource_blocks=resource_blocks,
        )
        self._published[agent] += n
        size = self.links[agent].last_message_bytes  # encoded once, by the link
        self._sent.append(SentMessage(step, agent, type(message).__name__, seq, n, size, receivers))
        return n

    def settle(self) -> bool:
        """Wait until every link has received every packet the others published; False if
        ``settle_timeout_s`` passed first (late packets then arrive at a later step). A
        synchronous bus has nothing in flight: it returns at once."""
        if self.bus.synchronous:
            return True
        total = sum(self._published.values())
        deadline = time.monotonic() + self.settle_timeout_s
        while True:
            if all(
                self.links[a].counts["packets_processed"] >= self._expected(a, total)
                for a in self.agents
            ):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.0002)

    def _expected(self, agent: str, total: int) -> int:
        if self.hub is None or agent == self.hub:
            return total - self._published[agent]
        return self._published[self.hub]

    def collect(self) -> tuple[dict[str, list[Message]], list[MessageFate]]:
        """Drain the inboxes; the fates of the messages sent since the last call."""
        with self._lock:
            inbox = self._inbox
            self._inbox = {a: [] for a in self.agents}
            delivered = set(self._delivered)
            self._delivered.clear()
            due = [h for h in self._held if h[0] <= self._round]
            self._held = [h for h in self._held if h[0] > self._round]
            self._round += 1
        for receiver in {r for _, r, _ in due}:  # held messages first: they were sent earlier
            inbox[receiver] = [m for _, r, m in due if r == receiver] + inbox[receiver]
        first: dict[tuple[str, str, int], tuple[int, str]] = {}  # lowest lost packet, cause
        lost: dict[tuple[str, str, int], Counter[str]] = {}
        for a in self.agents:
            drops = self.links[a].drops
            for d in drops[self._drop_marks[a] :]:
                key = (a, d.sender, d.seq)
                # the first packet by index, not by arrival (a bus may reorder them)
                if key not in first or d.packet_index < first[key][0]:
                    first[key] = (d.packet_index, d.cause)
                lost.setdefault(key, Counter())[d.cause] += 1
            self._drop_marks[a] = len(drops)
        causes = {key: cause for key, (_, cause) in first.items()}
        fates = []
        for m in self._sent:
            for r in m.receivers:
                key = (r, m.sender, m.seq)
                ok = key in delivered
                delay = self._delay_of(m.sender, r) if ok and self._delay_of else 0
                fates.append(
                    MessageFate(
                        m.step,
                        m.sender,
                        r,
                        m.kind,
                        m.seq,
                        m.packets,
                        m.nbytes,
                        ok,
                        None if ok else causes.get(key, "late"),
                        delay,
                        tuple(sorted(lost[key].items())) if key in lost else (),
                    )
                )
        self._sent = []
        return inbox, fates

    def counts(self) -> dict[str, int]:
        """Summed link counters (packets sent / delivered / dropped by cause, messages)."""
        out: dict[str, int] = {}
        for link in self.links.values():
            for k, v in link.counts.items():
                out[k] = out.get(k, 0) + int(v)
        return out

    def close(self) -> None:
        """Undeclare the subscriptions (before the bus closes: zenoh shutdown hangs otherwise)."""
        for s in self._subs:
            s.close()
        self._subs = []
