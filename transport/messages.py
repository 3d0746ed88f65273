"""Typed, versioned messages of the cooperative-perception protocol.

Every message carries ``sender`` (agent id), ``seq`` (per-sender sequence number), ``step``
(simulation step) and ``time_s``. ``KIND`` is the wire code, ``VERSION`` its schema version:
bump it when fields change, and the codec rejects other versions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True, slots=True)
class ChannelState:
    """What a volunteer reports about its radio: load, power, and how well it hears the ego."""

    cbr: float
    tx_power_dbm: float
    rssi_dbm: float


@dataclass(frozen=True, slots=True)
class WorldObject:
    """A detected object in world coordinates: foot point (x, y) and upright size, in m."""

    label: str
    x_m: float
    y_m: float
    height_m: float
    width_m: float
    score: float


@dataclass(frozen=True, slots=True)
class CameraState:
    """The sender's camera pose when it took the frame: world position (m), yaw and pitch (rad)."""

    x_m: float
    y_m: float
    z_m: float
    yaw_rad: float
    pitch_rad: float


@dataclass(frozen=True, slots=True)
class ImageBox:
    """A detection box in the sender's image (pixels, top-left origin)."""

    label: str
    u0_px: float
    v0_px: float
    u1_px: float
    v1_px: float
    score: float


@dataclass(frozen=True, slots=True)
class RequestForHelp:
    """Ego to all: my perception is poor, who can help? (``helpers_wanted`` = M)."""

    KIND: ClassVar[int] = 1
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    step: int
    time_s: float
    x_m: float
    y_m: float
    helpers_wanted: int
    cp_interval_s: float


@dataclass(frozen=True, slots=True)
class Volunteer:
    """Volunteer to ego (the paper's Ack): where I am, how I see, how I hear you."""

    KIND: ClassVar[int] = 2
    VERSION: ClassVar[int] = 2
    sender: str
    seq: int
    step: int
    time_s: float
    x_m: float
    y_m: float
    s_m: float
    l_m: float
    speed_mps: float
    lane: int
    visual_range_m: float
    channel: ChannelState
    thumbnail_jpeg: bytes


Ack = Volunteer
"""The paper calls the volunteer's answer an Ack."""


@dataclass(frozen=True, slots=True)
class Selection:
    """Ego to all: the helpers selected for this CP interval."""

    KIND: ClassVar[int] = 3
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    step: int
    time_s: float
    helpers: tuple[str, ...]
    objective: float


@dataclass(frozen=True, slots=True)
class Grant:
    """Ego to one helper: its transmit power and resource blocks until ``until_step``."""

    KIND: ClassVar[int] = 4
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    step: int
    time_s: float
    helper: str
    tx_power_dbm: float
    resource_blocks: int
    until_step: int


@dataclass(frozen=True, slots=True)
class Detections:
    """Helper to ego: objects in world coordinates and boxes in the helper's image."""

    KIND: ClassVar[int] = 5
    VERSION: ClassVar[int] = 2
    sender: str
    seq: int
    step: int
    time_s: float
    frame_step: int
    camera: CameraState
    objects: tuple[WorldObject, ...]
    boxes: tuple[ImageBox, ...]


@dataclass(frozen=True, slots=True)
class FrameChunk:
    """Helper to ego: rows ``[row_start, row_stop)`` of frame ``frame_id``, JPEG-encoded."""

    KIND: ClassVar[int] = 6
    VERSION: ClassVar[int] = 2
    sender: str
    seq: int
    step: int
    time_s: float
    frame_id: int
    camera: CameraState
    chunk_index: int
    chunk_count: int
    row_start: int
    row_stop: int
    width_px: int
    height_px: int
    jpeg: bytes


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Any agent: I am alive."""

    KIND: ClassVar[int] = 7
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    step: int
    time_s: float


@dataclass(frozen=True, slots=True)
class Packet:
    """One transport block on the sidelink: fragment ``index`` of ``count`` of a message.

    ``x_m``/``y_m``, ``tx_power_dbm`` and ``resource_blocks`` are the sender's position and grant,
    from which each receiver's ``LossyLink`` evaluates the link.
    """

    KIND: ClassVar[int] = 8
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    step: int
    index: int
    count: int
    x_m: float
    y_m: float
    tx_power_dbm: float
    resource_blocks: int
    payload: bytes


Message = (
    RequestForHelp | Volunteer | Selection | Grant | Detections | FrameChunk | Heartbeat | Packet
)
MESSAGE_TYPES: tuple[type, ...] = (
    RequestForHelp,
    Volunteer,
    Selection,
    Grant,
    Detections,
    FrameChunk,
    Heartbeat,
    Packet,
)
