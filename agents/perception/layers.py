"""Building blocks shared by the detector's networks: conv + BatchNorm + ReLU, and folding."""

from __future__ import annotations

from collections.abc import Iterable

from torch import nn


def conv_bn_relu(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    """3x3 convolution (no bias), BatchNorm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


def fold_batchnorm(blocks: Iterable[nn.Sequential]) -> None:
    """Fold each ``conv_bn_relu`` block's BatchNorm into its convolution, in place (eval mode:
    the same outputs, one pass fewer)."""
    from torch.nn.utils.fusion import fuse_conv_bn_eval

    for block in blocks:
        block[0] = fuse_conv_bn_eval(block[0], block[1])
        block[1] = nn.Identity()
