"""Labelled frames rendered by mavsim for training and evaluating pedestrian detectors.

Seeds: training draws scene seeds from ``TRAIN_SEED_BASE`` upwards; evaluation uses seeds
below ``TRAIN_SEED_BASE`` (held out: never seen in training).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import yaml

from mavsim.scene import parse_scene, resolve_scene_path
from mavsim.seeding import rng_for
from mavsim.sensors import Frame, Renderer
from mavsim.world import World

TRAIN_SEED_BASE = 1_000_000
VISIBLE_MIN = 0.3  # ground truth: visible fraction >= 0.3 inside the image
TRAIN_MIN_HEIGHT_PX = 5.0  # training positives are at least this tall ...
TRAIN_MIN_TRANSMISSION = 0.04  # ... and not fogged beyond recognition (the rest are ignored)
EVAL_FOGS: dict[str, float | None] = {
    "clear": None,
    "mor_200m": 200.0,
    "mor_100m": 100.0,
    "mor_50m": 50.0,
}
TRAIN_FOGS: tuple[float | None, ...] = (None, None, 400.0, 250.0, 150.0, 100.0, 70.0, 50.0, 35.0)


@dataclass(frozen=True)
class LabelledFrame:
    """One camera frame with its pedestrian labels.

    Attributes:
        image: (H, W, 3) uint8.
        boxes: (n, 4) ground-truth boxes (visible fraction >= 0.3), px.
        distance_m: (n,) their distances.
        ignore: (m, 4) boxes of partly visible pedestrians (neither positives nor negatives).
        fog_mor_m: the frame's fog optical range (None: clear).
        blur_px: the camera's motion-blur length (px), metadata the camera knows (speed x
            exposure), not a label.
    """

    image: np.ndarray
    boxes: np.ndarray
    distance_m: np.ndarray
    ignore: np.ndarray
    fog_mor_m: float | None
    blur_px: float = 0.0


@lru_cache(maxsize=1)
def _base_scene() -> dict[str, Any]:
    path = resolve_scene_path("foggy_highway")
    base = yaml.safe_load(path.read_text())
    # the detector's data keeps the default scene as it was trained and evaluated on: issue 27
    # changed the default episode's traffic (speeds, trucks) and added a stopped-vehicle
    # incident; its frames (and the model card's numbers) must not move with that
    base["traffic"]["speed"] = {"mean_mps": 27.0, "std_mps": 3.0, "min_mps": 20.0, "max_mps": 33.0}
    base["traffic"]["types"]["car"]["share"] = 0.65
    base["traffic"]["types"]["truck"]["share"] = 0.15
    base["incidents"] = []
    base["pedestrians"]["count"] = 12
    base["pedestrians"]["interval_m"] = [15.0, 250.0]
    return base


def scene_overrides(rng: np.random.Generator, fog_mor_m: float | None) -> dict[str, Any]:
    """A varied scene around the default: road shape, traffic, people, distractors, light, blur."""
    kind = str(rng.choice(["straight", "straight", "curved", "winding"]))
    return {
        "road.kind": kind,
        "road.lanes": int(rng.integers(2, 5)),
        "road.curve_radius_m": float(rng.uniform(150.0, 600.0)),
        "road.curve_start_m": float(rng.uniform(150.0, 400.0)),
        "traffic.density_per_km_per_lane": float(rng.uniform(4.0, 30.0)),
        "pedestrians.count": int(rng.integers(12, 40)),
        "pedestrians.interval_m": [3.0, float(rng.uniform(60.0, 200.0))],
        "distractors.density_per_km": float(rng.uniform(20.0, 160.0)),
        "weather.fog_mor_m": fog_mor_m,
        "weather.airlight": float(rng.uniform(0.65, 0.9)),
        "weather.daylight": float(rng.uniform(0.6, 1.2)),
        "camera.exposure_s": float(rng.choice([0.0, 0.002, 0.005, 0.008, 0.012])),
        "camera.noise_std_dn": float(rng.uniform(0.5, 4.0)),
        "cp.volunteers": 6,
    }


def label_frame(frame: Frame, fog_mor_m: float | None, train: bool) -> LabelledFrame:
    """Split a frame's ground truth into boxes and ignore regions (rules in the module doc)."""
    gt = frame.pedestrians
    visible = gt.visible_fraction >= VISIBLE_MIN
    positive = visible
    if train:
        positive = (
            visible
            & (gt.height_px >= TRAIN_MIN_HEIGHT_PX)
            & (gt.transmission >= TRAIN_MIN_TRANSMISSION)
        )
    ignore = (gt.visible_fraction > 0.05) & ~positive
    return LabelledFrame(
        frame.image,
        gt.box_xyxy_px[positive].astype(np.float32),
        gt.distance_m[positive],
        gt.box_xyxy_px[ignore].astype(np.float32),
        fog_mor_m,
        float(frame.blur_px),
    )


