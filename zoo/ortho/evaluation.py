"""K-NN evaluation over train/test partitions and the confusion-matrix picture (what ``zoo classify`` reports)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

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
    """Confusion matrix (rows true, columns predicted) as a PNG: row-normalised shading, counts in cells."""
    import cv2

    conf = np.asarray(conf)
    c = len(conf)
    cell, left, top = 44, 90, 70
    img = np.full((top + c * cell + 20, left + c * cell + 20, 3), 255, np.uint8)
    rows = conf.sum(1, keepdims=True)
    frac = np.where(rows > 0, conf / np.maximum(rows, 1), 0.0)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title[:80], (5, 18), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "predicted ->", (left, 36), font, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    for i in range(c):
        name = str(classes[i])[:10]
        cv2.putText(img, name, (4, top + i * cell + cell // 2 + 4), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, name[:5], (left + i * cell + 3, top - 8), font, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
        for j in range(c):
            shade = int(255 * (1 - frac[i, j]))
            x0, y0 = left + j * cell, top + i * cell
            cv2.rectangle(img, (x0, y0), (x0 + cell, y0 + cell), (255, shade, shade), -1)
            cv2.rectangle(img, (x0, y0), (x0 + cell, y0 + cell), (180, 180, 180), 1)
            colour = (255, 255, 255) if frac[i, j] > 0.6 else (0, 0, 0)
            cv2.putText(img, str(int(conf[i, j])), (x0 + 8, y0 + cell // 2 + 5), font, 0.42, colour, 1, cv2.LINE_AA)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path
