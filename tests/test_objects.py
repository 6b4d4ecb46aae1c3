"""Object datasets: OFF and PCD readers, ModelNet10 / restaurant / synthetic sets, splits (datamodules/objects/)."""
import numpy as np
import pytest

from datamodules.objects import (OBJECT_CLASSES, ModelNet10Dataset, RestaurantDataset, SyntheticObjectDataset,
                                 kfold_splits, read_off, read_pcd, sample_surface, train_test_split)
from zoo.errors import ConfigError, DataError

SQUARE_V = "0 0 0\n1 0 0\n1 1 0\n0 1 0\n"
SQUARE_F = "3 0 1 2\n3 0 2 3\n"


def test_off_header_joined_to_counts_loads(tmp_path):
    joined = tmp_path / "a.off"
    joined.write_text("OFF4 2 0\n" + SQUARE_V + SQUARE_F)
    plain = tmp_path / "b.off"
    plain.write_text("OFF\n# a comment\n4 2 0\n\n" + SQUARE_V + "4 0 1 2 3\n3 0 2 3\n")  # a quad, fan-triangulated
    v1, f1 = read_off(joined)
    v2, f2 = read_off(plain)
    assert v1.shape == (4, 3) and f1.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert np.array_equal(v1, v2) and f2.tolist() == [[0, 1, 2], [0, 2, 3], [0, 2, 3]]


def test_truncated_or_bad_off_is_a_data_error_naming_file_and_line(tmp_path):
    bad = tmp_path / "chair_0001.off"
    bad.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n")
    with pytest.raises(DataError, match=r"chair_0001\.off:5: truncated: expected 4 vertices"):
        read_off(bad)
    bad.write_text("OFF\n4 2 0\n" + SQUARE_V + "3 0 1 2\n")
    with pytest.raises(DataError, match=r"chair_0001\.off.*expected 2 faces"):
        read_off(bad)
    bad.write_text("OFF\n4 1 0\n" + SQUARE_V + "3 0 1 9\n")
    with pytest.raises(DataError, match=r"chair_0001\.off:7: vertex index out of range"):
        read_off(bad)
    bad.write_text("PLY\n")
    with pytest.raises(DataError, match=r"chair_0001\.off:1: expected the OFF header"):
        read_off(bad)


def test_surface_sampling_is_area_weighted_and_on_the_mesh():
    v = np.array([[0, 0, 0], [3, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])                   # areas 1.5 (z=0) and 0.5 (z=1)
    p = sample_surface(v, f, 20000, np.random.default_rng(0))
    on0, on1 = np.isclose(p[:, 2], 0), np.isclose(p[:, 2], 1)
    assert (on0 | on1).all() and on0.mean() == pytest.approx(0.75, abs=0.015)
    x, y = p[on0, 0], p[on0, 1]
    assert (x >= -1e-12).all() and (y >= -1e-12).all() and (x / 3 + y <= 1 + 1e-9).all()
    # uniform: the half of the triangle nearest the right angle (x/3 + y < 1/sqrt2) holds half the points
    assert (x / 3 + y < 1 / np.sqrt(2)).mean() == pytest.approx(0.5, abs=0.02)
    assert np.array_equal(p, sample_surface(v, f, 20000, np.random.default_rng(0)))


def _write_modelnet(root, bad: bool = False):
    for c in ("chair", "desk"):
        for split, ids in (("train", (1, 2)), ("test", (3,))):
            d = root / c / split
            d.mkdir(parents=True)
            for i in ids:
                (d / f"{c}_{i:04d}.off").write_text("OFF4 2 0\n" + SQUARE_V + SQUARE_F)
    if bad:
        (root / "desk" / "train" / "desk_0009.off").write_text("OFF\n4 2 0\n0 0 0\n")


def test_modelnet10_layout_fixed_split_and_bad_files_skipped_and_counted(tmp_path):
    _write_modelnet(tmp_path, bad=True)
    ds = ModelNet10Dataset(tmp_path, n_points=64, seed=3)
    assert ds.classes == ["chair", "desk"] and len(ds) == 7
    tr, te = ds.fixed_split()
    assert len(tr) == 5 and len(te) == 2 and all(ds.subset[i] == "test" for i in te)
    item = ds[0]
    assert item["points"].shape == (64, 3) and item["label"] == 0 and item["instance_id"] == "chair_0001"
    assert np.array_equal(ds[0]["points"], item["points"])          # seeded per item
    with pytest.warns(UserWarning, match="skipped 1 bad file"):
        items, kept = ds.load()
    assert len(items) == 6 and len(ds.skipped) == 1 and "desk_0009.off" in ds.skipped[0][0]
    assert "desk_0009.off" in ds.skipped[0][1] and "truncated" in ds.skipped[0][1]
    with pytest.raises(DataError, match="desk_0009"):
        ds.load(on_error="raise")
    with pytest.raises(ConfigError, match="objects.root"):
        ModelNet10Dataset(tmp_path / "nope")


HEADER = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\n"
          "COUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {mode}\n")


