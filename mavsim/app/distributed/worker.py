"""An agent worker: hosts some agents' behaviours and their detector, talks to the env over
zenoh only (``mavsim agent``).

It fetches the scene from the env's queryable (announcing which agents it hosts), declares a
liveliness token, then answers every observation bundle with its agents' actions and
detections. It leaves when the env says so, or when the env's liveliness token disappears.
Every payload is sealed with the run's secret (from ``MAVSIM_RUN_SECRET`` or a 0600 file):
what does not open is counted and ignored, so only the env can end the run.
"""

from __future__ import annotations

import json
import queue
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mavsim.app.distributed import keys
from mavsim.app.distributed.wire import WireError, decode_observations, encode_reply
from mavsim.errors import UserError
from transport.seal import SECRET_ENV, Sealer, SealError, parse_secret

MAX_SCENE_BYTES = 1 << 20
END = b"end"


@dataclass
class WorkerStats:
    steps: int = 0
    malformed: int = 0
    bad_inbox_messages: int = 0


def read_secret(secret_file: Path | None) -> bytes:
    """The run's secret: from ``secret_file`` (owned by this user, mode 0600 or stricter) or
    the ``MAVSIM_RUN_SECRET`` environment variable; a one-line UserError otherwise."""
    import os
    import stat

    if secret_file is not None:
        try:
            st = secret_file.stat()
            text = secret_file.read_text(encoding="ascii")
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"--secret-file: cannot read {secret_file} ({exc})") from None
        if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO) or st.st_uid != os.getuid():
            raise UserError(
                f"--secret-file: {secret_file} must be yours with mode 0600 "
                f"(it is {stat.filemode(st.st_mode)})"
            )
    else:
        text = os.environ.get(SECRET_ENV, "")
        if not text:
            raise UserError(
                f"no run secret: give --secret-file (the file the env printed) or set {SECRET_ENV}"
            )
    try:
        return parse_secret(text)
    except SealError as exc:
        raise UserError(f"run secret: {exc}") from None


def fetch_scene(
    session: Any,
    run: str,
    worker: str,
    agents: list[str] | None,
    timeout_s: float,
    sealer: Sealer,
):
    """Ask the env for the scene (and our agents when not given); retries until ``timeout_s``."""
    from mavsim.scene.loader import parse_scene

    key = keys.scene_key(run, worker)
    ask = sealer.seal(key, json.dumps({"agents": agents}).encode())
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(key, payload=ask, timeout=2.0):
            if reply.ok is None:
                continue
            try:
                raw = sealer.open(
                    keys.answer_aad(key), reply.ok.payload.to_bytes(), MAX_SCENE_BYTES
                )
                obj = json.loads(raw)
            except SealError:
                continue  # not the env (it does not know the secret): keep asking
            except ValueError:
                raise UserError(f"run {run}: the scene reply is not JSON") from None
            if not isinstance(obj, dict) or "error" in obj:
                raise UserError(f"run {run}: the env refused worker {worker}: {obj.get('error')}")
            scene = parse_scene(obj.get("scene"), f"run {run} scene")
            mine = obj.get("agents")
            if not isinstance(mine, list) or not all(isinstance(a, str) for a in mine):
                raise UserError(f"run {run}: the env sent no agent list")
            return scene, mine
        time.sleep(0.2)
    raise UserError(
        f"run {run}: no env answered on {key} within {timeout_s:.0f} s "
        "(a wrong run secret gets no answer)"
    )


