"""Synthetic step records and the recorder's per-step cost (``python -m mavsim.recorder.bench``).

The records look like an episode's (smooth noisy images, a few boxes per camera, a message per
helper, a handful of metrics) without running the world, the renderer or the detector.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from mavsim.recorder.recorder import Recorder
from mavsim.recorder.records import CameraRecord, MessageRecord, StepRecord
from mavsim.world.world import CameraPose

DT_S = 0.1
METRIC_NAMES = (
    "ego_only/recall",
    "ego_only/precision",
    "cooperative/recall",
    "cooperative/f1",
    "pdr",
    "throughput_bps",
    "energy_j",
)


def agent_names(n_agents: int) -> list[str]:
    """``["ego", "vehicle_1", ..., "vehicle_{n-1}"]``."""
    return ["ego"] + [f"vehicle_{i}" for i in range(1, n_agents)]


def synthetic_image(rng: np.random.Generator, width_px: int, height_px: int) -> np.ndarray:
    """A (H, W, 3) uint8 RGB gradient with sensor-like noise (JPEG sizes like a render's)."""
    img = np.empty((height_px, width_px, 3), dtype=np.float32)
    img[..., 0] = np.linspace(60, 200, width_px, dtype=np.float32)[None, :]
    img[..., 1] = np.linspace(80, 180, height_px, dtype=np.float32)[:, None]
    img[..., 2] = 150
    img += rng.normal(0.0, 6.0, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def _boxes(rng: np.random.Generator, k: int, width_px: int, height_px: int) -> np.ndarray:
    mins = rng.uniform(0, [0.7 * width_px, 0.7 * height_px], (k, 2))
    sizes = rng.uniform(2, [0.3 * width_px, 0.3 * height_px], (k, 2))
    return np.hstack([mins, mins + sizes])


def synthetic_step(
    step: int,
    agents: list[str],
    rng: np.random.Generator,
    *,
    width_px: int = 320,
    height_px: int = 192,
    cameras: list[str] | None = None,
    images: dict[str, np.ndarray] | None = None,
    n_vehicles: int = 40,
    n_pedestrians: int = 20,
) -> StepRecord:
    """One plausible step: agents are vehicles 0..len(agents)-1, the first is the ego.

    Args:
        step: Step index (``t_s = step * 0.1``).
        agents: Agent names; ``agents[0]`` is the ego, the next (up to 4) are helpers.
        rng: Random source.
        width_px: Image width.
        height_px: Image height.
        cameras: Agents whose camera is in the record (default: all).
        images: Agent -> image to reuse (default: a fresh synthetic image each).
        n_vehicles: Vehicles in the world (at least ``len(agents)``).
        n_pedestrians: Pedestrians in the world.

    Returns:
        The record; its metrics are ``step``-dependent so that last and mean differ.
    """
    n = max(n_vehicles, len(agents))
    helpers = agents[1:5]
    roles = tuple(
        "ego"
        if i == 0
        else "helper"
        if i <= len(helpers)
        else "volunteer"
        if i < len(agents)
        else "other"
        for i in range(n)
    )
    cams = []
    for agent in cameras if cameras is not None else agents:
        image = images[agent] if images else synthetic_image(rng, width_px, height_px)
        k, g = int(rng.integers(0, 5)), int(rng.integers(1, 6))
        cams.append(
            CameraRecord(
                agent=agent,
                image=image,
                pose=CameraPose(
                    x_m=10.0 * agents.index(agent) + step, y_m=0.0, z_m=1.5,
                    yaw_rad=0.0, pitch_rad=0.05, s_m=10.0 * agents.index(agent) + step, l_m=0.0,
                ),
                detections_xyxy_px=_boxes(rng, k, width_px, height_px),
                detection_scores=rng.uniform(0.3, 1.0, k),
                truth_xyxy_px=_boxes(rng, g, width_px, height_px),
                truth_ids=np.arange(g),
            )
        )  # fmt: skip
    centers = np.column_stack(
        [rng.uniform(0, 500, n), rng.choice([-1.75, 1.75], n), np.full(n, 0.75)]
    )
    messages = tuple(
        MessageRecord(
            sender=h, receiver=agents[0], kind="Detections", seq=step, packets=3,
            delivered=(step + i) % 4 != 0, cause=None if (step + i) % 4 else "collision",
        )
        for i, h in enumerate(helpers)
    )  # fmt: skip
    f = int(rng.integers(0, 6))
    return StepRecord(
        step=step,
        t_s=step * DT_S,
        vehicle_centers_m=centers,
        vehicle_sizes_m=np.tile([4.5, 1.8, 1.5], (n, 1)),
        vehicle_yaw_rad=np.zeros(n),
        vehicle_roles=roles,
        vehicle_agents=dict(enumerate(agents)),
        pedestrian_feet_m=np.column_stack(
            [
                rng.uniform(0, 500, n_pedestrians),
                np.full(n_pedestrians, 6.0),
                np.zeros(n_pedestrians),
            ]
        ),
        pedestrian_heights_m=rng.uniform(1.5, 1.9, n_pedestrians),
        cameras=tuple(cams),
        fused_bev_xy_m=rng.uniform(0, 100, (f, 2)),
        fused_scores=rng.uniform(0.3, 1.0, f),
        fused_ego_image_xyxy_px=_boxes(rng, f, width_px, height_px),
        links={h: 1.0 - 0.25 * ((step + i) % 4 == 0) for i, h in enumerate(helpers)},
        messages=messages,
        selection=(
            {
                "solver": "exact",
                "objective": 1.25,
                "selected": helpers,
                "scores": {a: 0.1 * i for i, a in enumerate(agents[1:])},
                "volunteers": agents[1:],
            }
            if step % 10 == 0
            else None
        ),
        grants={h: (23.0 - i, 10 + i) for i, h in enumerate(helpers)} if step % 10 == 0 else None,
        metrics={name: float(j + 0.01 * step) for j, name in enumerate(METRIC_NAMES)},
    )


def bench_recorder(
    *,
    steps: int = 200,
    n_agents: int = 11,
    width_px: int = 320,
    height_px: int = 192,
    warmup_steps: int = 20,
    path: Path | None = None,
) -> dict[str, Any]:
    """Time ``Recorder.log_step`` (JPEG encoding included) on synthetic records.

    Args:
        steps: Timed steps.
        n_agents: Cameras per step.
        width_px: Image width.
        height_px: Image height.
        warmup_steps: Untimed steps first.
        path: Where to write the ``.rrd`` (default: a temporary file, removed).

    Returns:
        Per-step wall time and caller-thread CPU time in ms, JPEG time per image, file size.
    """
    import cv2

    rng = np.random.default_rng(0)
    agents = agent_names(n_agents)
    images = {a: synthetic_image(rng, width_px, height_px) for a in agents}
    records = [
        synthetic_step(s, agents, rng, width_px=width_px, height_px=height_px, images=images)
        for s in range(warmup_steps + steps)
    ]
    with tempfile.TemporaryDirectory() as tmp:
        out = path if path is not None else Path(tmp) / "bench.rrd"
        t0 = time.perf_counter()
        for _ in range(5):
            for img in images.values():
                cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        jpeg_ms = (time.perf_counter() - t0) / (5 * len(images)) * 1e3
        rec = Recorder(out, recording_id="bench")
        rec.log_static(
            road_polylines_m=[np.array([[0.0, -3.5], [500.0, -3.5]])],
            camera_width_px=width_px,
            camera_height_px=height_px,
            focal_px=300.0,
            agents=agents,
            scene_name="bench",
            seed=0,
            meta={},
        )
        for r in records[:warmup_steps]:
            rec.log_step(r)
        wall0, cpu0 = time.perf_counter(), time.thread_time()
        for r in records[warmup_steps:]:
            rec.log_step(r)
        wall1, cpu1 = time.perf_counter(), time.thread_time()
        rec.close()
        close_s = time.perf_counter() - wall1
        size = os.path.getsize(out)
    return {
        "steps": steps,
        "cameras": n_agents,
        "width_px": width_px,
        "height_px": height_px,
        "step_wall_ms": (wall1 - wall0) / steps * 1e3,
        "step_thread_cpu_ms": (cpu1 - cpu0) / steps * 1e3,
        "jpeg_ms_per_image": jpeg_ms,
        "close_s": close_s,
        "file_bytes": size,
    }


def main() -> None:
    """``python -m mavsim.recorder.bench [--steps N] [--agents N]``: print one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--agents", type=int, default=11)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=192)
    args = parser.parse_args()
    result = bench_recorder(
        steps=args.steps, n_agents=args.agents, width_px=args.width, height_px=args.height
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
