"""The Jacquard reader: angle sign, rescaling, corrupt files, object splits, prediction files and the CLI."""
from __future__ import annotations

import json
import math
import warnings

import cv2
import numpy as np
import pytest
import torch

from datamodules.planar.jacquard import (
    JacquardDataset,
    JacquardPredictionWriter,
    grasps_to_source,
    read_jacquard_grasps,
    write_jacquard_grasps,
)
from datamodules.planar import PlanarGraspDataModule, collate_planar
from datamodules.planar.synthetic import SyntheticPlanarGenerator
from fixtures import write_jacquard_sample
from zoo.errors import DataError
from zoo.geometry import rect_to_corners

OBJECTS = ["1a2b3c", "4d5e6f", "7a8b9c", "0f1e2d"]


@pytest.fixture(scope="module")
def jacquard(tmp_path_factory):
    """Four objects x two images of 256 x 256 (Jacquard's layout; smaller images than its 1024)."""
    root = tmp_path_factory.mktemp("jacquard")
    gen = SyntheticPlanarGenerator(size=(256, 256), seed=5)
    k = 0
    for obj in OBJECTS:
        for i in range(2):
            s = gen.sample(k)
            depth = np.where(s["depth"] > 0, s["depth"], 0.8).astype(np.float32)
            write_jacquard_sample(root / "Jacquard_Dataset_0", obj, i, depth, s["rgb"], s["grasps"])
            k += 1
    return root


def draw_jacquard_grasp(img, x, y, theta_deg, opening, value=255):
    """Draw the opening of a Jacquard grasp by Jacquard's own definition: theta in image axes (y down)."""
    t = math.radians(theta_deg)
    d = np.array([math.cos(t), math.sin(t)]) * opening / 2    # pixel axes: x right, y DOWN
    p, q = np.array([x, y]) - d, np.array([x, y]) + d
    cv2.line(img, tuple(int(round(v)) for v in p), tuple(int(round(v)) for v in q), (value,) * 3, 3)


def on_line_fraction(img, a, b):
    """Fraction of points on the segment a-b that fall on drawn (bright) pixels."""
    pts = np.linspace(a, b, 60)
    ij = np.rint(pts).astype(int)
    return float((img[ij[:, 1], ij[:, 0]] > 127).mean())


# ------------------------------------------------------------------------------------------------
# conventions
# ------------------------------------------------------------------------------------------------
def test_angle_sign_against_a_grasp_drawn_into_the_image(tmp_path):
    """A grasp drawn with Jacquard's definition lies along the axis GraspZoo reads (and not its mirror)."""
    size, line = 1024, (600.0, 400.0, 30.0, 220.0, 40.0)
    rgb = np.zeros((size, size, 3), np.uint8)
    draw_jacquard_grasp(rgb, *line[:4])
    depth = np.full((size, size), 0.8, np.float32)
    write_jacquard_sample(tmp_path, "obj", 0, depth, rgb, np.zeros((0, 5)))
    gfile = tmp_path / "obj" / "0_obj_grasps.txt"
    gfile.write_text(";".join(map(str, line)) + "\n")

    r = read_jacquard_grasps(gfile)
    np.testing.assert_allclose(r[0], [600, 400, -math.radians(30), 220, 40], atol=1e-5)
    c = rect_to_corners(r.astype(np.float64))[0]
    ends = (c[0] + c[3]) / 2, (c[1] + c[2]) / 2                 # the two ends of the opening
    assert on_line_fraction(rgb[..., 0], *ends) > 0.95
    mirrored = rect_to_corners(r.astype(np.float64) * [1, 1, -1, 1, 1])[0]
    assert on_line_fraction(rgb[..., 0], (mirrored[0] + mirrored[3]) / 2, (mirrored[1] + mirrored[2]) / 2) < 0.3

    # through the dataset: resized to 300 pixels, the rectangle still lies on the drawn line
    ds = JacquardDataset(tmp_path, image_size=300, input="rgb")
    item = ds[0]
    img = (item["image"][0].numpy() * 255).astype(np.uint8)
    g = item["grasps"].numpy().astype(np.float64)
    np.testing.assert_allclose(g[0, 3:], np.array([220, 40]) * 300 / 1024, rtol=1e-6)
    c = rect_to_corners(g)[0]
    assert on_line_fraction(img, (c[0] + c[3]) / 2 * 0.98 + (c[1] + c[2]) / 2 * 0.02,
                            (c[1] + c[2]) / 2 * 0.98 + (c[0] + c[3]) / 2 * 0.02) > 0.9


