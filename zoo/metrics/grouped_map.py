"""Grouped mean average precision: the instance / class / task mAP of task-oriented grasping
(Murali et al., "Same Object, Different Grasps: Data and Semantic Knowledge for Task-Oriented
Grasping", CoRL 2020, Sec. 5: AP over the grasps of each object instance, class or task, then
the mean over the groups).

Average precision is scikit-learn's ``average_precision_score`` (the step-wise area
``Σ_n (R_n − R_{n−1}) P_n`` over the distinct score thresholds, ties counted together),
computed for all groups at once with one sort. A group without a positive has no AP: it is
skipped and counted (``skipped``). States are concatenated lists, so DDP gathers every process's
scores before computing (exact, not an average of per-process figures).
"""
from __future__ import annotations

import torch
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

__all__ = ["GroupedMAP", "grouped_average_precision", "resampled_grouped_map"]


def grouped_average_precision(scores: torch.Tensor, labels: torch.Tensor, groups: torch.Tensor):
    """Per-group average precision of flat ``scores``, binary ``labels`` and integer ``groups``.

    Returns ``(group ids (K,), ap (K,), positives (K,))`` over the distinct groups, sorted by id;
    ``ap`` is NaN for a group with no positive.
    """
    scores, labels, groups = scores.reshape(-1).double(), labels.reshape(-1).double(), groups.reshape(-1).long()
    ids, gidx = torch.unique(groups, return_inverse=True)
    k = len(ids)
    if scores.numel() == 0:
        return ids, scores.new_zeros(0), scores.new_zeros(0, dtype=torch.long)
    # order: by group, then by score descending (stable two-pass sort)
    order = torch.argsort(scores, descending=True, stable=True)
    order = order[torch.argsort(gidx[order], stable=True)]
    g, s, y = gidx[order], scores[order], labels[order]
    n = len(g)
    start = torch.zeros(k, dtype=torch.long, device=g.device)
    counts = torch.bincount(g, minlength=k)
    start[1:] = counts.cumsum(0)[:-1]
    rank = torch.arange(n, device=g.device) - start[g] + 1          # 1-based position in its group
    ctp = torch.cumsum(y, 0)
    ctp = ctp - torch.cat([ctp.new_zeros(1), ctp])[start][g]          # true positives so far, in the group
    # last index of each block of equal (group, score): precision is read there (ties count together)
    new_block = torch.ones(n, dtype=torch.bool, device=g.device)
    new_block[1:] = (g[1:] != g[:-1]) | (s[1:] != s[:-1])
    block = torch.cumsum(new_block.long(), 0) - 1
    last = torch.zeros(int(block[-1]) + 1, dtype=torch.long, device=g.device).scatter_reduce_(
        0, block, torch.arange(n, device=g.device), reduce="amax")[block]
    precision = ctp[last] / rank[last].double()
    npos = torch.zeros(k, dtype=torch.double, device=g.device).index_add_(0, g, y)
    ap_sum = torch.zeros(k, dtype=torch.double, device=g.device).index_add_(0, g, precision * y)
    ap = torch.where(npos > 0, ap_sum / npos.clamp_min(1), torch.full_like(ap_sum, float("nan")))
    return ids, ap, npos.long()


