"""Frames as JPEG stripes: a lost stripe arrives masked."""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from transport.messages import CameraState, FrameChunk


def frame_to_chunks(
    image: NDArray[np.uint8],
    *,
    sender: str,
    seq: int,
    step: int,
    time_s: float,
    frame_id: int,
    max_jpeg_bytes: int,
    camera: CameraState | None = None,
    quality: int = 80,
) -> list[FrameChunk]:
    """Cut ``image`` into horizontal stripes whose JPEGs are at most ``max_jpeg_bytes`` each.

    Stripe height halves until every stripe fits; ``ValueError`` if one row does not fit.
    ``camera`` is the sender's pose for the receiver's back-projection (zeros if not given).
    """
    cam = camera if camera is not None else CameraState(0.0, 0.0, 0.0, 0.0, 0.0)
    height, width = image.shape[:2]
    rows = height
    while True:
        stripes = []
        for r0 in range(0, height, rows):
            ok, buf = cv2.imencode(
                ".jpg", image[r0 : r0 + rows], [cv2.IMWRITE_JPEG_QUALITY, quality]
            )
            if not ok:
                raise ValueError("JPEG encoding failed")
            stripes.append((r0, min(r0 + rows, height), buf.tobytes()))
        if all(len(s[2]) <= max_jpeg_bytes for s in stripes):
            break
        if rows == 1:
            raise ValueError(f"one image row needs more than {max_jpeg_bytes} bytes of JPEG")
        rows = math.ceil(rows / 2)
    return [
        FrameChunk(
            sender,
            seq + i,
            step,
            time_s,
            frame_id,
            cam,
            i,
            len(stripes),
            r0,
            r1,
            width,
            height,
            jpeg,
        )
        for i, (r0, r1, jpeg) in enumerate(stripes)
    ]


def assemble_frame(
    chunks: list[FrameChunk], height_px: int, width_px: int, channels: int = 3
) -> tuple[NDArray[np.uint8], NDArray[np.bool_]]:
    """The frame from the chunks that arrived (zeros elsewhere) and the mask of rows received."""
    shape = (height_px, width_px, channels) if channels > 1 else (height_px, width_px)
    image = np.zeros(shape, dtype=np.uint8)
    mask = np.zeros(height_px, dtype=bool)
    flag = cv2.IMREAD_COLOR if channels > 1 else cv2.IMREAD_GRAYSCALE
    for c in chunks:
        stripe = cv2.imdecode(np.frombuffer(c.jpeg, dtype=np.uint8), flag)
        r0, r1 = max(0, c.row_start), min(height_px, c.row_stop)
        if stripe is None or r1 <= r0 or stripe.shape[0] != c.row_stop - c.row_start:
            continue
        if stripe.shape[1] != width_px:
            continue
        image[r0:r1] = stripe[: r1 - r0]
        mask[r0:r1] = True
    return image, mask
