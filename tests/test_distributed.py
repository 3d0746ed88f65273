"""Distributed runs: real worker processes, real zenoh on loopback, real recordings."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

import msgpack
import pytest
import zenoh

from mavsim.app.distributed import keys
from mavsim.app.distributed.run import check_listen, run_distributed, write_secret_file
from mavsim.app.distributed.wire import WireError, decode_observations, encode_reply
from mavsim.app.episode import Episode
from mavsim.errors import RunFailed, UserError
from mavsim.recorder import read_recording, verify_rrd
from mavsim.scene import load_scene
from transport.seal import SECRET_ENV, Sealer, new_secret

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


def test_rogue_peer_can_neither_forge_end_kill_nor_read(in_process_summary):
    """Issue 29 finding 1, performed: a local peer that knows the run id and the port (from
    ps and ss) forges replies for the ego's worker (on its own key and on the real one), ends
    the run, sends the workers bundles that used to kill them, asks for the scene and listens
    to every frame. The run goes on to the in-process summary; the peer read nothing."""
    secret = new_secret()
    sent: list[int] = []
    heard: list[tuple[str, bytes]] = []
    answers: list[object] = []
    argv: list[str] = []
    mine: set[bytes] = set()

    rogue: dict = {}

    def observer(k, procs, endpoint, run):
        if k == 0:
            argv.extend(" ".join(map(str, p.args)) for p in procs)
        if k == 5:  # the peer listened to steps 3-5
            rogue.pop("sub").undeclare()
            rogue.pop("session").close()
        if k != 2:
            return
        conf = keys.zenoh_config(listen=[], connect=[endpoint])
        s = rogue["session"] = zenoh.open(conf)
        rogue["sub"] = s.declare_subscriber(
            f"mavsim/{run}/**", lambda m: heard.append((str(m.key_expr), m.payload.to_bytes()))
        )
        forged = encode_reply(k + 1, "w0", {}, {}, None, 0.0, 0)
        mine.add(forged)
        wrong = Sealer(new_secret())
        for key in (keys.act_key(run, "rogue"), keys.act_key(run, "w0")):
            s.put(key, forged)  # unsealed
            bad = wrong.seal(key, forged)  # sealed with another secret
            mine.add(bad)
            s.put(key, bad)
        s.put(keys.ctl_key(run), b"end")
        bad_end = wrong.seal(keys.ctl_key(run), b"end")
        mine.add(bad_end)
        s.put(keys.ctl_key(run), bad_end)
        # bundles that killed workers: an inbox of None, a shape whose np.prod wraps to 0
        none_inbox = msgpack.packb(
            {
                "v": 1,
                "kind": "obs",
                "step": k + 1,
                "agents": {"ego": {"obs": {}, "inbox": [None], "t_s": 0.1}},
            },
            use_bin_type=True,
        )
        wrap = msgpack.packb(
            {
                "v": 1,
                "kind": "obs",
                "step": k + 1,
                "agents": {
                    "vehicle_2": {
                        "obs": {"state": {"d": "f4", "s": [2**20] * 4, "b": b""}},
                        "inbox": [],
                        "t_s": 0.1,
                    }
                },
            },
            use_bin_type=True,
        )
        mine.update((none_inbox, wrap, b"end", b"\x93\x00garbage" * 10))
        s.put(keys.obs_key(run, "w0"), none_inbox)
        s.put(keys.obs_key(run, "w1"), wrap)
        s.put(keys.obs_key(run, "w1"), b"\x93\x00garbage" * 10)
        for reply in s.get(keys.scene_key(run, "w0"), payload=b"{}", timeout=2.0):
            answers.append(reply)
        sent.append(k)

    out = run_distributed(
        _scene(), record_path=None, workers=2, run_id="t-rogue", observer=observer, secret=secret
    )
    assert sent == [2]
    assert out.diagnostics["malformed_messages"] >= 5
    assert out.diagnostics["dead_workers"] == {}
    assert json.dumps(out.result.summary, sort_keys=True) == json.dumps(
        in_process_summary, sort_keys=True
    )
    assert answers == []  # no scene for a peer without the secret
    assert argv and not any(secret.hex() in a for a in argv)  # never on a command line
    heard = [(key, p) for key, p in heard if p not in mine]
    assert [key for key, _ in heard if "/obs/" in key], "the peer heard no bundle at all"
    for _key, payload in heard:
        with pytest.raises(WireError):
            decode_observations(payload, {})
        assert payload.startswith(b"MVS1")  # sealed: ciphertext, no msgpack map in clear
    assert _no_workers_left("t-rogue")


def test_listen_beyond_loopback_needs_tls_or_insecure():
    with pytest.raises(UserError, match="--insecure"):
        run_distributed(_scene(), record_path=None, workers=1, listen="tcp/0.0.0.0:7447")
    with pytest.raises(UserError, match="tls"):
        run_distributed(_scene(), record_path=None, workers=1, listen="tcp/10.1.2.3:7447")
    check_listen("tcp/127.0.0.1:7447", None, False)
    check_listen("tcp/[::1]:7447", None, False)
    check_listen("tcp/0.0.0.0:7447", None, True)
    check_listen("tls/0.0.0.0:7447", "examples/zenoh-tls-env.json5", False)


def test_a_stopped_worker_under_cpu_hogs_still_gives_the_in_process_summary(in_process_summary):
    """Issue 29 finding 2: with the cores busy (three busy-loop processes) and a worker
    stopped (SIGSTOP) for 3 s, well past the 1 s step deadline of this run (10 s by default),
    lockstep waits for it: the summary is the in-process one byte for byte."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    stopped: list[int] = []

    def observer(k, procs, endpoint, run):
        if k == 4:
            pid = procs[1].pid
            os.kill(pid, signal.SIGSTOP)
            threading.Timer(3.0, os.kill, (pid, signal.SIGCONT)).start()
            stopped.append(k)

    try:
        out = run_distributed(
            _scene(),
            record_path=None,
            workers=2,
            run_id="t-slow",
            observer=observer,
            step_deadline_s=1.0,
        )
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
    assert stopped == [4]
    assert 5 in out.diagnostics["late_steps"].get("w1", []), out.diagnostics["late_steps"]
    assert out.diagnostics["dead_workers"] == {}
    assert json.dumps(out.result.summary, indent=2) == json.dumps(in_process_summary, indent=2)


