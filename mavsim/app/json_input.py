"""Reading a user's JSON file strictly: size-limited, one-line ``UserError`` on every failure.

Strict means: no duplicate keys (the later one would silently win), no NaN / Infinity literals,
integers of at most ``MAX_INT_DIGITS`` digits, nesting at most ``MAX_DEPTH`` deep, and (with
``string_keys``) a string only under a key that takes one, so ``"w_T": "20"`` is refused rather
than read as 20.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Collection
from pathlib import Path
from typing import Any

from mavsim.errors import UserError
from mavsim.resources import shipped_dir

MAX_INT_DIGITS = 30
MAX_DEPTH = 32
_STRING_RE = re.compile(r'"(?:[^"\\]|\\.)*"')


class _Strict(ValueError):
    """Raised inside the JSON hooks; becomes a one-line UserError naming the file."""


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _Strict(f"duplicate key {key!r}")
        out[key] = value
    return out


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _Strict(f"an integer of {len(text.lstrip('-'))} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def _float(text: str) -> float:
    value = float(text)
    if value in (float("inf"), float("-inf")):
        raise _Strict(f"{text[:20]!r} overflows a 64-bit float")
    return value


def _constant(name: str) -> Any:
    raise _Strict(f"{name} is not JSON (numbers must be finite)")


def _max_depth(text: str) -> int:
    """Nesting depth of brackets outside strings (vectorised, no recursion)."""
    brackets = re.findall(r"[\[\]{}]", _STRING_RE.sub("", text))
    if not brackets:
        return 0
    return max(itertools.accumulate(1 if b in "[{" else -1 for b in brackets))


def loads_strict(text: str, source: str = "<json>") -> Any:
    """Parse JSON text strictly (see the module docstring); ``UserError`` naming ``source``."""
    if _max_depth(text) > MAX_DEPTH:
        raise UserError(f"{source}: JSON nested more than {MAX_DEPTH} levels deep")
    try:
        return json.loads(
            text,
            object_pairs_hook=_pairs,
            parse_int=_int,
            parse_float=_float,
            parse_constant=_constant,
        )
    except _Strict as exc:
        raise UserError(f"{source}: not accepted JSON: {exc}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{source}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except (ValueError, RecursionError) as exc:
        raise UserError(f"{source}: not valid JSON ({type(exc).__name__})") from None


def check_no_strings(data: Any, string_keys: Collection[str], source: str) -> None:
    """Refuse a string value (or a boolean) anywhere except directly under ``string_keys``."""
    stack: list[tuple[str, Any]] = [("(top level)", data)]
    while stack:
        path, node = stack.pop()
        if isinstance(node, dict):
            for key, value in node.items():
                here = key if path == "(top level)" else f"{path}.{key}"
                if isinstance(value, str) and key in string_keys:
                    continue
                stack.append((here, value))
        elif isinstance(node, list):
            stack.extend((f"{path}[{i}]", v) for i, v in enumerate(node))
        elif isinstance(node, str | bool):
            raise UserError(
                f"{source}: {path}: expected a number, got {type(node).__name__} {node!r:.40}"
            )


def input_path(path: Path) -> Path:
    """``path``, or for a relative ``examples/...`` path that does not exist here the shipped
    example of that name (so the README's commands work outside the repository too)."""
    parts = path.parts
    if path.exists() or path.is_absolute() or len(parts) < 2 or parts[0] != "examples":
        return path
    shipped = shipped_dir("examples").joinpath(*parts[1:])
    return shipped if shipped.is_file() else path


def read_json_file(path: Path, max_bytes: int, string_keys: Collection[str] | None = None) -> Any:
    """Parse ``path`` (``input_path``) as strict UTF-8 JSON of at most ``max_bytes`` bytes;
    with ``string_keys``, only those keys may hold strings (every other leaf is a number)."""
    path = input_path(path)
    try:
        if path.stat().st_size > max_bytes:
            raise UserError(f"{path}: larger than {max_bytes // 2**20} MiB")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"{path}: cannot read the file ({exc})") from None
    data = loads_strict(text, str(path))
    if string_keys is not None:
        check_no_strings(data, string_keys, str(path))
    return data
