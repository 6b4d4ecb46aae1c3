"""Grasp-rectangle geometry: corners, exact IoU, angle difference, rectangle matching."""
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from zoo.geometry import (
    angle_difference,
    rect_from_corners,
    rect_iou,
    rect_match,
    rect_match_batch,
    rect_to_corners,
    wrap_angle,
)

NAN = float("nan")


def _random_rects(rng, shape):
    n = int(np.prod(shape))
    r = np.stack([rng.uniform(0, 300, n), rng.uniform(0, 300, n), rng.uniform(-math.pi / 2, math.pi / 2, n),
                  rng.uniform(1, 80, n), rng.uniform(1, 40, n)], -1)
    return r.reshape(*shape, 5)


def _shift(r, along_axis=0.0, along_jaw=0.0):
    """Move rectangle(s) by the given distances along their own grasp axis and jaw."""
    r = np.array(r, dtype=np.float64, copy=True)
    a = r[..., 2]
    r[..., 0] += along_axis * np.cos(a) + along_jaw * np.sin(a)
    r[..., 1] += -along_axis * np.sin(a) + along_jaw * np.cos(a)
    return r


def _raster_iou(a, b, n=400):
    """IoU estimated on an n x n grid of cell centres over the union bounding box."""
    ca, cb = rect_to_corners(a), rect_to_corners(b)
    pts = np.concatenate([ca, cb])
    lo, hi = pts.min(0), pts.max(0)
    xs = lo[0] + (np.arange(n) + 0.5) * (hi[0] - lo[0]) / n
    ys = lo[1] + (np.arange(n) + 0.5) * (hi[1] - lo[1]) / n
    gx, gy = np.meshgrid(xs, ys)

    def inside(r):
        cx, cy, ang, w, j = r
        ux, uy = math.cos(ang), -math.sin(ang)
        px, py = gx - cx, gy - cy
        return (np.abs(px * ux + py * uy) <= w / 2) & (np.abs(-px * uy + py * ux) <= j / 2)

    ia, ib = inside(a), inside(b)
    union = (ia | ib).sum()
    return (ia & ib).sum() / union if union else 0.0


def _box_rect(x0, x1, y0, y1, frame_angle, quarter_turns, origin=(320.0, 240.0), scale=7.0):
    """The box [x0, x1] x [y0, y1] of a rotated frame, as a rectangle row.

    ``quarter_turns`` describes the same box with its angle turned by k * 90 degrees (and width
    and jaw swapped for odd k), which must not change any IoU.
    """
    cx, cy = (x0 + x1) / 2 * scale, (y0 + y1) / 2 * scale
    w, j = (x1 - x0) * scale, (y1 - y0) * scale
    # frame axes in pixels (y down): u = (cos, -sin), v = (sin, cos)
    px = origin[0] + cx * math.cos(frame_angle) + cy * math.sin(frame_angle)
    py = origin[1] - cx * math.sin(frame_angle) + cy * math.cos(frame_angle)
    if quarter_turns % 2:
        w, j = j, w
    return np.array([px, py, wrap_angle(frame_angle + quarter_turns * math.pi / 2), w, j])


def _box_iou(a, b):
    ix = max(0.0, min(a[1], b[1]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[2], b[2]))
    inter = ix * iy
    area_a, area_b = (a[1] - a[0]) * (a[3] - a[2]), (b[1] - b[0]) * (b[3] - b[2])
    if area_a == 0 or area_b == 0:
        return 0.0
    return inter / (area_a + area_b - inter)


# ------------------------------------------------------------------------------------------
# corners
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", [(5,), (7, 5), (2, 3, 5)])
@pytest.mark.parametrize("kind", ["numpy", "torch"])
def test_corners_round_trip(shape, kind):
    rng = np.random.default_rng(0)
    r = _random_rects(rng, shape[:-1])
    x = torch.as_tensor(r) if kind == "torch" else r
    c = rect_to_corners(x)
    assert type(c) is type(x) and tuple(c.shape) == shape[:-1] + (4, 2)
    back = rect_from_corners(c)
    assert type(back) is type(x) and tuple(back.shape) == shape
    back = np.asarray(back)
    np.testing.assert_allclose(back[..., [0, 1, 3, 4]], r[..., [0, 1, 3, 4]], atol=1e-9)
    assert np.all(angle_difference(back[..., 2], r[..., 2]) < 1e-9)


