"""The Cornell reader: file formats, conventions, corrupt files, splits and the CLI."""
from __future__ import annotations

import json
import math
import shutil
import warnings

import cv2
import numpy as np
import pytest

from datamodules.planar.cornell import CornellDataset, convert_cornell, cornell_id, pcd_to_depth, read_cornell_rectangles
from datamodules.planar import PlanarGraspDataModule
from datamodules.splits import make_split, read_object_map
from datamodules.planar.synthetic import SyntheticPlanarGenerator, make_cornell_dataset
from zoo.errors import ConfigError, DataError
from zoo.geometry import rect_to_corners

SIZE = (120, 160)  # (H, W) of the generated fixtures: small, fast


def write_corners(path, corners) -> None:
    path.write_text("".join(f"{x} {y}\n" for x, y in np.asarray(corners, float).reshape(-1, 2)))


@pytest.fixture(scope="module")
def cornell(tmp_path_factory):
    """Six synthetic scenes in Cornell's layout (the output of `zoo data make synthetic_planar`)."""
    root = tmp_path_factory.mktemp("cornell")
    gen = SyntheticPlanarGenerator(size=SIZE, seed=3)
    ids = make_cornell_dataset(root, 6, gen, progress=False)
    return root, gen, ids


def copy_of(cornell, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(cornell[0], root)
    return root


# ------------------------------------------------------------------------------------------------
# conventions
# ------------------------------------------------------------------------------------------------
def test_corner_order_and_angle_of_hand_written_rectangles(tmp_path):
    f = tmp_path / "pcd0001cpos.txt"
    # 1) plate edge 0 -> 1 along +x: opening 40 along x, jaw 20 along y
    # 2) plate edge 0 -> 1 towards the upper right of the screen (+x, -y): 45 degrees counter-clockwise
    write_corners(f, [(100, 100), (140, 100), (140, 120), (100, 120),
                      (100, 100), (130, 70), (140, 80), (110, 110)])
    r = read_cornell_rectangles(f)
    np.testing.assert_allclose(r[0], [120, 110, 0.0, 40, 20], atol=1e-5)
    np.testing.assert_allclose(r[1], [120, 90, math.pi / 4, 30 * math.sqrt(2), 10 * math.sqrt(2)], atol=1e-5)


@pytest.mark.parametrize("angle", [-math.pi / 2, -1.2, -0.3, 0.0, 0.7, 1.5])
def test_rectangle_written_and_read_back_is_the_same(tmp_path, angle):
    rect = np.array([[210.5, 133.25, angle, 57.0, 23.5]])
    f = tmp_path / "pcd0002cpos.txt"
    write_corners(f, rect_to_corners(rect)[0])
    back = read_cornell_rectangles(f)
    np.testing.assert_allclose(back[:, [0, 1, 3, 4]], rect[:, [0, 1, 3, 4]], atol=1e-4)
    assert abs(back[0, 2] - angle) < 1e-5 and -math.pi / 2 <= back[0, 2] < math.pi / 2


def test_pcd_pixel_index_maps_to_row_and_column(tmp_path):
    h, w = 6, 8
    cv2.imwrite(str(tmp_path / "pcd0003r.png"), np.zeros((h, w, 3), np.uint8))
    points = {0: (0, 0, 500.0), 7: (30.0, -40.0, 600.0), 8: (3.0, 4.0, 0.0), 47: (100.0, 200.0, 700.0), 21: (0, 0, 800.0)}
    lines = [f"{x} {y} {z} 4.2108e+06 {i}" for i, (x, y, z) in points.items()]
    header = ("# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\nTYPE F F F F U\n"
              f"COUNT 1 1 1 1 1\nWIDTH {len(lines)}\nHEIGHT 1\nPOINTS {len(lines)}\nDATA ascii\n")
    pcd = tmp_path / "pcd0003.txt"
    pcd.write_text(header + "\n".join(lines) + "\n")
    d = pcd_to_depth(pcd, (h, w))
    expected = np.zeros((h, w), np.float32)
    for i, (x, y, z) in points.items():
        expected[i // w, i % w] = math.sqrt(x * x + y * y + z * z) / 1000.0
    np.testing.assert_allclose(d, expected, rtol=1e-6)
    assert d[0, 7] == pytest.approx(math.sqrt(30**2 + 40**2 + 600**2) / 1000) and d[1, 0] == pytest.approx(0.005)
    assert d[2, 5] == pytest.approx(0.8)   # 21 = 2 * 8 + 5

    pcd.write_text(header + "\n".join(lines + ["1 2 3 4 48"]) + "\n")   # index 48 is past a 8x6 image
    with pytest.raises(DataError, match=r"pcd0003\.txt:15: point index 48"):
        pcd_to_depth(pcd, (h, w))
    pcd.write_text(header + "\n".join(lines[:2] + ["1 2 oops 4 9"] + lines[2:]) + "\n")
    with pytest.raises(DataError, match=r"pcd0003\.txt:12: expected 5 numbers"):
        pcd_to_depth(pcd, (h, w))


def test_cornell_ids_are_normalised():
    assert {cornell_id(s) for s in ("100", "0100", "pcd0100", "pcd0100r.png", "pcd0100cpos.txt")} == {"pcd0100"}


# ------------------------------------------------------------------------------------------------
# NaN rectangles and corrupt files
# ------------------------------------------------------------------------------------------------
def test_nan_groups_are_skipped_counted_and_reported(cornell, tmp_path):
    root = copy_of(cornell, tmp_path)
    f = root / "01" / "pcd0102cpos.txt"
    good = read_cornell_rectangles(f)
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[:4] + ["NaN NaN"] + lines[5:8] + lines[4:] + ["NaN 3.0", "1 2", "3 4", "5 6"]) + "\n")
    with pytest.warns(UserWarning, match=r"pcd0102cpos\.txt: skipped 2 of"):
        r, n = read_cornell_rectangles(f, return_skipped=True)
    assert n == 2 and len(r) == len(good)
    with pytest.warns(UserWarning, match=r"CornellDataset: skipped 2 rectangles with NaN corners in 1 files: .*pcd0102cpos\.txt \(2\)"):
        ds = CornellDataset(root, image_size=96)
    assert ds.skipped == {str(f): 2}
    np.testing.assert_allclose(ds.samples[ds.ids.index("pcd0102")]["grasps"], good, atol=1e-5)


