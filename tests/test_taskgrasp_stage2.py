"""TaskGrasp's Stage-2 filter: task1_results.txt in the release's exact format, the items' flags, and
the two sets of mAPs the TOG models log (``*_map_stage2`` over the Stage-2 pairs, ``*_map_all`` over
every annotated grasp)."""
import itertools

import lightning as L
import pytest
import torch

from datamodules.tog import TOGDataModule
from datamodules.tog.taskgrasp import TaskGraspDataset, parse_annotation, read_task1_results, stage2_pairs
from fixtures import write_taskgrasp_fixture
from zoo.errors import ConfigError, DataError
from zoo.metrics.grouped_map import GroupedMAP
from zoo.tog import TOGv2
from zoo.tog.module import instance_group_id

pytestmark = pytest.mark.usefixtures("one_thread")

TINY_V2 = dict(width=4, npoints=(16, 4), nsamples=((4, 8), (4, 8)), head_width=16, embed_dim=8, num_points=64,
               class_dropout=0.0, num_tasks=16, num_classes=12, knn=4, contact_width=8)


def write_task1(root, lines):
    (root / "task1_results.txt").write_text("".join(ln + "\n" for ln in lines))


@pytest.fixture(scope="module")
def stage_root(tmp_path_factory):
    """The fixture dataset plus a task1_results.txt: its pairs labelled True, Weak True, False and Weak
    False in turn (a Stage-1 'False' pair with grasp annotations is what the split files' stage-1
    negatives are), and one pair that has no grasp annotation at all."""
    root = tmp_path_factory.mktemp("taskgrasp_stage2")
    info = write_taskgrasp_fixture(root, per_class=3, grasps_per_object=6, n_points=384, folds=2, seed=1)
    pairs = sorted({(o, t) for o, _, t, _ in map(parse_annotation, info["lines"])})
    labels = dict(zip(pairs, itertools.cycle(["True", "Weak True", "False", "Weak False"])))
    extra = next(iter(info["objects"]))
    lines = [f"{o}-{t}-{lab}" for (o, t), lab in labels.items()] + [f"{extra}-stab-False"]
    write_task1(root, lines)
    return root, labels


def test_task1_results_exact_format(tmp_path):
    write_task1(tmp_path, ["124_paint_roller-paint-True", "124_paint_roller-cut-Weak True", "",
                           "7_mug-pour-Weak False", "7_mug-stab-False", "7_mug-pour-Weak False"])   # a repeat agrees
    got = read_task1_results(tmp_path / "task1_results.txt")
    assert got == {("124_paint_roller", "paint"): "True", ("124_paint_roller", "cut"): "Weak True",
                   ("7_mug", "pour"): "Weak False", ("7_mug", "stab"): "False"}
    assert stage2_pairs(tmp_path / "task1_results.txt") == {("124_paint_roller", "paint"), ("124_paint_roller", "cut")}


@pytest.mark.parametrize("line,what", [
    ("7_mug-pour:True", "expected '<object>-<task>-<label>'"),          # the task2 form
    ("7_mug-pour-1", "expected '<object>-<task>-<label>'"),             # a numeric label
    ("7_mug-pour-true", "expected '<object>-<task>-<label>'"),          # labels are case-sensitive words
    ("7_mug-3-pour-True", "expected '<object>-<task>-<label>'"),        # a grasp id
    ("mug-pour-True", "not <number>_<class>"),
])
def test_malformed_task1_line_names_file_and_line(tmp_path, line, what):
    write_task1(tmp_path, ["7_mug-stab-False", line])
    with pytest.raises(DataError, match=what) as exc:
        read_task1_results(tmp_path / "task1_results.txt")
    assert f"{tmp_path / 'task1_results.txt'}:2" in str(exc.value) and "\n" not in str(exc.value)


def test_conflicting_and_missing_task1(tmp_path):
    write_task1(tmp_path, ["7_mug-pour-True", "7_mug-pour-False"])
    with pytest.raises(DataError, match=r"task1_results.txt:2: 7_mug-pour labelled 'False' here and 'True' on line 1"):
        read_task1_results(tmp_path / "task1_results.txt")
    with pytest.raises(DataError, match="task1_results.txt not found"):
        read_task1_results(tmp_path / "nothing" / "task1_results.txt")


def test_items_carry_the_stage2_flag(stage_root):
    root, labels = stage_root
    ds = TaskGraspDataset(root, split="instance", fold=0, part="test", grasps_per_sample=4)
    assert ds.items and {it["stage2"] for it in ds.items} == {True, False}
    for i, it in enumerate(ds.items):
        assert it["stage2"] == (labels[(it["instance_id"], it["task"])] in ("True", "Weak True"))
        assert ds.record(i)["stage2"] == it["stage2"]
    off = TaskGraspDataset(root, split="instance", fold=0, part="test", grasps_per_sample=4, stage2="off")
    assert off.stage2_pairs is None and {it["stage2"] for it in off.items} == {None}
    with pytest.raises(ConfigError, match="data.stage2"):
        TaskGraspDataset(root, split="instance", fold=0, part="test", stage2="yes")


