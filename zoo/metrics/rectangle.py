"""Rectangle accuracy: the Cornell/Jacquard grasp-detection metric as a ``torchmetrics.Metric``.

An image counts as correct when its top-1 predicted grasp matches any of its ground-truth
rectangles: angle difference (modulo pi) below ``angle_threshold`` and IoU above
``iou_threshold`` (see :func:`zoo.geometry.rect_match_batch`). The states are two integer
counters summed across processes, so the metric is exact under DDP.
"""
from __future__ import annotations

import math
import numbers
from typing import Iterable, Optional

import torch
from torchmetrics import Metric, MetricCollection

from zoo.geometry.iou import rect_match_batch

__all__ = ["RectangleAccuracy", "rectangle_accuracy_collection"]


def _real(value, name: str) -> float:
    is_scalar_tensor = isinstance(value, torch.Tensor) and value.numel() == 1
    if isinstance(value, bool) or not (isinstance(value, numbers.Real) or is_scalar_tensor):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


class RectangleAccuracy(Metric):
    """Fraction of images whose top-1 grasp matches one of their ground-truth rectangles.

    Args:
        iou_threshold: a match needs IoU strictly above this, in ``(0, 1)``.
        angle_threshold: a match needs an angle difference strictly below this (radians),
            in ``(0, pi/2]``.
        **kwargs: passed to :class:`torchmetrics.Metric`.

    ``update(preds, gts)``: ``preds`` is ``(B, 5)`` or ``(B, N, 5)`` grasps ranked best first
    (only index 0 is used; a NaN row counts as wrong), ``gts`` is ``(B, G, 5)`` padded with NaN
    rows. Rows are ``(cx, cy, angle, width, jaw)`` as in :mod:`zoo.geometry.rectangles`.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    correct: torch.Tensor
    total: torch.Tensor

    def __init__(self, iou_threshold: float = 0.25, angle_threshold: float = math.radians(30),
                 **kwargs) -> None:
        super().__init__(**kwargs)
        iou_threshold = _real(iou_threshold, "iou_threshold")
        angle_threshold = _real(angle_threshold, "angle_threshold")
        if not 0.0 < iou_threshold < 1.0:
            raise ValueError(f"iou_threshold must be in (0, 1), got {iou_threshold}")
        if not 0.0 < angle_threshold <= math.pi / 2:
            raise ValueError(f"angle_threshold must be in (0, pi/2] radians, got {angle_threshold}")
        self.iou_threshold = iou_threshold
        self.angle_threshold = angle_threshold
        self.add_state("correct", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("total", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(self, preds: torch.Tensor, gts: torch.Tensor) -> None:
        """Count one batch: ``preds (B, 5)`` or ``(B, N, 5)``, ``gts (B, G, 5)`` NaN-padded."""
        hit = self.hits(preds, gts)
        self.correct += hit.sum().to(self.correct.device)
        self.total += hit.shape[0]

    def hits(self, preds: torch.Tensor, gts: torch.Tensor) -> torch.Tensor:
        """Per image of the batch, whether its top-1 grasp is correct: a ``(B,)`` bool tensor
        (what :meth:`update` counts; the metric's state is not changed)."""
        preds = torch.as_tensor(preds)
        gts = torch.as_tensor(gts)
        if preds.ndim == 3:
            if preds.shape[1] == 0:
                raise ValueError("preds must hold at least one grasp per image, got N=0")
            preds = preds[:, 0]
        if preds.ndim != 2 or preds.shape[-1] != 5:
            raise ValueError(f"preds must have shape (B, 5) or (B, N, 5), got {tuple(preds.shape)}")
        if gts.ndim != 3 or gts.shape[-1] != 5 or gts.shape[0] != preds.shape[0]:
            raise ValueError(
                f"gts must have shape (B, G, 5) with B={preds.shape[0]}, got {tuple(gts.shape)}")
        return rect_match_batch(preds, gts.to(preds.device), iou=self.iou_threshold, angle=self.angle_threshold)

    def compute(self) -> torch.Tensor:
        """Accuracy as a float tensor; 0 when nothing has been counted."""
        total = self.total.to(torch.get_default_dtype())
        return torch.where(self.total > 0, self.correct / total.clamp(min=1), torch.zeros_like(total))


def _key(iou: float, angle: float) -> str:
    key = f"acc_iou{round(iou * 100)}"
    deg = round(math.degrees(angle))
    return key if deg == 30 else f"{key}_ang{deg}"


def rectangle_accuracy_collection(ious: Iterable[float] = (0.25, 0.30, 0.35, 0.40, 0.45),
                                  angles: Iterable[float] = (math.radians(30),),
                                  prefix: Optional[str] = None) -> MetricCollection:
    """A :class:`~torchmetrics.MetricCollection` of :class:`RectangleAccuracy` for ious x angles.

    Keys are ``acc_iou25`` (IoU as a whole percent) for the 30-degree angle and
    ``acc_iou25_ang20`` (angle in whole degrees) for any other. Two settings that round to the
    same key raise ``ValueError``. Compute groups are disabled: metrics with different
    thresholds must never share states, even when they happen to agree on a first batch.
    """
    metrics = {}
    for angle in angles:
        for iou in ious:
            key = _key(float(iou), float(angle))
            if key in metrics:
                raise ValueError(f"thresholds iou={iou}, angle={angle} repeat the key {key!r}")
            metrics[key] = RectangleAccuracy(iou_threshold=iou, angle_threshold=angle)
    return MetricCollection(metrics, prefix=prefix, compute_groups=False)
