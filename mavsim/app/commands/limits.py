"""Bounds on what one ``mavsim select`` / ``mavsim allocate`` call may cost.

Each solver has a largest instance it accepts (measured: on a 2-core machine at load average
about 15, ``select --solver paper`` took 10.5 s at N = 200 and ``allocate --solver reference``
29 s at M = 50; before these caps N = 1000 took 145 s and M = 1000 over 300 s), and every call
has a wall-clock limit (``--time-limit-s``), after which it stops with a one-line error.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

from mavsim.errors import UserError

T = TypeVar("T")

SELECT_MAX_N: dict[str, int] = {
    "paper": 200,
    "exact": 1000,
    "enumerate": 1000,
    "greedy": 20_000,
    "random": 20_000,
    "proximity": 20_000,
    "min-velocity": 20_000,
    "all": 20_000,
    "none": 20_000,
}
ALLOCATE_MAX_M: dict[str, int] = {
    "paper": 1000,
    "reference": 50,
    "global": 20,
    "exact": 20,
    "uniform": 1000,
    "random": 1000,
}
DEFAULT_TIME_LIMIT_S = 120.0


def check_size(what: str, solver: str, size: int, caps: dict[str, int]) -> None:
    """One-line UserError when ``size`` is above the solver's cap."""
    cap = caps.get(solver)
    if cap is not None and size > cap:
        raise UserError(
            f"{what} = {size} is above the {solver} solver's limit of {cap} "
            f"(limits per solver: {', '.join(f'{k} {v}' for k, v in caps.items())})"
        )


@contextmanager
def time_limit(seconds: float, what: str) -> Iterator[None]:
    """Within the block, a SIGALRM after ``seconds`` raises a one-line UserError (main thread
    only; elsewhere the block runs unbounded)."""
    if seconds <= 0:
        raise UserError(f"--time-limit-s: {seconds:g}; must be > 0")
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_alarm(_signum: int, _frame: object) -> None:
        raise UserError(f"{what}: stopped after the time limit of {seconds:g} s (--time-limit-s)")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def bounded(fn: Callable[[], T], seconds: float, what: str) -> T:
    with time_limit(seconds, what):
        return fn()
