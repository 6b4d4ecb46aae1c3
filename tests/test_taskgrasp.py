"""TaskGrasp reader on fixtures in the release's layout: labels, frames, splits, bad input, DataModule."""
import numpy as np
import pytest
import torch

from datamodules.tog import TOGDataModule
from datamodules.tog.taskgrasp import TASKGRASP_TO_GRIPPER, TaskGraspDataset, object_class, parse_annotation, taskgrasp_vocab
from fixtures import write_taskgrasp_fixture
from zoo.errors import ConfigError, DataError


@pytest.fixture(scope="module")
def fixture_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("taskgrasp")
    info = write_taskgrasp_fixture(root, per_class=2, grasps_per_object=6, n_points=384, folds=2, seed=0)
    return root, info


def test_fixture_has_the_release_layout(fixture_root):
    root, info = fixture_root
    obj = next(iter(info["objects"]))
    pc = np.load(root / "scans" / obj / "fused_pc_clean.npy")
    assert pc.ndim == 2 and pc.shape[1] == 6
    assert np.load(root / "scans" / obj / "grasps" / "0" / "grasp.npy").shape == (4, 4)
    for mode in "iot":
        for fold in "01":
            for part in ("train", "val", "test"):
                assert (root / "splits_final" / mode / fold / f"{part}_split.txt").is_file()
    lines = (root / "task2_results.txt").read_text().split()
    assert lines == info["lines"]
    labels = {int(ln.rsplit(":", 1)[1]) for ln in lines}
    assert labels == {1, 0, -1, -2}


def test_parse_and_class_names():
    assert object_class("124_paint_roller") == "paint_roller"
    assert parse_annotation("124_paint_roller-7-paint:-1") == ("124_paint_roller", 7, "paint", -1)
    with pytest.raises(DataError, match="f.txt:3"):
        parse_annotation("124_paint_roller-7-paint:5", "f.txt:3")
    with pytest.raises(DataError, match="number>_<class"):
        parse_annotation("roller-7-paint:1", "f.txt:4")


def test_reader_labels_frames_and_centering(fixture_root):
    root, info = fixture_root
    ds = TaskGraspDataset(root, split=None, grasps_per_sample=4)
    assert ds.skipped == {}
    n_lines = sum(len(it["grasp_ids"]) for it in ds.items)
    assert n_lines == len(info["lines"])
    raw = {}
    for ln in info["lines"]:
        obj, gid, task, label = parse_annotation(ln)
        raw[(obj, gid, task)] = label
    weak = 0
    for i, it in enumerate(ds.items):
        assert len(it["grasp_ids"]) <= 4                        # chunked into samples of <= G grasps
        rec = ds.record(i)
        for gid, y, pose in zip(it["grasp_ids"], rec["labels"], rec["grasps"]):
            label = raw[(it["instance_id"], gid, it["task"])]
            assert y == (1.0 if label == 1 else 0.0)             # only True is positive
            weak += label in (0, -1)
            np.testing.assert_allclose(pose, info["grasps"][(it["instance_id"], gid)], atol=2e-5)
        assert np.abs(rec["points"].mean(0)).max() < 1e-5        # centred
        assert (rec["part_labels"] == -1).all() and rec["view"] == -1
        assert rec["class_name"] == object_class(it["instance_id"])
    assert weak > 0
    # the frame map: TaskGrasp approach +x / closing +y become +z / +x, origin 0.75 depth behind the fingers' middle
    np.testing.assert_allclose(TASKGRASP_TO_GRIPPER[:3, :3] @ [0, 0, 1], [1, 0, 0])
    np.testing.assert_allclose(TASKGRASP_TO_GRIPPER[:3, :3] @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(TASKGRASP_TO_GRIPPER @ [0, 0, 0.045, 1], [0, 0, 0, 1], atol=1e-12)


def test_split_files_hold_out_groups(fixture_root):
    root, _ = fixture_root
    for split, key in (("instance", "instance_id"), ("class", "class_name"), ("task", "task")):
        tests = set()
        for fold in (0, 1):
            parts = {p: TaskGraspDataset(root, split=split, fold=fold, part=p) for p in ("train", "val", "test")}
            groups = {p: {it[key] for it in ds.items} for p, ds in parts.items()}
            assert all(groups.values())
            assert not groups["train"] & groups["test"] and not groups["train"] & groups["val"]
            tests |= groups["test"]
            # lines used as given: the items are exactly the split file's annotations
            lines = (root / "splits_final" / split[0].replace("c", "o") / str(fold) / "test_split.txt").read_text().split()
            assert sum(len(it["grasp_ids"]) for it in parts["test"].items) == len(lines)
        everything = {it[key] for it in TaskGraspDataset(root).items}
        assert tests == everything
    with pytest.raises(ConfigError, match="data.fold"):
        TaskGraspDataset(root, split="task", fold=7)
    tasks, classes = taskgrasp_vocab(root, "class", 0)
    assert classes == sorted({"mug", "knife", "spatula", "bottle"}) and "handover" in tasks


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_corrupt_line_is_named_with_file_and_line(fixture_root, tmp_path):
    root = _copy(fixture_root[0], tmp_path / "tg")
    f = root / "splits_final" / "t" / "0" / "train_split.txt"
    lines = f.read_text().splitlines()
    lines.insert(2, "3_mug-pour-1")
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=rf"{f}:3: expected"):
        TaskGraspDataset(root, split="task", fold=0, part="train")
    g = root / "task2_results.txt"
    g.write_text(g.read_text() + "0_mug-1-pour:7\n")
    n = len(g.read_text().splitlines())
    with pytest.raises(DataError, match=rf"{g}:{n}: label must be"):
        TaskGraspDataset(root)


