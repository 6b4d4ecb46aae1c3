"""Training targets rendered from grasp rectangles.

The DataModules yield raw rectangles; each planar model turns them into the dense maps it is
trained on, so an ablation of the target encoding changes only the model.

:func:`ggcnn_targets` implements the GG-CNN encoding (Morrison et al., 2018, Sec. IV-B): the
quality map is 1 on the middle third of every rectangle (a third of the opening along the grasp
axis, the full jaw across it) and 0 elsewhere; on the same pixels the angle is stored as
``cos 2θ`` and ``sin 2θ`` and the width (gripper opening) as ``width / max_width``. Where
rectangles overlap the later one wins, as when they are drawn in order.

The defaults of the encoding parameters are the models' (:mod:`zoo.planar.hparams`).

Rendering is vectorised over pixels, rectangles and the batch: :func:`band_members` lists the
(image, rectangle, pixel) triples of every rectangle's graspable band, looking only at a window
around each rectangle's centre (the band's half-diagonal), and the maps are scatter reductions over
those triples; rectangles are processed in chunks to bound memory.

:func:`ggt_targets` implements Gaussian-guided training (Li et al., 2022, "A Novel Generative
Convolutional Neural Network for Robot Grasp Detection on Gaussian Guidance", Sec. III-C): the
same central band is graspable, but inside it the quality label decays as a Gaussian of the
distance from the rectangle's centre line, and the angle is a K-way circular classification whose
label is a Gaussian over the circular bin distance. :func:`scale_rects` maps rectangles to the
pixels of a coarser output scale, so the targets of every scale of a multi-scale network come
from the same rectangles.
"""
from __future__ import annotations

import math

import torch

from zoo.planar.hparams import GaussianGCNNHParams, GaussianTargets, Targets

__all__ = ["pixel_grid", "rect_local_coords", "rect_local_coords_grid", "band_members", "ggcnn_targets", "scale_rects",
           "angle_bin_labels", "ggt_targets"]

#: entries (image × rectangle × window pixel) computed at once by :func:`band_members`
_MEMBER_BUDGET = 1 << 22


