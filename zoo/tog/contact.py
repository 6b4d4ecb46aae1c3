"""CPU kernels of TOG-v2's grasp head at inference: exact grid kNN and a blocked contact MLP.

TOG-v2 scores a grasp by the ``k`` nearest encoded points of each of its six control points: a
gather, a subtraction, ``LayerNorm → ReLU → Linear → LayerNorm → ReLU`` per neighbour and a
max over the neighbours (:meth:`zoo.tog.TOGv2.grasp_logits`). In torch that is a brute-force
``(6G, N)`` distance matrix, a ``topk`` over it and several passes over a ``(6G, k, C)`` tensor.
Here, with `numba <https://numba.pydata.org>`_ compiled loops (no GIL, one slice of the queries
per torch intra-op thread):

- :func:`grid_knn` — the exact ``k`` nearest points by a uniform voxel grid over the cloud with
  sorted cell lists, searched in rings of cells around the query's cell until no unvisited cell
  can hold a nearer point; the queries go in the order of a grid over them, each search starting
  from the bound the previous query gives. Where the ``k``-th and the next neighbour are at
  nearly the same distance (closer than the rounding of the torch path's ``‖q‖² + ‖p‖² − 2 q·p``)
  the query is flagged, and :func:`contact_features` hands such queries to the torch kNN
  (:func:`zoo.tog.pointops.knn`) so that the chosen set is the one the torch path chooses.
- :func:`pooled_contacts` — per block of queries, the gathered, shifted and normalised
  neighbours (a kernel), the hidden linear layer (one ``addmm`` over the block) and the second
  normalisation reduced to the channel-wise maximum (a kernel; ``ReLU`` after the max, it is
  monotone): the ``(Q, k, C)`` tensor exists only a block at a time.

Both are used only where they give the torch path's result (CPU, float32, no autograd, finite
control points); every other case runs the torch path. :mod:`zoo.tog.pointops` runs its index
computations (farthest point sampling, ball query, the ``k`` smallest distances) on the kernels
of :mod:`zoo.tog._kernels` too, through :func:`cpu_kernels` and :func:`run`;
:func:`torch_only` (or ``GRASPZOO_NO_NUMBA=1``) switches all of them off. The kernels are
compiled on first use and cached on disk.
"""
from __future__ import annotations

import contextlib
import importlib.util
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from zoo.errors import DataError

__all__ = ["available", "torch_only", "cpu_kernels", "run", "grid_knn", "pooled_contacts", "contact_features", "GRID_POINTS_PER_CELL", "CHUNK"]

GRID_POINTS_PER_CELL = 16.0  # mean points per cell of the bounding box's grid (cell side from it)
_MIN_PARALLEL = 256  # queries below which one thread does the work
CHUNK = 1024  # queries per block of the contact MLP (its buffers stay in the cache)


_HAVE_NUMBA = importlib.util.find_spec("numba") is not None
_OFF = threading.local()


def available() -> bool:
    """Whether the compiled kernels can run: numba installed, not disabled by
    ``GRASPZOO_NO_NUMBA=1``, not inside :func:`torch_only`."""
    return (_HAVE_NUMBA and not getattr(_OFF, "depth", 0)
            and os.environ.get("GRASPZOO_NO_NUMBA", "") not in ("1", "true", "yes"))


@contextlib.contextmanager
def torch_only():
    """Within the block (this thread) every TOG op runs its plain torch implementation."""
    _OFF.depth = getattr(_OFF, "depth", 0) + 1
    try:
        yield
    finally:
        _OFF.depth -= 1


def cpu_kernels(*tensors: torch.Tensor):
    """The kernel module when the compiled kernels can serve these tensors (CPU, float32), else None."""
    if not available() or any(t.device.type != "cpu" or t.dtype != torch.float32 for t in tensors):
        return None
    return _kernels()


def _kernels():
    if not _HAVE_NUMBA:
        raise RuntimeError("zoo.tog.contact's kernels need numba (pip install numba)")
    from zoo.tog import _kernels  # local: optional numba (slow to import; only the CPU kernels use it)

    return _kernels