def test_corner_layout():
    c = rect_to_corners(np.array([10.0, 20.0, math.pi / 2, 8.0, 2.0]))
    # angle pi/2 on screen points up, i.e. -y in pixels; corner 0 -> 1 is the grasp axis
    np.testing.assert_allclose(c[1] - c[0], [0.0, -8.0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c[2] - c[1]), 2.0)
    np.testing.assert_allclose(c.mean(0), [10.0, 20.0])


def test_corners_keep_torch_dtype():
    r = torch.tensor([[1.0, 2.0, 0.3, 4.0, 2.0]], dtype=torch.float32)
    assert rect_to_corners(r).dtype == torch.float32


# ------------------------------------------------------------------------------------------
# IoU: known values
# ------------------------------------------------------------------------------------------
R0 = np.array([120.0, 80.0, 0.4, 40.0, 20.0])


def test_identical():
    assert rect_iou(R0, R0) == pytest.approx(1.0, abs=1e-12)


def test_disjoint():
    assert rect_iou(R0, _shift(R0, along_axis=100.0)) == pytest.approx(0.0, abs=1e-12)
    assert rect_iou(R0, _shift(R0, along_jaw=20.0 + 1e-9)) == pytest.approx(0.0, abs=1e-12)
    far = np.array([5000.0, -3000.0, -1.0, 3.0, 7.0])
    assert rect_iou(R0, far) == 0.0


def test_touching_edge_is_zero():
    assert rect_iou(R0, _shift(R0, along_axis=40.0)) == pytest.approx(0.0, abs=1e-12)


def test_square_rotated_90_degrees():
    sq = np.array([50.0, 60.0, 0.25, 10.0, 10.0])
    rot = sq.copy()
    rot[2] = wrap_angle(sq[2] + math.pi / 2)
    assert rect_iou(sq, rot) == pytest.approx(1.0, abs=1e-12)


def test_rectangle_rotated_90_degrees_with_swapped_sides_is_the_same():
    rot = R0.copy()
    rot[2] = wrap_angle(R0[2] - math.pi / 2)
    rot[3], rot[4] = R0[4], R0[3]
    assert rect_iou(R0, rot) == pytest.approx(1.0, abs=1e-12)


def test_half_overlap_shift():
    assert rect_iou(R0, _shift(R0, along_axis=20.0)) == pytest.approx(1 / 3, abs=1e-12)
    assert rect_iou(R0, _shift(R0, along_jaw=-10.0)) == pytest.approx(1 / 3, abs=1e-12)


def test_contained():
    inner = R0.copy()
    inner[3:] = [10.0, 6.0]
    inner = _shift(inner, along_axis=7.0, along_jaw=-3.0)
    assert rect_iou(R0, inner) == pytest.approx(60.0 / 800.0, abs=1e-12)
    # sharing two sides with the big one (tucked into a corner)
    corner = R0.copy()
    corner[3:] = [10.0, 6.0]
    corner = _shift(corner, along_axis=15.0, along_jaw=7.0)
    assert rect_iou(R0, corner) == pytest.approx(60.0 / 800.0, abs=1e-12)
    assert rect_iou(corner, R0) == pytest.approx(60.0 / 800.0, abs=1e-12)


def test_square_vs_45_degree_square_is_an_octagon():
    # side 2: the intersection is a regular octagon of area 8 (sqrt 2 - 1), the IoU 1 / sqrt 2
    for base in (0.0, 0.3, -1.2):
        a = np.array([5.0, 5.0, base, 2.0, 2.0])
        b = np.array([5.0, 5.0, wrap_angle(base + math.pi / 4), 2.0, 2.0])
        assert rect_iou(a, b) == pytest.approx(1 / math.sqrt(2), abs=1e-12)


def test_cross_of_two_bars():
    # two 10 x 2 bars crossing at right angles: intersection 4, union 36
    a = np.array([0.0, 0.0, 0.7, 10.0, 2.0])
    b = np.array([0.0, 0.0, 0.7 - math.pi / 2, 10.0, 2.0])
    assert rect_iou(a, b) == pytest.approx(4.0 / 36.0, abs=1e-12)


def test_negative_sizes_mean_the_same_rectangle():
    neg = R0.copy()
    neg[3] = -neg[3]
    assert rect_iou(R0, neg) == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------------------------------
