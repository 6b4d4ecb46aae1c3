"""The fast training path of the planar networks: the same function and the same gradients as
their plain ``forward``, computed through the formulations of the inference path
(:mod:`zoo.planar.fast`), with the parameters left where they are.

Each function here takes a plain module (``nn.Conv2d``, ``nn.ConvTranspose2d``, a ``ModuleDict``
of heads, ...) and computes its output from the module's own ``nn.Parameter`` tensors, so
autograd sends the gradients to the same parameters, the optimiser and ``state_dict`` see the
same tensors and checkpoints are unchanged. Batch norm runs as the module itself (training-mode
statistics, running averages updated), never folded. What differs from the plain path:

- **transposed convolutions as phase convolutions** (:func:`conv_transpose`): the module's
  ``(Cin, Cout, k, k)`` weight is rearranged every step (:func:`~zoo.planar.fast.phase_weight`,
  differentiable) into the ``s²`` phase filters of one dense convolution at the input
  resolution, followed by ``pixel_shuffle`` and a crop - oneDNN's transposed convolution
  scatters at the output resolution, forward and backward;
- **single-map heads merged** into one convolution (:func:`heads`: ``torch.cat`` of their weights
  and biases, the output split into channel views);
- **channels-last activations** throughout (oneDNN's fast layout for convolution forward and
  backward);
- deformable convolutions by ``grid_sample`` + one matrix product
  (:func:`~zoo.planar.fast.deform_conv2d_sampled`, differentiable in the input, the offsets
  and the weight) instead of torchvision's CPU kernel.

The networks call these from their ``forward`` when their ``fast_train`` attribute is true
(set from ``model.fast_train``, :class:`~zoo.planar.hparams.PlanarHParams`); ``fast_train=False``
runs the plain modules. ``tests/test_planar_fast_train.py`` checks losses, every gradient and
short Adam runs of the two paths against each other.
"""
from __future__ import annotations

from typing import Dict, Tuple

import torch
import torch.nn.functional as F
from torch import nn

from zoo.planar.fast import deform_conv2d_sampled, phase_geometry, phase_weight

__all__ = ["channels_last", "conv", "conv_transpose", "heads", "split_channels", "dropout", "sequential",
           "deform_conv_bn_relu"]

CL = torch.channels_last


def channels_last(x: torch.Tensor) -> torch.Tensor:
    """``x`` in channels-last memory (a copy only where it is not already)."""
    return x.contiguous(memory_format=CL)


def conv(x: torch.Tensor, m: nn.Conv2d) -> torch.Tensor:
    """``m(x)`` from ``m``'s parameters, the result channels-last (a one-channel input is
    NCHW- and channels-last-contiguous alike, and oneDNN may answer NCHW). An unpadded 1×1
    convolution of a channels-last map is a matrix product of its pixels (``F.linear``; PyTorch
    would run it as its slow im2col convolution)."""
    if m.padding_mode != "zeros" or isinstance(m.padding, str):
        raise NotImplementedError(f"fast training path: unsupported convolution {m}")
    if tuple(m.kernel_size) == (1, 1) and tuple(m.stride) == (1, 1) and tuple(m.padding) == (0, 0) \
            and m.groups == 1 and x.dim() == 4:
        y = F.linear(channels_last(x).permute(0, 2, 3, 1), m.weight.view(m.out_channels, m.in_channels), m.bias)
        return y.permute(0, 3, 1, 2)
    return channels_last(F.conv2d(x, m.weight, m.bias, m.stride, m.padding, m.dilation, m.groups))


class _SplitChannels(torch.autograd.Function):
    """``y`` split into channel blocks whose gradients are gathered back into one channels-last
    tensor (slicing's own backward would add zero-filled NCHW maps, and the layer before would
    then mix layouts)."""

    @staticmethod
    def forward(ctx, y: torch.Tensor, sizes: Tuple[int, ...]):
        ctx.shape, ctx.sizes, ctx.dtype, ctx.device = y.shape, sizes, y.dtype, y.device
        out, i = [], 0
        for n in sizes:
            out.append(y[:, i:i + n])
            i += n
        return tuple(out)

    @staticmethod
    def backward(ctx, *grads):
        g = torch.empty(ctx.shape, dtype=ctx.dtype, device=ctx.device, memory_format=CL)
        i = 0
        for n, gi in zip(ctx.sizes, grads):
            if gi is None:
                g[:, i:i + n].zero_()
            else:
                g[:, i:i + n].copy_(gi)
            i += n
        return g, None


