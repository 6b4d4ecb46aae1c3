"""Tests for the procedural planar-grasp scene generator and its Cornell-format writer."""
from __future__ import annotations

import csv
import json
import math
import re

import cv2
import numpy as np
import pytest

from datamodules.planar import synthetic as sp
from grasp_probes import lookup, raised_along_opening
from datamodules.geometry.tabletop import Camera
from datamodules.planar.synthetic import (
    CORNELL_SIZE,
    SHAPES,
    SyntheticPlanarGenerator,
    make_cornell_dataset,
    write_cornell_sample,
)

rect_from_corners = sp.rect_from_corners
SMALL = (120, 160)


def _finger_ends(r: np.ndarray) -> np.ndarray:
    """(G, 5) -> (G, 2, 2): the two ends of the opening, (x, y)."""
    ax = np.stack([np.cos(r[:, 2]), -np.sin(r[:, 2])], -1)
    return r[:, None, :2] + np.array([-0.5, 0.5])[None, :, None] * r[:, 3, None, None] * ax[:, None]


@pytest.fixture(scope="module")
def gen():
    return SyntheticPlanarGenerator(size=SMALL, seed=7)


@pytest.fixture(scope="module")
def samples(gen):
    return [gen.sample(i) for i in range(30)]


# ----------------------------------------------------------------------------- determinism
def test_same_seed_and_index_give_identical_samples():
    a = SyntheticPlanarGenerator(size=SMALL, seed=11)
    b = SyntheticPlanarGenerator(size=SMALL, seed=11)
    b.sample(3), b.sample(0)  # call order must not matter
    sa, sb = a.sample(5), b.sample(5)
    assert sa.keys() == sb.keys()
    for k in sa:
        if isinstance(sa[k], np.ndarray):
            assert sa[k].dtype == sb[k].dtype
            np.testing.assert_array_equal(sa[k], sb[k], err_msg=k)
        else:
            assert sa[k] == sb[k]
    np.testing.assert_array_equal(a.sample(5)["depth"], sa["depth"])  # repeated call


def test_different_index_or_seed_differ():
    g = SyntheticPlanarGenerator(size=SMALL, seed=11)
    d0, d1 = g.sample(0)["depth"], g.sample(1)["depth"]
    assert not np.array_equal(d0, d1)
    other = SyntheticPlanarGenerator(size=SMALL, seed=12).sample(0)["depth"]
    assert not np.array_equal(d0, other)


# ----------------------------------------------------------------------------- contract
def test_sample_contract(gen, samples):
    H, W = SMALL
    h = gen.camera_height
    for s in samples:
        d, rgb, m, g, n = s["depth"], s["rgb"], s["mask"], s["grasps"], s["negatives"]
        assert d.dtype == np.float32 and d.shape == (H, W)
        assert rgb.dtype == np.uint8 and rgb.shape == (H, W, 3)
        assert m.dtype == np.int16 and m.shape == (H, W)
        assert g.dtype == np.float32 and g.ndim == 2 and g.shape[1] == 5 and len(g) >= 1
        assert n.dtype == np.float32 and n.ndim == 2 and n.shape[1] == 5
        assert isinstance(s["shapes"], list) and 1 <= len(s["shapes"]) <= 3
        assert set(s["shapes"]) <= set(SHAPES)
        assert m.min() == 0 and m.max() == len(s["shapes"])
        assert set(np.unique(m)) == set(range(len(s["shapes"]) + 1))
        assert s["grasp_object"].shape == (len(g),)
        assert (d == 0).any(), "missing-depth holes are marked 0"
        valid = d[d > 0]
        assert valid.min() > h - 0.125 and valid.max() < h * 1.05
        table = d[(m == 0) & (d > 0)]
        assert abs(float(np.median(table)) - h) < 0.01
        for k in range(1, len(s["shapes"]) + 1):  # objects (>= 1.5 cm tall) are closer
            assert np.percentile(d[(m == k) & (d > 0)], 10) < h - 0.01
        for r in (g, n):
            assert np.isfinite(r).all()
            assert (r[:, 2] >= -math.pi / 2).all() and (r[:, 2] < math.pi / 2).all()
            assert (r[:, 3] > 0).all() and (r[:, 4] > 0).all()
        assert (g[:, 3] <= gen.max_opening_px).all()
        assert (g[:, 4] >= gen.jaw_range_px[0] - 1e-4).all() and (g[:, 4] <= gen.jaw_range_px[1] + 1e-4).all()
    counts = [len(s["grasps"]) / len(s["shapes"]) for s in samples]
    assert 3 <= np.mean(counts) <= 25
    assert sum(len(s["negatives"]) for s in samples) >= 2 * len(samples)


