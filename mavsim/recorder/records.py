"""Plain data the episode loop hands to the recorder: one ``StepRecord`` per simulation step.

Nothing here imports Rerun: a record is numpy arrays, strings and dicts, so the episode loop can
build records without knowing how (or whether) they are logged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mavsim.world.world import CameraPose


@dataclass(frozen=True)
class CameraRecord:
    """One agent's camera at one step.

    Attributes:
        agent: Agent name, e.g. ``"ego"`` or ``"vehicle_3"``.
        image: (H, W, 3) uint8 RGB frame.
        pose: The camera's pose (world x, y, z in m, yaw and pitch in rad, road s, l in m).
        detections_xyxy_px: (k, 4) detector boxes (x_min, y_min, x_max, y_max) in px.
        detection_scores: (k,) detector scores in [0, 1].
        truth_xyxy_px: (g, 4) ground-truth pedestrian boxes in this image, px.
        truth_ids: (g,) pedestrian indices of the ground-truth boxes.
    """

    agent: str
    image: np.ndarray
    pose: CameraPose
    detections_xyxy_px: np.ndarray
    detection_scores: np.ndarray
    truth_xyxy_px: np.ndarray
    truth_ids: np.ndarray


@dataclass(frozen=True)
class MessageRecord:
    """One message sent at this step and whether it arrived.

    Attributes:
        sender: Sending agent.
        receiver: Receiving agent.
        kind: Message kind, e.g. ``"Detections"`` or ``"Volunteer"``.
        seq: The sender's sequence number of the message.
        packets: Number of packets (transport blocks) the message was cut into.
        delivered: True when every packet arrived.
        cause: Cause of the first lost packet (``"collision"``, ``"sensing"``, ``"propagation"``,
            ``"half_duplex"``), None when delivered.
        lost_packets: How many packets were lost, per cause, sorted by cause (the per-packet
            fates; empty when every packet arrived).
    """

    sender: str
    receiver: str
    kind: str
    seq: int
    packets: int
    delivered: bool
    cause: str | None
    lost_packets: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class StepRecord:
    """Everything logged for one simulation step.

    Attributes:
        step: Step index (the ``step`` timeline).
        t_s: Simulation time in s (the ``sim_time`` timeline).
        vehicle_centers_m: (n, 3) vehicle box centres, world x, y, z.
        vehicle_sizes_m: (n, 3) vehicle length, width, height.
        vehicle_yaw_rad: (n,) vehicle headings (rotation about world z).
        vehicle_roles: Per vehicle ``"ego"``, ``"helper"`` (selected), ``"volunteer"`` or
            ``"other"``.
        vehicle_agents: Vehicle index -> agent name, for agents only.
        pedestrian_feet_m: (p, 3) pedestrian foot positions, world x, y, z.
        pedestrian_heights_m: (p,) pedestrian heights.
        cameras: The agents whose camera is logged this step.
        fused_bev_xy_m: (f, 2) the ego's fused detections, world x, y.
        fused_scores: (f,) their scores.
        fused_ego_image_xyxy_px: (f, 4) the fused detections projected into the ego's image, one
            row per fused detection (non-finite where it is not in the image: not logged).
        links: Selected helper -> delivery ratio of its messages this step (0..1).
        messages: The messages sent this step.
        selection: When the ego (re)selected at this step: ``{"solver": str, "objective":
            float, "selected": [agent], "scores": {agent: float}, "volunteers": [agent]}``;
            None otherwise.
        grants: Helper -> (tx_power_dbm, resource_blocks) when granted at this step, else None.
        metrics: Scalar time series, e.g. ``"ego_only/recall"``, ``"cooperative/f1"``,
            ``"pdr"``, ``"throughput_bps"``, ``"energy_j"``.
    """

    step: int
    t_s: float
    vehicle_centers_m: np.ndarray
    vehicle_sizes_m: np.ndarray
    vehicle_yaw_rad: np.ndarray
    vehicle_roles: tuple[str, ...]
    vehicle_agents: dict[int, str]
    pedestrian_feet_m: np.ndarray
    pedestrian_heights_m: np.ndarray
    cameras: tuple[CameraRecord, ...]
    fused_bev_xy_m: np.ndarray
    fused_scores: np.ndarray
    fused_ego_image_xyxy_px: np.ndarray
    links: dict[str, float]
    messages: tuple[MessageRecord, ...]
    selection: dict[str, Any] | None
    grants: dict[str, tuple[float, int]] | None
    metrics: dict[str, float]
