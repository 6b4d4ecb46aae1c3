"""The committed kuka_diverse labels (datasets/kuka_diverse/labels/*.npz): readable without pickles,
split as the benchmark splits (test objects end in 0), every scene executed, and the dataset README's
counts those of the files."""
import re
from functools import lru_cache
from pathlib import Path

import pytest

from zoo.sim.labelling import NAMED_OBJECTS, read_labels

ROOT = Path(__file__).resolve().parent.parent
LABELS = ROOT / "datasets" / "kuka_diverse" / "labels"
FILES = sorted(LABELS.glob("*.npz"))


@lru_cache(maxsize=None)
def labels(path: Path):
    return read_labels(path)


@pytest.mark.skipif(not FILES, reason="no committed kuka_diverse labels")
@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_committed_labels_read_and_split_as_the_benchmark(path):
    params, recs = labels(path)
    assert recs, f"{path} holds no scene"
    assert len({r["sid"] for r in recs}) == len(recs)
    for r in recs:
        assert r["split"] == path.stem, f"{r['sid']} ({r['object']}) in {path.name}"
        name = r["object"]
        if path.stem == "named":
            assert name in NAMED_OBJECTS
        else:
            number = int(name.rsplit("/", 1)[1])
            assert (number % 10 == 0) == (path.stem == "test"), name
        assert 0 <= r["executed"] <= params.budget      # 0: no candidate on the mask could be executed
        assert len(r["positives"]) == len(r["positive_openings"])
        assert all(len(rect) == 5 for rect in r["positives"] + r["negatives"])
    assert sum(r["executed"] > 0 for r in recs) >= 0.95 * len(recs), "most scenes have executed grasps"


@pytest.mark.skipif(not FILES, reason="no committed kuka_diverse labels")
def test_dataset_readme_counts_the_committed_scenes():
    text = (ROOT / "datasets" / "kuka_diverse" / "README.md").read_text()
    for path in FILES:
        _, recs = labels(path)
        m = re.search(rf"^## {path.stem}: (\d+) scenes, (\d+) positives of (\d+) executed", text, re.M)
        assert m, f"README has no line for {path.stem}"
        assert int(m.group(1)) == len(recs)
        assert int(m.group(2)) == sum(len(r["positives"]) for r in recs)
        assert int(m.group(3)) == sum(r["executed"] for r in recs)