def test_camera_matches_size_and_fov(gen):
    cam = gen.camera
    assert isinstance(cam, Camera)
    H, W = SMALL
    assert cam.fx == pytest.approx(W * gen.camera_height / gen.fov_metres)
    assert cam.fy == pytest.approx(cam.fx)
    assert (cam.cx, cam.cy) == pytest.approx(((W - 1) / 2, (H - 1) / 2))
    assert cam.height == gen.camera_height
    # the image spans fov_metres of table across its width
    assert W * cam.height / cam.fx == pytest.approx(gen.fov_metres)


def test_grasps_lie_on_objects(samples):
    for s in samples:
        g, m, oid = s["grasps"], s["mask"], s["grasp_object"].astype(int)
        centre = lookup(m, g[:, :2])
        assert (centre > 0).all()
        np.testing.assert_array_equal(centre, oid)
        ends = _finger_ends(g.astype(np.float64))
        assert ((ends >= -0.5) & (ends <= np.array([m.shape[1], m.shape[0]]) - 0.5)).all()
        at = lookup(m, ends)
        assert ((at == 0) | (at == oid[:, None])).all(), "a finger lands on another object"


def test_every_shape_has_grasps_across_its_parts():
    """Noise-free, flat table: the part between the fingers is as thick as width - 2 margin."""
    for name in SHAPES:
        g = SyntheticPlanarGenerator(size=(200, 200), shapes=(name,), max_objects=1, noise_std=0.0,
                                     hole_prob=0.0, hole_blobs=(0, 0), tilt=0.0, seed=3)
        n_total = 0
        for i in range(6):
            s = g.sample(i)
            assert s["shapes"] == [name]
            assert (s["depth"] > 0).all()
            height = g.camera_height - s["depth"].astype(np.float64)
            r = s["grasps"].astype(np.float64)
            n_total += len(r)
            for cx, cy, a, w, _ in r:
                high = raised_along_opening(height, cx, cy, a, w)
                assert not high[0] and not high[-1], f"{name}: a finger touches the grasped part"
                mid = len(high) // 2
                lo, hi = mid, mid
                while lo > 0 and high[lo - 1]:
                    lo -= 1
                while hi < len(high) - 1 and high[hi + 1]:
                    hi += 1
                thickness = (hi - lo + 1) * 0.25
                assert thickness == pytest.approx(w - 2 * g.margin_px, abs=2.5), name
        assert n_total >= 4 * 6 * 0.5, f"{name}: too few grasps ({n_total})"


def test_widths_respect_max_opening():
    g = SyntheticPlanarGenerator(size=(200, 200), max_opening_px=45, seed=5)
    for i in range(15):
        s = g.sample(i)
        assert len(s["grasps"]) >= 1
        assert (s["grasps"][:, 3] <= 45).all()


