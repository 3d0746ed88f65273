"""The README's 30-second tour, run: each command in a short version (issue 29 finding 4: a
tour command crashed). A tour line this test does not know fails it, so the tour and this
test change together."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from mavsim.app import cli

REPO = Path(__file__).resolve().parents[1]

# tour command (as in the README, comment stripped) -> the short version run here, or None with
# the test that covers it (long-running: benchmarks, training, the distributed run)
SHORT: dict[str, list[str] | str] = {
    "mavsim scene list": ["scene", "list"],
    "mavsim scene show foggy_highway": ["scene", "show", "foggy_highway"],
    "mavsim scene schema": ["scene", "schema"],
    "mavsim scene validate scenes/*.yaml": ["scene", "validate", *sorted(
        str(p) for p in (REPO / "scenes").glob("*.yaml")
    )],
    "mavsim run": ["run", "--steps", "2", "--quiet"],
    # 30 steps: the crash was at step 26 while recording
    "mavsim run winding_road --policy random --seed 3 --steps 60 --out recordings/winding.rrd": [
        "run", "winding_road", "--policy", "random", "--seed", "3", "--steps", "30",
        "--out", "recordings/winding.rrd", "--quiet",
    ],
    "mavsim run --policy oracle --steps 60 --no-record": [
        "run", "--policy", "oracle", "--steps", "6", "--no-record", "--quiet",
    ],
    "mavsim run table2 --policy proximity --no-record": [
        "run", "table2", "--policy", "proximity", "--steps", "2", "--no-record", "--quiet",
    ],
    "mavsim run --set weather.fog_mor_m=40 --set episode.share=frames --no-record": [
        "run", "--set", "weather.fog_mor_m=40", "--set", "episode.share=frames",
        "--no-record", "--steps", "2", "--quiet",
    ],
    "mavsim inspect recordings/winding.rrd": ["inspect", "recordings/winding.rrd", "--json"],
    "rerun recordings/winding.rrd": "a viewer (GUI)",
    "mavsim run --distributed --workers 2": "tests/test_distributed.py",
    "mavsim bench episode --json": "tests/test_episode.py (bench episode --steps 3)",
    "mavsim bench distributed --json": "slow; tests/test_distributed.py",
    "mavsim bench testing --json": "tests/test_testing_*.py",
    "mavsim bench cli --json": "tests/test_cli_startup.py",
    "mavsim reproduce --quick": "tests/test_reproduce.py",
    "mavsim sweep foggy_highway --seeds 0-9 --policy proposed,random --set "
    "weather.fog_mor_m=40,80 --steps 20 --out recordings/sweep": [
        "sweep", "foggy_highway", "--seeds", "0", "--policy", "proposed",
        "--set", "weather.fog_mor_m=40", "--steps", "1", "--out", "recordings/sweep",
    ],
    "mavsim sweep foggy_highway --seeds 0-999 --engine ray --address auto --out DIR": (
        "tests/test_sweep_ray.py"
    ),
    "mavsim bench sweep --json": "slow; tests/test_sweep.py",
    "mavsim render --agent vehicle_3 --t 1.0 --boxes --scale 3 --out recordings/v3.png --depth": [
        "render", "--agent", "vehicle_3", "--t", "1.0", "--boxes", "--scale", "1",
        "--out", "recordings/v3.png",
    ],
    "mavsim gallery": "regenerates docs/gallery (slow)",
    "mavsim bench render --json": "tests/test_render.py",
    "mavsim channel --distances 0,100,300,500 --tx-power-dbm 23": [
        "channel", "--distances", "0,100,300,500", "--tx-power-dbm", "23",
    ],
    "mavsim bench transport --json": "tests/test_transport_cli.py",
    "mavsim select --scene foggy_highway --seed 3 --json": [
        "select", "--scene", "foggy_highway", "--seed", "3", "--json",
    ],
    "mavsim select --instance examples/select.json --solver paper": [
        "select", "--instance", str(REPO / "examples/select.json"), "--solver", "paper",
    ],
    "mavsim bench selection --json": "tests/test_selection_cli.py",
    "mavsim allocate --instance examples/alloc.json --json": [
        "allocate", "--instance", str(REPO / "examples/alloc.json"), "--json",
    ],
    "mavsim bench allocation --json": "tests/test_allocation_cli.py",
    "mavsim eval-detector --json": "tests/test_detector.py",
    "mavsim train-detector --seed 0": "training (minutes)",
    "mavsim train-detector --preset fast": "training (minutes)",
    "mavsim bench detector --json": "tests/test_detector.py",
}  # fmt: skip


def tour_commands() -> list[str]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    block = text.split("## A 30-second tour", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    lines = [re.sub(r"(^|\s+)#.*$", "", ln).strip() for ln in block.splitlines()]
    return [ln for ln in lines if ln]


def test_every_tour_command_is_known():
    unknown = [c for c in tour_commands() if c not in SHORT]
    assert not unknown, f"README tour lines without a short version here: {unknown}"


def test_the_tour_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    ran = 0
    for command in tour_commands():
        args = SHORT[command]
        if isinstance(args, str):
            continue
        with pytest.raises(SystemExit) as exc:
            cli.main(args)
        out = capsys.readouterr()
        assert exc.value.code in (0, None), f"{command}: exit {exc.value.code}: {out.err}"
        ran += 1
        if args[0] == "inspect":
            assert json.loads(out.out)["steps"] == 30
    assert ran >= 12
    assert (tmp_path / "recordings" / "winding.json").is_file()