# IoU: degenerate inputs, NaN, types, shapes
# ------------------------------------------------------------------------------------------
def test_zero_area():
    flat = R0.copy()
    flat[4] = 0.0
    point = R0.copy()
    point[3:] = 0.0
    assert rect_iou(R0, flat) == 0.0
    assert rect_iou(flat, flat) == 0.0
    assert rect_iou(point, point) == 0.0


def test_nan_rows():
    a = np.stack([R0, R0])
    b = np.stack([R0, R0])
    b[1, 2] = NAN
    out = rect_iou(a, b)
    assert out[0] == pytest.approx(1.0) and np.isnan(out[1])
    for i in range(5):
        bad = R0.copy()
        bad[i] = NAN
        assert np.isnan(rect_iou(bad, R0)) and np.isnan(rect_iou(R0, bad))


def test_types_and_dtypes():
    out = rect_iou(R0, R0)
    assert isinstance(out, np.floating)
    assert isinstance(rect_iou(R0[None], R0[None]), np.ndarray)
    t32 = torch.tensor(R0, dtype=torch.float32)
    out = rect_iou(t32, t32)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32 and out.shape == ()
    out = rect_iou(torch.tensor(R0), torch.tensor(R0))
    assert out.dtype == torch.float64
    assert rect_iou(R0.tolist(), R0.tolist()) == pytest.approx(1.0)


def test_broadcasting():
    rng = np.random.default_rng(1)
    a, b = _random_rects(rng, (3, 1)), _random_rects(rng, (1, 4))
    out = rect_iou(a, b)
    assert out.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            assert out[i, j] == pytest.approx(rect_iou(a[i, 0], b[0, j]), abs=1e-14)
    assert rect_iou(R0, _random_rects(rng, (6,))).shape == (6,)
    assert rect_iou(torch.tensor(R0), torch.zeros(2, 3, 5, dtype=torch.float64)).shape == (2, 3)
    assert rect_iou(np.zeros((0, 5)), R0).shape == (0,)
    with pytest.raises(ValueError):
        rect_iou(np.zeros(4), R0)


def test_large_broadcast_is_chunked():
    rng = np.random.default_rng(2)
    a, b = _random_rects(rng, (300, 1)), _random_rects(rng, (1, 200))      # 60k pairs
    b[0, :, :2] = a[:200, 0, :2] + rng.normal(0, 10, (200, 2))
    out = rect_iou(torch.as_tensor(a), torch.as_tensor(b))
    assert out.shape == (300, 200) and (out > 0).sum() > 50
    for i in range(0, 300, 15):
        np.testing.assert_allclose(out[i].numpy(), rect_iou(a[i, 0], b[0]), atol=1e-14)


def test_symmetry():
    rng = np.random.default_rng(3)
    a = _random_rects(rng, (500,))
    b = _random_rects(rng, (500,))
    b[:, :2] = a[:, :2] + rng.normal(0, 20, (500, 2))
    ab, ba = rect_iou(a, b), rect_iou(b, a)
    assert (ab > 0).sum() > 100
    np.testing.assert_allclose(ab, ba, atol=1e-12)
    assert np.all((ab >= 0) & (ab <= 1))


def test_translation_and_rotation_invariance():
    rng = np.random.default_rng(4)
    a = _random_rects(rng, (200,))
    b = a.copy()
    b[:, :2] += rng.normal(0, 15, (200, 2))
    b[:, 2:] = _random_rects(rng, (200,))[:, 2:]
    ref = rect_iou(a, b)
    moved_a, moved_b = a.copy(), b.copy()
    moved_a[:, :2] += [1000.0, -500.0]
    moved_b[:, :2] += [1000.0, -500.0]
    np.testing.assert_allclose(rect_iou(moved_a, moved_b), ref, atol=1e-10)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    a=st.tuples(st.floats(0, 100), st.floats(0, 100), st.floats(-math.pi / 2, math.pi / 2),
                st.floats(5, 60), st.floats(5, 60)),
    b_off=st.tuples(st.floats(-40, 40), st.floats(-40, 40)),
    b_rest=st.tuples(st.floats(-math.pi / 2, math.pi / 2), st.floats(5, 60), st.floats(5, 60)),
)
def test_matches_rasterised_estimate(a, b_off, b_rest):
    a = np.array(a)
    b = np.array([a[0] + b_off[0], a[1] + b_off[1], *b_rest])
    exact = rect_iou(a, b)
    assert exact == pytest.approx(rect_iou(b, a), abs=1e-12)
    assert exact == pytest.approx(_raster_iou(a, b), abs=5e-3)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    boxes=st.lists(st.integers(-3, 3), min_size=8, max_size=8),
    frame=st.sampled_from([0.0, 0.3, -math.pi / 2, math.pi / 4, 1.1]),
    turns=st.tuples(st.integers(-2, 2), st.integers(-2, 2)),
)
def test_shared_edges_match_exact_box_iou(boxes, frame, turns):
    """Boxes on an integer grid of a common frame share edges and corners all the time."""
    x0, dx0, y0, dy0, x1, dx1, y1, dy1 = boxes
    ba = (x0, x0 + abs(dx0), y0, y0 + abs(dy0))
    bb = (x1, x1 + abs(dx1), y1, y1 + abs(dy1))
    ra, rb = _box_rect(*ba, frame, turns[0]), _box_rect(*bb, frame, turns[1])
    assert rect_iou(ra, rb) == pytest.approx(_box_iou(ba, bb), abs=1e-12)