def _split(n: int, min_parallel: int, threads: int | None = None) -> list[tuple[int, int]]:
    threads = max(1, torch.get_num_threads() if threads is None else threads)
    if n < min_parallel or threads == 1:
        return [(0, n)]
    step = -(-n // threads)
    return [(i, min(n, i + step)) for i in range(0, n, step)]


_POOL: dict[tuple[int, int], ThreadPoolExecutor] = {}


@contextlib.contextmanager
def _intra_op_threads(n: int):
    """Within the block, torch ops use ``n`` intra-op threads (restored after)."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def run(fn, n: int, *args, min_parallel: int = _MIN_PARALLEL, threads: int | None = None) -> None:
    """``fn(*args, q0, q1)`` over ``[0, n)``, one slice per thread (the kernels release the GIL)
    when there are at least ``min_parallel`` items; ``threads`` defaults to torch's intra-op
    thread count."""
    parts = _split(n, min_parallel, threads)
    if len(parts) == 1:
        fn(*args, 0, n)
        return
    key = (os.getpid(), len(parts))  # a forked child does not inherit the parent's pool threads
    pool = _POOL.get(key)
    if pool is None:
        pool = _POOL[key] = ThreadPoolExecutor(len(parts), thread_name_prefix="graspzoo-contact")
    for f in [pool.submit(fn, *args, a, b) for a, b in parts]:
        f.result()


def _cell_size(xyz: np.ndarray) -> float:
    ext = xyz.max(0) - xyz.min(0)
    big = float(ext.max())
    if big <= 0:
        return 1.0
    vol = float(np.prod(np.maximum(ext, big / 64)))
    return max((vol * GRID_POINTS_PER_CELL / len(xyz)) ** (1 / 3), big / 256)


# the torch path's squared distances ‖q‖² + ‖p‖² − 2 q·p are rounded within a few float32 ulps of
# ‖q‖² + ‖p‖²; neighbours closer than this (relative to that sum) may be ordered either way there
_TIE_REL = 1e-6


def grid_knn(query: np.ndarray, xyz: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``k`` nearest points of ``xyz (N, 3)`` to each row of ``query (Q, 3)`` (float arrays).

    Returns ``(idx (Q, k) int64, ambiguous (Q,) bool)``: indices in no particular order, and
    whether the ``k``-th and the next nearest distances are within the float32 rounding of
    :func:`zoo.tog.pointops.square_distance` (where the torch path may choose either; duplicated
    points do not count).
    """
    kern = _kernels()
    xyz = np.ascontiguousarray(xyz, np.float64)
    query = np.ascontiguousarray(query, np.float64)
    n = len(xyz)
    if not 1 <= k <= n:
        raise ValueError(f"k={k} must be in [1, {n}] (the number of points)")
    if not (np.isfinite(xyz).all() and np.isfinite(query).all()):
        raise ValueError("grid_knn: points and queries must be finite")
    cell = _cell_size(xyz)
    lo, dims, starts, sxyz, order = kern.build_grid(xyz, cell)
    idx = np.empty((len(query), k), np.int64)
    flag = np.empty(len(query), np.bool_)
    r2max = float((xyz * xyz).sum(1).max())
    perm = kern.query_order(query, cell)
    run(kern.knn_range, len(query), query, perm, lo, cell, dims, starts, sxyz, order, k, _TIE_REL, r2max, idx, flag)
    return idx, flag


def pooled_contacts(pre: np.ndarray, query: np.ndarray, wx: np.ndarray, idx: np.ndarray, ln1, linear, ln2) -> np.ndarray:
    """``max_j ReLU(LN2(W2 ReLU(LN1(pre[idx_j] − W_x q)) + b2))`` per query ``q``, without the ``(Q, k, C)`` tensor.

    ``pre (N, C)``, ``query (Q, 3)``, ``wx (C, 3)`` (the first layer's coordinate columns),
    ``idx (Q, k)``; ``ln1``, ``ln2`` :class:`torch.nn.LayerNorm` (over the last dimension, with
    affine parameters) and ``linear`` the :class:`torch.nn.Linear` between them. The queries go
    in blocks of :data:`CHUNK`: a kernel writes the block's ``(CHUNK·k, C)`` hidden-layer inputs,
    one ``addmm`` applies the linear layer, a second kernel normalises and max-pools. Returns
    ``(Q, C_out)`` float32. Non-finite features or queries (from coordinates near float32's
    range) are a :class:`~zoo.errors.DataError`.
    """
    kern = _kernels()

    def arr(t):
        return np.ascontiguousarray(t.detach().cpu().numpy() if isinstance(t, torch.Tensor) else t, np.float32)

    # centred over the channels: LN1's input (pre − W_x q) and LN2's (the hidden layer's output)
    # then have mean zero, and the kernels compute only the variances
    pre, query, wx = arr(pre), arr(query), arr(wx)
    bad = ~np.isfinite(pre).all(1)
    if bad.any() or not np.isfinite(query).all():
        # the kernels assume finite values (fast math); such features come from coordinates near
        # float32's range (a cloud with a point at 1e30), which no cloud in metres has
        raise DataError(f"TOG-v2 contact features: {int(bad.sum())} of {len(pre)} encoded points have non-finite "
                        f"features{'' if np.isfinite(query).all() else ' and the control points are not finite'} "
                        "(coordinates near float32's range? clouds are in metres, within 1e6 m of the origin)")
    pre = pre - pre.mean(1, keepdims=True)
    wxt = np.ascontiguousarray((wx - wx.mean(0, keepdims=True)).T)
    idx = np.ascontiguousarray(idx, np.int64)
    nq, k = idx.shape
    ch, co = pre.shape[1], linear.out_features
    g1, b1, g2, b2n = arr(ln1.weight), arr(ln1.bias), arr(ln2.weight), arr(ln2.bias)
    weight, bias = linear.weight.detach(), linear.bias.detach()
    weight, bias = (weight - weight.mean(0, keepdim=True)).T, bias - bias.mean()
    out = np.empty((nq, co), np.float32)
    eps1, eps2 = np.float32(ln1.eps), np.float32(ln2.eps)

    def blocks(q0: int, q1: int) -> None:  # one thread's queries, block by block, its own buffers
        block = min(CHUNK, q1 - q0)
        h = torch.empty(block * k, ch)
        v = torch.empty(block * k, co)
        hn, vn = h.numpy(), v.numpy()
        for a in range(q0, q1, block):
            b = min(q1, a + block)
            rows = (b - a) * k
            kern.contact_in_range(pre, query, wxt, idx, g1, b1, eps1, hn, a, a, b)
            torch.addmm(bias, h[:rows], weight, out=v[:rows])
            kern.contact_out_range(vn, k, g2, b2n, eps2, out, a, a, b)

    threads = torch.get_num_threads()
    if len(_split(nq, _MIN_PARALLEL, threads)) == 1:
        blocks(0, nq)
    else:
        # the threads' torch calls run on one intra-op thread each (the work is already split
        # over the intra-op thread count): no second level of threads competing for the cores
        with _intra_op_threads(1):
            run(blocks, nq, threads=threads)
    return out


def contact_features(pre: torch.Tensor, xyz: torch.Tensor, query: torch.Tensor, wx: torch.Tensor, k: int,
                     ln1, linear, ln2, knn) -> torch.Tensor:
    """The pooled contact features ``(Q, C_out)`` of TOG-v2's grasp head for one cloud.

    ``pre (N, C)`` the per-point first-layer projections, ``xyz (N, 3)`` the encoded points,
    ``query (Q, 3)`` the control points and ``wx (C, 3)`` the first layer's coordinate columns
    (network units). Queries whose ``k``-th neighbour is ambiguous (:func:`grid_knn`) take their
    neighbours from ``knn`` (:func:`zoo.tog.pointops.knn`, passed in: point ops use this module's
    kernels) run with its torch ``topk``.
    """
    pre, xyz, query, wx = (t.detach() for t in (pre, xyz, query, wx))
    idx, ambiguous = grid_knn(query.numpy(), xyz.numpy(), k)
    if ambiguous.any():
        rows = torch.from_numpy(np.flatnonzero(ambiguous))
        with torch_only():
            idx[rows.numpy()] = knn(query[rows][None], xyz[None], k)[1][0].numpy()
    return torch.from_numpy(pooled_contacts(pre.numpy(), query.numpy(), wx.numpy(), idx, ln1, linear, ln2))
