"""``mavsim run``: one cooperative-perception episode, its summary JSON and its Rerun recording."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from mavsim.app.outputs import (
    check_output,
    default_stem,
    dumps_summary,
    fresh_stem,
    stop_on_signals,
    write_atomic,
)
from mavsim.app.overrides import parse_overrides
from mavsim.errors import UserError
from mavsim.scene.names import DEFAULT_SCENE, POLICIES

if TYPE_CHECKING:
    from mavsim.scene import Scene

RECORDINGS = Path("recordings")


def run_scene(
    scene: Scene,
    *,
    record_path: Path | None,
    progress: Progress | None = None,
    bus_factory: Any = None,
    detector: Any = None,
    should_stop: Any = None,
) -> Any:
    """Run one episode (recording to ``record_path`` unless None); returns the EpisodeResult.
    The recording is flushed to disk once per CP interval, so a killed run keeps all but the
    last interval; ``should_stop()`` True ends the episode early (a signal)."""
    from mavsim.app.episode import Episode
    from mavsim.recorder import Recorder

    recorder = None
    if record_path is not None:
        per_interval = max(1, round(scene.cp.interval_s / scene.cp.dt_s))
        recorder = Recorder(
            record_path, recording_id=default_stem(scene), buffer_steps=per_interval
        )
    task = progress.add_task("episode", total=scene.episode.steps) if progress else None
    try:
        episode = Episode(scene, recorder=recorder, bus_factory=bus_factory, detector=detector)
        result = episode.run(
            (lambda _k: progress.advance(task)) if progress is not None else None,
            should_stop=should_stop,
        )
    finally:
        if recorder is not None:
            recorder.close()
    result.recording = record_path
    return result


def _metrics_table(summary: dict[str, Any], title: str) -> Table:
    table = Table(title=title + " (bird's-eye view, cooperative truth; image: the ego's own)")
    for col in ("source", "precision", "recall", "F1", "AP", "image F1", "steps"):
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
            fmt((m.get("image") or {}).get("f1")),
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
        typer.Option(
            help="Recording path (default recordings/SCENE_POLICY_seedN_HASH.rrd, HASH from "
            "the resolved scene)."
        ),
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
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace existing --out / --summary files.")
    ] = False,
    workers: Annotated[
        int | None,
        typer.Option(
            min=0, max=64, help="With --distributed: workers to start (0: by hand). Default 2."
        ),
    ] = None,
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
    stall_limit_s: Annotated[
        float | None,
        typer.Option(
            min=1.0,
            help="With --distributed: fail the run when a step waits this long for a live "
            "worker (default 600 s).",
        ),
    ] = None,
    insecure: Annotated[
        bool,
        typer.Option(
            "--insecure",
            help="Allow --listen on a non-loopback address without TLS (docs/SECURITY.md).",
        ),
    ] = False,
) -> None:
    """Run one episode: the ego recruits helpers in fog, fuses what they share; metrics table,
    summary JSON and a Rerun recording."""
    if not distributed:
        given = {
            "--workers": workers is not None,
            "--listen": listen is not None,
            "--zenoh-config": zenoh_config is not None,
            "--run-id": run_id is not None,
            "--stall-limit-s": stall_limit_s is not None,
            "--insecure": insecure,
        }
        extra = [name for name, on in given.items() if on]
        if extra:
            raise UserError(f"{', '.join(extra)}: only with --distributed")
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
    record_path, summary_path, diag_path = _output_paths(
        sc, out, summary, no_record, distributed, overwrite
    )
    con = Console(stderr=True, quiet=quiet)
    with (
        Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            console=con,
            transient=True,
        ) as progress,
        stop_on_signals() as stop,
    ):
        diagnostics = None
        if distributed:
            from mavsim.app.distributed.run import run_distributed

            out_d = run_distributed(
                sc,
                record_path=record_path,
                workers=2 if workers is None else workers,
                listen=listen,
                zenoh_config=str(zenoh_config) if zenoh_config else None,
                run_id=run_id,
                progress=progress,
                insecure=insecure,
                should_stop=stop,
                stall_limit_s=600.0 if stall_limit_s is None else stall_limit_s,
            )
            result, diagnostics = out_d.result, out_d.diagnostics
        else:
            result = run_scene(sc, record_path=record_path, progress=progress, should_stop=stop)
    written = {**result.summary, "overrides": overrides}
    if stop():
        written["partial"] = {
            "signal": stop.name,
            "steps_done": result.steps_done,
            "steps_planned": sc.episode.steps,
        }
    write_atomic(summary_path, dumps_summary(written))
    if diagnostics is not None and diag_path is not None:
        write_atomic(diag_path, dumps_summary(diagnostics))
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
            f"{'-' if s['throughput_bps'] is None else s['throughput_bps']} bit/s, helper "
            f"energy {s['energy_j']} J, "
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
    if stop():
        typer.echo(
            f"stopped by {stop.name} after {result.steps_done} of {sc.episode.steps} steps: "
            "the summary is partial",
            err=True,
        )
        raise typer.Exit(128 + int(stop.signum or 0))


def _output_paths(
    sc: Scene,
    out: Path | None,
    summary: Path | None,
    no_record: bool,
    distributed: bool,
    overwrite: bool,
) -> tuple[Path | None, Path, Path | None]:
    """The recording, summary and diagnostics paths, each checked before the episode."""
    if out is not None and out.suffix != ".rrd":
        raise UserError(f"--out: {str(out)!r} must end in .rrd")
    if summary is not None and summary.suffix != ".json":
        raise UserError(f"--summary: {str(summary)!r} must end in .json")
    suffixes = (".rrd", ".json", ".distributed.json")
    if out is None and not no_record:
        record_path: Path | None = (
            RECORDINGS / f"{fresh_stem(RECORDINGS, default_stem(sc), suffixes)}.rrd"
        )
    else:
        record_path = None if no_record else out
    if summary is not None:
        summary_path = summary
    elif record_path is not None:
        summary_path = record_path.with_suffix(".json")
    else:
        summary_path = RECORDINGS / f"{fresh_stem(RECORDINGS, default_stem(sc), suffixes)}.json"
    diag_path = summary_path.with_suffix(".distributed.json") if distributed else None
    if record_path is not None:
        check_output(record_path, "--out", overwrite=overwrite)
    check_output(summary_path, "--summary", overwrite=overwrite)
    if diag_path is not None:
        check_output(diag_path, "--summary (its .distributed.json)", overwrite=overwrite)
    return record_path, summary_path, diag_path
