"""Codec tests: round trips of every message kind, and fuzzing (only ``DecodeError`` escapes)."""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from transport import codec
from transport.codec import MAGIC, DecodeError, EncodeError, decode, encode
from transport.messages import (
    CameraState,
    ChannelState,
    Detections,
    FrameChunk,
    Grant,
    Heartbeat,
    ImageBox,
    Packet,
    RequestForHelp,
    Selection,
    Volunteer,
    WorldObject,
)

SAMPLES = [
    RequestForHelp("ego", 0, 3, 0.3, 1.0, -2.0, 3, 1.0),
    Volunteer(
        "v1",
        1,
        3,
        0.3,
        120.0,
        3.5,
        320.0,
        3.5,
        27.5,
        1,
        80.0,
        ChannelState(0.3, 23.0, -71.5),
        b"\xff\xd8\xff" + bytes(100),
    ),
    Selection("ego", 2, 4, 0.4, ("v1", "v7"), -3.25),
    Grant("ego", 3, 4, 0.4, "v1", 20.0, 12, 14),
    Detections(
        "v1",
        4,
        5,
        0.5,
        5,
        CameraState(180.0, 3.5, 1.4, 0.01, 0.035),
        (WorldObject("pedestrian", 210.0, 4.1, 1.72, 0.5, 0.87),),
        (ImageBox("pedestrian", 10.0, 20.0, 30.0, 80.0, 0.87),),
    ),
    FrameChunk(
        "v1", 5, 5, 0.5, 9, CameraState(0, 0, 1.4, 0, 0), 0, 4, 0, 48, 320, 192, bytes(range(256))
    ),
    Heartbeat("v1", 6, 6, 0.6),
    Packet("v1", 7, 6, 0, 1, 1.0, 2.0, 23.0, 10, b"abc"),
]


@pytest.mark.parametrize("message", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message):
    data = encode(message)
    assert data.startswith(MAGIC)
    assert decode(data) == message
    assert decode(bytearray(data)) == message


def test_codec_never_imports_pickle():
    source = Path(codec.__file__).read_text()
    assert "pickle" not in source.replace("never pickle", "")


def test_typed_errors_for_each_failure():
    good = encode(SAMPLES[1])
    cases = {
        b"": "truncated",
        good[:-5]: "truncated",
        b"XX" + good[2:]: "malformed",
        good + b"\x00": "malformed",
        MAGIC + msgpack.packb([99, 1, []]): "unknown_kind",
        MAGIC + msgpack.packb([2, 99, []]): "version",
        MAGIC + msgpack.packb([7, 1, ["v", 1, 2]]): "schema",
        MAGIC + msgpack.packb([7, 1, ["v", True, 2, 0.5]]): "schema",  # bool is not int
        MAGIC + msgpack.packb([7, 1, ["v", 1.0, 2, 0.5]]): "schema",  # float is not int
        MAGIC + msgpack.packb({"a": 1}): "malformed",
        MAGIC + msgpack.packb(msgpack.ExtType(5, b"x")): "malformed",
        b"\x00" * (codec.MAX_MESSAGE_BYTES + 1): "oversized",
    }
    for data, reason in cases.items():
        with pytest.raises(DecodeError) as info:
            decode(data)
        assert info.value.reason == reason, (data[:20], info.value)


def test_int_fields_accept_float_for_float_only():
    data = MAGIC + msgpack.packb([7, 1, ["v", 1, 2, 3]])  # time_s as int is fine
    assert decode(data) == Heartbeat("v", 1, 2, 3.0)


def test_encode_rejects_bad_messages():
    with pytest.raises(EncodeError):
        encode(Heartbeat("v", "one", 2, 0.1))  # type: ignore[arg-type]
    with pytest.raises(EncodeError):
        encode(object())  # type: ignore[arg-type]
    with pytest.raises(EncodeError):
        encode(
            FrameChunk(
                "v",
                0,
                0,
                0.0,
                0,
                CameraState(0, 0, 0, 0, 0),
                0,
                1,
                0,
                1,
                1,
                1,
                bytes(codec.MAX_MESSAGE_BYTES),
            )
        )


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2048))
def test_fuzz_random_bytes(data):
    _decode_or_typed_error(data)
    _decode_or_typed_error(MAGIC + data)


@settings(max_examples=400, deadline=None)
@given(
    st.sampled_from([encode(m) for m in SAMPLES]),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), min_size=1, max_size=8),
    st.integers(0, 10_000),
)
def test_fuzz_mutated_messages(data, flips, cut):
    buf = bytearray(data)
    for pos, value in flips:
        buf[pos % len(buf)] = value
    _decode_or_typed_error(bytes(buf))
    _decode_or_typed_error(bytes(buf[: cut % (len(buf) + 1)]))


@settings(max_examples=200, deadline=None)
@given(
    st.recursive(
        st.none()
        | st.booleans()
        | st.integers(-(2**63), 2**64 - 1)
        | st.floats()
        | st.text(max_size=8)
        | st.binary(max_size=8),
        lambda inner: st.lists(inner, max_size=6),
        max_leaves=30,
    ),
    st.integers(1, 8),
    st.integers(0, 3),
)
def test_fuzz_well_formed_msgpack_wrong_schema(fields, kind, version):
    _decode_or_typed_error(MAGIC + msgpack.packb([kind, version, fields]))


def _decode_or_typed_error(data: bytes) -> None:
    try:
        msg = decode(data)
    except DecodeError as exc:
        assert exc.reason in (
            "truncated",
            "oversized",
            "malformed",
            "unknown_kind",
            "version",
            "schema",
        )
    else:
        assert encode(msg)  # whatever decodes is a valid message again