class GroupedMAP(Metric):
    """Mean over groups of the average precision of the scores within each group.

    Args:
        ignore_index: label of entries to leave out (the TOG contract's −1 for padding/ignore).
        **kwargs: passed to :class:`torchmetrics.Metric`.

    ``update(scores, labels, groups)``: flat (or same-shape) tensors — scores (any real, higher
    = more likely positive), labels in {0, 1} (or ``ignore_index``), integer group ids.
    ``compute()`` -> the mean AP over the groups that hold a positive (NaN when none does);
    afterwards ``skipped`` holds the number of groups without a positive and ``per_group`` the
    ``(ids, ap, positives)`` of :func:`grouped_average_precision`.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, ignore_index: int = -1, **kwargs) -> None:
        super().__init__(**kwargs)
        self.ignore_index = ignore_index
        self.add_state("scores", default=[], dist_reduce_fx="cat")
        self.add_state("labels", default=[], dist_reduce_fx="cat")
        self.add_state("groups", default=[], dist_reduce_fx="cat")
        self.skipped = 0
        self.per_group = None

    def update(self, scores: torch.Tensor, labels: torch.Tensor, groups: torch.Tensor) -> None:
        scores, labels, groups = torch.as_tensor(scores), torch.as_tensor(labels), torch.as_tensor(groups)
        if not scores.shape == labels.shape == groups.shape:
            raise ValueError(f"scores, labels and groups must have one shape, got {tuple(scores.shape)}, "
                             f"{tuple(labels.shape)}, {tuple(groups.shape)}")
        keep = labels.reshape(-1) != self.ignore_index
        y = labels.reshape(-1)[keep]
        if not ((y == 0) | (y == 1)).all():
            raise ValueError(f"labels must be 0, 1 or {self.ignore_index} (ignored), got values {torch.unique(y).tolist()[:10]}")
        self.scores.append(scores.reshape(-1)[keep].float())
        self.labels.append(y.to(torch.int8))
        self.groups.append(groups.reshape(-1)[keep].long())

    def compute(self) -> torch.Tensor:
        scores, labels, groups = (dim_zero_cat(x) if (not isinstance(x, list) or x) else torch.zeros(0, device=self.device)
                                  for x in (self.scores, self.labels, self.groups))
        ids, ap, npos = grouped_average_precision(scores, labels, groups)
        self.per_group = (ids, ap, npos)
        has = npos > 0
        self.skipped = int((~has).sum())
        if not has.any():
            return torch.tensor(float("nan"), device=scores.device)
        return ap[has].mean().float()


def resampled_grouped_map(scores, labels, groups, weights, chunk_elements: int = 4_000_000):
    """Grouped mAP of flat ``scores``, 0/1 ``labels`` and integer ``groups`` (numpy, ``(n,)`` each)
    under each row of ``weights`` ``(R, n)`` (non-negative integers): entry ``i`` counted
    ``weights[r, i]`` times (0: left out), as a bootstrap resample of whole items counts their
    entries. Returns ``(R,)``.

    Per row, each group's average precision is that of the entries repeated by their weights
    (ties counted together, as :func:`grouped_average_precision`); the mAP is the mean over the
    groups with a weighted positive (NaN when none has one): exactly
    :func:`grouped_average_precision` of the repeated entries (up to float32 rounding of the
    precisions; the counts are exact).
    """
    import numpy as np

    s = np.asarray(scores, np.float64).reshape(-1)
    y = np.asarray(labels).reshape(-1) == 1
    g = np.asarray(groups).reshape(-1)
    w = np.atleast_2d(np.asarray(weights))
    if not s.shape == y.shape == g.shape or w.ndim != 2 or w.shape[1] != s.size:
        raise ValueError(f"scores, labels, groups must be (n,) and weights (R, n), got {s.shape}, {y.shape}, {g.shape}, {w.shape}")
    if s.size == 0 or not y.any():
        return np.full(w.shape[0], np.nan)
    order = np.lexsort((-s, g))                                  # by group, then score descending
    s, y, g = s[order], y[order], g[order]
    n = s.size
    first = np.r_[True, g[1:] != g[:-1]]
    group_of = np.cumsum(first) - 1
    new_block = first | np.r_[True, s[1:] != s[:-1]]
    last = np.r_[np.flatnonzero(new_block)[1:] - 1, n - 1][np.cumsum(new_block) - 1]   # end of each tie block
    pos = np.flatnonzero(y)                       # precision is read at the positives only
    at, pg = last[pos], group_of[pos]
    before = np.flatnonzero(first) - 1            # the entry before each group's first (-1: none)
    pstarts = np.flatnonzero(np.r_[True, pg[1:] != pg[:-1]])
    out = np.empty(w.shape[0])
    rows = max(1, int(chunk_elements) // n)
    for a in range(0, w.shape[0], rows):
        wc = w[a:a + rows][:, order].astype(np.float32)
        cn = np.cumsum(wc, 1)
        wy = np.zeros_like(wc)
        wy[:, pos] = wc[:, pos]
        ctp = np.cumsum(wy, 1)
        pad = np.zeros((wc.shape[0], 1), np.float32)
        base_n, base_tp = np.c_[cn, pad][:, before], np.c_[ctp, pad][:, before]      # index -1: the zero column
        num = ctp[:, at] - base_tp[:, pg]
        den = cn[:, at] - base_n[:, pg]
        prec = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        wp = wc[:, pos]
        ap_num = np.add.reduceat(wp * prec, pstarts, axis=1, dtype=np.float64)
        npos = np.add.reduceat(wp, pstarts, axis=1, dtype=np.float64)
        ap = np.divide(ap_num, npos, out=np.zeros_like(ap_num), where=npos > 0)
        has = npos > 0
        cnt = has.sum(1)
        out[a:a + rows] = np.where(cnt > 0, ap.sum(1) / np.maximum(cnt, 1), np.nan)
    return out
