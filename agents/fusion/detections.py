"""Detections in world coordinates (bird's-eye view), from image boxes or from messages."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavsim.scene.schema import Camera
from mavsim.sensors.geometry import DEFAULT_MAX_RANGE_M, backproject_boxes
from mavsim.world.world import CameraPose

DEFAULT_HEIGHT_M = 1.7  # a pedestrian of unknown size
DEFAULT_WIDTH_M = 0.5


class FusionError(ValueError):
    """Bad input to late fusion: shapes, values or options; the message names what is allowed."""


def _column(name: str, value: np.ndarray, n: int, dtype: type) -> np.ndarray:
    arr = np.asarray(value, dtype=dtype).reshape(-1) if np.ndim(value) <= 1 else None
    if arr is None or arr.shape[0] != n:
        shape = np.shape(value)
        raise FusionError(f"{name}: expected shape ({n},) (one per detection), got {shape}")
    return arr


_EMPTY: dict[type, WorldDetections] = {}


@dataclass(frozen=True)
class WorldDetections:
    """n pedestrian detections on the ground plane, one row each.

    Attributes:
        foot_xy_m: (n, 2) world x, y of the foot point, m.
        height_m: (n,) height, m.
        width_m: (n,) width, m.
        score: (n,) detector confidence in [0, 1].
        source: (n,) int agent index that detected it: 0 the ego, k vehicle k.
        box_xyxy_px: (n, 4) the box in the sender's image, px, NaN where unknown (fused or
            received without boxes). Defaults to all NaN.
    """

    foot_xy_m: np.ndarray
    height_m: np.ndarray
    width_m: np.ndarray
    score: np.ndarray
    source: np.ndarray
    box_xyxy_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        foot = np.asarray(self.foot_xy_m, dtype=np.float64)
        if foot.size == 0:
            foot = np.zeros((0, 2))
        if foot.ndim != 2 or foot.shape[1] != 2:
            raise FusionError(f"foot_xy_m: expected shape (n, 2), got {foot.shape}")
        n = foot.shape[0]
        cols = {
            "foot_xy_m": foot,
            "height_m": _column("height_m", self.height_m, n, np.float64),
            "width_m": _column("width_m", self.width_m, n, np.float64),
            "score": _column("score", self.score, n, np.float64),
        }
        for name, arr in cols.items():
            if not np.isfinite(arr).all():
                raise FusionError(f"{name}: values must be finite, got NaN or inf")
        src = np.asarray(self.source)
        if src.size and not np.issubdtype(src.dtype, np.integer):
            raise FusionError(f"source: expected integer agent indices, got dtype {src.dtype}")
        cols["source"] = _column("source", src, n, np.int64)
        if self.box_xyxy_px is None:
            box = np.full((n, 4), np.nan)
        else:
            box = np.asarray(self.box_xyxy_px, dtype=np.float64)
            if box.size == 0 and n == 0:
                box = np.zeros((0, 4))
            if box.shape != (n, 4):
                raise FusionError(f"box_xyxy_px: expected shape ({n}, 4), got {box.shape}")
        cols["box_xyxy_px"] = box
        for name, arr in cols.items():
            own = arr.copy()  # never freeze the caller's array
            own.flags.writeable = False
            object.__setattr__(self, name, own)

    def __len__(self) -> int:
        return int(self.foot_xy_m.shape[0])

    @classmethod
    def empty(cls) -> WorldDetections:
        """No detections (one shared instance per class: its arrays are read-only)."""
        cached = _EMPTY.get(cls)
        if cached is None:
            cached = _EMPTY[cls] = cls(
                np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0, np.int64)
            )
        return cached

    def take(self, index: np.ndarray) -> WorldDetections:
        """The rows ``index`` (integer indices or a boolean mask), in that order."""
        return WorldDetections(
            self.foot_xy_m[index],
            self.height_m[index],
            self.width_m[index],
            self.score[index],
            self.source[index],
            self.box_xyxy_px[index],
        )

    @classmethod
    def concat(cls, parts: Sequence[WorldDetections]) -> WorldDetections:
        """All rows of ``parts``, in order."""
        parts = list(parts)
        if not parts:
            return cls.empty()
        return cls(
            *(
                np.concatenate([getattr(p, f.name) for p in parts], axis=0)
                for f in dataclasses.fields(cls)
            )
        )

    @classmethod
    def from_boxes(
        cls,
        boxes_xyxy_px: np.ndarray,
        scores: np.ndarray,
        pose: CameraPose,
        cam: Camera,
        source: int,
        *,
        pose_noise_m: float = 0.0,
        pose_noise_rad: float = 0.0,
        rng: np.random.Generator | None = None,
        max_range_m: float = DEFAULT_MAX_RANGE_M,
        height_prior_m: float | None = None,
    ) -> WorldDetections:
        """Back-project one camera's boxes onto the ground; boxes that miss it are dropped.

        Args:
            boxes_xyxy_px: (n, 4) boxes in the sender's image, px.
            scores: (n,) their scores.
            pose: the sender's camera pose when it took the frame.
            cam: the scene's camera.
            source: the sender's agent index (0 the ego).
            pose_noise_m: std of a Gaussian error added to the sender's x and y (its
                self-localisation), m. The same error moves every box of this frame.
            pose_noise_rad: std of a Gaussian error added to its yaw (heading), rad. Pitch is
                kept: the mount is calibrated.
            rng: generator for the pose error; required when either noise is > 0 (three normal
                draws per call, always, so streams stay aligned).
            max_range_m: feet beyond this range are dropped.
            height_prior_m: a typical object height, m, as a second depth cue (see
                ``mavsim.sensors.geometry.backproject_boxes``); None: ground contact only.

        Raises:
            FusionError: negative noise, noise without ``rng``, or scores not one per box.
            mavsim.sensors.geometry.GeometryError: malformed boxes.
        """
        boxes = np.asarray(boxes_xyxy_px, dtype=np.float64)
        if boxes.size == 0:
            boxes = np.zeros((0, 4))
        sc = _column("scores", scores, boxes.shape[0], np.float64)
        if not (pose_noise_m >= 0 and pose_noise_rad >= 0):
            raise FusionError(
                f"pose_noise_m and pose_noise_rad: must be >= 0, got {pose_noise_m}, "
                f"{pose_noise_rad}"
            )
        if pose_noise_m > 0 or pose_noise_rad > 0:
            if rng is None:
                raise FusionError("rng: a numpy Generator is required when pose noise is > 0")
            e = rng.normal(0.0, 1.0, 3)
            pose = dataclasses.replace(
                pose,
                x_m=pose.x_m + pose_noise_m * float(e[0]),
                y_m=pose.y_m + pose_noise_m * float(e[1]),
                yaw_rad=pose.yaw_rad + pose_noise_rad * float(e[2]),
            )
        est = backproject_boxes(
            boxes, pose, cam, max_range_m=max_range_m, height_prior_m=height_prior_m
        )
        keep = est.valid
        n = int(keep.sum())
        return cls(
            est.foot_xy_m[keep],
            est.height_m[keep],
            est.width_m[keep],
            sc[keep],
            np.full(n, int(source), np.int64),
            boxes[keep],
        )
