"""The zenoh bus: an embedded peer on loopback with multicast scouting off by default."""

from __future__ import annotations

import contextlib
import json
import threading
from dataclasses import dataclass
from pathlib import Path

import zenoh

from transport.bus.base import Bus, BusClosedError, Handler, Subscription
from transport.seal import Sealer, SealError

DEFAULT_LISTEN = ("tcp/127.0.0.1:0",)
"""Loopback, ephemeral port: nothing listens beyond this machine unless configured."""


@dataclass(frozen=True, slots=True)
class ZenohBusConfig:
    """How the zenoh session is opened.

    Attributes:
        mode: "peer" (embedded, default) or "client" (through a zenoh router).
        listen: endpoints to listen on (default loopback, ephemeral port).
        connect: endpoints to connect to (another peer or a router, e.g. "tcp/10.0.0.2:7447").
        multicast_scouting: discover peers by UDP multicast (off by default).
        config_file: a zenoh JSON5 configuration used as the base (the fields above override
            it only where set to non-defaults).
        block_when_congested: congestion control Block (no drops on a full queue; zenoh
            closes a link blocked for 5 s) rather than Drop.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = DEFAULT_LISTEN
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    config_file: Path | None = None
    block_when_congested: bool = True

    def to_zenoh(self) -> zenoh.Config:
        """The ``zenoh.Config`` these settings describe."""
        if self.config_file is not None:
            conf = zenoh.Config.from_file(str(self.config_file))
            if self.connect:
                conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
            if self.listen != DEFAULT_LISTEN:
                conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
            return conf
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        return conf


class _ZenohSubscription(Subscription):
    def __init__(self, bus: ZenohBus, sub: zenoh.Subscriber) -> None:
        self._bus, self._sub, self._closed = bus, sub, False

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._bus._forget(self)
            self._sub.undeclare()


class ZenohBus(Bus):
    """A zenoh session; handlers run on zenoh's threads (``handler_errors`` counts failures).

    With ``secret`` every payload is sealed (``transport.seal``: encrypted and authenticated,
    bound to its key): a peer without the secret can neither read what the bus carries nor
    publish anything its subscribers accept (``rejected`` counts what did not open).
    """

    def __init__(self, config: ZenohBusConfig | None = None, secret: bytes | None = None) -> None:
        self.config = config or ZenohBusConfig()
        self._sealer = None if secret is None else Sealer(secret)
        self.rejected = 0
        self._stack = contextlib.ExitStack()
        self._session: zenoh.Session = self._stack.enter_context(zenoh.open(self.config.to_zenoh()))
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subs: list[_ZenohSubscription] = []
        self._closed = False
        self.handler_errors = 0
        cc = zenoh.CongestionControl
        self._congestion = cc.BLOCK if self.config.block_when_congested else cc.DROP

    @property
    def session(self) -> zenoh.Session:
        """The underlying zenoh session."""
        return self._session

    def publish(self, key: str, payload: bytes) -> None:
        with self._lock:
            if self._closed:
                raise BusClosedError("publish on a closed bus")
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._session.declare_publisher(key, congestion_control=self._congestion)
                self._publishers[key] = pub
        pub.put(payload if self._sealer is None else self._sealer.seal(key, payload))

    def subscribe(self, pattern: str, handler: Handler) -> Subscription:
        def on_sample(sample: zenoh.Sample) -> None:
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            if self._sealer is not None:
                try:
                    payload = self._sealer.open(key, payload)
                except SealError:
                    self.rejected += 1
                    return
            try:
                handler(key, payload)
            except Exception:  # a handler bug must not kill zenoh's thread
                self.handler_errors += 1

        with self._lock:
            if self._closed:
                raise BusClosedError("subscribe on a closed bus")
            sub = _ZenohSubscription(self, self._session.declare_subscriber(pattern, on_sample))
            self._subs.append(sub)
        return sub

    def _forget(self, sub: _ZenohSubscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def close(self) -> None:
        """Undeclare subscribers and publishers, then close the session."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            subs, self._subs = self._subs, []
            pubs, self._publishers = list(self._publishers.values()), {}
        for sub in subs:
            sub._closed = True
            sub._sub.undeclare()
        for pub in pubs:
            pub.undeclare()
        self._stack.close()
