"""``--set key.path=value`` command-line overrides for scene fields (values parsed as YAML)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from mavsim.errors import UserError

MAX_OVERRIDE_CHARS = 1000


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["weather.fog_mor_m=50", "seed=3"]`` -> ``{"weather.fog_mor_m": 50, "seed": 3}``."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip() or len(item) > MAX_OVERRIDE_CHARS:
            raise UserError(f"--set {item!r}: expected KEY.PATH=VALUE, e.g. weather.fog_mor_m=50")
        try:
            out[key.strip()] = yaml.safe_load(raw) if raw.strip() else None
        except yaml.YAMLError:
            raise UserError(f"--set {item!r}: the value is not valid YAML") from None
    return out
