"""χ² K-NN, metrics and `zoo classify` (zoo/ortho/knn.py, zoo/ortho/evaluation.py, zoo/cli/classify.py)."""
import json
from pathlib import Path

import numpy as np
import pytest

from zoo.errors import ConfigError, DataError
from zoo.ortho import KNNClassifier
from zoo.ortho.knn import chi2_distances, classification_metrics


def _chi2_loop(a, b):
    s = 0.0
    for x, y in zip(a, b):
        if x + y > 0:
            s += (x - y) ** 2 / (x + y)
    return round(0.5 * s, 12)                               # the documented rounding of equal distances


def _knn_loop(Xtr, ytr, Xte, k):
    """Brute-force K-NN with the documented tie rules."""
    out = []
    for x in Xte:
        d = [(_chi2_loop(x, t), i) for i, t in enumerate(Xtr)]
        d.sort()                                            # distance, then training order
        nn = d[:k]
        stats = {}
        for dist, i in nn:
            c = int(ytr[i])
            votes, summed, nearest = stats.get(c, (0, 0.0, np.inf))
            stats[c] = (votes + 1, summed + dist, min(nearest, dist))
        out.append(min(stats, key=lambda c: (-stats[c][0], stats[c][1], stats[c][2], c)))
    return np.array(out)


def test_chi2_matches_double_loop_including_zero_columns():
    rng = np.random.default_rng(0)
    A = rng.random((7, 12)) * (rng.random((7, 12)) > 0.5)
    B = rng.random((5, 12)) * (rng.random((5, 12)) > 0.5)
    A[:, 3] = B[:, 3] = 0.0                                 # a column zero everywhere: no term
    ref = np.array([[_chi2_loop(a, b) for b in B] for a in A])
    assert np.allclose(chi2_distances(A, B), ref)
    assert np.allclose(chi2_distances(A, B, chunk_elements=10), ref)   # tiny blocks give the same
    assert np.allclose(np.diag(chi2_distances(A, A)), 0.0)
    with pytest.raises(DataError, match="non-negative"):
        chi2_distances(-A, B)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_knn_matches_brute_force_with_ties(k):
    rng = np.random.default_rng(k)
    # few distinct feature values and labels: many equal distances and tied votes
    Xtr = rng.integers(0, 3, size=(25, 4)).astype(float)
    ytr = rng.integers(0, 4, size=25)
    Xte = rng.integers(0, 3, size=(30, 4)).astype(float)
    pred = KNNClassifier(k=k).fit(Xtr, ytr).predict(Xte)
    assert (pred == _knn_loop(Xtr, ytr, Xte, k)).all()


def test_tie_breaking_rules_on_constructed_distances():
    knn = KNNClassifier(k=2).fit(np.zeros((2, 1)), np.array([5, 7]))
    # one vote each: the smaller summed distance (class 7 at 1.0) wins
    assert knn.predict(distances=np.array([[2.0, 1.0]]))[0] == 7
    knn = KNNClassifier(k=4).fit(np.zeros((4, 1)), np.array([0, 1, 1, 0]))
    # two votes each, equal sums (1 + 4 = 2 + 3): the class holding the nearest neighbour (0) wins
    assert knn.predict(distances=np.array([[1.0, 2.0, 3.0, 4.0]]))[0] == 0
    # everything equal: the smallest label
    assert knn.predict(distances=np.array([[1.0, 1.0, 1.0, 1.0]]))[0] == 0
    knn = KNNClassifier(k=3).fit(np.zeros((4, 1)), np.array([2, 2, 1, 1]))
    # equal distance at the K-th place: the earlier training item is taken (votes 2:1 for class 2)
    assert knn.predict(distances=np.array([[1.0, 1.0, 1.0, 1.0]]))[0] == 2


def test_k_larger_than_training_set_and_bad_k_are_config_errors():
    with pytest.raises(ConfigError, match="model.k"):
        KNNClassifier(k=5).fit(np.ones((3, 2)), np.array([0, 1, 0]))
    with pytest.raises(ConfigError, match="model.k"):
        KNNClassifier(k=0)
    with pytest.raises(ConfigError, match="model.distance"):
        KNNClassifier(k=1, distance="l2")