def run_worker(
    *,
    run: str,
    worker: str,
    agents: list[str] | None,
    connect: list[str],
    config_file: str | None = None,
    record: Path | None = None,
    start_timeout_s: float = 60.0,
    idle_timeout_s: float = 600.0,
    threads: int = 1,
    secret: bytes,
) -> WorkerStats:
    """Serve ``agents`` of run ``run`` until the env ends it (see the module docstring)."""
    import torch
    import zenoh

    from mavsim.app.hosts import load_class, make_behaviours, think
    from mavsim.env import spaces as sp
    from mavsim.seeding import rng_for
    from mavsim.sensors import Renderer
    from mavsim.world import World

    keys.check_name(run, "--run")
    keys.check_name(worker, "--worker-id")
    torch.set_num_threads(max(1, threads))
    stats = WorkerStats()
    sealer = Sealer(secret)
    conf = keys.zenoh_config(listen=[], connect=connect, config_file=config_file)
    inbox: queue.Queue[bytes | None] = queue.Queue()
    with zenoh.open(conf) as session:
        scene, mine = fetch_scene(session, run, worker, agents, start_timeout_s, sealer)
        n = scene.cp.volunteers
        all_agents = ["ego", *(f"vehicle_{k + 1}" for k in range(n))]
        behaviours = make_behaviours(scene, mine, all_agents)
        detector = load_class(scene.episode.agents.detector, "detector")()
        cam = scene.camera
        for b in range(1, min(len(mine), 4) + 1):  # warm up before we say we are alive
            detector.detect(np.zeros((b, cam.height_px, cam.width_px, 3), np.uint8))
        obs_spaces = {a: sp.observation_space(scene, a == "ego") for a in mine}
        # every vehicle renders its own camera: the same world and renderer as the env's (the
        # scene's seed and "render" stream), so the frames are the env's, bit for bit
        world = World.from_scene(scene)
        renderer = Renderer(world, rng_for(scene.seed, "render"))
        vehicle = {a: world.agent_vehicle(a) for a in mine}
        recorder = None
        if record is not None:
            from mavsim.recorder import Recorder

            recorder = Recorder(record, recording_id=run)
        obs_key, ctl_key = keys.obs_key(run, worker), keys.ctl_key(run)

        def on_obs(sample: Any) -> None:
            try:
                inbox.put(sealer.open(obs_key, sample.payload.to_bytes()))
            except SealError:
                stats.malformed += 1

        def on_ctl(sample: Any) -> None:
            try:
                if sealer.open(ctl_key, sample.payload.to_bytes()) == END:
                    inbox.put(None)  # only the env, which holds the secret, ends the run
            except SealError:
                stats.malformed += 1

        subs = [
            session.declare_subscriber(obs_key, on_obs),
            session.declare_subscriber(ctl_key, on_ctl),
            session.liveliness().declare_subscriber(
                keys.alive_key(run, keys.ENV),
                lambda s: inbox.put(None) if s.kind == zenoh.SampleKind.DELETE else None,
            ),
        ]
        token = session.liveliness().declare_token(keys.alive_key(run, worker))
        try:
            while True:
                try:
                    data = inbox.get(timeout=idle_timeout_s)
                except queue.Empty:
                    break
                if data is None:
                    break
                try:
                    bundle = decode_observations(data, obs_spaces)
                except WireError:
                    stats.malformed += 1
                    continue
                stats.bad_inbox_messages += bundle.bad_messages
                t0 = time.perf_counter()
                for a, o in bundle.obs.items():
                    if "image" not in o:
                        o["image"] = renderer.render_vehicle(
                            vehicle[a], bundle.infos[a]["t_s"]
                        ).image
                step = think(behaviours, detector, list(bundle.obs), bundle.obs, bundle.infos)
                busy = time.perf_counter() - t0
                ego = step.ego if "ego" in mine else None
                reply = encode_reply(
                    bundle.step, worker, step.actions, step.detections, ego, busy, step.images
                )
                act_key = keys.act_key(run, worker)
                session.put(act_key, sealer.seal(act_key, reply))
                stats.steps += 1
                if recorder is not None:
                    recorder.log_worker_step(
                        bundle.step,
                        bundle.step * scene.cp.dt_s,
                        worker,
                        {
                            "busy_ms": busy * 1e3,
                            "detect_ms": step.detect_s * 1e3,
                            "images": float(step.images),
                        },
                    )
        finally:
            for s in subs:
                s.undeclare()
            token.undeclare()
            if recorder is not None:
                recorder.close()
    return stats
