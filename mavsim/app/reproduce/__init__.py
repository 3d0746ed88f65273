"""``mavsim reproduce``: the paper's tables and figures, Monte Carlo over seeds, with 95 % CIs.

A composition root like ``mavsim/app/runner.py``: it wires episodes (``mavsim.app.episode``), helper
selection (``agents.selection``), resource allocation (``agents.allocation``) and the C-V2X
link model (``transport.cv2x``). ``reproduce_command`` is the typer command.
"""

from typing import TYPE_CHECKING, Any

from mavsim.app.reproduce.command import reproduce_command

if TYPE_CHECKING:
    from mavsim.app.reproduce.plan import Plan, build_plan, run_plan

__all__ = ["Plan", "build_plan", "reproduce_command", "run_plan"]


def __getattr__(name: str) -> Any:
    """``Plan``, ``build_plan``, ``run_plan`` on first use (the CLI's start-up stays light)."""
    if name in ("Plan", "build_plan", "run_plan"):
        from mavsim.app.reproduce import plan

        return getattr(plan, name)
    raise AttributeError(f"module 'mavsim.app.reproduce' has no attribute {name!r}")
