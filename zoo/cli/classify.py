"""``zoo classify [overrides]``: χ² K-NN object classification (GOOD / GG-CNN features), and its study extras.

Composes ``configs/classify.yaml`` (dataset group ``configs/objects/``; ``data=``/``data.`` are
aliases of ``objects=``/``objects.``), evaluates on a fixed split or by k-fold cross-validation
(:func:`zoo.ortho.evaluation.evaluate_knn`), prints a rich table and writes ``metrics.json`` and
``confusion.png`` (:func:`zoo.ortho.evaluation.draw_confusion`) into a run directory under
``checkpoints/classify/``. :func:`classify_run` is what ``zoo sweep`` runs for a spec with
``verb: classify`` (``TRIAL``); :func:`classify_report_extras` adds accuracy-per-value plots and
the best run's confusion matrix to such a study's report.
"""
from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np

from zoo.cli.common import Verb, compose_verb, metrics_table, quiet_libraries
from zoo.errors import ConfigError, DataError
from zoo.runs import (check_checkpoint, check_output_path, check_types, compose, instantiate, load_checkpoint, resolve_run,
                      write_run_config)
from zoo.sweep import TrialRunner, plot_points

__all__ = ["VERB", "TRIAL", "run", "compose_classify", "classify_run", "classify_report_extras"]

PROTOCOLS = ("split", "cv")
_CACHE: dict = {}            # in-process cache of loaded datasets and features (a study runs many trials)


def _alias(overrides: list[str]) -> list[str]:
    """``data=X`` -> ``objects=X``, ``data.k=v`` -> ``objects.k=v`` (also with ``+``/``++``/``~`` prefixes)."""
    out = []
    for o in overrides:
        m = re.match(r"^(\+\+|\+|~)?data([.=].*)?$", o)
        out.append(f"{m.group(1) or ''}objects{m.group(2) or ''}" if m else o)
    return out


def compose_classify(overrides: list[str]):
    """Compose the ``classify`` config with the ``data`` aliases applied; ``(cfg, choices)``."""
    return compose("classify", _alias(list(overrides)))


def _int(cfg_value, key: str, low: int) -> int:
    if isinstance(cfg_value, bool) or not isinstance(cfg_value, int) or cfg_value < low:
        raise ConfigError(key, f"must be an integer >= {low}, got {cfg_value!r}")
    return int(cfg_value)


def _validate(cfg) -> None:
    from zoo.ortho.knn import DISTANCES, FEATURES  # local: light entry point

    _int(cfg.model.k, "model.k", 1)
    _int(cfg.model.bins, "model.bins", 1)
    if cfg.model.feature not in FEATURES:
        raise ConfigError("model.feature", f"must be one of {', '.join(FEATURES)}, got {cfg.model.feature!r}")
    if cfg.model.distance not in DISTANCES:
        raise ConfigError("model.distance", f"must be one of {', '.join(DISTANCES)}, got {cfg.model.distance!r}")
    if cfg.eval.protocol not in PROTOCOLS:
        raise ConfigError("eval.protocol", f"must be one of {', '.join(PROTOCOLS)}, got {cfg.eval.protocol!r}")
    if cfg.eval.get("partitions") is not None:
        from datamodules.objects.splits import parse_partition_scheme  # local: light entry point

        n = parse_partition_scheme(cfg.eval.partitions)[1]
        if cfg.eval.fold is not None and not (isinstance(cfg.eval.fold, int) and 0 <= cfg.eval.fold < n):
            raise ConfigError("eval.fold", f"must be null or an integer in [0, {n}) for eval.partitions="
                                           f"{cfg.eval.partitions}, got {cfg.eval.fold!r}")
    elif cfg.eval.protocol == "cv":
        folds = _int(cfg.eval.folds, "eval.folds", 2)
        if cfg.eval.fold is not None and not (isinstance(cfg.eval.fold, int) and 0 <= cfg.eval.fold < folds):
            raise ConfigError("eval.fold", f"must be null or an integer in [0, {folds}), got {cfg.eval.fold!r}")
    if cfg.on_error not in ("skip", "raise"):
        raise ConfigError("on_error", f"must be skip or raise, got {cfg.on_error!r}")
    if cfg.ckpt and cfg.model.feature != "ggcnn":
        raise ConfigError("ckpt", "a planar checkpoint is only used with model.feature=ggcnn")
    if cfg.ckpt and not Path(cfg.ckpt).is_file():
        raise ConfigError("ckpt", f"checkpoint not found: {cfg.ckpt}")
    if cfg.ckpt:
        check_checkpoint(cfg.ckpt, "planar", "classify")    # before the objects are loaded


