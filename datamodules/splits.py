"""Train / val / test splits of file-based datasets: image-wise or object-wise, seeded, k-fold.

A split assigns *groups* to parts: in an image-wise split every image is its own group; in an
object-wise split a group is every image of one object, so that no object appears in two parts
(the harder, "unseen object" protocol of the Cornell literature). Groups are sorted, then shuffled
by ``numpy.random.default_rng(seed)``, so a split depends only on the set of ids, the object map,
the settings and the seed — never on the order files were found on disk.

- ``folds == 1``: the first ``round(test_fraction * n)`` shuffled groups are the test part, the
  next ``round(val_fraction * n)`` the validation part, the rest the training part;
- ``folds = k > 1``: the shuffled groups are cut into ``k`` nearly equal folds, fold ``fold`` is
  the test part and ``val_fraction`` of the remaining groups (shuffled again) is the validation
  part — the k-fold cross-validation of GG-CNN / GR-ConvNet, with a validation part of its own.

Every part gets at least one group. Object ids come from the dataset's own naming where it
encodes them (Jacquard's object folders) or from a mapping file (:func:`read_object_map`).
"""
from __future__ import annotations

import csv
import re
from pathlib import Path
from typing import Sequence

import numpy as np

from zoo.errors import ConfigError, DataError

__all__ = ["SPLITS", "check_settings", "make_split", "read_object_map"]

SPLITS = ("image", "object")


def read_object_map(path: str | Path, normalise=None) -> dict[str, str]:
    """Read an ``image id -> object id`` mapping file.

    Comma-separated (CSV) with a header naming the columns ``image_id`` and ``object_id``, or two
    (or more) columns without a header — comma-, tab- or whitespace-separated; extra columns are
    ignored, blank lines and lines starting with ``#`` too. ``normalise`` maps each image id to the
    dataset's spelling (Cornell accepts ``100``, ``0100`` and ``pcd0100`` for ``pcd0100``).
    A malformed line or an image listed twice with different objects is a :class:`DataError`
    naming the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: object mapping file not found")
    lines = path.read_text().splitlines()
    rows = [(n, ln) for n, ln in enumerate(lines, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise DataError(f"{path}: object mapping file is empty (expected lines 'image_id,object_id')")

    def fields(line: str) -> list[str]:
        if "," in line:
            return [f.strip() for f in next(csv.reader([line]))]
        return line.split()

    first = [f.lower() for f in fields(rows[0][1])]
    ii, oi = 0, 1
    if "image_id" in first or "object_id" in first:
        if "image_id" not in first or "object_id" not in first:
            raise DataError(f"{path}:{rows[0][0]}: header must name both 'image_id' and 'object_id', got {rows[0][1]!r}")
        ii, oi = first.index("image_id"), first.index("object_id")
        rows = rows[1:]
    out: dict[str, str] = {}
    for n, line in rows:
        f = fields(line)
        if len(f) <= max(ii, oi) or not f[ii] or not f[oi]:
            raise DataError(f"{path}:{n}: expected 'image_id,object_id', got {line.strip()!r}")
        image = normalise(f[ii]) if normalise else f[ii]
        if image in out and out[image] != f[oi]:
            raise DataError(f"{path}:{n}: image {image!r} is mapped to two objects ({out[image]!r} and {f[oi]!r})")
        out[image] = f[oi]
    return out


def _natural_key(s: str):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def check_settings(mode: str, folds: int, fold: int, val_fraction: float, test_fraction: float) -> None:
    """Raise :class:`~zoo.errors.ConfigError` naming the ``data.*`` key of the first bad split setting."""
    if mode not in SPLITS:
        raise ConfigError("data.split", f"must be one of {list(SPLITS)}, got {mode!r}")
    if int(folds) < 1:
        raise ConfigError("data.folds", f"must be >= 1, got {folds}")
    if not 0 <= int(fold) < int(folds):
        raise ConfigError("data.fold", f"must be in [0, folds={folds}), got {fold}")
    if not 0 < float(val_fraction) < 1:
        raise ConfigError("data.val_fraction", f"must be in (0, 1), got {val_fraction}")
    if int(folds) == 1 and not 0 < float(test_fraction) < 1:
        raise ConfigError("data.test_fraction", f"must be in (0, 1), got {test_fraction}")
    if int(folds) == 1 and float(val_fraction) + float(test_fraction) >= 1:
        raise ConfigError("data.val_fraction", f"val_fraction + test_fraction must be < 1, got {val_fraction} + {test_fraction}")


def make_split(
    ids: Sequence[str],
    objects: Sequence[str] | None = None,
    mode: str = "image",
    folds: int = 1,
    fold: int = 0,
    val_fraction: float = 0.1,
    test_fraction: float = 0.1,
    seed: int = 0,
) -> dict[str, list[int]]:
    """Indices into ``ids`` for ``train``, ``val`` and ``test``.

    ``objects[i]`` is the object of image ``ids[i]`` (needed for ``mode="object"``). Raises
    :class:`ConfigError` naming ``data.<key>`` for bad settings or too few images/objects.
    """
    check_settings(mode, folds, fold, val_fraction, test_fraction)
    ids = list(ids)
    if mode == "object":
        if objects is None or len(objects) != len(ids):
            raise ConfigError("data.split", "split=object needs an object id per image")
        keys = [str(o) for o in objects]
    else:
        keys = ids
    groups = sorted(set(keys), key=_natural_key)
    n = len(groups)
    what = "objects" if mode == "object" else "images"
    if n < 3:
        raise ConfigError("data.split", f"split={mode} needs at least 3 {what} (one each for train, val and test), found {n}")
    order = [groups[k] for k in np.random.default_rng(int(seed)).permutation(n)]
    folds, fold = int(folds), int(fold)
    if folds == 1:
        n_test = min(max(1, round(float(test_fraction) * n)), n - 2)
        n_val = min(max(1, round(float(val_fraction) * n)), n - n_test - 1)
        test, val, train = order[:n_test], order[n_test:n_test + n_val], order[n_test + n_val:]
    else:
        if folds > n:
            raise ConfigError("data.folds", f"{folds} folds need at least {folds} {what}, found {n}")
        if n - -(-n // folds) < 2:
            raise ConfigError("data.folds", f"{folds} folds of {n} {what} leave fewer than 2 for train and val")
        chunks = np.array_split(np.arange(n), folds)
        test = [order[k] for k in chunks[fold]]
        rest = [order[k] for k in range(n) if k not in set(chunks[fold].tolist())]
        rest = [rest[k] for k in np.random.default_rng([int(seed), fold]).permutation(len(rest))]
        n_val = min(max(1, round(float(val_fraction) * len(rest))), len(rest) - 1)
        val, train = rest[:n_val], rest[n_val:]
    part = {g: "train" for g in train}
    part.update({g: "val" for g in val})
    part.update({g: "test" for g in test})
    out: dict[str, list[int]] = {"train": [], "val": [], "test": []}
    for i, key in enumerate(keys):
        out[part[key]].append(i)
    return out
