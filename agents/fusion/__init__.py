"""Late fusion: the agents' detections on the ground plane, clustered and merged by the ego.

See docs/FUSION.md for the geometry, the range-dependent gate, the methods and the metrics.
"""

from agents.fusion.detections import (
    DEFAULT_HEIGHT_M,
    DEFAULT_WIDTH_M,
    FusionError,
    WorldDetections,
)
from agents.fusion.fuse import METHODS, cluster, fuse, rank_order
from agents.fusion.messages import (
    PEDESTRIAN_LABEL,
    camera_state,
    from_message,
    pose_from_camera_state,
    to_message_objects,
)

__all__ = [
    "DEFAULT_HEIGHT_M",
    "DEFAULT_WIDTH_M",
    "METHODS",
    "PEDESTRIAN_LABEL",
    "FusionError",
    "WorldDetections",
    "camera_state",
    "cluster",
    "from_message",
    "fuse",
    "pose_from_camera_state",
    "rank_order",
    "to_message_objects",
]
