"""The work between the detector's network calls, in numpy for the whole batch at once.

The ONNX Runtime backend's path (``centernet.TinyCenterNetDetector`` with ``backend="onnx"``):
images to network input, decoding the dense maps, cutting the refiner's windows (bilinear, as
``refine.crop_windows_batch`` samples them with ``grid_sample``) and turning the refiner's
outputs into boxes and scores, every window of every image in one set of array operations; only
the NMS stays per image. No torch: the arithmetic is ``centernet.decode`` and
``refine.refine_batch``'s, in float32 as there (the boxes agree to float rounding; a crop sample
on an exact half 8-bit level may round the other way).
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import numpy as np

from agents.perception.blur import blur_centre_shift_px
from agents.perception.detector import Detections
from agents.perception.refine import (
    CROP_COLS,
    CROP_ROWS,
    MAX_HEIGHT_PX,
    RESCORE_WEIGHT,
    blur_feature,
    from_window,
    windows_px,
)

STRIDE = 4  # centernet.STRIDE (kept in step: tests/test_detector_onnx.py)
TOP_K = 128  # centernet.TOP_K

# the R, G, B bytes of a ``pixels_u32`` value viewed as four uint8
_RGB = slice(0, 3) if sys.byteorder == "little" else slice(3, 0, -1)
CROP_SHAPE = (CROP_ROWS, CROP_COLS)  # samples of a window, rows x columns
# crops + blur features -> (n, 5) refiner outputs
RefinerRun = Callable[[np.ndarray, np.ndarray], np.ndarray]


def to_input(batch: np.ndarray) -> np.ndarray:
    """(B, H, W, 3) uint8 -> (B, 3, H', W') float32 in [0, 1], zero-padded to multiples of 8
    (``centernet.to_tensor``'s values; ``kernels.to_input_into``)."""
    from agents.perception.kernels import to_input_into

    b, h, w, _ = batch.shape
    ph, pw = (-h) % 8, (-w) % 8
    x = np.zeros((b, 3, h + ph, w + pw), np.float32)
    to_input_into(np.ascontiguousarray(batch, np.uint8), x)
    return x


def to_input_numpy(batch: np.ndarray) -> np.ndarray:
    """``to_input`` in numpy (the reference the compiled kernel is held to)."""
    b, h, w, _ = batch.shape
    ph, pw = (-h) % 8, (-w) % 8
    x = np.zeros((b, 3, h + ph, w + pw), np.float32)
    np.divide(batch.transpose(0, 3, 1, 2), np.float32(255.0), out=x[:, :, :h, :w], dtype=np.float32)
    return x


def nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """``detector.nms_xyxy`` (the same kept indices, highest score first) by the compiled
    ``kernels.nms_keep``: no (n, n) IoU matrix, the GIL released."""
    from agents.perception.kernels import nms_keep

    order = np.argsort(-np.asarray(scores), kind="stable")
    if order.size <= 1:
        return order.astype(np.int64)
    b = np.ascontiguousarray(boxes, np.float64).reshape(-1, 4)
    return order[nms_keep(b, order.astype(np.int64), float(iou_threshold))]


def decode_boxes(out: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Dense maps (B, 5, h, w) -> the top ``TOP_K`` cells' boxes (B, k, 4) in px (clipped to
    the image) and scores (B, k), highest first (``centernet.decode`` without peak picking)."""
    b, _, hh, ww = out.shape
    heat = (1.0 / (1.0 + np.exp(-out[:, 0].reshape(b, -1)))).astype(np.float32)
    k = min(TOP_K, hh * ww)
    idx = (
        np.argpartition(-heat, k - 1, axis=1)[:, :k]
        if k < hh * ww
        else np.tile(np.arange(hh * ww), (b, 1))
    )
    part = np.take_along_axis(heat, idx, 1)
    order = np.argsort(-part, axis=1, kind="stable")
    idx = np.take_along_axis(idx, order, 1)
    scores = np.take_along_axis(part, order, 1)
    maps = out[:, 1:5].reshape(b, 4, -1)
    picked = np.take_along_axis(maps, idx[:, None, :], 2)  # (b, 4, k)
    lw, lh = picked[:, 0].clip(-3, 6), picked[:, 1].clip(-3, 6)
    cx = ((idx % ww).astype(np.float32) + picked[:, 2]) * np.float32(STRIDE)
    cy = ((idx // ww).astype(np.float32) + picked[:, 3]) * np.float32(STRIDE)
    bw, bh = np.exp(lw) * np.float32(STRIDE), np.exp(lh) * np.float32(STRIDE)
    half_w, half_h = bw / np.float32(2), bh / np.float32(2)
    boxes = np.stack([cx - half_w, cy - half_h, cx + half_w, cy + half_h], 2).astype(np.float32)
    boxes[..., [0, 2]] = boxes[..., [0, 2]].clip(0, width - 1)
    boxes[..., [1, 3]] = boxes[..., [1, 3]].clip(0, height - 1)
    return boxes, scores


def decode(
    out: np.ndarray, score_threshold: float, nms_iou: float, height: int, width: int
) -> list[Detections]:
    """``decode_boxes``, then per image the boxes at or above the threshold through NMS."""
    boxes, scores = decode_boxes(out, height, width)
    results = []
    for bx, sc in zip(boxes, scores, strict=True):
        keep = sc >= score_threshold
        if not keep.any():
            results.append(Detections.empty())
            continue
        bx, sc = bx[keep], sc[keep]
        kept = nms(bx, sc, nms_iou)
        results.append(Detections(bx[kept], sc[kept], np.zeros(kept.size, np.int64)))
    return results


def crop_windows(images: np.ndarray, image_index: np.ndarray, win: np.ndarray) -> np.ndarray:
    """Bilinear samples of windows from uint8 images (``crop_windows_numpy``'s values, by the
    compiled ``kernels.crop_windows_into``).

    Args:
        images: (B, H, W, 3) uint8.
        image_index: (n,) the image of each window.
        win: (n, 4) windows, centre x, centre y, width, height in px (``refine.windows_px``).

    Returns:
        (n, 3, R, C) float32 crops rounded to 8-bit levels.
    """
    from agents.perception.kernels import crop_windows_into

    n = int(win.shape[0])
    out = np.empty((n, 3, CROP_ROWS, CROP_COLS), np.float32)
    index = np.ascontiguousarray(image_index, np.int64)
    win = np.ascontiguousarray(win, np.float32)
    # the compiled loop reads pixels unchecked: refuse what would take it out of the images
    if n and not (np.isfinite(win).all() and index.min() >= 0 and index.max() < len(images)):
        raise ValueError("crop windows must be finite and name images of the batch")
    if n:
        crop_windows_into(
            np.ascontiguousarray(images, np.uint8),
            index,
            win,
            _SAMPLE_ROWS,
            _SAMPLE_COLS,
            out,
        )
    return out


# window sample offsets in window units (pixel k of a crop at (k + 0.5) / size - 0.5)
_SAMPLE_ROWS = (np.arange(CROP_ROWS, dtype=np.float32) + 0.5) / CROP_ROWS - 0.5
_SAMPLE_COLS = (np.arange(CROP_COLS, dtype=np.float32) + 0.5) / CROP_COLS - 0.5


def crop_windows_numpy(
    images: np.ndarray, image_index: np.ndarray, win: np.ndarray, pixels: np.ndarray | None = None
) -> np.ndarray:
    """Bilinear samples of windows from uint8 images, all at once, in numpy (the reference
    ``crop_windows`` is held to).

    Args:
        images: (B, H, W, 3) uint8.
        pixels: ``pixels_u32(images)`` where already made (the cascade's passes share it).
        image_index: (n,) the image of each window.
        win: (n, 4) windows, centre x, centre y, width, height in px (``refine.windows_px``).

    Returns:
        (n, 3, R, C) float32 crops rounded to 8-bit levels (``refine.crop_windows_batch``'s:
        pixel k at coordinate k, samples outside the image repeat the border).
    """
    _, h, w, _ = images.shape
    n = int(win.shape[0])
    if n == 0:
        return np.zeros((0, 3, CROP_ROWS, CROP_COLS), np.float32)
    win = np.asarray(win, np.float32)
    ys = (np.arange(CROP_ROWS, dtype=np.float32) + 0.5) / CROP_ROWS - 0.5
    xs = (np.arange(CROP_COLS, dtype=np.float32) + 0.5) / CROP_COLS - 0.5
    py = (win[:, 1:2] + ys[None] * win[:, 3:4]).clip(0, h - 1)  # (n, R)
    px = (win[:, 0:1] + xs[None] * win[:, 2:3]).clip(0, w - 1)  # (n, C)
    y0f, x0f = np.floor(py), np.floor(px)
    fy, fx = (py - y0f)[:, :, None, None], (px - x0f)[:, None, :, None]
    y0, x0 = y0f.astype(np.intp), x0f.astype(np.intp)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    # each pixel's three bytes (and one of padding) as one uint32: one take per corner
    flat = pixels_u32(images) if pixels is None else pixels
    row = np.asarray(image_index, np.intp)[:, None] * h
    ra, rb = ((row + y0) * w)[:, :, None], ((row + y1) * w)[:, :, None]
    ca, cb = x0[:, None, :], x1[:, None, :]

    def corner(r: np.ndarray, c: np.ndarray) -> np.ndarray:
        return flat.take(r + c).view(np.uint8).reshape(n, CROP_ROWS, CROP_COLS, 4)[..., _RGB]

    nw, ne = corner(ra, ca).astype(np.float32), corner(ra, cb).astype(np.float32)
    sw, se = corner(rb, ca).astype(np.float32), corner(rb, cb).astype(np.float32)
    gx = np.float32(1.0) - fx
    gy = np.float32(1.0) - fy
    # grid_sample's weighting (bilinear, each corner by its area), in the same order
    v = nw * (gy * gx)
    v += ne * (gy * fx)
    v += sw * (fy * gx)
    v += se * (fy * fx)  # (n, R, C, 3), 0..255
    out = np.rint(v, out=v)
    out /= np.float32(255.0)
    return np.ascontiguousarray(out.transpose(0, 3, 1, 2))


def pixels_u32(images: np.ndarray) -> np.ndarray:
    """(B, H, W, 3) uint8 -> (B * H * W,) uint32, each pixel's bytes R, G, B, 0."""
    flat = np.asarray(images, np.uint8).reshape(-1, 3)
    out = flat[:, 0].astype(np.uint32)
    out |= flat[:, 1].astype(np.uint32) << 8
    out |= flat[:, 2].astype(np.uint32) << 16
    return out


def refine_pass(
    run: RefinerRun,
    images: np.ndarray,
    boxes: list[np.ndarray],
    scores: list[np.ndarray],
    base: list[np.ndarray],
    blur_px: np.ndarray,
    blur_input: bool,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """One refiner pass over every box shorter than ``MAX_HEIGHT_PX`` of a batch
    (``refine.refine_batch``), the windows of all images in one array.

    Args:
        run: the refiner: crops (n, 3, R, C) and blur features (n,) -> (n, 5).
        images: (B, H, W, 3) uint8.
        boxes, scores: per image (n_i, 4) px and (n_i,).
        base: per image the scores a refined box's new score is computed from.
        blur_px: (B,) each image's blur kernel length (px), used where ``blur_input``.
        blur_input: whether the refiner takes the blur (else windows as for a sharp frame).

    Returns:
        Per image the new boxes and scores (copies; taller boxes unchanged).
    """
    _, h, w, _ = images.shape
    counts = [len(b) for b in boxes]
    if not sum(counts):
        return [b.astype(np.float32, copy=True) for b in boxes], [
            s.astype(np.float32, copy=True) for s in scores
        ]
    allb = np.concatenate(boxes).astype(np.float32).reshape(-1, 4)
    alls = np.concatenate(scores).astype(np.float32)
    allbase = np.concatenate(base).astype(np.float64)
    img = np.repeat(np.arange(len(boxes)), counts)
    sel = np.flatnonzero((allb[:, 3] - allb[:, 1]) < MAX_HEIGHT_PX)
    if sel.size:
        kb = (
            np.asarray(blur_px, np.float32)[img[sel]]
            if blur_input
            else np.ones(sel.size, np.float32)
        )
        win = windows_px(allb[sel], kb)
        feats = blur_feature(win, kb) if blur_input else np.zeros(sel.size, np.float32)
        o = run(crop_windows(images, img[sel], win), feats)
        new = from_window(o[:, :4], win)
        if blur_input:
            new[:, [0, 2]] -= blur_centre_shift_px(kb)[:, None]
        new[:, [0, 2]] = new[:, [0, 2]].clip(0, w - 1)
        new[:, [1, 3]] = new[:, [1, 3]].clip(0, h - 1)
        bad = (new[:, 2] <= new[:, 0]) | (new[:, 3] <= new[:, 1])  # inside out: keep the old
        new[bad] = allb[sel][bad]
        p = 1.0 / (1.0 + np.exp(-o[:, 4].astype(np.float64)))
        allb[sel] = new
        alls[sel] = (allbase[sel] ** (1.0 - RESCORE_WEIGHT) * p**RESCORE_WEIGHT).astype(np.float32)
    cuts = np.cumsum(counts)[:-1]
    return np.split(allb, cuts), np.split(alls, cuts)


def refine_cascade(
    run: RefinerRun,
    images: np.ndarray,
    boxes: list[np.ndarray],
    scores: list[np.ndarray],
    blur_px: np.ndarray,
    blur_input: bool,
    passes: int,
    between_nms_iou: float,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``refine.refine_cascade`` on numpy images: ``passes`` of ``refine_pass``, each from the
    dense scores, with NMS at ``between_nms_iou`` in the dense scores' order between passes."""
    dense = [np.asarray(s, np.float32) for s in scores]
    boxes, new = refine_pass(run, images, boxes, dense, dense, blur_px, blur_input)
    for _ in range(passes - 1):
        keep = [nms(b, s, between_nms_iou) for b, s in zip(boxes, dense, strict=True)]
        boxes = [b[k] for b, k in zip(boxes, keep, strict=True)]
        dense = [s[k] for s, k in zip(dense, keep, strict=True)]
        new = [s[k] for s, k in zip(new, keep, strict=True)]
        boxes, new = refine_pass(run, images, boxes, new, dense, blur_px, blur_input)
    return boxes, new
