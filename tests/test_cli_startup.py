"""The light commands start without the heavy libraries (a check that can fail, not a timing):
``mavsim --help``, ``mavsim scene list`` and ``mavsim scene validate FILE`` run in a fresh
interpreter, which then reports every module it imported. ``mavsim bench cli`` times them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mavsim.app.bench.cli import FLOOR_S, HEAVY_MODULES, light_commands, run_cli_benchmark

REPO = Path(__file__).resolve().parents[1]
ALSO_UNNEEDED = ("numpy", "scipy", "cv2", "pyarrow", "pettingzoo", "gymnasium")
"""Lighter than HEAVY_MODULES, but these commands need none of them either."""

_PROBE = """
import json, runpy, sys
out = sys.argv[1]
sys.argv = ["mavsim", *sys.argv[2:]]
code = 0
try:
    runpy.run_module("mavsim", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    code = exc.code or 0
with open(out, "w") as fh:
    json.dump({"code": code, "modules": sorted(sys.modules)}, fh)
"""


def _imported(args: list[str], tmp_path: Path) -> tuple[int, set[str]]:
    """Run ``mavsim ARGS`` in a fresh interpreter; its exit code and the top-level names of
    every module it imported."""
    out = tmp_path / "modules.json"
    env = {**os.environ, "NO_COLOR": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(out), *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
        check=False,
    )
    assert out.is_file(), proc.stderr
    report = json.loads(out.read_text())
    return report["code"], {m.split(".")[0] for m in report["modules"]}


@pytest.mark.parametrize("name", sorted(light_commands()))
def test_light_command_imports_no_heavy_library(name: str, tmp_path: Path) -> None:
    code, top = _imported(light_commands()[name], tmp_path)
    assert code == 0, name
    heavy = sorted(top & {*HEAVY_MODULES, *ALSO_UNNEEDED})
    assert not heavy, f"{name} imports {heavy}"
    assert "agents" not in top and "transport" not in top, name


def test_the_probe_sees_a_heavy_import(tmp_path: Path) -> None:
    # the probe must be able to fail: `mavsim allocate` needs numba (Algorithm 1's kernel)
    instance = REPO / "examples" / "alloc.json"
    code, top = _imported(["allocate", "--instance", str(instance), "--json"], tmp_path)
    assert code == 0 and "numba" in top


def test_solver_names_in_the_help_are_the_solvers() -> None:
    from agents.allocation import SOLVER_NAMES as ALLOCATION_SOLVERS
    from agents.selection import SOLVER_NAMES as SELECTION_SOLVERS
    from mavsim.app.commands import allocate, select

    assert allocate.SOLVER_NAMES == ALLOCATION_SOLVERS
    assert select.SOLVER_NAMES == SELECTION_SOLVERS


def test_bench_cli_reports_every_command() -> None:
    result = run_cli_benchmark(repeats=1)
    assert set(result["commands"]) == set(light_commands())
    medians = [c["median_s"] for c in result["commands"].values()]
    assert all(m > 0 for m in medians)
    assert result["meets_floor"] == all(m < FLOOR_S for m in medians)
    assert result["baselines"]['python -c "import mavsim"']["median_s"] > 0
