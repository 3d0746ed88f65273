"""``mavsim bench testing``: how long ``mavsim.testing.run_episode`` takes on the small scenario
a test would build (the ego and two helpers in fog, three pedestrians, 10 steps), warm."""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mavsim.app.overrides import parse_overrides

FLOOR_WALL_S = 2.0
"""The issue's floor: a 10-step episode of a 3-vehicle Scenario in under 2 s, warm."""


def bench_scenario(overrides: dict[str, Any] | None = None) -> Any:
    """The benchmark's scenario: ego, two helpers, three pedestrians, fog 60 m, T = 1 s."""
    from mavsim.testing import Scenario

    sc = (
        Scenario(fog_mor_m=60, interval_s=1.0)
        .helper(ahead_m=40, lane=2)
        .helper(ahead_m=70, lane=0)
        .pedestrian(ahead_m=30)
        .pedestrian(ahead_m=55, side="left")
        .pedestrian(ahead_m=90)
    )
    for key, value in (overrides or {}).items():
        sc = sc.set(key, value)
    return sc.build()


def run_testing_benchmark(
    steps: int = 10, repeats: int = 5, overrides: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Time ``run_episode`` on ``bench_scenario``: the first call (imports, detector load,
    compiled kernels) and then ``repeats`` warm calls; the median warm call and its phases."""
    t0 = time.perf_counter()
    from mavsim.testing import run_episode

    import_s = time.perf_counter() - t0
    scene = bench_scenario(overrides)
    t0 = time.perf_counter()
    run_episode(scene, steps=steps)
    first_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run = run_episode(scene, steps=steps)
        runs.append((time.perf_counter() - t0, run))
    walls = sorted(w for w, _ in runs)
    median = statistics.median(walls)
    _, mid = min(runs, key=lambda r: abs(r[0] - median))
    phases = {k: round(v, 3) for k, v in mid.timing_s.items() if k != "images_detected"}
    phases["outside_the_loop"] = round(max(0.0, median - mid.wall_s), 3)
    return {
        "scenario": "ego + 2 helpers, 3 pedestrians, fog 60 m",
        "vehicles": 3,
        "steps": steps,
        "detector": scene.episode.agents.detector,
        "images_detected": int(mid.timing_s.get("images_detected", 0)),
        "wall_s_median": round(median, 3),
        "wall_s_best": round(walls[0], 3),
        "wall_s_runs": [round(w, 3) for w in walls],
        "phases_s_median_run": phases,
        "detect_share": round(mid.timing_s.get("detect", 0.0) / median, 3),
        "first_call_s": round(first_s, 2),
        "import_s": round(import_s, 2),
        "floor_wall_s": FLOOR_WALL_S,
        "meets_floor": bool(median < FLOOR_WALL_S),
        "repeats": repeats,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


def bench_testing_command(
    steps: Annotated[int, typer.Option(min=1, max=1000, help="Episode steps.")] = 10,
    repeats: Annotated[int, typer.Option(min=1, max=50, help="Warm runs.")] = 5,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Scene override KEY.PATH=VALUE (e.g. another detector)."),
    ] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print JSON only.")] = False,
) -> None:
    """Wall time of ``mavsim.testing.run_episode`` on a 3-vehicle Scenario (the floor: a
    10-step episode under 2 s warm), and where the time goes."""
    out = run_testing_benchmark(steps, repeats, parse_overrides(set_ or []))
    if json_:
        typer.echo(json.dumps(out, indent=2))
        return
    table = Table(title=f"run_episode benchmark: {out['scenario']}, {steps} steps")
    table.add_column("measure")
    table.add_column("value", justify="right")
    for key in (
        "wall_s_median",
        "wall_s_best",
        "detect_share",
        "images_detected",
        "first_call_s",
        "meets_floor",
        "load_average_1min",
    ):
        table.add_row(key, str(out[key]))
    for key, value in out["phases_s_median_run"].items():
        table.add_row(f"  {key} s", str(value))
    Console().print(table)
