"""``mavsim allocate``: resource blocks and transmit power for the selected helpers (issue 6).

A composition-root module: it wires ``agents.allocation`` to the command line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mavsim.app.commands.limits import (
    ALLOCATE_MAX_M,
    DEFAULT_TIME_LIMIT_S,
    check_size,
    time_limit,
)
from mavsim.app.json_input import read_json_file
from mavsim.errors import UserError

if TYPE_CHECKING:
    from agents.allocation import AllocationProblem

MAX_INSTANCE_BYTES = 16 * 1024 * 1024
SOLVER_NAMES = ("paper", "exact", "reference", "global", "uniform", "random")
"""``agents.allocation.SOLVER_NAMES`` for the help text without importing the solvers
(tests/test_cli_startup.py checks the two agree)."""


def load_allocation_instance(path: Path) -> AllocationProblem:
    """Read and validate a JSON instance; every problem is a one-line ``UserError``."""
    from agents.allocation import AllocationError, AllocationProblem

    data = read_json_file(
        path, MAX_INSTANCE_BYTES, string_keys=("objective", "path_loss", "combination", "erf")
    )
    try:
        return AllocationProblem.from_dict(data)
    except AllocationError as exc:
        raise UserError(f"{path}: {exc}") from None


def allocate_command(
    instance: Annotated[
        Path,
        typer.Option(
            help="JSON instance: distances_m, P_T_mw, w_T, p_min_dbm, p_max_dbm, w_min, R_ch, "
            "channel {path_loss, sigma_db, P_SEN_dbm, CBR, W_subCh, theta, combination}."
        ),
    ],
    solver: Annotated[str, typer.Option(help=f"One of: {', '.join(SOLVER_NAMES)}.")] = "paper",
    seed: Annotated[int, typer.Option(help="Seed of the random and reference solvers.")] = 0,
    json_: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    time_limit_s: Annotated[
        float, typer.Option(help="Stop with an error after this many seconds.")
    ] = DEFAULT_TIME_LIMIT_S,
) -> None:
    """Split resource blocks and transmit power among the helpers; print the allocation."""
    from agents.allocation import AllocationError, solve
    from mavsim.seeding import rng_for

    problem = load_allocation_instance(instance)
    if solver not in SOLVER_NAMES:
        raise UserError(f"--solver {solver!r}: allowed {', '.join(SOLVER_NAMES)}")
    check_size("M", solver, problem.m, ALLOCATE_MAX_M)
    try:
        with time_limit(time_limit_s, f"allocate --solver {solver} (M = {problem.m})"):
            result = solve(problem, solver, rng=rng_for(seed, "policy"))
    except AllocationError as exc:
        raise UserError(str(exc)) from None
    out: dict[str, Any] = result.to_json()
    if json_:
        typer.echo(json.dumps(out))
        return
    rows = ", ".join(
        f"{i}: {w} RB @ {d:.2f} dBm"
        for i, (w, d) in enumerate(zip(out["rbs"], out["power_dbm"], strict=True))
    )
    energy = "inf" if out["energy"] is None else f"{out['energy']:.6g}"
    typer.echo(
        f"{result.solver} ({problem.objective}, M = {problem.m}, w_T = {problem.w_T}, "
        f"P_T = {problem.P_T_mw:g} mW): {rows}; objective {out['objective']:.6g}  "
        f"throughput {out['throughput']:.6g} bit/s  energy {energy} J  "
        f"status {result.status}  {out['time_ms']} ms"
    )
