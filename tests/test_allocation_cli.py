"""``mavsim allocate`` and ``mavsim bench allocation`` through typer's CliRunner; validation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from agents.allocation import AllocationError, AllocationProblem, ChannelSpec
from mavsim.app.bench.allocation import bench_allocation_command
from mavsim.app.commands.allocate import allocate_command
from mavsim.errors import UserError

app = typer.Typer()
app.command()(allocate_command)
bench = typer.Typer()
bench.command()(bench_allocation_command)
KEYS = {
    "power_dbm",
    "power_mw",
    "rbs",
    "objective",
    "throughput",
    "energy",
    "status",
    "time_ms",
    "solver",
}
INSTANCE = {
    "distances_m": [40.0, 120.0, 260.0],
    "P_T_mw": 300.0,
    "w_T": 20,
    "p_min_dbm": 0.0,
    "p_max_dbm": 23.0,
    "w_min": 2,
    "R_ch": 180e3,
    "channel": {
        "path_loss": "winner_b1",
        "sigma_db": 3.0,
        "P_SEN_dbm": -90.5,
        "CBR": 0.2,
        "W_subCh": 4,
        "theta": 100,
        "combination": "paper",
    },
}


def _write(tmp_path: Path, data, name: str = "inst.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_allocate_json_every_solver(tmp_path: Path) -> None:
    path = _write(tmp_path, INSTANCE)
    for solver in ("paper", "reference", "global", "uniform", "random"):
        res = CliRunner().invoke(app, ["--instance", str(path), "--solver", solver, "--json"])
        assert res.exit_code == 0, res.output
        out = json.loads(res.output)
        assert KEYS <= set(out) and out["solver"] == solver
        assert sum(out["rbs"]) == 20 and min(out["rbs"]) >= 2
        assert sum(out["power_mw"]) <= 300.0
        assert np.allclose(out["power_dbm"], 10 * np.log10(out["power_mw"]))
    res = CliRunner().invoke(app, ["--instance", str(path)])
    assert res.exit_code == 0 and "objective" in res.output and "RB @" in res.output


def test_allocate_log_distance_and_independent(tmp_path: Path) -> None:
    d = dict(
        INSTANCE,
        channel={
            "path_loss": "log_distance",
            "gamma": 3.0,
            "L0_db": 47.87,
            "combination": "independent",
        },
        objective="ee",
    )
    res = CliRunner().invoke(app, ["--instance", str(_write(tmp_path, d)), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["status"] in ("converged", "max_iter")


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"w_T": 5}, "w_T = 5 < sum of per-helper minimum blocks"),
        ({"P_T_mw": 0.0}, "P_T = 0 mW < sum of minimum powers"),
        ({"distances_m": []}, "need 1 to"),
        ({"distances_m": [1.0, "x"]}, "distances_m"),
        ({"colour": 1}, "unknown keys"),
        ({"channel": {"path_loss": "moon"}}, "channel.path_loss"),
        ({"channel": {"combination": "or"}}, "channel.combination"),
        ({"channel": {"CBR": 1.0}}, "channel.CBR"),
        ({"w_min": 1.5}, "w_min"),
        ({"p_min_dbm": 30.0}, "above p_max_dbm"),
        ({"p_max_dbm": [23.0, 23.0]}, "p_max_dbm"),
    ],
)
def test_infeasible_or_bad_instances_are_one_line_user_errors(
    tmp_path: Path, change: dict, needle: str
) -> None:
    path = _write(tmp_path, dict(INSTANCE, **change))
    res = CliRunner().invoke(app, ["--instance", str(path)])
    assert isinstance(res.exception, UserError), res.output
    msg = str(res.exception)
    assert needle in msg and "\n" not in msg and str(path) in msg


def test_files_and_solver_errors(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["--instance", str(tmp_path / "missing.json")])
    assert isinstance(res.exception, UserError) and "no such file" in str(res.exception)
    bad = tmp_path / "broken.json"
    bad.write_text("{ nope")
    res = CliRunner().invoke(app, ["--instance", str(bad)])
    assert isinstance(res.exception, UserError) and "not valid JSON" in str(res.exception)
    res = CliRunner().invoke(
        app, ["--instance", str(_write(tmp_path, INSTANCE)), "--solver", "magic"]
    )
    assert isinstance(res.exception, UserError) and "solver" in str(res.exception)


def test_problem_round_trip_and_defaults() -> None:
    p = AllocationProblem.from_dict(INSTANCE)
    q = AllocationProblem.from_dict(json.loads(json.dumps(p.to_dict())))
    assert q.to_dict() == p.to_dict() and p.m == 3 and p.free_rbs == 14
    assert ChannelSpec().combination == "paper" and ChannelSpec().selection_window_rbs == 400
    with pytest.raises(AllocationError, match="missing keys"):
        AllocationProblem.from_dict({"distances_m": [1.0]})
    with pytest.raises(AllocationError, match="objective"):
        p.with_(objective="max")


def test_bench_allocation_quick() -> None:
    res = CliRunner().invoke(
        bench, ["--instances", "30", "--reference-instances", "3", "--sweep-reps", "2", "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    names = [r["solver"] for r in out["gaps"]]
    assert names == ["exact", "paper", "global", "reference", "uniform", "random"]
    assert out["floors"]["paper_mean_gap_ok"]
    assert out["floors"]["exact_optimal_share"] == 1.0
    gaps = {r["solver"]: r for r in out["gaps"]}
    assert gaps["exact"]["max_gap"] == 0.0 and gaps["uniform"]["mean_gap"] > 0.5
    assert gaps["global"]["mean_gap"] > -1e-3  # a continuous solver may beat the grid by a hair
    assert [s["x"] for s in out["sweeps"]] == ["w_T", "P_T_mw", "M", "M"]
    res = CliRunner().invoke(bench, ["--instances", "5", "--sweep-reps", "1", "--combination", "x"])
    assert isinstance(res.exception, UserError)