def test_a_stall_past_the_limit_fails_loudly():
    stopped: list[int] = []

    def observer(k, procs, endpoint, run):
        if k == 1 and not stopped:
            os.kill(procs[0].pid, signal.SIGSTOP)
            threading.Timer(6.0, os.kill, (procs[0].pid, signal.SIGCONT)).start()
            stopped.append(k)

    with pytest.raises(RunFailed, match="stall limit of 2 s"):
        run_distributed(
            _scene(**{"episode.steps": 4}),
            record_path=None,
            workers=1,
            run_id="t-stall",
            observer=observer,
            step_deadline_s=0.5,
            stall_limit_s=2.0,
        )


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
    from mavsim.app.distributed.coordinator import free_loopback_port

    secret = new_secret()
    secret_file = write_secret_file(secret)
    assert (secret_file.stat().st_mode & 0o777) == 0o600

    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out: dict = {}

    def env_side():
        try:
            out["r"] = run_distributed(
                _scene(),
                record_path=None,
                workers=0,
                listen=endpoint,
                run_id="t-hand",
                secret=secret,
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
                # one worker reads the secret file, the other its environment
                *(["--secret-file", str(secret_file)] if i == 0 else []),
            ],
            env={**os.environ, "OMP_NUM_THREADS": "1"}
            | ({SECRET_ENV: secret.hex()} if i == 1 else {}),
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
