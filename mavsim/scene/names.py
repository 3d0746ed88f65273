"""Names the scene format knows, importable without pydantic (the CLI's help shows them)."""

from __future__ import annotations

DEFAULT_SCENE = "foggy_highway"

POLICIES: tuple[str, ...] = (
    "proposed",
    "coverage",
    "exact",
    "random",
    "proximity",
    "min-velocity",
    "all",
    "ego-only",
)
"""Helper-selection policies by name (see agents/behaviour/policies.py)."""
