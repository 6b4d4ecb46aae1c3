"""GR-ConvNet (Kumra, Joshi, Sahin, "Antipodal Robotic Grasping using Generative Residual
Convolutional Neural Network", IROS 2020).

The published generative residual network (Fig. 2 of the paper), with channel width ``C``
(32 in the paper): a 9×9 convolution (``C`` filters), two 4×4 stride-2 convolutions (``2C``,
``4C``), five residual blocks at ``4C`` channels and a quarter of the input resolution, two 4×4
stride-2 transposed convolutions (``2C``, ``C``) and a 9×9 transposed convolution (``C``), every
layer but the last followed by batch norm and ReLU; dropout, then four 2×2 heads: grasp quality,
``cos 2θ``, ``sin 2θ`` and width. Trained with the sum of the Smooth-L1 losses of the four maps.
Input sizes that are not a multiple of 4 are padded inside the network and the maps cropped back.

Parameters (counted by ``tests/test_grconvnet.py``): 1,900,900 for RGB-D input (4 channels,
``C = 32``, the paper's 1.9 M), 1,893,124 for depth only; 475,268 for depth at ``C = 16``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from zoo.planar import fast_train as ft
from zoo.planar.blocks import ResidualBlock, pad_to_multiple
from zoo.planar.fast import FastBody, FastResidual, FusedConv, PhaseConvTranspose
from zoo.planar.hparams import GRConvNetHParams
from zoo.planar.module import PlanarGraspModule

__all__ = ["GRConvNetNet", "FastGRConvNetBody", "GRConvNet"]

HEADS = ("quality", "cos", "sin", "width")


class GRConvNetNet(nn.Module):
    """The GR-ConvNet network: ``(B, C, H, W)`` -> dict of four ``(B, 1, H, W)`` maps."""

    # True: forward runs the fast training path (zoo.planar.fast_train); set from model.fast_train
    fast_train: bool = False

    def __init__(self, input_channels: int = 4, channels: int = 32, dropout: float = 0.1, residual_blocks: int = 5):
        super().__init__()
        c = channels
        self.conv1 = nn.Conv2d(input_channels, c, 9, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.residual = nn.Sequential(*[ResidualBlock(4 * c) for _ in range(residual_blocks)])
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, 9, stride=1, padding=4)
        self.dropout = nn.Dropout(p=dropout)
        self.heads = nn.ModuleDict({name: nn.Conv2d(c, 1, kernel_size=2) for name in HEADS})
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.xavier_uniform_(m.weight, gain=1)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        if self.fast_train:
            return self.forward_fast(x)
        h, w = x.shape[-2:]
        x = pad_to_multiple(x, 4)
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)))
        y = F.relu(self.bn3(self.conv3(y)))
        y = self.residual(y)
        y = F.relu(self.bn4(self.conv4(y)))
        y = F.relu(self.bn5(self.conv5(y)))
        y = self.dropout(self.conv6(y))
        return {name: head(y)[..., :h, :w] for name, head in self.heads.items()}

    def forward_fast(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`forward` through :mod:`zoo.planar.fast_train` (phase convolutions, merged heads,
        channels-last; batch norm as the modules), from the same parameters."""
        h, w = x.shape[-2:]
        x = ft.channels_last(pad_to_multiple(x, 4))
        y = F.relu(self.bn1(ft.conv(x, self.conv1)))
        y = F.relu(self.bn2(ft.conv(y, self.conv2)))
        y = F.relu(self.bn3(ft.conv(y, self.conv3)))
        y = ft.sequential(y, self.residual)
        y = F.relu(self.bn4(ft.conv_transpose(y, self.conv4)))
        y = F.relu(self.bn5(ft.conv_transpose(y, self.conv5)))
        y = ft.dropout(ft.conv_transpose(y, self.conv6), self.dropout)
        return {name: m[..., :h, :w] for name, m in ft.heads(y, self.heads).items()}

    def fast_body(self) -> FastBody:
        """The inference path of :meth:`forward` (:func:`zoo.planar.fast.to_inference`); the
        padding to a multiple of 4 and the crop are the driver's."""
        return FastBody(FastGRConvNetBody(self), self.heads, pad_multiple=4)


class FastGRConvNetBody(nn.Module):
    """GR-ConvNet inference body: :meth:`GRConvNetNet.forward` up to the heads with every batch
    norm folded, the transposed convolutions as phase convolutions, channels-last (dropout is the
    identity in eval mode)."""

    def __init__(self, net: GRConvNetNet):
        super().__init__()
        self.layers = nn.Sequential(
            FusedConv.from_conv(net.conv1, net.bn1, True), FusedConv.from_conv(net.conv2, net.bn2, True),
            FusedConv.from_conv(net.conv3, net.bn3, True), *[FastResidual(b) for b in net.residual],
            PhaseConvTranspose(net.conv4, net.bn4, True), PhaseConvTranspose(net.conv5, net.bn5, True),
            PhaseConvTranspose(net.conv6),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


class GRConvNet(PlanarGraspModule):
    """GR-ConvNet as a zoo entry.

    Hyper-parameters (:class:`~zoo.planar.hparams.GRConvNetHParams`): ``channels``, the channel
    width ``C`` of the first layer (32 in the paper; the network widens to ``2C`` and ``4C``),
    ``dropout`` before the heads (0.1 in the paper's training), and the planar groups
    (``targets``, ``decoding``, ``optim``).
    """

    zoo_name = "grconvnet"
    input_size = (224, 224)
    size_multiple = 4
    hparams_class = GRConvNetHParams

    def build_network(self) -> nn.Module:
        return GRConvNetNet(self.input_channels, self.hp.channels, self.hp.dropout)

    def compute_loss(self, outputs: dict[str, torch.Tensor], grasps: torch.Tensor) -> dict[str, torch.Tensor]:
        """GR-ConvNet loss: the sum of the Smooth-L1 losses of the four maps."""
        targets = self.encode_targets(grasps, outputs["quality"].shape[-2:])
        parts = {k: F.smooth_l1_loss(outputs[k], targets[k]) for k in HEADS}
        parts["loss"] = sum(parts.values())
        return parts