def test_truncated_and_malformed_rectangle_files_name_file_and_line(cornell, tmp_path):
    root = copy_of(cornell, tmp_path)
    f = root / "01" / "pcd0101cpos.txt"
    lines = f.read_text().splitlines()
    f.write_text("\n".join(lines[:7]) + "\n")
    with pytest.raises(DataError, match=r"pcd0101cpos\.txt:7: truncated rectangle: .* 3 of 4 corners"):
        CornellDataset(root)
    f.write_text("\n".join(lines[:2] + ["12.0 abc"] + lines[3:]) + "\n")
    with pytest.raises(DataError, match=r"pcd0101cpos\.txt:3: expected a corner 'x y'"):
        read_cornell_rectangles(f)


def test_corrupt_tiff_and_missing_rgb_are_clear_errors(cornell, tmp_path):
    root = copy_of(cornell, tmp_path)
    (root / "01" / "pcd0103d.tiff").write_bytes(b"II*\x00" + b"\x13" * 64)
    ds = CornellDataset(root, image_size=96)
    with pytest.raises(DataError, match=r"pcd0103d\.tiff: (not a readable image|corrupt TIFF header)"):
        ds[ds.ids.index("pcd0103")]
    (root / "01" / "pcd0104r.png").unlink()
    CornellDataset(root, image_size=96, input="depth")   # depth only: the RGB file is not needed
    with pytest.raises(DataError, match=r"pcd0104r\.png: RGB image not found"):
        CornellDataset(root, image_size=96, input="rgbd")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no Cornell images found"):
        CornellDataset(tmp_path / "empty")