@pytest.mark.parametrize("theta", [-90.0, -67.5, -10.0, 0.0, 45.0, 89.0, 90.0])
def test_grasp_lines_round_trip(tmp_path, theta):
    f = tmp_path / "0_x_grasps.txt"
    f.write_text(f"512.5;300.25;{theta};61.0;20.0\n")
    r = read_jacquard_grasps(f)
    write_jacquard_grasps(tmp_path / "back.txt", r)
    x, y, t, w, j = map(float, (tmp_path / "back.txt").read_text().strip().split(";"))
    assert (x, y, w, j) == (512.5, 300.25, 61.0, 20.0)
    assert abs((t - theta + 90) % 180 - 90) < 1e-3 and -90 < t <= 90   # same line (theta mod 180)


# ------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------
def test_dataset_reads_objects_from_folders_and_rescales(jacquard):
    ds = JacquardDataset(jacquard, image_size=128, input="rgbd")
    assert len(ds) == 8 and sorted(set(ds.object_ids)) == sorted(OBJECTS)
    assert all(sid.endswith("_" + obj) for sid, obj in zip(ds.ids, ds.object_ids))
    item = ds[0]
    assert item["image"].shape == (4, 128, 128) and item["image"][0].min() > 0
    raw = read_jacquard_grasps(ds.samples[0]["path"])
    back = grasps_to_source(item["grasps"].numpy(), item["meta"]["affine"])
    np.testing.assert_allclose(back, raw[: len(back)], atol=1e-3)
    # the whole image is seen, so there is no crop to centre: crop=grasps gives the same sample
    assert torch.equal(JacquardDataset(jacquard, image_size=128, input="rgbd", crop="grasps")[0]["image"], item["image"])


def test_corrupt_files_are_clear_errors(jacquard, tmp_path):
    import shutil

    root = tmp_path / "j"
    shutil.copytree(jacquard, root)
    folder = root / "Jacquard_Dataset_0" / OBJECTS[1]
    g = folder / f"0_{OBJECTS[1]}_grasps.txt"
    text = g.read_text().splitlines()
    g.write_text("\n".join(text[:2] + ["1;2;3;4"] + text[2:]) + "\n")
    with pytest.raises(DataError, match=rf"0_{OBJECTS[1]}_grasps\.txt:3: expected 'x;y;theta;opening;jaw'"):
        JacquardDataset(root)
    g.write_text("\n".join(text[:2] + ["nan;2;3;4;5"] + text[2:]) + "\n")
    with pytest.warns(UserWarning, match=r"skipped 1 grasps with non-finite values"):
        ds = JacquardDataset(root)
    assert ds.skipped == {str(g): 1}
    (folder / f"1_{OBJECTS[1]}_perfect_depth.tiff").write_bytes(b"II*\x00" + b"\x00" * 40)
    with pytest.raises(DataError, match=r"1_4d5e6f_perfect_depth\.tiff: (not a readable image|corrupt TIFF header)"):
        ds[ds.ids.index(f"1_{OBJECTS[1]}")]
    (folder / f"0_{OBJECTS[1]}_RGB.png").unlink()
    with pytest.raises(DataError, match=r"0_4d5e6f_RGB\.png: RGB image not found"):
        JacquardDataset(root, input="rgb")


