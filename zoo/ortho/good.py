"""Orthographic projections of an object point cloud and the GOOD descriptor.

GOOD — "Global Orthographic Object Descriptor" (Kasaei, Tomé, Seabra Lopes, Oliveira, Pattern
Recognition Letters 2016) — and the orthographic depth views of OrthographicNet (Kasaei 2019):

1. **Local reference frame** (Sec. 3.1 of GOOD): PCA of the points about their centroid; X is the
   eigenvector of the largest eigenvalue, Y of the second, Z = X × Y (a right-handed frame).
   The sign of an eigenvector is arbitrary, so X and Y are disambiguated by point counts: the
   axis is flipped when more points lie on its negative side than on its positive side (the
   side holding more points is the positive one). Ties (equal counts, e.g. a mirror-symmetric
   cloud) fall back to the sign of the third central moment ``Σ x³`` along the axis, and when
   that is zero as well the eigen-solver's sign is kept (such a cloud is symmetric along the
   axis, so either sign gives the same descriptor up to a mirror image).
2. **Three orthographic projections** onto the planes YoZ, XoZ and XoY of that frame (the
   coordinate dropped is the projection axis). All three share one square support whose side
   ``L`` is the largest side of the cloud's axis-aligned bounding box in the frame; each square
   is centred on the bounding-box centre of its two in-plane coordinates, so every point falls
   inside it (GOOD centres the planes on the cloud; the bounding-box centre is used here so that
   no point is clipped — both are invariant to rotation, translation and scale).
3. **Distribution matrices** (Eq. 2): each support is cut into ``n × n`` bins; a bin holds the
   number of projected points it receives, and the matrix is normalised to sum 1.
4. **View order** (Sec. 3.3): the projection with the largest Shannon entropy (Eq. 3, base 2) is
   first. ``order="reference"`` (the default) then follows the author's reference implementation
   (PCL's ``pcl::GOODEstimation``, ``features/impl/good.hpp``): the other two views are put in
   *increasing* order of their variance, where the variance of a view is taken over its ``n²``
   bins laid out as one vector (:func:`view_variance`, ``kind="reference"``): with ``p_k`` the
   probability of the ``k``-th bin (``k = 0 … n² − 1``, the first in-plane axis varying slowest,
   see the layout below) and ``m`` the plain average of the ``n²`` probabilities (``1/n²`` for a
   normalised view — the reference subtracts this average of the bin *values*, not the expected bin
   index), it is ``Σ_k p_k (k + 1 − m)²``. Ties keep the frame order (YoZ, XoZ, XoY), as the
   reference does (its first view is the first maximum, its comparison of the other two is ``≤``).
   ``order="spatial"`` is GraspZoo's earlier rule: the other two by *decreasing* spatial second
   central moment ``Σ p · ((r − μ_r)² + (c − μ_c)²)`` (bin coordinates divided by ``n``, so it does
   not depend on the bin count; :func:`view_variance` ``kind="spatial"``), which does not depend
   on the layout. ``order="entropy"`` sorts all three by entropy, the spatial variance breaking
   ties. Every rule is a function of the distribution matrices alone, so the descriptor's
   invariance to rotation, translation, scale and point order does not depend on the choice.
5. **Descriptor**: the three ordered matrices flattened and concatenated: ``3 n²`` values.

Layout of a view (shared by :func:`distribution_matrices`, :func:`orthographic_views` and
:mod:`zoo.ortho.grasps`): a view with in-plane frame axes ``(u, v)`` and projection axis ``w`` (for
YoZ ``(u, v, w) = (Y, Z, X)``, XoZ ``(X, Z, Y)``, XoY ``(X, Y, Z)``) is an ``n × n`` array.
``layout="reference"`` (the default) is the reference implementation's: row ``i`` bins ``u`` and
column ``j`` bins ``v``, so the flattened view lists the bins with ``u`` varying slowest.
``layout="transposed"`` is GraspZoo's earlier one: row bins ``v``, column bins ``u``. Cell
``(i, j)`` covers ``[i, i+1)·L/n`` and ``[j, j+1)·L/n`` above the lower corner of its axis.
``info["image_axes"]`` of :func:`orthographic_views` names, per view, the frame axes of its
columns and rows. A depth view's viewer looks along ``−w`` from the ``+w`` side.

Everything is vectorised numpy (``np.bincount`` / ``np.maximum.at``; no per-point loops).
"""
from __future__ import annotations

