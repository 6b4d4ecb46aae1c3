"""The inference path of the planar networks: the same function as the training path, faster.

:func:`to_inference` turns the network of a planar zoo entry (GG-CNN, GG-CNN2, GR-ConvNet,
Gaussian-guided GCNN with any flags) into a :class:`FastPlanarNet`, a separate module (the
training network and its parameters are left untouched) that maps a raw ``(B, C, H, W)`` image
(metres, un-normalised) to the full-resolution maps, equal to the training path's
``model(image)`` (``all_scales=False`` for Gaussian-GCNN) to float rounding.

This module holds the generic fused operations below and the :class:`FastPlanarNet` driver; each
network builds its own fast body from them, in its ``fast_body()`` method beside its training
``forward`` (:class:`FastBody`; ``zoo/planar/ggcnn.py``, ``grconvnet.py``, ``gaussian_gcnn.py``),
so that the two forward passes are read together. What makes it fast, each measured on a 2-core CPU (``benchmarks/planar_latency.py``):

- **transposed convolutions as phase convolutions** (the sub-pixel view of Shi et al., 2016): a
  stride-``s`` transposed convolution with a ``k × k`` kernel equals ``s²`` ordinary
  ``ceil(k/s) × ceil(k/s)`` convolutions of its input, one per output phase, stacked as
  channels, then a pixel shuffle and a crop. Same FLOPs, but it runs as one dense convolution
  at the *input* resolution instead of a scatter at the output resolution - GG-CNN's last 9×9/3
  layer's convolution went from 19.7 ms to 3.8 ms (channels-last, 2 threads, quiet machine). A
  stride-1 transposed convolution is an ordinary convolution with the flipped kernel. In eager
  mode the ReLU and the pixel shuffle are one pass over memory (the phase channels ordered
  ``(r, c, o)``), and GG-CNN's crop is moved behind its unpadded heads (no copy of a cropped
  view);
- **batch norm folded** into the preceding (transposed or deformable) convolution's weights
  and bias (eval-mode statistics);
- **output heads folded into one convolution** (the four or three single-map heads read the
  same features: one convolution with their output channels stacked);
- **channels-last memory** (oneDNN's fast convolution layout on the CPU) for every feature
  map - also after a one-channel convolution and after a cropped phase output, where oneDNN
  would otherwise hand the next layer an NCHW or strided map - one-channel output maps
  returned contiguous, many-channel ones (angle bins) as channels-last views;
- **CPU batches in cache-sized chunks** (:class:`FastPlanarNet`), and Gaussian-GCNN's
  **deformable convolutions by** ``grid_sample`` **+ one matrix product**
  (:class:`FusedDeformConv`);
- run under ``torch.inference_mode`` by the callers (:meth:`PlanarGraspModule.predict_grasps`).

An inference process should also call :func:`zoo.runtime.retain_freed_memory` once (``zoo predict`` and
``zoo simulate`` do): with glibc's default allocator every forward pass maps its feature maps
afresh (see its figures).

The module is TorchScript-scriptable and exports to ONNX (:mod:`zoo.planar.export`); there
Gaussian-GCNN's deformable convolutions are ``torchvision.ops.deform_conv2d`` (BN folded).
"""
from __future__ import annotations

import copy
from typing import Dict, List, NamedTuple, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from zoo.runtime import retain_freed_memory

# retain_freed_memory lives in zoo.runtime; it is re-exported here for code that imported it from this module.
__all__ = ["FastPlanarNet", "FastBody", "to_inference", "fold_bn", "PhaseConvTranspose", "FusedConv", "FusedDeformConv",
           "FastResidual", "fast_layers", "merged_heads", "retain_freed_memory", "deform_conv2d_sampled",
           "phase_geometry", "phase_weight"]

CL = torch.channels_last


