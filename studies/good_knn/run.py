"""The K and bins studies of the orthographic thread at the thesis's size, in one process.

    python studies/good_knn/run.py --set small --features good [--ckpt PLANAR_CKPT] [--studies k,bins]
    python studies/good_knn/run.py --set large --features ggcnn --ckpt PLANAR_CKPT

Sets (``datamodules.objects.SyntheticObjectDataset``, seed 0, partial views of at most 2048 points,
the 10 restaurant categories) and the thesis's partition scheme for each
(``datamodules.objects.partition_scheme``, also ``zoo classify eval.partitions=...``):

- ``small`` (the restaurant set's role): 40 instances per class x 3 views = 1200 clouds, ``cv10``:
  the 10 folds of a 10-fold cross-validation grouped by instance and stratified by class;
- ``large`` (ModelNet10's role): 150 instances per class x 1 view = 1500 clouds, ``holdout3x80``:
  3 random 80/20 partitions by instance (seeds 0, 1, 2).

``--partitions`` overrides a set's scheme. Studies:

- K in {1, 3, 5, 7, 9, 11} at 150 bins;
- bins in {30, 40, ..., 150} at K = 3;

each for GOOD (``zoo.ortho.good_descriptor``, the reference view order) and for GG-CNN-encoder
features of the most informative depth view (``zoo.ortho.knn.ggcnn_features``; ``--ckpt`` a
planar checkpoint, else random weights seeded 0; "bins" is then the view's side in pixels before
it is resized to 300), chi-squared K-NN. The per-partition instance accuracies of the
configurations are compared with one-way ANOVA or Kruskal-Wallis (``zoo.stats.compare_groups``:
ANOVA when every group passes Shapiro-Wilk). Writes ``trials.csv`` (one row per set, feature,
study, value and partition) and ``results.json`` (the tests, keyed ``SET/FEATURE/STUDY``); a run
replaces its own rows and keeps the others'. This computes the distance matrix of every feature
set once and reuses it across K and partitions, which gives the same predictions as one
``zoo classify ... eval.partitions=SCHEME eval.fold=F`` run per configuration and partition.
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


SETS = {"small": {"n_per_class": 40, "views_per_instance": 3, "partitions": "cv10"},
        "large": {"n_per_class": 150, "views_per_instance": 1, "partitions": "holdout3x80"}}
FIELDS = ["set", "partitions", "feature", "study", "k", "bins", "partition", "instance_accuracy", "class_accuracy"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", default=None, help="planar checkpoint for the GG-CNN features (default: random weights)")
    ap.add_argument("--set", default="small", choices=sorted(SETS))
    ap.add_argument("--partitions", default=None, help="cvN | holdoutRxP (default: the set's scheme)")
    ap.add_argument("--features", default="good,ggcnn")
    ap.add_argument("--out", default=str(ROOT / "studies" / "good_knn"))
    ap.add_argument("--studies", default="k,bins", help="which of k, bins")
    ap.add_argument("--cache", default=None, help="folder for the distance matrices (a stopped run resumes from them)")
    args = ap.parse_args(argv)

    from datamodules.objects import SyntheticObjectDataset, partition_scheme
    from zoo.ortho.knn import KNNClassifier, chi2_distances, classification_metrics, object_features
    from zoo.stats import compare_groups

    spec = SETS[args.set]
    scheme = args.partitions or spec["partitions"]
    ds = SyntheticObjectDataset(n_per_class=spec["n_per_class"], n_points=2048, seed=0, partial=True,
                                views_per_instance=spec["views_per_instance"])
    items, _ = ds.load()
    clouds = [it["points"].astype(np.float64) for it in items]
    y = np.array([it["label"] for it in items])
    groups = [it["instance_id"] for it in items]
    parts = partition_scheme(scheme, y, groups, seed=0)
    print(f"set {args.set}: {len(items)} clouds, {scheme}: {len(parts)} partitions of "
          f"{sorted({len(te) for _, te in parts})} test items", flush=True)
    needed = np.unique(np.concatenate([te for _, te in parts]))   # rows of the distance matrix ever used
    model = None
    if args.ckpt:
        import zoo

        model = zoo.load(args.ckpt)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, results = [], {}
    redo = {(args.set, f, st) for f in args.features.split(",") for st in args.studies.split(",")}
    if (out / "trials.csv").is_file() and (out / "results.json").is_file():   # add to an earlier run's tables
        with open(out / "trials.csv", newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if (r.get("set"), r["feature"], r["study"]) not in redo]
        results = {k: v for k, v in json.loads((out / "results.json").read_text()).items()
                   if tuple(k.split("/")) not in redo}
    for feature in args.features.split(","):
        cache: dict[int, np.ndarray] = {}

        def dist(bins):
            saved = Path(args.cache) / f"{args.set}-{scheme}-{feature}-{bins}.npy" if args.cache else None
            if bins not in cache and saved is not None and saved.is_file():
                cache[bins] = np.load(saved)
            if bins not in cache:
                t = time.perf_counter()
                F = object_features(clouds, feature=feature, bins=bins, model=model, seed=0)
                D = np.full((len(F), len(F)), np.nan)
                D[needed] = chi2_distances(F[needed], F)
                cache[bins] = D
                if saved is not None:
                    saved.parent.mkdir(parents=True, exist_ok=True)
                    np.save(saved, D)
                print(f"{feature} bins={bins}: {F.shape[1]} values, {time.perf_counter() - t:.0f} s", flush=True)
            return cache[bins]

        for study, values in (("k", KS), ("bins", BINS)):
            if study not in args.studies.split(","):
                continue
            acc: dict[str, list[float]] = {}
            for value in values:
                k, bins = (value, 150) if study == "k" else (3, value)
                D = dist(bins)
                for f, (tr, te) in enumerate(parts):
                    pred = KNNClassifier(k=k).fit(np.zeros((len(tr), 1)), y[tr]).predict(distances=D[np.ix_(te, tr)])
                    m = classification_metrics(y[te], pred, len(ds.classes))
                    acc.setdefault(str(value), []).append(m["instance_accuracy"])
                    rows.append({"set": args.set, "partitions": scheme, "feature": feature, "study": study, "k": k,
                                 "bins": bins, "partition": f, "instance_accuracy": round(m["instance_accuracy"], 6),
                                 "class_accuracy": round(m["class_accuracy"], 6)})
            res = compare_groups(acc)
            res["std"] = {g: float(np.std(v, ddof=1)) for g, v in acc.items()}
            res.update(set=args.set, partitions=scheme, items=len(items), ckpt=args.ckpt if feature == "ggcnn" else None)
            results[f"{args.set}/{feature}/{study}"] = res
            print(args.set, feature, study, res["test"], f"p={res['p']:.3g}",
                  {g: round(v, 4) for g, v in res["mean"].items()}, flush=True)
            with open(out / "trials.csv", "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=FIELDS)
                w.writeheader()
                w.writerows(rows)
            (out / "results.json").write_text(json.dumps(results, indent=2))
        cache.clear()
    print(f"wrote {out / 'trials.csv'} and {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
