"""Object features and the χ² K-nearest-neighbour classifier of the GOOD / OrthographicNet studies.

Features (:func:`object_features`):

- ``good`` — the GOOD descriptor (Kasaei et al. 2016), :func:`zoo.ortho.good.good_descriptor`;
- ``ggcnn`` — the encoder output of a GG-CNN (Morrison et al. 2018; :class:`zoo.planar.GGCNN`,
  ``net.features``) applied to the most informative orthographic depth view, rendered as a depth
  image (:func:`zoo.ortho.grasps.view_depth_image`) and resized to the network's 300 × 300 input —
  the "orthographic depth views into GG-CNN" study. The encoder ends in a ReLU, so the features
  are non-negative as χ² needs; each vector is then L1-normalised (``normalise=True``, default) so
  that χ² compares distributions, as it does for GOOD. Weights are random (seeded) unless a trained
  planar checkpoint is given (``zoo.load``).

Classifier (:class:`KNNClassifier`): χ² distance ``d(a, b) = ½ Σ_i (a_i − b_i)² / (a_i + b_i)``
with a term of 0 where ``a_i + b_i = 0`` (GOOD, Eq. 5); the K nearest training items vote. Ties
are broken deterministically, in this order:

1. the neighbours themselves: equal distances at the K-th place keep the training order (stable sort);
2. the vote: the class with most neighbours wins; among tied classes the one with the smallest
   summed distance of its neighbours; then the one holding the nearest neighbour; then the
   smallest label.

Metrics (:func:`classification_metrics`): instance accuracy (fraction of test items right),
average class accuracy (mean over the classes present in the test set of their recall) and the
confusion matrix (rows = true class, columns = predicted).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from zoo.errors import ConfigError, DataError
from zoo.ortho.good import good_descriptor
from zoo.ortho.grasps import view_depth_image

__all__ = ["FEATURES", "chi2_distances", "KNNClassifier", "classification_metrics", "object_features", "ggcnn_features"]

FEATURES = ("good", "ggcnn")
DISTANCES = ("chi2",)
CHUNK_ELEMENTS = 2 ** 22       # values per block of the distance computation (~32 MB in float64)
SPARSE_DENSITY = 0.2           # below this share of non-zero values in B, the sparse path of chi2_distances


def chi2_distances(A, B, chunk_elements: int = CHUNK_ELEMENTS) -> np.ndarray:
    """``(m, n)`` χ² distances between the rows of ``A (m, d)`` and ``B (n, d)`` (non-negative features).

    Uses ``(a − b)² / (a + b) = a + b − 4ab / (a + b)``, so that
    ``d(a, b) = ½ (Σa + Σb) − 2 Σ_{a_i > 0} a_i b_i / (a_i + b_i)``: the last sum runs only over the
    non-zero entries of ``a`` (GOOD descriptors are sparse: at most N of the n² bins of a view are
    occupied), which is vectorised over blocks of ``B`` of at most ``chunk_elements`` values; when
    fewer than ``SPARSE_DENSITY`` of ``B``'s values are non-zero (GOOD at many bins), ``B`` is held as
    a sparse matrix and only entries non-zero in both rows are visited.
    Results are rounded to 1e-12 (and clipped at 0) so that distances equal in exact arithmetic
    compare equal whatever the summation order — the tie rules of :class:`KNNClassifier` rely on it.
    """
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if A.ndim != 2 or B.ndim != 2 or A.shape[1] != B.shape[1]:
        raise DataError(f"chi2 distance needs (m, d) and (n, d) feature matrices, got {A.shape} and {B.shape}")
    if (A < 0).any() or (B < 0).any():
        raise DataError("chi2 distance needs non-negative features (GOOD is a distribution; CNN features are post-ReLU)")
    n = len(B)
    out = 0.5 * (A.sum(1)[:, None] + B.sum(1)[None, :])
    if n and B.size and np.count_nonzero(B) < SPARSE_DENSITY * B.size:
        return _chi2_sparse(A, B, out)
    for i, a in enumerate(A):                     # one row of A at a time: its support differs per row
        support = np.flatnonzero(a)
        if support.size == 0 or n == 0:
            continue
        a_s = a[support]
        step = max(1, int(chunk_elements) // support.size)
        for j in range(0, n, step):
            b_s = B[j:j + step][:, support]
            out[i, j:j + step] -= 2.0 * (a_s * b_s / (a_s + b_s)).sum(1)
    return np.maximum(np.round(out, 12), 0.0)


def _chi2_sparse(A: np.ndarray, B: np.ndarray, out: np.ndarray, rows_per_block: int = 4) -> np.ndarray:
    """:func:`chi2_distances` for a sparse ``B``: only the entries non-zero in both rows enter the sum.

    ``B`` is held column-wise; for a block of rows of ``A`` the columns of their supports are taken
    from it in one slice and every ``a_i b_i / (a_i + b_i)`` is summed into its ``(row, j)`` cell."""
    from scipy.sparse import csc_matrix, csr_matrix

    Bc = csc_matrix(B)
    Ar = csr_matrix(A)
    n = len(B)
    for r0 in range(0, len(A), rows_per_block):
        blk = Ar[r0:r0 + rows_per_block]
        if blk.nnz == 0:
            continue
        sub = Bc[:, blk.indices]                                   # one column per non-zero of the block
        per_col = np.diff(sub.indptr)
        owner = np.repeat(np.arange(blk.shape[0]), np.diff(blk.indptr))   # block row of each non-zero
        a_s = np.repeat(blk.data, per_col)
        b_s = sub.data
        cell = np.repeat(owner, per_col) * n + sub.indices
        out[r0:r0 + blk.shape[0]] -= 2.0 * np.bincount(cell, weights=a_s * b_s / (a_s + b_s),
                                                       minlength=blk.shape[0] * n).reshape(blk.shape[0], n)
    return np.maximum(np.round(out, 12), 0.0)


class KNNClassifier:
    """K-nearest-neighbour classifier with the χ² distance (GOOD's object recognition set-up).

    Args:
        k: neighbours that vote (3 is a usual choice in the GOOD experiments; the ``good_k`` study
            sweeps 1..11).
        distance: ``"chi2"`` (the only one; named so that configs say which).
        chunk_elements: block size of the distance computation (memory bound).
    """

    def __init__(self, k: int = 3, distance: str = "chi2", chunk_elements: int = CHUNK_ELEMENTS):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or int(k) < 1:
            raise ConfigError("model.k", f"must be an integer >= 1, got {k!r}")
        if distance not in DISTANCES:
            raise ConfigError("model.distance", f"must be one of {', '.join(DISTANCES)}, got {distance!r}")
        self.k = int(k)
        self.distance = distance
        self.chunk_elements = int(chunk_elements)
        self.X = self.y = None

    def fit(self, X, y) -> "KNNClassifier":
        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y)
        if X.ndim != 2 or len(X) != len(y):
            raise DataError(f"fit needs X (n, d) and y (n,), got {X.shape} and {y.shape}")
        if self.k > len(X):
            raise ConfigError("model.k", f"K={self.k} is larger than the training set ({len(X)} items)")
        self.X, self.y = X, y.astype(np.int64)
        return self

    def distances(self, X) -> np.ndarray:
        """``(m, n_train)`` χ² distances of ``X`` to the training items."""
        if self.X is None:
            raise RuntimeError("KNNClassifier.fit must be called first")
        return chi2_distances(X, self.X, self.chunk_elements)

    def kneighbors(self, X=None, distances: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(distances (m, k), indices (m, k))`` of the K nearest training items, nearest first."""
        D = self.distances(X) if distances is None else np.asarray(distances, dtype=np.float64)
        idx = np.argsort(D, axis=1, kind="stable")[:, : self.k]
        return np.take_along_axis(D, idx, 1), idx

    def predict(self, X=None, distances: np.ndarray | None = None) -> np.ndarray:
        """Labels of ``X`` (or of a precomputed ``(m, n_train)`` distance matrix), ties as documented."""
        d, idx = self.kneighbors(X, distances)
        labels = self.y[idx]                                  # (m, k)
        classes = np.unique(self.y)
        onehot = labels[:, :, None] == classes[None, None, :]  # (m, k, C)
        votes = onehot.sum(1)
        summed = np.where(onehot, d[:, :, None], 0.0).sum(1)
        nearest = np.where(onehot, d[:, :, None], np.inf).min(1)
        # lexicographic: most votes, then smallest summed distance, nearest neighbour, smallest label
        rows = np.arange(len(d))
        best = np.zeros(len(d), dtype=np.int64)
        for c in range(1, len(classes)):                      # loop over classes, not items
            bv, bs, bn = votes[rows, best], summed[rows, best], nearest[rows, best]
            better = (votes[:, c] > bv) | ((votes[:, c] == bv) & (
                (summed[:, c] < bs) | ((summed[:, c] == bs) & (nearest[:, c] < bn))))
            best = np.where(better, c, best)
        return classes[best]


def classification_metrics(y_true, y_pred, n_classes: int) -> dict:
    """``{"instance_accuracy", "class_accuracy", "confusion" (C, C) list}`` (rows true, columns predicted)."""
    y_true = np.asarray(y_true, dtype=np.int64)
    y_pred = np.asarray(y_pred, dtype=np.int64)
    conf = np.bincount(y_true * n_classes + y_pred, minlength=n_classes * n_classes).reshape(n_classes, n_classes)
    support = conf.sum(1)
    present = support > 0
    recall = np.diag(conf)[present] / support[present]
    return {"instance_accuracy": float((y_true == y_pred).mean()) if len(y_true) else float("nan"),
            "class_accuracy": float(recall.mean()) if present.any() else float("nan"),
            "confusion": conf.tolist()}


# -- features ---------------------------------------------------------------------------------------
def ggcnn_features(clouds, model=None, bins: int = 150, normalise: bool = True, batch_size: int = 16,
                   seed: int = 0) -> np.ndarray:
    """GG-CNN encoder features of the most informative depth view of each cloud: ``(n, 8·25·25)``.

    ``model``: a planar LightningModule with a GG-CNN-style ``net.features`` (``zoo.planar.GGCNN``
    by default, randomly initialised with ``seed``). Views are rendered at ``bins`` pixels and
    resized (bilinear) to the model's ``input_size``.
    """
    # local: light entry point (zoo classify with GOOD features loads no Lightning)
    from zoo.planar.preprocess import normalise_image

    if model is None:
        from zoo.planar import GGCNN  # local: light entry point (zoo classify with GOOD features loads no Lightning)

        torch.manual_seed(int(seed))
        model = GGCNN()
    model.eval()
    if not hasattr(model.net, "features"):
        raise ConfigError("ckpt", f"model {type(model).__name__} has no encoder (net.features); use a GG-CNN checkpoint")
    size = tuple(getattr(model, "input_size", (300, 300)))
    out = []
    with torch.no_grad():
        for i in range(0, len(clouds), batch_size):
            imgs = [view_depth_image(c, bins=bins)[0] for c in clouds[i:i + batch_size]]
            x = torch.from_numpy(np.stack(imgs)[:, None].astype(np.float32))
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
            f = model.net.features(normalise_image(x, "depth")).flatten(1).clamp_min(0).double().numpy()
            out.append(f)
    feats = np.concatenate(out, 0)
    if normalise:
        s = feats.sum(1, keepdims=True)
        feats = np.where(s > 0, feats / np.where(s > 0, s, 1.0), 0.0)
    return feats


def object_features(clouds, feature: str = "good", bins: int = 15, model=None, seed: int = 0) -> np.ndarray:
    """``(n, d)`` features of a list of ``(N, 3)`` clouds (see the module docstring)."""
    if feature not in FEATURES:
        raise ConfigError("model.feature", f"must be one of {', '.join(FEATURES)}, got {feature!r}")
    if feature == "good":
        return np.stack([good_descriptor(c, bins=bins) for c in clouds])
    return ggcnn_features(clouds, model=model, bins=bins, seed=seed)