def _cloud(n=5):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    xyz[2] = np.nan                                          # a hole, as in organised clouds
    return xyz, rng.integers(0, 2 ** 24, size=n).astype(np.uint32)


def _write_ascii(path, xyz, rgb):
    rows = "".join(f"{x!r} {y!r} {z!r} {c}\n" for (x, y, z), c in zip(xyz.tolist(), rgb.tolist()))
    path.write_text(HEADER.format(n=len(xyz), mode="ascii") + rows)


def _write_binary(path, xyz, rgb):
    rec = np.zeros(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["x"], rec["y"], rec["z"], rec["rgb"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], rgb
    path.write_bytes(HEADER.format(n=len(xyz), mode="binary").encode() + rec.tobytes())


def test_pcd_reader_ascii_and_binary(tmp_path):
    xyz, rgb = _cloud()
    _write_ascii(tmp_path / "a.pcd", xyz, rgb)
    _write_binary(tmp_path / "b.pcd", xyz, rgb)
    a, b = read_pcd(tmp_path / "a.pcd"), read_pcd(tmp_path / "b.pcd")
    assert a.shape == b.shape == (5, 3)
    assert np.allclose(a, xyz, equal_nan=True) and np.array_equal(b, xyz.astype(np.float64), equal_nan=True)


def test_pcd_reader_errors_name_file_and_line(tmp_path):
    xyz, rgb = _cloud()
    p = tmp_path / "cup_1.pcd"
    p.write_text(HEADER.format(n=5, mode="ascii").replace("SIZE 4 4 4 4", "SIZE 4 4 4") + "0 0 0 0\n" * 5)
    with pytest.raises(DataError, match=r"cup_1\.pcd:4: SIZE has 3 entries for 4 FIELDS"):
        read_pcd(p)
    p.write_text(HEADER.format(n=5, mode="ascii") + "0 0 0 0\n" * 3 + "0 0 0\n" + "0 0 0 0\n")
    with pytest.raises(DataError, match=r"cup_1\.pcd:15: expected 4 values per point, got 3"):
        read_pcd(p)
    p.write_text(HEADER.format(n=5, mode="ascii") + "0 0 0 0\n" * 2)
    with pytest.raises(DataError, match=r"cup_1\.pcd:.*truncated: POINTS says 5, found 2"):
        read_pcd(p)
    _write_binary(p, xyz, rgb)
    p.write_bytes(p.read_bytes()[:-7])
    with pytest.raises(DataError, match=r"cup_1\.pcd:11: binary data truncated"):
        read_pcd(p)
    p.write_text(HEADER.format(n=5, mode="ascii").replace("FIELDS x y z rgb", "FIELDS x y q rgb"))
    with pytest.raises(DataError, match=r"cup_1\.pcd:3: FIELDS must include x y z"):
        read_pcd(p)
    p.write_text(HEADER.format(n=5, mode="binary_compressed"))
    with pytest.raises(DataError, match="binary_compressed is not supported"):
        read_pcd(p)
    p.write_text("VERSION 0.7\nFOO 1\n")
    with pytest.raises(DataError, match=r"cup_1\.pcd:2: unknown PCD header keyword 'FOO'"):
        read_pcd(p)


def test_restaurant_layout_instances_nan_rows_and_bad_files(tmp_path):
    xyz, rgb = _cloud()
    for cat, inst in (("Bottle", "bottle_1"), ("Bottle", "bottle_2"), ("Mug", "mug_1")):
        d = tmp_path / cat / inst
        d.mkdir(parents=True)
        _write_ascii(d / "view_0.pcd", xyz, rgb)
        _write_binary(d / "view_1.pcd", xyz, rgb)
    (tmp_path / "Mug" / "loose.pcd").write_text("VERSION 0.7\n")          # bad, directly in the category
    ds = RestaurantDataset(tmp_path, n_points=3, seed=0)
    assert ds.classes == ["Bottle", "Mug"] and len(ds) == 7
    assert ds.instance_ids.count("Bottle/bottle_1") == 2 and "Mug/loose" in ds.instance_ids
    with pytest.warns(UserWarning, match="skipped 1"):
        items, _ = ds.load()
    assert len(items) == 6 and ds.skipped[0][0].endswith("loose.pcd")
    assert ds.dropped_points == 6 and all(it["points"].shape == (3, 3) for it in items)


def test_synthetic_objects_are_seeded_and_follow_the_contract():
    ds = SyntheticObjectDataset(n_per_class=2, n_points=300, seed=4)
    assert ds.classes == list(OBJECT_CLASSES) and len(ds) == 20
    a, b = ds[5], SyntheticObjectDataset(n_per_class=2, n_points=300, seed=4)[5]
    assert set(a) >= {"points", "label", "instance_id"} and a["points"].shape == (300, 3)
    assert np.array_equal(a["points"], b["points"]) and a["label"] == 2 and a["instance_id"] == "flask_0001"
    assert not np.array_equal(a["points"], SyntheticObjectDataset(n_per_class=2, n_points=300, seed=5)[5]["points"])
    sizes = {ds.classes[ds[i]["label"]]: np.ptp(ds[i]["points"], 0).max() for i in range(0, 20, 2)}
    assert 0.05 < sizes["mug"] < 0.2 and sizes["plate"] > sizes["mug"] and sizes["bottle"] > 0.15   # metres
    part = SyntheticObjectDataset(n_per_class=1, n_points=300, seed=4, partial=True, views_per_instance=2)
    p0, p1 = part[0], part[1]
    assert p0["instance_id"] == p1["instance_id"] and len(p0["points"]) <= 300
    assert not np.array_equal(p0["points"], p1["points"])
    with pytest.raises(ConfigError, match="objects.classes"):
        SyntheticObjectDataset(classes=["chair"])


def test_kfold_and_fixed_splits_are_grouped_and_stratified():
    labels = np.repeat(np.arange(4), 12)
    groups = [f"c{c}_i{i // 2}" for c, i in zip(labels, np.tile(np.arange(12), 4))]   # 2 views per instance
    folds = kfold_splits(labels, groups, folds=3, seed=0)
    seen = np.concatenate([te for _, te in folds])
    assert sorted(seen.tolist()) == list(range(48))
    g = np.array(groups)
    for tr, te in folds:
        assert not set(g[tr]) & set(g[te]) and len(set(tr) | set(te)) == 48
        assert np.bincount(labels[te], minlength=4).tolist() == [4, 4, 4, 4]
    assert [te.tolist() for _, te in folds] == [te.tolist() for _, te in kfold_splits(labels, groups, folds=3, seed=0)]
    tr, te = train_test_split(labels, groups, test_fraction=0.34, seed=1)
    assert not set(g[tr]) & set(g[te]) and np.bincount(labels[te]).tolist() == [4, 4, 4, 4]
    with pytest.raises(ConfigError, match="eval.folds"):
        kfold_splits(labels, groups, folds=1)


def test_partition_schemes_name_the_thesis_protocols():
    from datamodules.objects import partition_scheme

    labels = np.repeat(np.arange(4), 20)
    groups = [f"c{c}_i{i // 2}" for c, i in zip(labels, np.tile(np.arange(20), 4))]   # 10 instances per class
    g = np.array(groups)
    cv = partition_scheme("cv5", labels, groups, seed=2)
    assert [te.tolist() for _, te in cv] == [te.tolist() for _, te in kfold_splits(labels, groups, folds=5, seed=2)]
    hold = partition_scheme("holdout3x80", labels, groups, seed=0)
    assert len(hold) == 3 and len({tuple(te) for _, te in hold}) == 3             # three different partitions
    for r, (tr, te) in enumerate(hold):
        ref = train_test_split(labels, groups, test_fraction=0.2, seed=r)
        assert tr.tolist() == ref[0].tolist() and te.tolist() == ref[1].tolist()
        assert not set(g[tr]) & set(g[te]) and len(tr) + len(te) == 80
        assert np.bincount(labels[te]).tolist() == [4, 4, 4, 4]                  # 2 of 10 instances, 2 views each
    for bad in ("cv1", "holdout0x80", "holdout3x100", "kfold", "cv10 "):
        with pytest.raises(ConfigError, match="eval.partitions"):
            partition_scheme(bad, labels, groups)


def test_object_mesh_is_the_public_draw_of_the_synthetic_classes():
    from datamodules.objects import object_mesh

    for name in OBJECT_CLASSES:
        v, f = object_mesh(name, np.random.default_rng([0, 3]))
        v2, f2 = object_mesh(name, np.random.default_rng([0, 3]))
        assert np.array_equal(v, v2) and np.array_equal(f, f2)          # a pure function of the stream
        assert v.ndim == 2 and v.shape[1] == 3 and f.shape[1] == 3 and 0 <= f.min() and f.max() < len(v)
        size = v.max(0) - v.min(0)
        assert 0.005 < size.max() < 0.5, (name, size)                   # metres: tableware sizes
    with pytest.raises(ValueError, match="unknown object class 'chair'"):
        object_mesh("chair", np.random.default_rng(0))
