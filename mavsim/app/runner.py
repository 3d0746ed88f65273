"""``mavsim run``: one cooperative-perception episode, its summary JSON and its Rerun recording."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from mavsim.app.overrides import parse_overrides
from mavsim.errors import UserError
from mavsim.scene.names import DEFAULT_SCENE, POLICIES

if TYPE_CHECKING:
    from mavsim.scene import Scene

RECORDINGS = Path("recordings")


def default_stem(scene: Scene) -> str:
    return f"{scene.name}_{scene.episode.policy}_seed{scene.seed}"


def run_scene(
    scene: Scene,
    *,
    record_path: Path | None,
    progress: Progress | None = None,
    bus_factory: Any = None,
    detector: Any = None,
) -> Any:
    """Run one episode (recording to ``record_path`` unless None); returns the EpisodeResult."""
    from mavsim.app.episode import Episode
    from mavsim.recorder import Recorder

    recorder = None
    if record_path is not None:
        recorder = Recorder(record_path, recording_id=f"{default_stem(scene)}")
    task = progress.add_task("episode", total=scene.episode.steps) if progress else None
    try:
        episode = Episode(scene, recorder=recorder, bus_factory=bus_factory, detector=detector)
        result = episode.run((lambda _k: progress.advance(task)) if progress is not None else None)
    finally:
        if recorder is not None:
            recorder.close()
    result.recording = record_path
    return result


def _metrics_table(summary: dict[str, Any], title: str) -> Table:
    table = Table(title=title)
    for col in ("source", "precision", "recall", "F1", "AP", "mean IoU", "steps"):
        table.add_column(col, justify="right")

    def fmt(x: Any) -> str:
        return "-" if x is None else f"{x:.3f}"

    rows = [("ego alone", summary["ego_only"]), ("ego + helpers", summary["cooperative"])]
    rows += [(f"{h} alone", v) for h, v in summary["helpers"].items()]
    for name, m in rows:
        table.add_row(
            name,
            fmt(m["precision"]),
            fmt(m["recall"]),
            fmt(m["f1"]),
            fmt(m["ap"]),
            fmt(m["mean_iou"]),
            str(m["steps"]),
        )
    return table


def run_command(
    scene: Annotated[str, typer.Argument(help="Scene name or file.")] = DEFAULT_SCENE,
    policy: Annotated[
        str | None, typer.Option(help=f"Helper selection: {', '.join(POLICIES)}.")
    ] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="Override the scene's seed.")] = None,
    steps: Annotated[int | None, typer.Option(min=1, help="Episode length in steps.")] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Recording path (default recordings/SCENE_POLICY_seedN.rrd)."),
    ] = None,
    summary: Annotated[
        Path | None, typer.Option(help="Summary JSON path (default: next to the recording).")
    ] = None,
    no_record: Annotated[bool, typer.Option("--no-record", help="Write no recording.")] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set", metavar="KEY=VALUE", help="Scene override, e.g. weather.fog_mor_m=50."
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar or table.")] = False,
    distributed: Annotated[
        bool, typer.Option(help="Agents in worker processes, talking over zenoh.")
    ] = False,
    workers: Annotated[
        int, typer.Option(min=0, max=64, help="Workers to start (0: start them by hand).")
    ] = 2,
    listen: Annotated[
        str | None,
        typer.Option(help="zenoh endpoint the env listens on (default loopback, free port)."),
    ] = None,
    zenoh_config: Annotated[
        Path | None, typer.Option(help="zenoh JSON5 config (TLS, authentication, routers).")
    ] = None,
    run_id: Annotated[
        str | None, typer.Option(help="Run id of the zenoh key space (default from the scene).")
    ] = None,
) -> None:
    """Run one episode: the ego recruits helpers in fog, fuses what they share; metrics table,
    summary JSON and a Rerun recording."""
    overrides = parse_overrides(set_ or [])
    if seed is not None:
        overrides["seed"] = seed
    if policy is not None:
        if policy not in POLICIES:
            raise UserError(f"--policy: {policy!r}; allowed: {', '.join(POLICIES)}")
        overrides["episode.policy"] = policy
    if steps is not None:
        overrides["episode.steps"] = steps
    from mavsim.scene import load_scene

    sc = load_scene(scene, overrides)
    if out is not None and out.suffix != ".rrd":
        raise UserError(f"--out: {str(out)!r} must end in .rrd")
    record_path = None if no_record else (out or RECORDINGS / f"{default_stem(sc)}.rrd")
    summary_path = summary or (
        record_path.with_suffix(".json")
        if record_path is not None
        else RECORDINGS / f"{default_stem(sc)}.json"
    )
    con = Console(stderr=True, quiet=quiet)
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=con,
        transient=True,
    ) as progress:
        diagnostics = None
        if distributed:
            from mavsim.app.distributed.run import run_distributed

            out_d = run_distributed(
                sc,
                record_path=record_path,
                workers=workers,
                listen=listen,
                zenoh_config=str(zenoh_config) if zenoh_config else None,
                run_id=run_id,
                progress=progress,
            )
            result, diagnostics = out_d.result, out_d.diagnostics
        else:
            result = run_scene(sc, record_path=record_path, progress=progress)
    summary_path.parent.mkdir(parents=True, exist_ok=True)
    summary_path.write_text(json.dumps(result.summary, indent=2) + "\n")
    if diagnostics is not None:
        diag_path = summary_path.with_suffix(".distributed.json")
        diag_path.write_text(json.dumps(diagnostics, indent=2) + "\n")
        typer.echo(f"wrote {diag_path}")
    if not quiet:
        s = result.summary
        Console().print(
            _metrics_table(
                s,
                f"{sc.name} seed {sc.seed}, policy {sc.episode.policy}, fog "
                f"{sc.weather.fog_mor_m} m, {sc.episode.steps} steps in {result.wall_s:.1f} s",
            )
        )
        Console().print(
            f"packet delivery ratio {s['packet_delivery_ratio']}, throughput "
            f"{s['throughput_bps']} bit/s, helper energy {s['energy_j']} J, "
            f"helpers used {', '.join(s['helpers_used']) or 'none'}"
        )
        if s["lost_agents"]:
            Console().print(
                "lost agents (first step lost): "
                + ", ".join(f"{a} at {k}" for a, k in s["lost_agents"].items())
            )
    typer.echo(f"wrote {summary_path}")
    if record_path is not None:
        typer.echo(f"wrote {record_path}  (open it with: rerun {record_path})")