def split_channels(y: torch.Tensor, sizes) -> Tuple[torch.Tensor, ...]:
    """``y[:, 0:n0], y[:, n0:n0+n1], ...`` (views) with a channels-last gradient."""
    return _SplitChannels.apply(y, tuple(int(n) for n in sizes))


class _ShuffleCrop(torch.autograd.Function):
    """``crop(pixel_shuffle(relu?(y)))`` for a phase-convolution output ``y`` whose ``s²·o``
    channels are ordered ``(r, c, o)`` (phase row, phase column, output channel), channels-last
    in and out.

    In channels-last memory such a ``y`` is ``(B, h, w, r, c, o)`` and the shuffled map
    ``(B, h, r, w, c, o)``: the shuffle is one permuted copy whose inner ``(c, o)`` runs are
    contiguous on both sides, with the ReLU fused into it; the backward pass is one
    ``threshold_backward`` (or copy) the other way. A crop is a second copy (forward) and a
    zero-filled map (backward).
    """

    @staticmethod
    def forward(ctx, y: torch.Tensor, s: int, relu: bool, start: int, gap: int) -> torch.Tensor:
        b, ch, h, w = y.shape
        o = ch // (s * s)
        y6 = y.permute(0, 2, 3, 1).reshape(b, h, w, s, s, o).permute(0, 1, 3, 2, 4, 5)   # (B, h, r, w, c, o)
        full = torch.empty((b, h, s, w, s, o), dtype=y.dtype, device=y.device)
        if relu:
            torch.clamp_min(y6, 0.0, out=full)
        else:
            full.copy_(y6)
        full = full.view(b, h * s, w * s, o)
        ctx.s, ctx.relu, ctx.start, ctx.gap, ctx.shape = s, relu, start, gap, (b, h, w, o)
        ctx.save_for_backward(full if relu else None)
        out = full[:, start:h * s - gap, start:w * s - gap].contiguous() if start or gap else full
        return out.permute(0, 3, 1, 2)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        s, relu, start, gap = ctx.s, ctx.relu, ctx.start, ctx.gap
        b, h, w, o = ctx.shape
        (full,) = ctx.saved_tensors
        g = grad.permute(0, 2, 3, 1)                                    # (B, Ho, Wo, o)
        if start or gap:
            g_full = torch.zeros((b, h * s, w * s, o), dtype=grad.dtype, device=grad.device)
            g_full[:, start:h * s - gap, start:w * s - gap] = g
            g = g_full
        g6 = g.reshape(b, h, s, w, s, o).permute(0, 1, 3, 2, 4, 5)      # (B, h, w, r, c, o)
        gy = torch.empty((b, h, w, s, s, o), dtype=grad.dtype, device=grad.device)
        if relu:
            f6 = full.view(b, h, s, w, s, o).permute(0, 1, 3, 2, 4, 5)
            torch.ops.aten.threshold_backward.grad_input(g6, f6, 0.0, grad_input=gy)
        else:
            gy.copy_(g6)
        return gy.view(b, h, w, s * s * o).permute(0, 3, 1, 2), None, None, None, None


def conv_transpose(x: torch.Tensor, m: nn.ConvTranspose2d, relu: bool = False, crop: bool = True) -> torch.Tensor:
    """``m(x)`` (then ReLU with ``relu``) as one phase convolution + pixel shuffle + crop, from
    ``m``'s own weight and bias (see :class:`~zoo.planar.fast.PhaseConvTranspose`); channels-last.
    ``crop=False``: the uncropped shuffled map (the caller crops by :func:`~zoo.planar.fast.phase_geometry`'s
    ``start`` and ``gap``, e.g. after an unpadded convolution, which commutes with the crop)."""
    if m.groups != 1 or tuple(m.dilation) != (1, 1) or m.stride[0] != m.stride[1] \
            or m.kernel_size[0] != m.kernel_size[1] or m.padding[0] != m.padding[1] \
            or m.output_padding[0] != m.output_padding[1]:
        raise NotImplementedError(f"fast training path: unsupported transposed convolution {m}")
    s = m.stride[0]
    w, b = phase_weight(m.weight, m.bias, s)
    lpad, rpad, start, gap = phase_geometry(m)
    if not crop:
        start = gap = 0
    if s > 1:       # phase channels (o, r, c) -> (r, c, o): the shuffle then reads whole pixels
        cout = m.out_channels
        w = w.view(cout, s, s, *w.shape[1:]).permute(1, 2, 0, 3, 4, 5).reshape(w.shape)
        b = b.view(cout, s, s).permute(1, 2, 0).reshape(-1) if b is not None else None
    if lpad == rpad:
        y = F.conv2d(x, w, b, padding=lpad)
    else:
        y = F.conv2d(F.pad(x, [lpad, rpad, lpad, rpad]), w, b)
    if s > 1:
        return _ShuffleCrop.apply(channels_last(y), s, relu, start, gap)
    if relu:
        y = F.relu(y)
    if gap > 0:
        y = y[:, :, start:-gap, start:-gap]
    elif start > 0:
        y = y[:, :, start:, start:]
    return channels_last(y)


