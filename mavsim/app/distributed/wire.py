"""What crosses zenoh between the env process and the agent workers: msgpack, never pickle.

Arrays travel as ``{"d": dtype, "s": shape, "b": bytes}`` with whitelisted dtypes and checked
sizes; transport messages in the inbox travel in the transport codec. Every decoder validates
shape and type and raises ``WireError`` on anything else, so network bytes are never trusted.
Floats cross as IEEE doubles (bit-exact), so a distributed run computes what an in-process run
computes.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import msgpack
import numpy as np

from agents.behaviour.ego import EgoStep
from agents.fusion import WorldDetections
from agents.perception.detector import Detections
from transport.codec import DecodeError
from transport.codec import decode as decode_message
from transport.codec import encode as encode_message
from transport.messages import Message

WIRE_VERSION = 1
MAX_BUNDLE_BYTES = 64 * 1024 * 1024
"""Largest observation bundle or reply accepted (11 raw 320 x 192 frames are 2 MB)."""
MAX_ARRAY_BYTES = 16 * 1024 * 1024
MAX_ITEMS = 4096
DTYPES: dict[str, type] = {
    "u1": np.uint8,
    "i1": np.int8,
    "i8": np.int64,
    "f4": np.float32,
    "f8": np.float64,
    "b1": np.bool_,
}
_CODE = {v: k for k, v in DTYPES.items()}


class WireError(ValueError):
    """Bytes that are not a valid bundle or reply; the message says what was wrong."""


def _only_wire_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """A decoder raises WireError and nothing else, whatever the bytes (fuzzed in tests)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except WireError:
            raise
        except Exception as exc:
            raise WireError(f"{fn.__name__}: malformed ({type(exc).__name__})") from None

    return wrapper


# ---- arrays --------------------------------------------------------------------------------
def pack_array(a: np.ndarray) -> dict[str, Any]:
    arr = np.ascontiguousarray(a)
    code = _CODE.get(arr.dtype.type)
    if code is None:
        arr = arr.astype(np.float64) if arr.dtype.kind == "f" else arr.astype(np.int64)
        code = "f8" if arr.dtype.kind == "f" else "i8"
    return {"d": code, "s": list(arr.shape), "b": arr.tobytes()}


