"""Pinhole geometry of the renderer's forward cameras: project, back-project, pedestrian boxes.

Conventions (the same as ``renderer.py`` and ``raster.py``):

* World: x east, y north, z up, metres; the road surface is the plane z = 0.
* Camera axes: ``rotation_world_to_camera(yaw, pitch)`` rows are right, down, forward in world
  coordinates; the camera has no roll, so its right axis is horizontal.
* Pixels: ``u = f x / z + cx``, ``v = f y / z + cy`` with ``cx = (W - 1) / 2``,
  ``cy = (H - 1) / 2``, so pixel centres sit at integer coordinates (top-left pixel centre is
  (0, 0)) and boxes are continuous (x1, y1, x2, y2) with no +1. The renderer's ground-truth
  box is the bounding box of the projected figure polygons, clipped to [0, W - 1] x [0, H - 1];
  ``project_pedestrians`` clips the same way.
* Depth: forward (optical-axis) depth ``z`` in camera coordinates, m; range: horizontal
  distance from the camera to a point, m.

The pedestrian model is a vertical billboard standing at the foot point, spanning
``width_m`` along the camera's (horizontal) right axis and ``height_m`` straight up. Its box
is (u of the left foot corner, v of the head, u of the right foot corner, v of the feet): the
width is taken at foot level, where every point has the same depth (no roll), which makes
``backproject_boxes`` the exact inverse of ``project_pedestrians``. With the default 2 degree
pitch the head is ``height_m sin(pitch)`` (6 cm) nearer than the feet, so a box of all four
corners would be wider by 0.3 % at 20 m: well under a pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavsim.errors import UserError
from mavsim.scene.schema import Camera
from mavsim.sensors.camera import rotation_world_to_camera
from mavsim.sensors.raster import NEAR_M
from mavsim.world.world import CameraPose

DEFAULT_MAX_RANGE_M = 400.0


class GeometryError(UserError):
    """Arrays of the wrong shape or with non-finite values given to the camera geometry."""


@dataclass(frozen=True)
class GroundEstimates:
    """Back-projected boxes: where each box's object stands on the road, and how big it is.

    Attributes:
        foot_xy_m: (n, 2) world x, y of the foot point (bottom-centre ray hits z = 0), m; NaN
            where not ``valid``.
        height_m: (n,) height of a vertical segment standing at the foot and reaching the
            box's top edge, m; NaN where not valid.
        width_m: (n,) box width converted at the foot's depth, m; NaN where not valid.
        range_m: (n,) horizontal distance camera to foot, m; NaN where not valid.
        depth_m: (n,) forward depth of the foot point, m; NaN where not valid.
        valid: (n,) bool: the bottom-centre ray meets the ground in front of the camera within
            ``max_range_m``.
    """

    foot_xy_m: np.ndarray
    height_m: np.ndarray
    width_m: np.ndarray
    range_m: np.ndarray
    depth_m: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.valid.shape[0])


def _as_array(name: str, value: np.ndarray, cols: int | None) -> np.ndarray:
    """``value`` as a finite float64 array of shape (n, cols) (or (n,) when cols is None)."""
    arr = np.asarray(value, dtype=np.float64)
    if cols is None:
        if arr.ndim != 1:
            raise GeometryError(f"{name}: expected shape (n,), got {arr.shape}")
    elif arr.ndim != 2 or arr.shape[1] != cols:
        if arr.size == 0:
            return np.zeros((0, cols))
        raise GeometryError(f"{name}: expected shape (n, {cols}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise GeometryError(f"{name}: values must be finite, got NaN or inf")
    return arr


def _frame(pose: CameraPose, cam: Camera) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """Rotation (world to camera), camera origin, focal length and principal point, px."""
    rot = rotation_world_to_camera(pose.yaw_rad, pose.pitch_rad)
    origin = np.array([pose.x_m, pose.y_m, pose.z_m], dtype=np.float64)
    return rot, origin, cam.focal_px, 0.5 * (cam.width_px - 1), 0.5 * (cam.height_px - 1)


def project_points(
    points_xyz_m: np.ndarray,
    pose: CameraPose,
    cam: Camera,
    *,
    min_depth_m: float = NEAR_M,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points into the camera at ``pose``.

    Args:
        points_xyz_m: (n, 3) world points, m.
        pose: the camera's pose.
        cam: the scene's camera (focal length, image size).
        min_depth_m: points nearer than this forward depth are not ``in_front``; the default
            is the renderer's near plane (0.5 m).

    Returns:
        uv_px: (n, 2) pixel coordinates (u right, v down); NaN where not ``in_front``.
        depth_m: (n,) forward depth, m (negative behind the camera).
        in_front: (n,) bool, ``depth_m > min_depth_m``.

    Raises:
        GeometryError: ``points_xyz_m`` is not a finite (n, 3) array.
    """
    pts = _as_array("points_xyz_m", points_xyz_m, 3)
    rot, origin, f, cx, cy = _frame(pose, cam)
    pc = (pts - origin) @ rot.T
    depth = pc[:, 2]
    in_front = depth > min_depth_m
    safe = np.where(in_front, depth, 1.0)
    uv = np.stack([f * pc[:, 0] / safe + cx, f * pc[:, 1] / safe + cy], axis=1)
    uv[~in_front] = np.nan
    return uv, depth, in_front


