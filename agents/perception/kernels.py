"""Compiled (numba, ``nogil``) loops of the ONNX Runtime path's glue (``glue.py``).

Each kernel does, element for element, the float32 (or float64) arithmetic of the numpy code it
replaces, in the same order and without ``fastmath``, so it gives the same values bit for bit
(``tests/test_detector_onnx.py`` holds them to the numpy versions). They release the GIL: the
detector's worker threads run them side by side.

- ``to_input_into``: uint8 (B, H, W, 3) -> float32 (B, 3, H', W') divided by 255.
- ``crop_windows_into``: the refiner's bilinear window samples, straight from the uint8 images.
- ``nms_keep``: greedy NMS (``detector.nms_xyxy``) without the (n, n) IoU matrix.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def to_input_into(batch, out):  # pragma: no cover - compiled
    """out[b, c, y, x] = float32(batch[b, y, x, c]) / 255 (out zeroed beyond the image)."""
    b_n, h, w, _ = batch.shape
    d = np.float32(255.0)
    for b in range(b_n):
        for c in range(3):
            for y in range(h):
                for x in range(w):
                    out[b, c, y, x] = np.float32(batch[b, y, x, c]) / d


@njit(cache=True, nogil=True)
def crop_windows_into(images, image_index, win, ys, xs, out):  # pragma: no cover - compiled
    """Bilinear samples of windows (centre x, centre y, width, height px) from uint8 images.

    ``ys`` (R,) and ``xs`` (C,) are the sample offsets in window units; ``out`` (n, 3, R, C)
    float32 gets each sample rounded to an 8-bit level over 255 (``glue.crop_windows``'s
    arithmetic: coordinates clipped to the image, corner weights gy * gx, gy * fx, fy * gx,
    fy * fx summed in that order).
    """
    _, h, w, _ = images.shape
    n = win.shape[0]
    rows, cols = ys.shape[0], xs.shape[0]
    hi_y, hi_x = np.float32(h - 1), np.float32(w - 1)
    zero, one, d = np.float32(0.0), np.float32(1.0), np.float32(255.0)
    for i in range(n):
        img = image_index[i]
        cx, cy, ww, wh = win[i, 0], win[i, 1], win[i, 2], win[i, 3]
        for r in range(rows):
            py = cy + ys[r] * wh
            py = min(max(py, zero), hi_y)
            y0 = int(py)  # py >= 0: truncation is floor
            fy = py - np.float32(y0)
            y1 = min(y0 + 1, h - 1)
            gy = one - fy
            for k in range(cols):
                px = cx + xs[k] * ww
                px = min(max(px, zero), hi_x)
                x0 = int(px)
                fx = px - np.float32(x0)
                x1 = min(x0 + 1, w - 1)
                gx = one - fx
                w_nw, w_ne = gy * gx, gy * fx
                w_sw, w_se = fy * gx, fy * fx
                for c in range(3):
                    v = np.float32(images[img, y0, x0, c]) * w_nw
                    v += np.float32(images[img, y0, x1, c]) * w_ne
                    v += np.float32(images[img, y1, x0, c]) * w_sw
                    v += np.float32(images[img, y1, x1, c]) * w_se
                    out[i, c, r, k] = np.float32(np.rint(v)) / d


@njit(cache=True, nogil=True)
def nms_keep(boxes, order, iou_threshold):  # pragma: no cover - compiled
    """Greedy NMS over boxes (n, 4) float64 visited in ``order`` (indices, best first): the
    kept positions in ``order`` (``detector.nms_xyxy``: a kept box suppresses every later box
    whose IoU with it, computed as ``detector.box_iou`` does, exceeds the threshold)."""
    n = order.shape[0]
    alive = np.ones(n, np.bool_)
    keep = np.empty(n, np.int64)
    m = 0
    for a in range(n):
        if not alive[a]:
            continue
        keep[m] = a
        m += 1
        i = order[a]
        ax1, ay1, ax2, ay2 = boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3]
        area_a = (ax2 - ax1) * (ay2 - ay1)
        for b in range(a + 1, n):
            if not alive[b]:
                continue
            j = order[b]
            bx1, by1, bx2, by2 = boxes[j, 0], boxes[j, 1], boxes[j, 2], boxes[j, 3]
            iw = min(ax2, bx2) - max(ax1, bx1)
            ih = min(ay2, by2) - max(ay1, by1)
            inter = max(iw, 0.0) * max(ih, 0.0)
            union = area_a + (bx2 - bx1) * (by2 - by1) - inter
            iou = inter / max(union, 1e-12) if union > 0 else 0.0
            if iou > iou_threshold:
                alive[b] = False
    return keep[:m]