def unpack_array(obj: Any, what: str, ndim: int | None = None) -> np.ndarray:
    if not isinstance(obj, dict) or set(obj) != {"d", "s", "b"}:
        raise WireError(f"{what}: expected an array")
    dtype = DTYPES.get(obj["d"]) if isinstance(obj["d"], str) else None
    shape = obj["s"]
    data = obj["b"]
    if dtype is None:
        raise WireError(f"{what}: dtype {obj['d']!r} not allowed ({', '.join(DTYPES)})")
    if (
        not isinstance(shape, list)
        or len(shape) > 4
        or not all(isinstance(n, int) and 0 <= n <= 1 << 20 for n in shape)
    ):
        raise WireError(f"{what}: bad shape")
    if ndim is not None and len(shape) != ndim:
        raise WireError(f"{what}: expected {ndim} dimensions, got {len(shape)}")
    if not isinstance(data, bytes) or len(data) > MAX_ARRAY_BYTES:
        raise WireError(f"{what}: bad or oversized data")
    n = math.prod(shape)  # Python ints: [2**20] * 4 must not wrap around to 0
    if n * np.dtype(dtype).itemsize != len(data):
        raise WireError(f"{what}: {len(data)} bytes do not fill shape {shape}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def _pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _unpack(data: bytes, what: str) -> dict[str, Any]:
    if not isinstance(data, bytes | bytearray | memoryview) or len(data) > MAX_BUNDLE_BYTES:
        raise WireError(f"{what}: not bytes or larger than {MAX_BUNDLE_BYTES} bytes")
    try:
        obj = msgpack.unpackb(
            bytes(data),
            raw=False,
            strict_map_key=True,
            max_bin_len=MAX_ARRAY_BYTES,
            max_array_len=MAX_ITEMS,
            max_map_len=MAX_ITEMS,
            ext_hook=_no_ext,
        )
    except WireError:
        raise
    except Exception as exc:
        raise WireError(f"{what}: not msgpack ({type(exc).__name__})") from None
    if not isinstance(obj, dict) or obj.get("v") != WIRE_VERSION:
        raise WireError(f"{what}: not a version-{WIRE_VERSION} mavsim bundle")
    return obj


def _no_ext(code: int, data: bytes) -> Any:
    raise WireError("msgpack extension types are not allowed")


def _int(obj: Any, what: str) -> int:
    if type(obj) is not int:
        raise WireError(f"{what}: expected an integer")
    return obj


def _str_list(obj: Any, what: str) -> list[str]:
    if not isinstance(obj, list) or not all(isinstance(x, str) and len(x) < 100 for x in obj):
        raise WireError(f"{what}: expected a list of names")
    return obj


# ---- observations (env -> worker) ----------------------------------------------------------
def encode_observations(
    step: int, obs: dict[str, Any], infos: dict[str, Any], agents: list[str]
) -> bytes:
    """The observations and infos of ``agents`` at ``step``."""
    out = {}
    for a in agents:
        o = obs[a]
        out[a] = {
            "obs": {k: pack_array(np.asarray(v)) for k, v in o.items() if v is not None},
            "inbox": [encode_message(m) for m in infos[a].get("inbox", [])],
            "t_s": float(infos[a]["t_s"]),
        }
    return _pack({"v": WIRE_VERSION, "kind": "obs", "step": int(step), "agents": out})


@dataclass
class Observations:
    step: int
    obs: dict[str, dict[str, np.ndarray]]
    infos: dict[str, dict[str, Any]]
    bad_messages: int


@_only_wire_errors
def decode_observations(data: bytes, spaces: dict[str, Any]) -> Observations:
    """Validate against the agents' observation spaces; undecodable inbox messages are dropped
    and counted. An agent's ``image`` may be absent (the worker renders its own camera); every
    other key must be there and in its space."""
    obj = _unpack(data, "observations")
    step = _int(obj.get("step"), "step")
    agents = obj.get("agents")
    if obj.get("kind") != "obs" or not isinstance(agents, dict):
        raise WireError("observations: no agents")
    obs, infos, bad = {}, {}, 0
    for a, item in agents.items():
        if a not in spaces or not isinstance(item, dict):
            raise WireError(f"observations: unknown agent {a!r}")
        raw = item.get("obs")
        if not isinstance(raw, dict):
            raise WireError(f"observations: {a}: no obs")
        o = {k: unpack_array(v, f"{a}.{k}") for k, v in raw.items()}
        space = spaces[a]
        need = set(space.spaces) - {"image"}
        if not need <= set(o) <= set(space.spaces) or not all(
            space.spaces[k].contains(v) for k, v in o.items()
        ):
            raise WireError(f"observations: {a}: outside its observation space")
        inbox: list[Message] = []
        for m in item.get("inbox", []) if isinstance(item.get("inbox"), list) else []:
            try:
                inbox.append(decode_message(m))
            except (DecodeError, TypeError, ValueError):  # e.g. None instead of bytes
                bad += 1
        t = item.get("t_s")
        if not isinstance(t, float):
            raise WireError(f"observations: {a}: bad t_s")
        obs[a] = o
        infos[a] = {"inbox": inbox, "step": step, "t_s": t}
    return Observations(step, obs, infos, bad)


# ---- replies (worker -> env) ---------------------------------------------------------------
def _pack_dets(d: Detections) -> dict[str, Any]:
    return {"b": pack_array(d.boxes_xyxy_px), "s": pack_array(d.scores), "c": pack_array(d.classes)}


def _unpack_dets(obj: Any, what: str) -> Detections:
    if not isinstance(obj, dict):
        raise WireError(f"{what}: expected detections")
    b = unpack_array(obj.get("b"), f"{what}.boxes", 2)
    s = unpack_array(obj.get("s"), f"{what}.scores", 1)
    c = unpack_array(obj.get("c"), f"{what}.classes", 1)
    if b.shape[0] != s.shape[0] or s.shape[0] != c.shape[0] or (b.size and b.shape[1] != 4):
        raise WireError(f"{what}: boxes, scores, classes disagree")
    return Detections(b, s, c)


def _pack_world(wd: WorldDetections) -> dict[str, Any]:
    out = {
        "f": pack_array(wd.foot_xy_m),
        "h": pack_array(wd.height_m),
        "w": pack_array(wd.width_m),
        "s": pack_array(wd.score),
        "src": pack_array(wd.source),
    }
    if wd.box_xyxy_px is not None:
        out["box"] = pack_array(wd.box_xyxy_px)
    return out


def _unpack_world(obj: Any, what: str) -> WorldDetections:
    if not isinstance(obj, dict):
        raise WireError(f"{what}: expected world detections")
    try:
        return WorldDetections(
            unpack_array(obj.get("f"), f"{what}.foot", 2).reshape(-1, 2),
            unpack_array(obj.get("h"), f"{what}.height", 1),
            unpack_array(obj.get("w"), f"{what}.width", 1),
            unpack_array(obj.get("s"), f"{what}.score", 1),
            unpack_array(obj.get("src"), f"{what}.source", 1),
            unpack_array(obj["box"], f"{what}.box", 2).reshape(-1, 4) if "box" in obj else None,
        )
    except ValueError as exc:
        raise WireError(f"{what}: {exc}") from None


def _pack_ego(step: EgoStep) -> dict[str, Any]:
    sel = step.selection
    alloc = step.allocation
    return {
        "own": None if step.own is None else _pack_dets(step.own),
        "own_world": _pack_world(step.own_world),
        "received": {k: _pack_world(v) for k, v in step.received.items()},
        "fused": _pack_world(step.fused),
        "selection": None
        if sel is None
        else {"objective": float(sel.objective), "status": sel.status, "solver": sel.solver},
        "candidates": list(step.candidates),
        "selected": list(step.selected),
        "scores": {k: float(v) for k, v in step.scores.items()},
        "allocation": None
        if alloc is None
        else {
            "rbs": pack_array(np.asarray(alloc.rbs)),
            "power_dbm": pack_array(np.asarray(alloc.power_dbm, np.float64)),
            "throughput": float(alloc.throughput),
            "status": alloc.status,
        },
        "requested": bool(step.requested),
    }


def _unpack_ego(obj: Any) -> EgoStep:
    if not isinstance(obj, dict):
        raise WireError("ego: expected a report")
    step = EgoStep()
    if obj.get("own") is not None:
        step.own = _unpack_dets(obj["own"], "ego.own")
    step.own_world = _unpack_world(obj.get("own_world"), "ego.own_world")
    rec = obj.get("received")
    if not isinstance(rec, dict):
        raise WireError("ego.received: expected a map")
    step.received = {str(k): _unpack_world(v, f"ego.received.{k}") for k, v in rec.items()}
    step.fused = _unpack_world(obj.get("fused"), "ego.fused")
    sel = obj.get("selection")
    if sel is not None:
        if not isinstance(sel, dict) or not isinstance(sel.get("objective"), float):
            raise WireError("ego.selection: bad")
        step.selection = SimpleNamespace(
            objective=sel["objective"], status=str(sel.get("status")), solver=str(sel.get("solver"))
        )
    step.candidates = tuple(_str_list(obj.get("candidates"), "ego.candidates"))
    step.selected = tuple(_str_list(obj.get("selected"), "ego.selected"))
    scores = obj.get("scores")
    if not isinstance(scores, dict) or not all(isinstance(v, float) for v in scores.values()):
        raise WireError("ego.scores: bad")
    step.scores = {str(k): v for k, v in scores.items()}
    alloc = obj.get("allocation")
    if alloc is not None:
        if not isinstance(alloc, dict):
            raise WireError("ego.allocation: bad")
        step.allocation = SimpleNamespace(
            rbs=unpack_array(alloc.get("rbs"), "ego.allocation.rbs", 1),
            power_dbm=unpack_array(alloc.get("power_dbm"), "ego.allocation.power_dbm", 1),
            throughput=float(alloc.get("throughput", 0.0)),
            status=str(alloc.get("status")),
        )
    step.requested = bool(obj.get("requested"))
    return step


def encode_reply(
    step: int,
    worker: str,
    actions: dict[str, dict[str, Any]],
    detections: dict[str, list[Detections]],
    ego: EgoStep | None,
    detect_s: float,
    images: int,
) -> bytes:
    """A worker's answer for one step."""
    agents = {}
    for a, act in actions.items():
        agents[a] = {
            "action": {
                k: (int(v) if isinstance(v, int | np.integer) else pack_array(np.asarray(v)))
                for k, v in act.items()
            },
            "dets": [_pack_dets(d) for d in detections.get(a, [])],
        }
    return _pack(
        {
            "v": WIRE_VERSION,
            "kind": "reply",
            "step": int(step),
            "worker": worker,
            "agents": agents,
            "ego": None if ego is None else _pack_ego(ego),
            "detect_s": float(detect_s),
            "images": int(images),
        }
    )


@dataclass
class Reply:
    step: int
    worker: str
    actions: dict[str, dict[str, Any]]
    detections: dict[str, list[Detections]]
    ego: EgoStep | None
    detect_s: float
    images: int


@_only_wire_errors
def decode_reply(data: bytes, action_spaces: dict[str, Any]) -> Reply:
    """Validate a worker's reply; every action must lie in its agent's action space."""
    obj = _unpack(data, "reply")
    if obj.get("kind") != "reply":
        raise WireError("reply: wrong kind")
    step = _int(obj.get("step"), "step")
    worker = obj.get("worker")
    agents = obj.get("agents")
    if not isinstance(worker, str) or not isinstance(agents, dict):
        raise WireError("reply: no worker or agents")
    actions, dets = {}, {}
    for a, item in agents.items():
        if a not in action_spaces or not isinstance(item, dict):
            raise WireError(f"reply: unknown agent {a!r}")
        raw = item.get("action")
        if not isinstance(raw, dict):
            raise WireError(f"reply: {a}: no action")
        act = {k: (v if type(v) is int else unpack_array(v, f"{a}.{k}")) for k, v in raw.items()}
        if not action_spaces[a].contains(act):
            raise WireError(f"reply: {a}: action outside its action space")
        actions[a] = act
        d = item.get("dets")
        if not isinstance(d, list):
            raise WireError(f"reply: {a}: no detections")
        dets[a] = [_unpack_dets(x, f"{a}.dets") for x in d]
    ego = None if obj.get("ego") is None else _unpack_ego(obj["ego"])
    detect_s = obj.get("detect_s")
    images = obj.get("images")
    if not isinstance(detect_s, float) or type(images) is not int:
        raise WireError("reply: bad timing")
    return Reply(step, worker, actions, dets, ego, detect_s, images)
