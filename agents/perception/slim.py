"""Slimming a trained dense network: drop the inner channels its BatchNorm scales least.

Pruning by BatchNorm scale, as in network slimming (Liu et al., ICCV 2017), but on a network
trained without their L1 penalty on the scales: a channel whose |gamma| is small varies little
after the ReLU, so the channels inside a block pair (a conv's outputs and the next conv's
inputs) are cut to the largest |gamma|, and the network is fine-tuned with distillation
(``train.train_slim``). A cut channel's constant part (ReLU of its BatchNorm shift) is not folded
into the next layer; the fine-tune relearns it. Only channels inside the stages are cut
(``TinyCenterNet.inner``: stage
4's middle conv, stage 8's first two, the fusion conv); the stage outputs that feed the
lateral connections keep their widths, so the graph is the same shape with fewer channels.
"""

from __future__ import annotations

import torch
from torch import nn

from agents.perception.centernet import TinyCenterNet


def _keep(bn: nn.BatchNorm2d, n: int) -> torch.Tensor:
    """The ``n`` channels of ``bn`` with the largest |gamma|, in their original order."""
    order = torch.argsort(bn.weight.detach().abs(), descending=True, stable=True)
    return torch.sort(order[:n]).values


def _cut_block(block: nn.Sequential, rows: torch.Tensor | None, cols: torch.Tensor | None):
    """Copy a ``conv_bn_relu`` block's conv weight rows (outputs) and BatchNorm entries
    ``rows`` and conv weight columns (inputs) ``cols`` (None: all) into new tensors."""
    w = block[0].weight.detach()
    if cols is not None:
        w = w[:, cols]
    bn = block[1]
    params = {
        "weight": bn.weight.detach(),
        "bias": bn.bias.detach(),
        "running_mean": bn.running_mean,
        "running_var": bn.running_var,
    }
    if rows is not None:
        w = w[rows]
        params = {k: v[rows] for k, v in params.items()}
    return w, params


def _assign(block: nn.Sequential, w: torch.Tensor, params: dict[str, torch.Tensor]) -> None:
    with torch.no_grad():
        block[0].weight.copy_(w)
        for k, v in params.items():
            getattr(block[1], k).copy_(v)


def slim(model: TinyCenterNet, inner: tuple[int, int, int, int]) -> TinyCenterNet:
    """A copy of ``model`` with ``inner`` channels inside its blocks (each at most the
    original's), keeping the largest-|gamma| channels; the rest of the weights unchanged."""
    if model.fusion != "add":
        raise ValueError("slimming needs the 'add' fusion (the concat fusion's widths are tied)")
    if any(n > o for n, o in zip(inner, model.inner, strict=True)):
        raise ValueError(f"inner {inner} must not exceed the network's {model.inner}")
    out = TinyCenterNet(model.widths, model.context, model.fusion, inner)
    out.load_state_dict(
        {k: v for k, v in model.state_dict().items() if not _sliced(k)}, strict=False
    )
    m4, m8a, m8b, fo = inner
    k4 = _keep(model.stage4[1][1], m4)
    k8a = _keep(model.stage8[0][1], m8a)
    k8b = _keep(model.stage8[1][1], m8b)
    kf = _keep(model.fuse[1], fo)
    _assign(out.stage4[1], *_cut_block(model.stage4[1], k4, None))
    _assign(out.stage4[2], *_cut_block(model.stage4[2], None, k4))
    _assign(out.stage8[0], *_cut_block(model.stage8[0], k8a, None))
    _assign(out.stage8[1], *_cut_block(model.stage8[1], k8b, k8a))
    _assign(out.stage8[2], *_cut_block(model.stage8[2], None, k8b))
    _assign(out.fuse, *_cut_block(model.fuse, kf, None))
    with torch.no_grad():
        out.head.weight.copy_(model.head.weight.detach()[:, kf])
        out.head.bias.copy_(model.head.bias.detach())
    return out.train(model.training)


_SLICED = ("stage4.1.", "stage4.2.0.", "stage8.0.", "stage8.1.", "stage8.2.0.", "fuse.", "head.")


def _sliced(key: str) -> bool:
    """Whether a state-dict entry changes shape when the inner channels are cut."""
    return key.startswith(_SLICED)
