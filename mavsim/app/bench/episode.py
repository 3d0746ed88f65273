"""``mavsim bench episode``: agent-steps per second of the default episode, with and without
recording, and the recording's size per step."""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mavsim.app.overrides import parse_overrides
from mavsim.scene.names import DEFAULT_SCENE

# the ONNX Runtime issue's floor with the default detector (its default backend): 300
# agent-steps/s without recording (was 200 with the torch detector), recording <= 15 % on top
FLOOR_AGENT_STEPS_PER_S = 300.0
FLOOR_RECORD_SHARE = 0.15


def cores_available() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_episode_benchmark(
    scene_name: str = DEFAULT_SCENE,
    steps: int = 100,
    repeats: int = 2,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Time the scene's episode for ``steps`` steps, without and with a recording (best of
    ``repeats`` each, alternating), after a warm-up episode that loads the detector and the
    compiled kernels and starts Rerun (its first log in a process sets it up, about 0.6 s,
    once). ``overrides``: scene overrides (``KEY.PATH: value``), e.g. another
    ``episode.agents.detector``."""
    import torch

    from mavsim.app.runner import run_scene
    from mavsim.scene import load_scene

    threads = cores_available()
    torch.set_num_threads(threads)
    from mavsim.app.hosts import load_class

    scene = load_scene(scene_name, {**(overrides or {}), "episode.steps": steps})
    detector = load_class(scene.episode.agents.detector, "detector")()
    warm = load_scene(scene_name, {**(overrides or {}), "episode.steps": 5})
    agents = scene.cp.volunteers + 1
    plain: list[Any] = []
    recorded: list[tuple[Any, int]] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_scene(warm, record_path=Path(tmp) / "warmup.rrd", detector=detector)
        warmup_s = time.perf_counter() - t0
        for r in range(repeats):
            plain.append(run_scene(scene, record_path=None, detector=detector))
            path = Path(tmp) / f"bench{r}.rrd"
            res = run_scene(scene, record_path=path, detector=detector)
            recorded.append((res, path.stat().st_size))
    best_plain = min(plain, key=lambda r: r.wall_s)
    best_rec, size = min(recorded, key=lambda r: r[0].wall_s)
    # what recording costs: the extra wall time (Rerun encodes and writes on its own threads,
    # so the time inside log_step alone would undercount), as a share of the recorded episode
    record_share = max(0.0, best_rec.wall_s - best_plain.wall_s) / best_rec.wall_s
    record_calls_share = best_rec.timing_s["record"] / best_rec.wall_s
    aps_plain = steps * agents / best_plain.wall_s
    aps_rec = steps * agents / best_rec.wall_s
    phases = {k: round(v, 3) for k, v in best_plain.timing_s.items()}
    return {
        "scene": scene.name,
        "steps": steps,
        "agents": agents,
        "policy": scene.episode.policy,
        "detector": scene.episode.agents.detector,
        "detector_backend": getattr(detector, "backend", None),
        "images_detected_per_step": round(best_plain.timing_s["images_detected"] / steps, 2),
        "wall_s_no_record": round(best_plain.wall_s, 3),
        "wall_s_record": round(best_rec.wall_s, 3),
        "agent_steps_per_s_no_record": round(aps_plain, 1),
        "agent_steps_per_s_record": round(aps_rec, 1),
        "record_share_of_episode": round(record_share, 4),
        "record_calls_share_of_episode": round(record_calls_share, 4),
        "rrd_bytes_per_step": round(size / steps),
        "phases_s_no_record": phases,
        "floor_agent_steps_per_s": FLOOR_AGENT_STEPS_PER_S,
        "floor_record_share": FLOOR_RECORD_SHARE,
        "meets_floors": bool(
            aps_plain >= FLOOR_AGENT_STEPS_PER_S
            and aps_rec >= FLOOR_AGENT_STEPS_PER_S
            and record_share <= FLOOR_RECORD_SHARE
        ),
        "warmup_s": round(warmup_s, 2),
        "torch_threads": threads,
        "repeats": repeats,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs",
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


def bench_episode_command(
    steps: Annotated[int, typer.Option(min=1, max=10_000, help="Episode steps.")] = 100,
    repeats: Annotated[int, typer.Option(min=1, max=10, help="Runs of each kind.")] = 2,
    scene: Annotated[str, typer.Option(help="Scene name or file.")] = DEFAULT_SCENE,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Scene override KEY.PATH=VALUE, e.g. episode.agents.detector="
            "tiny_centernet_balanced.",
        ),
    ] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print JSON only.")] = False,
) -> None:
    """Agent-steps per second of an episode (detector on the ego and every sharing helper),
    with and without the Rerun recording, and the .rrd size per step."""
    out = run_episode_benchmark(scene, steps, repeats, parse_overrides(set_ or []))
    if json_:
        typer.echo(json.dumps(out, indent=2))
        return
    table = Table(title=f"episode benchmark: {out['scene']}, {steps} steps, {out['agents']} agents")
    table.add_column("measure")
    table.add_column("value", justify="right")
    for key in (
        "detector",
        "detector_backend",
        "agent_steps_per_s_no_record",
        "agent_steps_per_s_record",
        "record_share_of_episode",
        "rrd_bytes_per_step",
        "images_detected_per_step",
        "wall_s_no_record",
        "wall_s_record",
        "torch_threads",
        "load_average_1min",
    ):
        value = out[key]
        table.add_row(key, str(value))
    Console().print(table)
    Console().print(
        f"floors: >= {FLOOR_AGENT_STEPS_PER_S:.0f} agent-steps/s, recording <= "
        f"{FLOOR_RECORD_SHARE:.0%} of the episode: " + ("met" if out["meets_floors"] else "NOT met")
    )
