"""Decoding dense grasp maps into ranked rectangles, batched in torch.

The GG-CNN reference smooths the quality map with a Gaussian, finds local maxima with
``peak_local_max`` and reads angle and width at each peak. Here the same steps run on a whole
batch at once on any device: Gaussian smoothing, max-pool non-maximum suppression (a pixel is a
peak when it equals the maximum of its ``window × window`` neighbourhood and exceeds
``threshold``), top-``n`` peaks, and a gather of angle and width at those pixels.

Models whose angle head is a K-way classification over angle bins (Gaussian-guided GCNN) turn
their bin scores into an angle map first with :func:`angle_from_bins` (argmax, or a circular
soft-argmax around it). :func:`grasps_to_metric` converts decoded rectangles to metres given the
camera intrinsics and the depth image.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import torch
import torch.nn.functional as F

__all__ = ["gaussian_blur", "gaussian_blur_at", "find_peaks", "smoothed_peaks", "decode_grasps", "decode_at_peaks",
           "peak_rows", "bin_centres", "angle_from_bins", "grasps_to_metric"]


def _gaussian_kernel(sigma: float, device, dtype) -> tuple[torch.Tensor, int]:
    """Normalised 1-D Gaussian taps over ``[-radius, radius]``, ``radius = ceil(3 sigma)`` (cached
    per sigma, device and dtype; the returned tensor is shared, never modify it)."""
    return _cached_kernel(float(sigma), torch.device(device), dtype)


@functools.lru_cache(maxsize=64)
def _cached_kernel(sigma: float, device: torch.device, dtype) -> tuple[torch.Tensor, int]:
    radius = max(1, int(math.ceil(3 * sigma)))
    with torch.inference_mode(False):        # a normal tensor, usable under autograd as well
        t = torch.arange(-radius, radius + 1, device=device, dtype=dtype)
        k = torch.exp(-0.5 * (t / sigma) ** 2)
        return k / k.sum(), radius


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of ``(B, C, H, W)`` maps (reflect padding); ``sigma <= 0`` is identity.

    Each axis is a sum of ``2r + 1`` shifted, weighted views of the padded maps (``r = ceil(3
    sigma)``): a one-channel ``conv2d`` with the taps to float rounding, but 3-7× faster on the
    CPU, where oneDNN has no fast kernel for one channel and a 1-D kernel (0.33 vs 1.17 ms for a
    300×300 map, 9 vs 60 ms for 16 of them, 2 threads).
    """
    if sigma <= 0:
        return x
    k, radius = _gaussian_kernel(sigma, x.device, x.dtype)
    pad_mode = "reflect" if min(x.shape[-2:]) > radius else "replicate"
    y = _blur_axis(F.pad(x, (radius, radius, 0, 0), mode=pad_mode), k, -1)
    return _blur_axis(F.pad(y, (0, 0, radius, radius), mode=pad_mode), k, -2)


def _blur_axis(padded: torch.Tensor, k: torch.Tensor, dim: int) -> torch.Tensor:
    """``sum_i k[i] * padded.narrow(dim, i, n)``, ``n`` = the padded length minus ``len(k) - 1``."""
    n = padded.shape[dim] - k.numel() + 1
    taps = k.tolist()
    out = padded.narrow(dim, 0, n) * taps[0]
    for i in range(1, len(taps)):
        out.add_(padded.narrow(dim, i, n), alpha=taps[i])
    return out


def gaussian_blur_at(x: torch.Tensor, index: torch.Tensor, sigma: float) -> torch.Tensor:
    """``gaussian_blur(x, sigma)`` read at a few pixels only: ``(B, C, H, W)`` maps and ``(B, n)``
    flat pixel indices -> ``(B, C, n)``.

    Same kernel and border handling as :func:`gaussian_blur` (so the values agree to rounding),
    at the cost of ``n`` windows instead of whole maps - for many-channel maps (angle bins) read
    at the top-``n`` peaks. The windows are read straight from ``x`` (any strides, e.g. channel
    slices of a channels-last network output) at border-reflected indices: nothing is padded or
    copied whole.
    """
    b, c, h, w = x.shape
    n = index.shape[1]
    y, xx = torch.div(index, w, rounding_mode="floor"), index % w
    batch = torch.arange(b, device=x.device).view(b, 1, 1, 1)
    if sigma <= 0:
        return x[batch[..., 0, 0], :, y, xx].permute(0, 2, 1)                 # (B, n, C) -> (B, C, n)
    k, radius = _gaussian_kernel(sigma, x.device, x.dtype)
    span = torch.arange(-radius, radius + 1, device=x.device)
    reflect = min(h, w) > radius                                               # as gaussian_blur
    rows = _border_index(y[..., None] + span, h, reflect)                      # (B, n, S)
    cols = _border_index(xx[..., None] + span, w, reflect)
    vals = x[batch, :, rows[..., :, None], cols[..., None, :]]                 # (B, n, S, S, C)
    return torch.einsum("bnijc,ij->bcn", vals, k[:, None] * k)