def test_holes_can_be_disabled_and_noise_is_gaussian():
    g = SyntheticPlanarGenerator(size=SMALL, hole_prob=0.0, hole_blobs=(0, 0), tilt=0.0, noise_std=0.002, seed=1)
    s = g.sample(0)
    assert (s["depth"] > 0).all()
    table = s["depth"][s["mask"] == 0] - g.camera_height
    assert abs(table.mean()) < 3e-4 and table.std() == pytest.approx(0.002, rel=0.1)
    g0 = SyntheticPlanarGenerator(size=SMALL, hole_prob=0.0, hole_blobs=(0, 0), tilt=0.0, noise_std=0.0)
    s0 = g0.sample(0)
    np.testing.assert_allclose(s0["depth"][s0["mask"] == 0], g0.camera_height, rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(size=(0, 300)), "size"),
        (dict(size=(300,)), "size"),
        (dict(size=-5), "size"),
        (dict(min_objects=3, max_objects=2), "min_objects"),
        (dict(min_objects=0), "min_objects"),
        (dict(shapes=("box", "pyramid")), "pyramid"),
        (dict(shapes=()), "shapes"),
        (dict(noise_std=-0.1), "noise_std"),
        (dict(hole_prob=1.5), "hole_prob"),
        (dict(camera_height=0), "camera_height"),
        (dict(fov_metres=-1.0), "fov_metres"),
        (dict(max_opening_px=10, margin_px=6), "max_opening_px"),
        (dict(margin_px=-1), "margin_px"),
        (dict(jaw_ratio=0), "jaw_ratio"),
        (dict(seed=-1), "seed"),
        (dict(hole_blobs=(3, 1)), "hole_blobs"),
    ],
)
def test_bad_arguments_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SyntheticPlanarGenerator(**kwargs)


def test_bad_index_raises(gen):
    with pytest.raises(ValueError, match="index"):
        gen.sample(-1)


# ----------------------------------------------------------------------------- Cornell writer
def _read_pcd(path):
    with open(path) as f:
        header = [next(f).rstrip("\n") for _ in range(9)]
    data = np.loadtxt(path, skiprows=9, ndmin=2)
    return header, data


def test_cornell_writer_files_and_contents(tmp_path):
    g = SyntheticPlanarGenerator(size=(96, 128), seed=2)
    ids = make_cornell_dataset(tmp_path, 2, g, start=199, progress=False)
    assert ids == ["pcd0199", "pcd0200"]
    for stem, folder in (("pcd0199", "01"), ("pcd0200", "02")):
        for suffix in ("r.png", ".txt", "cpos.txt", "cneg.txt", "d.tiff"):
            assert (tmp_path / folder / f"{stem}{suffix}").is_file(), stem + suffix

    meta = json.loads((tmp_path / "camera.json").read_text())
    cam = Camera(**{k: meta[k] for k in ("fx", "fy", "cx", "cy", "height")})
    assert cam == g.camera and (meta["image_width"], meta["image_height"]) == (128, 96)
    with open(tmp_path / "objects.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["image_id"] for r in rows] == ids and [r["object_id"] for r in rows] == ["0", "1"]

    for i, (stem, folder) in enumerate((("pcd0199", "01"), ("pcd0200", "02"))):
        s = g.sample(i)
        d = s["depth"]
        H, W = d.shape
        base = tmp_path / folder / stem

        bgr = cv2.imread(f"{base}r.png", cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), s["rgb"])

        header, pts = _read_pcd(f"{base}.txt")
        n = int((d > 0).sum())
        assert header == [
            "# .PCD v.7 - Point Cloud Data file format",
            "FIELDS x y z rgb index",
            "SIZE 4 4 4 4 4",
            "TYPE F F F F U",
            "COUNT 1 1 1 1 1",
            f"WIDTH {n}",
            "HEIGHT 1",
            f"POINTS {n}",
            "DATA ascii",
        ]
        assert pts.shape == (n, 5)
        index = pts[:, 4].astype(int)
        rows_, cols = index // W, index % W
        assert len(np.unique(index)) == n and (d[rows_, cols] > 0).all()
        z = d[rows_, cols].astype(np.float64)
        np.testing.assert_allclose(pts[:, 2] / 1000, z, atol=2e-6)
        xn, yn = (cols - cam.cx) / cam.fx, (rows_ - cam.cy) / cam.fy
        np.testing.assert_allclose(pts[:, 0] / 1000, xn * z, atol=2e-6)
        np.testing.assert_allclose(pts[:, 1] / 1000, yn * z, atol=2e-6)
        # Euclidean distance (what GG-CNN-style readers take as depth) = z-depth along the ray
        dist = np.sqrt((pts[:, :3] ** 2).sum(1)) / 1000
        np.testing.assert_allclose(dist, z * np.sqrt(1 + xn ** 2 + yn ** 2), atol=3e-6)
        centre = (np.abs(xn) < 0.02) & (np.abs(yn) < 0.02)
        assert np.abs(dist[centre] - z[centre]).max() < 3 * g.noise_std  # near the axis: same
        packed = pts[:, 3].astype(np.int64)
        rgb = np.stack([packed >> 16 & 255, packed >> 8 & 255, packed & 255], -1)
        np.testing.assert_array_equal(rgb, s["rgb"][rows_, cols])

        for suffix, key in (("cpos", "grasps"), ("cneg", "negatives")):
            c = np.loadtxt(f"{base}{suffix}.txt", ndmin=2).reshape(-1, 4, 2)
            back = rect_from_corners(c)
            ref = s[key].astype(np.float64)
            assert back.shape == ref.shape
            np.testing.assert_allclose(back[:, [0, 1, 3, 4]], ref[:, [0, 1, 3, 4]], atol=0.02)
            da = np.abs(sp.wrap_angle(back[:, 2] - ref[:, 2]))
            assert (da < 2e-3).all()

        tiff = cv2.imread(f"{base}d.tiff", cv2.IMREAD_UNCHANGED)
        assert tiff.dtype == np.float32 and tiff.shape == (H, W)
        assert (tiff > 0).all() and np.isfinite(tiff).all()
        dist = np.sqrt((g.camera.backproject(d) ** 2).sum(-1))        # the distance per pixel
        np.testing.assert_allclose(tiff[d > 0], dist[d > 0], atol=2e-6)
        holes = d == 0
        assert tiff[holes].min() > g.camera_height - 0.13 and tiff[holes].max() < g.camera_height * 1.1  # distance: up to ~5% past z at the corners


