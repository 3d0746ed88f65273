"""mavsim: cooperative perception between connected vehicles in fog under imperfect C-V2X."""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["__version__", "make_aec_env", "make_env"]


def __getattr__(name: str) -> Any:
    """``mavsim.make_env`` / ``mavsim.make_aec_env``, imported on first use (the CLI stays
    light)."""
    if name in ("make_env", "make_aec_env"):
        from mavsim import env

        return getattr(env, name)
    raise AttributeError(f"module 'mavsim' has no attribute {name!r}")
