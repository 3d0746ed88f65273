"""``mavsim run``: step the world over one CP interval and render every agent's camera.

This is the sensing half of an episode: who is where, what each camera sees (ground truth),
and how much the volunteers could add to the ego's view. Detection, transport, selection and
allocation plug into the same loop as they land (see docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from mavsim.overrides import parse_overrides
from mavsim.render_cli import annotate, captioned, write_png
from mavsim.scene import DEFAULT_SCENE, Scene, load_scene
from mavsim.seeding import rng_for
from mavsim.sensors import Renderer
from mavsim.world import World

VISIBLE_MIN = 0.3  # seen: visible fraction >= 0.3 and within the optical range (t >= threshold)


def run_episode(
    scene: Scene, progress: Progress | None = None
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Render all agents at every step t = 0, dt, ..., T; returns the summary and t = 0 views."""
    world = World.from_scene(scene)
    renderer = Renderer(world, rng_for(scene.seed, "render"))
    names = world.agent_names()
    vehicles = [world.agent_vehicle(n) for n in names]
    times = world.cp_times_s()
    vr = world.visual_range_m(times)
    evr = world.effective_visual_range_m(times)
    seen: dict[str, set[int]] = {n: set() for n in names}
    in_view = {n: [] for n in names}
    views: dict[str, np.ndarray] = {}
    task = progress.add_task("rendering", total=len(times) * len(names)) if progress else None
    t_min = scene.weather.contrast_threshold
    t0 = time.perf_counter()
    for t in times:
        for name, v in zip(names, vehicles, strict=True):
            frame = renderer.render_vehicle(v, float(t))
            gt = frame.pedestrians
            ok = (gt.visible_fraction >= VISIBLE_MIN) & (gt.transmission >= t_min)
            seen[name].update(int(i) for i in gt.index[ok])
            in_view[name].append(int(ok.sum()))
            if t == times[0]:
                views[name] = annotate(frame, 1, boxes=True)
            if progress is not None:
                progress.advance(task)
    elapsed = time.perf_counter() - t0
    veh = world.vehicles
    agents = []
    for name, v in zip(names, vehicles, strict=True):
        agents.append(
            {
                "agent": name,
                "vehicle": v,
                "lane": int(veh.lane[v]),
                "ahead_of_ego_m": round(float(veh.s0_m[v] - veh.s0_m[0]), 1),
                "speed_mps": round(float(veh.speed_mps[v]), 2),
                "blur_px": round(renderer.blur_px(float(veh.speed_mps[v])), 2),
                "visual_range_m_mean": round(float(vr[:, v].mean()), 1),
                "effective_visual_range_m_mean": round(float(evr[:, v].mean()), 1),
                "pedestrians_seen_per_frame_mean": round(float(np.mean(in_view[name])), 2),
                "pedestrians_seen_total": len(seen[name]),
            }
        )
    union = set().union(*seen.values())
    summary = {
        "scene": scene.name,
        "seed": scene.seed,
        "fog_mor_m": scene.weather.fog_mor_m,
        "interval_s": scene.cp.interval_s,
        "dt_s": scene.cp.dt_s,
        "steps": len(times),
        "frames": len(times) * len(names),
        "render_s": round(elapsed, 3),
        "pedestrians": len(world.pedestrians),
        "pedestrians_seen_by_ego": len(seen["ego"]),
        "pedestrians_seen_by_any_agent": len(union),
        "agents": agents,
    }
    return summary, views


def contact_sheet(views: dict[str, np.ndarray], cols: int = 4) -> np.ndarray:
    """Tile the views with their agent names."""
    tiles = [captioned(img, name) for name, img in views.items()]
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[i : i + cols], axis=1) for i in range(0, len(tiles), cols)]
    return np.concatenate(rows, axis=0)


def run_command(
    scene: Annotated[str, typer.Argument(help="Scene name or file.")] = DEFAULT_SCENE,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default recordings/SCENE_seedN).")
    ] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="Override the scene's seed.")] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Scene override KEY.PATH=VALUE.")
    ] = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar or table.")] = False,
) -> None:
    """Run one CP interval: every agent's camera, ground truth, summary JSON and views PNG."""
    overrides = parse_overrides(set_ or [])
    if seed is not None:
        overrides["seed"] = seed
    sc = load_scene(scene, overrides)
    folder = out or Path("recordings") / f"{sc.name}_seed{sc.seed}"
    con = Console(stderr=True, quiet=quiet)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=con,
        transient=True,
    ) as progress:
        summary, views = run_episode(sc, progress)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    write_png(folder / "views.png", contact_sheet(views))
    if not quiet:
        table = Table(
            title=f"{sc.name} (seed {sc.seed}, fog {sc.weather.fog_mor_m} m): "
            f"{summary['frames']} frames in {summary['render_s']} s"
        )
        for col in ("agent", "lane", "ahead m", "v m/s", "blur px", "R m", "R_eff m", "peds"):
            table.add_column(col, justify="right")
        for a in summary["agents"]:
            table.add_row(
                a["agent"],
                str(a["lane"]),
                f"{a['ahead_of_ego_m']:.0f}",
                f"{a['speed_mps']:.1f}",
                f"{a['blur_px']:.1f}",
                f"{a['visual_range_m_mean']:.0f}",
                f"{a['effective_visual_range_m_mean']:.0f}",
                str(a["pedestrians_seen_total"]),
            )
        Console().print(table)
        Console().print(
            f"pedestrians seen (visible fraction >= {VISIBLE_MIN}, within the optical range): "
            "ego alone "
            f"{summary['pedestrians_seen_by_ego']}, ego + volunteers "
            f"{summary['pedestrians_seen_by_any_agent']} of {summary['pedestrians']}"
        )
    typer.echo(f"wrote {folder / 'summary.json'} and {folder / 'views.png'}")