def test_random_bytes_image_is_named_and_left_out_when_indexing(cornell, tmp_path):
    """A file whose header is not its format's is found when the dataset is built (not by a
    DataLoader worker later): named in one warning, counted in ``corrupt``, left out of the index."""
    import os

    root = copy_of(cornell, tmp_path)
    (root / "01" / "pcd0102d.tiff").write_bytes(os.urandom(512))
    (root / "01" / "pcd0105r.png").write_bytes(b"")
    with pytest.warns(UserWarning, match=r"left out 1 images whose file is unreadable: .*pcd0102d\.tiff") as rec:
        ds = CornellDataset(root, image_size=96)                  # depth only: the empty PNG is not read
    assert "pcd0102" not in ds.ids and len(ds) == 5 and "pcd0105" in ds.ids
    assert list(ds.corrupt) == [str(root / "01" / "pcd0102d.tiff")] and "corrupt header" in ds.corrupt[str(root / "01" / "pcd0102d.tiff")]
    assert sum("unreadable" in str(w.message) for w in rec) == 1
    with pytest.warns(UserWarning, match=r"left out 2 images"):
        ds = CornellDataset(root, image_size=96, input="rgbd")
    assert ds.corrupt[str(root / "01" / "pcd0105r.png")] == "empty file"
    for i in range(len(ds)):                                     # everything left in loads
        ds[i]


# ------------------------------------------------------------------------------------------------
# round trip of the synthetic writer, conversion, crops
# ------------------------------------------------------------------------------------------------
def test_synthetic_cornell_output_round_trips(cornell):
    root, gen, ids = cornell
    ds = CornellDataset(root, image_size=96, input="rgbd")
    assert ds.ids == ids and not ds.skipped and not ds.empty
    for i in (0, 4):
        s = gen.sample(i)
        np.testing.assert_allclose(ds.samples[i]["grasps"], s["grasps"], atol=2e-3)
        np.testing.assert_allclose(ds.negatives(i), s["negatives"], atol=2e-3)
        raw = ds.load(i)
        assert raw["rgb"].shape == SIZE + (3,) and np.array_equal(raw["rgb"], s["rgb"])
        valid = s["depth"] > 0
        dist = np.sqrt((gen.camera.backproject(s["depth"]) ** 2).sum(-1))
        np.testing.assert_allclose(raw["depth"][valid], dist[valid], atol=2e-6)   # the writer's tiff
    # the point cloud gives the distance per pixel (what GG-CNN's reader computes), as the tiff does
    s = gen.sample(1)
    pts = gen.camera.backproject(s["depth"])
    d = pcd_to_depth(root / "01" / "pcd0101.txt", SIZE)
    valid = s["depth"] > 0
    np.testing.assert_allclose(d[valid], np.sqrt((pts ** 2).sum(-1))[valid], atol=2e-6)
    assert (d[~valid] == 0).all()


def test_zoo_data_make_output_reads_back(tmp_path, capsys):
    from zoo.cli import main

    assert main(["data", "make", "synthetic_planar", "--out", str(tmp_path), "--n", "2", "--size", "160x120", "--seed", "9"]) == 0
    ds = CornellDataset(tmp_path, image_size=96, input="rgbd", objects_csv=tmp_path / "objects.csv")
    gen = SyntheticPlanarGenerator(size=SIZE, seed=9)
    assert ds.ids == ["pcd0100", "pcd0101"] and ds.object_ids == ["0", "1"]
    for i in range(2):
        np.testing.assert_allclose(ds.samples[i]["grasps"], gen.sample(i)["grasps"], atol=2e-3)
    assert ds[1]["image"].shape == (4, 96, 96)


def test_convert_writes_depth_tiffs_and_the_reader_uses_them(cornell, tmp_path, capsys):
    from zoo.cli import main

    root = copy_of(cornell, tmp_path)
    for t in root.rglob("*d.tiff"):
        t.unlink()
    with pytest.warns(UserWarning, match="zoo data convert cornell"):
        from_pcd = CornellDataset(root, image_size=96).load(2)["depth"]      # no tiffs: the point cloud
    assert main(["data", "convert", "cornell", str(root)]) == 0
    assert "6 converted, 0 skipped" in capsys.readouterr().out
    assert convert_cornell(root, progress=False) == {"converted": 0, "skipped": 6, "files": []}
    tiff = root / "01" / "pcd0102d.tiff"
    d = cv2.imread(str(tiff), cv2.IMREAD_UNCHANGED)
    assert d.dtype == np.float32 and d.shape == SIZE and (d > 0).all()          # metres, holes inpainted
    np.testing.assert_allclose(d[from_pcd > 0], from_pcd[from_pcd > 0], rtol=1e-6)
    cv2.imwrite(str(tiff), np.full(SIZE, 0.5, np.float32))
    assert np.all(CornellDataset(root, image_size=96).load(2)["depth"] == 0.5)   # the tiff wins