def frames_for_seed(
    seed: int, fog_mor_m: float | None, views: int, train: bool
) -> list[LabelledFrame]:
    """Render ``views`` labelled frames of one random scene (agents, times from the seed)."""
    rng = np.random.default_rng([seed, 7])
    overrides = {**scene_overrides(rng, fog_mor_m), "seed": int(seed)}
    scene = parse_scene(_base_scene(), "foggy_highway", overrides)
    world = World.from_scene(scene)
    renderer = Renderer(world, rng_for(scene.seed, "render"))
    agents = [0, *(int(v) for v in world.volunteers)]
    # distinct (time, agent) views, a few agents per time step so that snapshots are shared
    n_times = max(1, -(-views // len(agents)), views // 4)
    times = np.sort(rng.uniform(0.0, scene.cp.interval_s, n_times))
    pairs = [(t, a) for t in times for a in rng.permutation(agents)]
    picks = sorted(rng.choice(len(pairs), size=min(views, len(pairs)), replace=False))
    return [
        label_frame(renderer.render_vehicle(int(pairs[k][1]), float(pairs[k][0])), fog_mor_m, train)
        for k in picks
    ]


def training_stream(
    seed: int, views_per_scene: int = 12, fogs: tuple[float | None, ...] = TRAIN_FOGS
) -> Iterator[LabelledFrame]:
    """Endless training frames: scene k uses seed TRAIN_SEED_BASE + seed * 1_000_003 + k, its
    fog drawn uniformly from ``fogs`` (optical range in m, None: clear)."""
    rng = np.random.default_rng([seed, 11])
    k = 0
    while True:
        fog = fogs[int(rng.integers(len(fogs)))]
        yield from frames_for_seed(
            TRAIN_SEED_BASE + seed * 1_000_003 + k, fog, views_per_scene, True
        )
        k += 1


def shuffled(
    stream: Iterator[LabelledFrame], size: int, rng: np.random.Generator
) -> Iterator[LabelledFrame]:
    """Decorrelate a frame stream with a shuffle buffer of ``size`` frames (0 or 1: as is).

    ``training_stream`` yields the views of one scene (same fog, same pedestrians) back to back;
    drawn through a buffer of many scenes, a batch mixes scenes and fogs (and BatchNorm sees
    batch statistics close to the running ones). Every frame is yielded once; deterministic
    for the generator's seed.
    """
    if size <= 1:
        yield from stream
        return
    buf = [next(stream) for _ in range(size)]
    for frame in stream:
        k = int(rng.integers(size))
        yield buf[k]
        buf[k] = frame


def shuffled_training_stream(
    seed: int,
    views_per_scene: int = 12,
    fogs: tuple[float | None, ...] = TRAIN_FOGS,
    shuffle_buffer: int = 384,
) -> Iterator[LabelledFrame]:
    """The dense network's training frames: ``training_stream`` through ``shuffled`` (a buffer
    of ``shuffle_buffer`` frames, its generator from the seed)."""
    return shuffled(
        training_stream(seed, views_per_scene, fogs),
        shuffle_buffer,
        np.random.default_rng([seed, 17]),
    )


def evaluation_set(
    seeds: list[int], fog_mor_m: float | None, views: int = 10
) -> list[LabelledFrame]:
    """Held-out frames for one fog condition (seeds must be below TRAIN_SEED_BASE)."""
    bad = [s for s in seeds if not 0 <= s < TRAIN_SEED_BASE]
    if bad:
        raise ValueError(
            f"evaluation seeds must be in [0, {TRAIN_SEED_BASE}) (held out), got {bad}"
        )
    return [f for s in seeds for f in frames_for_seed(s, fog_mor_m, views, False)]