def test_write_cornell_sample_single(tmp_path):
    g = SyntheticPlanarGenerator(size=(48, 64), seed=4)
    s = g.sample(0)
    assert write_cornell_sample(tmp_path, 1034, s, g.camera) == "pcd1034"
    assert (tmp_path / "10" / "pcd1034cpos.txt").is_file()
    assert len((tmp_path / "10" / "pcd1034cpos.txt").read_text().splitlines()) == 4 * len(s["grasps"])


def test_cornell_dataset_workers_write_the_same_files(tmp_path):
    g = SyntheticPlanarGenerator(size=(48, 64), seed=6)
    a = make_cornell_dataset(tmp_path / "a", 3, g, progress=False)
    b = make_cornell_dataset(tmp_path / "b", 3, g, progress=False, workers=2)
    assert a == b == ["pcd0100", "pcd0101", "pcd0102"]
    for stem in a:
        for suffix in (".txt", "cpos.txt", "cneg.txt"):
            assert (tmp_path / "a" / "01" / f"{stem}{suffix}").read_text() == \
                (tmp_path / "b" / "01" / f"{stem}{suffix}").read_text()


def test_cornell_size_constant():
    assert CORNELL_SIZE == (480, 640)  # (H, W) of Cornell's 640 x 480 images


def test_cornell_writer_depth_kinds(tmp_path):
    g = SyntheticPlanarGenerator(size=(64, 80), seed=4)
    s = g.sample(0)
    for kind in ("distance", "z"):
        write_cornell_sample(tmp_path / kind, 100, s, g.camera, depth_kind=kind)
    z = cv2.imread(str(tmp_path / "z" / "01" / "pcd0100d.tiff"), cv2.IMREAD_UNCHANGED)
    dist = cv2.imread(str(tmp_path / "distance" / "01" / "pcd0100d.tiff"), cv2.IMREAD_UNCHANGED)
    valid = s["depth"] > 0
    np.testing.assert_array_equal(z[valid], s["depth"][valid])
    assert (dist[valid] >= z[valid] - 1e-6).all() and (dist[valid] > z[valid]).any()
    with pytest.raises(ValueError, match="depth_kind"):
        write_cornell_sample(tmp_path / "bad", 100, s, g.camera, depth_kind="disparity")


