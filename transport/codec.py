"""Compact, safe binary codec: msgpack arrays of typed fields, never pickle.

Wire format: ``b"MV"`` + msgpack ``[kind, version, [field, ...]]`` with fields in dataclass
order, nested dataclasses as arrays, tuples as arrays, bytes as msgpack bin. Decoding checks
every field's type against the message class; anything else raises ``DecodeError``.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable
from functools import cache
from typing import Any, Literal

import msgpack

from transport.messages import MESSAGE_TYPES, Message

MAGIC = b"MV"
MAX_MESSAGE_BYTES = 4 * 1024 * 1024
"""Largest encoded message accepted (a 64 kB frame chunk fits many times over)."""
MAX_ITEMS = 4096
"""Largest array accepted (objects, boxes, helpers)."""

Reason = Literal["truncated", "oversized", "malformed", "unknown_kind", "version", "schema"]
_BY_KIND: dict[int, type] = {cls.KIND: cls for cls in MESSAGE_TYPES}


class DecodeError(ValueError):
    """Bytes that are not a valid message; ``reason`` says which check failed."""

    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason: Reason = reason


class EncodeError(ValueError):
    """A message that cannot be encoded (wrong field type or too large)."""


@cache
def _hints(cls: type) -> list[tuple[str, Any]]:
    hints = typing.get_type_hints(cls)
    return [(f.name, hints[f.name]) for f in dataclasses.fields(cls)]


_PLAIN_TYPES = frozenset({int, float, str, bytes, bool, type(None)})


def _to_wire(value: Any) -> Any:
    if type(value) in _PLAIN_TYPES:  # most fields: no dataclass or sequence checks
        return value
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [_to_wire(getattr(value, name)) for name, _ in _hints(type(value))]
    if isinstance(value, tuple | list):
        return [_to_wire(v) for v in value]
    return value


def encode(message: Message) -> bytes:
    """Encode a message; raises ``EncodeError`` if it does not match its schema or is too big."""
    cls = type(message)
    if _BY_KIND.get(getattr(cls, "KIND", -1)) is not cls:
        raise EncodeError(f"not a transport message: {cls.__name__}")
    wire = _to_wire(message)
    try:
        _from_wire(cls, wire, "")
    except DecodeError as exc:
        raise EncodeError(str(exc)) from None
    data = MAGIC + msgpack.packb([cls.KIND, cls.VERSION, wire], use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise EncodeError(f"{cls.__name__} is {len(data)} bytes > {MAX_MESSAGE_BYTES}")
    return data


def _no_ext(code: int, data: bytes) -> Any:
    raise DecodeError("malformed", f"msgpack extension type {code} not allowed")


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Decode bytes from anywhere; only ``DecodeError`` escapes, never code execution."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError("malformed", f"not bytes: {type(data).__name__}")
    raw = bytes(data)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise DecodeError("oversized", f"{len(raw)} bytes > {MAX_MESSAGE_BYTES}")
    if len(raw) < len(MAGIC) + 1:
        raise DecodeError("truncated", f"{len(raw)} bytes")
    if raw[: len(MAGIC)] != MAGIC:
        raise DecodeError("malformed", "bad magic")
    try:
        obj = msgpack.unpackb(
            raw[len(MAGIC) :],
            raw=False,
            use_list=True,
            strict_map_key=True,
            ext_hook=_no_ext,
            max_bin_len=MAX_MESSAGE_BYTES,
            max_str_len=MAX_MESSAGE_BYTES,
            max_array_len=MAX_ITEMS,
            max_map_len=0,
            max_ext_len=0,
            timestamp=0,
        )
    except DecodeError:
        raise
    except msgpack.OutOfData as exc:
        raise DecodeError("truncated", str(exc) or "out of data") from None
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise DecodeError("malformed", type(exc).__name__) from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        if "incomplete" in str(exc):
            raise DecodeError("truncated", str(exc)) from None
        raise DecodeError("malformed", f"{type(exc).__name__}: {exc}") from None
    if not (isinstance(obj, list) and len(obj) == 3):
        raise DecodeError("malformed", "envelope is not [kind, version, fields]")
    kind, version, fields = obj
    if type(kind) is not int or kind not in _BY_KIND:
        raise DecodeError("unknown_kind", repr(kind)[:40])
    cls = _BY_KIND[kind]
    if type(version) is not int or version != cls.VERSION:
        raise DecodeError("version", f"{cls.__name__} v{version!r}, expected v{cls.VERSION}")
    return _from_wire(cls, fields, cls.__name__)


def _from_wire(tp: Any, value: Any, path: str) -> Any:
    """``value`` checked against ``tp`` and built; a mismatch is a ``DecodeError`` naming
    where (``path``, then the fields down to the bad one)."""
    try:
        return _reader(tp)(value)
    except _Mismatch as exc:
        raise DecodeError("schema", f"{path}{exc.where}: {exc.detail}") from None


class _Mismatch(Exception):
    """A wire value that does not fit its type; ``where`` grows as it leaves each field."""

    def __init__(self, detail: str) -> None:
        self.where = ""
        self.detail = detail


_SCALARS = (int, str, bytes, bool)


@cache
def _reader(tp: Any) -> Callable[[Any], Any]:
    """A function that checks a wire value against ``tp`` and builds it, made once per type
    (the type hints are walked here, not for every message)."""
    if dataclasses.is_dataclass(tp):
        fields = [(f".{n}", _reader(t)) for n, t in _hints(tp)]
        n_fields = len(fields)

        def read_dataclass(value: Any) -> Any:
            if not isinstance(value, list) or len(value) != n_fields:
                raise _Mismatch(f"expected {n_fields} fields")
            out = []
            for (where, read), v in zip(fields, value, strict=True):
                try:
                    out.append(read(v))
                except _Mismatch as exc:
                    exc.where = where + exc.where
                    raise
            return tp(*out)

        return read_dataclass
    origin = typing.get_origin(tp)
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            item = _reader(args[0])

            def read_items(value: Any) -> tuple:
                if not isinstance(value, list | tuple):
                    raise _Mismatch("expected an array")
                try:
                    return tuple([item(v) for v in value])
                except _Mismatch as exc:
                    exc.where = "[]" + exc.where
                    raise

            return read_items
        items = [_reader(a) for a in args]

        def read_fixed(value: Any) -> tuple:
            if not isinstance(value, list | tuple):
                raise _Mismatch("expected an array")
            if len(value) != len(items):
                raise _Mismatch(f"expected {len(items)} items")
            try:
                return tuple([read(v) for read, v in zip(items, value, strict=True)])
            except _Mismatch as exc:
                exc.where = "[]" + exc.where
                raise

        return read_fixed
    if origin in (typing.Union, types.UnionType):

        def read_union(value: Any) -> Any:
            raise _Mismatch("unions are not wire types")

        return read_union
    name = getattr(tp, "__name__", tp)
    if tp is float:

        def read_float(value: Any) -> float:
            if type(value) is float or type(value) is int:
                return float(value)
            raise _Mismatch(f"expected {name}, got {type(value).__name__}")

        return read_float

    wire_scalar = tp in _SCALARS

    def read_scalar(value: Any) -> Any:
        if wire_scalar and type(value) is tp:
            return value
        raise _Mismatch(f"expected {name}, got {type(value).__name__}")

    return read_scalar
