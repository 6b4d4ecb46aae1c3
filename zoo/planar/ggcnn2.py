"""GG-CNN2 (Morrison, Corke, Leitner, "Learning robust, real-time, reactive robotic grasping",
IJRR 2019).

Two 11×11 / 5×5 convolutions (16 filters), max-pool, two 5×5 convolutions (16), max-pool, two
dilated 5×5 convolutions (32 filters, dilation 2 and 4), then two bilinear ×2 upsamplings each
followed by a 3×3 convolution (16 filters) and four 1×1 heads. 66,676 parameters for a depth
input; any input size that is a multiple of 4.
"""
from __future__ import annotations

from torch import nn

from zoo.planar.ggcnn import DenseMapNet
from zoo.planar.module import PlanarGraspModule

__all__ = ["GGCNN2Net", "GGCNN2"]


class GGCNN2Net(DenseMapNet):
    def __init__(self, input_channels: int = 1, filters=(16, 16, 32, 16), l3_kernel: int = 5, dilations=(2, 4)):
        super().__init__()
        f = filters
        relu = lambda: nn.ReLU(inplace=True)  # noqa: E731
        self.encoder = nn.Sequential(
            nn.Conv2d(input_channels, f[0], 11, padding=5), relu(),
            nn.Conv2d(f[0], f[0], 5, padding=2), relu(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(f[0], f[1], 5, padding=2), relu(),
            nn.Conv2d(f[1], f[1], 5, padding=2), relu(),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(f[1], f[2], l3_kernel, dilation=dilations[0], padding=l3_kernel // 2 * dilations[0]), relu(),
            nn.Conv2d(f[2], f[2], l3_kernel, dilation=dilations[1], padding=l3_kernel // 2 * dilations[1]), relu(),
        )
        self.decoder = nn.Sequential(
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
            nn.Conv2d(f[2], f[3], 3, padding=1), relu(),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
            nn.Conv2d(f[3], f[3], 3, padding=1), relu(),
        )
        self._add_heads(f[3], kernel_size=1)


class GGCNN2(PlanarGraspModule):
    """GG-CNN2 as a zoo entry; see :class:`~zoo.planar.module.PlanarGraspModule` for the arguments."""

    zoo_name = "ggcnn2"
    size_multiple = 4

    def build_network(self) -> nn.Module:
        return GGCNN2Net(self.input_channels)
