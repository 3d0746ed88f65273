"""``mavsim run --distributed``: the episode with its agents in worker processes."""

from __future__ import annotations

import ipaddress
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mavsim.app.distributed import keys
from mavsim.app.distributed.coordinator import (
    DistributedAgents,
    assign,
    free_loopback_port,
    spawn_workers,
    stop_workers,
)
from mavsim.app.outputs import default_stem
from mavsim.errors import UserError
from mavsim.scene.schema import Scene
from transport.seal import Sealer, new_secret


@dataclass
class DistributedResult:
    """The episode result, the machinery's diagnostics and what became of the recording."""

    result: Any
    diagnostics: dict[str, Any]


def _connect_for(endpoint: str) -> str:
    """Where local workers connect for a listen endpoint (0.0.0.0 -> loopback)."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def _is_loopback(host: str) -> bool:
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def check_listen(endpoint: str, zenoh_config: str | None, insecure: bool) -> None:
    """Refuse to listen beyond this machine without TLS (and a zenoh config that sets up
    its certificates and authentication) unless the user says ``--insecure``."""
    proto, _, rest = endpoint.partition("/")
    host = rest.rpartition(":")[0]
    if _is_loopback(host) or insecure:
        return
    if proto in ("tls", "quic") and zenoh_config is not None:
        return
    raise UserError(
        f"--listen {endpoint}: listening beyond this machine needs tls/ or quic/ with a "
        "--zenoh-config holding the certificates and authentication (docs/SECURITY.md); "
        "pass --insecure to listen in the clear anyway"
    )


def write_secret_file(secret: bytes) -> Path:
    """The secret in a fresh 0700 folder as a 0600 file, for workers started by hand."""
    folder = Path(tempfile.mkdtemp(prefix="mavsim-run-"))
    path = folder / "secret"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(secret.hex() + "\n")
    return path


def run_distributed(
    scene: Scene,
    *,
    record_path: Path | None,
    workers: int = 2,
    listen: str | None = None,
    zenoh_config: str | None = None,
    run_id: str | None = None,
    progress: Any = None,
    step_deadline_s: float = 10.0,
    stall_limit_s: float = 600.0,
    start_timeout_s: float = 60.0,
    observer: Any = None,
    insecure: bool = False,
    should_stop: Any = None,
    secret: bytes | None = None,
) -> DistributedResult:
    """Run ``scene`` with its agents in ``workers`` spawned processes (0: wait for workers
    started by hand with ``mavsim agent --secret-file``); every process records under one
    recording id and the parts are merged into ``record_path``. A fresh secret (or
    ``secret``) seals every message of the run. Lockstep: every step waits for every live
    worker, up to ``stall_limit_s`` (then ``RunFailed``); ``step_deadline_s`` only marks late
    steps. ``observer(k, procs, endpoint, run)`` is called after each step (tests kill
    workers or inject bytes there)."""
    import zenoh

    from mavsim.app.episode import Episode
    from mavsim.recorder import Recorder, merge_recordings, verify_rrd

    if workers < 0 or workers > 64:
        raise UserError(f"--workers: {workers}; allowed 0 (started by hand) .. 64")
    if stall_limit_s <= 0 or step_deadline_s <= 0:
        raise UserError("the stall limit and the step deadline must be positive seconds")
    run = keys.check_name(run_id or f"{default_stem(scene)}-{os.getpid()}", "--run-id")
    endpoint = listen or f"tcp/127.0.0.1:{free_loopback_port()}"
    check_listen(endpoint, zenoh_config, insecure)
    secret = secret or new_secret()
    all_agents = ["ego", *(f"vehicle_{k + 1}" for k in range(scene.cp.volunteers))]
    n = min(workers, len(all_agents))
    assignment = (
        {f"w{i}": agents for i, agents in enumerate(assign(all_agents, n))} if n > 0 else None
    )
    parts = None
    if record_path is not None:
        parts = record_path.parent / f".{record_path.stem}.parts"
        shutil.rmtree(parts, ignore_errors=True)
        parts.mkdir(parents=True)
    # with a config file (a router, TLS) its endpoints stand unless --listen is given
    own = zenoh_config is None
    conf = keys.zenoh_config(
        listen=[endpoint] if (listen or own) else None,
        connect=[] if own else None,
        config_file=zenoh_config,
    )
    procs = []
    task = (
        progress.add_task("episode (distributed)", total=scene.episode.steps) if progress else None
    )
    with zenoh.open(conf) as session:
        host = DistributedAgents(
            scene,
            run,
            session,
            assignment,
            sealer=Sealer(secret),
            step_deadline_s=step_deadline_s,
            stall_limit_s=stall_limit_s,
            start_timeout_s=start_timeout_s,
        )
        recorder = None
        try:
            if assignment is not None:
                procs = spawn_workers(run, _connect_for(endpoint), assignment, parts, secret)
            else:
                secret_path = write_secret_file(secret)
                if progress is not None:
                    progress.console.print(
                        f"waiting for workers: mavsim agent --run {run} --connect "
                        f"{_connect_for(endpoint)} --secret-file {secret_path} --agents AGENT,..."
                        " (copy the secret file privately to other machines)"
                    )
            host.start(procs)
            if parts is not None:
                recorder = Recorder(parts / "env.rrd", recording_id=run)
            episode = Episode(scene, recorder=recorder, host=host, lazy_frames=True)

            def on_step(k: int) -> None:
                if progress is not None:
                    progress.advance(task)
                if observer is not None:
                    observer(k, procs, endpoint, run)

            result = episode.run(on_step, should_stop=should_stop)
        finally:
            host.close()
            if recorder is not None:
                recorder.close()
            stop_workers(procs)
    diagnostics = host.diag.to_json()
    diagnostics["run_id"] = run
    diagnostics["endpoint"] = endpoint
    if record_path is not None and parts is not None:
        files = sorted(parts.glob("*.rrd"))
        good = [f for f in files if verify_rrd(f)[0]]
        diagnostics["recording_parts"] = [f.name for f in files]
        diagnostics["recording_parts_skipped"] = [f.name for f in files if f not in good]
        merge_recordings(good, record_path)
        shutil.rmtree(parts, ignore_errors=True)
        result.recording = record_path
    return DistributedResult(result, diagnostics)
