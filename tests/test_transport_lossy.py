"""LossyLink tests: drop rate against the model, determinism, causes, frames with masked stripes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from transport.bus import InProcessBus
from transport.codec import encode
from transport.cv2x import CAUSES, Cv2xParams, FixedPdrLinkModel, LinkModel
from transport.cv2x.transport_block import transport_block_bytes
from transport.drops import drop_uniform, drop_uniform_one
from transport.frames import assemble_frame, frame_to_chunks
from transport.lossy import DELIVERED, LossyLink
from transport.messages import CameraState, Detections, Heartbeat, ImageBox, WorldObject


def test_drop_uniform_is_pure_and_key_sensitive():
    a = drop_uniform(7, 3, "v1", "ego", np.arange(1000), 2)
    assert np.array_equal(a, drop_uniform(7, 3, "v1", "ego", np.arange(1000), 2))
    for other in (
        drop_uniform(8, 3, "v1", "ego", np.arange(1000), 2),
        drop_uniform(7, 4, "v1", "ego", np.arange(1000), 2),
        drop_uniform(7, 3, "v2", "ego", np.arange(1000), 2),
        drop_uniform(7, 3, "v1", "v9", np.arange(1000), 2),
        drop_uniform(7, 3, "v1", "ego", np.arange(1000), 3),
    ):
        assert not np.any(a == other)
    assert 0.0 <= a.min() and a.max() < 1.0
    assert (
        stats.kstest(drop_uniform(1, 0, "a", "b", np.arange(100_000), 0), "uniform").pvalue > 1e-3
    )


@pytest.mark.parametrize("distance_m", [300.0, 480.0, 560.0])
def test_empirical_drop_rate_over_1e5_packets_inside_binomial_interval(distance_m):
    link = LossyLink(InProcessBus(), "r", "ego", LinkModel(), seed=42)
    n = 100_000
    seq = np.arange(n)
    causes, pdr = link.decide_many(seq // 10, "v1", seq, seq % 7, distance_m, 23.0)
    p_loss = 1.0 - float(pdr[0])
    lo, hi = stats.binom.interval(0.999, n, p_loss)
    assert lo <= int(np.sum(causes != DELIVERED)) <= hi
    shares = LinkModel().evaluate(np.array([distance_m])).loss_shares()
    for cause in CAUSES:
        lo, hi = stats.binom.interval(0.999, n, float(shares[cause][0]))
        assert lo <= int(np.sum(causes == cause)) <= hi, cause


def test_one_packet_draw_is_the_vectorised_draw():
    """``decide`` draws with the scalar path; it must give ``drop_uniform``'s number exactly."""
    rng = np.random.default_rng(5)
    seeds = rng.integers(-(2**62), 2**62, 300)
    steps, seqs = rng.integers(-5, 10**6, 300), rng.integers(0, 10**9, 300)
    for k, (seed, step, seq) in enumerate(zip(seeds, steps, seqs, strict=True)):
        receiver = "ego" if k % 2 else int(seed) // 7
        sender = f"v{k % 11}"
        want = float(drop_uniform(int(seed), step, sender, receiver, seq, k % 9))
        assert drop_uniform_one(int(seed), int(step), sender, receiver, int(seq), k % 9) == want


def _pair(model, seed=5):
    bus = InProcessBus()
    tx = LossyLink(bus, "r", "v1", model, seed=seed)
    rx = LossyLink(bus, "r", "ego", model, seed=seed)
    got = []
    rx.subscribe("mavsim/r/v1/**", lambda k, m: got.append(m), lambda step: (0.0, 0.0))
    return tx, rx, got


def test_link_over_bus_drops_exactly_the_predicted_packets_with_causes():
    tx, rx, got = _pair(LinkModel())
    for i in range(2000):
        tx.send(
            "hb",
            Heartbeat("v1", i, i, 0.1),
            step=i,
            position_m=(500.0, 0.0),
            tx_power_dbm=23.0,
            resource_blocks=10,
        )
    causes, _ = rx.decide_many(np.arange(2000), "v1", np.arange(2000), 0, 500.0, 23.0)
    assert [m.seq for m in got] == [i for i in range(2000) if causes[i] == DELIVERED]
    assert {d.cause for d in rx.drops} <= set(CAUSES) and len(rx.drops) == 2000 - len(got)
    assert all(d.receiver == "ego" and d.distance_m == 500.0 for d in rx.drops)
    assert rx.counts["messages_delivered"] == len(got)


def test_zero_loss_at_pdr_one_and_full_loss_at_zero():
    tx, rx, got = _pair(FixedPdrLinkModel(1.0))
    for i in range(300):
        tx.send(
            "hb",
            Heartbeat("v1", i, i, 0.1),
            step=i,
            position_m=(900.0, 0.0),
            tx_power_dbm=0.0,
            resource_blocks=1,
        )
    assert len(got) == 300 and rx.drops == []
    tx, rx, got = _pair(FixedPdrLinkModel(0.0))
    tx.send(
        "hb",
        Heartbeat("v1", 0, 0, 0.1),
        step=0,
        position_m=(1.0, 0.0),
        tx_power_dbm=23.0,
        resource_blocks=10,
    )
    assert got == [] and rx.drops[0].cause == "fixed"