def test_draw_shape_is_the_public_shape_draw():
    from datamodules.geometry.shapes import EXTRA_SHAPES, draw_shape

    for name in SHAPES + EXTRA_SHAPES:
        a = draw_shape(name, np.random.default_rng([3, 1]), 0.006)
        b = draw_shape(name, np.random.default_rng([3, 1]), 0.006)
        assert a.name == name and vars(a) == vars(b)                   # a pure function of the stream
        assert 0 < a.top < 0.2 and a.radius > 0
    thick = draw_shape("box", np.random.default_rng(0), min_part=0.05)
    assert thick.Wd >= 0.05                                            # min_part bounds the thinnest part
    with pytest.raises(ValueError, match="unknown shape 'torus'.*box"):
        draw_shape("torus", np.random.default_rng(0))


# ----------------------------------------------------------------------------- compact clouds, size estimate
def test_binary_and_depth_only_clouds_are_smaller_and_read_as_the_ascii_one(tmp_path):
    from datamodules.planar.cornell import CornellDataset, pcd_to_depth, read_pcd
    from datamodules.planar.synthetic import estimate_cornell_bytes

    g = SyntheticPlanarGenerator(size=(96, 128), seed=4)
    written = {}
    for cloud in ("ascii", "binary", "none"):
        make_cornell_dataset(tmp_path / cloud, 2, g, progress=False, cloud=cloud)
        written[cloud] = sum(p.stat().st_size for p in (tmp_path / cloud).rglob("pcd*"))
        estimate = estimate_cornell_bytes(2, g, cloud)
        assert abs(estimate - written[cloud]) < 0.15 * written[cloud], (cloud, estimate, written[cloud])
    assert not list((tmp_path / "none").rglob("pcd????.txt"))         # depth-only: no cloud files
    assert written["none"] < written["binary"] < written["ascii"]
    clouds = {c: (tmp_path / c / "01" / "pcd0100.txt").stat().st_size for c in ("ascii", "binary")}
    points = int((g.sample(0)["depth"] > 0).sum())
    assert clouds["binary"] < 300 + 20 * points and clouds["ascii"] > 1.8 * clouds["binary"]   # 20 bytes a point
    fa, a, _ = read_pcd(tmp_path / "ascii" / "01" / "pcd0100.txt")
    fb, b, _ = read_pcd(tmp_path / "binary" / "01" / "pcd0100.txt")
    assert fa == fb == ["x", "y", "z", "rgb", "index"] and a.shape == b.shape
    np.testing.assert_allclose(b[:, :3], a[:, :3], atol=1e-3)      # ASCII keeps 3 decimals of a millimetre
    np.testing.assert_array_equal(b[:, 3:], a[:, 3:])               # colour and pixel index exactly
    np.testing.assert_allclose(pcd_to_depth(tmp_path / "binary" / "01" / "pcd0100.txt", (96, 128)),
                               pcd_to_depth(tmp_path / "ascii" / "01" / "pcd0100.txt", (96, 128)), atol=1e-5)
    for cloud in ("binary", "none"):        # the Cornell reader reads every layout the writer writes
        ds = CornellDataset(tmp_path / cloud, image_size=64)
        np.testing.assert_array_equal(ds[1]["image"], CornellDataset(tmp_path / "ascii", image_size=64)[1]["image"])


def test_data_make_prints_the_size_and_refuses_above_the_limit_without_yes(tmp_path):
    from test_run_errors import cli, one_error_line

    out = tmp_path / "big"
    res = cli("data", "make", "synthetic_planar", "--out", out, "--n", 500, "--cloud", "ascii")
    one_error_line(res, "data", "--n", "--yes", "GB")
    size = re.search(r"about ([0-9.]+) GB", res.stdout)                    # 500 Cornell-sized ASCII images: 12-14 MB each
    assert size and 5.0 <= float(size.group(1)) <= 8.0, res.stdout
    assert not out.exists()
    res = cli("data", "make", "synthetic_planar", "--out", out, "--n", 2, "--size", "64x48")
    assert res.returncode == 0, res.stderr
    assert "about" in res.stdout and "binary point clouds" in res.stdout
    assert (out / "01" / "pcd0100.txt").read_bytes().split(b"\n")[8] == b"DATA binary"