import numpy as np

from zoo.errors import ConfigError, DataError

__all__ = ["PLANES", "check_points", "local_reference_frame", "to_frame", "projection_support",
           "distribution_matrices", "view_entropy", "view_variance", "view_order", "good_descriptor",
           "orthographic_views"]

# name -> (u, v, w) frame axis indices: in-plane column axis, in-plane row axis, projection axis
PLANES = {"YoZ": (1, 2, 0), "XoZ": (0, 2, 1), "XoY": (0, 1, 2)}
PLANE_NAMES = tuple(PLANES)
ORDERS = ("reference", "spatial", "entropy")
LAYOUTS = ("reference", "transposed")
VARIANCES = ("reference", "spatial")
KINDS = ("depth", "count")
DEPTH_MARGIN = 0.1      # depth views: the far limit lies this fraction of L behind the support


def check_points(points, what: str = "points") -> np.ndarray:
    """``(N, 3)`` finite float64 array of at least 2 distinct points, or :class:`DataError`."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{what}: expected an (N, 3) array of numbers, got {type(points).__name__}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"{what}: expected shape (N, 3), got {p.shape}")
    if p.shape[0] == 0:
        raise DataError(f"{what}: the cloud is empty (0 points)")
    bad = ~np.isfinite(p).all(1)
    if bad.any():
        raise DataError(f"{what}: {int(bad.sum())} of {len(p)} points are NaN or infinite (first at row {int(np.argmax(bad))}); "
                        "drop them first")
    if p.shape[0] < 2:
        raise DataError(f"{what}: a cloud of 1 point has no reference frame; at least 2 distinct points are needed")
    if np.ptp(p, axis=0).max() == 0:
        raise DataError(f"{what}: all {len(p)} points are identical; the cloud has no extent")
    return p


def _sign(coord: np.ndarray) -> float:
    """+1 or -1: the side of the axis with more points is positive; ties -> sign of Σ x³; then +1."""
    pos = int(np.count_nonzero(coord > 0))
    neg = int(np.count_nonzero(coord < 0))
    if pos != neg:
        return 1.0 if pos > neg else -1.0
    m3 = float(np.sum(coord ** 3))
    return -1.0 if m3 < 0 else 1.0


def local_reference_frame(points) -> tuple[np.ndarray, np.ndarray]:
    """GOOD's local reference frame: ``(origin (3,), R (3, 3))``, the rows of ``R`` are X, Y, Z.

    ``origin`` is the centroid; X, Y are the first two principal axes, sign-disambiguated by
    point counts (see the module docstring for ties); Z = X × Y. Frame coordinates of the cloud
    are ``(points − origin) @ R.T`` (:func:`to_frame`).
    """
    p = check_points(points)
    origin = p.mean(0)
    centred = p - origin
    cov = centred.T @ centred / len(p)
    _, vecs = np.linalg.eigh(cov)                 # ascending eigenvalues
    x, y = vecs[:, 2].copy(), vecs[:, 1].copy()
    x *= _sign(centred @ x)
    y *= _sign(centred @ y)
    z = np.cross(x, y)
    return origin, np.stack([x, y, z / np.linalg.norm(z)])


def to_frame(points, origin: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Points in the frame ``(origin, R)`` of :func:`local_reference_frame`."""
    return (np.asarray(points, dtype=np.float64) - origin) @ R.T


def projection_support(local: np.ndarray) -> tuple[float, np.ndarray]:
    """``(L, lo)``: side of the shared square support and the lower corner per frame axis (3,).

    For axis ``a`` the support along ``a`` is ``[lo[a], lo[a] + L]``, centred on the bounding box.
    """
    mn, mx = local.min(0), local.max(0)
    L = float((mx - mn).max())
    return L, (mn + mx) / 2 - L / 2


