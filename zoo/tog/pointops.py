"""PointNet++ point operations in plain torch (Qi, Yi, Su, Guibas, "PointNet++: Deep Hierarchical
Feature Learning on Point Sets in a Metric Space", NeurIPS 2017).

Everything is batched, channels-last (``(B, N, C)``) and device-agnostic; neighbour searches are
squared-distance matrices + ``topk``, farthest point sampling loops over the number of
*samples*, each iteration vectorised over the batch and the points. On the CPU, the index
computations (sampling, ball query, the selection of the ``k`` smallest distances) run as
compiled loops over the same distances (:mod:`zoo.tog.contact`; the same indices, no autograd
involved: gradients flow through the gathers as before); :func:`zoo.tog.contact.torch_only` or
``GRASPZOO_NO_NUMBA=1`` keeps everything in torch.

- :func:`farthest_point_sample` — iterative FPS (Sec. 3.2 of the paper, "sampling layer").
- :func:`ball_query` — the first ``k`` points within ``radius`` of each centre ("grouping layer").
- :func:`knn` — the ``k`` nearest points, sorted by distance.
- :func:`index_points` / :func:`group` — gathering of points or features by index.
- :class:`SetAbstraction` (single-scale grouping) and :class:`SetAbstractionMSG` (multi-scale
  grouping, Sec. 3.3) — sample, group, shared MLP, max-pool.
- :func:`three_interpolate` and :class:`FeaturePropagation` — inverse-distance weighted
  interpolation from the k = 3 nearest coarse points (Eq. 2 of the paper, p = 2), skip link, MLP.
"""
from __future__ import annotations

import contextlib
import threading
from typing import Sequence

import numpy as np
import torch
from torch import nn

from zoo.tog import contact

__all__ = [
    "square_distance", "farthest_point_sample", "ball_query", "knn", "index_points", "max_pool", "reference_ops", "group",
    "three_interpolate", "mlp", "SetAbstraction", "SetAbstractionMSG", "FeaturePropagation",
]


