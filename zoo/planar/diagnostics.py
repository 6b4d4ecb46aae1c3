"""Why a planar grasp detector misses: each image's top-1 grasp sorted into one cause.

:func:`miss_breakdown` puts every image into exactly one of these classes, tested in this order:

- ``hit``: the grasp matches a ground-truth rectangle (:func:`zoo.geometry.iou.rect_match_batch`:
  IoU above ``iou`` and angle difference below ``angle``);
- ``none``: no grasp at all (a NaN row: no peak of the quality map above the decoder's threshold);
- ``angle``: right place, wrong angle: some ground truth would be matched by the prediction moved
  to that rectangle's angle and size (centre kept), and every such ground truth is at least
  ``angle`` away from the predicted angle;
- ``width``: right place and angle, wrong size: some ground truth at the right place (as above)
  is within ``angle`` of the predicted angle, yet the prediction's own opening and jaw miss it;
- ``place``: wrong place: no ground truth is matched even with its own angle and size at the
  predicted centre.

So ``angle`` and ``width`` count misses that a better angle or width head alone would have
turned into hits, ``place`` those that need a better quality map.
"""
from __future__ import annotations

import math

import torch

from zoo.geometry.iou import rect_iou, rect_match_batch
from zoo.geometry.rectangles import angle_difference

__all__ = ["MISS_CLASSES", "classify_misses", "miss_breakdown"]

MISS_CLASSES = ("hit", "none", "angle", "width", "place")


def classify_misses(preds: torch.Tensor, gts: torch.Tensor, iou: float = 0.25,
                    angle: float = math.radians(30)) -> torch.Tensor:
    """``(B,)`` class indices into :data:`MISS_CLASSES` for top-1 ``preds (B, 5)`` (or ``(B, N, 5+)``,
    row 0 used; NaN = no grasp) against NaN-padded ``gts (B, G, 5)``."""
    preds = torch.as_tensor(preds, dtype=torch.float64)
    gts = torch.as_tensor(gts, dtype=torch.float64)
    if preds.ndim == 3:
        preds = preds[:, 0]
    preds = preds[..., :5]
    if preds.ndim != 2 or preds.shape[-1] != 5:
        raise ValueError(f"preds must have shape (B, 5) or (B, N, 5+), got {tuple(preds.shape)}")
    if gts.ndim != 3 or gts.shape[-1] != 5 or gts.shape[0] != preds.shape[0]:
        raise ValueError(f"gts must have shape (B, G, 5) with B={preds.shape[0]}, got {tuple(gts.shape)}")
    hit = rect_match_batch(preds, gts, iou=iou, angle=angle)
    none = ~torch.isfinite(preds).all(-1)
    p = preds[:, None, :].expand_as(gts)
    # the prediction's centre with each ground truth's angle, opening and jaw
    moved = torch.cat([p[..., 0:2], gts[..., 2:5]], -1)
    at_place = rect_iou(moved, gts) > iou                                     # NaN rows -> False
    angle_ok = angle_difference(p[..., 2], gts[..., 2]) < angle
    place_ok = at_place.any(-1)
    width_wrong = (at_place & angle_ok).any(-1)
    out = torch.full(preds.shape[:1], MISS_CLASSES.index("place"), dtype=torch.long)
    out[place_ok] = MISS_CLASSES.index("angle")
    out[width_wrong] = MISS_CLASSES.index("width")
    out[none] = MISS_CLASSES.index("none")
    out[hit] = MISS_CLASSES.index("hit")
    return out


def miss_breakdown(preds: torch.Tensor, gts: torch.Tensor, iou: float = 0.25,
                   angle: float = math.radians(30)) -> dict[str, int]:
    """Counts of :func:`classify_misses` per class (every class present, possibly 0)."""
    cls = classify_misses(preds, gts, iou=iou, angle=angle)
    counts = torch.bincount(cls, minlength=len(MISS_CLASSES))
    return {name: int(counts[i]) for i, name in enumerate(MISS_CLASSES)}
