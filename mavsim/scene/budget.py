"""The world-size budget: what one scene may ask of the machine, estimated before anything runs.

A scene that passes every field's range can still ask for a world no machine holds (vehicles
over a 2e9 m interval, 2000 pedestrians per km over a long road, 65 cameras of 4096 x 4096 px).
Validation estimates the expected sizes from the scene alone and refuses a scene above these
budgets with one line naming the estimate, the budget and the fields behind it.
"""

from __future__ import annotations

from typing import Any

MAX_VEHICLES = 5_000
"""Expected vehicles of the traffic PPP (density x lanes x interval length)."""
MAX_PEDESTRIANS = 5_000
"""Pedestrians (count, or density x interval length), incidents' people included."""
MAX_DISTRACTORS = 20_000
"""Poles, signs and trees (density x road length)."""
MAX_PIXELS_PER_STEP = 1 << 24
"""Camera pixels rendered per step: width x height x (volunteers + 1), about 16.8 M."""


def world_size(scene: Any) -> dict[str, float]:
    """Expected vehicles, pedestrians, distractors and pixels per step of ``scene``."""
    a, b = scene.traffic.interval_m
    vehicles = scene.traffic.density_per_km_per_lane * scene.road.lanes * (b - a) / 1000.0
    ped = scene.pedestrians
    if ped.count is not None:
        pedestrians = float(ped.count)
    else:
        lo, hi = ped.interval_m
        pedestrians = float(ped.density_per_km or 0.0) * (hi - lo) / 1000.0
    pedestrians += sum(inc.pedestrians for inc in scene.incidents)
    distractors = scene.distractors.density_per_km * scene.road.length_m / 1000.0
    pixels = scene.camera.width_px * scene.camera.height_px * (scene.cp.volunteers + 1)
    return {
        "vehicles": vehicles,
        "pedestrians": pedestrians,
        "distractors": distractors,
        "pixels_per_step": float(pixels),
    }


_BUDGETS = (
    ("vehicles", MAX_VEHICLES, "traffic.density_per_km_per_lane x road.lanes x traffic.interval_m"),
    ("pedestrians", MAX_PEDESTRIANS, "pedestrians.count or density_per_km x interval_m"),
    ("distractors", MAX_DISTRACTORS, "distractors.density_per_km x road.length_m"),
    (
        "pixels_per_step",
        MAX_PIXELS_PER_STEP,
        "camera.width_px x camera.height_px x (cp.volunteers + 1)",
    ),
)


def check_world_size(scene: Any) -> None:
    """Raise ValueError (one line) when an estimate is over its budget."""
    size = world_size(scene)
    for key, budget, fields in _BUDGETS:
        if size[key] > budget:
            raise ValueError(
                f"the world is too large: about {size[key]:.3g} {key.replace('_', ' ')} "
                f"({fields}), the budget is {budget} (docs/SECURITY.md)"
            )
