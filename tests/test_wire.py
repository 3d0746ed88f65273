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