def _dataset(cfg, progress: bool):
    from omegaconf import OmegaConf

    key = json.dumps(OmegaConf.to_container(cfg.objects, resolve=True), sort_keys=True, default=str) + cfg.on_error
    if key not in _CACHE:
        ds = instantiate(cfg.objects, "objects")
        items, kept = ds.load(on_error=cfg.on_error, progress=progress)
        if len(items) < 2:
            raise DataError(f"{type(ds).__name__}: fewer than 2 readable items ({len(ds.skipped)} skipped)")
        _CACHE[key] = (ds, items, kept)
    return key, *_CACHE[key]


def _features(cfg, data_key: str, items: list[dict], progress: bool) -> np.ndarray:
    from zoo.ortho.knn import object_features  # local: light entry point

    key = (data_key, cfg.model.feature, int(cfg.model.bins), str(cfg.ckpt), int(cfg.seed) if cfg.model.feature == "ggcnn" and not cfg.ckpt else 0)
    if key not in _CACHE:
        model = None
        if cfg.model.feature == "ggcnn" and cfg.ckpt:
            model = load_checkpoint(cfg.ckpt, "planar", "classify")
        clouds = [it["points"] for it in items]
        if progress and cfg.model.feature == "good":
            from rich.progress import track

            clouds = list(track(clouds, description="GOOD descriptors", transient=True))
        _CACHE[key] = object_features(clouds, feature=cfg.model.feature, bins=int(cfg.model.bins), model=model,
                                      seed=int(cfg.seed))
    return _CACHE[key]


def _partitions(cfg, ds, kept: np.ndarray, labels: np.ndarray, groups: list[str]) -> list[tuple[np.ndarray, np.ndarray]]:
    from datamodules.objects import kfold_splits, partition_scheme, train_test_split  # local: light entry point

    seed = int(cfg.eval.split_seed)
    if cfg.eval.get("partitions") is not None:
        parts = partition_scheme(cfg.eval.partitions, labels, groups, seed=seed)
        return parts if cfg.eval.fold is None else [parts[int(cfg.eval.fold)]]
    if cfg.eval.protocol == "cv":
        parts = kfold_splits(labels, groups, folds=int(cfg.eval.folds), seed=seed)
        return parts if cfg.eval.fold is None else [parts[int(cfg.eval.fold)]]
    fixed = ds.fixed_split()
    if fixed is not None:
        pos = {int(i): k for k, i in enumerate(kept)}              # dataset index -> loaded item
        tr = np.array([pos[i] for i in fixed[0] if int(i) in pos], dtype=np.int64)
        te = np.array([pos[i] for i in fixed[1] if int(i) in pos], dtype=np.int64)
        if len(tr) and len(te):
            return [(tr, te)]
    return [train_test_split(labels, groups, test_fraction=float(cfg.eval.test_fraction), seed=seed)]


