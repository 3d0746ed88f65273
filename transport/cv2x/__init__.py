"""C-V2X sidelink (LTE-V2X mode 4 / NR-V2X mode 2) loss model: path loss, per-cause errors, PDR."""

from transport.cv2x.link import (
    CAUSES,
    FIXED_CAUSE,
    PAPER_CAUSE,
    FixedPdrLinkModel,
    LinkErrors,
    LinkModel,
)
from transport.cv2x.params import Cv2xParams

__all__ = [
    "CAUSES",
    "FIXED_CAUSE",
    "PAPER_CAUSE",
    "Cv2xParams",
    "FixedPdrLinkModel",
    "LinkErrors",
    "LinkModel",
]
