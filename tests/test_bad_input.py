"""Bad input everywhere it enters: random, truncated and corrupted files and arrays either give a
valid result, a clear error naming the file (``DataError``), or a counted skip — never a crash from
deep inside, a hang or a silent wrong answer (property-based, hypothesis)."""
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from zoo.errors import DataError

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

NUM = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
                st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "", "x", "1,5", "--1", "0x10"]),
                st.integers(-10_000, 10_000).map(str))


def _mutations(valid: bytes):
    """Valid content, truncated at a random byte, with a random byte span replaced, or random bytes."""
    return st.one_of(
        st.integers(0, len(valid)).map(lambda k: valid[:k]),
        st.tuples(st.integers(0, len(valid)), st.integers(0, 16), st.binary(max_size=16)).map(
            lambda t: valid[:t[0]] + t[2] + valid[t[0] + t[1]:]),
        st.binary(max_size=200),
    )


def _check(reader, content: bytes, suffix: str, validate) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"sample{suffix}"
        path.write_bytes(content)
        try:
            out = reader(path)
        except DataError as exc:
            assert path.name in str(exc), f"error does not name the file: {exc}"
            return
        validate(out)


def _finite_rects(out):
    rects = out[0] if isinstance(out, tuple) else out
    assert rects.ndim == 2 and rects.shape[1] == 5 and rects.dtype == np.float32
    assert np.isfinite(rects).all()                     # NaN groups are skipped and counted, never passed on


CORNELL = b"".join(f"{x:.2f} {y:.2f}\n".encode() for x, y in [(10, 10), (50, 12), (48, 30), (8, 28)] * 3)


@SETTINGS
@given(_mutations(CORNELL))
def test_cornell_rectangles_never_crash(content):
    from datamodules.planar.cornell import read_cornell_rectangles

    _check(lambda p: read_cornell_rectangles(p, return_skipped=True, warn=False), content, "cpos.txt", _finite_rects)


@SETTINGS
@given(st.lists(st.tuples(NUM, NUM), min_size=1, max_size=12))
def test_cornell_rectangles_with_odd_numbers(corners):
    from datamodules.planar.cornell import read_cornell_rectangles

    text = "".join(f"{x} {y}\n" for x, y in corners).encode()
    _check(lambda p: read_cornell_rectangles(p, return_skipped=True, warn=False), text, "cpos.txt", _finite_rects)


JACQUARD = b"120.5;80.2;-30.0;40.0;12.0\n100;90;15;35;10\n"


@SETTINGS
@given(_mutations(JACQUARD))
def test_jacquard_grasps_never_crash(content):
    from datamodules.planar.jacquard import read_jacquard_grasps

    _check(lambda p: read_jacquard_grasps(p, return_skipped=True, warn=False), content, "_grasps.txt", _finite_rects)


def _depth_ok(d):
    assert d.ndim == 2 and d.dtype == np.float32 and np.isfinite(d).all() and (d >= 0).all() and (d > 0).any()


@SETTINGS
@given(st.sampled_from([".npy", ".png", ".tiff"]), st.data())
def test_depth_images_never_crash(suffix, data):
    import io

    import cv2

    from datamodules.images import read_depth_image

    img = np.linspace(0.4, 0.7, 24 * 32, dtype=np.float32).reshape(24, 32)
    if suffix == ".npy":
        buf = io.BytesIO()
        np.save(buf, img)
        valid = buf.getvalue()
    else:
        valid = cv2.imencode(suffix, (img * 1000).astype(np.uint16) if suffix == ".png" else img)[1].tobytes()
    _check(read_depth_image, data.draw(_mutations(valid)), suffix, _depth_ok)


@SETTINGS
@given(st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=0, max_size=30).map(lambda v: np.array(v, np.float32)),
    st.sampled_from([np.zeros((0, 5)), np.full((4, 4), np.nan), np.full((3, 3), -1.0), np.array(["a", "b"]),
                     np.zeros((2, 3, 4)), np.ones((5, 5), np.complex64)]),
))
def test_depth_arrays_in_npy_files(arr):
    import io

    from datamodules.images import read_depth_image

    buf = io.BytesIO()
    np.save(buf, arr)
    _check(read_depth_image, buf.getvalue(), ".npy", _depth_ok)


@SETTINGS
@given(st.text(max_size=60))
def test_taskgrasp_annotation_lines(line):
    from datamodules.tog.taskgrasp import parse_annotation

    try:
        obj, gid, task, label = parse_annotation(line, where="task2_results.txt:7")
    except DataError as exc:
        assert "task2_results.txt:7" in str(exc)
        return
    assert label in (1, 0, -1, -2) and isinstance(gid, int) and obj and task


