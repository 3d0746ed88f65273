"""Bus tests: key matching, in-process determinism, real zenoh (one and two processes)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from mavsim.app.bench.transport import free_tcp_port
from transport.bus import BusClosedError, InProcessBus, ZenohBus, ZenohBusConfig, key_matches
from transport.bus.keys import topic_key
from transport.cv2x import LinkModel
from transport.lossy import DELIVERED, LossyLink

REPO = Path(__file__).resolve().parents[1]
PEER = REPO / "tests" / "transport_peer.py"


def test_topic_key_and_validation():
    assert topic_key("run1", "vehicle_3", "detections") == "mavsim/run1/vehicle_3/detections"
    assert topic_key("r", "ego", "frame/left") == "mavsim/r/ego/frame/left"
    for bad in (("r*", "a", "t"), ("r", "a/b", "t"), ("r", "", "t"), ("r", "a", "t//x")):
        with pytest.raises(ValueError):
            topic_key(*bad)


@pytest.mark.parametrize(
    "pattern",
    [
        "mavsim/**",
        "mavsim/r/*/det",
        "mavsim/*/ego/**",
        "mavsim/r/ego/det",
        "**/det",
        "mavsim/r/**/x",
        "*/*/*/*",
    ],
)
def test_key_matching_agrees_with_zenoh(pattern):
    keys = [
        "mavsim/r/ego/det",
        "mavsim/r/v1/det",
        "mavsim/q/ego/frame/x",
        "mavsim/r/ego",
        "mavsim/r/v1/det/x",
        "other/r/ego/det",
    ]
    for key in keys:
        assert key_matches(pattern, key) == zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key))


def test_inprocess_bus_is_deterministic_and_fifo():
    log: list[str] = []
    with InProcessBus() as bus:

        def first(key, payload):
            log.append(f"first:{payload.decode()}")
            if payload == b"1":
                bus.publish("mavsim/r/a/t", b"2")  # re-entrant: queued after the current one

        bus.subscribe("mavsim/r/*/t", first)
        sub = bus.subscribe("mavsim/**", lambda k, p: log.append(f"second:{p.decode()}"))
        bus.publish("mavsim/r/a/t", b"1")
        sub.close()
        bus.publish("mavsim/r/a/t", b"3")
    assert log == ["first:1", "second:1", "first:2", "second:2", "first:3"]
    with pytest.raises(BusClosedError):
        bus.publish("mavsim/r/a/t", b"4")


def test_zenoh_two_sessions_in_process():
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    got: list[tuple[str, bytes]] = []
    done = threading.Event()
    with (
        ZenohBus(ZenohBusConfig(listen=(endpoint,))) as a,
        ZenohBus(ZenohBusConfig(listen=(), connect=(endpoint,))) as b,
    ):

        def on(key, payload):
            got.append((key, payload))
            if len(got) == 20:
                done.set()

        a.subscribe("mavsim/r/*/t", on)
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:  # wait for the subscription to propagate
            b.publish("mavsim/r/b/t", b"probe")
            time.sleep(0.05)
        got.clear()
        for i in range(20):
            b.publish("mavsim/r/b/t", str(i).encode())
        assert done.wait(5)
    assert [p for _, p in got] == [str(i).encode() for i in range(20)]


def test_zenoh_config_defaults_are_loopback_without_multicast():
    conf = ZenohBusConfig().to_zenoh()
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert "127.0.0.1" in conf.get_json("listen/endpoints")
    assert conf.get_json("mode") == '"peer"'


_CYCLES = """
import time
from transport.bus import ZenohBus
worst = 0.0
for i in range(50):
    bus = ZenohBus()
    bus.subscribe("mavsim/r/**", lambda k, p: None)
    bus.publish("mavsim/r/a/t", b"x")
    t0 = time.perf_counter()
    bus.close()
    worst = max(worst, time.perf_counter() - t0)
print(worst)
"""


def test_fifty_zenoh_open_close_cycles_never_hang():
    out = subprocess.run(
        [sys.executable, "-c", _CYCLES],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
        check=True,
    )
    assert float(out.stdout.strip()) < 2.0


def _run_peer(mode: str, count: int, distance_m: float):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    model = LinkModel()
    got: list[int] = []
    sent = threading.Event()
    with ZenohBus(ZenohBusConfig(listen=(endpoint,))) as bus:
        if mode == "perfect":
            from transport.cv2x import FixedPdrLinkModel

            model = FixedPdrLinkModel(1.0)
        link = LossyLink(bus, "test", "ego", model, seed=1234)
        link.subscribe("mavsim/test/helper/hb", lambda k, m: got.append(m.seq), lambda s: (0, 0))
        bus.subscribe(
            "mavsim/test/helper/hello", lambda k, p: bus.publish("mavsim/test/ego/go", b"")
        )
        bus.subscribe("mavsim/test/helper/sent", lambda k, p: sent.set())
        proc = subprocess.Popen(
            [sys.executable, str(PEER), endpoint, mode, str(count), str(distance_m)], cwd=REPO
        )
        try:
            assert sent.wait(30), "peer never finished"
            time.sleep(0.3)  # the last samples may trail the marker on another path
            proc.wait(15)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0
    return link, got


def test_zero_loss_at_pdr_one_through_zenoh_between_two_processes():
    link, got = _run_peer("perfect", 500, 400.0)
    assert got == list(range(500))
    assert link.drops == [] and link.counts["messages_delivered"] == 500


def test_drops_across_processes_equal_the_local_prediction():
    link, got = _run_peer("model", 400, 480.0)
    causes, _ = link.decide_many(np.arange(400), "helper", np.arange(400), 0, 480.0, 23.0)
    expected = [i for i in range(400) if causes[i] == DELIVERED]
    assert got == expected and 0 < len(expected) < 400
    assert [d.seq for d in link.drops] == [i for i in range(400) if causes[i] != DELIVERED]
    assert all(d.cause == causes[d.seq] for d in link.drops)


def test_sealed_zenoh_bus_rejects_and_hides_from_a_peer_without_the_secret():
    """Issue 29 finding 1 (episode.transport: zenoh): a peer on the bus's port forged packets
    'from ego' that the env accepted. With the bus sealed, a peer without the secret neither
    publishes anything a subscriber accepts nor reads what the bus carries."""
    from transport.seal import new_secret

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    secret = new_secret()
    got: list[bytes] = []
    heard: list[bytes] = []
    with (
        ZenohBus(ZenohBusConfig(listen=(endpoint,)), secret=secret) as env_bus,
        ZenohBus(ZenohBusConfig(listen=(), connect=(endpoint,))) as rogue,
    ):
        env_bus.subscribe("mavsim/r/*/t", lambda _k, p: got.append(p))
        rogue.subscribe("mavsim/r/*/t", lambda _k, p: heard.append(p))
        deadline = time.monotonic() + 10
        while not (got and heard) and time.monotonic() < deadline:  # subscriptions propagate
            env_bus.publish("mavsim/r/ego/t", b"probe")
            time.sleep(0.05)
        assert got and heard
        got.clear()
        heard.clear()
        rejected = env_bus.rejected
        for i in range(5):
            rogue.publish("mavsim/r/ego/t", f"forged {i}".encode())
            env_bus.publish("mavsim/r/ego/t", f"genuine {i}".encode())
        time.sleep(1.0)
    assert got == [f"genuine {i}".encode() for i in range(5)]  # its own, never the forged
    assert env_bus.rejected - rejected == 5
    sealed = [p for p in heard if not p.startswith(b"forged")]
    assert len(sealed) == 5 and all(b"genuine" not in p for p in sealed)
