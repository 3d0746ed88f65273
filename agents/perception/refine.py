"""Second-stage box refinement: each small detection re-read from the image at native resolution.

TinyCenterNet places boxes from stride-4 cells: a pedestrian 50 m away is 2.8 x 9 px, so its
box must be right to about 1 px for IoU 0.5, and at 30-60 m the dense head's best box missed
that for a third of the pedestrians (validation seeds 100-111). ``BoxRefiner`` is a small CNN
that sees a window around each detection sampled from the image (``CROP_ROWS`` x ``CROP_COLS``
samples, finer than the pixels for small boxes), regresses the pedestrian's box in window units
and a score: for weights trained with ``RefinerConfig.score_target="iou"`` (the shipped ones)
the IoU it expects its box to have with a pedestrian (0 without one), for older ones the
probability that the window holds one. The refined score is the geometric mean of the
detector's score and that one.

Boxes at least ``MAX_HEIGHT_PX`` tall are kept as they are. Crops run through the refiner in
chunks of ``CHUNK`` (zero-padded), so a box's result does not depend on how many other boxes a
batch holds (distributed runs give the same boxes as one process).
"""

from __future__ import annotations

import copy
from concurrent.futures import Executor

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from agents.perception.blur import blur_centre_shift_px
from agents.perception.detector import nms_xyxy
from agents.perception.layers import (
    TransposedLinear,
    conv_bn_relu,
    fold_batchnorm,
    one_intra_op_thread,
)

CROP_ROWS = 32  # window samples, rows
CROP_COLS = 16  # window samples, columns
WINDOW_SCALE = 1.6  # window height = WINDOW_SCALE x box height + WINDOW_PAD_PX
WINDOW_PAD_PX = 6.0
WINDOW_ASPECT = 0.5  # window width / height (before a blurred frame widens it)
MIN_BOX_HEIGHT_PX = 2.0  # a degenerate box gets a window of at least this height's size
MAX_HEIGHT_PX = 48.0  # taller boxes are not refined (their stride-4 error is small in IoU)
CHUNK = 16  # crops per refiner call (fixed shape: results do not depend on the batch)
RESCORE_WEIGHT = 0.5  # refined score = score^(1 - w) * p^w
# passes of the refiner over each box (``refine_cascade``): the second reads a window centred
# on the first's box. Validation seeds 100-111, clear, AP50 within 60 m: the default 0.877 ->
# 0.892, balanced 0.855 -> 0.872; a third pass gave less than two (0.881, 0.861; tried without
# the NMS between passes)
REFINE_PASSES = 2
DEFAULT_WIDTH = 16


