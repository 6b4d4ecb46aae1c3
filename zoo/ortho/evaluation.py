"""K-NN evaluation over train/test partitions and the confusion-matrix picture (what ``zoo classify`` reports)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from zoo.charts import matrix
from zoo.errors import ConfigError, DataError
from zoo.ortho.knn import KNNClassifier, classification_metrics

__all__ = ["evaluate_knn", "draw_confusion"]


def evaluate_knn(features: np.ndarray, labels: np.ndarray, partitions, k: int, n_classes: int,
                 distance: str = "chi2", dist_cache: dict | None = None) -> dict:
    """K-NN over partitions: pooled metrics, per-partition instance accuracies, the confusion matrix."""
    y_true, y_pred, per = [], [], []
    for p, (tr, te) in enumerate(partitions):
        if len(te) == 0:
            continue
        knn = KNNClassifier(k=k, distance=distance)
        if k > len(tr):
            raise ConfigError("model.k", f"K={k} is larger than the training set ({len(tr)} items in partition {p})")
        knn.fit(features[tr], labels[tr])
        ck = (tr.tobytes(), te.tobytes())
        if dist_cache is not None and ck in dist_cache:
            D = dist_cache[ck]
        else:
            D = knn.distances(features[te])
            if dist_cache is not None:
                dist_cache[ck] = D
        pred = knn.predict(distances=D)
        y_true.append(labels[te])
        y_pred.append(pred)
        per.append(float((pred == labels[te]).mean()))
    if not y_true:
        raise DataError("no partition has test items")
    m = classification_metrics(np.concatenate(y_true), np.concatenate(y_pred), n_classes)
    m["partition_instance_accuracy"] = per
    m["n_test"] = int(sum(len(t) for t in y_true))
    return m


def draw_confusion(conf: np.ndarray, classes, path: str | Path, title: str = "") -> Path:
    """Confusion matrix (rows true, columns predicted) as a PNG (matplotlib, :func:`zoo.charts.matrix`):
    row-normalised shading, counts in cells."""
    conf = np.asarray(conf)
    return matrix(path, conf, [str(c) for c in classes], [str(c) for c in classes], title=title[:80])
