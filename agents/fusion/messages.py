"""``WorldDetections`` to and from ``transport.messages.Detections`` fields."""

from __future__ import annotations

import math

import numpy as np

from agents.fusion.detections import (
    DEFAULT_HEIGHT_M,
    DEFAULT_WIDTH_M,
    FusionError,
    WorldDetections,
)
from mavsim.scene.schema import Camera
from mavsim.world.world import CameraPose
from transport.messages import CameraState, Detections, ImageBox, WorldObject

PEDESTRIAN_LABEL = "pedestrian"


def camera_state(pose: CameraPose) -> CameraState:
    """The message form of a camera pose (road coordinates are not sent)."""
    return CameraState(
        float(pose.x_m),
        float(pose.y_m),
        float(pose.z_m),
        float(pose.yaw_rad),
        float(pose.pitch_rad),
    )


def pose_from_camera_state(state: CameraState) -> CameraPose:
    """A ``CameraPose`` from a message's ``CameraState`` (road coordinates unknown: NaN)."""
    return CameraPose(
        state.x_m, state.y_m, state.z_m, state.yaw_rad, state.pitch_rad, math.nan, math.nan
    )


def to_message_objects(
    wd: WorldDetections, label: str = PEDESTRIAN_LABEL
) -> tuple[tuple[WorldObject, ...], tuple[ImageBox, ...]]:
    """The ``objects`` and ``boxes`` fields of a ``Detections`` message for ``wd``.

    ``boxes[i]`` is the image box of ``objects[i]``; ``boxes`` is empty unless every row of
    ``wd`` has a box (so the two tuples are either parallel or boxes is empty). Values are plain
    Python floats, as the codec requires.
    """
    objects = tuple(
        WorldObject(label, float(x), float(y), float(h), float(w), float(s))
        for (x, y), h, w, s in zip(
            wd.foot_xy_m.tolist(),
            wd.height_m.tolist(),
            wd.width_m.tolist(),
            wd.score.tolist(),
            strict=True,
        )
    )
    boxes: tuple[ImageBox, ...] = ()
    if len(wd) and np.isfinite(wd.box_xyxy_px).all():
        boxes = tuple(
            ImageBox(label, float(b[0]), float(b[1]), float(b[2]), float(b[3]), float(s))
            for b, s in zip(wd.box_xyxy_px.tolist(), wd.score.tolist(), strict=True)
        )
    return objects, boxes


def from_message(
    msg: Detections,
    source: int,
    *,
    cam: Camera | None = None,
    label: str = PEDESTRIAN_LABEL,
) -> WorldDetections:
    """The ``label`` objects of a received ``Detections`` message as ``WorldDetections``.

    World objects are used as sent (foot x, y, height, width, score). A non-positive or
    non-finite height or width (a sender that does not estimate size) becomes the default
    pedestrian, 1.7 m x 0.5 m. When the message has boxes but no objects and ``cam`` is given,
    the boxes are back-projected from the message's camera pose instead. Image boxes are kept
    when ``boxes`` is parallel to ``objects``.

    Args:
        msg: the received message.
        source: the sender's agent index (0 the ego, k vehicle k).
        cam: the scene's camera, to back-project box-only messages.
        label: which objects to keep.

    Raises:
        FusionError: an object with a non-finite position or score.
    """
    keep = [i for i, o in enumerate(msg.objects) if o.label == label]
    if not keep and msg.boxes and cam is not None:
        bk = [b for b in msg.boxes if b.label == label]
        boxes = np.array([[b.u0_px, b.v0_px, b.u1_px, b.v1_px] for b in bk], np.float64)
        return WorldDetections.from_boxes(
            boxes.reshape(-1, 4),
            np.array([b.score for b in bk], np.float64),
            pose_from_camera_state(msg.camera),
            cam,
            source,
        )
    objs = [msg.objects[i] for i in keep]
    n = len(objs)
    xy = np.array([[o.x_m, o.y_m] for o in objs], np.float64).reshape(n, 2)
    score = np.array([o.score for o in objs], np.float64)
    if not (np.isfinite(xy).all() and np.isfinite(score).all()):
        raise FusionError(f"message from {msg.sender}: object x_m, y_m and score must be finite")
    height = np.array([o.height_m for o in objs], np.float64)
    width = np.array([o.width_m for o in objs], np.float64)
    height = np.where(np.isfinite(height) & (height > 0), height, DEFAULT_HEIGHT_M)
    width = np.where(np.isfinite(width) & (width > 0), width, DEFAULT_WIDTH_M)
    box = np.full((n, 4), np.nan)
    if len(msg.boxes) == len(msg.objects):
        box = np.array(
            [[b.u0_px, b.v0_px, b.u1_px, b.v1_px] for b in msg.boxes], np.float64
        ).reshape(-1, 4)[keep]
    return WorldDetections(xy, height, width, score, np.full(n, int(source), np.int64), box)