def square_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances ``(B, N, M)`` between ``a (B, N, C)`` and ``b (B, M, C)``.

    Computed as ``‖a‖² + ‖b‖² − 2 a·b`` (one matmul, as ``torch.cdist`` does) and clamped at 0.
    """
    d = (a * a).sum(-1, keepdim=True) + (b * b).sum(-1).unsqueeze(-2) - 2.0 * a @ b.transpose(-1, -2)
    return d.clamp_min_(0.0)


def farthest_point_sample(xyz: torch.Tensor, n: int, first: int = 1) -> torch.Tensor:
    """Indices ``(B, n)`` (int64) of ``n`` points of ``xyz (B, N, 3)`` chosen by farthest point sampling.

    The first ``first`` points of each cloud (indices ``0 .. first-1``) are taken as they are, in
    order — ``first=1`` is PointNet++'s deterministic start at point 0; TOG-v1 passes 6 so that the
    gripper's control points, placed first, are always centres. Every further pick is the point
    whose distance to the picked set is largest (ties: lowest index). ``n`` may exceed ``N``
    (points then repeat once all are picked, at distance 0).
    """
    b, num, _ = xyz.shape
    if not 1 <= first <= n:
        raise ValueError(f"first must be in [1, n={n}], got {first}")
    if first > num:
        raise ValueError(f"first={first} exceeds the number of points {num}")
    idx = torch.empty(b, n, dtype=torch.long, device=xyz.device)
    idx[:, :first] = torch.arange(first, device=xyz.device)
    dist = square_distance(xyz, xyz[:, :first]).amin(-1)  # (B, N) distance to the picked set
    kern = contact.cpu_kernels(xyz)
    if kern is not None:
        out = np.empty((b, n), np.int64)
        contact.run(kern.fps_range, b, _np(xyz), _np(dist), n, first, out, min_parallel=4)
        return torch.from_numpy(out)
    for i in range(first, n):
        nxt = dist.argmax(-1)
        idx[:, i] = nxt
        centre = xyz.gather(1, nxt.view(b, 1, 1).expand(b, 1, xyz.shape[-1]))
        dist = torch.minimum(dist, ((xyz - centre) ** 2).sum(-1))
    return idx


def ball_query(xyz: torch.Tensor, centres: torch.Tensor, radius: float, k: int,
               d2: torch.Tensor | None = None) -> torch.Tensor:
    """Indices ``(B, M, k)`` of up to ``k`` points of ``xyz (B, N, 3)`` within ``radius`` of each centre.

    The in-radius points (``‖p − c‖ ≤ radius``) are taken in increasing index order, the first
    ``k`` of them; when fewer than ``k`` lie within the radius the row is padded by repeating the
    first in-radius index (PointNet++'s convention, so that max-pooling is unaffected). A centre
    with no point within the radius gets its nearest point in every slot. Centres ``(B, M, 3)``;
    ``d2`` may pass their :func:`square_distance` to ``xyz`` when already computed (multi-scale
    grouping shares it across radii).
    """
    b, num = xyz.shape[:2]
    m = centres.shape[1]
    d2 = square_distance(centres, xyz) if d2 is None else d2  # (B, M, N)
    kern = contact.cpu_kernels(d2)
    if kern is not None:
        out = np.empty((b * m, k), np.int64)
        # the comparison in float32, as torch's ``d2 <= radius * radius`` makes it
        contact.run(kern.ball_query_range, b * m, _np(d2).reshape(b * m, num), np.float32(radius * radius), k, out)
        return torch.from_numpy(out).view(b, m, k)
    inside = d2 <= radius * radius
    # slot of each in-radius point = its rank among the in-radius points (cumsum); the others and
    # those beyond the k-th go to a spare slot k that is dropped
    slot = torch.cumsum(inside, -1, dtype=torch.int32) - 1
    slot = torch.where(inside & (slot < k), slot, torch.full_like(slot, k)).long()
    idx = torch.full((b, m, k + 1), num, dtype=torch.long, device=xyz.device)
    idx.scatter_(-1, slot, torch.arange(num, device=xyz.device).expand(b, m, num))
    idx = idx[..., :k]
    first = idx[..., :1]
    first = torch.where(first == num, d2.argmin(-1, keepdim=True), first)
    return torch.where(idx == num, first.expand_as(idx), idx)


def knn(query: torch.Tensor, xyz: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``k`` nearest points of ``xyz (B, N, 3)`` to each of ``query (B, M, 3)``.

    Returns ``(d2, idx)``, both ``(B, M, k)``: squared distances ascending and the indices.
    """
    if k > xyz.shape[1]:
        raise ValueError(f"k={k} exceeds the number of points {xyz.shape[1]}")
    d2 = square_distance(query, xyz)
    kern = contact.cpu_kernels(d2)
    if kern is None:
        return d2.topk(k, dim=-1, largest=False, sorted=True)
    rows = d2.shape[0] * d2.shape[1]
    val, idx = np.empty((rows, k), np.float32), np.empty((rows, k), np.int64)
    contact.run(kern.smallest_range, rows, _np(d2).reshape(rows, -1), k, val, idx)
    idx = torch.from_numpy(idx).view(*d2.shape[:2], k)
    if d2.requires_grad:
        return d2.gather(-1, idx), idx
    return torch.from_numpy(val).view(*d2.shape[:2], k), idx


def _np(t: torch.Tensor) -> np.ndarray:
    """A C-contiguous numpy view (or copy) of a CPU tensor, out of autograd."""
    return np.ascontiguousarray(t.detach().numpy())


def index_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows: ``points (B, N, C)``, ``idx (B, *S)`` int64 -> ``(B, *S, C)``.

    One ``index_select`` of whole rows over the flattened batch (its backward is an
    ``index_add_`` of rows, cheaper than ``gather``/``scatter_add_`` of single elements).
    """
    b, n, c = points.shape
    flat = idx.reshape(b, -1)
    if getattr(_REFERENCE, "depth", 0):
        return points.gather(1, flat.unsqueeze(-1).expand(-1, -1, c)).view(*idx.shape, c)
    if b > 1:
        flat = flat + torch.arange(b, device=idx.device).mul_(n)[:, None]
    out = points.reshape(b * n, c).index_select(0, flat.reshape(-1))
    return out.view(*idx.shape, c)


def max_pool(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Max over ``dim`` (PointNet++'s symmetric pooling). ``max`` rather than ``amax``: the same
    values, and the backward scatters into the one selected entry per output instead of masking
    every tied one (ties come from the repeated padding indices of :func:`ball_query`, identical
    rows, so the gradient reaching the inputs and the weights is the same)."""
    if getattr(_REFERENCE, "depth", 0):
        return x.amax(dim)
    return x.max(dim).values


_REFERENCE = threading.local()


@contextlib.contextmanager
def reference_ops():
    """Within the block (this thread): the original formulations of every op here — ``gather``
    for :func:`index_points`, ``amax`` for :func:`max_pool`, torch FPS, ball query and ``topk``
    (:func:`zoo.tog.contact.torch_only`). For parity tests and side-by-side benchmarks."""
    _REFERENCE.depth = getattr(_REFERENCE, "depth", 0) + 1
    try:
        with contact.torch_only():
            yield
    finally:
        _REFERENCE.depth -= 1


def group(xyz: torch.Tensor, features: torch.Tensor | None, centres: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """PointNet++ grouping: ``(B, M, K, 3 + C)`` of neighbour coordinates relative to their centre
    (``xyz[idx] − centre``) followed by the neighbours' features (none when ``features`` is None).

    ``xyz (B, N, 3)``, ``features (B, N, C)``, ``centres (B, M, 3)``, ``idx (B, M, K)``.
    """
    rel = index_points(xyz, idx) - centres.unsqueeze(2)
    if features is None:
        return rel
    return torch.cat([rel, index_points(features, idx)], -1)


def three_interpolate(xyz: torch.Tensor, known_xyz: torch.Tensor, known_feats: torch.Tensor,
                      k: int = 3, p: float = 2.0, eps: float = 1e-8) -> torch.Tensor:
    """Features at ``xyz (B, N, 3)`` interpolated from ``known_feats (B, M, C)`` at ``known_xyz (B, M, 3)``.

    Eq. 2 of PointNet++: ``f(x) = Σ_i w_i f_i / Σ_i w_i`` over the ``k`` nearest known points,
    ``w_i = 1 / (d(x, x_i)^p + eps)`` with ``p = 2`` (the paper's default) and ``k = 3``. With a
    single known point (global features) every point gets its features.
    """
    m = known_xyz.shape[1]
    if m == 1:
        return known_feats.expand(-1, xyz.shape[1], -1)
    d2, idx = knn(xyz, known_xyz, min(k, m))
    w = 1.0 / (d2.pow(p / 2.0) + eps)
    w = w / w.sum(-1, keepdim=True)
    return (index_points(known_feats, idx) * w.unsqueeze(-1)).sum(-2)


def _norm(kind: str, c: int) -> nn.Module:
    if kind == "layer":
        return nn.LayerNorm(c)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"norm must be 'layer' or 'none', got {kind!r}")


def mlp(channels: Sequence[int], norm: str = "layer", last_act: bool = True) -> nn.Sequential:
    """Shared (point-wise, channels-last) MLP ``Linear → norm → ReLU`` per layer.

    ``norm="layer"`` (LayerNorm) keeps every point, grasp and cloud independent of the others in
    the batch — in training too — which the TOG models rely on (a grasp's score must not depend
    on which other grasps are scored with it); ``"none"`` drops it. ``last_act=False`` leaves the
    last layer linear (a head).
    """
    layers: list[nn.Module] = []
    for i, (cin, cout) in enumerate(zip(channels[:-1], channels[1:])):
        layers.append(nn.Linear(cin, cout))
        if last_act or i < len(channels) - 2:
            layers += [_norm(norm, cout), nn.ReLU(inplace=True)]
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """Single-scale-grouping set abstraction: FPS ``npoint`` centres, ball query, shared MLP, max-pool.

    Args:
        npoint: number of centres (ignored when ``group_all``).
        radius, nsample: ball radius (metres) and neighbours per centre.
        in_channels: feature channels of the input points (0 for coordinates only).
        channels: MLP widths after the ``3 + in_channels`` input.
        group_all: one centre at the origin grouping every point (the global feature layer; the
            coordinates are used as they are, relative to the origin).
        first: points taken first by FPS (see :func:`farthest_point_sample`).
        norm: see :func:`mlp`.

    ``forward(xyz (B, N, 3), features (B, N, C) | None)`` -> ``(new_xyz (B, M, 3), new_features
    (B, M, channels[-1]))``.
    """

    def __init__(self, npoint: int | None, radius: float | None, nsample: int | None, in_channels: int,
                 channels: Sequence[int], group_all: bool = False, first: int = 1, norm: str = "layer"):
        super().__init__()
        self.npoint, self.radius, self.nsample, self.group_all, self.first = npoint, radius, nsample, group_all, first
        self.mlp = mlp([3 + in_channels, *channels], norm=norm)
        self.out_channels = channels[-1]

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None = None):
        if self.group_all:
            new_xyz = xyz.new_zeros(xyz.shape[0], 1, 3)
            grouped = xyz.unsqueeze(1) if features is None else torch.cat([xyz, features], -1).unsqueeze(1)
        else:
            new_xyz = index_points(xyz, farthest_point_sample(xyz, self.npoint, self.first))
            idx = ball_query(xyz, new_xyz, self.radius, self.nsample)
            grouped = group(xyz, features, new_xyz, idx)
        return new_xyz, max_pool(self.mlp(grouped), 2)