class BoxRefiner(nn.Module):
    """Window crops (n, 3, CROP_ROWS, CROP_COLS) in [0, 1] -> (n, 5): box x1, y1, x2, y2 in
    window units (window centre 0, window size 1) and a score logit (the expected IoU of that
    box with a pedestrian, or the pedestrian's presence: ``RefinerConfig.score_target``).

    With ``blur_input`` the hidden layer also sees each window's motion blur as a fraction of
    its width (``blur_feature``): the smear of a figure ``w`` px wide is ``w + k - 1`` px wide,
    and knowing ``k`` tells the two apart.
    """

    def __init__(self, width: int = DEFAULT_WIDTH, blur_input: bool = False) -> None:
        super().__init__()
        c = int(width)
        self.width = c
        self.blur_input = bool(blur_input)
        self.features = nn.Sequential(
            conv_bn_relu(3, c),
            conv_bn_relu(c, 2 * c, 2),
            conv_bn_relu(2 * c, 2 * c),
            conv_bn_relu(2 * c, 4 * c, 2),
        )
        n_in = 4 * c * (CROP_ROWS // 4) * (CROP_COLS // 4) + int(self.blur_input)
        self.fc = nn.Sequential(
            nn.Flatten(),
            nn.Linear(n_in, 128),
            nn.ReLU(inplace=True),
            nn.Linear(128, 5),
        )

    def forward(self, x: torch.Tensor, blur: torch.Tensor | None = None) -> torch.Tensor:
        h = self.fc[0](self.features(x))
        if self.blur_input:
            if blur is None:
                raise ValueError("this refiner takes each window's blur feature (blur=...)")
            h = torch.cat([h, blur.reshape(-1, 1).to(h.dtype)], 1)
        return self.fc[1:](h)


def blur_feature(win: np.ndarray, blur_px: np.ndarray) -> np.ndarray:
    """(n,) the refiner's blur input: the smear's extra width ``k - 1`` over the window width."""
    return (np.maximum(np.asarray(blur_px, np.float32) - 1.0, 0.0) / win[:, 2]).astype(np.float32)


def windows_px(boxes: np.ndarray, blur_px: np.ndarray | float = 1.0) -> np.ndarray:
    """(n, 4) boxes x1, y1, x2, y2 -> (n, 4) windows: centre x, centre y, width, height (px).

    A frame blurred ``k`` px (``agents.perception.blur``) widens its windows by ``k - 1`` px,
    the extra width of a smear over its figure.
    """
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    cx = 0.5 * (boxes[:, 0] + boxes[:, 2])
    cy = 0.5 * (boxes[:, 1] + boxes[:, 3])
    h = np.maximum(boxes[:, 3] - boxes[:, 1], MIN_BOX_HEIGHT_PX)
    wh = WINDOW_SCALE * h + WINDOW_PAD_PX
    extra = np.maximum(np.asarray(blur_px, np.float32) - 1.0, 0.0)
    ww = wh * WINDOW_ASPECT + extra
    return np.stack([cx, cy, ww, wh], 1).astype(np.float32)


def to_window(boxes: np.ndarray, win: np.ndarray) -> np.ndarray:
    """Boxes in px -> window units (the window's centre at 0, its width and height 1)."""
    x = (boxes[:, [0, 2]] - win[:, :1]) / win[:, 2:3]
    y = (boxes[:, [1, 3]] - win[:, 1:2]) / win[:, 3:4]
    return np.stack([x[:, 0], y[:, 0], x[:, 1], y[:, 1]], 1).astype(np.float32)


def from_window(t: np.ndarray, win: np.ndarray) -> np.ndarray:
    """Inverse of ``to_window``."""
    x = win[:, :1] + t[:, [0, 2]] * win[:, 2:3]
    y = win[:, 1:2] + t[:, [1, 3]] * win[:, 3:4]
    return np.stack([x[:, 0], y[:, 0], x[:, 1], y[:, 1]], 1).astype(np.float32)


def _grid(win: np.ndarray, h: int, w: int) -> torch.Tensor:
    """(n, 4) windows -> (n * R, C, 2) grid_sample coordinates in an H x W image."""
    n = int(win.shape[0])
    wt = torch.from_numpy(np.ascontiguousarray(win, np.float32))
    ys = (torch.arange(CROP_ROWS, dtype=torch.float32) + 0.5) / CROP_ROWS - 0.5
    xs = (torch.arange(CROP_COLS, dtype=torch.float32) + 0.5) / CROP_COLS - 0.5
    py = wt[:, 1:2] + ys[None] * wt[:, 3:4]  # (n, R) px
    px = wt[:, 0:1] + xs[None] * wt[:, 2:3]  # (n, C) px
    gy = 2.0 * py / max(h - 1, 1) - 1.0
    gx = 2.0 * px / max(w - 1, 1) - 1.0
    return torch.stack(
        [
            gx[:, None, :].expand(n, CROP_ROWS, CROP_COLS),
            gy[:, :, None].expand(n, CROP_ROWS, CROP_COLS),
        ],
        -1,
    ).reshape(n * CROP_ROWS, CROP_COLS, 2)


def crop_windows_batch(images: torch.Tensor, wins: list[np.ndarray]) -> torch.Tensor:
    """Bilinear samples of each image's windows, one ``grid_sample`` per image that has any.

    Args:
        images: (B, 3, H, W) float in [0, 1].
        wins: per image (n_i, 4) windows (``windows_px``).

    Returns:
        (sum n_i, 3, R, C) crops, image by image. Pixel k sits at coordinate k (the boxes'
        convention); samples outside the image repeat the border; values are rounded to 8-bit
        levels, in training and in use alike.
    """
    _, _, h, w = images.shape
    counts = [int(x.shape[0]) for x in wins]
    if not any(counts):
        return torch.zeros((0, 3, CROP_ROWS, CROP_COLS))
    # every window's samples at once (the same arithmetic per window), then image by image:
    # one call per image samples only its own windows (a batch padded to the most windows
    # of any image sampled 2x as much, for the same values bit for bit)
    rows = _grid(np.concatenate([x for x in wins if x.shape[0]]), h, w)
    images = images.float()
    parts = []
    start = 0
    for i, n in enumerate(counts):
        if not n:
            continue
        grid = rows[start : start + n * CROP_ROWS][None]
        start += n * CROP_ROWS
        out = F.grid_sample(
            images[i : i + 1], grid, mode="bilinear", padding_mode="border", align_corners=True
        )  # (1, 3, n * R, C)
        parts.append(out.reshape(3, n, CROP_ROWS, CROP_COLS).transpose(0, 1))
    crops = torch.cat(parts)
    return crops.mul(255.0).round_().div_(255.0).contiguous()


def crop_windows(image: torch.Tensor, win: np.ndarray) -> torch.Tensor:
    """``crop_windows_batch`` for one (3, H, W) image: (n, 3, R, C) crops."""
    return crop_windows_batch(image[None], [win])


def run_refiner(
    refiner: BoxRefiner,
    crops: torch.Tensor,
    pool: Executor | None = None,
    blur: np.ndarray | None = None,
) -> np.ndarray:
    """(n, 3, R, C) crops -> (n, 5) outputs, ``CHUNK`` crops per call (zero-padded).

    With ``pool`` (a thread pool), the chunks run side by side, each on one intra-op thread:
    the outputs are the same bit for bit (each chunk's arithmetic does not change). ``blur``:
    the (n,) ``blur_feature`` of each crop, for a refiner with ``blur_input``.
    """
    n = int(crops.shape[0])
    feat = torch.zeros(n) if blur is None else torch.from_numpy(np.asarray(blur, np.float32))
    parts = []
    for i in range(0, n, CHUNK):
        part, f = crops[i : i + CHUNK], feat[i : i + CHUNK]
        k = int(part.shape[0])
        if k < CHUNK:
            part = torch.cat([part, part.new_zeros((CHUNK - k, *part.shape[1:]))])
            f = torch.cat([f, f.new_zeros(CHUNK - k)])
        parts.append((part.contiguous(memory_format=torch.channels_last), f, k))
    if not parts:
        return np.zeros((0, 5), np.float32)

    def one(part_k: tuple[torch.Tensor, torch.Tensor, int]) -> torch.Tensor:
        with torch.inference_mode():  # thread-local: entered in the worker
            return refiner(part_k[0], part_k[1])[: part_k[2]].float()

    # one intra-op thread: with two, oneDNN's sums for these small layers came out in another
    # order (a box 1e-6 off), and a distributed worker (one thread) must give the same boxes
    with one_intra_op_thread():
        if pool is not None and len(parts) > 1:
            outs = list(pool.map(one, parts))
        else:
            outs = [one(p) for p in parts]
    return torch.cat(outs).numpy()


def refine_batch(
    refiner: BoxRefiner,
    images: torch.Tensor,
    boxes: list[np.ndarray],
    scores: list[np.ndarray],
    height: int,
    width: int,
    pool: Executor | None = None,
    blur_px: np.ndarray | None = None,
    rescore_from: list[np.ndarray] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Refine the boxes shorter than ``MAX_HEIGHT_PX`` of a batch of images; rescore them.

    Args:
        refiner: the trained refiner (eval mode).
        images: (B, 3, H', W') float in [0, 1] (H' >= H, W' >= W: padding is cut off).
        boxes: per image (n, 4) x1, y1, x2, y2 in px; scores: per image (n,).
        height, width: the images' size H, W before padding (px).
        pool: threads to run the refiner's chunks side by side (``run_refiner``).
        blur_px: (B,) each image's blur kernel length in px (``blur_kernel_px`` of the
            camera's blur, or ``estimate_blur_px``), for a refiner with ``blur_input``
            (required there; ignored by one without).
        rescore_from: per image (n,) the scores a refined box's new score is computed from
            (``RESCORE_WEIGHT``), where they are not ``scores`` (``refine_cascade``: the dense
            scores, in every pass). None: ``scores``.

    Returns:
        Per image the new boxes (clipped to the image) and scores; taller boxes unchanged.
    """
    h, w = int(height), int(width)
    boxes = [b.astype(np.float32, copy=True) for b in boxes]
    base = [np.asarray(s, np.float32) for s in (scores if rescore_from is None else rescore_from)]
    scores = [s.astype(np.float32, copy=True) for s in scores]
    small = [(b[:, 3] - b[:, 1]) < MAX_HEIGHT_PX for b in boxes]
    if refiner.blur_input:
        if blur_px is None or len(blur_px) != len(boxes):
            raise ValueError("this refiner needs blur_px: one blur length per image")
        blur = np.asarray(blur_px, np.float32)
    else:
        blur = np.ones(len(boxes), np.float32)  # windows as the refiner was trained on
    wins = [windows_px(b[m], k) for b, m, k in zip(boxes, small, blur, strict=True)]
    if not any(len(win) for win in wins):
        return boxes, scores
    feats = (
        np.concatenate([blur_feature(win, k) for win, k in zip(wins, blur, strict=True)])
        if refiner.blur_input
        else None
    )
    crops = crop_windows_batch(images[:, :, :h, :w], wins)
    out = run_refiner(refiner, crops, pool, feats)
    k = 0
    for b, s, s_in, m, win, kb in zip(boxes, scores, base, small, wins, blur, strict=True):
        n = len(win)
        if not n:
            continue
        o, k = out[k : k + n], k + n
        new = from_window(o[:, :4], win)
        # the refiner places the smear's box; the figure sits half a pixel left of an even one
        new[:, [0, 2]] -= float(blur_centre_shift_px(kb)) if refiner.blur_input else 0.0
        new[:, [0, 2]] = new[:, [0, 2]].clip(0, w - 1)
        new[:, [1, 3]] = new[:, [1, 3]].clip(0, h - 1)
        bad = (new[:, 2] <= new[:, 0]) | (new[:, 3] <= new[:, 1])  # inside out: keep the old
        new[bad] = b[m][bad]
        p = 1.0 / (1.0 + np.exp(-o[:, 4].astype(np.float64)))
        b[m] = new
        s[m] = (s_in[m].astype(np.float64) ** (1.0 - RESCORE_WEIGHT) * p**RESCORE_WEIGHT).astype(
            np.float32
        )
    return boxes, scores


def refine_cascade(
    refiner: BoxRefiner,
    images: torch.Tensor,
    boxes: list[np.ndarray],
    scores: list[np.ndarray],
    height: int,
    width: int,
    pool: Executor | None = None,
    blur_px: np.ndarray | None = None,
    passes: int = REFINE_PASSES,
    between_nms_iou: float = 0.8,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``refine_batch`` ``passes`` times, each pass on the boxes of the one before.

    A box the first pass moved is read again in a window centred on its new place, and the
    refiner (trained for one pass) places it closer (Cascade R-CNN's iterative refinement,
    with one refiner). Each pass rescores from the dense ``scores``: a refined box's score is
    ``score^(1 - w) * p^w`` with the last pass's ``p``, so ``candidate_threshold`` stays exact.
    Between passes, boxes that now overlap by more than ``between_nms_iou`` are one pedestrian
    read twice: NMS keeps the one the dense network scored higher (in dense-score order, a box
    under the candidate cut never suppresses one above it, so the cut stays exact).

    Args and returns as ``refine_batch``; ``passes`` >= 1 (1: ``refine_batch`` itself).
    """
    if passes < 1:
        raise ValueError(f"passes must be >= 1, got {passes}")
    dense = [np.asarray(s, np.float32) for s in scores]
    args = (height, width, pool, blur_px)
    boxes, new = refine_batch(refiner, images, boxes, dense, *args)
    for _ in range(passes - 1):
        keep = [
            nms_xyxy(b, s, between_nms_iou) if len(s) else np.zeros(0, np.int64)
            for b, s in zip(boxes, dense, strict=True)
        ]
        boxes = [b[k] for b, k in zip(boxes, keep, strict=True)]
        dense = [s[k] for s, k in zip(dense, keep, strict=True)]
        new = [s[k] for s, k in zip(new, keep, strict=True)]
        boxes, new = refine_batch(refiner, images, boxes, new, *args, rescore_from=dense)
    return boxes, new


def candidate_threshold(score_threshold: float) -> float:
    """The lowest detector score whose refined score can still reach ``score_threshold``.

    A refined score is ``score^(1 - w) * p^w`` with ``p <= 1``, so a box scoring below
    ``score_threshold^(1 / (1 - w))`` can never reach the threshold, and one above it may. Decoding
    down to this score before refining gives exactly the boxes that decoding everything and
    thresholding the refined scores would (NMS is greedy in score order).
    """
    return float(score_threshold) ** (1.0 / (1.0 - RESCORE_WEIGHT))


def fuse_refiner(refiner: BoxRefiner) -> BoxRefiner:
    """An inference copy (eval mode): BatchNorms folded into the convolutions (the same outputs
    to float rounding) and the fully connected layers as ``TransposedLinear`` (4x faster)."""
    fused = copy.deepcopy(refiner).eval()
    fold_batchnorm(fused.features)
    for i, layer in enumerate(fused.fc):
        if isinstance(layer, nn.Linear):
            fused.fc[i] = TransposedLinear(layer)
    return fused.to(memory_format=torch.channels_last)