def classify_run(cfg, choices: dict | None = None, progress: bool = False) -> dict:
    """Evaluate one composed ``classify`` config; writes the run directory, returns the summary."""
    _validate(cfg)
    key = "run_dir" if cfg.get("run_dir") else "runs_root"
    run_dir = check_output_path(resolve_run(cfg, choices or {}, "classify"), key, directory=True)
    data_key, ds, items, kept = _dataset(cfg, progress)
    labels = np.array([it["label"] for it in items], dtype=np.int64)
    groups = [it["instance_id"] for it in items]
    parts = _partitions(cfg, ds, kept, labels, groups)
    smallest = min(len(tr) for tr, _ in parts)
    if int(cfg.model.k) > smallest:                   # refused before any feature is computed
        raise ConfigError("model.k", f"K={cfg.model.k} is larger than the training set ({smallest} items)")
    feats = _features(cfg, data_key, items, progress)
    dist_cache = _CACHE.setdefault(("dist", data_key, cfg.model.feature, int(cfg.model.bins), str(cfg.ckpt), int(cfg.seed)), {})
    from zoo.ortho.evaluation import draw_confusion, evaluate_knn  # local: light entry point

    m = evaluate_knn(feats, labels, parts, int(cfg.model.k), len(ds.classes), cfg.model.distance, dist_cache)
    write_run_config(cfg, "classify")
    per = m["partition_instance_accuracy"]
    summary = {
        "run_dir": str(run_dir),
        "dataset": type(ds).__name__,
        "classes": list(ds.classes),
        "items": len(items),
        "skipped": [{"path": p, "error": e} for p, e in ds.skipped],
        "protocol": cfg.eval.get("partitions") or cfg.eval.protocol,
        "partitions": len(per),
        "feature": cfg.model.feature, "k": int(cfg.model.k), "bins": int(cfg.model.bins),
        "feature_length": int(feats.shape[1]),
        "metrics": {"instance_accuracy": m["instance_accuracy"], "class_accuracy": m["class_accuracy"],
                    "partition_accuracy_mean": float(np.mean(per)),
                    "partition_accuracy_std": float(np.std(per, ddof=1)) if len(per) > 1 else 0.0},
        "partition_instance_accuracy": per,
        "n_test": m["n_test"],
        "confusion": m["confusion"],
    }
    (run_dir / "metrics.json").write_text(json.dumps(summary, indent=2))
    if cfg.plot:
        draw_confusion(np.asarray(m["confusion"]), ds.classes, run_dir / "confusion.png",
                       f"{cfg.model.feature} k={cfg.model.k} bins={cfg.model.bins}: acc {m['instance_accuracy']:.3f}")
    return summary


def run(argv: list[str]) -> int:
    """``zoo classify [--cfg job] [overrides]``; exit status 0, or 2 on a config/data error (zoo.cli.run_verb)."""
    cfg, choices, _ = compose_verb(_alias(list(argv)), "classify")
    if cfg is None:
        return 0
    check_types(cfg)
    quiet_libraries()
    from omegaconf import MissingMandatoryValue

    try:
        summary = classify_run(cfg, choices, progress=bool(cfg.progress))
    except MissingMandatoryValue as exc:
        key = re.search(r"full_key: (\S+)", str(exc))
        raise ConfigError(key.group(1) if key else "objects", "is required (e.g. objects.root=PATH)") from None
    m = summary["metrics"]
    title = (f"{summary['dataset']} · {summary['feature']} (length {summary['feature_length']}) · k={summary['k']} · "
             f"{summary['protocol']} ({summary['partitions']} partition(s), {summary['n_test']} test items)")
    metrics_table(title, m)
    if summary["skipped"]:
        print(f"skipped {len(summary['skipped'])} bad file(s); see metrics.json")
    print(f"run directory: {summary['run_dir']}")
    return 0


