"""Gaussian-guided generative grasp CNN (Li et al., 2022, "A Novel Generative Convolutional
Neural Network for Robot Grasp Detection on Gaussian Guidance"), with each of its parts a flag.

Network (:class:`GaussianGCNNNet`, channel width ``C``, 16 by default):

- feature extractor: a 9×9 stem (``C``), four stride-2 3×3 downsamplings to 1/2, 1/4, 1/8 and
  1/16 of the input (``2C``, ``4C``, ``4C``, ``8C``; the last stage is a stride-2 and a stride-1
  convolution), each convolution followed by batch norm and ReLU, then five residual blocks
  (GR-ConvNet's, :class:`~zoo.planar.blocks.ResidualBlock`) at ``8C`` and 1/16;
- ``dcn``: the two convolutions of the last stage are deformable
  (``torchvision.ops.DeformConv2d``, DCN v1) with their sampling offsets predicted by a regular
  3×3 convolution on the same input; the offset convolutions start at zero, so training starts
  from the regular network;
- reconstruction: four stride-2 4×4 transposed convolutions (with batch norm and ReLU) back to
  full resolution, ``4C``, ``4C``, ``2C``, ``C``; the encoder's features of the same resolution
  are added to each output (a U-Net-style skip);
- ``glff``: after the first two of them (1/8 and 1/4) a GLFF module, a Global Feature
  Aggregation Block — channel weights from ``Conv3×3 + ReLU → global average pool → FC →
  sigmoid`` multiplying a local ``Conv3×3 + ReLU`` projection, added to the input — followed by
  a Local Feature Enhancement Block: three densely connected 3×3 convolutions (growth ``C'/2``),
  a 1×1 fusion and a residual connection;
- ``scales``: heads for quality, angle and width (3×3 convolutions) at full resolution only
  (``scales=1``) or at 1/4, 1/2 and full resolution (``scales=3``, deep supervision);
- ``ggt``: the angle head is ``angle_bins`` channels (scores of the K angle bins, Gaussian
  labels from :func:`~zoo.planar.targets.ggt_targets`); without GGT it is ``cos 2θ`` and
  ``sin 2θ`` with GG-CNN targets (:func:`~zoo.planar.targets.ggcnn_targets`), so the ablation
  isolates the encoding.

Loss: Smooth-L1 of every head at every scale, the angle bins summed, weighted per head
(``head_weights``) and per scale (``scale_weights``); the K-bin angle loss may instead be a
cross-entropy, a mean over the bins or count graspable pixels only, and the quality loss may
weight graspable pixels (:class:`~zoo.planar.hparams.GaussianLoss`). Decoding: Gaussian smoothing, max-pool
non-maximum suppression on the full-resolution quality map (``nms_window``), angle by
``angle_readout`` (argmax, or a circular soft-argmax over the best bin and its neighbours) and
width from the width map; rectangles in input pixels ranked by quality
(:meth:`~zoo.planar.module.PlanarGraspModule.predict_grasps`), or in metres given the camera
intrinsics (:meth:`~zoo.planar.module.PlanarGraspModule.predict_grasps_metric`).

Parameters for a depth input at ``C = 16``, ``K = 18`` (counted by ``tests/test_gaussian_gcnn.py``):

============  =====  =====  =====  ==========
variant       GLFF   GGT    DCN    parameters
============  =====  =====  =====  ==========
baseline      -      -      -      2,003,612
+GLFF         yes    -      -      2,346,332
+GGT          -      yes    -      2,019,788
+DCN          -      -      yes    2,034,752
GLFF+GGT      yes    yes    -      2,362,508
full          yes    yes    yes    2,393,648
============  =====  =====  =====  ==========

(all with ``scales=3``; ``scales=1`` removes the two coarse head sets, e.g. 2,376,328 for the
full model; GR-ConvNet has 1,893,124 for depth.)
"""
from __future__ import annotations

import copy
import math
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.ops import DeformConv2d

from zoo.planar import fast_train as ft
from zoo.planar.blocks import ResidualBlock, conv_bn_relu, pad_to_multiple
from zoo.planar.decode import angle_from_bins, bin_centres, gaussian_blur, gaussian_blur_at, peak_rows, smoothed_peaks
from zoo.planar.fast import FastBody, FastResidual, FusedConv, FusedDeformConv, fast_layers
from zoo.planar.hparams import GaussianGCNNHParams
from zoo.planar.module import PlanarGraspModule
from zoo.planar.preprocess import normalise_image
from zoo.planar.targets import angle_bin_labels, ggcnn_targets, ggt_targets, scale_rects

