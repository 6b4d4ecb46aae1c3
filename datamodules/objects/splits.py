"""Object-dataset splits: grouped by instance (views of one object never land on both sides) and
stratified by class."""
from __future__ import annotations

import numpy as np

from zoo.errors import ConfigError

__all__ = ["kfold_splits", "train_test_split", "partition_scheme", "parse_partition_scheme", "PARTITION_SCHEMES"]

# the two schemes of the GOOD / OrthographicNet studies (any ``cvN`` / ``holdoutRxP`` is accepted)
PARTITION_SCHEMES = ("cv10", "holdout3x80")


def _class_instances(labels, groups):
    labels = np.asarray(labels)
    groups = np.asarray([str(g) for g in groups])
    per_class = {}
    for c in np.unique(labels):
        per_class[int(c)] = sorted(set(groups[labels == c].tolist()))
    return labels, groups, per_class


def kfold_splits(labels, groups, folds: int = 10, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``folds`` pairs ``(train, test)`` of indices: grouped by instance, stratified by class.

    Per class, the instances are shuffled (``default_rng([seed, class])``) and dealt to the folds in
    turn from a random starting fold, so every fold gets about ``1/folds`` of each class.
    """
    if isinstance(folds, bool) or not isinstance(folds, int) or folds < 2:
        raise ConfigError("eval.folds", f"must be an integer >= 2, got {folds!r}")
    labels, groups, per_class = _class_instances(labels, groups)
    n_inst = sum(len(v) for v in per_class.values())
    if folds > n_inst:
        raise ConfigError("eval.folds", f"{folds} folds need at least {folds} instances, found {n_inst}")
    fold_of = {}
    for c, inst in per_class.items():
        rng = np.random.default_rng([int(seed), c])
        start = int(rng.integers(folds))
        for k, g in enumerate(np.asarray(inst)[rng.permutation(len(inst))]):
            fold_of[g] = (start + k) % folds
    f = np.array([fold_of[g] for g in groups])
    return [(np.flatnonzero(f != k), np.flatnonzero(f == k)) for k in range(folds)]


def train_test_split(labels, groups, test_fraction: float = 0.3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """One ``(train, test)`` partition, grouped by instance and stratified by class.

    Per class ``round(test_fraction · instances)`` instances (at least 1 when the class has 2 or
    more, never all of them) are test instances.
    """
    if not 0 < float(test_fraction) < 1:
        raise ConfigError("eval.test_fraction", f"must be in (0, 1), got {test_fraction}")
    labels, groups, per_class = _class_instances(labels, groups)
    test = set()
    for c, inst in per_class.items():
        if len(inst) < 2:
            continue
        k = min(max(1, round(float(test_fraction) * len(inst))), len(inst) - 1)
        rng = np.random.default_rng([int(seed), c])
        test.update(np.asarray(inst)[rng.permutation(len(inst))[:k]].tolist())
    is_test = np.array([g in test for g in groups])
    return np.flatnonzero(~is_test), np.flatnonzero(is_test)


def parse_partition_scheme(scheme) -> tuple[str, int, int]:
    """``"cvN"`` -> ``("cv", N, 0)``; ``"holdoutRxP"`` -> ``("holdout", R, P)``; else ``ConfigError("eval.partitions")``."""
    import re

    m = re.fullmatch(r"cv(\d+)|holdout(\d+)x(\d+)", str(scheme))
    if m is None:
        raise ConfigError("eval.partitions", f"must be cvN (N-fold cross-validation) or holdoutRxP (R random "
                                             f"partitions, P % training), e.g. {' or '.join(PARTITION_SCHEMES)}; got {scheme!r}")
    if m.group(1) is not None:
        if int(m.group(1)) < 2:
            raise ConfigError("eval.partitions", f"cvN needs N >= 2 folds, got {scheme!r}")
        return "cv", int(m.group(1)), 0
    repeats, train_pct = int(m.group(2)), int(m.group(3))
    if repeats < 1 or not 0 < train_pct < 100:
        raise ConfigError("eval.partitions", f"holdoutRxP needs R >= 1 and 0 < P < 100, got {scheme!r}")
    return "holdout", repeats, train_pct


def partition_scheme(scheme: str, labels, groups, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ``(train, test)`` partitions a scheme names, grouped by instance and stratified by class.

    ``cvN``: the ``N`` folds of :func:`kfold_splits` (``cv10``: the thesis's protocol for its small,
    restaurant set); ``holdoutRxP``: ``R`` random partitions with ``P`` % of each class's
    instances for training, :func:`train_test_split` seeded ``seed, seed + 1, ...``
    (``holdout3x80``: the thesis's three 80/20 partitions of ModelNet10). Anything else is a
    ``ConfigError("eval.partitions", ...)`` (:func:`parse_partition_scheme`).
    """
    kind, n, train_pct = parse_partition_scheme(scheme)
    if kind == "cv":
        return kfold_splits(labels, groups, folds=n, seed=int(seed))
    return [train_test_split(labels, groups, test_fraction=(100 - train_pct) / 100, seed=int(seed) + r)
            for r in range(n)]