def _check_bins(bins, key: str = "bins") -> int:
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or int(bins) < 1:
        raise ConfigError(key, f"must be an integer >= 1, got {bins!r}")
    return int(bins)


def _bin_indices(local: np.ndarray, L: float, lo: np.ndarray, n: int) -> np.ndarray:
    """``(N, 3)`` integer bin of every point along every frame axis (clipped to ``[0, n)``)."""
    idx = np.floor((local - lo) / L * n).astype(np.int64)
    return np.clip(idx, 0, n - 1)


def _check_layout(layout: str) -> str:
    if layout not in LAYOUTS:
        raise ConfigError("layout", f"must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    return layout


def _row_col(plane: tuple, layout: str) -> tuple[int, int]:
    """Frame axes ``(row, column)`` of a plane's ``(u, v, w)`` in ``layout``."""
    u, v, _ = plane
    return (u, v) if layout == "reference" else (v, u)


def distribution_matrices(local: np.ndarray, bins: int, L: float | None = None, lo: np.ndarray | None = None,
                          layout: str = "reference") -> np.ndarray:
    """``(3, n, n)`` normalised point-count matrices of YoZ, XoZ, XoY (frame order, unsorted)."""
    n = _check_bins(bins)
    _check_layout(layout)
    if L is None or lo is None:
        L, lo = projection_support(local)
    idx = _bin_indices(local, L, lo, n)
    out = np.empty((3, n, n))
    for k, plane in enumerate(PLANES.values()):      # three planes, not points
        row, col = _row_col(plane, layout)
        counts = np.bincount(idx[:, row] * n + idx[:, col], minlength=n * n)
        out[k] = (counts / counts.sum()).reshape(n, n)
    return out


def view_entropy(views: np.ndarray) -> np.ndarray:
    """Shannon entropy (bits) of each ``(n, n)`` distribution of ``(..., n, n)``, 0·log 0 = 0."""
    p = np.asarray(views, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
    return terms.sum((-2, -1))


def view_variance(views: np.ndarray, kind: str = "reference") -> np.ndarray:
    """Variance of each ``(n, n)`` distribution of ``(..., n, n)`` (see the module docstring).

    ``kind="reference"``: over the flattened bins (row-major, so the row axis varies slowest),
    ``Σ_k p_k (k + 1 − mean(p))²`` with ``mean(p)`` the average of the ``n²`` values, as the
    reference implementation computes it. ``kind="spatial"``: ``Σ p((r − μ_r)² + (c − μ_c)²)``,
    coordinates in units of the support.
    """
    if kind not in VARIANCES:
        raise ConfigError("variance", f"must be one of {', '.join(VARIANCES)}, got {kind!r}")
    p = np.asarray(views, dtype=np.float64)
    if kind == "reference":
        flat = p.reshape(*p.shape[:-2], -1)
        index = np.arange(1, flat.shape[-1] + 1, dtype=np.float64)
        return (flat * (index - flat.mean(-1, keepdims=True)) ** 2).sum(-1)
    n = p.shape[-1]
    coord = (np.arange(n) + 0.5) / n
    pr, pc = p.sum(-1), p.sum(-2)                 # marginals over rows and columns
    var = np.zeros(p.shape[:-2])
    for m in (pr, pc):
        mu = (m * coord).sum(-1, keepdims=True)
        var = var + (m * (coord - mu) ** 2).sum(-1)
    return var


def view_order(views: np.ndarray, order: str = "reference") -> np.ndarray:
    """Indices of the 3 views, most informative first (see the module docstring for the rules)."""
    if order not in ORDERS:
        raise ConfigError("order", f"must be one of {', '.join(ORDERS)}, got {order!r}")
    ent = np.round(view_entropy(views), 12)      # rounding: equal entropies compare equal
    if order == "reference":
        first = int(np.argmax(ent))              # the first maximum, as the reference
        rest = [k for k in range(3) if k != first]
        v1, v2 = view_variance(np.asarray(views)[rest], "reference")
        if v1 > v2 and not np.isclose(v1, v2, rtol=1e-12, atol=0.0):   # increasing; a tie keeps frame order
            rest = rest[::-1]
        return np.array([first, *rest])
    var = np.round(view_variance(views, "spatial"), 12)
    if order == "entropy":
        return np.lexsort((np.arange(3), -var, -ent))
    first = int(np.lexsort((np.arange(3), -var, -ent))[0])
    rest = [k for k in range(3) if k != first]
    rest.sort(key=lambda k: (-var[k], -ent[k], k))
    return np.array([first, *rest])


def _check_order(order: str) -> str:
    if order not in ORDERS:
        raise ConfigError("order", f"must be one of {', '.join(ORDERS)}, got {order!r}")
    return order


def _prepare(points, bins):
    n = _check_bins(bins)
    p = check_points(points)
    origin, R = local_reference_frame(p)
    local = to_frame(p, origin, R)
    L, lo = projection_support(local)
    return n, origin, R, local, L, lo


def good_descriptor(points, bins: int = 15, order: str = "reference", layout: str = "reference") -> np.ndarray:
    """GOOD descriptor of an ``(N, 3)`` cloud: ``(3 · bins²,)`` float64, each third sums to 1.

    ``bins=15`` is GOOD's default (the paper's best trade-off of accuracy and length, 675 values).
    ``order`` and ``layout`` default to the reference implementation's rule and orientation
    (``order="spatial", layout="transposed"`` is GraspZoo's earlier descriptor).
    Invariant to rotation, translation, uniform scale and point order (up to points on bin edges).
    """
    _check_order(order)
    _check_layout(layout)
    n, _, _, local, L, lo = _prepare(points, bins)
    views = distribution_matrices(local, n, L, lo, layout)
    return views[view_order(views, order)].reshape(-1)


def orthographic_views(points, bins: int = 150, kind: str = "depth", order: str = "reference",
                       return_info: bool = False, layout: str = "reference"):
    """Three orthographic views ``(3, bins, bins)``, most informative first (GOOD's order).

    ``kind="count"``: GOOD's normalised distribution matrices (each sums to 1).
    ``kind="depth"``: per pixel the nearest point along the projection axis (the viewer is on the
    ``+w`` side), as a nearness in ``(0, 1]``: ``1 − (w_max − w) / ((1 + 0.1) L)`` — 1 on the
    nearest surface of the cloud, smaller further back; the 10% margin keeps every occupied pixel
    above 0, and background (no point) is 0. ``bins=150`` follows OrthographicNet's view size
    class. ``return_info=True`` also returns the frame and pixel geometry for
    :func:`zoo.ortho.grasps.view_grasp_to_6dof`: ``{"origin", "R", "L", "lo", "bins", "order",
    "planes", "w_max", "layout", "image_axes"}`` (``order`` indexes ``PLANE_NAMES``;
    ``image_axes[k]`` = ``(column axis, row axis, projection axis)`` of the ``k``-th view, frame axis
    indices). ``order`` and ``layout``: as :func:`good_descriptor`.
    """
    if kind not in KINDS:
        raise ConfigError("kind", f"must be one of {', '.join(KINDS)}, got {kind!r}")
    _check_order(order)
    _check_layout(layout)
    n, origin, R, local, L, lo = _prepare(points, bins)
    counts = distribution_matrices(local, n, L, lo, layout)
    perm = view_order(counts, order)
    if kind == "count":
        views = counts
    else:
        idx = _bin_indices(local, L, lo, n)
        views = np.zeros((3, n * n))
        for k, plane in enumerate(PLANES.values()):
            row, col = _row_col(plane, layout)
            w = plane[2]
            near = 1.0 - (local[:, w].max() - local[:, w]) / ((1.0 + DEPTH_MARGIN) * L)
            np.maximum.at(views[k], idx[:, row] * n + idx[:, col], near)
        views = views.reshape(3, n, n)
    views = views[perm]
    if not return_info:
        return views
    planes = [PLANE_NAMES[k] for k in perm]
    axes = []
    for name in planes:
        row, col = _row_col(PLANES[name], layout)
        axes.append((col, row, PLANES[name][2]))
    info = {"origin": origin, "R": R, "L": L, "lo": lo, "bins": n, "order": perm, "planes": planes,
            "w_max": local.max(0), "layout": layout, "image_axes": axes}
    return views, info
