"""The distributed wire format: round trips are exact, anything else is a WireError."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavsim.app.distributed.wire import (
    WireError,
    decode_observations,
    decode_reply,
    encode_observations,
    encode_reply,
    pack_array,
    unpack_array,
)
from mavsim.env import make_env
from transport.messages import Heartbeat


@pytest.fixture(scope="module")
def env_step():
    env = make_env("foggy_highway", episode__steps=3)
    obs, infos = env.reset(seed=2)
    infos["vehicle_1"]["inbox"] = [Heartbeat("ego", 0, 0, 0.0)]
    spaces_o = {a: env.observation_space(a) for a in env.possible_agents}
    spaces_a = {a: env.action_space(a) for a in env.possible_agents}
    acts = {a: spaces_a[a].sample() for a in ("ego", "vehicle_1")}
    env.close()
    return obs, infos, spaces_o, spaces_a, acts


def test_observations_round_trip_bit_exact(env_step):
    obs, infos, spaces_o, _sa, _acts = env_step
    data = encode_observations(0, obs, infos, ["ego", "vehicle_1"])
    back = decode_observations(data, spaces_o)
    assert back.step == 0 and set(back.obs) == {"ego", "vehicle_1"}
    for a in back.obs:
        for k, v in obs[a].items():
            assert np.array_equal(back.obs[a][k], v) and back.obs[a][k].dtype == v.dtype
    assert back.infos["vehicle_1"]["inbox"] == [Heartbeat("ego", 0, 0, 0.0)]


def test_reply_round_trip_and_action_space_check(env_step):
    _obs, _infos, _so, spaces_a, acts = env_step
    data = encode_reply(3, "w0", acts, {}, None, 0.01, 0)
    back = decode_reply(data, spaces_a)
    assert back.step == 3 and back.worker == "w0"
    for a, act in acts.items():
        for k, v in act.items():
            assert np.array_equal(np.asarray(back.actions[a][k]), np.asarray(v))
    bad = dict(acts)
    bad["ego"] = {**acts["ego"], "select": np.full(99, 1, np.int8)}
    with pytest.raises(WireError, match="outside its action space"):
        decode_reply(encode_reply(3, "w0", bad, {}, None, 0.0, 0), spaces_a)


def test_arrays_reject_bad_dtype_shape_and_size():
    ok = pack_array(np.arange(6, dtype=np.float32).reshape(2, 3))
    assert unpack_array(ok, "x").shape == (2, 3)
    with pytest.raises(WireError, match="dtype"):
        unpack_array({**ok, "d": "O"}, "x")
    with pytest.raises(WireError, match="do not fill"):
        unpack_array({**ok, "s": [3, 3]}, "x")
    with pytest.raises(WireError, match="expected an array"):
        unpack_array([1, 2], "x")


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_are_a_wire_error(env_step, data):
    _obs, _infos, spaces_o, spaces_a, _acts = env_step
    for decode, spaces in ((decode_observations, spaces_o), (decode_reply, spaces_a)):
        try:
            decode(data, spaces)
        except WireError:
            pass


@settings(max_examples=100, deadline=None)
@given(
    st.recursive(
        st.none()
        | st.booleans()
        | st.integers(-(2**63), 2**63 - 1)
        | st.floats()
        | st.text(max_size=8)
        | st.binary(max_size=16),
        lambda inner: (
            st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
        ),
        max_leaves=20,
    )
)
def test_well_formed_msgpack_of_the_wrong_shape_is_a_wire_error(env_step, obj):
    _obs, _infos, spaces_o, spaces_a, _acts = env_step
    for wrapper in (
        obj,
        {"v": 1, "kind": "obs", "step": 0, "agents": obj},
        {"v": 1, "kind": "reply", "step": 0, "worker": "w", "agents": obj},
    ):
        data = msgpack.packb(wrapper, use_bin_type=True)
        for decode, spaces in ((decode_observations, spaces_o), (decode_reply, spaces_a)):
            try:
                decode(data, spaces)
            except WireError:
                pass


def _paths(obj, prefix=()):
    """Every path into a nested dict / list (the leaves and the containers)."""
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


def _replace(obj, path, value):
    if not path:
        return value
    head, rest = path[0], path[1:]
    if isinstance(obj, dict):
        return {**obj, head: _replace(obj[head], rest, value)}
    out = list(obj)
    out[head] = _replace(out[head], rest, value)
    return out


JUNK = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats()
    | st.text(max_size=8)
    | st.binary(max_size=32)
    | st.lists(st.integers(-(2**64), 2**64), max_size=5)
    | st.just({"d": "f4", "s": [2**20] * 4, "b": b""})
    | st.just([None])
)


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_a_genuine_bundle_with_any_part_replaced_is_decoded_or_a_wire_error(env_step, data):
    """Issue 29 finding 7: seven inputs made the decoders raise ValueError or TypeError (an
    inbox of None killed the ego's worker, a shape of [2**20] * 4 overflowed np.prod to 0 and
    killed a helper's). Any part of a real bundle or reply replaced by junk: WireError or a
    valid decode, nothing else."""
    obs, infos, spaces_o, spaces_a, acts = env_step
    dets = {a: [] for a in acts}
    genuine = (
        (encode_observations(0, obs, infos, ["ego", "vehicle_1"]), decode_observations, spaces_o),
        (encode_reply(0, "w0", acts, dets, None, 0.1, 0), decode_reply, spaces_a),
    )
    for raw, decode, spaces in genuine:
        tree = msgpack.unpackb(raw, raw=False)
        paths = list(_paths(tree))
        path = data.draw(st.sampled_from(paths))
        forged = _replace(tree, path, data.draw(JUNK))
        try:
            blob = msgpack.packb(forged, use_bin_type=True)
        except (OverflowError, TypeError, ValueError):
            continue  # not representable in msgpack: cannot arrive
        try:
            decode(blob, spaces)
        except WireError:
            pass


def test_the_two_bundles_that_killed_workers_are_wire_errors(env_step):
    _obs, _infos, spaces_o, _sa, _acts = env_step
    none_inbox = {"v": 1, "kind": "obs", "step": 1, "agents": {"ego": {"obs": {}, "inbox": [None]}}}
    with pytest.raises(WireError):
        decode_observations(msgpack.packb(none_inbox, use_bin_type=True), spaces_o)
    with pytest.raises(WireError, match="do not fill"):
        unpack_array({"d": "f4", "s": [2**20] * 4, "b": b""}, "state")
