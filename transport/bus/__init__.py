"""Buses: one interface, an in-process and a zenoh implementation."""

from transport.bus.base import Bus, BusClosedError, Handler, Subscription
from transport.bus.inprocess import InProcessBus
from transport.bus.keys import key_matches, topic_key
from transport.bus.zenoh_bus import ZenohBus, ZenohBusConfig

__all__ = [
    "Bus",
    "BusClosedError",
    "Handler",
    "InProcessBus",
    "Subscription",
    "ZenohBus",
    "ZenohBusConfig",
    "key_matches",
    "topic_key",
]
