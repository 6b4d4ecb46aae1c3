"""Exact intersection over union of oriented grasp rectangles, and the rectangle metric.

Method
------
For a pair of rectangles ``A``, ``B`` (rows ``(cx, cy, angle, width, jaw)``, see
:mod:`zoo.geometry.rectangles`) the corners of A are written in B's own frame: origin at B's
centre, first axis along B's grasp axis, second along its jaw. There B is the axis-aligned box
``|x| <= |width_B| / 2, |y| <= |jaw_B| / 2``, the intersection of two slabs, and A is clipped by
one slab after the other (Sutherland–Hodgman, two parallel half-planes at a time). The area of the
clipped polygon is its shoelace sum, and ``IoU = inter / (area_A + area_B - inter)`` with
``area = |width * jaw|``. Nothing is rasterised.

Clipping a closed polygon by the slab ``|x| <= h`` is done without any data-dependent shapes:

1. every edge ``p -> q`` gets the points where it crosses ``x = -h`` and ``x = +h`` inserted
   after ``p`` (in order along the edge; a crossing outside the edge is clamped to one of its
   ends, which just repeats a vertex), so each piece of edge lies entirely on one side of or
   inside the slab;
2. then every x-coordinate is clamped to ``[-h, h]``.

Step 2 leaves the inside pieces alone and folds the outside ones onto the slab's edge lines,
where they only add zero-area back-and-forth runs; the winding number of the path (and so its
shoelace area) becomes that of the clipped polygon. A quadrilateral becomes 12 points after the
first slab and 36 after the second, in fixed-size arrays with no validity masks, sorting or
compaction, so every pair of a batch is handled by the same few dozen element-wise operations.
The map is continuous: coincident edges, shared corners, a square against its own 90-degree
rotation, or nearly parallel edges need no tolerance or tie-breaking, and an ill-conditioned
crossing point can only move along a line it (almost) lies on. Against a 50-digit reference the
result agrees to a few float64 ulps, degenerate cases included.

Everything runs in ``torch.float64``; large broadcasts are processed in chunks of
:data:`_CHUNK` pairs so intermediates stay small. NumPy in -> NumPy out (float64); torch in ->
torch out (the input's floating dtype, its device). Rectangles of zero area give IoU 0; a NaN
anywhere in either row gives NaN for that pair.

Matching (:func:`rect_match`, :func:`rect_match_batch`) is the usual Cornell/Jacquard rectangle
metric: a predicted grasp is correct when some ground truth has an angle difference (modulo pi)
below ``angle`` and an IoU above ``iou``.
"""
from __future__ import annotations

import math
from typing import Union

import numpy as np
import torch

from zoo.geometry.rectangles import angle_difference

__all__ = ["rect_iou", "rect_match", "rect_match_batch"]

ArrayLike = Union[np.ndarray, torch.Tensor]

_CHUNK = 1 << 15                     # pairs per vectorised chunk (bounds intermediate memory)
_TINY = torch.finfo(torch.float64).tiny
_S1 = (-1.0, 1.0, 1.0, -1.0, -1.0)   # corner signs along the grasp axis, closed (corner 0 again)
_S2 = (-1.0, -1.0, 1.0, 1.0, -1.0)   # corner signs along the jaw


# --------------------------------------------------------------------------------------------
# conversion helpers
# --------------------------------------------------------------------------------------------
def _is_torch(*xs) -> bool:
    return any(isinstance(x, torch.Tensor) for x in xs)


def _torch_device(*xs) -> torch.device:
    for x in xs:
        if isinstance(x, torch.Tensor):
            return x.device
    return torch.device("cpu")


def _out_dtype(*xs) -> torch.dtype:
    dts = [x.dtype for x in xs if isinstance(x, torch.Tensor) and x.is_floating_point()]
    if not dts:
        return torch.get_default_dtype()
    out = dts[0]
    for d in dts[1:]:
        out = torch.promote_types(out, d)
    return out


def _as_f64(x, device: torch.device) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(device=device, dtype=torch.float64)
    return torch.as_tensor(np.asarray(x, dtype=np.float64), device=device)