def pixel_grid(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """``(H*W, 2)`` pixel centres as ``(x, y)``, row-major."""
    ys, xs = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype),
        torch.arange(width, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([xs.reshape(-1), ys.reshape(-1)], -1)


def rect_local_coords(rects: torch.Tensor, grid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Coordinates of every pixel in every rectangle's frame.

    ``rects`` ``(B, G, 5)``, ``grid`` ``(P, 2)`` -> ``(u, v)`` each ``(B, G, P)``: ``u`` along the
    grasp axis, ``v`` along the jaw, both in pixels from the rectangle centre.
    """
    cx, cy, a = rects[..., 0:1], rects[..., 1:2], rects[..., 2:3]
    ax, ay = torch.cos(a), -torch.sin(a)
    dx = grid[:, 0] - cx
    dy = grid[:, 1] - cy
    u = dx * ax + dy * ay
    v = -dx * ay + dy * ax
    return u, v


def rect_local_coords_grid(rects: torch.Tensor, height: int, width: int) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`rect_local_coords` of the ``height × width`` pixel grid (:func:`pixel_grid`), the
    same values bit for bit: each of ``u = dx·ax + dy·ay`` and ``v = -dx·ay + dy·ax`` is a sum
    of a per-column and a per-row product, so the products are taken once per column and row
    and only the sums per pixel. ``(B, G, 5)`` -> ``(u, v)`` each ``(B, G, H*W)``."""
    cx, cy, a = rects[..., 0:1], rects[..., 1:2], rects[..., 2:3]
    ax, ay = torch.cos(a), -torch.sin(a)
    dx = torch.arange(width, device=rects.device, dtype=torch.float32) - cx      # (B, G, W)
    dy = torch.arange(height, device=rects.device, dtype=torch.float32) - cy     # (B, G, H)
    shape = rects.shape[:-1] + (height * width,)
    u = ((dx * ax)[..., None, :] + (dy * ay)[..., :, None]).reshape(shape)
    v = ((-dx * ay)[..., None, :] + (dy * ax)[..., :, None]).reshape(shape)
    return u, v


def band_members(rects: torch.Tensor, valid: torch.Tensor, height: int, width: int, band: float):
    """Every (image, rectangle, pixel) whose pixel lies in the rectangle's graspable band
    ``|u| <= band * width / 2``, ``|v| <= jaw / 2`` (:func:`rect_local_coords`).

    ``rects (B, G, 5)`` finite (padding rows replaced by anything finite), ``valid (B, G)`` which
    rows are rectangles. Returns ``(b, g, p, u, v)``: 1-D tensors of image index, rectangle
    index, pixel index ``y * width + x`` and the pixel's coordinates in the rectangle's frame, the
    same values bit for bit as :func:`rect_local_coords_grid` gives on the whole grid (``u`` and
    ``v`` are computed by the same operations from the same pixel centres). Only the pixels of a
    square window around each centre are looked at: its half-side is the largest band
    half-diagonal of the batch, so no band pixel is missed; where that window is not smaller
    than the image the whole grid is used.
    """
    b, g, _ = rects.shape
    device = rects.device
    rects = rects.float()
    empty = torch.zeros(0, dtype=torch.long, device=device)
    if b * g == 0 or not bool(valid.any()):
        return empty, empty, empty, torch.zeros(0, device=device), torch.zeros(0, device=device)
    half = torch.sqrt((rects[..., 3] * band / 2) ** 2 + (rects[..., 4] / 2) ** 2)
    radius = int(math.ceil(float(half[valid].max()))) + 1
    side = 2 * radius + 1
    windowed = side * side < height * width
    per_rect = side * side if windowed else height * width
    chunk = max(1, _MEMBER_BUDGET // max(1, b * per_rect))
    out = []
    for s in range(0, g, chunk):
        r = rects[:, s : s + chunk]
        if windowed:
            cx, cy, a = r[..., 0:1], r[..., 1:2], r[..., 2:3]
            ax, ay = torch.cos(a), -torch.sin(a)
            off = torch.arange(-radius, radius + 1, device=device)
            xs = torch.floor(cx).long() + off                                    # (B, C, S)
            ys = torch.floor(cy).long() + off
            dx, dy = xs.float() - cx, ys.float() - cy
            inimg = ((xs >= 0) & (xs < width))[..., None, :] & ((ys >= 0) & (ys < height))[..., :, None]
            pix = (ys[..., :, None] * width + xs[..., None, :])                   # (B, C, S, S)
            u = (dx * ax)[..., None, :] + (dy * ay)[..., :, None]    # as rect_local_coords_grid, on the window
            v = (-dx * ay)[..., None, :] + (dy * ax)[..., :, None]
        else:
            u, v = (t.reshape(*t.shape[:-1], height, width) for t in rect_local_coords_grid(r, height, width))
            inimg = None
            pix = torch.arange(height * width, device=device).reshape(height, width)
        wid, jaw = r[..., 3:4, None], r[..., 4:5, None]
        inside = (u.abs() <= wid * band / 2) & (v.abs() <= jaw / 2) & valid[:, s : s + chunk, None, None]
        if inimg is not None:
            inside &= inimg
        bi, ji, yi, xi = inside.nonzero(as_tuple=True)
        pi = pix[bi, ji, yi, xi] if windowed else pix[yi, xi]
        out.append((bi, ji + s, pi, u[bi, ji, yi, xi], v[bi, ji, yi, xi]))
    return tuple(torch.cat(t) for t in zip(*out))


def ggcnn_targets(
    grasps: torch.Tensor,
    size: tuple[int, int],
    max_width: float = Targets.max_width,
    band: float = Targets.band,
) -> dict[str, torch.Tensor]:
    """GG-CNN target maps from NaN-padded rectangles.

    Args:
        grasps: ``(B, G, 5)`` rectangles ``(cx, cy, angle, width, jaw)``; rows with NaN are padding.
        size: ``(H, W)`` of the maps (the network input's pixels).
        max_width: opening in pixels that maps to width 1.0.
        band: fraction of the opening, centred, that is labelled graspable (1/3 in GG-CNN).

    Returns:
        dict of ``(B, 1, H, W)`` float maps ``quality``, ``cos``, ``sin``, ``width``.
    """
    b, g, _ = grasps.shape
    h, w = size
    device = grasps.device
    valid = torch.isfinite(grasps).all(-1)                                   # (B, G)
    safe = torch.where(valid[..., None], grasps, torch.zeros_like(grasps))
    bi, ji, pi, _, _ = band_members(safe, valid, h, w, band)
    owner = torch.full((b * h * w,), -1, dtype=torch.long, device=device)
    owner.scatter_reduce_(0, bi * (h * w) + pi, ji, "amax", include_self=True)   # the last rectangle wins
    owner = owner.reshape(b, h * w)
    hit = owner >= 0
    gathered = torch.gather(safe, 1, owner.clamp(min=0)[..., None].expand(-1, -1, 5))  # (B, P, 5)
    angle = gathered[..., 2]
    zeros = torch.zeros_like(angle)
    maps = {
        "quality": hit.float(),
        "cos": torch.where(hit, torch.cos(2 * angle), zeros),
        "sin": torch.where(hit, torch.sin(2 * angle), zeros),
        "width": torch.where(hit, (gathered[..., 3] / max_width).clamp(0, 1), zeros),
    }
    return {k: m.reshape(b, 1, h, w).float() for k, m in maps.items()}


def scale_rects(grasps: torch.Tensor, factor: float) -> torch.Tensor:
    """Rectangles in input pixels -> the pixels of a map ``factor`` times as large (e.g. 0.5).

    A map pixel ``i`` at scale ``factor = 1/s`` covers input pixels ``s*i .. s*i + s - 1``, so
    centres map as ``x' = (x + 0.5) * factor - 0.5``; width and jaw scale by ``factor``; angles
    and NaN padding rows are kept.
    """
    if factor == 1:
        return grasps
    out = grasps.clone()
    out[..., 0:2] = (grasps[..., 0:2] + 0.5) * factor - 0.5
    out[..., 3:5] = grasps[..., 3:5] * factor
    return out


def angle_bin_labels(angle: torch.Tensor, bins: int, sigma: float) -> torch.Tensor:
    """Gaussian labels over ``bins`` circular angle bins: ``(...,)`` radians -> ``(..., bins)``.

    Bin ``k`` covers ``[-pi/2 + k pi/K, -pi/2 + (k+1) pi/K)``; the label of bin ``k`` is
    ``exp(-d^2 / (2 sigma^2))`` with ``d`` the circular distance (period ``K``, in bins) from
    the angle's position ``(angle + pi/2) K / pi`` to the bin centre ``k + 1/2``. It is largest
    (close to 1) in the bin that holds the angle and symmetric about the angle.
    """
    pos = (angle + math.pi / 2) * (bins / math.pi)
    centres = torch.arange(bins, device=angle.device, dtype=angle.dtype) + 0.5
    d = torch.remainder(pos[..., None] - centres + bins / 2, bins) - bins / 2
    return torch.exp(-0.5 * (d / sigma) ** 2)


def ggt_targets(
    grasps: torch.Tensor,
    size: tuple[int, int],
    angle_bins: int = GaussianGCNNHParams.angle_bins,
    sigma_q: float = GaussianTargets.sigma_q,
    sigma_a: float = GaussianTargets.sigma_a,
    sigma_jaw: float = GaussianTargets.sigma_jaw,
    max_width: float = GaussianTargets.max_width,
    band: float = GaussianTargets.band,
    angle_overlap: str = GaussianTargets.angle_overlap,
) -> dict[str, torch.Tensor]:
    """Gaussian-guided target maps from NaN-padded rectangles.

    In each rectangle's frame (``u`` along the grasp axis, ``v`` along the jaw, from the centre;
    see :func:`rect_local_coords`) the graspable pixels are the central band
    ``|u| <= band * width / 2``, ``|v| <= jaw / 2``, as in GG-CNN. Inside the band

    - quality ``= exp(-u^2 / (2 (sigma_q width)^2)) * exp(-v^2 / (2 (sigma_jaw jaw)^2))``: 1 on
      the rectangle's centre line (``u = 0``, the line through the centre along the jaw) at its
      centre, decaying as a Gaussian of the perpendicular distance to that line. ``sigma_q`` is a
      fraction of the rectangle's opening, so the label has the same shape at every object size
      and at every output scale (the default 1/3, chosen on validation data, puts the band's edge
      at sigma / 2, where the label is ``e^-0.125 = 0.88``; 1/12, the default before, put it at
      2 sigma, ``e^-2 = 0.14``). The second factor is a shallow decay along the jaw (``0.88`` at the
      jaw's end for ``sigma_jaw = 1``) whose only role is to make the rectangle's centre the
      single maximum of the map (along the centre line the label would otherwise be flat);
      ``sigma_jaw = inf`` switches it off;
    - angle: ``angle_bins`` channels holding :func:`angle_bin_labels` of the rectangle's angle;
    - width: ``width / max_width`` clipped to ``[0, 1]``.

    Outside every band all maps are 0. Where bands overlap a pixel takes the largest quality and
    the width of the rectangle that gives it (the earlier one on a tie), and with
    ``angle_overlap="best"`` that rectangle's angle label too; with ``angle_overlap="max"`` the
    angle label is the bin-wise maximum of the labels of every rectangle whose band holds the
    pixel, so a pixel where several grasps of different angles are valid is labelled with all
    of them (the K bins can hold several modes; ``cos``/``sin`` cannot).

    Returns:
        dict of float maps ``quality`` ``(B, 1, H, W)``, ``angle`` ``(B, K, H, W)`` and ``width``
        ``(B, 1, H, W)``.
    """
    b, g, _ = grasps.shape
    h, w = size
    device = grasps.device
    valid = torch.isfinite(grasps).all(-1)
    safe = torch.where(valid[..., None], grasps, torch.zeros_like(grasps)).float()
    if angle_overlap not in ("best", "max"):
        raise ValueError(f"angle_overlap must be 'best' or 'max', got {angle_overlap!r}")
    bi, ji, pi, u, v = band_members(safe, valid, h, w, band)
    flat = bi * (h * w) + pi
    wid, jaw = safe[bi, ji, 3], safe[bi, ji, 4]
    logq = -0.5 * (u / (sigma_q * wid).clamp(min=1e-6)) ** 2
    if math.isfinite(sigma_jaw):
        logq = logq - 0.5 * (v / (sigma_jaw * jaw).clamp(min=1e-6)) ** 2
    q = torch.exp(logq)
    # the largest quality per pixel (0 where no band holds it) and the first rectangle that gives it
    best = torch.zeros(b * h * w, device=device).scatter_reduce_(0, flat, q, "amax", include_self=True)
    first = torch.where((q == best[flat]) & (q > 0), ji, torch.full_like(ji, g))
    owner = torch.full((b * h * w,), g, dtype=torch.long, device=device).scatter_reduce_(0, flat, first, "amin", include_self=True)
    owner = torch.where(owner < g, owner, torch.full_like(owner, -1)).reshape(b, h * w)
    best = best.reshape(b, h * w)
    hit = owner >= 0
    gathered = torch.gather(safe, 1, owner.clamp(min=0)[..., None].expand(-1, -1, 5))  # (B, P, 5)
    if angle_overlap == "max":
        # the bin-wise maximum over the rectangles whose band holds the pixel, taken over the
        # (pixel, rectangle) pairs of the bands only: a scatter-max of each pair's K labels
        labels = angle_bin_labels(safe[..., 2], angle_bins, sigma_a)                       # (B, G, K)
        angle = torch.zeros((b * h * w, angle_bins), device=device)
        rows = flat[:, None].expand(-1, angle_bins)
        angle.scatter_reduce_(0, rows, labels[bi, ji], "amax", include_self=True)
        angle = angle.reshape(b, h * w, angle_bins).permute(0, 2, 1)                       # (B, K, P)
    else:
        # each rectangle's K labels once, then gathered per pixel straight into (B, K, P)
        labels = angle_bin_labels(safe[..., 2], angle_bins, sigma_a).transpose(1, 2)       # (B, K, G)
        angle = torch.gather(labels, 2, owner.clamp(min=0)[:, None, :].expand(-1, angle_bins, -1)) * hit[:, None, :]
    width = torch.where(hit, (gathered[..., 3] / max_width).clamp(0, 1), torch.zeros_like(best))
    return {
        "quality": best.reshape(b, 1, h, w),
        "angle": angle.reshape(b, angle_bins, h, w).contiguous(),
        "width": width.reshape(b, 1, h, w),
    }
