"""Agent names of the cooperative-perception env."""

from __future__ import annotations

EGO = "ego"


def helper_names(volunteers: int) -> list[str]:
    """``vehicle_1`` .. ``vehicle_N``: the ego's possible helpers."""
    return [f"vehicle_{k + 1}" for k in range(volunteers)]
