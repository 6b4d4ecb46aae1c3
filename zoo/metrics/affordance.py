"""Affordance quality: how well a per-point affordance prediction finds the part a task's grasps must hold.

The synthetic TOG benchmark knows, for every sample, which points lie on the task's part (the
batch's ``task_part``: 1 there, 0 elsewhere; all 0 for an incompatible object-task pair; −1 when
the source does not know parts). Per sample with at least one task-part point:

- **AP**: average precision of the per-point affordance as a detector of the task-part points
  (:func:`zoo.metrics.grouped_map.grouped_average_precision`, one group per sample);
- **peak distance**: distance (metres) from the point of highest affordance to the nearest
  task-part point (0 when the peak lies on the part);
- **peak hit**: whether the peak lies on the part.

:class:`AffordanceQuality` averages them over the samples seen (samples without a task-part
point are skipped and counted); the states are sums, so DDP adds every process's share.
"""
from __future__ import annotations

import torch
from torchmetrics import Metric

from zoo.metrics.grouped_map import grouped_average_precision

__all__ = ["affordance_quality", "AffordanceQuality"]


def affordance_quality(points: torch.Tensor, prob: torch.Tensor, task_part: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-sample affordance quality of ``prob (B, N)`` on clouds ``points (B, N, 3)`` against
    ``task_part (B, N)`` (1 = on the task's part, 0 = not, −1 = unknown).

    Returns ``{"valid" (B,) bool, "ap" (B,), "peak_dist" (B,), "peak_hit" (B,)}``: ``valid``
    marks the samples with a task-part point (the other entries are NaN there). A peak tied
    between points is the first of them.
    """
    points, prob, task_part = torch.as_tensor(points), torch.as_tensor(prob), torch.as_tensor(task_part)
    if points.ndim != 3 or points.shape[-1] != 3 or prob.shape != points.shape[:2] or task_part.shape != prob.shape:
        raise ValueError(f"expected points (B, N, 3), prob (B, N) and task_part (B, N), got {tuple(points.shape)}, "
                         f"{tuple(prob.shape)}, {tuple(task_part.shape)}")
    b, n = prob.shape
    on = task_part == 1
    valid = on.any(1) & (task_part >= 0).all(1)
    nan = torch.full((b,), float("nan"), dtype=torch.float64, device=prob.device)
    ap, dist, hit = nan.clone(), nan.clone(), nan.clone()
    if valid.any():
        v = valid.nonzero()[:, 0]
        groups = v[:, None].expand(-1, n)
        _, ap_v, _ = grouped_average_precision(prob[v].double(), on[v].double(), groups)
        ap[v] = ap_v
        peak = prob[v].argmax(1)
        peak_xyz = points[v, peak].double()                                        # (V, 3)
        d = (points[v].double() - peak_xyz[:, None]).norm(dim=-1)                  # (V, N)
        dist[v] = torch.where(on[v], d, torch.full_like(d, float("inf"))).amin(1)
        hit[v] = on[v, peak].double()
    return {"valid": valid, "ap": ap, "peak_dist": dist, "peak_hit": hit}


class AffordanceQuality(Metric):
    """Mean per-sample affordance AP, peak distance (metres) and peak hit rate (:func:`affordance_quality`).

    ``update(points, prob, task_part)`` with the shapes of :func:`affordance_quality`;
    ``compute()`` -> ``{"ap", "peak_dist", "peak_hit", "samples"}`` (NaN means when no sample had a
    task-part point); ``skipped`` counts the samples without one.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        for k in ("ap", "peak_dist", "peak_hit", "samples", "skipped"):
            self.add_state(k, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, points: torch.Tensor, prob: torch.Tensor, task_part: torch.Tensor) -> None:
        q = affordance_quality(points, prob, task_part)
        v = q["valid"]
        self.ap += q["ap"][v].sum()
        self.peak_dist += q["peak_dist"][v].sum()
        self.peak_hit += q["peak_hit"][v].sum()
        self.samples += v.sum()
        self.skipped += (~v).sum()

    def compute(self) -> dict[str, torch.Tensor]:
        n = self.samples
        out = {k: (getattr(self, k) / n if n > 0 else torch.tensor(float("nan"), dtype=torch.float64)).float()
               for k in ("ap", "peak_dist", "peak_hit")}
        out["samples"] = n.float()
        return out
