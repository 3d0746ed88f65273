"""Issue 29's findings 3, 5, 6, 7 and 8, each performed as the mistake or the attack it was.

Distributed attacks (finding 1) and load (finding 2) are in tests/test_distributed.py, the wire
fuzzing in tests/test_wire.py, the sealed zenoh bus in tests/test_transport_bus.py, the README
tour (finding 4) in tests/test_readme_tour.py.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavsim.app import cli
from mavsim.app.outputs import dumps_summary
from mavsim.app.registry import load_registered
from mavsim.errors import UserError
from mavsim.scene import SceneError, load_scene

REPO = Path(__file__).resolve().parents[1]


def _main(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        cli.main(args)
    return int(exc.value.code or 0)


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


# ---- finding 3: outputs --------------------------------------------------------------------
def test_bad_output_paths_are_refused_before_the_episode(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    t0 = time.perf_counter()
    assert _main(["run", "--steps", "50", "--summary", str(blocker / "s.json")]) == 2
    assert "--summary" in _err(capsys)
    assert _main(["run", "--steps", "50", "--out", str(blocker / "r.rrd")]) == 2
    assert "--out" in _err(capsys)
    taken = tmp_path / "taken.json"
    taken.write_text("{}")
    assert _main(["run", "--steps", "50", "--no-record", "--summary", str(taken)]) == 2
    assert "--overwrite" in _err(capsys)
    assert taken.read_text() == "{}"
    assert time.perf_counter() - t0 < 60  # refused up front, not after 50 steps
    assert not (tmp_path / "recordings").exists() or not any((tmp_path / "recordings").iterdir())


def test_default_names_differ_by_overrides_and_never_overwrite(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    base = ["run", "--steps", "1", "--no-record", "--quiet"]
    assert _main(base) == 0
    assert _main(base) == 0  # the same run again: a fresh name, the first one kept
    assert _main([*base, "--set", "weather.fog_mor_m=50"]) == 0
    capsys.readouterr()
    names = sorted(p.name for p in (tmp_path / "recordings").glob("*.json"))
    assert len(names) == 3, names
    again = next(n for n in names if n.endswith("-2.json"))
    first = again.removesuffix("-2.json") + ".json"
    assert first in names
    fog = next(n for n in names if n not in (first, again))
    assert fog.split("_")[-1] != first.split("_")[-1]  # another hash
    summary = json.loads((tmp_path / "recordings" / fog).read_text())
    assert summary["overrides"] == {"weather.fog_mor_m": 50, "episode.steps": 1}
    taken = tmp_path / "recordings" / fog
    assert _main([*base, "--summary", str(taken), "--overwrite"]) == 0


def test_scene_name_is_a_safe_file_stem(tmp_path):
    bad = tmp_path / "escape.yaml"
    bad.write_text("name: ../../escaped\n")
    with pytest.raises(SceneError, match="name"):
        load_scene(bad)


def test_killed_and_terminated_runs_leave_readable_outputs(tmp_path, capsys):
    """SIGKILL loses at most one CP interval of the recording (5 steps here), which
    ``inspect --allow-truncated`` reads; SIGTERM writes a partial summary, marked so."""
    from mavsim.recorder import read_recording

    def start(name: str) -> tuple[subprocess.Popen, Path, Path]:
        rrd, js = tmp_path / f"{name}.rrd", tmp_path / f"{name}.json"
        cmd = [sys.executable, "-m", "mavsim", "run", "--steps", "400", "--quiet"]
        cmd += ["--set", "cp.interval_s=0.5", "--out", str(rrd), "--summary", str(js)]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        return subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True), rrd, js

    def wait_steps(proc: subprocess.Popen, rrd: Path, n: int) -> int:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                got = read_recording(rrd, allow_truncated=True).steps
            except UserError:
                got = 0
            if got >= n:
                return got
            time.sleep(1.0)
        raise AssertionError(f"no {n} steps in {rrd} ({proc.poll()})")

    killed, k_rrd, k_json = start("killed")
    termed, t_rrd, t_json = start("termed")
    try:
        wait_steps(killed, k_rrd, 5)
        killed.send_signal(signal.SIGKILL)
        killed.wait(timeout=30)
        wait_steps(termed, t_rrd, 5)
        termed.send_signal(signal.SIGTERM)
        _, err = termed.communicate(timeout=120)
    finally:
        for p in (killed, termed):
            if p.poll() is None:
                p.kill()
    assert not k_json.exists()
    with pytest.raises(UserError):
        read_recording(k_rrd)
    capsys.readouterr()
    assert _main(["inspect", str(k_rrd), "--allow-truncated", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] >= 5
    assert termed.returncode == 128 + signal.SIGTERM, err
    partial = json.loads(t_json.read_text())
    assert partial["partial"]["signal"] == "SIGTERM"
    assert 5 <= partial["partial"]["steps_done"] < 400 == partial["partial"]["steps_planned"]
    assert partial["steps"] == partial["partial"]["steps_done"]
    assert "partial" in err and read_recording(t_rrd).steps == partial["steps"]


def test_nan_and_infinity_never_reach_a_summary():
    text = dumps_summary({"energy_j": math.nan, "pdr": 0.5, "x": [math.inf, 1.0]})
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in a summary"))
    assert data["energy_j"] is None and data["x"] == [None, 1.0]
    assert data["non_finite"] == ["energy_j", "x[0]"]


# ---- finding 5: bounded inputs -------------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "what"),
    [
        ({"traffic.interval_m": [-1e9, 1e9]}, "vehicles"),
        (
            {
                "pedestrians.count": None,
                "pedestrians.density_per_km": 2000,
                "pedestrians.interval_m": [0, 1e9],
            },
            "pedestrians",
        ),
        ({"camera.width_px": 4096, "camera.height_px": 4096}, "pixels per step"),
        (
            {
                "camera.width_px": 4096,
                "camera.height_px": 4096,
                "cp.volunteers": 64,
                "cp.select": 3,
            },
            "pixels per step",
        ),
    ],
)
def test_worlds_over_the_budget_are_refused_at_validation(overrides, what):
    t0 = time.perf_counter()
    with pytest.raises(SceneError, match=f"too large: about .* {what}"):
        load_scene("foggy_highway", overrides)
    assert time.perf_counter() - t0 < 5


def _instance(tmp_path: Path, name: str, data: dict) -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_select_and_allocate_cap_n_per_solver(tmp_path, capsys):
    import numpy as np

    from agents.selection.instances import random_instance

    big = random_instance(np.random.default_rng(0), 1000, 3).to_dict()
    path = _instance(tmp_path, "big.json", big)
    t0 = time.perf_counter()
    assert _main(["select", "--instance", str(path), "--solver", "paper"]) == 2
    assert "N = 1000 is above the paper solver's limit of 200" in _err(capsys)
    alloc = {"distances_m": [50.0] * 1000, "P_T_mw": 1e6, "w_T": 5000}
    path = _instance(tmp_path, "alloc.json", alloc)
    assert _main(["allocate", "--instance", str(path), "--solver", "reference"]) == 2
    assert "M = 1000 is above the reference solver's limit of 50" in _err(capsys)
    assert time.perf_counter() - t0 < 30


def test_a_solver_past_its_time_limit_stops_with_one_line(tmp_path, capsys):
    alloc = {"distances_m": [40.0 + 5 * i for i in range(50)], "P_T_mw": 5000.0, "w_T": 200}
    path = _instance(tmp_path, "slow.json", alloc)
    args = ["allocate", "--instance", str(path), "--solver", "reference", "--time-limit-s", "0.2"]
    assert _main(args) == 2
    assert "time limit of 0.2 s" in _err(capsys)


# ---- finding 6: no silent overrides --------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--set", "cp.select=0"], "cp.select"),
        (
            [
                *("--set", "radio.total_power_mw=1"),
                *("--set", "radio.p_min_dbm=33", "--set", "radio.p_max_dbm=33"),
            ],
            "total_power_mw",
        ),
        (["--set", "radio.total_rbs=1"], "total_rbs"),
        (["--workers", "2"], "--workers: only with --distributed"),
    ],
)
def test_infeasible_settings_are_one_line_errors(args, needle, capsys):
    assert _main(["run", "--steps", "1", "--no-record", *args]) == 2
    assert needle in _err(capsys)


# ---- finding 7: user errors are exit 2, one line; strict JSON ------------------------------
def test_huge_integers_weird_values_and_deep_json_are_user_errors(tmp_path, capsys):
    scene = tmp_path / "bigint.yaml"
    scene.write_text("seed: " + "1" * 5000 + "\n")
    assert _main(["scene", "validate", str(scene)]) == 2
    assert "digits" in _err(capsys)
    with pytest.raises(SceneError, match="focal_length_mm"):
        load_scene("foggy_highway", {"camera.focal_length_mm": 1e300})
    sel = json.loads((REPO / "examples" / "select.json").read_text())
    bad_sel = {
        "bigint.json": json.dumps(sel)[:-1] + ', "M": ' + "3" * 5000 + "}",
        "weights.json": json.dumps({**sel, "weights": "abc"}),
        "deep.json": "[" * 100_000 + "]" * 100_000,
        "dup.json": json.dumps(sel)[:-1] + ', "M": 2}',
        "nan.json": json.dumps({**sel, "M": math.nan}),
    }
    needles = {
        "bigint.json": "digits",
        "weights.json": "expected a number",
        "deep.json": "nested",
        "dup.json": "duplicate key 'M'",
        "nan.json": "NaN",
    }
    for name, text in bad_sel.items():
        path = tmp_path / name
        path.write_text(text)
        assert _main(["select", "--instance", str(path)]) == 2, name
        assert needles[name] in _err(capsys), name
    alloc = json.loads((REPO / "examples" / "alloc.json").read_text())
    path = _instance(tmp_path, "wt.json", {**alloc, "w_T": "20"})
    assert _main(["allocate", "--instance", str(path)]) == 2
    assert "w_T: expected a number, got str '20'" in _err(capsys)


# ---- finding 8: classes by registered name -------------------------------------------------
def test_scenes_name_classes_only_by_registered_name(capsys):
    marker = "subprocess:Popen"
    with pytest.raises(SceneError, match=r"episode\.agents\.ego"):
        load_scene("foggy_highway", {"episode.agents.ego": marker})
    assert _main(["run", "--steps", "1", "--no-record", "--set", f"episode.agents.ego={marker}"])
    assert "episode.agents.ego" in _err(capsys)
    with pytest.raises(UserError, match="registered: ego, helper"):
        load_registered("mavsim.agents", "popen", "episode.agents.ego")
    with pytest.raises(UserError, match="tiny_centernet, tiny_centernet_balanced"):
        load_registered("mavsim.detectors", "yolo", "detector")
    for name in ("tiny_centernet", "tiny_centernet_fast", "tiny_centernet_balanced"):
        assert load_registered("mavsim.detectors", name, "detector").__name__.startswith("Tiny")
    assert load_registered("mavsim.agents", "ego", "ego").__name__ == "EgoAgent"


def test_the_scene_layer_power_conversion_is_transport_units():
    from mavsim.scene.schema import _dbm_to_mw
    from transport.units import dbm_to_mw

    for p in (-30.0, 0.0, 23.0, 33.0):
        assert _dbm_to_mw(p) == pytest.approx(float(dbm_to_mw(p)), rel=1e-15)


def test_a_stop_before_the_first_step_gives_a_valid_empty_summary():
    """A signal during start-up (before step 0) ends the episode with 0 steps played: the
    summary is still strict JSON (rates over no time are null, not a division by zero)."""
    from mavsim.app.runner import run_scene

    result = run_scene(load_scene("foggy_highway"), record_path=None, should_stop=lambda: True)
    s = result.summary
    assert s["steps"] == 0 and s["throughput_bps"] is None
    json.dumps(s, allow_nan=False)