# ------------------------------------------------------------------------------------------------
# splits, predictions, CLI
# ------------------------------------------------------------------------------------------------
def test_object_split_keeps_each_object_in_one_part(jacquard, tmp_path):
    dm = PlanarGraspDataModule(source="jacquard", root=str(jacquard), image_size=64, batch_size=4, num_workers=0,
                               split="object", val_fraction=0.25, test_fraction=0.25, run_dir=str(tmp_path))
    dm.setup()
    objs = {k: set(d.object_ids) for k, d in dm.datasets.items()}
    assert {k: len(v) for k, v in objs.items()} == {"train": 2, "val": 1, "test": 1}
    assert set.union(*objs.values()) == set(OBJECTS) and sum(len(v) for v in objs.values()) == 4
    assert len(dm.datasets["train"]) == 4           # both images of each training object
    rec = json.loads((tmp_path / "split.json").read_text())
    assert rec["objects"]["test"] == sorted(objs["test"]) and rec["counts"] == {"train": 4, "val": 2, "test": 2}


def test_prediction_writer_maps_back_to_jacquard_pixels(jacquard, tmp_path):
    ds = JacquardDataset(jacquard, image_size=96, augment={"rotate": 90.0, "shift": 5.0})
    originals = [read_jacquard_grasps(s["path"]) for s in ds.samples[:3]]
    for train in (False, True):            # an augmented sample (rotated, scaled, shifted) maps back too
        ds.train = train
        torch.manual_seed(1)
        batch = collate_planar([ds[i] for i in range(3)])
        first = batch["grasps"][:, :1]     # "predict" the first ground-truth grasp left in each crop
        preds = torch.cat([first, torch.full((3, 1, 1), 0.9)], -1)
        out = tmp_path / f"pred{int(train)}"
        cb = JacquardPredictionWriter(out)
        cb.on_test_start(None, None)
        cb.on_test_batch_end(None, None, {"grasps": preds}, batch, 0)
        for b, sid in enumerate(batch["meta"]["id"]):
            lines = (out / f"{sid}_grasps.txt").read_text().splitlines()
            assert len(lines) == 1
            back = np.array(list(map(float, lines[0].split(";"))))
            orig = originals[b]
            k = np.argmin(np.hypot(orig[:, 0] - back[0], orig[:, 1] - back[1]))
            theta = -math.degrees(orig[k, 2])
            assert np.allclose(back[[0, 1, 3, 4]], orig[k, [0, 1, 3, 4]], atol=0.02)
            assert abs((back[2] - theta + 90) % 180 - 90) < 0.01


def test_fit_and_test_on_jacquard_with_object_split_and_jacquard_output(jacquard, tmp_path, capsys):
    from zoo.cli import main

    tiny = ["data=jacquard", f"data.root={jacquard}", "data.split=object", "data.val_fraction=0.25",
            "data.test_fraction=0.25", "trainer=debug", "callbacks=minimal", "logger=none", "data.num_workers=0",
            "data.image_size=64", "data.batch_size=2", "model.decoding.nms_window=5", "model.decoding.quality_threshold=0.0"]
    run = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["fit", *tiny, f"run_dir={run}"]) == 0, capsys.readouterr().err[-2000:]
        assert (run / "split.json").is_file()
        out = tmp_path / "preds"
        rc = main(["test", f"ckpt={run / 'checkpoints' / 'last.ckpt'}", *tiny, f"run_dir={tmp_path / 'test'}",
                   f"+jacquard_output={out}"])
    assert rc == 0, capsys.readouterr().err[-2000:]
    test_ids = json.loads((tmp_path / "test" / "split.json").read_text())["ids"]["test"]
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{i}_grasps.txt" for i in test_ids[:2])
    for p in out.iterdir():
        g = read_jacquard_grasps(p)
        assert ((g[:, :2] >= -50) & (g[:, :2] <= 306)).all()      # original (256-pixel) image coordinates
    # the data come from the run (Jacquard) unless told otherwise: on other data the writer is refused
    refused = tmp_path / "refused"
    assert main(["test", f"ckpt={run / 'checkpoints' / 'last.ckpt'}", "data=synthetic_planar", f"+jacquard_output={refused}"]) == 2
    assert "jacquard_output: writes Jacquard grasp files, needs data=jacquard" in capsys.readouterr().err
    assert not refused.exists()
