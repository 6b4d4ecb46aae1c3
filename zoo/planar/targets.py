"""Training targets rendered from grasp rectangles.

The DataModules yield raw rectangles; each planar model turns them into the dense maps it is
trained on, so an ablation of the target encoding changes only the model.

:func:`ggcnn_targets` implements the GG-CNN encoding (Morrison et al., 2018, Sec. IV-B): the
quality map is 1 on the middle third of every rectangle (a third of the opening along the grasp
axis, the full jaw across it) and 0 elsewhere; on the same pixels the angle is stored as
``cos 2θ`` and ``sin 2θ`` and the width (gripper opening) as ``width / max_width``. Where
rectangles overlap the later one wins, as when they are drawn in order.

Rendering is vectorised over pixels, rectangles and the batch; rectangles are processed in
chunks to bound memory.
"""
from __future__ import annotations

import torch

__all__ = ["pixel_grid", "rect_local_coords", "ggcnn_targets"]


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


def ggcnn_targets(
    grasps: torch.Tensor,
    size: tuple[int, int],
    max_width: float = 150.0,
    band: float = 1.0 / 3.0,
    chunk: int = 16,
) -> dict[str, torch.Tensor]:
    """GG-CNN target maps from NaN-padded rectangles.

    Args:
        grasps: ``(B, G, 5)`` rectangles ``(cx, cy, angle, width, jaw)``; rows with NaN are padding.
        size: ``(H, W)`` of the maps (the network input's pixels).
        max_width: opening in pixels that maps to width 1.0.
        band: fraction of the opening, centred, that is labelled graspable (1/3 in GG-CNN).
        chunk: rectangles rendered at once (memory bound ``B*chunk*H*W`` floats).

    Returns:
        dict of ``(B, 1, H, W)`` float maps ``quality``, ``cos``, ``sin``, ``width``.
    """
    b, g, _ = grasps.shape
    h, w = size
    device = grasps.device
    grid = pixel_grid(h, w, device=device)
    owner = torch.full((b, h * w), -1, dtype=torch.long, device=device)
    valid = torch.isfinite(grasps).all(-1)                                   # (B, G)
    safe = torch.where(valid[..., None], grasps, torch.zeros_like(grasps))
    for s in range(0, g, chunk):
        r = safe[:, s : s + chunk].float()
        u, v = rect_local_coords(r, grid)
        inside = (u.abs() <= r[..., 3:4] * band / 2) & (v.abs() <= r[..., 4:5] / 2)
        inside &= valid[:, s : s + chunk, None]
        idx = torch.arange(s, s + r.shape[1], device=device)[None, :, None]
        last = torch.where(inside, idx, torch.full_like(idx, -1)).amax(1)     # (B, P)
        owner = torch.maximum(owner, last)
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