def test_missing_task1_is_skipped_with_a_message_or_required(tmp_path):
    write_taskgrasp_fixture(tmp_path, per_class=2, grasps_per_object=4, n_points=256, folds=2, seed=0)
    with pytest.warns(UserWarning, match=r"no .*task1_results.txt; the Stage-2 filtered mAPs \(\*_map_stage2\) are skipped"):
        ds = TaskGraspDataset(tmp_path, split="instance", fold=0, part="test")
    assert {it["stage2"] for it in ds.items} == {None}
    with pytest.raises(DataError, match="task1_results.txt not found"):
        TaskGraspDataset(tmp_path, split="instance", fold=0, part="test", stage2="required")
    write_task1(tmp_path, ["1_mug-pour-Yes"])
    with pytest.raises(DataError, match=r"task1_results.txt:1: expected"):
        TaskGraspDataset(tmp_path, split="instance", fold=0, part="test")


def test_module_logs_stage2_and_all_maps(stage_root, tmp_path):
    root, labels = stage_root
    torch.manual_seed(0)
    dm = TOGDataModule(source="taskgrasp", root=str(root), split="instance", fold=0, folds=2, num_points=64,
                       grasps_per_sample=4, batch_size=3)
    dm.setup()
    model = TOGv2(**TINY_V2)
    model._set_vocab(dm.tasks, dm.classes, source="the test")
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        default_root_dir=tmp_path)
    got = trainer.test(model, datamodule=dm, verbose=False)[0]
    # the expected figures, from the same scores: every sample, and the Stage-2 samples only
    model.eval()
    maps = {(g, f): GroupedMAP() for g in ("instance", "class", "task") for f in ("all", "stage2")}
    n_stage2 = n_other = 0
    with torch.no_grad():
        for batch in dm.test_dataloader():
            scores = torch.sigmoid(model(batch)["logits"])
            for b, m in enumerate(batch["meta"]):
                s2 = labels[(m["instance_id"], m["task_name"])] in ("True", "Weak True")
                n_stage2 += s2
                n_other += not s2
                ids = {"instance": instance_group_id(m["instance_id"]), "class": int(batch["object_class"][b]),
                       "task": int(batch["task"][b])}
                for g, gid in ids.items():
                    for f in ("all",) + (("stage2",) if s2 else ()):
                        maps[(g, f)].update(scores[b], batch["labels"][b], torch.full_like(scores[b], gid, dtype=torch.long))
    assert n_stage2 and n_other                 # the filter has something to leave out
    for g in ("instance", "class", "task"):
        assert got[f"test/{g}_map_all"] == pytest.approx(float(maps[(g, "all")].compute()), abs=1e-6)
        assert got[f"test/{g}_map"] == pytest.approx(got[f"test/{g}_map_all"], abs=1e-9)
        assert got[f"test/{g}_map_stage2"] == pytest.approx(float(maps[(g, "stage2")].compute()), abs=1e-6)
    assert any(abs(got[f"test/{g}_map_stage2"] - got[f"test/{g}_map_all"]) > 1e-4 for g in ("instance", "class", "task"))


def test_synthetic_data_logs_no_stage2_maps(tmp_path):
    torch.manual_seed(0)
    dm = TOGDataModule(source="synthetic", num_points=64, grasps_per_sample=4, batch_size=4, n_instances_per_class=2,
                       n_surface_points=256, generator={"classes": ["mug", "knife"]})
    dm.setup()
    model = TOGv2(**TINY_V2)
    model._set_vocab(dm.tasks, dm.classes, source="the test")
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        default_root_dir=tmp_path, limit_test_batches=2)
    got = trainer.test(model, datamodule=dm, verbose=False)[0]
    assert "test/instance_map" in got and not any(k.endswith(("_stage2", "_all")) for k in got)


def test_fixture_writes_task1_in_the_release_format(tmp_path):
    info = write_taskgrasp_fixture(tmp_path, per_class=2, grasps_per_object=4, n_points=256, folds=2, seed=0, task1=True)
    lines = (tmp_path / "task1_results.txt").read_text().splitlines()
    pairs = {(o, t) for o, _, t, _ in map(parse_annotation, info["lines"])}
    assert len(lines) == len(pairs) and all(ln.count("-") == 2 for ln in lines)
    got = read_task1_results(tmp_path / "task1_results.txt")
    assert set(got) == pairs and set(got.values()) <= {"True", "Weak True", "Weak False", "False"}