def test_metrics_on_a_constructed_example():
    y = np.array([0, 0, 0, 0, 1, 1, 2])
    p = np.array([0, 0, 0, 1, 1, 0, 2])
    m = classification_metrics(y, p, 4)                     # class 3 absent from the test set
    assert m["instance_accuracy"] == pytest.approx(5 / 7)
    assert m["class_accuracy"] == pytest.approx((3 / 4 + 1 / 2 + 1) / 3)
    assert m["confusion"] == [[3, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]]


def test_evaluate_over_folds_matches_brute_force():
    from datamodules.objects import SyntheticObjectDataset, kfold_splits
    from zoo.ortho.evaluation import evaluate_knn
    from zoo.ortho.knn import object_features

    ds = SyntheticObjectDataset(n_per_class=3, n_points=200, seed=1, classes=["bottle", "fork", "plate"])
    items, _ = ds.load()
    X = object_features([it["points"] for it in items], "good", bins=6)
    y = ds.labels
    parts = kfold_splits(y, ds.instance_ids, folds=3, seed=0)
    m = evaluate_knn(X, y, parts, k=3, n_classes=3)
    correct = sum((_knn_loop(X[tr], y[tr], X[te], 3) == y[te]).sum() for tr, te in parts)
    assert m["n_test"] == len(y) and m["instance_accuracy"] == pytest.approx(correct / len(y))


def test_classify_end_to_end(run_zoo, tmp_path):
    res = run_zoo("classify", "data=synthetic_objects", "data.n_per_class=3", "objects.n_points=200", "model.bins=8",
                  "model.k=1", "eval.protocol=cv", "eval.folds=3", f"runs_root={tmp_path}", "progress=false")
    assert res.returncode == 0, res.stderr
    assert "instance_accuracy" in res.stdout
    run_dir = Path(res.stdout.strip().splitlines()[-1].split("run directory: ")[1])
    m = json.loads((run_dir / "metrics.json").read_text())
    conf = np.array(m["confusion"])
    assert conf.shape == (10, 10) and conf.sum() == m["items"] == 30 and m["partitions"] == 3
    assert m["metrics"]["instance_accuracy"] == pytest.approx(np.trace(conf) / conf.sum())
    assert m["feature_length"] == 3 * 8 * 8
    assert (run_dir / "confusion.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (run_dir / "classify_config.yaml").is_file()


def test_classify_named_partition_schemes(run_zoo, tmp_path):
    base = ("data=synthetic_objects", "data.n_per_class=5", "objects.n_points=200", "model.bins=8", "model.k=1",
            "progress=false", "plot=false")
    res = run_zoo("classify", *base, "eval.partitions=holdout3x80", f"run_dir={tmp_path / 'all'}")
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "all" / "metrics.json").read_text())
    assert m["protocol"] == "holdout3x80" and m["partitions"] == 3 and m["n_test"] == 3 * 10   # 1 of 5 per class
    res = run_zoo("classify", *base, "eval.partitions=holdout3x80", "eval.fold=2", f"run_dir={tmp_path / 'one'}")
    assert res.returncode == 0, res.stderr
    one = json.loads((tmp_path / "one" / "metrics.json").read_text())
    assert one["partition_instance_accuracy"] == m["partition_instance_accuracy"][2:]
    for bad, key in ((("eval.partitions=holdout3x80", "eval.fold=3"), "eval.fold"),
                     (("eval.partitions=holdout3",), "eval.partitions")):
        res = run_zoo("classify", *base, *bad, f"run_dir={tmp_path / 'bad'}")
        assert res.returncode == 2 and key in res.stderr, res.stderr


def test_classify_bad_keys_exit_2_naming_the_key(run_zoo, tmp_path):
    res = run_zoo("classify", "model.nope=1", f"runs_root={tmp_path}")
    assert res.returncode == 2 and "model.nope" in res.stderr
    res = run_zoo("classify", "data.n_per_class=2", "objects.n_points=100", "model.bins=4", "model.k=50",
                  f"runs_root={tmp_path}", "progress=false")
    assert res.returncode == 2 and "model.k" in res.stderr and "larger than the training set" in res.stderr
    assert not list(tmp_path.rglob("metrics.json"))