OFF = b"OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n"


@SETTINGS
@given(_mutations(OFF))
def test_off_meshes_never_crash(content):
    from datamodules.objects import read_off

    def ok(out):
        v, f = out
        assert v.ndim == 2 and v.shape[1] == 3 and np.isfinite(v).all()
        assert f.ndim == 2 and f.shape[1] == 3 and (f.size == 0 or (f.min() >= 0 and f.max() < len(v)))

    _check(read_off, content, ".off", ok)


PCD = (b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\n"
       b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n0 0 0\n1 0 0\n0 1 0.5\n")


@SETTINGS
@given(_mutations(PCD))
def test_pcd_clouds_never_crash(content):
    from datamodules.objects import read_pcd

    def ok(p):
        assert p.ndim == 2 and p.shape[1] == 3        # NaN rows are kept here and counted by the dataset

    _check(read_pcd, content, ".pcd", ok)


@SETTINGS
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), min_size=0, max_size=40),
       st.sampled_from([None, "nan", "inf"]))
def test_good_descriptor_bad_clouds(points, poison):
    from zoo.ortho import good_descriptor

    pts = np.array(points, np.float64).reshape(-1, 3)
    if poison and len(pts):
        pts[0, 0] = float(poison)
    try:
        d = good_descriptor(pts, bins=5)
    except DataError as exc:
        assert "point" in str(exc).lower()
        return
    assert d.shape == (75,) and np.isfinite(d).all() and abs(d.sum() - 3.0) < 1e-6


RECT = st.tuples(*[st.floats(allow_nan=True, allow_infinity=True, width=32)] * 5)


@SETTINGS
@given(RECT, RECT)
def test_rect_iou_is_in_unit_interval_or_nan(a, b):
    from zoo.geometry import rect_iou, rect_match

    iou = float(rect_iou(torch.tensor(a), torch.tensor(b)))
    assert math.isnan(iou) or 0.0 <= iou <= 1.0 + 1e-6
    if not all(map(math.isfinite, a + b)):
        assert not rect_match(torch.tensor(a), torch.tensor(b)[None])   # a NaN rectangle never matches


@SETTINGS
@given(st.sampled_from(["nan", "inf", "-inf", "zeros", "const"]), st.integers(1, 6))
def test_decoding_poisoned_maps_gives_finite_or_no_grasps(poison, n):
    from zoo.planar.decode import decode_grasps

    g = torch.Generator().manual_seed(0)
    q = torch.rand(2, 40, 40, generator=g)
    if poison == "zeros":
        q.zero_()
    elif poison == "const":
        q.fill_(0.7)
    else:
        q[0, 5:15, 5:15] = float(poison)
    ang = torch.rand(2, 40, 40, generator=g) - 0.5
    wid = torch.rand(2, 40, 40, generator=g) * 30
    rows = decode_grasps(q, ang, wid, n=n, window=5, threshold=0.2)
    assert rows.shape == (2, n, 6)
    found = ~torch.isnan(rows).all(-1)
    assert torch.isfinite(rows[found]).all()              # a returned grasp is finite; missing ones are NaN rows
    if poison == "zeros":
        assert not found.any()


@pytest.mark.parametrize("verb, args, key", [
    ("fit", ["model=gaussian_gcnn", "model.targets.sigma_q=-0.1"], "model.targets.sigma_q"),
    ("fit", ["model=gaussian_gcnn", "model.sigma_q=-0.1"], "model.targets.sigma_q"),      # flat key of earlier versions
    ("fit", ["model=gaussian_gcnn", "model.targets.sigma_a=nan"], "model.targets.sigma_a"),
    ("fit", ["model=gaussian_gcnn", "model.angle_bins=0"], "model.angle_bins"),
    ("fit", ["model=ggcnn", "model.decoding.nms_window=0"], "model.decoding.nms_window"),
    ("fit", ["model=nosuch"], "model"),
    ("fit", ["data.batch_size=0"], "data.batch_size"),
    ("fit", ["model=tog_v2", "data=synthetic_tog", "model.affordance.weight=-1"], "model.affordance.weight"),
    ("fit", ["model=tog_v2", "data=synthetic_tog", "model.affordance_weight=-1"], "model.affordance.weight"),
    ("classify", ["objects.n_per_class=2", "model.k=99"], "model.k"),
    ("classify", ["model.bins=0"], "model.bins"),
])
def test_out_of_range_config_values_are_refused_at_start_naming_the_key(tmp_path, capsys, verb, args, key):
    from zoo.cli import main

    assert main([verb, *args, f"runs_root={tmp_path}"] if verb == "fit" else [verb, *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    assert not any(tmp_path.iterdir())                   # refused before any run directory was made