def heads(x: torch.Tensor, convs: nn.ModuleDict, crop: Tuple[int, int] = (0, 0)) -> Dict[str, torch.Tensor]:
    """``{name: conv(x)}`` of heads of one geometry reading the same ``x``, as one convolution
    with their weights concatenated; the maps are channel views of its output, cropped by
    ``crop = (start, gap)`` (rows and columns ``start .. len - gap``)."""
    mods = list(convs.values())
    k = mods[0]
    for c in mods:
        if c.kernel_size != k.kernel_size or c.padding != k.padding or c.stride != k.stride \
                or c.dilation != k.dilation or c.groups != 1 or c.padding_mode != "zeros":
            raise NotImplementedError("fast training path: heads of different geometry")
    w = torch.cat([c.weight for c in mods], 0)
    bias = None
    if any(c.bias is not None for c in mods):
        bias = torch.cat([c.bias if c.bias is not None else c.weight.new_zeros(c.out_channels) for c in mods], 0)
    y = F.conv2d(x, w, bias, k.stride, k.padding, k.dilation)
    start, gap = crop
    if start or gap:
        y = y[:, :, start:y.shape[-2] - gap, start:y.shape[-1] - gap]
    return dict(zip(convs.keys(), split_channels(y, [c.out_channels for c in mods])))


def dropout(x: torch.Tensor, m: nn.Dropout) -> torch.Tensor:
    """``m(x)`` for a channels-last ``x`` with the mask drawn in NCHW order, so that the same
    random state gives the plain path's mask (``F.dropout`` draws in the input's memory order)."""
    if not m.training or m.p == 0:
        return x
    if m.p == 1:
        return x * 0
    noise = torch.empty(x.shape, dtype=x.dtype, device=x.device).bernoulli_(1 - m.p).div_(1 - m.p)
    return x * noise


def deform_conv_bn_relu(x: torch.Tensor, block: nn.Module) -> torch.Tensor:
    """Gaussian-GCNN's ``DeformConvBNReLU`` block by ``grid_sample`` + one matrix product."""
    offset = conv(x, block.offset)
    c = block.conv
    y = deform_conv2d_sampled(x, c.weight, offset, c.bias, c.stride, c.padding, c.dilation)
    return F.relu(block.bn(channels_last(y)))


def sequential(x: torch.Tensor, seq) -> torch.Tensor:
    """``seq(x)`` for a ``Sequential`` (or a list) of Conv2d / ConvTranspose2d / BatchNorm2d / ReLU / pooling /
    upsampling / dropout / identity, and of blocks with a ``forward_fast`` method, through the
    functions of this module."""
    if callable(getattr(seq, "forward_fast", None)):
        return seq.forward_fast(x)
    mods = list(seq) if isinstance(seq, (nn.Sequential, list, tuple)) else [seq]
    i = 0
    while i < len(mods):
        m = mods[i]
        if isinstance(m, nn.ConvTranspose2d):
            relu = i + 1 < len(mods) and isinstance(mods[i + 1], nn.ReLU)
            x = conv_transpose(x, m, relu=relu)
            i += 1 + relu
            continue
        if isinstance(m, nn.Conv2d):
            x = conv(x, m)
        elif isinstance(m, nn.ReLU):
            x = F.relu(x, inplace=m.inplace)
        elif isinstance(m, nn.Dropout):
            x = dropout(x, m)
        elif isinstance(m, nn.Sequential) or callable(getattr(m, "forward_fast", None)):
            x = sequential(x, m)
        elif isinstance(m, (nn.BatchNorm2d, nn.MaxPool2d, nn.Upsample, nn.Identity)):
            x = m(x)
        else:
            raise NotImplementedError(f"fast training path: unsupported layer {type(m).__name__}")
        i += 1
    return x
