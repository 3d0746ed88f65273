"""``mavsim sweep``: run a grid of episodes on an engine, resumably, into tidy tables."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from mavsim.app.sweep.store import (
    STATUS_ERROR,
    STATUS_OK,
    CellLog,
    read_log,
    table_rows,
    write_table,
)
from mavsim.errors import UserError

if TYPE_CHECKING:
    from mavsim.app.sweep.grid import Cell, Grid

TASK_FN = "mavsim.app.sweep.task:run_cell"
DEFAULT_OUT = Path("recordings/sweep")


def _record(cell: Cell, result: dict[str, Any]) -> dict[str, Any]:
    """The log record of a finished cell (ok with its summary, or error with its message)."""
    rec: dict[str, Any] = {"cell": cell.key, "coords": cell.coords, "wall_s": result["wall_s"]}
    if "error" in result:
        rec.update(status=STATUS_ERROR, error=result["error"], traceback=result.get("traceback"))
    else:
        rec.update(status=STATUS_OK, error=None, summary=result["summary"])
    return rec


def run_sweep(
    grid: Grid,
    out: Path,
    *,
    engine: str = "local",
    workers: int | None = None,
    address: str | None = None,
    console: Console | None = None,
) -> dict[str, Any]:
    """Run the grid's unfinished cells, then write the results and summary tables.

    Returns:
        The sweep's metadata (also written to ``out/sweep.json``).
    """
    from mavsim.app.engines import check_engine, run_tasks
    from mavsim.app.sweep.grid import build_cells
    from mavsim.app.sweep.summary import summarize, summary_markdown

    check_engine(engine, address)
    console = console or Console(stderr=True)
    cells = build_cells(grid)
    by_key = {c.key: c for c in cells}
    previous = read_log(out)
    todo = [c for c in cells if previous.get(c.key, {}).get("status") != STATUS_OK]
    records = dict(previous)
    failed = 0
    t0 = time.perf_counter()
    log = CellLog(out)
    try:
        with Progress(
            TextColumn("[bold]sweep[/] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
        ) as progress:
            bar = progress.add_task(f"{engine}: 0 failed", total=len(todo))

            def done(r: dict[str, Any]) -> None:
                nonlocal failed
                rec = _record(by_key[r["task"]["key"]], r)
                log.append(rec)
                records[rec["cell"]] = rec
                failed += rec["status"] == STATUS_ERROR
                progress.update(bar, advance=1, description=f"{engine}: {failed} failed")

            if todo:
                tasks = [{"key": c.key, "scene": c.scene} for c in todo]
                run_tasks(
                    tasks,
                    TASK_FN,
                    engine=engine,
                    workers=workers,
                    on_done=done,
                    address=address,
                    catch_errors=True,
                )
    finally:
        log.close()
    wall = time.perf_counter() - t0
    coord_names = ["seed", "policy", *(k for k, _ in grid.axes)]
    # this grid's spelling of each cell's coordinates (a resumed cell may have been logged
    # with another spelling of the same value, e.g. 80 and 80.0)
    ordered = [{**records[c.key], "coords": c.coords} for c in cells if c.key in records]
    columns, rows = table_rows(ordered, coord_names)
    files = write_table(out, "results", columns, rows)
    axes = [k for k, _ in grid.axes]
    s_cols, s_rows = summarize(rows, axes)
    files += write_table(out, "summary", s_cols, s_rows)
    md = summary_markdown(s_cols, s_rows)
    (out / "summary.md").write_text(md)
    meta = {
        "grid": grid.to_json(),
        "cells": len(cells),
        "ran": len(todo),
        "skipped": len(cells) - len(todo),
        "failed_now": failed,
        "failed": sum(r.get("status") == STATUS_ERROR for r in ordered),
        "engine": engine,
        "address": address,
        "workers": workers,
        "wall_s": round(wall, 3),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "files": [str(p) for p in [*files, out / "summary.md", out / "cells.jsonl"]],
    }
    (out / "sweep.json").write_text(json.dumps(meta, indent=1) + "\n")
    meta["summary_markdown"] = md
    return meta


def sweep_command(
    scene: Annotated[str, typer.Argument(help="Scene name or file.")],
    seeds: Annotated[str, typer.Option("--seeds", help="Seeds: 0-999, 7 or 0-9,20.")] = "0-9",
    policy: Annotated[
        str | None, typer.Option("--policy", help="Policies, comma-separated (one grid axis).")
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="A grid axis KEY.PATH=V1,V2,... (values as YAML); repeatable."),
    ] = None,
    steps: Annotated[
        int | None, typer.Option("--steps", min=1, max=100_000, help="Episode length in steps.")
    ] = None,
    engine: Annotated[str, typer.Option("--engine", help="local (process pool) or ray.")] = "local",
    address: Annotated[
        str | None,
        typer.Option("--address", help="Ray cluster: auto or HOST:PORT (default: a private one)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, max=4096, help="Worker processes (default: every CPU)."),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = DEFAULT_OUT,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar.")] = False,
) -> None:
    """Run a grid of episodes (seeds x policies x --set axes) on a process pool or Ray:
    resumable, one row per episode (Parquet + CSV), a summary with paired CIs per policy."""
    from mavsim.app.sweep.grid import Grid, parse_axes, parse_policies, parse_seeds

    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    grid = Grid(
        scene=scene,
        seeds=parse_seeds(seeds),
        policies=parse_policies(policy),
        axes=parse_axes(set_ or []),
        steps=steps,
    )
    meta = run_sweep(
        grid,
        out,
        engine=engine,
        workers=workers,
        address=address,
        console=Console(stderr=True, quiet=quiet),
    )
    typer.echo(meta.pop("summary_markdown"))
    typer.echo(
        f"sweep: {meta['cells']} cells ({meta['skipped']} already done, {meta['ran']} run, "
        f"{meta['failed']} failed) on {engine} in {meta['wall_s']:.1f} s -> {out}/results.parquet"
    )