def backproject_boxes(
    boxes_xyxy_px: np.ndarray,
    pose: CameraPose,
    cam: Camera,
    *,
    max_range_m: float = DEFAULT_MAX_RANGE_M,
    height_prior_m: float | None = None,
    height_prior_std_m: float = 0.12,
    box_std_px: float = 1.0,
) -> GroundEstimates:
    """Foot point, height and width of the upright objects that image boxes show.

    The ray through the bottom-centre ((x1 + x2) / 2, y2) of each box is intersected with the
    ground z = 0; the height is that of the vertical segment at the foot whose top projects on
    the box's top edge y1; the width is (x2 - x1) f / depth at the foot's forward depth.

    Args:
        boxes_xyxy_px: (n, 4) boxes (x1, y1, x2, y2) in px, x2 >= x1 and y2 >= y1.
        pose: pose of the camera that took the image.
        cam: the scene's camera.
        max_range_m: feet further than this horizontal range are not valid (default 400 m,
            the renderer's draw distance).
        height_prior_m: when given, a second depth cue: the depth along the bottom-centre ray
            at which an upright object of this height fills the box from top to bottom. It is
            combined with the ground-contact depth by inverse variance, with the ground cue's
            std ``depth^2 / (f * camera height) * box_std_px`` (one pixel of box bottom) and
            the height cue's ``depth * sqrt((height_prior_std_m / height_prior_m)^2 +
            (box_std_px / box height px)^2)``. Far away the ground cue degrades with the
            square of the range, the height cue only linearly. None: ground contact only.
        height_prior_std_m: std of the height prior, m.
        box_std_px: std of a box edge, px.

    Returns:
        ``GroundEstimates``; rows whose ray misses the ground in front of the camera (at or above
        the horizon), or hits it beyond ``max_range_m``, are not valid and hold NaN.

    Raises:
        GeometryError: boxes not a finite (n, 4) array, or with x2 < x1 or y2 < y1.
    """
    boxes = _as_array("boxes_xyxy_px", boxes_xyxy_px, 4)
    if ((boxes[:, 2] < boxes[:, 0]) | (boxes[:, 3] < boxes[:, 1])).any():
        raise GeometryError("boxes_xyxy_px: need x2 >= x1 and y2 >= y1 in every row")
    rot, origin, f, cx, cy = _frame(pose, cam)
    n = boxes.shape[0]
    # camera-frame ray with unit forward component: the ray parameter is the forward depth
    ray_c = np.stack(
        [
            (0.5 * (boxes[:, 0] + boxes[:, 2]) - cx) / f,
            (boxes[:, 3] - cy) / f,
            np.ones(n),
        ],
        axis=1,
    )
    ray_w = ray_c @ rot
    down = ray_w[:, 2] < -1e-12
    depth = np.where(down, -origin[2] / np.where(down, ray_w[:, 2], -1.0), np.nan)
    foot = origin[:2] + depth[:, None] * ray_w[:, :2]
    range_m = np.hypot(foot[:, 0] - origin[0], foot[:, 1] - origin[1])
    valid = down & (depth > 0) & (range_m <= max_range_m)
    # height: top = foot + h e_z has camera coords pc_foot + h a with a = R e_z; solve
    # (y1 - cy) / f = (pc_y + h a_y) / (pc_z + h a_z) for h
    a = rot[:, 2]
    q = (boxes[:, 1] - cy) / f
    pc_y, pc_z = ray_c[:, 1] * depth, depth
    den = a[1] - q * a[2]
    ok_den = np.abs(den) > 1e-12
    if height_prior_m is not None:
        if not (height_prior_m > 0 and height_prior_std_m > 0 and box_std_px > 0):
            raise GeometryError("height_prior_m, height_prior_std_m, box_std_px: must be > 0")
        # the depth t along the ray at which a segment of height H spans the box:
        # (r_y t + H a_y) / (t + H a_z) = q  ->  t = H (q a_z - a_y) / (r_y - q)
        r_y = ray_c[:, 1]
        gap = r_y - q
        ok_h = gap > 1e-9
        t_h = np.where(ok_h, height_prior_m * (q * a[2] - a[1]) / np.where(ok_h, gap, 1.0), np.nan)
        h_px = np.maximum(boxes[:, 3] - boxes[:, 1], 1e-6)
        var_g = (depth**2 / (f * origin[2]) * box_std_px) ** 2
        var_h = (t_h**2) * ((height_prior_std_m / height_prior_m) ** 2 + (box_std_px / h_px) ** 2)
        use = valid & ok_h & (t_h > 0)
        fused = (depth / var_g + t_h / var_h) / (1.0 / var_g + 1.0 / var_h)
        depth = np.where(use, fused, depth)
        foot = origin[:2] + depth[:, None] * ray_w[:, :2]
        range_m = np.hypot(foot[:, 0] - origin[0], foot[:, 1] - origin[1])
        valid &= range_m <= max_range_m
        pc_y, pc_z = ray_c[:, 1] * depth, depth
        # the foot is now on the ray, not necessarily on the ground: height from the ray point
    height = np.where(ok_den, (q * pc_z - pc_y) / np.where(ok_den, den, 1.0), np.nan)
    width = (boxes[:, 2] - boxes[:, 0]) * depth / f
    valid &= ok_den
    nan = np.where(valid, 0.0, np.nan)
    return GroundEstimates(
        foot_xy_m=foot + nan[:, None],
        height_m=height + nan,
        width_m=width + nan,
        range_m=range_m + nan,
        depth_m=depth + nan,
        valid=valid,
    )


