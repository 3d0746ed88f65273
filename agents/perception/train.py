"""Train ``TinyCenterNet`` from scratch on mavsim renders (online, never the same frame twice)."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F

from agents.perception.centernet import (
    STRIDE,
    TinyCenterNet,
    bf16_supported,
    fuse_batchnorm,
    to_tensor,
)
from agents.perception.data import (
    TRAIN_FOGS,
    LabelledFrame,
    shuffled_training_stream,
    training_stream,
)
from agents.perception.prefetch import Prefetched

if TYPE_CHECKING:
    from agents.perception.refine import BoxRefiner


@dataclass(frozen=True)
class TrainConfig:
    """Training settings of the dense network (recorded in the model card).

    ``preset`` names the settings these came from (``preset_config``): "accurate" (the default
    detector, whose training adds the box refiner) or "fast".
    """

    preset: str = "accurate"
    seed: int = 0
    steps: int = 5500
    # the steps where the CPU trains in float32 (no AMX / AVX512_BF16: about 0.8 s a step on
    # 2 cores, 2.5x bf16's), a whole cosine within the time budget (None: ``steps``). Cut by
    # the 1800 s budget at 2129 of 5500 steps, the accurate preset scored AP50 within 60 m
    # 0.730 on the evaluation seeds; a whole cosine over 2100 steps 0.814 (docs/DETECTOR.md).
    fp32_steps: int | None = 2000
    batch: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    time_budget_s: float = 1800.0
    threads: int = 2
    size_weight: float = 2.0
    offset_weight: float = 1.0
    giou_weight: float = 0.0
    dense_regression: bool = True
    dense_neighbours: int = 0
    widths: tuple[int, int, int] = (16, 32, 64)
    context: int = 64
    fusion: str = "add"
    # slimming after training (agents/perception/slim.py, ``train_slim``): the inner channels
    # kept (stage 4's middle conv, stage 8's first two, the fusion conv; None: not slimmed),
    # then a fine-tune distilled from the full network, ``slim_steps`` at peak lr ``slim_lr``
    # on the frames of seed + 1's stream, in float32
    slim_inner: tuple[int, int, int, int] | None = (24, 40, 40, 24)
    slim_steps: int = 2000
    slim_lr: float = 1e-3
    bf16: bool = True
    views_per_scene: int = 12
    shuffle_buffer: int = 384
    fogs: tuple[float | None, ...] = TRAIN_FOGS


# the refiner's fog mix: TRAIN_FOGS with clear twice as often (both stages scored pedestrians
# against a clear background's clutter lower than in light fog)
REFINER_FOGS: tuple[float | None, ...] = (None, None, *TRAIN_FOGS)

# The presets, each its own weights file: "accurate" (the default: the dense network above and
# the box refiner) and "fast" (a network a quarter the size, dense boxes only, trained in fp32
# on 2 cores within the 30-min budget) for when frames/s matter more than AP.
PRESETS = ("accurate", "fast")
PRESET_DENSE: dict[str, dict] = {
    "accurate": {},
    "fast": {
        "widths": (8, 16, 32),
        "context": 32,
        "steps": 3000,
        "fp32_steps": None,  # 3000 fp32 steps fit the budget (1321 s on 2 cores)
        "fogs": REFINER_FOGS,
        "slim_inner": None,
    },
}
PRESET_REFINER = {"accurate": True, "fast": False}  # whether the preset trains a box refiner


def preset_config(preset: str = "accurate", **overrides) -> TrainConfig:
    """The dense network's ``TrainConfig`` of a preset, with ``overrides`` (seed, threads, ...)."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {PRESETS}, got {preset!r}")
    return TrainConfig(preset=preset, **{**PRESET_DENSE[preset], **overrides})


DENSE_MIN_GAUSS = 0.3  # dense box regression: cells where the pedestrian's Gaussian >= this