def test_shipped_classify_specs_load_and_compose(root):
    from zoo.cli.sweep import compose_for
    from zoo.sweep import load_spec

    for name, key, values in (("good_k", "model.k", [1, 3, 5, 7, 9, 11]), ("good_bins", "model.bins", list(range(30, 151, 10)))):
        for size in ("smoke", "full"):
            spec = load_spec(root / "sweeps" / f"{name}.yaml", size=size)
            assert spec.verb == "classify" and spec.sampler["type"] == "repeat"
            assert [c[key] for c in spec.sampler["configs"]] == values
            cfg, _ = compose_for(spec, spec.overrides() + [f"{key}={values[0]}", "seed=3"])
            assert cfg.model.feature == "good" and (cfg.eval.fold == 3) == (size == "full")
            if size == "full":   # fold `seed` of one 10-fold cross-validation, whatever the trial's seed
                assert cfg.eval.partitions == "cv10" and cfg.eval.split_seed == 0


def test_classify_sweep_and_report(tmp_path):
    import optuna
    import yaml

    from zoo.cli import main
    from zoo.sweep import default_storage, open_storage

    spec = {"verb": "classify", "base": ["data=synthetic_objects", "objects.n_per_class=3", "objects.n_points=150",
                                         "objects.classes=[bottle,fork,plate]", "eval.test_fraction=0.34"],
            "sampler": {"type": "repeat", "configs": [{"model.k": 1}, {"model.k": 3}], "seeds": [0, 1, 2]},
            "metric": "instance_accuracy", "direction": "maximize", "pruner": {"type": "none"}, "trials": 6,
            "sizes": {"smoke": ["model.bins=6"], "full": ["model.bins=15"]}}
    path = tmp_path / "tiny_k.yaml"
    path.write_text(yaml.safe_dump(spec))
    assert main(["sweep", str(path)]) == 0
    trials = optuna.load_study(study_name="tiny_k", storage=open_storage(default_storage(tmp_path, "tiny_k"))).get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE"] * 6
    for t in trials:
        m = json.loads((Path(t.user_attrs["run_dir"]) / "metrics.json").read_text())
        assert t.value == m["metrics"]["instance_accuracy"] and m["k"] == t.user_attrs["config"]["model.k"]
    assert main(["sweep", "report", str(path)]) == 0
    out = tmp_path / "reports" / "tiny_k"
    md = (out / "report.md").read_text()
    assert "## Statistical test" in md and "## Accuracy per value" in md and "Reproduce: `zoo classify " in md
    assert md.count("| 3 |") >= 1 and (out / "best_confusion.png").is_file() and (out / "accuracy_per_model_k.png").is_file()


def test_chi2_sparse_path_equals_the_definition_and_the_dense_path(monkeypatch):
    """Below SPARSE_DENSITY non-zeros (GOOD at many bins) the distances come from the sparse path:
    equal to the definition, and bit-for-bit to the dense path (both rounded to 1e-12)."""
    from zoo.ortho import knn

    rng = np.random.default_rng(4)
    A = rng.random((7, 300)) * (rng.random((7, 300)) < 0.05)
    B = rng.random((9, 300)) * (rng.random((9, 300)) < 0.05)
    A[3] = 0.0                                                      # an empty row
    assert np.count_nonzero(B) < knn.SPARSE_DENSITY * B.size
    sparse = knn.chi2_distances(A, B)
    num, den = (A[:, None] - B[None]) ** 2, A[:, None] + B[None]
    ref = 0.5 * np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0).sum(-1)
    assert np.allclose(sparse, ref, atol=1e-12)
    monkeypatch.setattr(knn, "SPARSE_DENSITY", 0.0)                # force the dense path
    assert np.array_equal(knn.chi2_distances(A, B), sparse)
