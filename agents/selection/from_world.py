"""Build a selection instance from a ``mavsim.world.World`` (the scene's CP interval)."""

from __future__ import annotations

import math

import numpy as np

from agents.selection.problem import DEFAULT_ROI_M, SelectionError, SelectionProblem
from mavsim.scene.schema import Camera
from mavsim.world import World


def blur_constants(cam: Camera) -> dict[str, float]:
    """The camera constants of the paper's blur term f3 (SI units: s, m, m, m, px, rad)."""
    return {
        "e": cam.exposure_s,
        "r": cam.focal_length_mm * 1e-3,
        "u": cam.pixel_size_um * 1e-6,
        "z": cam.blur_object_distance_m,
        "Q": cam.blur_start_px,
        "phi": math.radians(cam.blur_angle_deg),
    }


def problem_from_world(
    world: World,
    *,
    objective: str = "normalized",
    cardinality: str = "at_most",
    M: int | None = None,
    delivery: np.ndarray | None = None,
    roi_m: float = DEFAULT_ROI_M,
) -> SelectionProblem:
    """The scene's volunteers over t = 0, dt, .., T: positions, the paper's visual ranges R,
    fog-limited effective ranges (coverage), speeds and camera constants; M = cp.select."""
    t = world.cp_times_s()
    vol = np.asarray(world.volunteers, dtype=int)
    pos = world.positions_m(t)
    cam = world.scene.camera
    m = world.scene.cp.select if M is None else M
    if m < 1:
        raise SelectionError(f"cp.select is {m}: selection needs M >= 1")
    return SelectionProblem.create(
        x=pos[:, vol].T,
        x0=pos[:, 0],
        R=world.visual_range_m(t)[:, vol].T,
        R_eff=world.effective_visual_range_m(t)[:, vol].T,
        v=world.vehicles.speed_mps[vol],
        camera=blur_constants(cam),
        M=int(m),
        cardinality=cardinality,
        objective=objective,
        delivery=delivery,
        roi_m=roi_m,
    )
