"""Decoding dense grasp maps into ranked rectangles, batched in torch.

The GG-CNN reference smooths the quality map with a Gaussian, finds local maxima with
``peak_local_max`` and reads angle and width at each peak. Here the same steps run on a whole
batch at once on any device: Gaussian smoothing, max-pool non-maximum suppression (a pixel is a
peak when it equals the maximum of its ``window × window`` neighbourhood and exceeds
``threshold``), top-``n`` peaks, and a gather of angle and width at those pixels.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__ = ["gaussian_blur", "find_peaks", "decode_grasps"]


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of ``(B, C, H, W)`` maps (reflect padding); ``sigma <= 0`` is identity."""
    if sigma <= 0:
        return x
    radius = max(1, int(math.ceil(3 * sigma)))
    t = torch.arange(-radius, radius + 1, device=x.device, dtype=x.dtype)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    c = x.shape[1]
    pad_mode = "reflect" if min(x.shape[-2:]) > radius else "replicate"
    y = F.pad(x, (radius, radius, 0, 0), mode=pad_mode)
    y = F.conv2d(y, k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    y = F.pad(y, (0, 0, radius, radius), mode=pad_mode)
    return F.conv2d(y, k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


def find_peaks(quality: torch.Tensor, n: int, window: int, threshold: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Top-``n`` local maxima of ``(B, H, W)`` maps.

    Returns ``(scores, flat_index)``, each ``(B, n)``; missing peaks have score ``-inf``.
    """
    b, h, w = quality.shape
    window = max(1, int(window) | 1)  # odd
    pad = window // 2
    pooled = F.max_pool2d(quality[:, None], window, stride=1, padding=pad)[:, 0]
    is_peak = (quality >= pooled) & (quality > threshold)
    # Peaks closer than the window have equal values (each is the other's window maximum): a
    # flat plateau. Keep the first of them in raster order, with a second (min-)pool over the
    # peaks' flat indices, so that a plateau yields one peak per window, not one per pixel.
    flat = torch.arange(h * w, device=quality.device, dtype=quality.dtype).view(1, h, w).expand(b, h, w)
    first = -F.max_pool2d(-torch.where(is_peak, flat, torch.full_like(flat, h * w))[:, None], window, stride=1, padding=pad)[:, 0]
    is_peak &= flat == first
    scores = torch.where(is_peak, quality, torch.full_like(quality, -math.inf)).reshape(b, -1)
    k = min(n, h * w)
    top, idx = scores.topk(k, dim=1)
    return top, idx


def decode_grasps(
    quality: torch.Tensor,
    angle: torch.Tensor,
    width: torch.Tensor,
    n: int = 5,
    window: int = 21,
    threshold: float = 0.2,
    jaw_ratio: float = 0.5,
) -> torch.Tensor:
    """Maps -> ranked rectangles.

    Args:
        quality, angle, width: ``(B, H, W)`` maps; quality already smoothed, angle in radians,
            width (gripper opening) in pixels.
        n: peaks per image.
        window: non-maximum suppression window in pixels (odd; ``2 * min_distance + 1`` of
            ``peak_local_max``).
        threshold: minimum quality of a peak.
        jaw_ratio: finger size as a fraction of the opening (GG-CNN does not predict it; the
            reference uses half the opening).

    Returns:
        ``(B, n, 6)`` rows ``(cx, cy, angle, width, jaw, quality)``, best first; rows beyond the
        number of peaks found are NaN.
    """
    b, h, w = quality.shape
    top, idx = find_peaks(quality, n, window, threshold)
    found = torch.isfinite(top)
    ang = torch.gather(angle.reshape(b, -1), 1, idx)
    wid = torch.gather(width.reshape(b, -1), 1, idx)
    cy = torch.div(idx, w, rounding_mode="floor").to(quality.dtype)
    cx = (idx % w).to(quality.dtype)
    rows = torch.stack([cx, cy, ang, wid, wid * jaw_ratio, top], -1)
    rows = torch.where(found[..., None], rows, torch.full_like(rows, math.nan))
    if rows.shape[1] < n:
        pad = torch.full((b, n - rows.shape[1], 6), math.nan, dtype=rows.dtype, device=rows.device)
        rows = torch.cat([rows, pad], 1)
    return rows