__all__ = ["ABLATIONS", "harmonic_init_", "DeformConvBNReLU", "GlobalFeatureAggregation", "LocalFeatureEnhancement", "GLFF",
           "FastGLFF", "GaussianGCNNNet", "FastGaussianGCNNBody", "GaussianGCNN"]

# The rows of the ablation table: flags of each (configs/experiment/ablation_*.yaml mirror these).
ABLATIONS: dict[str, dict[str, bool]] = {
    "baseline": {"glff": False, "ggt": False, "dcn": False},
    "glff": {"glff": True, "ggt": False, "dcn": False},
    "ggt": {"glff": False, "ggt": True, "dcn": False},
    "dcn": {"glff": False, "ggt": False, "dcn": True},
    "glff_ggt": {"glff": True, "ggt": True, "dcn": False},
    "full": {"glff": True, "ggt": True, "dcn": True},
}
STRIDES = (1, 2, 4)     # output scales, as input pixels per map pixel (finest first)


class DeformConvBNReLU(nn.Module):
    """Deformable 3×3 convolution (offsets from a regular convolution) -> BatchNorm -> ReLU."""

    def __init__(self, cin: int, cout: int, stride: int = 1, kernel: int = 3):
        super().__init__()
        self.offset = nn.Conv2d(cin, 2 * kernel * kernel, kernel, stride=stride, padding=kernel // 2)
        nn.init.zeros_(self.offset.weight)
        nn.init.zeros_(self.offset.bias)
        self.conv = DeformConv2d(cin, cout, kernel, stride=stride, padding=kernel // 2, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x, self.offset(x))))

    def forward_fast(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on the fast training path (:func:`zoo.planar.fast_train.deform_conv_bn_relu`)."""
        return ft.deform_conv_bn_relu(x, self)

    def to_fast(self) -> FusedDeformConv:
        """This block on the inference path (BN folded; :func:`zoo.planar.fast.fast_layers`)."""
        return FusedDeformConv(self)


class GlobalFeatureAggregation(nn.Module):
    """GFAB: ``x + ReLU(Conv3×3(x)) * sigmoid(FC(GAP(ReLU(Conv3×3(x)))))`` (channel weights from the
    whole image re-weight a local projection)."""

    def __init__(self, channels: int):
        super().__init__()
        self.global_conv = nn.Conv2d(channels, channels, 3, padding=1)
        self.fc = nn.Linear(channels, channels)
        self.local_conv = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weights = torch.sigmoid(self.fc(F.relu(self.global_conv(x)).mean(dim=(2, 3))))
        return x + F.relu(self.local_conv(x)) * weights[..., None, None]


class LocalFeatureEnhancement(nn.Module):
    """LFEB: densely connected 3×3 convolutions (each sees the input and all earlier outputs), a
    1×1 fusion of them all, and a residual connection."""

    def __init__(self, channels: int, growth: int | None = None, layers: int = 3):
        super().__init__()
        g = growth or max(1, channels // 2)
        self.convs = nn.ModuleList(
            nn.Sequential(nn.Conv2d(channels + i * g, g, 3, padding=1), nn.ReLU(inplace=True)) for i in range(layers)
        )
        self.fuse = nn.Conv2d(channels + layers * g, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feats = [x]
        for conv in self.convs:
            feats.append(conv(torch.cat(feats, 1)))
        return x + self.fuse(torch.cat(feats, 1))


class GLFF(nn.Sequential):
    """Global and local feature fusion: :class:`GlobalFeatureAggregation` then
    :class:`LocalFeatureEnhancement`."""

    def __init__(self, channels: int):
        super().__init__(GlobalFeatureAggregation(channels), LocalFeatureEnhancement(channels))

    def forward_fast(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward` on the fast training path: channels-last, the global aggregation's two
        3×3 convolutions of the same input as one (their weights concatenated), from the same
        parameters."""
        gfab, lfeb = self[0], self[1]
        c = gfab.local_conv.out_channels
        g, loc = gfab.global_conv, gfab.local_conv
        if g.kernel_size != loc.kernel_size or g.padding != loc.padding or g.stride != loc.stride:
            raise NotImplementedError("fast training path: GLFF convolutions of different geometry")
        both = F.relu(F.conv2d(x, torch.cat([g.weight, loc.weight]), torch.cat([g.bias, loc.bias]), g.stride, g.padding))
        glob, local = ft.split_channels(both, (c, c))
        weights = torch.sigmoid(gfab.fc(glob.mean(dim=(2, 3))))
        x = x + local * weights[..., None, None]
        feats = [x]
        for conv in lfeb.convs:
            feats.append(ft.sequential(torch.cat(feats, 1), conv))
        return x + ft.conv(torch.cat(feats, 1), lfeb.fuse)

    def to_fast(self) -> "FastGLFF":
        return FastGLFF(self)


class FastGLFF(nn.Module):
    """Gaussian-GCNN's global-local feature fusion with channels-last weights, and the global
    aggregation's two 3×3 convolutions of the same input as one (their outputs stacked)."""

    def __init__(self, glff: nn.Module):
        super().__init__()
        gfab, lfeb = glff[0], glff[1]
        c = gfab.local_conv.out_channels
        both = nn.Conv2d(c, 2 * c, 3, padding=1)
        with torch.no_grad():
            both.weight.copy_(torch.cat([gfab.global_conv.weight, gfab.local_conv.weight]))
            both.bias.copy_(torch.cat([gfab.global_conv.bias, gfab.local_conv.bias]))
        self.channels = c
        self.global_local = FusedConv.from_conv(both, relu=True)
        self.fc = copy.deepcopy(gfab.fc).requires_grad_(False)
        self.dense = nn.ModuleList([FusedConv.from_conv(seq[0], relu=True) for seq in lfeb.convs])
        self.fuse = FusedConv.from_conv(lfeb.fuse)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        gl = self.global_local(x)
        weights = torch.sigmoid(self.fc(gl[:, :self.channels].mean(dim=(2, 3))))
        x = x + gl[:, self.channels:] * weights[:, :, None, None]
        feats = [x]
        for conv in self.dense:
            feats.append(conv(torch.cat(feats, 1)))
        return x + self.fuse(torch.cat(feats, 1))


def harmonic_init_(conv: nn.Conv2d) -> nn.Conv2d:
    """Initialise a K-bin angle head so that its bins start as one smooth function of the angle.

    Bin ``k`` (centre ``theta_k``, :func:`~zoo.planar.decode.bin_centres`) gets the weights and bias
    ``(c + sqrt(2) (a cos 2 theta_k + b sin 2 theta_k)) / sqrt(3)`` of three default-initialised
    filters ``a``, ``b``, ``c``: the first circular harmonic of the angle plus a constant, each
    bin with the default's variance. At the start the best bin is then the direction of
    ``(a, b)`` - the angle a ``cos 2θ`` / ``sin 2θ`` head would read - and the gradient the bins
    send back into the network turns smoothly with the labelled angle, as a ``cos``/``sin``
    head's does, instead of pointing along K unrelated random directions. Training then sharpens
    the bins freely (nothing is tied after the start). Returns ``conv``.
    """
    k = conv.out_channels
    base = nn.Conv2d(conv.in_channels, 3, conv.kernel_size, padding=conv.padding, bias=conv.bias is not None)
    phi = 2 * bin_centres(k, dtype=base.weight.dtype)
    basis = torch.stack([torch.ones_like(phi), math.sqrt(2) * torch.cos(phi), math.sqrt(2) * torch.sin(phi)], 1)
    basis = basis[:, [1, 2, 0]] / math.sqrt(3)                      # columns for (a, b, c)
    with torch.no_grad():
        conv.weight.copy_(torch.einsum("kj,jchw->kchw", basis, base.weight))
        if conv.bias is not None:
            conv.bias.copy_(basis @ base.bias)
    return conv


def _up(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose2d(cin, cout, 4, stride=2, padding=1, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class GaussianGCNNNet(nn.Module):
    """``(B, C, H, W)`` -> dict of maps; see the module docstring.

    Keys: ``quality`` ``(B, 1, H, W)``, ``angle`` ``(B, K, H, W)`` (``ggt``) or ``cos`` and
    ``sin``, ``width``; with ``scales=3`` and ``all_scales`` also ``s2/<head>`` and ``s4/<head>``
    at ``ceil(H/2)`` and ``ceil(H/4)``. Any input size works (padded to a multiple of 16 inside,
    maps cropped back).
    """

    def __init__(self, input_channels: int = 1, channels: int = 16, dcn: bool = True, glff: bool = True,
                 ggt: bool = True, scales: int = 3, angle_bins: int = 18, dropout: float = 0.0,
                 angle_init: str = "random"):
        super().__init__()
        c = channels
        widths = (c, 2 * c, 4 * c, 4 * c, 8 * c)          # at 1, 1/2, 1/4, 1/8, 1/16
        self.stem = conv_bn_relu(input_channels, widths[0], 9)
        self.down1 = conv_bn_relu(widths[0], widths[1], 3, 2)
        self.down2 = conv_bn_relu(widths[1], widths[2], 3, 2)
        self.down3 = conv_bn_relu(widths[2], widths[3], 3, 2)
        block = DeformConvBNReLU if dcn else (lambda i, o, stride=1: conv_bn_relu(i, o, 3, stride))
        self.down4 = nn.Sequential(block(widths[3], widths[4], stride=2), block(widths[4], widths[4]))
        self.residual = nn.Sequential(*[ResidualBlock(widths[4]) for _ in range(5)])
        self.up4 = _up(widths[4], widths[3])
        self.glff4 = GLFF(widths[3]) if glff else nn.Identity()
        self.up3 = _up(widths[3], widths[2])
        self.glff3 = GLFF(widths[2]) if glff else nn.Identity()
        self.up2 = _up(widths[2], widths[1])
        self.up1 = _up(widths[1], widths[0])
        self.strides = STRIDES[:scales]
        head_channels = {1: widths[0], 2: widths[1], 4: widths[2]}
        angle = {"angle": angle_bins} if ggt else {"cos": 1, "sin": 1}
        outs = {"quality": 1, **angle, "width": 1}
        self.heads = nn.ModuleDict({
            str(s): nn.ModuleDict({k: nn.Conv2d(head_channels[s], n, 3, padding=1) for k, n in outs.items()})
            for s in self.strides
        })
        if ggt and angle_init == "harmonic":
            for heads in self.heads.values():
                harmonic_init_(heads["angle"])
        self.dropout = nn.Dropout(p=dropout)

    # True: forward runs the fast training path (zoo.planar.fast_train); set from model.fast_train
    fast_train: bool = False

    def forward(self, x: torch.Tensor, all_scales: bool = True) -> dict[str, torch.Tensor]:
        if self.fast_train:
            return self.forward_fast(x, all_scales)
        h, w = x.shape[-2:]
        x = pad_to_multiple(x, 16)
        e0 = self.stem(x)
        e1 = self.down1(e0)
        e2 = self.down2(e1)
        e3 = self.down3(e2)
        y = self.residual(self.down4(e3))
        y = self.glff4(self.up4(y) + e3)
        d4 = self.glff3(self.up3(y) + e2)
        d2 = self.up2(d4) + e1
        d1 = self.up1(d2) + e0
        feats = {1: d1, 2: d2, 4: d4}
        out = {}
        for s in (self.strides if all_scales else (1,)):
            f = self.dropout(feats[s])
            hs, ws = -(-h // s), -(-w // s)
            prefix = "" if s == 1 else f"s{s}/"
            for k, head in self.heads[str(s)].items():
                out[prefix + k] = head(f)[..., :hs, :ws]
        return out

    def forward_fast(self, x: torch.Tensor, all_scales: bool = True) -> dict[str, torch.Tensor]:
        """:meth:`forward` through :mod:`zoo.planar.fast_train` (phase convolutions, deformable
        convolutions by ``grid_sample``, merged heads per scale, channels-last; batch norm as the
        modules), from the same parameters."""
        h, w = x.shape[-2:]
        x = ft.channels_last(pad_to_multiple(x, 16))
        e0 = ft.sequential(x, self.stem)
        e1 = ft.sequential(e0, self.down1)
        e2 = ft.sequential(e1, self.down2)
        e3 = ft.sequential(e2, self.down3)
        y = ft.sequential(e3, self.down4)
        y = ft.sequential(y, self.residual)
        y = ft.sequential(ft.sequential(y, self.up4) + e3, self.glff4)
        d4 = ft.sequential(ft.sequential(y, self.up3) + e2, self.glff3)
        d2 = ft.sequential(d4, self.up2) + e1
        d1 = ft.sequential(d2, self.up1) + e0
        feats = {1: d1, 2: d2, 4: d4}
        out = {}
        for s in (self.strides if all_scales else (1,)):
            f = ft.dropout(feats[s], self.dropout)
            hs, ws = -(-h // s), -(-w // s)
            prefix = "" if s == 1 else f"s{s}/"
            for k, m in ft.heads(f, self.heads[str(s)]).items():
                out[prefix + k] = m[..., :hs, :ws]
        return out

    def fast_body(self) -> FastBody:
        """The inference path of :meth:`forward` with ``all_scales=False`` (the full-resolution
        heads, all that decoding reads; :func:`zoo.planar.fast.to_inference`)."""
        return FastBody(FastGaussianGCNNBody(self), self.heads["1"], pad_multiple=16)


class FastGaussianGCNNBody(nn.Module):
    """Gaussian-GCNN inference body: :meth:`GaussianGCNNNet.forward` up to the full-resolution
    features, BN folded into every convolution (deformable ones too), GLFF fused
    (:class:`FastGLFF`), channels-last."""

    def __init__(self, net: GaussianGCNNNet):
        super().__init__()
        seq = lambda m: nn.Sequential(*fast_layers(m))  # noqa: E731
        self.stem, self.down1, self.down2, self.down3 = seq(net.stem), seq(net.down1), seq(net.down2), seq(net.down3)
        self.down4 = seq(net.down4)
        self.residual = nn.Sequential(*[FastResidual(b) for b in net.residual])
        self.up4, self.up3, self.up2, self.up1 = seq(net.up4), seq(net.up3), seq(net.up2), seq(net.up1)
        self.glff4 = net.glff4.to_fast() if isinstance(net.glff4, GLFF) else nn.Identity()
        self.glff3 = net.glff3.to_fast() if isinstance(net.glff3, GLFF) else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e0 = self.stem(x)
        e1 = self.down1(e0)
        e2 = self.down2(e1)
        e3 = self.down3(e2)
        y = self.residual(self.down4(e3))
        y = self.glff4(self.up4(y) + e3)
        d4 = self.glff3(self.up3(y) + e2)
        d2 = self.up2(d4) + e1
        return self.up1(d2) + e0


class GaussianGCNN(PlanarGraspModule):
    """The Gaussian-guided GCNN as a zoo entry (every part a flag; defaults: the full model).

    Hyper-parameters (:class:`~zoo.planar.hparams.GaussianGCNNHParams`, every default there):

    - top level: ``dcn`` (deformable convolutions in the last stage of the feature extractor),
      ``glff`` (GLFF modules while reconstructing), ``ggt`` (Gaussian-guided targets: Gaussian
      quality about the centre line, K-bin Gaussian angle labels; ``False`` trains on GG-CNN
      targets, binary band and ``cos 2θ`` / ``sin 2θ``), ``scales`` (1: full resolution, 3: 1/4,
      1/2 and full, each supervised), ``angle_bins`` (K bins over ``[-π/2, π/2)``, ``ggt`` only),
      ``channels`` (stem width ``C``; the network widens to ``8C``), ``dropout`` (before the
      heads), ``input_mode``;
    - ``targets``: ``max_width``, ``band`` and, with ``ggt``, ``sigma_q`` (σ of the quality
      Gaussian across the centre line, a fraction of the opening;
      :func:`~zoo.planar.targets.ggt_targets`), ``sigma_a`` (σ of the angle label, in bins),
      ``sigma_jaw`` (σ of the decay along the jaw, a multiple of the jaw; ``inf`` = none),
      ``angle_overlap`` (the angle label where bands overlap: ``best`` or ``max``);
    - ``loss``: ``scale_weights`` (full, 1/2, 1/4; the first ``scales`` used), ``head_weights``
      (quality, angle, width), and with ``ggt`` ``angle_loss`` (``smooth_l1`` | ``softmax_ce``),
      ``angle_reduction`` (over the bins), ``angle_pixels`` (``all`` | ``graspable``),
      ``positive_weight`` (quality loss on graspable pixels); top level ``angle_init``
      (``random`` | ``harmonic`` start of the angle head);
    - ``decoding``: smoothing, ``nms_window``, ``quality_threshold``, ``jaw_ratio`` and
      ``angle_readout`` (``soft``: circular soft-argmax around the best bin, or ``argmax``;
      ``ggt`` only);
    - ``optim``: ``lr``, ``weight_decay``.
    """

    zoo_name = "gaussian_gcnn"
    input_size = (224, 224)
    size_multiple = 16
    variants: ClassVar[dict[str, dict[str, bool]]] = ABLATIONS

    hparams_class = GaussianGCNNHParams
    # GGT's angle loss was a Smooth-L1 regression of the K bins over every pixel with the
    # best-quality rectangle's label where bands overlap, before the cross-entropy became the default;
    # the quality Gaussian's σ_q was 1/12 of the opening before 1/3 was chosen on validation data
    earlier_defaults = {("loss", "angle_loss"): "smooth_l1", ("loss", "angle_pixels"): "all",
                        ("targets", "angle_overlap"): "best", ("targets", "sigma_q"): 1.0 / 12.0}
    _finest_only = False        # True inside predict_grasps: run the full-resolution heads only

    def build_network(self) -> nn.Module:
        hp = self.hp
        return GaussianGCNNNet(self.input_channels, hp.channels, dcn=hp.dcn, glff=hp.glff, ggt=hp.ggt,
                               scales=hp.scales, angle_bins=hp.angle_bins, dropout=hp.dropout,
                               angle_init=hp.angle_init)

    def forward(self, image: torch.Tensor, all_scales: bool | None = None) -> dict[str, torch.Tensor]:
        """Raw ``(B, C, H, W)`` image -> maps of every output scale, or only the full-resolution
        ones (all that decoding needs) with ``all_scales=False`` and inside :meth:`predict_grasps`."""
        if all_scales is None:
            all_scales = not self._finest_only
        return self.net(normalise_image(image, self.hp.input_mode), all_scales=all_scales)

    def encode_targets(self, grasps: torch.Tensor, size: tuple[int, int], stride: int = 1) -> dict[str, torch.Tensor]:
        """Targets of the maps at ``stride`` (1, 2, 4) from rectangles in input pixels."""
        t = self.hp.targets
        rects = scale_rects(grasps, 1.0 / stride)
        if self.hp.ggt:
            return ggt_targets(rects, size, angle_bins=self.hp.angle_bins, sigma_q=t.sigma_q, sigma_a=t.sigma_a,
                               sigma_jaw=t.sigma_jaw, max_width=t.max_width / stride, band=t.band,
                               angle_overlap=t.angle_overlap)
        return ggcnn_targets(rects, size, max_width=t.max_width / stride, band=t.band)

    def compute_loss(self, outputs: dict[str, torch.Tensor], grasps: torch.Tensor) -> dict[str, torch.Tensor]:
        """Weighted sum over scales and heads of the Smooth-L1 losses (angle bins summed)."""
        hp = self.hp
        wq, wa, ww = hp.loss.head_weights
        parts = {"quality": 0.0, "angle": 0.0, "width": 0.0}
        for stride, ws in zip(self.net.strides, hp.loss.scale_weights):
            pre = "" if stride == 1 else f"s{stride}/"
            t = self.encode_targets(grasps, outputs[pre + "quality"].shape[-2:], stride)
            lq = F.smooth_l1_loss(outputs[pre + "quality"], t["quality"], reduction="none")
            if hp.loss.positive_weight != 1:
                lq = torch.where(t["quality"] > 0, lq * hp.loss.positive_weight, lq)
            parts["quality"] = parts["quality"] + ws * wq * lq.mean()
            if hp.ggt:
                if hp.loss.angle_loss == "softmax_ce":
                    label = t["angle"] / t["angle"].sum(1, keepdim=True).clamp(min=1e-12)
                    la = -(label * F.log_softmax(outputs[pre + "angle"], 1)).sum(1, keepdim=True)
                else:
                    la = F.smooth_l1_loss(outputs[pre + "angle"], t["angle"], reduction="none").sum(1, keepdim=True)
                if hp.loss.angle_pixels == "graspable":
                    la = la * (t["quality"] > 0)
                la = la.mean()
                if hp.loss.angle_reduction == "mean":
                    la = la / hp.angle_bins
                elif hp.loss.angle_reduction == "energy":
                    la = la / self._angle_label_energy
            else:
                la = F.smooth_l1_loss(outputs[pre + "cos"], t["cos"]) + F.smooth_l1_loss(outputs[pre + "sin"], t["sin"])
            parts["angle"] = parts["angle"] + ws * wa * la
            parts["width"] = parts["width"] + ws * ww * F.smooth_l1_loss(outputs[pre + "width"], t["width"])
        parts["loss"] = parts["quality"] + parts["angle"] + parts["width"]
        return parts

    def ideal_outputs(self, targets: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The outputs of a net that fits ``targets`` (from :meth:`encode_targets`) exactly: the
        targets themselves, except the angle head of ``angle_loss=softmax_ce``, whose ideal is the
        logits whose softmax is the normalised label (``log`` of it; uniform where the label is 0)."""
        if not (self.hp.ggt and self.hp.loss.angle_loss == "softmax_ce"):
            return dict(targets)
        label = targets["angle"]
        norm = label / label.sum(1, keepdim=True).clamp(min=1e-12)
        return {**targets, "angle": norm.clamp(min=1e-12).log()}

    def _bin_scores(self, scores: torch.Tensor) -> torch.Tensor:
        """The angle head's outputs as the readout's bin scores: as they are (regressed labels), or
        their softmax over the bins (dimension 1) when trained with ``angle_loss=softmax_ce``."""
        return scores.softmax(1) if self.hp.loss.angle_loss == "softmax_ce" else scores

    @property
    def _angle_label_energy(self) -> float:
        """``sum_k label_k^2`` of the angle label of an angle at a bin centre: what the summed angle
        loss of an all-zero output is at a graspable pixel, in units of GG-CNN's ``cos^2 + sin^2 = 1``."""
        lab = angle_bin_labels(bin_centres(self.hp.angle_bins, dtype=torch.float64)[:1], self.hp.angle_bins,
                               self.hp.targets.sigma_a)
        return float((lab ** 2).sum())

    @property
    def _angle_window(self) -> int:
        return max(1, math.ceil(2 * self.hp.targets.sigma_a))     # soft-argmax: bins within 2 sigma_a

    def grasp_maps(self, outputs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Full-resolution maps -> smoothed ``(quality, angle [rad], width [px])``, each ``(B, H, W)``
        (whole maps, e.g. to draw them; :meth:`decode` reads the angle bins at the peaks only)."""
        if not self.hp.ggt:
            return super().grasp_maps(outputs)
        d = self.hp.decoding
        q = gaussian_blur(outputs["quality"], d.quality_sigma)[:, 0]
        bins = self._bin_scores(gaussian_blur(outputs["angle"], d.angle_sigma))
        angle = angle_from_bins(bins, d.angle_readout, window=self._angle_window)
        width = gaussian_blur(outputs["width"], d.width_sigma)[:, 0] * self.hp.targets.max_width
        return q, angle, width

    def decode(self, outputs: dict[str, torch.Tensor], n: int = 1) -> torch.Tensor:
        """Outputs -> ``(B, n, 6)`` rectangles ``(cx, cy, angle, width, jaw, quality)``, NaN where none.

        With GGT the K angle-bin maps and the width map are smoothed and read at the ``n`` peaks
        only (the same values as :meth:`grasp_maps` gives there, without smoothing whole maps).
        """
        if not self.hp.ggt:
            return super().decode(outputs, n)
        d = self.hp.decoding
        top, idx, safe, w = smoothed_peaks(outputs["quality"], n, d.nms_window, d.quality_threshold, d.quality_sigma)
        scores = self._bin_scores(gaussian_blur_at(outputs["angle"], safe, d.angle_sigma))  # (B, K, k)
        angle = angle_from_bins(scores[..., None], d.angle_readout, window=self._angle_window)[..., 0]
        width = gaussian_blur_at(outputs["width"], safe, d.width_sigma)[:, 0] * self.hp.targets.max_width
        return peak_rows(top, idx, angle, width, w, n=n, jaw_ratio=d.jaw_ratio)

    def predict_grasps(self, depth, rgb=None, n: int = 5):
        """As :meth:`PlanarGraspModule.predict_grasps`; only the full-resolution heads are run."""
        self._finest_only = True
        try:
            return super().predict_grasps(depth, rgb=rgb, n=n)
        finally:
            self._finest_only = False
