"""The length of a frame's horizontal motion blur, estimated from its pixels.

mavsim's camera smears each frame with a horizontal box filter of ``k`` px (the paper's motion
blur length, rounded). Then the horizontal derivative of every row is the difference of two
copies of the sharp image's derivative ``k`` px apart, and its autocorrelation has a negative
dip at lag ``k`` (Yitzhaky and Kopeika's blur identification). Sensor noise, added after the
blur, moves only lags 0 and 1. ``estimate_blur_px`` averages each row's autocorrelation over
its power, takes the deepest dip at lags 2..``MAX_BLUR_PX`` and calls the frame sharp (1) where
no dip is deeper than ``DIP_THRESHOLD``.

The detector uses this only where the camera's own blur (speed x exposure, metadata every
vehicle has) is not given. On evaluation seeds 0-11 (120 frames each) the estimate was exact
for 91 % of clear frames, 88 % in 100 m fog and 78 % in 50 m fog, and for 85 % of the default
scene's frames (80 m fog, 3-4 px). In clear weather and at 100 m most misses call a sharp frame
blurred by 2-4 px; at 50 m most get the length wrong or miss a blur.
"""

from __future__ import annotations

import numpy as np
import scipy.fft

MAX_BLUR_PX = 16  # longest blur looked for (px); the default camera's is about 11 at 12 ms
DIP_THRESHOLD = 0.07  # a dip shallower than this fraction of lag 0 is no blur
MIN_ROW_POWER = 1e-3  # rows flatter than this (grey levels^2 per pixel) are left out
ROW_STEP = 2  # every other row (the estimate is as good, in half the time)


def estimate_blur_px(images: np.ndarray) -> np.ndarray:
    """Horizontal box-blur length of each frame.

    Args:
        images: (B, H, W, 3) uint8 frames, W > ``MAX_BLUR_PX`` + 1.

    Returns:
        (B,) int64 blur lengths in px, 1 for a sharp frame. Each frame's estimate depends on
        its own pixels only (not on the batch).
    """
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must be (B, H, W, 3), got shape {images.shape}")
    b, _, w, _ = images.shape
    if w <= MAX_BLUR_PX + 1:
        return np.ones(b, np.int64)
    grey = images[:, ::ROW_STEP].astype(np.float32).mean(-1)
    gx = np.diff(grey, axis=2)  # (B, rows, W - 1)
    n = gx.shape[2]
    # zero-padded to at least n + MAX_BLUR_PX: a linear, not circular, correlation
    size = scipy.fft.next_fast_len(n + MAX_BLUR_PX + 1, real=True)
    spec = scipy.fft.rfft(gx, n=size, axis=2)
    power = spec.real**2 + spec.imag**2
    ac = scipy.fft.irfft(power, n=size, axis=2)[:, :, : MAX_BLUR_PX + 1].astype(np.float64)
    ac /= n - np.arange(MAX_BLUR_PX + 1)  # mean product per overlapping pair, (B, rows, lags)
    # each row normalised by its own power: rows of fine texture (where the dip shows) count as
    # much as the few with strong edges (lane markings: a dip at their width, not the blur's)
    r0 = ac[:, :, :1]
    live = r0 > MIN_ROW_POWER
    rows = np.maximum(live.sum(1), 1)
    dips = (np.where(live, ac / np.maximum(r0, MIN_ROW_POWER), 0.0).sum(1) / rows)[:, 2:]
    lag = dips.argmin(1) + 2
    return np.where(dips.min(1) < -DIP_THRESHOLD, lag, 1).astype(np.int64)


def blur_centre_shift_px(blur_px: np.ndarray) -> np.ndarray:
    """How far right of the sharp figure its blurred smear is centred (px).

    OpenCV's box filter of even length ``k`` averages ``k / 2`` px to the left and ``k / 2 - 1``
    to the right, so the smear sits half a pixel to the right; odd lengths are centred.
    """
    k = np.asarray(blur_px)
    return np.where((k > 1) & (k % 2 == 0), 0.5, 0.0).astype(np.float32)
