"""Train ``TinyCenterNet`` from scratch on mavsim renders (online, never the same frame twice)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from agents.perception.centernet import STRIDE, TinyCenterNet, to_tensor
from agents.perception.data import LabelledFrame, training_stream


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (recorded in the model card)."""

    seed: int = 0
    steps: int = 3000
    batch: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    time_budget_s: float = 1800.0
    threads: int = 2
    size_weight: float = 2.0
    offset_weight: float = 1.0
    views_per_scene: int = 12


def targets(frames: list[LabelledFrame], flip: np.ndarray, out_h: int, out_w: int):
    """CenterNet targets on the stride-4 grid: heatmap, heatmap weight (0 in ignore boxes),
    centre indices, log sizes (cells) and offsets."""
    b = len(frames)
    heat = np.zeros((b, out_h, out_w), np.float32)
    weight = np.ones((b, out_h, out_w), np.float32)
    ys, xs = np.mgrid[0:out_h, 0:out_w].astype(np.float32)
    idx, size, off = [], [], []
    for i, f in enumerate(frames):
        width = f.image.shape[1]
        for x1, y1, x2, y2 in f.ignore:
            if flip[i]:
                x1, x2 = width - 1 - x2, width - 1 - x1
            c0, c1 = int(max(0, x1 // STRIDE)), int(min(out_w, x2 // STRIDE + 1))
            r0, r1 = int(max(0, y1 // STRIDE)), int(min(out_h, y2 // STRIDE + 1))
            weight[i, r0:r1, c0:c1] = 0.0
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
            idx.append(i * out_h * out_w + gy * out_w + gx)
            size.append((math.log(w / STRIDE), math.log(h / STRIDE)))
            off.append((cx - gx, cy - gy))
    return (
        torch.from_numpy(heat),
        torch.from_numpy(weight),
        torch.tensor(idx, dtype=torch.long),
        torch.tensor(size, dtype=torch.float32).reshape(-1, 2),
        torch.tensor(off, dtype=torch.float32).reshape(-1, 2),
    )


def loss_fn(out: torch.Tensor, tgt, cfg: TrainConfig) -> tuple[torch.Tensor, dict[str, float]]:
    """CenterNet focal loss on the heatmap plus L1 on log size and offset at the centres."""
    heat, weight, idx, size, off = tgt
    logit = out[:, 0]
    p = torch.sigmoid(logit).clamp(1e-4, 1 - 1e-4)
    pos = heat.eq(1.0).float()
    neg_w = torch.pow(1 - heat, 4)
    pos_loss = -(torch.log(p) * torch.pow(1 - p, 2) * pos).sum()
    neg_loss = -(torch.log(1 - p) * torch.pow(p, 2) * neg_w * (1 - pos) * weight).sum()
    n_pos = max(1.0, float(pos.sum()))
    focal = (pos_loss + neg_loss) / n_pos
    if idx.numel():
        flat = out.permute(0, 2, 3, 1).reshape(-1, 5)[idx]
        l_size = F.l1_loss(flat[:, 1:3], size)
        l_off = F.l1_loss(flat[:, 3:5], off)
    else:
        l_size = l_off = out.sum() * 0.0
    total = focal + cfg.size_weight * l_size + cfg.offset_weight * l_off
    parts = {
        "focal": float(focal.detach()),
        "size": float(l_size.detach()),
        "offset": float(l_off.detach()),
    }
    return total, parts


def train(
    cfg: TrainConfig, on_step: Callable[[int, dict[str, float]], None] | None = None
) -> tuple[TinyCenterNet, dict]:
    """Train from scratch; deterministic for a seed on a given machine and thread count."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    model = TinyCenterNet().to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    stream: Iterator[LabelledFrame] = training_stream(cfg.seed, cfg.views_per_scene)
    flip_rng = np.random.default_rng([cfg.seed, 13])
    start = time.perf_counter()
    history: list[dict[str, float]] = []
    step = 0
    frames_seen = 0
    for step in range(1, cfg.steps + 1):
        lr = cfg.lr * 0.5 * (1 + math.cos(math.pi * (step - 1) / cfg.steps))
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
        out = model(x)
        loss, parts = loss_fn(out, targets(frames, flip, out.shape[2], out.shape[3]), cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        parts["loss"] = float(loss)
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
        "steps_done": step,
        "frames_seen": frames_seen,
        "train_s": round(time.perf_counter() - start, 1),
        "history": history,
    }
    return model, info