def test_messages_split_by_transport_block_detections_too():
    tx, _rx, got = _pair(FixedPdrLinkModel(1.0))
    image = np.random.default_rng(0).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    chunk = frame_to_chunks(
        image, sender="v1", seq=0, step=0, time_s=0.0, frame_id=0, max_jpeg_bytes=100_000
    )[0]
    n = tx.send("frame", chunk, step=0, position_m=(0, 0), tx_power_dbm=23, resource_blocks=10)
    assert n == -(-len(encode(chunk)) // transport_block_bytes(10))
    assert tx.last_message_bytes == len(encode(chunk))  # the size the message log reports
    assert got == [chunk]
    det = Detections(
        "v1",
        1,
        0,
        0.0,
        0,
        CameraState(0.0, 0.0, 1.4, 0.0, 0.0),
        tuple(WorldObject("p", i, 0.0, 1.7, 0.5, 0.5) for i in range(40)),
        tuple(ImageBox("p", 0, 0, 1, 1, 0.5) for _ in range(40)),
    )
    assert len(encode(det)) > transport_block_bytes(10)
    n_det = tx.send("det", det, step=0, position_m=(0, 0), tx_power_dbm=23, resource_blocks=10)
    assert n_det == -(-len(encode(det)) // transport_block_bytes(10)) > 1  # cut like any message
    assert got[-1] == det


def test_frame_with_lost_packets_arrives_with_masked_stripes():
    params = Cv2xParams()
    tx, rx, got = _pair(LinkModel(params), seed=3)
    image = np.full((192, 128, 3), 200, dtype=np.uint8)
    image[::2] = 40
    chunks = frame_to_chunks(
        image, sender="v1", seq=0, step=4, time_s=0.4, frame_id=4, max_jpeg_bytes=1400
    )
    assert len(chunks) >= 8 and all(len(c.jpeg) <= 1400 for c in chunks)
    for c in chunks:
        tx.send("frame", c, step=4, position_m=(470.0, 0.0), tx_power_dbm=23.0, resource_blocks=20)
    lost_seqs = {d.seq for d in rx.drops}
    assert 0 < len(lost_seqs) < len(chunks)
    out, mask = assemble_frame(got, 192, 128)
    for i, c in enumerate(chunks):
        rows = slice(c.row_start, c.row_stop)
        if i in lost_seqs:
            assert not mask[rows].any() and not out[rows].any()
        else:
            assert mask[rows].all()
            assert np.abs(out[rows].astype(int) - image[rows]).mean() < 20


def test_garbage_on_the_bus_is_counted_and_skipped():
    tx, rx, got = _pair(FixedPdrLinkModel(1.0))
    tx.bus.publish("mavsim/r/v1/hb", b"\x00garbage")
    tx.bus.publish("mavsim/r/v1/hb", encode(Heartbeat("v1", 0, 0, 0.0)))  # not a Packet
    assert got == [] and rx.counts["decode_errors"] == 1


def test_cached_single_packet_decisions_equal_the_vectorised_ones():
    link = LossyLink(InProcessBus(), "r", "ego", LinkModel(), seed=7)
    rng = np.random.default_rng(3)
    dist = rng.choice([50.0, 320.0, 480.0, 545.5, 700.0], 3000)
    power = rng.choice([0.0, 10.0, 23.0], 3000)
    seq = np.arange(3000)
    for d in np.unique(dist):
        for p in np.unique(power):
            sel = (dist == d) & (power == p)
            causes, pdr = link.decide_many(seq[sel] // 4, "v2", seq[sel], seq[sel] % 5, d, p)
            for i, c, q in zip(np.flatnonzero(sel), causes, pdr, strict=True):
                got, got_pdr = link.decide(
                    int(seq[i] // 4), "v2", int(seq[i]), int(seq[i] % 5), d, p
                )
                assert (got or DELIVERED) == str(c) and got_pdr == float(q)


def test_cached_decisions_follow_the_reserved_share():
    """A link seen before a share change is decided at the new share (as ``decide_many``
    and a fresh link decide it), not at the one its cache entry was made under."""
    model = LinkModel()
    link = LossyLink(InProcessBus(), "r", "ego", model, seed=1, n_transmitters=3)
    _, pdr_before = link.decide(0, "v", 0, 0, 400.0, 23.0)
    model.set_reserved_share(0.5)
    _, pdr_after = link.decide(1, "v", 1, 0, 400.0, 23.0)
    fresh = LossyLink(InProcessBus(), "r", "ego", model, seed=1, n_transmitters=3)
    assert pdr_after == fresh.decide(1, "v", 1, 0, 400.0, 23.0)[1]
    assert pdr_after == float(link.decide_many(1, "v", 1, 0, 400.0, 23.0)[1][0])
    assert pdr_after < pdr_before