def test_nearly_parallel_edges_are_stable():
    # tiny rotations of a long thin rectangle: the IoU is smooth and close to 1
    base = np.array([400.0, 300.0, 0.2, 90.0, 1.5])
    prev = 1.0
    for eps in (1e-15, 1e-12, 1e-9, 1e-6, 1e-3):
        b = base.copy()
        b[2] += eps
        iou = rect_iou(base, b)
        # the two halves lose slivers of total area ~ L = eps (w/2)^2 (up to O(eps j^2)), so
        # 1 - IoU = 2 L / (w j + L)
        assert iou <= prev + 1e-12
        lost = eps * 45.0 ** 2
        assert 1 - iou == pytest.approx(2 * lost / (90 * 1.5 + lost), rel=1e-3, abs=1e-12)
        prev = iou


# ------------------------------------------------------------------------------------------
# angles and matching
# ------------------------------------------------------------------------------------------
def test_angle_difference_wraps():
    assert angle_difference(math.pi / 2 - 0.01, -math.pi / 2 + 0.01) == pytest.approx(0.02)
    assert angle_difference(0.1, 0.1 + math.pi) == pytest.approx(0.0, abs=1e-12)
    assert angle_difference(0.0, math.pi / 2) == pytest.approx(math.pi / 2)
    t = angle_difference(torch.tensor([1.5]), torch.tensor([-1.5]))
    assert isinstance(t, torch.Tensor) and t.item() == pytest.approx(math.pi - 3.0)
    assert wrap_angle(math.pi / 2) == pytest.approx(-math.pi / 2)


def test_match_across_wrap():
    pred = np.array([100.0, 100.0, math.pi / 2 - 0.01, 30.0, 10.0])
    gt = np.array([100.0, 100.0, -math.pi / 2 + 0.01, 30.0, 10.0])
    assert rect_iou(pred, gt) > 0.9
    assert rect_match(pred, gt[None])
    assert rect_match(torch.as_tensor(pred), torch.as_tensor(gt[None]))


def _shift_for_iou(width, iou):
    """Shift along the axis that gives two equal rectangles the requested IoU."""
    return width * (1 - iou) / (1 + iou)


@pytest.mark.parametrize("target,expected", [(0.26, True), (0.24, False)])
def test_match_iou_threshold(target, expected):
    gt = np.array([60.0, 40.0, 0.3, 50.0, 20.0])
    pred = _shift(gt, along_axis=_shift_for_iou(50.0, target))
    assert rect_iou(pred, gt) == pytest.approx(target, abs=1e-12)
    assert rect_match(pred, gt[None]) is expected
    assert rect_match(pred, gt[None], iou=target - 0.005) is True
    assert rect_match(pred, gt[None], iou=target + 0.005) is False


@pytest.mark.parametrize("degrees,expected", [(29.0, True), (31.0, False), (-29.0, True), (-31.0, False)])
def test_match_angle_threshold(degrees, expected):
    gt = np.array([60.0, 40.0, -1.4, 20.0, 20.0])          # a square: IoU stays high when turned
    pred = gt.copy()
    pred[2] = wrap_angle(gt[2] + math.radians(degrees))
    assert rect_iou(pred, gt) > 0.5
    assert rect_match(pred, gt) is expected                 # a single (5,) gt is accepted too
    assert rect_match(pred, gt[None], angle=math.radians(35)) is True