def test_missing_files_and_nan_rows_are_skipped_and_counted(fixture_root, tmp_path):
    root = _copy(fixture_root[0], tmp_path / "tg")
    info = fixture_root[1]
    obj = sorted(info["objects"])[0]
    missing = root / "scans" / obj / "grasps" / "2" / "grasp.npy"
    missing.unlink()
    refs = sum(1 for ln in info["lines"] if parse_annotation(ln)[:2] == (obj, 2))
    pc_path = root / "scans" / sorted(info["objects"])[1] / "fused_pc_clean.npy"
    pc = np.load(pc_path)
    pc[:5, :3] = np.nan
    np.save(pc_path, pc)
    with pytest.warns(UserWarning, match="skipped"):
        ds = TaskGraspDataset(root)
    assert ds.skipped[f"{missing}: missing grasp file"] == refs       # every annotation line that needs it ...
    assert ds.skipped[f"{pc_path}: non-finite points"] == 5
    kept = sum(len(it["grasp_ids"]) for it in ds.items)
    assert kept == len(info["lines"]) - refs                          # ... left out, and only those
    assert all(not (it["instance_id"] == obj and 2 in it["grasp_ids"]) for it in ds.items)
    rec = ds.record([i for i, it in enumerate(ds.items) if it["instance_id"] == sorted(info["objects"])[1]][0])
    assert np.isfinite(rec["points"]).all() and np.abs(rec["points"].mean(0)).max() < 1e-5
    # a cloud of NaNs only is an error naming the file
    pc[:, :3] = np.nan
    np.save(pc_path, pc)
    with pytest.raises(DataError, match="no finite point"):
        TaskGraspDataset(root)


def test_taskgrasp_datamodule_batch(fixture_root):
    root, _ = fixture_root
    dm = TOGDataModule(source="taskgrasp", root=str(root), split="class", fold=1, folds=2, num_points=128,
                       grasps_per_sample=8, batch_size=3)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == {"points", "part_labels", "task_part", "task", "object_class", "grasps", "control_points", "labels", "meta"}
    assert (batch["task_part"] == -1).all()           # TaskGrasp knows no parts
    assert batch["points"].shape == (3, 128, 3) and batch["grasps"].shape == (3, 8, 4, 4)
    assert batch["control_points"].shape == (3, 8, 6, 3) and batch["labels"].shape == (3, 8)
    assert (batch["part_labels"] == -1).all() and batch["part_labels"].dtype == torch.int64
    assert (batch["labels"][:, 6:] == -1).all()                      # 6 grasps per object, padded to 8
    for m, c in zip(batch["meta"], batch["object_class"]):
        assert dm.classes[int(c)] == m["class_name"]
    test_classes = {m["class_name"] for m in dm.datasets["test"].source.items}
    assert not test_classes & {it["class_name"] for it in dm.datasets["train"].source.items}
    with pytest.raises(ConfigError, match="data.root"):
        TOGDataModule(source="taskgrasp")


def test_knowledge_graph_read_when_present_and_one_warning_when_absent(fixture_root, tmp_path):
    import shutil
    import warnings

    from datamodules.tog.taskgrasp import read_taskgrasp_graph
    from fixtures import write_taskgrasp_graph

    root, _ = fixture_root
    copy = tmp_path / "tg"
    shutil.copytree(root, copy)
    tasks, classes = taskgrasp_vocab(copy, split="task", fold=0)
    with pytest.warns(UserWarning, match="no semantic graph") as record:
        assert read_taskgrasp_graph(copy, tasks, classes) is None
    assert len([w for w in record if "semantic graph" in str(w.message)]) == 1
    # a pickle there is never read (and says so in the warning)
    (copy / "knowledge_graph").mkdir()
    (copy / "knowledge_graph" / "graph_data.pkl").write_bytes(b"\x80\x04N.")
    with pytest.warns(UserWarning, match="graph_data.pkl"):
        assert read_taskgrasp_graph(copy, tasks, classes) is None
    write_taskgrasp_graph(copy, [("pour", "related_to", "container"), ("mug", "is_a", "container"),
                                 ("task:handover", "related_to", "concept:give"), ("knife", "has_part", "part:blade")])
    g = read_taskgrasp_graph(copy, tasks, classes)
    assert g.neighbours("task", "pour") == {("concept", "container")}
    assert g.neighbours("class", "mug") == {("concept", "container")} and g.edge_types[2] == "related_to"
    dm = TOGDataModule(source="taskgrasp", root=str(copy), split="task", fold=0, folds=2, num_points=64, grasps_per_sample=4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dm.setup()
    assert not [w for w in caught if "semantic graph" in str(w.message)]
    assert dm.graph is not None and dm.graph.index("task", "pour") >= 0
    # malformed lines and binary files are one-line DataErrors naming the file
    bad = write_taskgrasp_graph(copy, [("pour", "related_to", "container")], name="more.txt")
    bad.write_text("pour related_to container\n")
    with pytest.raises(DataError, match=r"more\.txt:1: expected"):
        read_taskgrasp_graph(copy, tasks, classes)
    bad.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(DataError, match=r"more\.txt: not a UTF-8 text edge list"):
        read_taskgrasp_graph(copy, tasks, classes)