class SetAbstractionMSG(nn.Module):
    """Multi-scale-grouping set abstraction (Sec. 3.3 of PointNet++): one FPS, then per scale a
    ball query of its own radius and size and its own MLP; the scales' pooled features are
    concatenated. ``radii``, ``nsamples`` and ``channels`` have one entry per scale.
    """

    def __init__(self, npoint: int, radii: Sequence[float], nsamples: Sequence[int], in_channels: int,
                 channels: Sequence[Sequence[int]], first: int = 1, norm: str = "layer"):
        super().__init__()
        if not len(radii) == len(nsamples) == len(channels) >= 1:
            raise ValueError(f"radii, nsamples and channels need one entry per scale, got {len(radii)}, {len(nsamples)}, {len(channels)}")
        self.npoint, self.radii, self.nsamples, self.first = npoint, list(radii), list(nsamples), first
        self.mlps = nn.ModuleList(mlp([3 + in_channels, *c], norm=norm) for c in channels)
        self.out_channels = sum(c[-1] for c in channels)

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None = None):
        new_xyz = index_points(xyz, farthest_point_sample(xyz, self.npoint, self.first))
        out = []
        d2 = square_distance(new_xyz, xyz)
        for radius, k, layer in zip(self.radii, self.nsamples, self.mlps):
            idx = ball_query(xyz, new_xyz, radius, k, d2=d2)
            out.append(max_pool(layer(group(xyz, features, new_xyz, idx)), 2))
        return new_xyz, torch.cat(out, -1)


class FeaturePropagation(nn.Module):
    """PointNet++ feature propagation: interpolate coarse features to the dense points
    (:func:`three_interpolate`), concatenate the dense level's own (skip) features, shared MLP.

    ``forward(xyz (B, N, 3), known_xyz (B, M, 3), skip (B, N, Cs) | None, known (B, M, Ck))`` ->
    ``(B, N, channels[-1])``; ``in_channels = Cs + Ck``.
    """

    def __init__(self, in_channels: int, channels: Sequence[int], norm: str = "layer"):
        super().__init__()
        self.mlp = mlp([in_channels, *channels], norm=norm)
        self.out_channels = channels[-1]

    def forward(self, xyz, known_xyz, skip, known):
        f = three_interpolate(xyz, known_xyz, known)
        if skip is not None:
            f = torch.cat([skip, f], -1)
        return self.mlp(f)
