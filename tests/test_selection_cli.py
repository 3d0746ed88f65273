"""``mavsim select`` and ``mavsim bench selection`` through typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from agents.selection.instances import random_instance
from mavsim.app.bench.selection import bench_selection_command
from mavsim.app.commands.select import select_command
from mavsim.errors import UserError

app = typer.Typer()
app.command()(select_command)
bench = typer.Typer()
bench.command()(bench_selection_command)
KEYS = {"selected", "objective", "lower_bound", "status", "time_ms", "solver"}


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(data))
    return path


def test_select_instance_json(tmp_path: Path) -> None:
    p = random_instance(np.random.default_rng(0), 12, 3, objective="paper")
    path = _write(tmp_path, p.to_dict())
    res = CliRunner().invoke(app, ["--instance", str(path), "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert KEYS <= set(out) and out["solver"] == "exact" and out["status"] == "optimal"
    assert out["lower_bound"] == pytest.approx(out["objective"])
    for solver in ("greedy", "proximity", "random"):
        res = CliRunner().invoke(app, ["--instance", str(path), "--solver", solver, "--json"])
        assert res.exit_code == 0 and json.loads(res.output)["solver"] == solver


def test_select_scene() -> None:
    res = CliRunner().invoke(app, ["--scene", "foggy_highway", "--seed", "3", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert 1 <= len(out["selected"]) <= 3 and all(0 <= i < 10 for i in out["selected"])
    res = CliRunner().invoke(app, ["--scene", "foggy_highway", "--objective", "coverage"])
    assert res.exit_code == 0 and "coverage" in res.output


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"x": [[1.0, 2.0], [3.0]]}, "x:"),
        ({"R": [[float("nan")] * 11] * 12}, "NaN"),
        ({"R": [[-1.0] * 11] * 12}, ">= 0"),
        ({"M": 0}, "M:"),
        ({"objective": "best"}, "objective"),
    ],
)
def test_bad_instance_is_a_one_line_user_error(tmp_path: Path, change, needle) -> None:
    d = random_instance(np.random.default_rng(0), 12, 3).to_dict()
    text = json.dumps({**d, **change}).replace("NaN", "NaN")
    path = tmp_path / "bad.json"
    path.write_text(text)
    res = CliRunner().invoke(app, ["--instance", str(path)])
    assert isinstance(res.exception, UserError)
    msg = str(res.exception)
    assert needle in msg and "\n" not in msg and str(path) in msg


def test_unreadable_files(tmp_path: Path) -> None:
    for args in (["--instance", str(tmp_path / "missing.json")],):
        res = CliRunner().invoke(app, args)
        assert isinstance(res.exception, UserError) and "no such file" in str(res.exception)
    bad = tmp_path / "broken.json"
    bad.write_text("{ not json")
    res = CliRunner().invoke(app, ["--instance", str(bad)])
    assert isinstance(res.exception, UserError) and "not valid JSON" in str(res.exception)
    res = CliRunner().invoke(app, ["--instance", str(bad), "--scene", "foggy_highway"])
    assert isinstance(res.exception, UserError)
    d = random_instance(np.random.default_rng(0), 4, 2).to_dict()
    res = CliRunner().invoke(app, ["--instance", str(_write(tmp_path, d)), "--solver", "magic"])
    assert isinstance(res.exception, UserError) and "solver" in str(res.exception)


def test_bench_selection_quick() -> None:
    res = CliRunner().invoke(bench, ["--quick", "--reps", "2", "--paper-reps", "1", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    solvers = {r["solver"] for r in out["rows"]}
    assert {"exact", "paper", "greedy", "proximity", "min-velocity", "random"} <= solvers
    exact = [r for r in out["rows"] if r["solver"] == "exact"]
    assert all(r["share_optimal"] == 1.0 and r["gap_max"] == 0.0 for r in exact)
    assert out["floor"]["ok"] and out["paper_vs_exact"]