def _border_index(i: torch.Tensor, n: int, reflect: bool) -> torch.Tensor:
    """Indices beyond ``[0, n)`` mapped as :func:`gaussian_blur`'s padding does: reflected (no edge
    repeat), or clamped (replicate, for maps not larger than the kernel radius)."""
    if reflect:
        i = torch.where(i < 0, -i, i)
        return torch.where(i >= n, 2 * (n - 1) - i, i)
    return i.clamp(0, n - 1)


def _box_max(x: torch.Tensor, window: int) -> torch.Tensor:
    """Maximum over the ``window × window`` neighbourhood of ``(B, H, W)`` maps (stride 1, same size).

    The maximum is separable (a ``window × 1`` then a ``1 × window`` maximum give the square
    pool's values), and along each axis an odd window is covered by doubling: after ``j`` steps
    ``m_j[i] = max x[i : i + 2^j]``, and ``max x[i : i + w] = max(m_j[i], m_j[i + w - 2^j])`` for
    ``2^j <= w < 2^(j+1)`` - ``2 log2(w)`` elementwise maxima per axis instead of a ``w``-tap
    pool (exactly the same values as ``max_pool2d``, NaN included, 20-50× faster on the CPU at
    ``w = 21``). An even window keeps ``max_pool2d``'s output size (one more row and column).
    """
    window = int(window)
    if window <= 1:
        return x
    if window % 2 == 0:
        pad = window // 2
        y = F.max_pool2d(x[:, None], (window, 1), stride=1, padding=(pad, 0))
        return F.max_pool2d(y, (1, window), stride=1, padding=(0, pad))[:, 0]
    return _axis_max(_axis_max(x, window, 1), window, 2)


def _axis_max(x: torch.Tensor, window: int, dim: int) -> torch.Tensor:
    """Centred running maximum of odd ``window`` along ``dim`` (``-inf`` beyond the border)."""
    n, pad = x.shape[dim], window // 2
    pads = [0, 0, 0, 0]
    pads[2 * (2 - dim)] = pads[2 * (2 - dim) + 1] = pad
    m = F.pad(x, pads, value=-math.inf)
    span = 1
    while 2 * span <= window:
        length = m.shape[dim] - span
        m = torch.maximum(m.narrow(dim, 0, length), m.narrow(dim, span, length))
        span *= 2
    return torch.maximum(m.narrow(dim, 0, n), m.narrow(dim, window - span, n))