def project_pedestrians(
    foot_xy_m: np.ndarray,
    height_m: np.ndarray,
    width_m: np.ndarray,
    pose: CameraPose,
    cam: Camera,
    *,
    clip: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Image boxes of upright billboards standing at ``foot_xy_m`` (see the module docstring).

    Args:
        foot_xy_m: (n, 2) world x, y of the feet (on z = 0), m.
        height_m: (n,) heights, m (> 0).
        width_m: (n,) widths, m (>= 0).
        pose: the camera's pose.
        cam: the scene's camera.
        clip: clip boxes to [0, W - 1] x [0, H - 1] like the renderer's ground truth.

    Returns:
        boxes_xyxy_px: (n, 4) boxes (x1, y1, x2, y2), px; NaN where not valid.
        valid: (n,) bool: feet and head in front of the camera (beyond the near plane) and the
            unclipped box overlaps the image (the renderer's rule for drawing a figure).

    Raises:
        GeometryError: shapes disagree, values are not finite, or a height <= 0 or width < 0.
    """
    foot = _as_array("foot_xy_m", foot_xy_m, 2)
    h = _as_array("height_m", height_m, None)
    w = _as_array("width_m", width_m, None)
    if not (foot.shape[0] == h.shape[0] == w.shape[0]):
        raise GeometryError(
            f"foot_xy_m, height_m, width_m: need one row each, got {foot.shape[0]}, "
            f"{h.shape[0]}, {w.shape[0]}"
        )
    if (h <= 0).any() or (w < 0).any():
        raise GeometryError("height_m must be > 0 and width_m >= 0")
    rot, origin, f, cx, cy = _frame(pose, cam)
    n = foot.shape[0]
    pc = (np.concatenate([foot, np.zeros((n, 1))], axis=1) - origin) @ rot.T
    top = pc + h[:, None] * rot[:, 2][None, :]
    in_front = (pc[:, 2] > NEAR_M) & (top[:, 2] > NEAR_M)
    zf = np.where(in_front, pc[:, 2], 1.0)
    zt = np.where(in_front, top[:, 2], 1.0)
    half = 0.5 * w
    boxes = np.stack(
        [
            f * (pc[:, 0] - half) / zf + cx,
            f * top[:, 1] / zt + cy,
            f * (pc[:, 0] + half) / zf + cx,
            f * pc[:, 1] / zf + cy,
        ],
        axis=1,
    )
    wmax, hmax = cam.width_px - 1.0, cam.height_px - 1.0
    valid = (
        in_front
        & (boxes[:, 2] >= 0)
        & (boxes[:, 3] >= 0)
        & (boxes[:, 0] <= wmax)
        & (boxes[:, 1] <= hmax)
    )
    if clip:
        boxes = np.clip(boxes, 0.0, np.array([wmax, hmax, wmax, hmax]))
    boxes[~valid] = np.nan
    return boxes, valid
