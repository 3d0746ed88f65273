"""mavsim: cooperative perception between connected vehicles in fog under imperfect C-V2X."""

from __future__ import annotations

import os
from typing import Any

# torch's OpenMP threads spin while they wait for each other; when another process holds a
# core that turns a 1 s detector batch into 20 s. PASSIVE waiting costs little on an idle
# machine and keeps episodes fast on a busy one. It must be set before torch loads (a user
# who imports torch first, or sets the variable, keeps their choice).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"
__all__ = ["__version__", "make_aec_env", "make_env"]


def __getattr__(name: str) -> Any:
    """``mavsim.make_env`` / ``mavsim.make_aec_env``, imported on first use (the CLI stays
    light)."""
    if name in ("make_env", "make_aec_env"):
        from mavsim import env

        return getattr(env, name)
    raise AttributeError(f"module 'mavsim' has no attribute {name!r}")
