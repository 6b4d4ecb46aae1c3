"""The K and bins studies of the orthographic thread at the thesis's size, in one process.

    python studies/good_knn/run.py [--ckpt PLANAR_CKPT] [--features good,ggcnn] [--out studies/good_knn]

Data: the synthetic restaurant-category objects (``datamodules.objects.SyntheticObjectDataset``),
40 instances per class x 10 classes, 3 partial views per instance (1200 clouds of at most 2048
points), the ``full`` size of ``sweeps/good_k.yaml`` / ``sweeps/good_bins.yaml``. Protocol: the
10 folds of a 10-fold cross-validation grouped by instance and stratified by class
(``kfold_splits(seed=0)``), as the thesis did on its small (restaurant) set. Studies:

- K in {1, 3, 5, 7, 9, 11} at 150 bins;
- bins in {30, 40, ..., 150} at K = 3;

each for GOOD (``zoo.ortho.good_descriptor``, the reference view order) and for GG-CNN-encoder
features of the most informative depth view (``zoo.ortho.knn.ggcnn_features``; ``--ckpt`` a
planar checkpoint, else random weights seeded 0), chi-squared K-NN. The per-fold instance
accuracies of the configurations are compared with one-way ANOVA or Kruskal-Wallis
(``zoo.stats.compare_groups``: ANOVA when every group passes Shapiro-Wilk). Writes
``trials.csv`` (one row per feature, study, value and fold) and ``results.json`` (the tests).
This computes the distance matrix of every feature set once and reuses it across K and folds,
which gives the same predictions as one ``zoo classify`` run per configuration and fold.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

KS = [1, 3, 5, 7, 9, 11]
BINS = list(range(30, 151, 10))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", default=None, help="planar checkpoint for the GG-CNN features (default: random weights)")
    ap.add_argument("--features", default="good,ggcnn")
    ap.add_argument("--out", default=str(ROOT / "studies" / "good_knn"))
    ap.add_argument("--n-per-class", type=int, default=40)
    ap.add_argument("--studies", default="k,bins", help="which of k, bins")
    args = ap.parse_args(argv)

    from datamodules.objects import SyntheticObjectDataset, kfold_splits
    from zoo.ortho.knn import KNNClassifier, chi2_distances, classification_metrics, object_features
    from zoo.stats import compare_groups

    ds = SyntheticObjectDataset(n_per_class=args.n_per_class, n_points=2048, seed=0, partial=True, views_per_instance=3)
    items, _ = ds.load()
    clouds = [it["points"].astype(np.float64) for it in items]
    y = np.array([it["label"] for it in items])
    groups = [it["instance_id"] for it in items]
    folds = kfold_splits(y, groups, folds=10, seed=0)
    model = None
    if args.ckpt:
        import zoo

        model = zoo.load(args.ckpt)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, results = [], {}
    redo = {(f, st) for f in args.features.split(",") for st in args.studies.split(",")}
    if (out / "trials.csv").is_file() and (out / "results.json").is_file():   # add to an earlier run's tables
        with open(out / "trials.csv", newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if (r["feature"], r["study"]) not in redo]
        results = {k: v for k, v in json.loads((out / "results.json").read_text()).items()
                   if tuple(k.split("/")) not in redo}
    for feature in args.features.split(","):
        cache: dict[int, np.ndarray] = {}

        def dist(bins):
            if bins not in cache:
                t = time.perf_counter()
                F = object_features(clouds, feature=feature, bins=bins, model=model, seed=0)
                cache[bins] = chi2_distances(F, F)
                print(f"{feature} bins={bins}: {F.shape[1]} values, {time.perf_counter() - t:.0f} s", flush=True)
            return cache[bins]

        for study, values in (("k", KS), ("bins", BINS)):
            if study not in args.studies.split(","):
                continue
            acc: dict[str, list[float]] = {}
            for value in values:
                k, bins = (value, 150) if study == "k" else (3, value)
                D = dist(bins)
                for f, (tr, te) in enumerate(folds):
                    pred = KNNClassifier(k=k).fit(np.zeros((len(tr), 1)), y[tr]).predict(distances=D[np.ix_(te, tr)])
                    m = classification_metrics(y[te], pred, len(ds.classes))
                    acc.setdefault(str(value), []).append(m["instance_accuracy"])
                    rows.append({"feature": feature, "study": study, "k": k, "bins": bins, "fold": f,
                                 "instance_accuracy": round(m["instance_accuracy"], 6),
                                 "class_accuracy": round(m["class_accuracy"], 6)})
            res = compare_groups(acc)
            res["std"] = {g: float(np.std(v, ddof=1)) for g, v in acc.items()}
            results[f"{feature}/{study}"] = res
            print(feature, study, res["test"], f"p={res['p']:.3g}",
                  {g: round(v, 4) for g, v in res["mean"].items()}, flush=True)
            with open(out / "trials.csv", "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[0]))
                w.writeheader()
                w.writerows(rows)
            (out / "results.json").write_text(json.dumps(results, indent=2))
        cache.clear()
    print(f"wrote {out / 'trials.csv'} and {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
