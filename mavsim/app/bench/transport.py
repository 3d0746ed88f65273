"""``mavsim bench transport``: bus messages/s and latency, and link-model evaluations/s.

Zenoh runs between two processes on loopback: this one (listening) and a spawned echo peer.
Latency (p50 / p99) includes encoding and decoding a ``FrameChunk``; through zenoh it is the
round trip halved. Throughput publishes one encoded message over and over and counts, through
zenoh, until the peer reports it received them all.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import platform
import socket
import threading
import time
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console

if TYPE_CHECKING:
    from transport.bus import Bus

SIZES_BYTES = (1024, 65536)
LINK_FLOOR_PER_S = 1e6
_PING = "mavsim/bench/peer/ping"
_FLOOD = "mavsim/bench/peer/flood"
_PONG = "mavsim/bench/ego/pong"
_DONE = "mavsim/bench/ego/done"
_STOP = "mavsim/bench/peer/stop"


def free_tcp_port() -> int:
    """A TCP port free on loopback right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _message(size_bytes: int, seq: int) -> bytes:
    from transport.codec import encode
    from transport.messages import CameraState, FrameChunk

    camera = CameraState(0.0, 0.0, 1.4, 0.0, 0.0)
    chunk = FrameChunk(
        "bench", seq, 0, time.perf_counter(), 0, camera, 0, 1, 0, 1, 1, 1, bytes(size_bytes)
    )
    return encode(chunk)


def _percentiles_us(samples_s: list[float]) -> dict[str, float]:
    import numpy as np

    arr = np.asarray(samples_s) * 1e6
    return {
        "p50_us": round(float(np.percentile(arr, 50)), 1),
        "p99_us": round(float(np.percentile(arr, 99)), 1),
    }


def bench_inprocess(size_bytes: int, messages: int) -> dict[str, Any]:
    """Through ``InProcessBus``: latency with encode and decode, throughput of the bus alone."""
    from transport.bus import InProcessBus
    from transport.codec import decode

    latencies: list[float] = []
    with InProcessBus() as bus:
        t_sent = [0.0]

        def on_ping(key: str, payload: bytes) -> None:
            decode(payload)
            latencies.append(time.perf_counter() - t_sent[0])

        sub = bus.subscribe(_PING, on_ping)
        for i in range(min(messages, 300)):
            t_sent[0] = time.perf_counter()
            bus.publish(_PING, _message(size_bytes, i))
        sub.close()
        received = [0]
        bus.subscribe(_FLOOD, lambda k, p: received.__setitem__(0, received[0] + 1))
        payload = _message(size_bytes, 0)
        start = time.perf_counter()
        for _ in range(messages):
            bus.publish(_FLOOD, payload)
        elapsed = time.perf_counter() - start
    return {
        "bus": "inprocess",
        "size_bytes": size_bytes,
        "messages": received[0],
        "messages_per_s": round(received[0] / elapsed, 1),
        "latency": "one way",
        **_percentiles_us(latencies),
    }


def echo_peer(endpoint: str, timeout_s: float) -> None:
    """The second process: echo pings, count floods, report, stop on request."""
    from transport.bus import ZenohBus, ZenohBusConfig

    stop = threading.Event()
    state = {"n": 0, "expect": -1}
    conf = ZenohBusConfig(listen=(), connect=(endpoint,))
    with ZenohBus(conf) as bus:

        def on(key: str, payload: bytes) -> None:
            if key == _PING:
                bus.publish(_PONG, payload)
            elif key == _FLOOD:
                state["n"] += 1
                if state["n"] == state["expect"]:
                    bus.publish(_DONE, str(state["n"]).encode())
            elif key == _STOP:
                stop.set()
            else:  # expectation for the next flood
                state["n"], state["expect"] = 0, int(payload.decode())

        bus.subscribe("mavsim/bench/peer/**", on)
        stop.wait(timeout_s)


