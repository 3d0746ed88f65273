"""A second process for the zenoh tests: sends messages through a ``LossyLink`` and exits.

Usage: ``python tests/transport_peer.py ENDPOINT MODE COUNT DISTANCE_M`` where MODE is
"perfect" (PDR 1) or "model" (default link model); it connects to ENDPOINT, waits for the
"go" sample, sends COUNT Heartbeats from x = DISTANCE_M and a final "sent" marker.
"""

from __future__ import annotations

import sys
import threading

from transport.bus import ZenohBus, ZenohBusConfig
from transport.cv2x import FixedPdrLinkModel, LinkModel
from transport.lossy import LossyLink
from transport.messages import Heartbeat

SEED = 1234


def main(endpoint: str, mode: str, count: int, distance_m: float) -> None:
    """Send ``count`` messages once the test says go."""
    model = FixedPdrLinkModel(1.0) if mode == "perfect" else LinkModel()
    go = threading.Event()
    with ZenohBus(ZenohBusConfig(listen=(), connect=(endpoint,))) as bus:
        bus.subscribe("mavsim/test/ego/go", lambda k, p: go.set())
        while not go.wait(0.05):
            bus.publish("mavsim/test/helper/hello", b"")
        link = LossyLink(bus, "test", "helper", model, seed=SEED)
        for i in range(count):
            link.send(
                "hb",
                Heartbeat("helper", i, i, 0.1 * i),
                step=i,
                position_m=(distance_m, 0.0),
                tx_power_dbm=23.0,
                resource_blocks=10,
            )
        bus.publish("mavsim/test/helper/sent", str(count).encode())
        threading.Event().wait(0.3)  # let zenoh flush before the session closes


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