# --------------------------------------------------------------------------------------------
# core
# --------------------------------------------------------------------------------------------
def _crossings(u0: torch.Tensor, u1: torch.Tensor, h: torch.Tensor):
    """Edges ``u0 -> u1`` (one coordinate) against the lines ``u = -h``, ``u = +h``.

    Returns the edge extent ``u1 - u0`` and the two crossing parameters in increasing order,
    clamped to ``[0, 1]``. Edges parallel to the lines get parameter 0 (no crossing).
    """
    eu = u1 - u0
    inv = eu / (eu * eu + _TINY)                 # 1 / eu, or 0 when eu == 0
    ta = ((-h - u0) * inv).clamp_(0.0, 1.0)
    tb = ((h - u0) * inv).clamp_(0.0, 1.0)
    return eu, torch.minimum(ta, tb), torch.maximum(ta, tb)


def _iou_flat(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of ``(N, 5)`` float64 rectangle pairs -> ``(N,)``."""
    n = a.shape[0]
    s1 = torch.tensor(_S1, dtype=torch.float64, device=a.device)
    s2 = torch.tensor(_S2, dtype=torch.float64, device=a.device)
    hwa, hja = a[:, 3:4].abs() * 0.5, a[:, 4:5].abs() * 0.5
    hwb, hjb = b[:, 3:4].abs() * 0.5, b[:, 4:5].abs() * 0.5

    # A's corners in B's frame. B's axes in pixels: u = (cos, -sin), v = (sin, cos); A's axes
    # seen from B are the same formula with the relative angle.
    dx, dy = a[:, 0:1] - b[:, 0:1], a[:, 1:2] - b[:, 1:2]
    cb, sb = torch.cos(b[:, 2:3]), torch.sin(b[:, 2:3])
    rel = a[:, 2:3] - b[:, 2:3]
    cr, sr = torch.cos(rel), torch.sin(rel)
    px = cb * dx - sb * dy
    py = sb * dx + cb * dy
    x = px + s1 * (hwa * cr) + s2 * (hja * sr)                  # (N, 5), closed
    y = py - s1 * (hwa * sr) + s2 * (hja * cr)

    # slab |x| <= hwb: 4 edges -> 12 points
    x0, x1, y0, y1 = x[:, :4], x[:, 1:], y[:, :4], y[:, 1:]
    ex, t0, t1 = _crossings(x0, x1, hwb)
    ey = y1 - y0
    xs = torch.stack([x0, x0 + t0 * ex, x0 + t1 * ex], 2).reshape(n, 12)
    ys = torch.stack([y0, y0 + t0 * ey, y0 + t1 * ey], 2).reshape(n, 12)
    xs = torch.clamp(xs, -hwb, hwb)

    # slab |y| <= hjb: 12 edges -> 36 points, summed straight into the shoelace formula.
    # Edge k: p -> (first crossing c0) -> (second crossing c1) -> q, with y clamped.
    xq, yq = torch.roll(xs, -1, 1), torch.roll(ys, -1, 1)
    ey, t0, t1 = _crossings(ys, yq, hjb)
    ex = xq - xs
    c0x, c1x = xs + t0 * ex, xs + t1 * ex
    py_ = torch.clamp(ys, -hjb, hjb)
    c0y = torch.clamp(ys + t0 * ey, -hjb, hjb)
    c1y = torch.clamp(ys + t1 * ey, -hjb, hjb)
    qy_ = torch.clamp(yq, -hjb, hjb)
    twice = (xs * c0y - c0x * py_) + (c0x * c1y - c1x * c0y) + (c1x * qy_ - xq * c1y)
    inter = 0.5 * twice.sum(-1)

    area_a = 4.0 * (hwa * hja)[:, 0]
    area_b = 4.0 * (hwb * hjb)[:, 0]
    inter = torch.minimum(inter.clamp(min=0.0), torch.minimum(area_a, area_b))  # rounding guard
    union = (area_a + area_b - inter).clamp(min=_TINY)          # both empty: 0 / tiny = 0
    iou = inter / union
    bad = torch.isnan(a).any(-1) | torch.isnan(b).any(-1)
    return iou.masked_fill(bad, math.nan)


def rect_iou(a: ArrayLike, b: ArrayLike) -> ArrayLike:
    """Exact IoU of oriented rectangles ``a (..., 5)`` and ``b (..., 5)``, broadcast together.

    Returns an array of the broadcast batch shape. Zero-area rectangles give 0; a NaN anywhere in
    either row gives NaN for that pair. NumPy (or list) in -> NumPy float64 out (a 0-d result is a
    ``numpy.float64``); torch in -> torch out with the input's floating dtype and device.
    """
    use_torch = _is_torch(a, b)
    device = _torch_device(a, b)
    at, bt = _as_f64(a, device), _as_f64(b, device)
    for name, t in (("a", at), ("b", bt)):
        if t.ndim == 0 or t.shape[-1] != 5:
            raise ValueError(f"{name} must have shape (..., 5), got {tuple(t.shape)}")
    shape = torch.broadcast_shapes(at.shape[:-1], bt.shape[:-1])
    at = at.expand(*shape, 5).reshape(-1, 5)
    bt = bt.expand(*shape, 5).reshape(-1, 5)
    n = at.shape[0]
    if n <= _CHUNK:
        out = _iou_flat(at, bt)
    else:
        out = torch.cat([_iou_flat(at[i:i + _CHUNK], bt[i:i + _CHUNK])
                         for i in range(0, n, _CHUNK)])
    out = out.reshape(shape)
    if use_torch:
        return out.to(_out_dtype(a, b))
    res = out.cpu().numpy()
    return res[()] if res.ndim == 0 else res


def _match(preds: torch.Tensor, gts: torch.Tensor, iou: float, angle: float) -> torch.Tensor:
    """``preds (B, 5)``, NaN-padded ``gts (B, G, 5)``, both float64 -> ``(B,)`` bool."""
    bsz, g = gts.shape[:2]
    if bsz == 0 or g == 0:
        return torch.zeros(bsz, dtype=torch.bool, device=preds.device)
    p = preds[:, None, :].expand_as(gts)
    ious = rect_iou(p, gts)                                      # NaN rows -> NaN
    dang = angle_difference(p[..., 2], gts[..., 2])
    hit = (dang < angle) & (ious > iou)                          # NaN compares False
    return hit.any(-1)


def rect_match(pred: ArrayLike, gts: ArrayLike, iou: float = 0.25,
               angle: float = math.radians(30)) -> bool:
    """True iff ``pred (5,)`` matches some ground truth of ``gts (G, 5)`` (or one ``(5,)``).

    A match needs ``angle_difference(pred, gt) < angle`` and ``rect_iou(pred, gt) > iou``.
    Ground-truth rows with a NaN are ignored; a NaN prediction or no valid ground truth gives
    False.
    """
    device = _torch_device(pred, gts)
    p, g = _as_f64(pred, device), _as_f64(gts, device)
    if p.shape != (5,):
        raise ValueError(f"pred must have shape (5,), got {tuple(p.shape)}")
    if g.ndim == 1:
        g = g[None]
    if g.ndim != 2 or g.shape[-1] != 5:
        raise ValueError(f"gts must have shape (G, 5), got {tuple(g.shape)}")
    return bool(_match(p[None], g[None], iou, angle)[0])


def rect_match_batch(preds: ArrayLike, gts: ArrayLike, iou: float = 0.25,
                     angle: float = math.radians(30)) -> ArrayLike:
    """Vectorised :func:`rect_match`: ``preds (B, 5)``, NaN-padded ``gts (B, G, 5)`` -> ``(B,)``.

    Returns a bool tensor (on the input device) for torch input, a bool array otherwise.
    """
    use_torch = _is_torch(preds, gts)
    device = _torch_device(preds, gts)
    p, g = _as_f64(preds, device), _as_f64(gts, device)
    if p.ndim != 2 or p.shape[-1] != 5:
        raise ValueError(f"preds must have shape (B, 5), got {tuple(p.shape)}")
    if g.ndim != 3 or g.shape[-1] != 5 or g.shape[0] != p.shape[0]:
        raise ValueError(f"gts must have shape (B, G, 5) with B={p.shape[0]}, got {tuple(g.shape)}")
    out = _match(p, g, iou, angle)
    return out if use_torch else out.cpu().numpy()
