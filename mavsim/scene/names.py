"""Names the scene format knows, importable without pydantic (the CLI's help shows them)."""

from __future__ import annotations

DEFAULT_SCENE = "foggy_highway"

POLICIES: tuple[str, ...] = (
    "proposed",
    "proposed-paper",
    "coverage",
    "exact",
    "random",
    "proximity",
    "min-velocity",
    "all",
    "ego-only",
    "oracle",
    "anti-oracle",
)
"""Helper-selection policies by name (see agents/behaviour/policies.py)."""
