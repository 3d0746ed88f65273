"""``mavsim select``: choose M of N helpers for one instance (JSON file or scene).

A composition-root module: it wires ``agents.selection`` to the scene loader and the world.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mavsim.app.commands.limits import DEFAULT_TIME_LIMIT_S, SELECT_MAX_N, check_size, time_limit
from mavsim.app.json_input import read_json_file
from mavsim.errors import UserError
from mavsim.scene.names import DEFAULT_SCENE

if TYPE_CHECKING:
    from agents.selection import SelectionProblem

SOLVER_NAMES = (
    "paper",
    "exact",
    "enumerate",
    "greedy",
    "random",
    "proximity",
    "min-velocity",
    "all",
    "none",
)
"""``agents.selection.SOLVER_NAMES`` for the help text without importing the solvers
(tests/test_cli_startup.py checks the two agree)."""

MAX_INSTANCE_BYTES = 64 * 1024 * 1024


def load_instance(path: Path) -> SelectionProblem:
    """Read and validate a JSON instance; every problem is a ``UserError`` naming the file."""
    from agents.selection import SelectionError, SelectionProblem

    data = read_json_file(path, MAX_INSTANCE_BYTES, string_keys=("objective", "cardinality"))
    try:
        return SelectionProblem.from_dict(data)
    except SelectionError as exc:
        raise UserError(f"{path}: {exc}") from None


def _scene_instance(
    scene: str, seed: int | None, objective: str | None, cardinality: str | None
) -> tuple[SelectionProblem, int]:
    from agents.selection import SelectionError
    from agents.selection.from_world import problem_from_world
    from mavsim.scene import load_scene
    from mavsim.world import World

    sc = load_scene(scene, {"seed": seed} if seed is not None else None)
    try:
        problem = problem_from_world(
            World.from_scene(sc),
            objective=objective or "normalized",
            cardinality=cardinality or "at_most",
        )
    except SelectionError as exc:
        raise UserError(f"{scene}: {exc}") from None
    return problem, sc.seed


def select_command(
    instance: Annotated[
        Path | None, typer.Option(help="JSON instance (keys x, x0, R, v, camera, M, ...).")
    ] = None,
    scene: Annotated[
        str | None, typer.Option(help="Build the instance from a scene (name or file).")
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Scene seed (and the random solver's).")] = None,
    solver: Annotated[str, typer.Option(help=f"One of: {', '.join(SOLVER_NAMES)}.")] = "exact",
    objective: Annotated[
        str | None, typer.Option(help="Override: paper, normalized, coverage.")
    ] = None,
    cardinality: Annotated[str | None, typer.Option(help="Override: at_most, exactly.")] = None,
    horizon: Annotated[str, typer.Option(help="interval (time-averaged) or snapshot (t0).")] = (
        "interval"
    ),
    json_: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    time_limit_s: Annotated[
        float, typer.Option(help="Stop with an error after this many seconds.")
    ] = DEFAULT_TIME_LIMIT_S,
) -> None:
    """Select helpers for one instance and print the selection, objective and bound."""
    from agents.selection import SelectionError, solve
    from mavsim.seeding import rng_for

    if (instance is None) == (scene is None):
        if instance is None:
            scene = DEFAULT_SCENE
        else:
            raise UserError("give either --instance FILE.json or --scene FILE, not both")
    if instance is not None:
        problem, rng_seed = load_instance(instance), seed or 0
        changes = {k: v for k, v in (("objective", objective), ("cardinality", cardinality)) if v}
        if changes:
            try:
                problem = problem.with_(**changes)
            except SelectionError as exc:
                raise UserError(f"{instance}: {exc}") from None
    else:
        assert scene is not None
        problem, rng_seed = _scene_instance(scene, seed, objective, cardinality)
    if solver not in SOLVER_NAMES:
        raise UserError(f"--solver {solver!r}: allowed {', '.join(SOLVER_NAMES)}")
    check_size("N", solver, problem.n, SELECT_MAX_N)
    try:
        with time_limit(time_limit_s, f"select --solver {solver} (N = {problem.n})"):
            result = solve(problem, solver, rng=rng_for(rng_seed, "policy"), horizon=horizon)
    except SelectionError as exc:
        raise UserError(str(exc)) from None
    out: dict[str, Any] = result.to_json()
    if json_:
        typer.echo(json.dumps(out))
        return
    bound = out["lower_bound"] if result.sense == "min" else out["upper_bound"]
    typer.echo(
        f"{result.solver} on {problem.objective} ({problem.cardinality} M = {problem.M}, "
        f"N = {problem.n}): selected {list(result.selected)}  objective {out['objective']}  "
        f"bound {bound}  status {result.status}  {out['time_ms']} ms"
    )