def fold_bn(weight: torch.Tensor, bias: torch.Tensor | None, bn: nn.BatchNorm2d | None,
            out_dim: int = 0) -> Tuple[torch.Tensor, torch.Tensor]:
    """``BN(conv(x; weight, bias))`` in eval mode as one convolution: ``(weight', bias')``.

    ``out_dim`` is the weight's output-channel dimension (0 for ``Conv2d``, 1 for ``ConvTranspose2d``).
    """
    w = weight.detach().clone()
    c = w.shape[out_dim]
    b = bias.detach().clone() if bias is not None else torch.zeros(c, dtype=w.dtype, device=w.device)
    if bn is None:
        return w, b
    scale = bn.weight.detach() / torch.sqrt(bn.running_var.detach() + bn.eps)
    shape = [1] * w.ndim
    shape[out_dim] = c
    return w * scale.view(shape), (b - bn.running_mean.detach()) * scale + bn.bias.detach()


class FusedConv(nn.Module):
    """``ReLU?(conv2d(x))`` with BN already folded into the weights."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, stride: Tuple[int, int], padding: Tuple[int, int],
                 dilation: Tuple[int, int], relu: bool):
        super().__init__()
        self.weight = nn.Parameter(weight.contiguous(memory_format=CL), requires_grad=False)
        self.bias = nn.Parameter(bias.contiguous(), requires_grad=False)
        self.stride, self.padding, self.dilation = list(stride), list(padding), list(dilation)
        self.relu = relu

    @classmethod
    def from_conv(cls, conv: nn.Conv2d, bn: nn.BatchNorm2d | None = None, relu: bool = False) -> "FusedConv":
        if conv.groups != 1 or conv.padding_mode != "zeros" or isinstance(conv.padding, str):
            raise NotImplementedError(f"fast path: unsupported convolution {conv}")
        w, b = fold_bn(conv.weight, conv.bias, bn)
        return cls(w, b, conv.stride, conv.padding, conv.dilation, relu)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # a one-channel input is NCHW- and channels-last-contiguous alike, and oneDNN then
        # answers NCHW: the next layer would run in the slow layout (GG-CNN2's second layer 2×)
        y = F.conv2d(x, self.weight, self.bias, self.stride, self.padding, self.dilation) \
            .contiguous(memory_format=torch.channels_last)
        return y.relu_() if self.relu else y


def phase_geometry(convt: nn.ConvTranspose2d) -> Tuple[int, int, int, int]:
    """``(lpad, rpad, start, gap)`` of a square ``ConvTranspose2d`` as a phase convolution
    (:class:`PhaseConvTranspose`): the phase convolution pads its input by ``lpad`` / ``rpad``
    and the pixel-shuffled map ``y`` equals the transposed convolution's output as
    ``y[..., start:len - gap, start:len - gap]`` (``gap = 0``: to the end). Independent of the
    input size."""
    s, k, p, op = convt.stride[0], convt.kernel_size[0], convt.padding[0], convt.output_padding[0]
    kk = -(-k // s)
    a = p // s                                                         # whole phase rows cropped at the start
    lpad = max(kk - 1 - a, 0)
    d = kk - 1 - lpad                                                  # phase rows skipped at the start
    start = p - s * d
    extent = k - 2 * p + op                                            # output length = (n-1) s + extent
    rows_minus_n = -(-(start + extent - s) // s)                       # phase rows needed - n
    rpad = max(rows_minus_n + kk - 1 - lpad, 0)
    # shuffled length s (n + lpad + rpad - K + 1); the output [start, start + (n-1) s + extent)
    gap = s * (lpad + rpad - kk + 2) - start - extent
    return lpad, rpad, start, gap


def phase_weight(weight: torch.Tensor, bias: torch.Tensor | None, stride: int) -> Tuple[torch.Tensor, torch.Tensor | None]:
    """A ``ConvTranspose2d``'s ``(Cin, Cout, k, k)`` weight and ``(Cout,)`` bias as the
    ``(Cout·s², Cin, K, K)`` weight and bias of its phase convolution (``K = ceil(k/s)``, phase
    channels ordered ``(o, r, c)`` for ``pixel_shuffle``; :class:`PhaseConvTranspose`).
    Differentiable: the training path computes it from the module's own parameters every step."""
    s = stride
    cin, cout, k = weight.shape[0], weight.shape[1], weight.shape[2]
    kk = -(-k // s)
    w = F.pad(weight, (0, kk * s - k, 0, kk * s - k))                  # taps k .. K*s-1 are zero
    # phase (r, c), tap (m, n) -> w[:, :, r + s (K-1-m), c + s (K-1-n)]
    w = w.view(cin, cout, kk, s, kk, s).flip(2).flip(4)               # (Cin, Cout, m, r, n, c)
    w = w.permute(1, 3, 5, 0, 2, 4).reshape(cout * s * s, cin, kk, kk)  # channel o*s*s + r*s + c
    return w, (bias.repeat_interleave(s * s) if bias is not None else None)


class PhaseConvTranspose(nn.Module):
    """A stride-``s`` ``ConvTranspose2d`` (+ folded BN, + ReLU) as ``s²`` phase convolutions.

    Output pixel ``o' = s·q + r`` of the (uncropped) transposed convolution only receives the
    kernel taps ``t = r + s·m``: phase ``r`` is an ordinary convolution of the input with the
    flipped taps ``w[r + s·(K-1-m)]``, ``K = ceil(k/s)``. The ``s²`` phases (both axes) are the
    output channels of one convolution, ordered for ``pixel_shuffle``; the transposed
    convolution's ``padding``/``output_padding`` become a crop whose start and end offsets do
    not depend on the input size (so the module is shape-polymorphic, also in ONNX). Phase rows
    that the crop would drop entirely are not computed.
    """

    def __init__(self, convt: nn.ConvTranspose2d, bn: nn.BatchNorm2d | None = None, relu: bool = False):
        super().__init__()
        if convt.groups != 1 or tuple(convt.dilation) != (1, 1) or convt.stride[0] != convt.stride[1] \
                or convt.kernel_size[0] != convt.kernel_size[1] or convt.padding[0] != convt.padding[1] \
                or convt.output_padding[0] != convt.output_padding[1]:
            raise NotImplementedError(f"fast path: unsupported transposed convolution {convt}")
        s = convt.stride[0]
        w, b = fold_bn(convt.weight, convt.bias, bn, out_dim=1)          # (Cin, Cout, k, k)
        cout = w.shape[1]
        w, b = phase_weight(w, b, s)
        lpad, rpad, start, gap = phase_geometry(convt)
        self.weight = nn.Parameter(w.contiguous(memory_format=CL), requires_grad=False)
        self.bias = nn.Parameter(b.contiguous(), requires_grad=False)
        # the same channels ordered (r, c, o) for the one-pass ReLU + shuffle of eager mode
        order = torch.arange(cout * s * s).view(cout, s, s).permute(1, 2, 0).reshape(-1)
        self.register_buffer("weight_rco", w[order].contiguous(memory_format=CL), persistent=False)
        self.register_buffer("bias_rco", b[order].contiguous(), persistent=False)
        self.stride, self.lpad, self.rpad, self.start, self.gap = s, lpad, rpad, start, gap
        self.relu = relu
        # True: return the uncropped map and let the caller crop later (after an unpadded
        # convolution, which commutes with the crop: no copy of the large cropped view)
        self.defer_crop = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        fused = self.relu and self.stride > 1 and not torch.jit.is_scripting() and not torch.jit.is_tracing() \
            and not torch.compiler.is_compiling() \
            and x.is_contiguous(memory_format=torch.channels_last)
        weight, bias = (self.weight_rco, self.bias_rco) if fused else (self.weight, self.bias)
        if self.lpad == self.rpad:
            y = F.conv2d(x, weight, bias, padding=self.lpad)
        else:
            y = F.conv2d(F.pad(x, [self.lpad, self.rpad, self.lpad, self.rpad]), weight, bias)
        if fused and y.is_contiguous(memory_format=torch.channels_last):
            y = self._relu_pixel_shuffle_cl(y)
        else:
            if fused:           # (r, c, o) channels back to pixel_shuffle's (o, r, c)
                y = y.view(y.shape[0], self.stride * self.stride, -1, y.shape[2], y.shape[3]).transpose(1, 2).flatten(1, 2)
            if self.relu:
                y = y.relu_()
            if self.stride > 1:
                y = F.pixel_shuffle(y, self.stride)
        if self.defer_crop:
            return y
        if self.gap > 0:
            y = y[:, :, self.start:-self.gap, self.start:-self.gap]
        elif self.start > 0:
            y = y[:, :, self.start:, self.start:]
        # a cropped view is no layout oneDNN takes directly (the next convolution would reorder it,
        # or fall back to the slow kernel): one copy of the map here instead
        return y.contiguous(memory_format=torch.channels_last)

    @torch.jit.unused
    def _relu_pixel_shuffle_cl(self, y):
        # type: (Tensor) -> Tensor
        """``pixel_shuffle(relu(y), s)`` in one pass over memory, for a channels-last ``y`` whose
        channels are ordered ``(r, c, o)`` (phase row, phase column, output channel): the shuffle is
        then a permuted view of the buffer with whole output-channel rows contiguous, and the ReLU
        writes it into a fresh channels-last result (eager mode; TorchScript and ONNX tracing use
        ``relu_`` and ``pixel_shuffle`` on the ``(o, r, c)`` weights)."""
        s = self.stride
        b, c, h, w = y.shape
        o = c // (s * s)
        view = y.permute(0, 2, 3, 1).view(b, h, w, s, s, o).permute(0, 1, 3, 2, 4, 5)   # (B, h, r, w, c, o)
        out = torch.empty((b, h, s, w, s, o), dtype=y.dtype, device=y.device)
        torch.clamp_min(view, 0.0, out=out)
        return out.view(b, h * s, w * s, o).permute(0, 3, 1, 2)


class FusedDeformConv(nn.Module):
    """Deformable 3×3 convolution (offsets from a regular convolution) with BN folded, + ReLU.

    In eager mode on the CPU the deformable convolution runs as :func:`deform_conv2d_sampled`
    (one ``grid_sample`` of every tap, then one matrix product) - the same function as
    torchvision's ``deform_conv2d`` to float rounding, 3.6× faster for Gaussian-GCNN's
    1/16-resolution layers at batch 2 and 8× at batch 16 (128 channels, 14×14, 2 threads), where
    torchvision's CPU kernel was 40% of the DCN variants' forward pass. On a GPU, in TorchScript
    and in ONNX export (``DeformConv``) it is torchvision's operator.
    """

    def __init__(self, block: nn.Module):
        super().__init__()
        self.offset = FusedConv.from_conv(block.offset)
        conv = block.conv
        w, b = fold_bn(conv.weight, conv.bias, block.bn)
        self.weight = nn.Parameter(w.contiguous(), requires_grad=False)
        self.bias = nn.Parameter(b, requires_grad=False)
        self.stride, self.padding, self.dilation = list(conv.stride), list(conv.padding), list(conv.dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        offset = self.offset(x)
        if not torch.jit.is_scripting() and not torch.jit.is_tracing() and x.device.type == "cpu" \
                and x.shape[-2] > 1 and x.shape[-1] > 1:
            y = self._sampled(x, offset)
        else:
            mask = torch.zeros((x.shape[0], 1), device=x.device, dtype=x.dtype)
            y = torch.ops.torchvision.deform_conv2d(x.contiguous(), self.weight, offset.contiguous(), mask, self.bias,
                                                    self.stride[0], self.stride[1], self.padding[0], self.padding[1],
                                                    self.dilation[0], self.dilation[1], 1, 1, False)
        return F.relu(y).contiguous(memory_format=torch.channels_last)

    @torch.jit.unused
    def _sampled(self, x, offset):
        # type: (Tensor, Tensor) -> Tensor
        return deform_conv2d_sampled(x, self.weight, offset, self.bias, self.stride, self.padding, self.dilation)


def deform_conv2d_sampled(x: torch.Tensor, weight: torch.Tensor, offset: torch.Tensor, bias: torch.Tensor | None,
                          stride=(1, 1), padding=(0, 0), dilation=(1, 1)) -> torch.Tensor:
    """torchvision's ``deform_conv2d`` (one offset group, no modulation mask) by bilinear sampling.

    Tap ``k = i·kw + j`` of output pixel ``(oy, ox)`` reads the input at ``(oy·sy - py + i·dy +
    Δy, ox·sx - px + j·dx + Δx)``, the offsets ``(Δy, Δx)`` being ``offset``'s channels ``2k`` and
    ``2k + 1``. ``grid_sample`` (bilinear, zero padding, corner-aligned coordinates) reads all taps
    of all pixels at once - outside the image, corners count as zero, as in torchvision - and one
    matrix product with the ``(Cout, Cin·kh·kw)`` weights sums them. Inputs of height or width 1
    cannot be normalised to ``grid_sample``'s coordinates: use torchvision's operator there.
    """
    b, c, h, w = x.shape
    cout, cin, kh, kw = weight.shape
    if cin != c or offset.shape[1] != 2 * kh * kw:
        raise ValueError(f"deform_conv2d_sampled: input {tuple(x.shape)}, weight {tuple(weight.shape)} and "
                         f"offset {tuple(offset.shape)} do not match (one offset group)")
    ho, wo = offset.shape[-2:]
    off = offset.reshape(b, kh * kw, 2, ho, wo)
    dev, dt = x.device, x.dtype
    tap_y = (torch.arange(kh, device=dev, dtype=dt) * dilation[0]).repeat_interleave(kw).view(1, -1, 1, 1)
    tap_x = (torch.arange(kw, device=dev, dtype=dt) * dilation[1]).repeat(kh).view(1, -1, 1, 1)
    row = (torch.arange(ho, device=dev, dtype=dt) * stride[0] - padding[0]).view(1, 1, -1, 1)
    col = (torch.arange(wo, device=dev, dtype=dt) * stride[1] - padding[1]).view(1, 1, 1, -1)
    gy = (row + tap_y + off[:, :, 0]) * (2.0 / (h - 1)) - 1.0               # (B, K, Ho, Wo)
    gx = (col + tap_x + off[:, :, 1]) * (2.0 / (w - 1)) - 1.0
    grid = torch.stack([gx, gy], -1).view(b, kh * kw * ho, wo, 2)
    taps = F.grid_sample(x.contiguous(), grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    y = torch.matmul(weight.reshape(cout, -1), taps.view(b, c * kh * kw, ho * wo))   # (B, Cout, Ho·Wo)
    if bias is not None:
        y = y + bias.view(1, -1, 1)
    return y.view(b, cout, ho, wo)


class FastResidual(nn.Module):
    """GR-ConvNet's residual block with both batch norms folded."""

    def __init__(self, block: nn.Module):
        super().__init__()
        self.conv1 = FusedConv.from_conv(block.conv1, block.bn1, relu=True)
        self.conv2 = FusedConv.from_conv(block.conv2, block.bn2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(self.conv1(x))


class FastBody(NamedTuple):
    """What a planar network's ``fast_body()`` returns to :func:`to_inference`.

    ``body``: a module mapping the normalised, padded, channels-last image to the heads' input
    (built from the trained network's layers with the fused operations of this module; it may
    define ``deferred_crop(heads) -> (start, gap)`` to move its last crop behind unpadded heads);
    ``heads``: the network's single-map heads (merged into one convolution here);
    ``pad_multiple``: the multiple the training network pads its input to inside (1 = none).
    """

    body: nn.Module
    heads: nn.ModuleDict
    pad_multiple: int = 1


def _normalise(image: torch.Tensor, mode: str) -> torch.Tensor:
    """:func:`zoo.planar.preprocess.normalise_image`, TorchScript-friendly (shapes checked by the caller)."""
    centred = image - image.mean(dim=(2, 3), keepdim=True)
    if mode == "rgb":
        return centred
    depth = centred[:, :1].clamp(-1.0, 1.0)
    if mode == "rgbd":
        return torch.cat([depth, centred[:, 1:]], 1)
    return depth


def merged_heads(heads: nn.ModuleDict) -> Tuple[FusedConv, List[str], List[int]]:
    """The single-map heads reading the same features as one convolution: ``(conv, names, sizes)``."""
    convs = list(heads.values())
    k = convs[0]
    for c in convs:
        if c.kernel_size != k.kernel_size or c.padding != k.padding or c.stride != k.stride or c.dilation != k.dilation:
            raise NotImplementedError("fast path: heads of different geometry")
    w = torch.cat([c.weight.detach() for c in convs], 0)
    b = torch.cat([c.bias.detach() if c.bias is not None else torch.zeros(c.out_channels) for c in convs], 0)
    return FusedConv(w, b, k.stride, k.padding, k.dilation, relu=False), list(heads.keys()), [c.out_channels for c in convs]


def fast_layers(seq: nn.Sequential) -> List[nn.Module]:
    """Fast layers of a ``Sequential`` of Conv2d / ConvTranspose2d / BatchNorm2d / ReLU / pooling /
    upsampling, and of blocks that convert themselves (a ``to_fast()`` method, e.g. Gaussian-GCNN's
    deformable convolution)."""
    mods = list(seq)
    out: List[nn.Module] = []
    i = 0
    while i < len(mods):
        m = mods[i]
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)):
            bn = mods[i + 1] if i + 1 < len(mods) and isinstance(mods[i + 1], nn.BatchNorm2d) else None
            j = i + 1 + (bn is not None)
            relu = j < len(mods) and isinstance(mods[j], nn.ReLU)
            if isinstance(m, nn.ConvTranspose2d):
                out.append(PhaseConvTranspose(m, bn, relu))
            else:
                out.append(FusedConv.from_conv(m, bn, relu))
            i = j + relu
        elif callable(getattr(m, "to_fast", None)):
            out.append(m.to_fast())
            i += 1
        elif isinstance(m, nn.Sequential):
            out.extend(fast_layers(m))
            i += 1
        elif isinstance(m, (nn.MaxPool2d, nn.Upsample, nn.ReLU, nn.Identity, nn.Dropout)):
            if not isinstance(m, (nn.Identity, nn.Dropout)):
                out.append(copy.deepcopy(m))
            i += 1
        else:
            raise NotImplementedError(f"fast path: unsupported layer {type(m).__name__}")
    return out


class FastPlanarNet(nn.Module):
    """Raw ``(B, C, H, W)`` image -> dict of full-resolution maps (the training path's keys).

    Build it with :func:`to_inference` (or ``model.to_inference()``). ``pad_multiple``: inputs
    are replicate-padded on the bottom/right to this multiple inside, as the training network
    does (GR-ConvNet 4, Gaussian-GCNN 16; 1 = none), and the maps cropped back.
    ``size_multiple``: the model's (what ``predict_grasps`` pads to; exported graphs expect it).

    **Cache-sized chunks** (eager mode, CPU): a batch is run in chunks of as many images as keep
    the largest feature map under ``chunk_bytes`` (default 8 MiB; ``0`` = whole batches), then
    concatenated - the images are independent, so the maps are the same. The small-channel
    layers of these networks are limited by memory traffic, not arithmetic, once a batch's
    feature maps outgrow the caches: measured on a 2-core CPU at batch 16, in chunks of the size
    the 8 MiB default picks, GG-CNN 18.4 -> 11.7 ms per image (300×300, chunks of 1), GG-CNN2
    26.6 -> 16.8 (1), GR-ConvNet 92 -> 80 (1), Gaussian-GCNN 16.3 -> 10.7 (224×224, chunks of 2). ``bytes_per_pixel`` (the largest feature map per input
    pixel, in bytes) is measured once when the module is built. On a GPU, TorchScript or ONNX,
    batches run whole.
    """

    chunk_bytes: int = 8 << 20

    def __init__(self, body: nn.Module, heads: FusedConv, names: List[str], sizes: List[int], input_mode: str,
                 input_channels: int, pad_multiple: int = 1, size_multiple: int = 1):
        super().__init__()
        self.size_multiple = size_multiple
        deferred_crop = getattr(body, "deferred_crop", None)      # a body that can move its last crop behind the heads
        self.crop_start, self.crop_gap = deferred_crop(heads) if deferred_crop is not None else (0, 0)
        self.body = body
        self.heads = heads
        self.names = names
        self.sizes = sizes
        self.input_mode = input_mode
        self.input_channels = input_channels
        self.pad_multiple = pad_multiple
        self.bytes_per_pixel = self._probe_bytes_per_pixel()

    @torch.jit.unused
    def _probe_bytes_per_pixel(self) -> float:
        """Bytes of the largest module output per input pixel, from one small forward pass."""
        side = max(self.size_multiple, self.pad_multiple, 1)
        side *= -(-64 // side)
        largest = [0]

        def hook(module, inputs, output):
            if isinstance(output, torch.Tensor):
                largest[0] = max(largest[0], output.numel() * output.element_size())

        hooks = [m.register_forward_hook(hook) for m in self.modules() if m is not self]
        try:
            p = next(self.parameters())
            with torch.no_grad():
                self._maps(torch.zeros(1, self.input_channels, side, side, dtype=p.dtype, device=p.device))
        finally:
            for h in hooks:
                h.remove()
        return largest[0] / float(side * side)

    def _maps(self, image: torch.Tensor) -> torch.Tensor:
        """The maps stacked as channels, ``(B, sum(sizes), H, W)``, channels-last."""
        h, w = image.shape[-2], image.shape[-1]
        x = _normalise(image, self.input_mode)
        m = self.pad_multiple
        ph, pw = (m - h % m) % m, (m - w % m) % m
        if ph > 0 or pw > 0:
            x = F.pad(x, [0, pw, 0, ph], mode="replicate")
        y = self.heads(self.body(x.contiguous(memory_format=torch.channels_last)))
        if self.crop_gap > 0:
            y = y[:, :, self.crop_start:-self.crop_gap, self.crop_start:-self.crop_gap]
        elif self.crop_start > 0:
            y = y[:, :, self.crop_start:, self.crop_start:]
        if ph > 0 or pw > 0:
            y = y[:, :, :h, :w]
        return y

    @torch.jit.unused
    def _chunk_size(self, image):
        # type: (Tensor) -> int
        if self.chunk_bytes <= 0 or image.device.type != "cpu" or torch.compiler.is_compiling():
            return image.shape[0]
        per_image = self.bytes_per_pixel * image.shape[-2] * image.shape[-1]
        return max(1, int(self.chunk_bytes // max(per_image, 1.0)))

    def forward(self, image: torch.Tensor) -> Dict[str, torch.Tensor]:
        if image.dim() != 4 or image.shape[1] != self.input_channels:
            raise ValueError("input must be (B, " + str(self.input_channels) + ", H, W) for input mode " + self.input_mode)
        step = image.shape[0]
        if not torch.jit.is_scripting() and not torch.jit.is_tracing():
            step = self._chunk_size(image)
        if step < image.shape[0]:
            y = torch.cat([self._maps(image[i:i + step]) for i in range(0, image.shape[0], step)])
        else:
            y = self._maps(image)
        # One-channel maps are copied out contiguous (the decoder smooths them whole); a
        # many-channel map (Gaussian-GCNN's angle bins, read at the peaks only) stays a view of the
        # channels-last heads: turning 20 such channels NCHW cost 2.7 ms per 2 images at 224×224,
        # the per-map copies 0.35 ms.
        out: Dict[str, torch.Tensor] = {}
        c = 0
        for name, size in zip(self.names, self.sizes):
            out[name] = y[:, c:c + size].contiguous() if size == 1 else y[:, c:c + size]
            c += size
        return out


def to_inference(model: nn.Module) -> FastPlanarNet:
    """The fast inference module of a planar zoo entry (a ``PlanarGraspModule``), in eval mode.

    The network (``model.net``) supplies its own fast body: its ``fast_body()`` method returns a
    :class:`FastBody` (each planar network defines it beside its training ``forward``); this
    function merges the heads and wraps the body in the :class:`FastPlanarNet` driver. A copy:
    later changes of the model's weights are not seen (``PlanarGraspModule`` rebuilds it when its
    parameters change). Raises ``NotImplementedError`` for a network without ``fast_body()``.
    """
    net = model.net
    make_body = getattr(net, "fast_body", None)
    if make_body is None:
        raise NotImplementedError(f"no fast inference path for {type(net).__name__}: give the network a fast_body() "
                                  "method returning a zoo.planar.fast.FastBody, or set fast_inference = False "
                                  "on the model class to run the training network")
    with torch.no_grad():
        spec = make_body()
        head, names, sizes = merged_heads(spec.heads)
        fast = FastPlanarNet(spec.body, head, names, sizes, model.hparams.input_mode, model.input_channels,
                             spec.pad_multiple, int(model.size_multiple))
    p = next(model.parameters())
    return fast.to(device=p.device, dtype=p.dtype).eval().requires_grad_(False)
