"""``mavsim bench ...``: benchmarks the project ships (numbers, not timed tests)."""

from __future__ import annotations

import json
import os
import platform
import time
from typing import Annotated, Any

import typer
from rich.console import Console

from mavsim.app.overrides import parse_overrides
from mavsim.scene.names import DEFAULT_SCENE

bench_app = typer.Typer(
    help="Benchmarks: frames/s and friends, one core unless stated.", no_args_is_help=True
)

# The render benchmark's scene: the default scene with traffic and pedestrians set so that a
# camera has about 20 vehicles and 10 pedestrians in view (the measured means are reported).
RENDER_BENCH_OVERRIDES: dict[str, Any] = {
    "traffic.density_per_km_per_lane": 16.0,
    "pedestrians.count": 30,
    "pedestrians.interval_m": [0.0, 900.0],
}
RENDER_FLOOR_FRAMES_PER_S = 1000.0  # the renderer issue's floor, one core


def run_render_benchmark(
    scene_name: str = DEFAULT_SCENE,
    steps: int = 40,
    overrides: dict[str, Any] | None = None,
    rounds: int = 5,
) -> dict[str, Any]:
    """Render every agent's camera (ego + N volunteers) at ``steps`` time steps on one core,
    ``rounds`` times over (the same frames each round).

    Returns:
        frames_per_s (the median round), frames_per_s_best, frames_per_s_rounds and the
        conditions it was measured under (from the first round).
    """
    import cv2
    import numpy as np

    from mavsim.scene import load_scene
    from mavsim.seeding import rng_for
    from mavsim.sensors import Renderer
    from mavsim.world import World

    if rounds < 1 or steps < 1:
        raise ValueError(f"steps and rounds must be >= 1, got steps={steps}, rounds={rounds}")
    cv2.setNumThreads(1)
    scene = load_scene(scene_name, {**RENDER_BENCH_OVERRIDES, **(overrides or {})})
    world = World.from_scene(scene)
    renderer = Renderer(world, rng_for(scene.seed, "render"))
    agents = [0, *(int(v) for v in world.volunteers)]
    t0 = time.perf_counter()
    renderer.render_vehicle(0, 0.0)  # compile or load the cached kernel
    warmup_s = time.perf_counter() - t0
    dt = scene.cp.dt_s
    vehicles, peds, blur = [], [], []
    n = steps * len(agents)
    per_round = []
    start = time.perf_counter()
    for r in range(rounds):
        t_round = time.perf_counter()
        for step in range(steps):
            for a in agents:
                frame = renderer.render_vehicle(a, step * dt)
                if r == 0:
                    vehicles.append(len(frame.vehicles_in_view))
                    peds.append(len(frame.pedestrians))
                    blur.append(frame.blur_px)
        per_round.append(n / (time.perf_counter() - t_round))
    elapsed = time.perf_counter() - start
    # rounds, not one pass: a noisy host's speed swings within seconds (the median round)
    frames_per_s = round(float(np.median(per_round)), 1)
    return {
        "benchmark": "render",
        "frames_per_s": frames_per_s,
        "frames_per_s_best": round(max(per_round), 1),
        "frames_per_s_rounds": [round(x, 1) for x in per_round],
        "floor_frames_per_s": RENDER_FLOOR_FRAMES_PER_S,
        "meets_floor": frames_per_s >= RENDER_FLOOR_FRAMES_PER_S,
        "frames": n,
        "rounds": rounds,
        "elapsed_s": round(elapsed, 3),
        "warmup_s": round(warmup_s, 3),
        "resolution_px": [scene.camera.width_px, scene.camera.height_px],
        "vehicles_in_view_mean": round(float(np.mean(vehicles)), 1),
        "pedestrians_in_view_mean": round(float(np.mean(peds)), 1),
        "fog_mor_m": scene.weather.fog_mor_m,
        "blur_px_mean": round(float(np.mean(blur)), 2),
        "noise_std_dn": scene.camera.noise_std_dn,
        "threads": 1,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "scene": scene.name,
    }


@bench_app.command("render")
def bench_render(
    scene: Annotated[str, typer.Option(help="Scene name or file.")] = DEFAULT_SCENE,
    steps: Annotated[
        int, typer.Option(min=1, max=100_000, help="Time steps; each renders every agent.")
    ] = 40,
    rounds: Annotated[
        int, typer.Option(min=1, max=1000, help="Rounds over the same frames (the median).")
    ] = 5,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", metavar="KEY=VALUE", help="Scene override, e.g. weather.fog_mor_m=50."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Camera frames/s at the scene's resolution with fog, blur and noise on, one core."""
    result = run_render_benchmark(scene, steps, parse_overrides(set_ or []), rounds)
    if as_json:
        print(json.dumps(result))
        return
    con = Console()
    con.print(
        f"[bold]{result['frames_per_s']:.0f} frames/s[/bold] on one core, the median of "
        f"{result['rounds']} rounds (best {result['frames_per_s_best']:.0f}; "
        f"{result['frames']} frames a round, "
        f"{result['resolution_px'][0]}x{result['resolution_px'][1]} px, "
        f"fog {result['fog_mor_m']} m, blur {result['blur_px_mean']} px, "
        f"noise {result['noise_std_dn']} DN; {result['vehicles_in_view_mean']} vehicles and "
        f"{result['pedestrians_in_view_mean']} pedestrians in view on average); "
        f"floor {result['floor_frames_per_s']:.0f} frames/s: "
        f"{'met' if result['meets_floor'] else 'not met'}"
    )
