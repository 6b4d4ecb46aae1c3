"""GG-CNN (Morrison, Corke, Leitner, "Closing the Loop for Robotic Grasping: A Real-time,
Generative Grasp Synthesis Approach", RSS 2018).

The published network (Fig. 3 of the paper): three strided convolutions (9×9/3, 5×5/2,
3×3/2 with 32, 16, 8 filters), three transposed convolutions mirroring them (8, 16, 32 filters)
and four 2×2 output heads — grasp quality, cos 2θ, sin 2θ and width. 62,420 parameters for a
depth input (1 channel); 300×300 in, 300×300 out (any multiple of 12 works).
"""
from __future__ import annotations

from typing import Tuple

import torch
from torch import nn

from zoo.planar import fast_train as ft
from zoo.planar.fast import FastBody, PhaseConvTranspose, fast_layers, phase_geometry
from zoo.planar.module import PlanarGraspModule

__all__ = ["MAP_NAMES", "DenseMapNet", "FastDenseMapBody", "GGCNNNet", "GGCNN"]

MAP_NAMES = ("quality", "cos", "sin", "width")


class DenseMapNet(nn.Module):
    """An ``encoder`` -> ``decoder`` network with one single-channel conv head per GG-CNN map.

    Subclasses build ``encoder`` and ``decoder`` then call :meth:`_add_heads`.
    """

    encoder: nn.Module
    decoder: nn.Module
    # True: forward runs the fast training path (zoo.planar.fast_train; same function and
    # gradients, same parameters); set from model.fast_train by the zoo entry
    fast_train: bool = False

    def _add_heads(self, channels: int, kernel_size: int) -> None:
        self.heads = nn.ModuleDict({name: nn.Conv2d(channels, 1, kernel_size=kernel_size) for name in MAP_NAMES})
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
                nn.init.xavier_uniform_(m.weight, gain=1)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Encoder output, the descriptor used by the orthographic K-NN study."""
        return self.encoder(x)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        if self.fast_train:
            return self.forward_fast(x)
        y = self.decoder(self.encoder(x))
        return {name: head(y) for name, head in self.heads.items()}

    def forward_fast(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """:meth:`forward` through :mod:`zoo.planar.fast_train` (phase convolutions, merged heads,
        channels-last), from the same parameters."""
        layers = [*self.encoder, *self.decoder]
        head = next(iter(self.heads.values()))
        crop = (0, 0)
        if len(layers) >= 2 and isinstance(layers[-2], nn.ConvTranspose2d) and isinstance(layers[-1], nn.ReLU) \
                and list(head.padding) == [0, 0] and list(head.stride) == [1, 1]:
            # GG-CNN: the last transposed convolution's crop moved behind the unpadded heads
            # (they commute): the heads read the uncropped map, no copy of its cropped view
            y = ft.sequential(ft.channels_last(x), layers[:-2])
            y = ft.conv_transpose(y, layers[-2], relu=True, crop=False)
            crop = phase_geometry(layers[-2])[2:]
        else:
            y = ft.sequential(ft.channels_last(x), layers)
        return ft.heads(y, self.heads, crop)

    def fast_body(self) -> FastBody:
        """The inference path of :meth:`forward` (:func:`zoo.planar.fast.to_inference`): the
        encoder and decoder layers fused in a row; the heads are merged by the driver."""
        return FastBody(FastDenseMapBody(self), self.heads, pad_multiple=1)


class FastDenseMapBody(nn.Module):
    """GG-CNN / GG-CNN2 inference body: encoder and decoder layers in a row (BN folded, transposed
    convolutions as phase convolutions, channels-last); returns the heads' input."""

    def __init__(self, net: DenseMapNet):
        super().__init__()
        self.layers = nn.Sequential(*fast_layers(net.encoder), *fast_layers(net.decoder))

    def deferred_crop(self, heads: nn.Module) -> Tuple[int, int]:
        """Move the last transposed convolution's crop behind unpadded stride-1 ``heads``
        (GG-CNN); returns the ``(start, gap)`` to crop the heads' output by."""
        last = self.layers[-1]
        if isinstance(last, PhaseConvTranspose) and list(heads.padding) == [0, 0] and list(heads.stride) == [1, 1]:
            last.defer_crop = True
            return last.start, last.gap
        return 0, 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


class GGCNNNet(DenseMapNet):
    """The GG-CNN network: ``(B, C, H, W)`` -> dict of four ``(B, 1, H, W)`` maps (encoder output ``(B, 8, H/12, W/12)``)."""

    def __init__(self, input_channels: int = 1, filters=(32, 16, 8, 8, 16, 32), kernels=(9, 5, 3, 3, 5, 9), strides=(3, 2, 2, 2, 2, 3)):
        super().__init__()
        f, k, s = filters, kernels, strides
        self.encoder = nn.Sequential(
            nn.Conv2d(input_channels, f[0], k[0], stride=s[0], padding=3), nn.ReLU(inplace=True),
            nn.Conv2d(f[0], f[1], k[1], stride=s[1], padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(f[1], f[2], k[2], stride=s[2], padding=1), nn.ReLU(inplace=True),
        )
        self.decoder = nn.Sequential(
            nn.ConvTranspose2d(f[2], f[3], k[3], stride=s[3], padding=1, output_padding=1), nn.ReLU(inplace=True),
            nn.ConvTranspose2d(f[3], f[4], k[4], stride=s[4], padding=2, output_padding=1), nn.ReLU(inplace=True),
            nn.ConvTranspose2d(f[4], f[5], k[5], stride=s[5], padding=3, output_padding=1), nn.ReLU(inplace=True),
        )
        self._add_heads(f[5], kernel_size=2)


class GGCNN(PlanarGraspModule):
    """GG-CNN as a zoo entry; see :class:`~zoo.planar.module.PlanarGraspModule` for the arguments."""

    zoo_name = "ggcnn"
    size_multiple = 12

    def build_network(self) -> nn.Module:
        return GGCNNNet(self.input_channels)