def test_match_nan_and_empty():
    gts = np.stack([np.full(5, NAN), R0])
    assert rect_match(R0, gts) is True                       # NaN rows are ignored
    assert rect_match(R0, np.full((3, 5), NAN)) is False
    assert rect_match(R0, np.zeros((0, 5))) is False
    bad = R0.copy()
    bad[0] = NAN
    assert rect_match(bad, gts) is False
    partly_nan = R0.copy()
    partly_nan[4] = NAN
    assert rect_match(R0, partly_nan[None]) is False
    with pytest.raises(ValueError):
        rect_match(np.zeros((2, 5)), gts)


def test_match_any_of_many():
    gts = np.stack([_shift(R0, along_axis=200.0), R0, np.full(5, NAN)])
    assert rect_match(R0, gts)
    assert not rect_match(R0, gts[[0, 2]])


def test_match_batch():
    rng = np.random.default_rng(5)
    b, g = 64, 6
    gts = _random_rects(rng, (b, g))
    preds = gts[:, 0].copy()
    preds[:, :2] += rng.normal(0, 8, (b, 2))
    preds[:, 2] += rng.normal(0, 0.5, b)
    preds[:, 2] = wrap_angle(preds[:, 2])
    gts[rng.random((b, g)) < 0.3] = NAN
    preds[3] = NAN
    out = rect_match_batch(preds, gts)
    assert isinstance(out, np.ndarray) and out.dtype == bool and out.shape == (b,)
    ref = np.array([rect_match(preds[i], gts[i]) for i in range(b)])
    np.testing.assert_array_equal(out, ref)
    assert 0 < out.sum() < b and not out[3]
    t = rect_match_batch(torch.as_tensor(preds, dtype=torch.float32), torch.as_tensor(gts, dtype=torch.float32))
    assert isinstance(t, torch.Tensor) and t.dtype == torch.bool
    np.testing.assert_array_equal(t.numpy(), ref)
    assert rect_match_batch(preds, gts[:, :0]).sum() == 0
    with pytest.raises(ValueError):
        rect_match_batch(preds, gts[:10])


def _reference_iou(a, b, digits=50):
    """Textbook Sutherland–Hodgman clipping and shoelace area in 50-digit arithmetic."""
    mpmath = pytest.importorskip("mpmath")
    ctx = mpmath.mp.clone()
    ctx.dps = digits

    def corners(r):
        cx, cy, ang, w, j = (ctx.mpf(float(v)) for v in r)
        ux, uy = ctx.cos(ang), -ctx.sin(ang)
        hw, hj = abs(w) / 2, abs(j) / 2
        return [(cx + s * hw * ux - t * hj * uy, cy + s * hw * uy + t * hj * ux)
                for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]

    def area(p):
        return abs(sum(p[i][0] * p[i - 1][1] - p[i - 1][0] * p[i][1] for i in range(len(p)))) / 2

    pa, pb = corners(a), corners(b)
    poly = pa
    for k in range(4):
        (x0, y0), (x1, y1) = pb[k], pb[(k + 1) % 4]

        def side(p):
            return (x1 - x0) * (p[1] - y0) - (y1 - y0) * (p[0] - x0)

        out = []
        for i in range(len(poly)):
            p, q = poly[i], poly[(i + 1) % len(poly)]
            sp, sq = side(p), side(q)
            if sp >= 0:
                out.append(p)
            if (sp >= 0) != (sq >= 0):
                t = sp / (sp - sq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = out
        if not poly:
            return 0.0
    inter = area(poly) if len(poly) >= 3 else 0
    union = area(pa) + area(pb) - inter
    return float(inter / union) if union > 0 else 0.0


def test_agrees_with_high_precision_reference():
    rng = np.random.default_rng(6)
    base = _random_rects(rng, (12,))
    cases = []
    for r in base:
        other = _random_rects(rng, ())
        other[:2] = r[:2] + rng.normal(0, 15, 2)
        turned = r.copy()
        turned[2] = wrap_angle(r[2] + math.pi / 2)
        turned[3:] = r[[4, 3]]
        nested = r.copy()
        nested[3:] = r[3:] / 2
        tilted = r.copy()
        tilted[2] += 1e-9
        cases += [(r, other), (r, turned), (r, _shift(nested, r[3] / 4, r[4] / 4)),
                  (r, _shift(r, r[3] / 2)), (r, tilted)]
    a = np.stack([c[0] for c in cases])
    b = np.stack([c[1] for c in cases])
    got = rect_iou(a, b)
    ref = np.array([_reference_iou(x, y) for x, y in cases])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13)
