"""``mavsim bench distributed``: the default episode in-process and with K workers."""

from __future__ import annotations

import json
import os
import time
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from mavsim.scene.names import DEFAULT_SCENE


def run_distributed_benchmark(
    scene_name: str = DEFAULT_SCENE,
    steps: int = 100,
    workers: tuple[int, ...] = (1, 2, 3),
    repeats: int = 2,
) -> dict[str, Any]:
    """Wall time of the same episode (no recording) in-process and distributed over each K in
    ``workers``, in one run on one machine, best of ``repeats`` each (episode time: from the
    env's reset to the last step, workers already up; their start-up is reported apart);
    checks that every summary is the same."""
    import torch

    from mavsim.app.bench.episode import cores_available
    from mavsim.app.distributed.run import run_distributed
    from mavsim.app.hosts import load_class
    from mavsim.app.runner import run_scene
    from mavsim.scene import load_scene

    scene = load_scene(scene_name, {"episode.steps": steps})
    torch.set_num_threads(cores_available())
    detector = load_class(scene.episode.agents.detector, "detector")()
    run_scene(load_scene(scene_name, {"episode.steps": 3}), record_path=None, detector=detector)
    runs = [run_scene(scene, record_path=None, detector=detector) for _ in range(repeats)]
    base = min(runs, key=lambda r: r.wall_s)
    in_process_s = base.wall_s
    rows: list[dict[str, Any]] = []
    for k in workers:
        tries = []
        for r in range(repeats):
            t0 = time.perf_counter()
            o = run_distributed(
                scene, record_path=None, workers=k, run_id=f"bench-{os.getpid()}-{k}-{r}"
            )
            tries.append((o, time.perf_counter() - t0))
        out, wall = min(tries, key=lambda ow: ow[0].result.wall_s)
        d = out.diagnostics
        rows.append(
            {
                "workers": k,
                "wall_s": round(wall, 3),
                "episode_s": round(out.result.wall_s, 3),
                "startup_s": round(wall - out.result.wall_s, 3),
                "speedup_vs_in_process": round(in_process_s / out.result.wall_s, 3),
                "lockstep_overhead_ms_p50": d["lockstep_overhead_ms_p50"],
                "lockstep_overhead_ms_p99": d["lockstep_overhead_ms_p99"],
                "summary_equal": all(o.result.summary == base.summary for o, _ in tries),
            }
        )
    two = next((r for r in rows if r["workers"] == 2), None)
    return {
        "scene": scene.name,
        "steps": steps,
        "in_process_s": round(in_process_s, 3),
        "repeats": repeats,
        "distributed": rows,
        "floor": "2 workers on 2 cores no slower than in-process (episode time)",
        "meets_floor": None if two is None else bool(two["episode_s"] <= in_process_s),
        "cores": cores_available(),
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


def bench_distributed_command(
    steps: Annotated[int, typer.Option(min=1, max=10_000, help="Episode steps.")] = 100,
    workers: Annotated[str, typer.Option(help="Worker counts to try, comma list.")] = "1,2,3",
    repeats: Annotated[int, typer.Option(min=1, max=10, help="Runs of each, best kept.")] = 2,
    json_: Annotated[bool, typer.Option("--json", help="Print JSON only.")] = False,
) -> None:
    """Episode wall time in-process vs distributed over K workers (zenoh on loopback), and the
    per-step lockstep overhead (wait for replies minus the slowest worker's own time)."""
    try:
        ks = tuple(int(x) for x in workers.split(",") if x.strip())
    except ValueError:
        raise typer.BadParameter(f"{workers!r}: expected a comma list of integers") from None
    if not ks or any(k < 1 or k > 16 for k in ks):
        raise typer.BadParameter(f"{workers!r}: worker counts must be 1..16")
    out = run_distributed_benchmark(DEFAULT_SCENE, steps, ks, repeats)
    if json_:
        typer.echo(json.dumps(out, indent=2))
        return
    table = Table(title=f"{out['scene']}, {steps} steps: in-process {out['in_process_s']} s")
    for col in ("workers", "episode s", "speed-up", "overhead p50 ms", "p99 ms", "same summary"):
        table.add_column(col, justify="right")
    for r in out["distributed"]:
        table.add_row(
            str(r["workers"]),
            str(r["episode_s"]),
            str(r["speedup_vs_in_process"]),
            str(r["lockstep_overhead_ms_p50"]),
            str(r["lockstep_overhead_ms_p99"]),
            str(r["summary_equal"]),
        )
    Console().print(table)
