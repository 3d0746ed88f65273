"""Observation and action spaces of the cooperative-perception env (built once, cached).

Observations (every agent): ``image`` (H, W, 3) uint8, its own camera; ``state`` (8,) float32:
x_m, y_m, yaw_rad, speed_mps, lane, s_m, visual_range_m, t_s. The ego adds ``volunteers``
(N, 7): answered (0/1), age_steps, s_m, l_m, speed_mps, visual_range_m, rssi_dbm of the latest
Volunteer message from each vehicle_k. A helper adds ``status`` (5,): request_pending,
selected, grant_power_dbm, grant_rbs, grant_steps_left.

Actions: a helper's ``volunteer`` (answer a pending RequestForHelp), ``share`` (0 nothing,
1 detections, 2 frame; only with a valid grant), and the detections it shares: ``boxes``
(MAX_BOXES, 5: x1, y1, x2, y2 px, score) of which the first ``n_boxes`` count, and the same
detections on the ground as ``objects`` (MAX_BOXES, 5: foot x_m, y_m, height_m, width_m, score;
the first ``n_objects`` count), back-projected by the helper through its own (noisy) pose. The ego's
``request`` (broadcast RequestForHelp), ``decide`` (send Selection and Grants now), ``select``
(N,) 0/1, ``rbs`` (N,) and ``power_dbm`` (N,) of the grants, ``objective`` (the selection's
value, reported in the Selection message), and its fused detections ``fused``
(MAX_BOXES, 5: x_m, y_m, height_m, width_m, score) of which the first ``n_fused`` count.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from mavsim.scene.schema import Scene

MAX_BOXES = 32
STATE_FIELDS = ("x_m", "y_m", "yaw_rad", "speed_mps", "lane", "s_m", "visual_range_m", "t_s")
VOLUNTEER_FIELDS = (
    "answered",
    "age_steps",
    "s_m",
    "l_m",
    "speed_mps",
    "visual_range_m",
    "rssi_dbm",
)
STATUS_FIELDS = ("request_pending", "selected", "grant_power_dbm", "grant_rbs", "grant_steps_left")
SHARE_NOTHING, SHARE_DETECTIONS, SHARE_FRAME = 0, 1, 2
BIG = 1e6


def _vec(n: int | tuple[int, ...]) -> spaces.Box:
    shape = (n,) if isinstance(n, int) else n
    return spaces.Box(-BIG, BIG, shape, np.float32)


def observation_space(scene: Scene, ego: bool) -> spaces.Dict:
    """The observation space of the ego or of a helper."""
    cam = scene.camera
    items: dict[str, spaces.Space] = {
        "image": spaces.Box(0, 255, (cam.height_px, cam.width_px, 3), np.uint8),
        "state": _vec(len(STATE_FIELDS)),
    }
    if ego:
        items["volunteers"] = _vec((scene.cp.volunteers, len(VOLUNTEER_FIELDS)))
    else:
        items["status"] = _vec(len(STATUS_FIELDS))
    return spaces.Dict(items)


def action_space(scene: Scene, ego: bool) -> spaces.Dict:
    """The action space of the ego or of a helper."""
    side = float(max(scene.camera.width_px, scene.camera.height_px))
    if not ego:
        return spaces.Dict(
            {
                "volunteer": spaces.Discrete(2),
                "share": spaces.Discrete(3),
                "n_boxes": spaces.Discrete(MAX_BOXES + 1),
                "boxes": spaces.Box(
                    np.zeros((MAX_BOXES, 5), np.float32),
                    np.tile(np.array([side, side, side, side, 1.0], np.float32), (MAX_BOXES, 1)),
                    dtype=np.float32,
                ),
                "n_objects": spaces.Discrete(MAX_BOXES + 1),
                "objects": _world_rows(),
            }
        )
    n = scene.cp.volunteers
    r = scene.radio
    return spaces.Dict(
        {
            "request": spaces.Discrete(2),
            "decide": spaces.Discrete(2),
            "select": spaces.MultiBinary(n),
            "rbs": spaces.MultiDiscrete(np.full(n, r.total_rbs + 1)),
            "power_dbm": spaces.Box(r.p_min_dbm, r.p_max_dbm, (n,), np.float32),
            "objective": spaces.Box(-BIG, BIG, (1,), np.float32),
            "n_fused": spaces.Discrete(MAX_BOXES + 1),
            "fused": _world_rows(),
        }
    )


def _world_rows() -> spaces.Box:
    """(MAX_BOXES, 5) world detections: foot x_m, y_m, height_m, width_m, score."""
    return spaces.Box(
        np.tile(np.array([-BIG, -BIG, 0.0, 0.0, 0.0], np.float32), (MAX_BOXES, 1)),
        np.tile(np.array([BIG, BIG, 5.0, 5.0, 1.0], np.float32), (MAX_BOXES, 1)),
        dtype=np.float32,
    )


def boxes_from_action(boxes: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` well-formed rows (x2 > x1, y2 > y1, finite) of a (MAX_BOXES, 5) array."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)[: max(0, min(int(n), MAX_BOXES))]
    ok = np.isfinite(b).all(axis=1) & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])
    return b[ok]


def objects_from_action(rows: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` finite rows of a (MAX_BOXES, 5) world-detection array."""
    b = np.asarray(rows, dtype=np.float64).reshape(-1, 5)[: max(0, min(int(n), MAX_BOXES))]
    return b[np.isfinite(b).all(axis=1)]


def pack_boxes(rows: np.ndarray) -> tuple[np.ndarray, int]:
    """(k, 5) rows into a (MAX_BOXES, 5) float32 array (highest scores first) and the count."""
    rows = np.asarray(rows, dtype=np.float32).reshape(-1, 5)
    if rows.shape[0] > MAX_BOXES:
        rows = rows[np.argsort(-rows[:, 4], kind="stable")[:MAX_BOXES]]
    out = np.zeros((MAX_BOXES, 5), np.float32)
    out[: rows.shape[0]] = rows
    return out, int(rows.shape[0])
