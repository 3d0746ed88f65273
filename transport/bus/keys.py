"""Key expressions ``mavsim/<run>/<agent>/<topic>`` and zenoh-style pattern matching."""

from __future__ import annotations

import re

ROOT = "mavsim"
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _check_chunk(name: str, what: str) -> str:
    if not _CHUNK.match(name):
        raise ValueError(f"{what} {name!r} must be non-empty letters, digits, '_', '.' or '-'")
    return name


def topic_key(run: str, agent: str, topic: str) -> str:
    """The key of ``topic`` published by ``agent`` in ``run``; topic may have '/' levels."""
    parts = [_check_chunk(run, "run"), _check_chunk(agent, "agent")]
    parts += [_check_chunk(t, "topic level") for t in topic.split("/")]
    return "/".join([ROOT, *parts])


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh key-expression semantics for a concrete key: ``*`` one chunk, ``**`` zero or more."""
    return _match(pattern.split("/"), key.split("/"))


def _match(pat: list[str], key: list[str]) -> bool:
    if not pat:
        return not key
    head = pat[0]
    if head == "**":
        return any(_match(pat[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    if head == "*" or head == key[0]:
        return _match(pat[1:], key[1:])
    return False
