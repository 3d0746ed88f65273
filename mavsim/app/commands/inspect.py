"""``mavsim inspect FILE.rrd``: what a recording holds (agents, steps, entities, metrics)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

# mavsim.recorder (and rerun) are imported inside the command: other commands stay fast.

MEAN_NOTE = (
    "mean of steps: the unweighted mean of the per-step values logged in the recording (every "
    "step counts once, however many pedestrians it had); `mavsim run`'s table and summary JSON "
    "pool the detections of all steps (true and false positives and misses summed, then "
    "precision, recall and F1), so the two differ."
)


def inspect_command(
    file: Annotated[Path, typer.Argument(metavar="FILE", help="An episode recording (.rrd).")],
    json_: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    allow_truncated: Annotated[
        bool,
        typer.Option(
            "--allow-truncated",
            help="Read a file without footer (a killed run's) up to its last complete message.",
        ),
    ] = False,
) -> None:
    """Summarise a recording: its agents, steps, rows per entity and each metric's last value
    and mean of the per-step values (not the pooled figures of mavsim run's table)."""
    from mavsim.recorder.reader import read_recording

    summary = read_recording(file, allow_truncated=allow_truncated)
    if json_:
        typer.echo(json.dumps(summary.to_dict()))
        return
    console = Console(highlight=False, soft_wrap=True)
    steps = f"{summary.steps} ({summary.first_step}..{summary.last_step})" if summary.steps else "0"
    console.print(
        Text.assemble(
            (str(summary.path), "bold"),
            f"  recording {summary.recording_id}  application {summary.application_id}  ",
            f"steps {steps}",
        )
    )
    agents = Table("agent", "image steps", "detection steps", title="Agents")
    for agent in summary.agents:
        agents.add_row(
            agent,
            _steps_text(summary.image_steps.get(agent, ()), summary.steps),
            _steps_text(summary.detection_steps.get(agent, ()), summary.steps),
        )
    console.print(agents)
    metrics = Table(
        "metric",
        "last",
        "mean of steps",
        "steps",
        title="Metrics",
        caption=MEAN_NOTE,
        caption_justify="left",
    )
    for name, m in summary.metrics.items():
        metrics.add_row(name, f"{m.last:.4g}", f"{m.mean:.4g}", str(m.count))
    console.print(metrics)
    entities = Table("entity", "rows", title="Entities")
    for entity, rows in summary.entity_rows.items():
        entities.add_row(entity, str(rows))
    console.print(entities)


def _steps_text(steps: tuple[int, ...], total: int) -> str:
    """``12/12`` plus the range when some steps are present."""
    if not steps:
        return f"0/{total}"
    return f"{len(steps)}/{total} ({steps[0]}..{steps[-1]})"
