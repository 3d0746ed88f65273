"""``mavsim sweep`` on the local engine: the grid, the cell keys, the tables, resuming and a
failing cell (tiny episodes of a few steps, in this process)."""

from __future__ import annotations

import csv
import json

import pyarrow.parquet as pq
import pytest

from mavsim.app.cli import main
from mavsim.app.sweep.command import run_sweep
from mavsim.app.sweep.grid import Grid, build_cells, config_key, parse_axes, parse_seeds
from mavsim.app.sweep.store import LOG_NAME, flatten
from mavsim.errors import UserError

SCENE = "clear_highway"
STEPS = 2
BAD_DETECTOR = "nothere"  # a valid name that nothing registered
GOOD_DETECTOR = "tiny_centernet"


def test_seed_and_axis_parsing():
    assert parse_seeds("0-3,7,2") == (0, 1, 2, 3, 7)
    assert parse_axes(["weather.fog_mor_m=40,80", "x=[1,2],'a,b'"]) == (
        ("weather.fog_mor_m", (40, 80)),
        ("x", ([1, 2], "a,b")),
    )
    for bad in ("", "3-1", "a", "-2", "1-x"):
        with pytest.raises(UserError, match="--seeds"):
            parse_seeds(bad)
    with pytest.raises(UserError, match="twice"):
        parse_axes(["seed=1,2"])


def test_cell_keys_are_the_resolved_config():
    """The same episode spelled two ways is one cell; a changed value is another."""
    a = build_cells(Grid(SCENE, (0, 1), ("proposed",), (("weather.fog_mor_m", (80, 80.0)),), 3))
    assert len(a) == 2  # 80 and 80.0 resolve to the same scene
    b = build_cells(Grid(SCENE, (1, 0), (), (("weather.fog_mor_m", (80,)),), 3))
    assert {c.key for c in a} == {c.key for c in b}  # proposed is the scene's default policy
    c = build_cells(Grid(SCENE, (0,), (), (), 4))
    assert c[0].key not in {x.key for x in a}
    assert config_key(a[0].scene) == a[0].key and len(a[0].key) == 16


def test_flatten_names_columns_by_path():
    flat = flatten({"a": {"b": 1, "c": {"d": 2.5}}, "l": [1, 2], "n": float("nan")})
    assert flat == {"a.b": 1, "a.c.d": 2.5, "l": "[1,2]", "n": None}


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seeds", "5-2"], "--seeds"),
        (["--policy", "best"], "--policy"),
        (["--set", "weather.fog_mor_m"], "--set"),
        (["--set", "weather.fog_mor_m=80,-5"], "fog_mor_m"),
        (["--engine", "spark"], "--engine"),
        (["--address", "auto"], "--address"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", SCENE, "--steps", "1", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and message in err and len(err.splitlines()) == 1, err


def test_local_sweep_tables_resume_and_a_failed_cell(tmp_path):
    """2 seeds x 2 detectors (one that cannot be imported): the failed cells are recorded with
    their error and the sweep goes on; Parquet and CSV hold the same rows; a re-run skips the
    finished cells and runs a cell whose log line was lost, and the failed ones again."""
    grid = Grid(
        SCENE,
        (0, 1),
        ("proposed",),
        (("episode.agents.detector", (GOOD_DETECTOR, BAD_DETECTOR)),),
        STEPS,
    )
    out = tmp_path / "sweep"
    meta = run_sweep(grid, out, workers=1)
    assert (meta["cells"], meta["ran"], meta["failed"]) == (4, 4, 2)
    table = pq.read_table(out / "results.parquet").to_pylist()
    with (out / "results.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(table) == len(rows) == 4
    assert list(rows[0])[:7] == [
        "seed",
        "policy",
        "episode.agents.detector",
        "cell",
        "status",
        "error",
        "wall_s",
    ]
    ok = [r for r in table if r["status"] == "ok"]
    bad = [r for r in table if r["status"] == "error"]
    assert [r["seed"] for r in ok] == [0, 1] and len(bad) == 2
    assert all("nothere" in r["error"] and r["cooperative.f1"] is None for r in bad)
    assert all(0.0 <= r["cooperative.f1"] <= 1.0 and r["steps"] == STEPS for r in ok)
    summary = pq.read_table(out / "summary.parquet").to_pylist()
    f1 = [r for r in summary if r["metric"] == "cooperative.f1"]
    assert len(f1) == 1 and f1[0]["n"] == 2 and f1[0]["episode.agents.detector"] == GOOD_DETECTOR

    lines = (out / LOG_NAME).read_text().splitlines()
    recs = [json.loads(ln) for ln in lines]
    keep = [ln for ln, r in zip(lines, recs, strict=True) if r["coords"]["seed"] != 1 or r["error"]]
    (out / LOG_NAME).write_text("\n".join(keep) + "\n")  # seed 1's good cell lost
    again = run_sweep(grid, out, workers=1)
    assert (again["ran"], again["skipped"], again["failed"]) == (3, 1, 2)
    table2 = pq.read_table(out / "results.parquet").to_pylist()
    for a, b in zip(ok, [r for r in table2 if r["status"] == "ok"], strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"
        }


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--engine", "dask"], "--engine"),
        (["--address", "10.0.0.1:6379"], "only with --engine ray"),
    ],
)
def test_reproduce_engine_options_are_checked(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--quick", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and message in err and len(err.splitlines()) == 1, err