def _zenoh_round(bus: Bus, size_bytes: int, messages: int, pongs: list[Any], timeout_s: float):
    latencies = []
    for i in range(min(messages, 300)):
        ev = threading.Event()
        pongs[0] = ev
        t0 = time.perf_counter()
        bus.publish(_PING, _message(size_bytes, i))
        if not ev.wait(timeout_s):
            raise TimeoutError("zenoh echo peer did not answer")
        latencies.append((time.perf_counter() - t0) / 2.0)
    done = threading.Event()
    pongs[1] = done
    bus.publish("mavsim/bench/peer/expect", str(messages).encode())
    time.sleep(0.05)
    payload = _message(size_bytes, 0)
    start = time.perf_counter()
    for _ in range(messages):
        bus.publish(_FLOOD, payload)
    if not done.wait(timeout_s):
        raise TimeoutError("zenoh echo peer did not receive the flood")
    elapsed = time.perf_counter() - start
    return {
        "bus": "zenoh",
        "size_bytes": size_bytes,
        "messages": messages,
        "messages_per_s": round(messages / elapsed, 1),
        "latency": "round trip / 2",
        **_percentiles_us(latencies),
    }


def bench_zenoh(sizes: tuple[int, ...], messages: int, timeout_s: float = 20.0) -> list[dict]:
    """Both sizes through zenoh between this process and a spawned peer on loopback."""
    from transport.bus import ZenohBus, ZenohBusConfig
    from transport.codec import decode

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    ctx = mp.get_context("spawn")
    peer = ctx.Process(target=echo_peer, args=(endpoint, 120.0), daemon=True)
    pongs: list[Any] = [None, None]
    results = []
    with ZenohBus(ZenohBusConfig(listen=(endpoint,))) as bus:
        bus.subscribe(_PONG, lambda k, p: (decode(p), pongs[0] and pongs[0].set()))
        bus.subscribe(_DONE, lambda k, p: pongs[1] and pongs[1].set())
        peer.start()
        try:
            deadline = time.monotonic() + timeout_s
            ready = threading.Event()
            pongs[0] = ready
            while not ready.is_set():  # until the peer is connected and subscribed
                if time.monotonic() > deadline:
                    raise TimeoutError("zenoh echo peer did not come up")
                bus.publish(_PING, _message(16, 0))
                ready.wait(0.1)
            for size in sizes:
                n = messages if size <= 4096 else max(50, messages // 8)
                results.append(_zenoh_round(bus, size, n, pongs, timeout_s))
        finally:
            bus.publish(_STOP, b"")
            time.sleep(0.05)
    peer.join(5.0)
    if peer.is_alive():
        peer.terminate()
    return results


def bench_link(n_links: int = 1_000_000, repeats: int = 3) -> dict[str, Any]:
    """Vectorised link-model evaluations/s (default parameters, Gonzalez-Martin collision)."""
    import numpy as np

    from transport.cv2x import LinkModel

    model = LinkModel()
    d = np.random.default_rng(0).uniform(0.0, 1000.0, n_links)
    pt = np.full(n_links, 23.0)
    model.evaluate(d[:16], pt[:16])  # build the cached tables
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.evaluate(d, pt)
        best = min(best, time.perf_counter() - t0)
    rate = n_links / best
    return {
        "link_evaluations_per_s": round(rate),
        "links": n_links,
        "floor_per_s": LINK_FLOOR_PER_S,
        "meets_floor": rate >= LINK_FLOOR_PER_S,
    }


def run_transport_benchmark(messages: int = 2000, zenoh: bool = True) -> dict[str, Any]:
    """Every transport benchmark, as one JSON-ready dict."""
    buses = [
        bench_inprocess(s, messages if s <= 4096 else max(50, messages // 8)) for s in SIZES_BYTES
    ]
    if zenoh:
        buses += bench_zenoh(SIZES_BYTES, messages)
    return {
        "benchmark": "transport",
        "buses": buses,
        "link": bench_link(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def bench_transport_command(
    messages: Annotated[
        int, typer.Option(min=10, max=1_000_000, help="Messages per 1 kB run (64 kB: 1/8).")
    ] = 2000,
    zenoh: Annotated[bool, typer.Option(help="Include the two-process zenoh runs.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Bus messages/s and p50/p99 latency (1 kB, 64 kB) and link evaluations/s."""
    result = run_transport_benchmark(messages, zenoh)
    if as_json:
        print(json.dumps(result))
        return
    con = Console()
    for r in result["buses"]:
        con.print(
            f"{r['bus']:>9} {r['size_bytes'] // 1024:>3} kB: {r['messages_per_s']:>10.0f} "
            f"msg/s, latency p50 {r['p50_us']:.1f} us, p99 {r['p99_us']:.1f} us"
        )
    link = result["link"]
    con.print(
        f"link model: {link['link_evaluations_per_s']:.3g} evaluations/s "
        f"(floor {link['floor_per_s']:.0e}/s: {'met' if link['meets_floor'] else 'MISSED'})"
    )
