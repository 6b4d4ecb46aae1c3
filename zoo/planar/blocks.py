"""Layers shared by the planar networks (GR-ConvNet, Gaussian-guided GCNN)."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from zoo.planar import fast_train as ft

__all__ = ["conv_bn_relu", "ResidualBlock", "pad_to_multiple"]


def conv_bn_relu(cin: int, cout: int, kernel: int = 3, stride: int = 1) -> nn.Sequential:
    """``Conv(kernel, stride, same padding, no bias) -> BatchNorm -> ReLU``."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class ResidualBlock(nn.Module):
    """``x + BN(Conv3x3(ReLU(BN(Conv3x3(x)))))``: the residual block of GR-ConvNet (He et al.'s
    basic block without the closing ReLU)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))

    def forward_fast(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on the fast training path (channels-last, :mod:`zoo.planar.fast_train`)."""
        return x + self.bn2(ft.conv(F.relu(self.bn1(ft.conv(x, self.conv1))), self.conv2))


def pad_to_multiple(x: torch.Tensor, multiple: int) -> torch.Tensor:
    """Replicate-pad ``(B, C, H, W)`` on the bottom and right to a multiple of ``multiple``."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    return F.pad(x, (0, pw, 0, ph), mode="replicate") if (ph or pw) else x
