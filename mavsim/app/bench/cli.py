"""``mavsim bench cli``: how long the light commands take to start, each in a fresh process.

``mavsim --help``, ``mavsim scene list`` and ``mavsim scene validate FILE`` import only typer,
rich and (for the scene commands) the scene schema; every heavy library (torch, zenoh, rerun,
cvxpy, numba, matplotlib, ray, onnxruntime) is imported inside the commands that use it.
The floor is 1 s of wall time per command (the median of the repeats); ``python -c "import
mavsim"`` and a bare ``python -c pass`` are timed beside them for comparison, and each
process's CPU time (user + system) is reported too: on a loaded machine the wall time grows
with the load, the CPU time much less.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

FLOOR_S = 1.0
HEAVY_MODULES = ("torch", "zenoh", "rerun", "cvxpy", "numba", "matplotlib", "ray", "onnxruntime")


def light_commands() -> dict[str, list[str]]:
    """The commands the floor is about, as ``python -m mavsim`` argument lists."""
    from mavsim.scene.files import shipped_scenes

    scene = next(iter(shipped_scenes()), None)
    validate = ["scene", "validate", str(scene)] if scene is not None else ["scene", "validate"]
    return {
        "mavsim --help": ["--help"],
        "mavsim scene list": ["scene", "list"],
        "mavsim scene validate FILE": validate,
    }


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update({"NO_COLOR": "1", "COLUMNS": "100"})
    return env


def _run_once(argv: list[str]) -> tuple[float, float]:
    """Wall time and CPU time (user + system) of one fresh process running ``argv`` (which
    must succeed)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, env=_env(), check=False, timeout=120)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode != 0:
        err = proc.stderr.decode(errors="replace").strip().splitlines()
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}: {err[-1:] or ''}")
    return wall, cpu


def _median(values: list[float]) -> float:
    s = sorted(values)
    mid = len(s) // 2
    return s[mid] if len(s) % 2 else 0.5 * (s[mid - 1] + s[mid])


def run_cli_benchmark(repeats: int = 5) -> dict[str, Any]:
    """Median (and min, max) wall time of each light command and of the baselines over
    ``repeats`` fresh processes, interleaved so that a burst of load hits them all alike."""
    py = sys.executable
    cases = {name: [py, "-m", "mavsim", *args] for name, args in light_commands().items()}
    baselines = {
        'python -c "import mavsim"': [py, "-c", "import mavsim"],
        'python -c "pass"': [py, "-c", "pass"],
    }
    every = {**cases, **baselines}
    for argv in every.values():  # warm the file cache and the bytecode
        _run_once(argv)
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in every}
    load_before = os.getloadavg()
    for _ in range(repeats):
        for name, argv in every.items():
            times[name].append(_run_once(argv))
    load_after = os.getloadavg()

    def stats(runs: list[tuple[float, float]]) -> dict[str, float]:
        wall = sorted(w for w, _ in runs)
        return {
            "median_s": round(_median(wall), 3),
            "min_s": round(wall[0], 3),
            "max_s": round(wall[-1], 3),
            "cpu_median_s": round(_median([c for _, c in runs]), 3),
        }

    commands = {name: stats(times[name]) for name in cases}
    return {
        "benchmark": "cli",
        "repeats": repeats,
        "commands": commands,
        "baselines": {name: stats(times[name]) for name in baselines},
        "floor_s": FLOOR_S,
        "meets_floor": all(c["median_s"] < FLOOR_S for c in commands.values()),
        "loadavg_1m_before": round(load_before[0], 2),
        "loadavg_1m_after": round(load_after[0], 2),
        "cpu": {"count": os.cpu_count(), "machine": platform.machine()},
        "python": platform.python_version(),
    }


def bench_cli_command(
    repeats: Annotated[
        int, typer.Option(min=1, max=100, help="Fresh processes per command (median).")
    ] = 5,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Start-up time of mavsim --help, scene list and scene validate (fresh processes), against
    a floor of 1 s, with python -c "import mavsim" for comparison."""
    result = run_cli_benchmark(repeats)
    if as_json:
        typer.echo(json.dumps(result))
        return
    table = Table(
        title=f"CLI start-up, median of {repeats} fresh processes "
        f"(load {result['loadavg_1m_before']} -> {result['loadavg_1m_after']})"
    )
    commands = result["commands"]
    for col in ("command", "median s", "min s", "max s", "CPU s", f"< {FLOOR_S:g} s"):
        table.add_column(col, justify="right" if col != "command" else "left")
    rows = [(n, s, "yes" if s["median_s"] < FLOOR_S else "NO") for n, s in commands.items()]
    rows += [(n, s, "") for n, s in result["baselines"].items()]
    for name, s, ok in rows:
        table.add_row(
            name,
            *(f"{s[k]:.3f}" for k in ("median_s", "min_s", "max_s", "cpu_median_s")),
            ok,
        )
    Console().print(table)
    typer.echo(f"meets_floor: {str(result['meets_floor']).lower()}")
