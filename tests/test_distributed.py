"""Distributed runs: real worker processes, real zenoh on loopback, real recordings."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
import zenoh

from mavsim.app.distributed import keys
from mavsim.app.distributed.run import run_distributed
from mavsim.app.episode import Episode
from mavsim.errors import UserError
from mavsim.recorder import read_recording, verify_rrd
from mavsim.scene import load_scene

# T = 1 s (10 steps): decisions at steps 3, 13; a short episode crosses one re-selection
SHORT = {"episode.steps": 16, "cp.interval_s": 1.0, "seed": 1}


def _scene(**extra):
    return load_scene("foggy_highway", {**SHORT, **extra})


def _no_workers_left(run: str) -> bool:
    out = subprocess.run(["pgrep", "-f", f"--run {run}"], capture_output=True, text=True)
    return out.stdout.strip() == ""


@pytest.fixture(scope="module")
def in_process_summary() -> dict:
    return Episode(_scene()).run().summary


def test_distributed_summary_equals_in_process(in_process_summary, tmp_path):
    out = run_distributed(_scene(), record_path=tmp_path / "d.rrd", workers=2, run_id="t-equal")
    assert json.dumps(out.result.summary, sort_keys=True) == json.dumps(
        in_process_summary, sort_keys=True
    )
    assert out.diagnostics["dead_workers"] == {} and out.diagnostics["late_steps"] == {}
    ok, why = verify_rrd(tmp_path / "d.rrd")
    assert ok, why
    rec = read_recording(tmp_path / "d.rrd")
    assert rec.steps == SHORT["episode.steps"]
    # every process logged under the same recording id into the one merged file
    assert any(e.startswith("/workers/w0/") for e in rec.entity_rows)
    assert any(e.startswith("/workers/w1/") for e in rec.entity_rows)
    assert _no_workers_left("t-equal")


def test_killed_worker_is_lost_and_the_ego_reselects(tmp_path):
    kill_at = 5
    killed: list[int] = []

    def observer(k, procs, endpoint, run):
        if k == kill_at:
            procs[1].send_signal(signal.SIGKILL)  # w1: helpers 2, 4, 6, 8, 10
            procs[1].wait(timeout=10)
            killed.append(k)

    out = run_distributed(
        _scene(),
        record_path=tmp_path / "k.rrd",
        workers=2,
        run_id="t-kill",
        observer=observer,
        # only the kill may silence agents here: a worker missing the default 10 s step deadline
        # on a loaded CI machine would leave the ego's step-3 decision unsent (the suspected
        # cause of one CI failure: no selection before the kill)
        step_deadline_s=120.0,
    )
    s = out.result.summary
    assert killed == [kill_at]
    assert not out.diagnostics.get("late_steps", {}).get("w0"), out.diagnostics["late_steps"]
    victims = out.diagnostics["workers"]["w1"]
    assert set(s["lost_agents"]) == set(victims)
    assert all(kill_at <= k <= kill_at + 2 for k in s["lost_agents"].values())
    # the next decision (step 13, within one CP interval of the kill) excludes them
    later = [d for d in s["selections"] if d["step"] > kill_at]
    assert later and later[0]["step"] <= kill_at + 10
    assert not set(later[0]["volunteers"]) & set(victims)
    assert not set(later[0]["selected"]) & set(victims)
    assert s["steps"] == SHORT["episode.steps"]
    # the merged recording is valid and holds the lost helpers' steps up to the kill
    ok, why = verify_rrd(tmp_path / "k.rrd")
    assert ok, why
    rec = read_recording(tmp_path / "k.rrd")
    first = next(d for d in s["selections"] if d["step"] < kill_at)
    shared_before = [h for h in first["selected"] if h in victims]
    for h in shared_before:
        steps = set(rec.image_steps.get(h, ()))
        assert set(range(first["step"] + 1, kill_at)) <= steps, (h, sorted(steps))
    assert _no_workers_left("t-kill")


def test_a_worker_that_never_starts_is_a_clear_error():
    with pytest.raises(UserError, match="no worker started within 2 s"):
        run_distributed(_scene(), record_path=None, workers=0, run_id="t-none", start_timeout_s=2)


def test_malformed_bytes_are_counted_and_ignored(in_process_summary):
    sent: list[int] = []

    def observer(k, procs, endpoint, run):
        if k != 2:
            return
        conf = keys.zenoh_config(listen=[], connect=[endpoint])
        with zenoh.open(conf) as s:
            for key in (keys.act_key(run, "w0"), keys.obs_key(run, "w0"), keys.ctl_key(run) + "x"):
                s.put(key, b"\x93\x00garbage" * 10)
            s.put(keys.act_key(run, "w0"), b"\xde\xad\xbe\xef")
            list(s.get(keys.scene_key(run), payload=b"not json", timeout=2.0))
            sent.append(k)

    out = run_distributed(_scene(), record_path=None, workers=2, run_id="t-junk", observer=observer)
    assert sent == [2]
    assert out.diagnostics["malformed_messages"] >= 3
    assert json.dumps(out.result.summary, sort_keys=True) == json.dumps(
        in_process_summary, sort_keys=True
    )
    assert _no_workers_left("t-junk")


def test_cli_distributed_run_and_bad_worker_count(tmp_path):
    summary = tmp_path / "s.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mavsim",
            "run",
            "--distributed",
            "--workers",
            "1",
            "--steps",
            "4",
            "--no-record",
            "--summary",
            str(summary),
            "--quiet",
            "--run-id",
            "t-cli",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(summary.read_text())["steps"] == 4
    assert summary.with_suffix(".distributed.json").is_file()
    bad = subprocess.run(
        [sys.executable, "-m", "mavsim", "run", "--distributed", "--run-id", "bad id!"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr and "--run-id" in bad.stderr


def test_env_radio_on_a_zenoh_bus_gives_the_in_process_summary(in_process_summary):
    on_zenoh = Episode(_scene(**{"episode.transport": "zenoh"})).run().summary
    assert json.dumps(on_zenoh, sort_keys=True) == json.dumps(in_process_summary, sort_keys=True)


def test_workers_started_by_hand_serve_the_run(in_process_summary):
    import threading

    from mavsim.app.distributed.coordinator import free_loopback_port

    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out: dict = {}

    def env_side():
        try:
            out["r"] = run_distributed(
                _scene(), record_path=None, workers=0, listen=endpoint, run_id="t-hand"
            )
        except Exception as exc:  # surfaced by the assertion below
            out["error"] = exc

    thread = threading.Thread(target=env_side)
    thread.start()
    agents = ["ego", *(f"vehicle_{k}" for k in range(1, 11))]
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mavsim",
                "agent",
                "--run",
                "t-hand",
                "--connect",
                endpoint,
                "--agents",
                ",".join(part),
                "--worker-id",
                f"hand{i}",
                "--quiet",
            ],
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        for i, part in enumerate((agents[:6], agents[6:]))
    ]
    thread.join(timeout=240)
    for p in procs:
        p.wait(timeout=30)
    assert "error" not in out, out.get("error")
    assert [p.returncode for p in procs] == [0, 0]
    r = out["r"]
    assert set(r.diagnostics["workers"]) == {"hand0", "hand1"}
    assert json.dumps(r.result.summary, sort_keys=True) == json.dumps(
        in_process_summary, sort_keys=True
    )
