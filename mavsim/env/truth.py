"""Ground truth in the ego's region of interest, and the team reward scored against it."""

from __future__ import annotations

from typing import Any

import numpy as np

from mavsim.env.roi import in_roi
from mavsim.metrics import match_bev
from mavsim.sensors.renderer import Frame
from mavsim.world import World
from mavsim.world.world import CameraPose


def roi_truth(
    world: World, t_s: float, ego_frame: Frame, roi_ahead_m: tuple[float, float]
) -> dict[str, np.ndarray]:
    """Pedestrians in the ego's region of interest at ``t_s`` (``in_roi``: ahead of its camera,
    at a distance within ``roi_ahead_m``), whether or not anyone sees them: ``index``,
    ``feet_xy_m`` (p, 2), ``height_m``, ``range_m`` (from the ego's camera), and in the ego's
    image (``ego_frame``) ``image_box_xyxy_px`` (NaN rows when outside it)."""
    pose = world.camera_pose(0, t_s)
    s, lat = world.pedestrians.at(t_s)
    x, y, _ = world.road.to_world(s, lat)
    all_feet = np.stack([x, y], axis=1)
    idx = np.flatnonzero(in_roi(all_feet, pose, roi_ahead_m))
    feet = all_feet[idx]
    boxes = np.full((idx.size, 4), np.nan)
    truth = ego_frame.pedestrians
    where = {int(p): i for i, p in enumerate(truth.index)}
    for j, p in enumerate(idx):
        i = where.get(int(p))
        if i is not None:
            boxes[j] = truth.box_xyxy_px[i]
    rng = np.hypot(feet[:, 0] - pose.x_m, feet[:, 1] - pose.y_m)
    return {
        "index": idx,
        "feet_xy_m": feet,
        "height_m": world.pedestrians.height_m[idx],
        "range_m": rng,
        "image_box_xyxy_px": boxes,
    }


def team_reward(
    truth: dict[str, np.ndarray], ego_action: dict[str, Any] | None, ego_pose: CameraPose
) -> float:
    """F1 of the ego's fused detections (its action's ``fused`` rows) against the region's
    ``truth`` in bird's-eye view; 1.0 when both are empty."""
    if ego_action is None:
        fused = np.zeros((0, 5))
    else:
        n = int(ego_action.get("n_fused", 0))
        fused = np.asarray(ego_action.get("fused", np.zeros((0, 5))), np.float64)[:n]
    match = match_bev(
        fused[:, :2], fused[:, 4], truth["feet_xy_m"], origin_xy_m=(ego_pose.x_m, ego_pose.y_m)
    )
    tp = int(np.sum(match.tp))
    n_pred, n_gt = fused.shape[0], truth["index"].size
    if n_pred + n_gt == 0:
        return 1.0
    return 2.0 * tp / (n_pred + n_gt)
