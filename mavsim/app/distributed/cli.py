"""``mavsim agent``: a worker that hosts some agents of a distributed run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def agent_command(
    run: Annotated[str, typer.Option("--run", help="The run id the env printed.")],
    connect: Annotated[
        str, typer.Option(help="Where the env listens, e.g. tcp/10.0.0.2:7447 (comma list).")
    ],
    agents: Annotated[
        str | None,
        typer.Option(help="Agents to host, e.g. vehicle_1,vehicle_2 (default: the env assigns)."),
    ] = None,
    worker_id: Annotated[str | None, typer.Option(help="This worker's id (default w-PID).")] = None,
    record: Annotated[
        Path | None, typer.Option(help="Also write this worker's own .rrd part here.")
    ] = None,
    zenoh_config: Annotated[
        Path | None,
        typer.Option(help="zenoh JSON5 config (TLS, authentication, routers); see docs."),
    ] = None,
    start_timeout_s: Annotated[
        float, typer.Option(min=1.0, help="Give up when no env answers within this, s.")
    ] = 60.0,
    threads: Annotated[int, typer.Option(min=1, help="torch threads for the detector.")] = 1,
    secret_file: Annotated[
        Path | None,
        typer.Option(
            help="The run's secret (a 0600 file the env printed); default: $MAVSIM_RUN_SECRET."
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option(help="Print nothing on success.")] = False,
) -> None:
    """Host agents of a distributed run: fetch the scene from the env over zenoh, answer every
    step with the agents' actions and detections, leave when the env ends the run."""
    import os

    from mavsim.app.distributed.worker import read_secret, run_worker

    secret = read_secret(secret_file)
    names = [a.strip() for a in agents.split(",") if a.strip()] if agents else None
    stats = run_worker(
        run=run,
        worker=worker_id or f"w-{os.getpid()}",
        agents=names,
        connect=[c.strip() for c in connect.split(",") if c.strip()],
        config_file=str(zenoh_config) if zenoh_config else None,
        record=record,
        start_timeout_s=start_timeout_s,
        threads=threads,
        secret=secret,
    )
    if not quiet:
        typer.echo(f"worker done: {stats.steps} steps, {stats.malformed} malformed bundles ignored")
