"""``mavsim bench sweep``: episodes per second of one sweep grid on the local engine and on
Ray, with 1 and 2 worker processes, measured in the same run (and whether both engines give
the same results)."""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mavsim.scene import DEFAULT_SCENE

FLOOR_RAY_OVER_LOCAL = 1.10
"""Ray's 2-worker wall time at most 10 % above the local engine's (issue 30's floor)."""
TASK_FN = "mavsim.app.sweep.task:run_cell"


def _load() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # not Unix
        return []


def _tasks(scene: str, episodes: int, steps: int) -> list[dict[str, Any]]:
    from mavsim.app.sweep.grid import Grid, build_cells

    cells = build_cells(Grid(scene, tuple(range(episodes)), (), (), steps))
    return [{"key": c.key, "scene": c.scene} for c in cells]


def _timed(engine: str, tasks: list[dict[str, Any]], workers: int) -> tuple[float, list]:
    from mavsim.app.engines import run_tasks
    from mavsim.app.engines.local import run_local

    t0 = time.perf_counter()
    if engine == "local":  # a spawned process also for one worker, as Ray's actor is
        res = run_local(tasks, TASK_FN, workers, None, False, pool_of_one=True)
    else:
        res = run_tasks(tasks, TASK_FN, engine=engine, workers=workers)
    wall = time.perf_counter() - t0
    if engine == "ray":
        from mavsim.app.engines.ray_engine import release

        release()  # the next run starts fresh worker processes, as the local pool does
    return wall, res


def _summaries(results: list[dict[str, Any]]) -> str:
    return json.dumps([r.get("summary", r.get("error")) for r in results], sort_keys=True)


def run_sweep_benchmark(
    scene: str = DEFAULT_SCENE, episodes: int = 8, steps: int = 20, repeats: int = 1
) -> dict[str, Any]:
    """Time the same ``episodes`` x ``steps`` grid on local and Ray with 1 and 2 workers.

    Each timed run starts its worker processes (the pool's spawn, Ray's actors) and includes
    their model loading; Ray's own start-up (a private loopback instance) is timed apart, as a
    cluster is started once for many sweeps. Rounds alternate local and Ray; the best wall
    time of ``repeats`` rounds counts.
    """
    from mavsim.app.engines.ray_engine import release, start_local

    tasks = _tasks(scene, episodes, steps)
    load_before = _load()
    import ray

    t0 = time.perf_counter()
    start_local(2)
    ray_start_s = time.perf_counter() - t0
    walls: dict[str, list[float]] = {}
    outputs: dict[str, str] = {}
    try:
        for _ in range(repeats):
            for workers in (2, 1):
                for engine in ("local", "ray"):
                    name = f"{engine}_{workers}"
                    wall, res = _timed(engine, tasks, workers)
                    walls.setdefault(name, []).append(wall)
                    outputs[name] = _summaries(res)
    finally:
        release()
        ray.shutdown()
    best = {k: min(v) for k, v in walls.items()}
    rows = {
        k: {
            "wall_s": round(best[k], 2),
            "rounds_s": [round(x, 2) for x in walls[k]],
            "episodes_per_s": round(len(tasks) / best[k], 3),
        }
        for k in ("local_1", "local_2", "ray_1", "ray_2")
    }
    ratio = best["ray_2"] / best["local_2"]
    return {
        "scene": scene,
        "episodes": len(tasks),
        "steps": steps,
        "repeats": repeats,
        "engines": rows,
        "ray_start_s": round(ray_start_s, 2),
        "ray_over_local_2_workers": round(ratio, 3),
        "floor_ray_over_local": FLOOR_RAY_OVER_LOCAL,
        "meets_floor": ratio <= FLOOR_RAY_OVER_LOCAL,
        "speedup_2_over_1": {
            e: round(best[f"{e}_1"] / best[f"{e}_2"], 3) for e in ("local", "ray")
        },
        "same_results": len(set(outputs.values())) == 1,
        "load_average_before": load_before,
        "load_average_after": _load(),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
    }


def bench_sweep_command(
    scene: Annotated[str, typer.Option(help="Scene name or file.")] = DEFAULT_SCENE,
    episodes: Annotated[int, typer.Option(min=2, max=10_000, help="Episodes (seeds).")] = 8,
    steps: Annotated[int, typer.Option(min=1, max=10_000, help="Steps per episode.")] = 20,
    repeats: Annotated[int, typer.Option(min=1, max=20, help="Rounds; the best counts.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Episodes/s of one sweep on the local engine and on Ray (1 and 2 workers, same run)."""
    res = run_sweep_benchmark(scene, episodes, steps, repeats)
    if as_json:
        typer.echo(json.dumps(res, indent=1))
        return
    t = Table(title=f"{res['episodes']} episodes x {res['steps']} steps of {res['scene']}")
    for col in ("engine", "workers", "wall s", "episodes/s"):
        t.add_column(col, justify="right")
    for k, r in res["engines"].items():
        e, w = k.split("_")
        t.add_row(e, w, f"{r['wall_s']:.1f}", f"{r['episodes_per_s']:.3f}")
    con = Console()
    con.print(t)
    met = "met" if res["meets_floor"] else "NOT met"
    con.print(
        f"Ray / local wall (2 workers) {res['ray_over_local_2_workers']:.3f} (floor "
        f"{FLOOR_RAY_OVER_LOCAL}: {met}); Ray start-up {res['ray_start_s']:.1f} s apart; same "
        f"results: {res['same_results']}; load {res['load_average_before']} -> "
        f"{res['load_average_after']}"
    )
