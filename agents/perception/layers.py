"""Building blocks shared by the detector's networks: conv + BatchNorm + ReLU, and folding."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager

import torch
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


class TransposedLinear(nn.Module):
    """An ``nn.Linear`` for inference with its weight stored transposed (in, out), contiguous.

    ``torch.addmm(bias, x, weight_t)`` computes ``F.linear``; for a few rows and many inputs
    (the refiner's chunks, 16 x 2049 -> 128) it ran 4x faster on a 2-core AVX-512 Xeon, 0.20
    against 0.84 ms (best of 7; ``F.linear`` multiplies by the weight's transposed view, a slower
    GEMM path there), with the same outputs bit for bit (for 1-5 rows torch takes another kernel
    and they differ in the last bits).
    """

    def __init__(self, linear: nn.Linear) -> None:
        super().__init__()
        self.in_features, self.out_features = linear.in_features, linear.out_features
        self.register_buffer("weight_t", linear.weight.detach().t().contiguous())
        bias = linear.bias if linear.bias is not None else torch.zeros(linear.out_features)
        self.register_buffer("bias", bias.detach().clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addmm(self.bias, x, self.weight_t)


@contextmanager
def one_intra_op_thread() -> Iterator[None]:
    """Run the block with one torch intra-op thread, the thread count restored after.

    The detector's chunks run this way (side by side on Python threads, or alone): with two
    intra-op threads oneDNN may sum in another order, and a distributed worker (one thread)
    must give the in-process boxes bit for bit.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