def find_peaks(quality: torch.Tensor, n: int, window: int, threshold: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Top-``n`` local maxima of ``(B, H, W)`` maps.

    A pixel is a peak when it equals the maximum of its ``window × window`` neighbourhood and
    exceeds ``threshold``; of peaks closer than the window to each other (a flat plateau: their
    values are equal, each being the other's window maximum) only the first in raster order is
    kept. Returns ``(scores, flat_index)``, each ``(B, n)``; missing peaks have score ``-inf``.
    """
    b, h, w = quality.shape
    window = max(1, int(window) | 1)  # odd
    pooled = _box_max(quality, window)
    is_peak = (quality >= pooled) & (quality > threshold)
    k = min(n, h * w)
    scores = torch.where(is_peak, quality, -math.inf).reshape(b, -1)
    # Only peaks of equal value can suppress each other. When the best k + 1 peak values of every
    # image are distinct, no peak among the best k has an equal-valued peak anywhere (a later
    # equal value would sit between them in the sorted order), so the best k stand as they are
    # and the plateau pass below is skipped: the same result, a third of the work.
    top, idx = scores.topk(min(k + 1, h * w), dim=1)
    found = top > -math.inf
    if not bool((found[:, 1:] & (top[:, 1:] == top[:, :-1])).any()):
        return top[:, :k], idx[:, :k]
    # A plateau: keep the first of its peaks in raster order, with a second (min-)pool over the
    # peaks' flat indices, so that a plateau yields one peak per window, not one per pixel.
    flat = torch.arange(h * w, device=quality.device, dtype=quality.dtype).view(1, h, w).expand(b, h, w)
    first = -_box_max(-torch.where(is_peak, flat, torch.full_like(flat, h * w)), window)
    is_peak &= flat == first
    return torch.where(is_peak, quality, -math.inf).reshape(b, -1).topk(k, dim=1)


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
    ang = torch.gather(angle.reshape(b, -1), 1, idx)
    wid = torch.gather(width.reshape(b, -1), 1, idx)
    return peak_rows(top, idx, ang, wid, w, n=n, jaw_ratio=jaw_ratio)


def peak_rows(top: torch.Tensor, idx: torch.Tensor, angle: torch.Tensor, width: torch.Tensor, map_width: int,
              n: int, jaw_ratio: float = 0.5) -> torch.Tensor:
    """Peaks of :func:`find_peaks` and the angle / width read there (each ``(B, k)``) -> the
    ``(B, n, 6)`` rows of :func:`decode_grasps` (NaN where no peak, padded to ``n``)."""
    b = top.shape[0]
    found = torch.isfinite(top)
    cy = torch.div(idx, map_width, rounding_mode="floor").to(top.dtype)
    cx = (idx % map_width).to(top.dtype)
    rows = torch.stack([cx, cy, angle, width, width * jaw_ratio, top], -1)
    rows = torch.where(found[..., None], rows, torch.full_like(rows, math.nan))
    if rows.shape[1] < n:
        pad = torch.full((b, n - rows.shape[1], 6), math.nan, dtype=rows.dtype, device=rows.device)
        rows = torch.cat([rows, pad], 1)
    return rows


def smoothed_peaks(quality: torch.Tensor, n: int, window: int, threshold: float,
                   quality_sigma: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, int]:
    """Peaks of the smoothed ``(B, 1, H, W)`` quality map: ``(scores, flat_index, safe_index,
    map_width)``, ``safe_index`` being 0 where no peak was found (for reading other maps there)."""
    q = gaussian_blur(quality, quality_sigma)[:, 0]
    top, idx = find_peaks(q, n, window, threshold)
    return top, idx, torch.where(torch.isfinite(top), idx, torch.zeros_like(idx)), q.shape[-1]


def decode_at_peaks(quality: torch.Tensor, cos_sin: torch.Tensor, width: torch.Tensor, n: int = 5,
                    window: int = 21, threshold: float = 0.2, jaw_ratio: float = 0.5, quality_sigma: float = 2.0,
                    angle_sigma: float = 2.0, width_sigma: float = 1.0, max_width: float = 150.0) -> torch.Tensor:
    """Raw GG-CNN-style maps -> ranked rectangles, smoothing only what the peaks need.

    Same result as ``decode_grasps(blur(quality), 0.5 atan2(blur(sin), blur(cos)), blur(width)
    * max_width)`` (to float rounding): the quality map is smoothed whole (peaks need it), the
    angle field and the width only in the windows around the ``n`` peaks
    (:func:`gaussian_blur_at`), which saves three whole-map blurs per image.

    Args:
        quality, width: ``(B, 1, H, W)`` raw head outputs; cos_sin: ``(B, 2, H, W)`` (cos 2θ, sin 2θ).
        Other arguments as :func:`decode_grasps` and the model's smoothing settings.
    """
    top, idx, safe, w = smoothed_peaks(quality, n, window, threshold, quality_sigma)
    cs = gaussian_blur_at(cos_sin, safe, angle_sigma)                       # (B, 2, k)
    angle = 0.5 * torch.atan2(cs[:, 1], cs[:, 0])
    wid = gaussian_blur_at(width, safe, width_sigma)[:, 0] * max_width
    return peak_rows(top, idx, angle, wid, w, n=n, jaw_ratio=jaw_ratio)


def bin_centres(bins: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Centres of ``bins`` angle bins over ``[-pi/2, pi/2)``: bin ``k`` covers
    ``[-pi/2 + k pi/K, -pi/2 + (k+1) pi/K)``."""
    return -math.pi / 2 + (torch.arange(bins, device=device, dtype=dtype) + 0.5) * (math.pi / bins)


def angle_from_bins(scores: torch.Tensor, readout: str = "argmax", window: int = 2) -> torch.Tensor:
    """``(B, K, H, W)`` angle-bin scores -> ``(B, H, W)`` angles in radians, in ``[-pi/2, pi/2)``.

    ``argmax``: the centre of the best bin. ``soft``: a circular soft-argmax over the best bin and
    its ``window`` neighbours on each side (bins wrap around): the mean direction of the doubled
    bin angles weighted by the (non-negative part of the) scores, so the angle is read between
    bin centres; the window keeps a second, distant mode from pulling it away.
    """
    if readout not in ("argmax", "soft"):
        raise ValueError(f"angle readout must be 'argmax' or 'soft', got {readout!r}")
    k = scores.shape[1]
    centres = bin_centres(k, device=scores.device, dtype=scores.dtype)
    best = scores.argmax(1)                                                   # (B, H, W)
    if readout == "argmax" or window < 1:
        return centres[best]
    offsets = torch.arange(-window, window + 1, device=scores.device).view(1, -1, 1, 1)
    idx = torch.remainder(best[:, None] + offsets, k)                         # (B, 2w+1, H, W)
    wts = torch.gather(scores, 1, idx).clamp(min=0)
    phi = 2 * centres[idx]
    c, s = (wts * torch.cos(phi)).sum(1), (wts * torch.sin(phi)).sum(1)
    soft = 0.5 * torch.atan2(s, c)
    soft = torch.where(soft >= math.pi / 2, soft - math.pi, soft)
    return torch.where(wts.sum(1) > 0, soft, centres[best])


def grasps_to_metric(rows, depth, fx: float, fy: float, cx: float, cy: float, window: int = 5) -> np.ndarray:
    """Decoded rectangles (pixels) -> grasps in the camera frame (metres).

    Args:
        rows: ``(k, 5+)`` rows ``(cx, cy, angle, width, jaw[, quality])`` in the depth image's pixels.
        depth: ``(H, W)`` z-depth in metres (0 / NaN = missing).
        fx, fy, cx, cy: pinhole intrinsics in pixels.
        window: side of the window around each centre whose median valid depth is the grasp depth.

    Returns:
        ``(k, 7)`` rows ``(x, y, z, angle, width_m, jaw_m, quality)``: the grasp centre
        back-projected at depth ``z``, the image-plane angle unchanged, opening and finger size
        converted at that depth (``quality`` NaN when the rows carry none). Rows whose window holds
        no valid depth are NaN.
    """
    r = np.asarray(rows, dtype=np.float64)
    if r.size == 0:
        r = r.reshape(0, 6)
    if r.ndim != 2 or r.shape[1] < 5:
        raise ValueError(f"rows must be (k, 5+) rectangles (cx, cy, angle, width, jaw[, quality]), got shape {r.shape}")
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {d.shape}")
    for name, val in (("fx", fx), ("fy", fy)):
        if not val > 0:
            raise ValueError(f"{name} must be > 0 pixels, got {val}")
    d = np.where(np.isfinite(d) & (d > 0), d, np.nan)
    h, w = d.shape
    out = np.full((len(r), 7), np.nan)
    ok = np.isfinite(r[:, :5]).all(1)
    if not ok.any():
        return out
    g = r[ok]
    half = max(0, int(window) // 2)
    offs = np.arange(-half, half + 1)
    iu = np.rint(g[:, 0]).astype(np.intp)[:, None, None] + offs[None, None, :]
    iv = np.rint(g[:, 1]).astype(np.intp)[:, None, None] + offs[None, :, None]
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    patch = np.where(inside, d[iv.clip(0, h - 1), iu.clip(0, w - 1)], np.nan).reshape(len(g), -1)
    has = ~np.isnan(patch).all(1)
    z = np.full(len(g), np.nan)
    z[has] = np.nanmedian(patch[has], axis=1)
    ca, sa = np.cos(g[:, 2]), np.sin(g[:, 2])
    metric = np.stack([
        (g[:, 0] - cx) * z / fx,
        (g[:, 1] - cy) * z / fy,
        z,
        g[:, 2],
        g[:, 3] * z * np.hypot(ca / fx, sa / fy),
        g[:, 4] * z * np.hypot(sa / fx, ca / fy),
        g[:, 5] if g.shape[1] > 5 else np.full(len(g), np.nan),
    ], -1)
    metric[~has] = np.nan
    out[ok] = metric
    return out