def classify_report_extras(study, out_dir: Path, spec) -> None:
    """Add to a ``verb: classify`` study's report: accuracy per value (table + plot), best run's confusion matrix."""
    from optuna.trial import TrialState

    out_dir = Path(out_dir)
    md_path = out_dir / "report.md"
    md = md_path.read_text()
    done = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    lines = ["## Accuracy per value", ""]
    if not done:
        md_path.write_text(md.rstrip("\n") + "\n\n" + "\n".join(lines + ["No trial completed.", ""]))
        return
    groups: dict[str, list] = {}
    for t in done:
        cfg = {k: v for k, v in (t.user_attrs.get("config") or t.params).items() if k != "seed"}
        groups.setdefault(json.dumps(cfg, sort_keys=True, default=str), []).append(t)
    keys = sorted({k for g in groups for k in json.loads(g)})
    numeric = len(keys) == 1 and all(isinstance(json.loads(g).get(keys[0]), (int, float)) for g in groups)
    order = sorted(groups, key=lambda g: json.loads(g).get(keys[0]) if numeric else g)
    other = "class_accuracy" if spec.metric != "class_accuracy" else "instance_accuracy"
    lines += [f"| {' '.join(keys) or 'config'} | n | mean {spec.metric} | std | min | max | mean {other} |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    xs, ys, mx, means = [], [], [], []
    for pos, g in enumerate(order):
        vals = np.array([t.value for t in groups[g]])
        oth = [t.user_attrs.get("val", {}).get(other) for t in groups[g]]
        oth = [v for v in oth if v is not None]
        cfg = json.loads(g)
        x = cfg[keys[0]] if numeric else pos
        label = " ".join(f"{cfg[k]}" for k in keys)
        std = float(vals.std(ddof=1)) if len(vals) > 1 else 0.0
        lines.append(f"| {label} | {len(vals)} | {vals.mean():.4f} | {std:.4f} | {vals.min():.4f} | {vals.max():.4f} | "
                     f"{(np.mean(oth) if oth else math.nan):.4f} |")
        xs += [x] * len(vals)
        ys += vals.tolist()
        mx.append(x)
        means.append(float(vals.mean()))
    name = f"accuracy_per_{'_'.join(keys) or 'config'}".replace(".", "_") + ".png"
    plot_points(out_dir / name, f"{study.study_name}: {spec.metric} per value (dots: repeats; line: mean)",
                " ".join(keys) or "config", spec.metric, xs, ys,
                labels=None if numeric else [" ".join(str(json.loads(g)[k]) for k in keys) for g in order], means=(mx, means))
    lines += ["", f"![{name}]({name})", ""]
    best = study.best_trial
    src = Path(best.user_attrs.get("run_dir", "")) / "confusion.png"
    if src.is_file():
        shutil.copyfile(src, out_dir / "best_confusion.png")
        lines += [f"Best run (trial {best.number}, {spec.metric} = {best.value:.4f}) confusion matrix:", "",
                  "![best_confusion.png](best_confusion.png)", ""]
    md_path.write_text(md.rstrip("\n") + "\n\n" + "\n".join(lines))


def _trial(cfg, choices: dict, trial, metric: str) -> tuple[float, dict]:
    """One sweep trial: a ``classify`` evaluation (no intermediate values, so never pruned)."""
    summary = classify_run(cfg, choices)
    if metric not in summary["metrics"]:
        raise ConfigError("spec.metric", f"{metric!r} is not a classify metric; expected one of {', '.join(sorted(summary['metrics']))}")
    return float(summary["metrics"][metric]), summary["metrics"]


TRIAL = TrialRunner(compose=compose_classify, run=_trial, overrides=("progress=false",), report_extras=classify_report_extras,
                    config_file="classify_config.yaml")

VERB = Verb(
    name="classify",
    help="K-NN object classification (GOOD / GG-CNN features) on an object dataset",
    run=run,
    config="classify",
    examples=("zoo classify data=synthetic_objects model.k=3 eval.protocol=cv eval.folds=5",
              "zoo classify model.feature=ggcnn ckpt=checkpoints/ggcnn/RUN/checkpoints/last.ckpt"),
    trial=TRIAL,
)
