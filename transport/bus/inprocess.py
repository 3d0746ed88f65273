"""Deterministic in-process bus: synchronous FIFO delivery, no threads."""

from __future__ import annotations

from collections import deque

from transport.bus.base import Bus, BusClosedError, Handler, Subscription
from transport.bus.keys import key_matches


class _InProcessSubscription(Subscription):
    def __init__(self, bus: InProcessBus, pattern: str, handler: Handler) -> None:
        self.pattern, self.handler, self._bus = pattern, handler, bus

    def close(self) -> None:
        self._bus._remove(self)


class InProcessBus(Bus):
    """Delivers each publish to matching subscribers in subscription order, before returning.

    A publish made from inside a handler is queued and delivered after the current one, so
    delivery order is a pure function of the call order.
    """

    synchronous = True

    def __init__(self) -> None:
        self._subs: list[_InProcessSubscription] = []
        self._queue: deque[tuple[str, bytes]] = deque()
        self._dispatching = False
        self._closed = False
        self.published = 0

    def publish(self, key: str, payload: bytes) -> None:
        if self._closed:
            raise BusClosedError("publish on a closed bus")
        if "*" in key:
            raise ValueError(f"publish needs a concrete key, not {key!r}")
        self.published += 1
        self._queue.append((key, bytes(payload)))
        if self._dispatching:
            return
        self._dispatching = True
        try:
            while self._queue:
                k, data = self._queue.popleft()
                for sub in list(self._subs):
                    if key_matches(sub.pattern, k):
                        sub.handler(k, data)
        finally:
            self._dispatching = False

    def subscribe(self, pattern: str, handler: Handler) -> Subscription:
        if self._closed:
            raise BusClosedError("subscribe on a closed bus")
        sub = _InProcessSubscription(self, pattern, handler)
        self._subs.append(sub)
        return sub

    def _remove(self, sub: _InProcessSubscription) -> None:
        if sub in self._subs:
            self._subs.remove(sub)

    def close(self) -> None:
        self._subs.clear()
        self._queue.clear()
        self._closed = True