def test_crop_centre_is_label_free_and_crop_grasps_centres_on_the_rectangles(cornell):
    root = cornell[0]
    for crop in ("centre", "grasps"):
        ds = CornellDataset(root, image_size=64, crop=crop)
        for i in range(3):
            item, raw = ds[i], ds.load(i)
            a = np.array(item["meta"]["affine"]).reshape(2, 3)
            centre = np.array([(SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2])
            if crop == "grasps":
                centre = rect_to_corners(raw["grasps"].astype(np.float64)).reshape(-1, 2).mean(0)
                centre = np.clip(centre, 31.5, np.array([SIZE[1], SIZE[0]]) - 1 - 31.5)   # crop kept inside
            np.testing.assert_allclose(a[:, :2] @ centre + a[:, 2], [31.5, 31.5], atol=1e-6)
            # the rectangles of the sample are the file's, moved by the same map
            g = raw["grasps"].astype(np.float64)
            moved = g[:, :2] @ a[:, :2].T + a[:, 2]
            inside = ((moved >= 0) & (moved <= 63)).all(1)
            np.testing.assert_allclose(item["grasps"][:, :2].numpy(), moved[inside], atol=1e-3)


# ------------------------------------------------------------------------------------------------
# splits and the DataModule
# ------------------------------------------------------------------------------------------------
def test_object_map_formats(tmp_path):
    f = tmp_path / "objects.csv"
    f.write_text("image_id,object_id\n100,7\npcd0101,7\n")
    assert read_object_map(f, normalise=cornell_id) == {"pcd0100": "7", "pcd0101": "7"}
    f.write_text("# image object description\n0102 3 mug\n0103\t3\n")
    assert read_object_map(f, normalise=cornell_id) == {"pcd0102": "3", "pcd0103": "3"}
    f.write_text("image_id,object_id\n100,1\n100,2\n")
    with pytest.raises(DataError, match=r"objects\.csv:3: image 'pcd0100' is mapped to two objects"):
        read_object_map(f, normalise=cornell_id)
    f.write_text("image_id,object_id\n100\n")
    with pytest.raises(DataError, match=r"objects\.csv:2: expected"):
        read_object_map(f)


def test_splits_are_seeded_cover_everything_and_object_splits_are_disjoint():
    ids = [f"im{i:03d}" for i in range(60)]
    objects = [f"obj{i // 4}" for i in range(60)]          # 15 objects, 4 images each
    a = make_split(ids, objects, mode="object", seed=1, val_fraction=0.2, test_fraction=0.2)
    order = np.random.default_rng(0).permutation(60)             # files found in another order: same split
    b = make_split([ids[i] for i in order], [objects[i] for i in order], mode="object", seed=1, val_fraction=0.2,
                   test_fraction=0.2)
    assert {k: sorted(ids[order[i]] for i in v) for k, v in b.items()} == {k: [ids[i] for i in v] for k, v in a.items()}
    assert a != make_split(ids, objects, mode="object", seed=2, val_fraction=0.2, test_fraction=0.2)
    assert sorted(sum(a.values(), [])) == list(range(60))
    parts = {k: {objects[i] for i in v} for k, v in a.items()}
    assert not (parts["train"] & parts["val"]) and not (parts["train"] & parts["test"]) and not (parts["val"] & parts["test"])
    assert len(parts["test"]) == 3 and len(parts["val"]) == 3
    tests = []
    for fold in range(5):
        s = make_split(ids, objects, mode="object", folds=5, fold=fold, seed=0)
        tests += [objects[i] for i in s["test"]]
        assert {objects[i] for i in s["test"]}.isdisjoint({objects[i] for i in s["train"] + s["val"]})
    assert sorted(set(tests)) == sorted(set(objects)) and len(tests) == 60   # each object tested exactly once
    img = make_split(ids, mode="image", seed=0)
    assert {k: len(v) for k, v in img.items()} == {"train": 48, "val": 6, "test": 6}
    with pytest.raises(ConfigError, match=r"data\.folds"):
        make_split(ids[:4], mode="image", folds=5)


def _objects_csv(root, ids, per_object=2):
    f = root / "my_objects.csv"
    f.write_text("image_id,object_id\n" + "".join(f"{i},obj{k // per_object}\n" for k, i in enumerate(ids)))
    return f


def test_datamodule_object_split_is_disjoint_and_recorded(cornell, tmp_path):
    root, _, ids = cornell
    csv_file = _objects_csv(tmp_path, ids)
    dm = PlanarGraspDataModule(source="cornell", root=str(root), image_size=64, batch_size=2, num_workers=0,
                               split="object", objects_csv=str(csv_file), run_dir=str(tmp_path / "run"))
    dm.setup()
    objs = {k: set(dm.datasets[k].object_ids) for k in ("train", "val", "test")}
    assert all(objs[k] for k in objs) and not (objs["train"] & objs["val"]) and not (objs["train"] & objs["test"]) \
        and not (objs["val"] & objs["test"])
    rec = json.loads((tmp_path / "run" / "split.json").read_text())
    assert rec["split"] == "object" and sorted(sum(rec["ids"].values(), [])) == sorted(ids)
    assert {k: set(v) for k, v in rec["objects"].items()} == objs
    assert dm.datasets["train"].train and not dm.datasets["test"].train
    batch = next(iter(dm.test_dataloader()))
    assert batch["image"].shape[1:] == (1, 64, 64) and set(batch["meta"]) == {"id", "object_id", "path", "affine"}


@pytest.mark.parametrize("kw,key", [
    ({"root": None}, "data.root"),
    ({"root": "/nonexistent/cornell"}, "data.root"),
    ({"split": "scene"}, "data.split"),
    ({"split": "object"}, "data.objects_csv"),
    ({"folds": 3, "fold": 3}, "data.fold"),
    ({"crop": "gt"}, "data.crop"),
    ({"val_fraction": 0.0}, "data.val_fraction"),
])
def test_bad_values_name_the_key(cornell, kw, key):
    args = dict(source="cornell", root=str(cornell[0]), num_workers=0)
    args.update(kw)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        PlanarGraspDataModule(**args)


# ------------------------------------------------------------------------------------------------
# the CLI, in this process (a fresh process per run would cost most of the time budget)
# ------------------------------------------------------------------------------------------------
TINY = ["trainer=debug", "callbacks=minimal", "logger=none", "data.num_workers=0", "data.image_size=64",
        "data.batch_size=2", "model.decoding.nms_window=5"]


def test_fit_on_cornell_image_and_object_splits(cornell, tmp_path, capsys):
    from zoo.cli import main

    root, _, ids = cornell
    csv_file = _objects_csv(tmp_path, ids)
    for split in ("image", "object"):
        run = tmp_path / split
        extra = [f"data.objects_csv={csv_file}"] if split == "object" else []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = main(["fit", "data=cornell", f"data.root={root}", f"data.split={split}", *TINY, *extra, f"run_dir={run}"])
        assert rc == 0, capsys.readouterr().err[-2000:]
        assert (run / "checkpoints" / "last.ckpt").is_file()
        rec = json.loads((run / "split.json").read_text())
        assert rec["split"] == split and rec["source"] == "cornell" and sum(rec["counts"].values()) == len(ids)
    assert main(["fit", "data=cornell", *TINY, f"run_dir={tmp_path / 'x'}"]) == 2
    assert "data.root: is required for source=cornell" in capsys.readouterr().err


def test_python_m_zoo_fit_data_cornell(cornell, tmp_path, run_zoo):
    """The real entry point, in a fresh process: `python -m zoo fit data=cornell data.root=DIR`."""
    run = tmp_path / "run"
    out = run_zoo("fit", "data=cornell", f"data.root={cornell[0]}", *TINY, f"run_dir={run}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert (run / "checkpoints" / "last.ckpt").is_file() and (run / "split.json").is_file()