def targets(
    frames: list[LabelledFrame],
    flip: np.ndarray,
    out_h: int,
    out_w: int,
    dense: bool = False,
    neighbours: int = 0,
) -> dict[str, torch.Tensor]:
    """CenterNet targets on the stride-4 grid.

    ``heat`` (B, h, w) Gaussian peaks, ``weight`` (B, h, w) heatmap loss weight (0 in ignore
    boxes). Box regression samples (flat cell index ``idx``, log size in cells ``size``, offset
    of the box centre from the cell ``off``, pixel box ``box`` and sample weight ``reg_w``): the
    centre cell of every positive, and with ``dense`` also the cells of its central region
    (cell inside the box, own Gaussian >= ``DENSE_MIN_GAUSS``; a cell shared by two pedestrians
    goes to the one whose Gaussian is higher there), weighted by the Gaussian and normalised to
    sum to 1 per pedestrian (TTFNet-style). ``n_obj`` counts the pedestrians.
    """
    b = len(frames)
    heat = np.zeros((b, out_h, out_w), np.float32)
    weight = np.ones((b, out_h, out_w), np.float32)
    ys, xs = np.mgrid[0:out_h, 0:out_w].astype(np.float32)
    idx: list[np.ndarray] = []
    size: list[np.ndarray] = []
    off: list[np.ndarray] = []
    box: list[np.ndarray] = []
    reg_w: list[np.ndarray] = []
    n_obj = 0
    for i, f in enumerate(frames):
        width = f.image.shape[1]
        # pixel-centre coordinates (pixel k at x = k), so a flip maps x to width - 1 - x
        for x1, y1, x2, y2 in f.ignore:
            if flip[i]:
                x1, x2 = width - 1 - x2, width - 1 - x1
            c0, c1 = int(max(0, x1 // STRIDE)), int(min(out_w, x2 // STRIDE + 1))
            r0, r1 = int(max(0, y1 // STRIDE)), int(min(out_h, y2 // STRIDE + 1))
            weight[i, r0:r1, c0:c1] = 0.0
        owner = np.full((out_h, out_w), -1, np.int64)
        best = np.zeros((out_h, out_w), np.float32)
        objs = []
        for x1, y1, x2, y2 in f.boxes:
            if flip[i]:
                x1, x2 = width - 1 - x2, width - 1 - x1
            w, h = max(x2 - x1, 1.0), max(y2 - y1, 1.0)
            cx, cy = 0.5 * (x1 + x2) / STRIDE, 0.5 * (y1 + y2) / STRIDE
            gx, gy = min(int(cx), out_w - 1), min(int(cy), out_h - 1)
            sx, sy = max(0.5, w / STRIDE / 6.0), max(0.5, h / STRIDE / 6.0)
            g = np.exp(-((xs - gx) ** 2) / (2 * sx * sx) - ((ys - gy) ** 2) / (2 * sy * sy))
            heat[i] = np.maximum(heat[i], g)
            heat[i, gy, gx] = 1.0
            weight[i, gy, gx] = 1.0
            k = len(objs)
            objs.append((cx, cy, w, h))
            if dense:
                region = (
                    (g >= DENSE_MIN_GAUSS)
                    & (xs * STRIDE >= x1 - 0.5 * STRIDE)
                    & (xs * STRIDE <= x2 + 0.5 * STRIDE)
                    & (ys * STRIDE >= y1 - 0.5 * STRIDE)
                    & (ys * STRIDE <= y2 + 0.5 * STRIDE)
                )
                if neighbours:
                    # the cells around the centre too: a peak one cell off (frequent for
                    # pedestrians a few px wide) must still regress its pedestrian's box
                    near = (np.abs(xs - gx) <= neighbours) & (np.abs(ys - gy) <= neighbours)
                    g = np.where(near, np.maximum(g, DENSE_MIN_GAUSS), g)
                    region |= near
                region[gy, gx] = True
                take = region & (g > best)
                owner[take] = k
                best[take] = g[take]
            owner[gy, gx] = k  # a centre cell always belongs to (the last of) its pedestrian(s)
            best[gy, gx] = 1.0
            if not dense:
                # centre samples only: one per pedestrian, even where two share a cell
                idx.append(np.array([i * out_h * out_w + gy * out_w + gx]))
                size.append(np.array([[math.log(w / STRIDE), math.log(h / STRIDE)]]))
                off.append(np.array([[cx - gx, cy - gy]]))
                box.append(np.array([[cx, cy, w, h]]))
                reg_w.append(np.ones(1))
        n_obj += len(objs)
        if dense and objs:
            rr, cc = np.nonzero(owner >= 0)
            k = owner[rr, cc]
            o = np.asarray(objs, np.float64)[k]
            gw = best[rr, cc].astype(np.float64)
            tot = np.bincount(k, gw, len(objs))
            idx.append(i * out_h * out_w + rr * out_w + cc)
            size.append(np.log(o[:, 2:4] / STRIDE))
            off.append(np.stack([o[:, 0] - cc, o[:, 1] - rr], 1))
            box.append(o)
            reg_w.append(gw / tot[k])

    def cat(parts: list[np.ndarray], cols: int) -> torch.Tensor:
        if not parts:
            return torch.zeros((0, cols) if cols else 0, dtype=torch.float32)
        return torch.from_numpy(np.concatenate(parts).astype(np.float32))

    return {
        "heat": torch.from_numpy(heat),
        "weight": torch.from_numpy(weight),
        "idx": torch.from_numpy(np.concatenate(idx).astype(np.int64))
        if idx
        else torch.zeros(0, dtype=torch.long),
        "size": cat(size, 2).reshape(-1, 2),
        "off": cat(off, 2).reshape(-1, 2),
        "box": cat(box, 4).reshape(-1, 4),  # centre x, y (cells), width, height (px)
        "reg_w": cat(reg_w, 0).reshape(-1),
        "n_obj": torch.tensor(float(n_obj)),
    }


def giou_loss(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """1 - GIoU per row for boxes given as x1, y1, x2, y2."""
    area_p = (pred[:, 2] - pred[:, 0]) * (pred[:, 3] - pred[:, 1])
    area_g = (gt[:, 2] - gt[:, 0]) * (gt[:, 3] - gt[:, 1])
    iw = (torch.minimum(pred[:, 2], gt[:, 2]) - torch.maximum(pred[:, 0], gt[:, 0])).clamp(min=0)
    ih = (torch.minimum(pred[:, 3], gt[:, 3]) - torch.maximum(pred[:, 1], gt[:, 1])).clamp(min=0)
    inter = iw * ih
    union = area_p + area_g - inter
    iou = inter / union.clamp(min=1e-6)
    ew = torch.maximum(pred[:, 2], gt[:, 2]) - torch.minimum(pred[:, 0], gt[:, 0])
    eh = torch.maximum(pred[:, 3], gt[:, 3]) - torch.minimum(pred[:, 1], gt[:, 1])
    enclose = (ew * eh).clamp(min=1e-6)
    return 1.0 - (iou - (enclose - union) / enclose)


def loss_fn(out: torch.Tensor, tgt, cfg: TrainConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """CenterNet focal loss on the heatmap; L1 on log size and offset and (``giou_weight``)
    GIoU of the decoded box at the regression samples, weighted per pedestrian."""
    heat, weight = tgt["heat"], tgt["weight"]
    idx, size, off, box, reg_w = tgt["idx"], tgt["size"], tgt["off"], tgt["box"], tgt["reg_w"]
    logit = out[:, 0]
    p = torch.sigmoid(logit).clamp(1e-4, 1 - 1e-4)
    pos = heat.eq(1.0).float()
    neg_w = torch.pow(1 - heat, 4)
    pos_loss = -(torch.log(p) * torch.pow(1 - p, 2) * pos).sum()
    neg_loss = -(torch.log(1 - p) * torch.pow(p, 2) * neg_w * (1 - pos) * weight).sum()
    n_pos = max(1.0, float(pos.sum()))
    focal = (pos_loss + neg_loss) / n_pos
    zero = out.sum() * 0.0
    l_size = l_off = l_giou = zero
    if idx.numel():
        n_obj = max(1.0, float(tgt["n_obj"]))
        flat = out.permute(0, 2, 3, 1).reshape(-1, 5)[idx]
        l_size = ((flat[:, 1:3] - size).abs().sum(1) * reg_w).sum() / (2 * n_obj)
        l_off = ((flat[:, 3:5] - off).abs().sum(1) * reg_w).sum() / (2 * n_obj)
        if cfg.giou_weight > 0:
            _, h, w = logit.shape
            cell = idx % (h * w)
            gx, gy = (cell % w).float(), (cell // w).float()
            pcx, pcy = (gx + flat[:, 3]) * STRIDE, (gy + flat[:, 4]) * STRIDE
            pw = torch.exp(flat[:, 1].clamp(-3, 6)) * STRIDE
            ph = torch.exp(flat[:, 2].clamp(-3, 6)) * STRIDE
            pred = torch.stack([pcx - pw / 2, pcy - ph / 2, pcx + pw / 2, pcy + ph / 2], 1)
            gcx, gcy = box[:, 0] * STRIDE, box[:, 1] * STRIDE
            gt = torch.stack(
                [
                    gcx - box[:, 2] / 2,
                    gcy - box[:, 3] / 2,
                    gcx + box[:, 2] / 2,
                    gcy + box[:, 3] / 2,
                ],
                1,
            )
            l_giou = (giou_loss(pred, gt) * reg_w).sum() / n_obj
    total = focal + cfg.size_weight * l_size + cfg.offset_weight * l_off + cfg.giou_weight * l_giou
    parts = {
        "focal": float(focal.detach()),
        "size": float(l_size.detach()),
        "offset": float(l_off.detach()),
        "giou": float(l_giou.detach()),
    }
    return total, parts


def distill_loss(out: torch.Tensor, teacher: torch.Tensor, n_pos: float) -> torch.Tensor:
    """Knowledge distillation from a teacher network's outputs (``finetune`` of a slimmed
    network): the heatmap's binary KL divergence to the teacher's per cell, summed and divided
    by the pedestrians in the batch (as the focal loss), plus L1 on the four box maps
    weighted by the teacher's heatmap probability."""
    pt = torch.sigmoid(teacher[:, 0]).clamp(1e-4, 1 - 1e-4)
    ls = F.logsigmoid(out[:, 0])
    ls_neg = F.logsigmoid(-out[:, 0])
    kl = pt * (torch.log(pt) - ls) + (1 - pt) * (torch.log(1 - pt) - ls_neg)
    reg = (pt[:, None] * (out[:, 1:5] - teacher[:, 1:5]).abs()).sum() / pt.sum().clamp(min=1.0)
    return kl.sum() / max(1.0, n_pos) + reg


def cosine_share(step: int, steps: int) -> float:
    """The share of the peak learning rate at ``step`` (1-based) of a cosine over ``steps``."""
    return 0.5 * (1 + math.cos(math.pi * (step - 1) / steps))


def planned_steps(cfg: TrainConfig) -> int:
    """The steps ``train(cfg)`` plans its cosine over on this CPU: ``cfg.steps`` in bf16,
    ``cfg.fp32_steps`` (where set) where the CPU trains in float32."""
    bf16 = cfg.bf16 and bf16_supported()
    return cfg.steps if bf16 or cfg.fp32_steps is None else int(cfg.fp32_steps)


def train(
    cfg: TrainConfig,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    prefetch: bool = True,
) -> tuple[TinyCenterNet, dict]:
    """Train from scratch; deterministic for a seed on a given machine and thread count.

    With ``prefetch`` the frames are rendered in a child process while the network trains
    (``agents.perception.prefetch``): the same frames in the same order, so the same weights.
    """
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    model = TinyCenterNet(tuple(cfg.widths), cfg.context, cfg.fusion).to(
        memory_format=torch.channels_last
    )
    use_bf16 = cfg.bf16 and bf16_supported()
    return _train_on_stream(cfg, planned_steps(cfg), model, use_bf16, on_step, prefetch)


def train_slim(
    cfg: TrainConfig,
    model: TinyCenterNet,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    prefetch: bool = True,
) -> tuple[TinyCenterNet, dict]:
    """Slim a trained network to ``cfg.slim_inner`` (``slim.slim``) and fine-tune it for
    ``cfg.slim_steps`` distilled from the full one (``finetune`` with the full network as the
    teacher), on the frames of seed ``cfg.seed + 1``'s stream (frames the first stage did not
    see in that order). Deterministic for a seed on a given machine and thread count."""
    import dataclasses

    from agents.perception.slim import slim

    if cfg.slim_inner is None:
        raise ValueError("train_slim needs cfg.slim_inner")
    teacher = copy.deepcopy(model).eval()
    student = slim(model, tuple(cfg.slim_inner)).train()
    ft = dataclasses.replace(cfg, seed=cfg.seed + 1, lr=cfg.slim_lr, time_budget_s=float("inf"))
    student, info = finetune(ft, student, cfg.slim_steps, on_step, prefetch, teacher)
    keep = ("steps_done", "frames_seen", "train_s", "history")
    return student, {
        "inner": list(cfg.slim_inner),
        "from_inner": list(teacher.inner),
        "lr": cfg.slim_lr,
        "data_seed": ft.seed,
        **{k: info[k] for k in keep},
    }


def finetune(
    cfg: TrainConfig,
    model: TinyCenterNet,
    steps: int,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    prefetch: bool = True,
    teacher: TinyCenterNet | None = None,
) -> tuple[TinyCenterNet, dict]:
    """Train an already trained (e.g. slimmed) network on for ``steps`` steps, the learning
    rate a cosine from ``cfg.lr`` down, on the frames of ``cfg.seed``'s stream, in float32;
    with a ``teacher`` its outputs are a second target (``distill_loss``)."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    model = model.to(memory_format=torch.channels_last)
    return _train_on_stream(cfg, steps, model, False, on_step, prefetch, teacher)


def _train_on_stream(
    cfg: TrainConfig,
    steps: int,
    model: TinyCenterNet,
    use_bf16: bool,
    on_step: Callable[[int, dict[str, float]], None] | None,
    prefetch: bool,
    teacher: TinyCenterNet | None = None,
) -> tuple[TinyCenterNet, dict]:
    """``_train`` on ``cfg.seed``'s shuffled training stream, rendered in a child process
    with ``prefetch`` (the same frames in the same order either way)."""
    args = (cfg.seed, cfg.views_per_scene, tuple(cfg.fogs), cfg.shuffle_buffer)
    if not prefetch:
        stream = shuffled_training_stream(*args)
        return _train(cfg, steps, model, stream, use_bf16, on_step, teacher)
    with Prefetched(shuffled_training_stream, args, cfg.batch) as prefetched:
        return _train(cfg, steps, model, prefetched, use_bf16, on_step, teacher)


def _train(
    cfg: TrainConfig,
    steps: int,
    model: TinyCenterNet,
    stream: Iterator[LabelledFrame],
    use_bf16: bool,
    on_step: Callable[[int, dict[str, float]], None] | None,
    teacher: TinyCenterNet | None = None,
) -> tuple[TinyCenterNet, dict]:
    if teacher is not None:
        teacher = fuse_batchnorm(teacher).to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    flip_rng = np.random.default_rng([cfg.seed, 13])
    start = time.perf_counter()
    history: list[dict[str, float]] = []
    step = 0
    frames_seen = 0
    for step in range(1, steps + 1):
        lr = cfg.lr * cosine_share(step, steps)
        for g in opt.param_groups:
            g["lr"] = lr
        frames = [next(stream) for _ in range(cfg.batch)]
        frames_seen += len(frames)
        flip = flip_rng.random(cfg.batch) < 0.5
        imgs = np.stack(
            [f.image[:, ::-1] if fl else f.image for f, fl in zip(frames, flip, strict=True)]
        )
        x = to_tensor(imgs)
        model.train()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=use_bf16):
            out = model(x)
        out = out.float()
        tgt = targets(
            frames, flip, out.shape[2], out.shape[3], cfg.dense_regression, cfg.dense_neighbours
        )
        loss, parts = loss_fn(out, tgt, cfg)
        if teacher is not None:
            with torch.no_grad():
                t_out = teacher(x).float()
            kd = distill_loss(out, t_out, float(tgt["heat"].eq(1.0).sum()))
            parts["distill"] = float(kd.detach())
            loss = loss + kd
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        parts["loss"] = float(loss.detach())
        parts["lr"] = lr
        if step % 50 == 0 or step == 1:
            history.append({"step": step, **parts})
        if on_step:
            on_step(step, parts)
        if time.perf_counter() - start > cfg.time_budget_s:
            break
    model.eval()
    info = {
        "config": asdict(cfg),
        "steps_planned": steps,
        "steps_done": step,
        "bf16": use_bf16,
        "frames_seen": frames_seen,
        "train_s": round(time.perf_counter() - start, 1),
        "history": history,
    }
    return model, info


SCORE_TARGETS = ("presence", "iou")


@dataclass(frozen=True)
class RefinerConfig:
    """Settings of the box refiner's training (recorded in the model card).

    Data: the trained dense detector runs (fp32, score >= ``det_threshold``, box NMS at
    ``candidate_nms_iou``) on ``frames`` training frames of its own stream ``stream_offset``
    above the training seed (scenes it was not trained on), each scene's fog drawn from
    ``fogs``; every detection shorter than ``refine.MAX_HEIGHT_PX`` that overlaps a
    pedestrian by IoU >= ``pos_iou`` learns that pedestrian's box, one that overlaps nothing
    (IoU < ``neg_iou`` with pedestrians and ignore boxes) learns "no pedestrian"; each
    pedestrian also enters once more with its box jittered (``jitter_*``: centre by a fraction
    of the size plus px, size by a log-normal factor).

    ``score_target``: with "presence" the logit learns whether the window holds a pedestrian;
    with "iou" (IoU-aware scoring, as in VarifocalNet) it learns the IoU of the refiner's own
    box with that pedestrian (0 without one), so that a box it cannot place ranks low.
    """

    seed: int = 0
    frames: int = 26400
    steps: int = 9000
    batch: int = 256
    lr: float = 2e-3
    weight_decay: float = 1e-4
    width: int = 16
    box_weight: float = 10.0
    det_threshold: float = 0.05
    # the candidates' NMS in the data; the detector's own (CANDIDATE_NMS_IOU) was tried: no better
    candidate_nms_iou: float = 0.5
    pos_iou: float = 0.2
    neg_iou: float = 0.1
    jitter_centre: tuple[float, float] = (0.15, 0.08)  # x, y: fraction of width, height
    jitter_centre_px: float = 0.5
    jitter_log_size: tuple[float, float] = (0.2, 0.12)  # w, h
    stream_offset: int = 7
    threads: int = 2
    time_budget_s: float = 2700.0
    blur_input: bool = True  # windows widened by, and the refiner told, each frame's blur
    score_target: str = "iou"  # the logit learns: "iou" or "presence" (0/1), see above
    fogs: tuple[float | None, ...] = REFINER_FOGS
    # steps over which the learning rate rises linearly to its cosine (0: none; without it
    # one of two seeds trained far worse: docs/DETECTOR.md, "The refiner's warm-up")
    warmup_steps: int = 500


def refiner_samples(
    model: TinyCenterNet, cfg: RefinerConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Window crops (n, 3, R, C) uint8, target boxes in window units (n, 4), labels (n,) and
    blur features (n,) (``refine.blur_feature``; zeros without ``cfg.blur_input``).

    With ``cfg.blur_input`` each frame's blur is the camera's (``LabelledFrame.blur_px``, the
    metadata ``detect`` takes) and the targets are the smears' boxes: the figure's, half a pixel
    to the right for an even blur (``blur_centre_shift_px``). The frames are rendered in line:
    in a child process (``agents.perception.prefetch``) they came no sooner, since the dense
    network's inference keeps both cores busy (1100 frames, two runs each: 22.8 / 24.1 s in
    line, 23.4 / 21.7 s with the child).
    """
    from agents.perception.blur import blur_centre_shift_px
    from agents.perception.centernet import decode, fuse_batchnorm
    from agents.perception.detector import box_iou
    from agents.perception.refine import (
        MAX_HEIGHT_PX,
        blur_feature,
        crop_windows,
        to_window,
        windows_px,
    )
    from mavsim.sensors.camera import blur_kernel_px

    dense = fuse_batchnorm(model).eval()
    stream = training_stream(cfg.seed + cfg.stream_offset, fogs=cfg.fogs)
    rng = np.random.default_rng([cfg.seed, 19])
    crops: list[np.ndarray] = []
    boxes: list[np.ndarray] = []
    labels: list[np.ndarray] = []
    feats: list[np.ndarray] = []
    done = 0
    while done < cfg.frames:
        frames = [next(stream) for _ in range(min(11, cfg.frames - done))]
        done += len(frames)
        images = np.stack([f.image for f in frames])
        with torch.inference_mode():
            out = dense(to_tensor(images)).float()
        blurs = blur_kernel_px([f.blur_px if cfg.blur_input else 0.0 for f in frames])
        h_img, w_img = frames[0].image.shape[:2]
        dets = decode(out, cfg.det_threshold, cfg.candidate_nms_iou, h_img, w_img)
        for f, det, k in zip(frames, dets, blurs, strict=True):
            b = det.boxes_xyxy_px[
                (det.boxes_xyxy_px[:, 3] - det.boxes_xyxy_px[:, 1]) < MAX_HEIGHT_PX
            ]
            n_gt = len(f.boxes)
            iou = box_iou(b, f.boxes) if n_gt and len(b) else np.zeros((len(b), 1))
            best, match = iou.max(1), iou.argmax(1)
            over_ign = box_iou(b, f.ignore).max(1) if len(f.ignore) and len(b) else np.zeros(len(b))
            pos = best >= cfg.pos_iou
            neg = (best < cfg.neg_iou) & (over_ign < cfg.neg_iou)
            keep = pos | neg
            gt = f.boxes[(f.boxes[:, 3] - f.boxes[:, 1]) < MAX_HEIGHT_PX]
            jit = _jitter(gt, rng, cfg)
            src = np.concatenate([b[keep], jit]).astype(np.float32)
            if not len(src):
                continue
            target = np.zeros((len(src), 4), np.float32)
            if n_gt:
                target[: int(keep.sum())] = f.boxes[match[keep]]
            target[int(keep.sum()) :] = gt
            if cfg.blur_input:
                target[:, [0, 2]] += blur_centre_shift_px(k)
            win = windows_px(src, float(k))
            img = torch.from_numpy(f.image).permute(2, 0, 1).float().div_(255.0)
            crops.append(crop_windows(img, win).mul_(255.0).round_().to(torch.uint8).numpy())
            boxes.append(to_window(target, win))
            labels.append(np.concatenate([pos[keep], np.ones(len(jit), bool)]))
            feats.append(
                blur_feature(win, np.full(len(win), k))
                if cfg.blur_input
                else np.zeros(len(win), np.float32)
            )
    return (
        np.concatenate(crops),
        np.concatenate(boxes),
        np.concatenate(labels),
        np.concatenate(feats),
    )


def _jitter(gt: np.ndarray, rng: np.random.Generator, cfg: RefinerConfig) -> np.ndarray:
    """Ground-truth boxes moved and resized at random (the refiner's augmentation)."""
    n = len(gt)
    w, h = gt[:, 2] - gt[:, 0], gt[:, 3] - gt[:, 1]
    noise = rng.normal(size=(n, 6))
    cx = 0.5 * (gt[:, 0] + gt[:, 2]) + noise[:, 0] * cfg.jitter_centre[0] * w
    cy = 0.5 * (gt[:, 1] + gt[:, 3]) + noise[:, 1] * cfg.jitter_centre[1] * h
    cx += noise[:, 2] * cfg.jitter_centre_px
    cy += noise[:, 3] * cfg.jitter_centre_px
    w2 = w * np.exp(noise[:, 4] * cfg.jitter_log_size[0])
    h2 = h * np.exp(noise[:, 5] * cfg.jitter_log_size[1])
    return np.stack([cx - w2 / 2, cy - h2 / 2, cx + w2 / 2, cy + h2 / 2], 1).astype(np.float32)


def box_iou_pairs(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(n,) IoU of box a[i] with box b[i] (x1, y1, x2, y2; inside-out boxes count as empty).

    IoU does not change when both boxes are moved or scaled per axis, so window units give the
    IoU in px.
    """
    iw = (torch.minimum(a[:, 2], b[:, 2]) - torch.maximum(a[:, 0], b[:, 0])).clamp(min=0)
    ih = (torch.minimum(a[:, 3], b[:, 3]) - torch.maximum(a[:, 1], b[:, 1])).clamp(min=0)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]).clamp(min=0) * (a[:, 3] - a[:, 1]).clamp(min=0)
    area_b = (b[:, 2] - b[:, 0]).clamp(min=0) * (b[:, 3] - b[:, 1]).clamp(min=0)
    return inter / (area_a + area_b - inter).clamp(min=1e-9)


def train_refiner(
    model: TinyCenterNet,
    cfg: RefinerConfig,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    init: BoxRefiner | None = None,
) -> tuple[BoxRefiner, dict[str, Any]]:
    """Train the box refiner for the trained ``model`` (float32; deterministic for a seed, a
    model and a thread count). Returns the refiner (eval mode) and an info dict.

    ``init``: a refiner to start from (fine-tuning, e.g. for a dense network that changed: the
    fine-tuned row of docs/DETECTOR.md's refiner table); None starts from random weights
    (``cfg.seed``).
    """
    _check_refiner_config(cfg, init)
    torch.set_num_threads(cfg.threads)
    start = time.perf_counter()
    samples = refiner_samples(model, cfg)
    data_s = round(time.perf_counter() - start, 1)
    return fit_refiner(samples, cfg, on_step, init, start, data_s)


def _check_refiner_config(cfg: RefinerConfig, init: BoxRefiner | None) -> None:
    """ValueError for a score target, warm-up or starting refiner the config cannot train."""
    if cfg.score_target not in SCORE_TARGETS:
        raise ValueError(f"score_target must be one of {SCORE_TARGETS}, got {cfg.score_target!r}")
    if cfg.warmup_steps < 0:
        raise ValueError(f"warmup_steps must be >= 0, got {cfg.warmup_steps}")
    if init is not None and (init.width, init.blur_input) != (cfg.width, cfg.blur_input):
        raise ValueError(
            f"init: a refiner of width {init.width} (blur input {init.blur_input}) cannot train "
            f"as width {cfg.width} (blur input {cfg.blur_input}); set the config's to match"
        )


def fit_refiner(
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    cfg: RefinerConfig,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    init: BoxRefiner | None = None,
    start: float | None = None,
    data_s: float | None = None,
) -> tuple[BoxRefiner, dict[str, Any]]:
    """The refiner's optimisation on ``refiner_samples``' output (``train_refiner`` without
    the data), on ``cfg.threads`` threads. ``start``: the ``perf_counter`` the time budget
    counts from (default: now); ``data_s``: the data's seconds, for the info dict."""
    from agents.perception.refine import BoxRefiner

    _check_refiner_config(cfg, init)
    torch.set_num_threads(cfg.threads)
    start = time.perf_counter() if start is None else start
    crops, boxes, labels, blur = samples
    torch.manual_seed(cfg.seed)
    if init is None:
        refiner = BoxRefiner(cfg.width, cfg.blur_input)
    else:
        refiner = copy.deepcopy(init)
    refiner = refiner.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(refiner.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    x_all = torch.from_numpy(crops)
    y_all = torch.from_numpy(boxes)
    l_all = torch.from_numpy(labels.astype(np.float32))
    b_all = torch.from_numpy(blur)
    gen = torch.Generator().manual_seed(cfg.seed)
    history: list[dict[str, float]] = []
    step = 0
    refiner.train()
    for step in range(1, cfg.steps + 1):
        lr = cfg.lr * cosine_share(step, cfg.steps)
        if step <= cfg.warmup_steps:
            lr *= step / cfg.warmup_steps
        for g in opt.param_groups:
            g["lr"] = lr
        idx = torch.randint(len(x_all), (cfg.batch,), generator=gen)
        x = x_all[idx].float().div_(255.0)
        y = y_all[idx].clone()
        lab = l_all[idx]
        flip = torch.rand(cfg.batch, generator=gen) < 0.5
        x[flip] = x[flip].flip(-1)
        y[flip] = torch.stack([-y[flip][:, 2], y[flip][:, 1], -y[flip][:, 0], y[flip][:, 3]], 1)
        out = refiner(x.contiguous(memory_format=torch.channels_last), b_all[idx])
        l_box = ((out[:, :4] - y).abs().sum(1) * lab).sum() / lab.sum().clamp(min=1.0)
        if cfg.score_target == "iou":
            with torch.no_grad():
                target = lab * box_iou_pairs(out[:, :4].detach(), y)
        else:
            target = lab
        l_cls = torch.nn.functional.binary_cross_entropy_with_logits(out[:, 4], target)
        loss = cfg.box_weight * l_box + l_cls
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        parts = {
            "loss": float(loss.detach()),
            "box": float(l_box.detach()),
            "cls": float(l_cls.detach()),
            "lr": lr,
        }
        if step % 50 == 0 or step == 1:
            history.append({"step": step, **parts})
        if on_step:
            on_step(step, parts)
        if time.perf_counter() - start > cfg.time_budget_s:
            break
    refiner.eval()
    info = {
        "config": asdict(cfg),
        "samples": len(x_all),
        "positives": int(labels.sum()),
        "steps_done": step,
        **({} if data_s is None else {"data_s": data_s}),
        "train_s": round(time.perf_counter() - start, 1),
        "history": history,
        **({} if init is None else {"fine_tuned": True}),
    }
    return refiner, info
