"""GOOD descriptor, orthographic views and grasps on views (zoo/ortho/good.py, zoo/ortho/grasps.py)."""
import math

import numpy as np
import pytest

from zoo.errors import ConfigError, DataError
from zoo.ortho import good_descriptor, local_reference_frame, orthographic_views, view_grasp_to_6dof
from zoo.ortho.good import PLANES, distribution_matrices, to_frame, view_entropy, view_order, view_variance
from zoo.ortho.grasps import predict_view_grasps, view_depth_image


def _rotation(seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(3, 3))
    u, _, vt = np.linalg.svd(q)
    r = u @ vt
    return r if np.linalg.det(r) > 0 else -r


@pytest.fixture(scope="module")
def cloud():
    """A clearly asymmetric cloud: distinct principal spreads and skewed along every axis."""
    rng = np.random.default_rng(0)
    p = rng.normal(size=(3000, 3)) * [4.0, 2.0, 0.7]
    p[:, 0] += 1.5 * np.exp(p[:, 0] / 3.0)
    p[:, 1] += 0.5 * p[:, 1] ** 2 / 2.0
    p[:, 2] += 0.3 * np.abs(p[:, 0])
    return p


def test_descriptor_length_and_each_view_sums_to_one(cloud):
    for n in (1, 7, 15):
        d = good_descriptor(cloud, bins=n)
        assert d.shape == (3 * n * n,)
        assert np.allclose(d.reshape(3, -1).sum(1), 1.0) and (d >= 0).all()


@pytest.mark.parametrize("bins", [5, 15])
def test_descriptor_invariant_to_rotation_translation_scale_and_order(cloud, bins):
    d = good_descriptor(cloud, bins=bins)
    rng = np.random.default_rng(1)
    for seed in range(3):
        moved = 2.7 * cloud @ _rotation(seed).T + rng.normal(size=3) * 10
        moved = moved[rng.permutation(len(moved))]
        d2 = good_descriptor(moved, bins=bins)
        assert np.abs(d - d2).sum() < 0.01, seed      # only points on a bin edge may move
    other = good_descriptor(cloud * [1.0, 1.0, 3.0], bins=bins)   # a non-uniform scale changes the shape
    assert np.abs(d - other).sum() > 0.1


def test_reference_frame_is_right_handed_and_signs_follow_point_counts(cloud):
    for seed in range(3):
        p = cloud @ _rotation(seed).T
        origin, R = local_reference_frame(p)
        assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(origin, p.mean(0))
        local = to_frame(p, origin, R)
        for a in (0, 1):
            assert (local[:, a] > 0).sum() > (local[:, a] < 0).sum()
        var = local.var(0)
        assert var[0] >= var[1] >= var[2]


def test_sign_tie_falls_back_to_third_moment():
    # along X: three points each side of the centroid (a tie in counts), the long tail at +x
    x = np.array([-1.0, -1.0, -1.0, 0.5, 0.5, 2.0]) * 10
    x -= x.mean()
    y = np.array([0.5, -0.5, 0.2, -0.2, 0.6, -0.6])
    z = np.array([0.01, -0.02, 0.03, 0.0, -0.01, 0.0])
    p = np.stack([x, y, z], 1)
    assert (x > 0).sum() == (x < 0).sum()
    for seed in range(3):
        R0 = _rotation(seed)
        origin, R = local_reference_frame(p @ R0.T)
        far = to_frame((p @ R0.T)[np.argmax(x)], origin, R)
        assert far[0] > 0                               # sum x^3 > 0: the tail side is +X


@pytest.mark.parametrize("bad, what", [(np.zeros((0, 3)), "empty"), (np.array([[0.0, 1.0, np.nan], [1, 2, 3]]), "NaN"),
                                       (np.array([[1.0, 2.0, 3.0]]), "1 point"), (np.ones((5, 3)), "identical"),
                                       (np.ones((4, 2)), "shape")])
def test_degenerate_clouds_are_data_errors(bad, what):
    with pytest.raises(DataError, match=what):
        good_descriptor(bad)
    with pytest.raises(DataError):
        orthographic_views(bad, bins=8)


def test_bins_below_one_is_a_config_error(cloud):
    with pytest.raises(ConfigError, match="bins"):
        good_descriptor(cloud, bins=0)


def test_view_order_entropy_first_then_variance(cloud):
    origin, R = local_reference_frame(cloud)
    views = distribution_matrices(to_frame(cloud, origin, R), 15)
    ent = view_entropy(views)
    order = view_order(views)                            # the reference rule: increasing flattened-bin variance
    ref_var = view_variance(views, "reference")
    assert order[0] == int(np.argmax(ent))
    assert ref_var[order[1]] <= ref_var[order[2]]
    old = distribution_matrices(to_frame(cloud, origin, R), 15, layout="transposed")
    spatial = view_order(old, "spatial")                 # GraspZoo's earlier rule: decreasing spatial variance
    var = view_variance(old, "spatial")
    assert spatial[0] == int(np.argmax(ent))
    assert var[spatial[1]] >= var[spatial[2]]
    assert np.allclose(view_variance(views, "spatial"), var)          # the spatial variance ignores the layout
    by_entropy = view_order(views, "entropy")
    assert list(by_entropy) == list(np.argsort(-ent, kind="stable"))
    d = good_descriptor(cloud, bins=15).reshape(3, 15, 15)
    assert np.allclose(d, views[order])
    assert view_entropy(d[:1])[0] == pytest.approx(ent.max())
    d_old = good_descriptor(cloud, bins=15, order="spatial", layout="transposed").reshape(3, 15, 15)
    assert np.allclose(d_old, old[spatial])
    with pytest.raises(ConfigError, match="order"):
        good_descriptor(cloud, order="entropy_variance")
    with pytest.raises(ConfigError, match="layout"):
        good_descriptor(cloud, layout="columns")


def test_entropy_and_variance_by_hand():
    v = np.zeros((1, 4, 4))
    v[0, 0, 0] = v[0, 3, 3] = 0.5                       # two bins: 1 bit; corners far apart
    assert view_entropy(v)[0] == pytest.approx(1.0)
    centre = np.array([0.125, 0.875])
    assert view_variance(v, "spatial")[0] == pytest.approx(2 * np.var(centre))
    # the reference: bins 1 and 16 of the flattened view, less the mean of the 16 values (1/16)
    assert view_variance(v)[0] == pytest.approx(0.5 * (1 - 1 / 16) ** 2 + 0.5 * (16 - 1 / 16) ** 2)


def _product_cloud():
    """60 points on the 8 corners of a box, the frame's axes by construction.

    Per axis two values, the positive one more frequent (so the sign disambiguation keeps it) and
    the mean 0; x, y, z independent, so the covariance is diagonal with variances 3 > 0.405 > 0.0576:
    x = 1 (3 of 4) or -3; y = 0.45 (2 of 3) or -0.9; z = 0.12 (4 of 5) or -0.48.
    """
    import itertools

    X, Y, Z = [1.0] * 3 + [-3.0], [0.45] * 2 + [-0.9], [0.12] * 4 + [-0.48]
    return np.array(list(itertools.product(X, Y, Z)))


def test_view_order_on_a_hand_built_cloud():
    """With 4 bins the support is L = 4 (the x side), one bin per unit from the box's corner:
    x falls in bins 0 / 3 (1/4, 3/4), y in 1 / 2 (1/3, 2/3), z in 1 / 2 (1/5, 4/5). Each view is the
    product of two marginals, so its entropy is the sum of theirs:
    YoZ 0.918 + 0.722 = 1.640, XoZ 0.811 + 0.722 = 1.533, XoY 0.811 + 0.918 = 1.730 -> XoY first.
    Reference variance Σ p_k (k + 1 - 1/16)², k = 4 i_u + i_v: YoZ (cells k = 5, 6, 9, 10 with
    1/15, 4/15, 2/15, 8/15) 92.154; XoZ (k = 1, 2, 13, 14 with 1/20, 4/20, 3/20, 12/20) 164.929 ->
    increasing: YoZ, XoZ. The spatial variance (marginal variances in units of the support) is
    YoZ (2/9 + 4/25) / 16 = 0.0239 and XoZ (27/16 + 4/25) / 16 = 0.1155, so the earlier rule
    (decreasing) gives the other order: XoZ, YoZ."""
    p = _product_cloud()
    origin, R = local_reference_frame(p)
    assert np.allclose(R, np.eye(3)) and np.allclose(origin, 0.0)
    views = distribution_matrices(to_frame(p, origin, R), 4)
    h = lambda q: -(q * math.log2(q) + (1 - q) * math.log2(1 - q))  # noqa: E731
    assert view_entropy(views) == pytest.approx([h(1 / 3) + h(1 / 5), h(1 / 4) + h(1 / 5), h(1 / 4) + h(1 / 3)])
    k = np.array([5, 6, 9, 10]) + 1 - 1 / 16
    yoz = (k ** 2 * np.array([1, 4, 2, 8]) / 15).sum()
    k = np.array([1, 2, 13, 14]) + 1 - 1 / 16
    xoz = (k ** 2 * np.array([1, 4, 3, 12]) / 20).sum()
    assert view_variance(views)[:2] == pytest.approx([yoz, xoz]) and yoz == pytest.approx(92.1539, abs=1e-4)
    assert view_variance(views, "spatial")[:2] == pytest.approx([(2 / 9 + 4 / 25) / 16, (27 / 16 + 4 / 25) / 16])
    assert views[2][3, 2] == pytest.approx(3 / 4 * 2 / 3)           # reference layout: row = X bin, column = Y bin
    assert distribution_matrices(to_frame(p, origin, R), 4, layout="transposed")[2][2, 3] == pytest.approx(0.5)
    assert list(view_order(views)) == [2, 0, 1]                     # XoY, YoZ, XoZ
    assert list(view_order(views, "spatial")) == [2, 1, 0]          # XoY, XoZ, YoZ
    d = good_descriptor(p, bins=4)
    assert np.allclose(d, views[[2, 0, 1]].reshape(-1))
    rng = np.random.default_rng(5)
    for seed in range(3):                                           # the same order wherever the cloud is
        moved = 0.3 * p @ _rotation(seed).T + rng.normal(size=3)
        assert np.abs(good_descriptor(moved[rng.permutation(len(p))], bins=4) - d).max() < 1e-12
        _, info = orthographic_views(moved, bins=4, kind="count", return_info=True)
        assert info["planes"] == ["XoY", "YoZ", "XoZ"]


def test_depth_views_match_a_per_point_reference():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(300, 3)) * [3.0, 1.5, 0.5]
    p[:, 0] += np.exp(p[:, 0] / 2)
    n = 12
    views, info = orthographic_views(p, bins=n, kind="depth", return_info=True)
    counts = orthographic_views(p, bins=n, kind="count")
    assert views.shape == counts.shape == (3, n, n)
    assert np.allclose(counts.reshape(-1), good_descriptor(p, bins=n))
    local = to_frame(p, info["origin"], info["R"])
    L, lo = info["L"], info["lo"]
    for layout in ("reference", "transposed"):
        views, info = orthographic_views(p, bins=n, kind="depth", return_info=True, layout=layout)
        counts = orthographic_views(p, bins=n, kind="count", layout=layout)
        for k, name in enumerate(info["planes"]):
            u, v, w = PLANES[name]
            # reference: rows bin the plane's first axis u; transposed: rows bin v
            assert tuple(info["image_axes"][k]) == ((v, u, w) if layout == "reference" else (u, v, w))
            ref = np.zeros((n, n))
            for q in local:                                 # brute force, one point at a time
                c = min(int((q[u] - lo[u]) / L * n), n - 1)
                r = min(int((q[v] - lo[v]) / L * n), n - 1)
                ref[r, c] = max(ref[r, c], 1 - (local[:, w].max() - q[w]) / (1.1 * L))
            assert np.allclose(views[k], ref if layout == "transposed" else ref.T)
            assert views[k].max() == pytest.approx(1.0) and (views[k] >= 0).all()
            assert ((views[k] > 0) == (counts[k] > 0)).all()  # background 0 exactly where no point falls


# -- grasps on views ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def mug():
    from datamodules.objects import SyntheticObjectDataset

    ds = SyntheticObjectDataset(n_per_class=1, n_points=4000, seed=2, classes=["mug"])
    return ds[0]["points"].astype(np.float64)


def test_depth_image_geometry(mug):
    depth, info = view_depth_image(mug, bins=64, camera_distance=0.5, close=1)
    local = to_frame(mug, info["origin"], info["R"])
    u, v, w = info["plane"]
    extent = np.ptp(local[:, w])
    assert depth.min() == pytest.approx(0.5, abs=1e-6)                   # nearest surface at the camera distance
    assert depth.max() == pytest.approx(0.5 + extent, abs=1e-6)          # background: the far side
    assert info["pixel"] == pytest.approx(info["L"] / 64)


def test_grasp_from_view_lies_on_the_object(mug):
    depth, info = view_depth_image(mug, bins=64)
    local = to_frame(mug, info["origin"], info["R"])
    u, v, w = info["plane"]
    rows, cols = np.nonzero(depth < depth.max() - 1e-6)
    rng = np.random.default_rng(0)
    for k in rng.choice(len(rows), 8, replace=False):
        angle = float(rng.uniform(-math.pi / 2, math.pi / 2))
        g = view_grasp_to_6dof((cols[k], rows[k], angle, 10.0, 5.0, 0.9), info, mug)
        rot, centre = g.pose[:3, :3], g.pose[:3, 3]
        assert np.allclose(rot.T @ rot, np.eye(3)) and np.linalg.det(rot) == pytest.approx(1.0)
        assert np.min(np.linalg.norm(mug - centre, axis=1)) < 0.004       # within 4 mm of a cloud point
        approach = rot[:, 2]
        assert np.allclose(approach, -info["R"][w])                       # orthogonal to the view plane, into it
        assert abs(rot[:, 0] @ approach) < 1e-9                           # closing axis in the view plane
        expect = math.cos(angle) * info["R"][u] - math.sin(angle) * info["R"][v]
        assert np.allclose(rot[:, 0], expect)
        assert g.width == pytest.approx(10.0 * info["L"] / 64) and g.quality == pytest.approx(0.9)
        # the centre is the nearest surface: no point under it is closer to the viewer
        c_local = to_frame(centre, info["origin"], info["R"])
        near = np.hypot(local[:, u] - c_local[u], local[:, v] - c_local[v]) < 0.5 * info["L"] / 64
        if near.any():
            assert local[near, w].max() <= c_local[w] + 1e-9


def test_predict_view_grasps_with_a_planar_model(mug):
    import torch

    from zoo.planar import GGCNN

    torch.manual_seed(0)
    model = GGCNN(quality_threshold=0.1)
    with torch.no_grad():
        model.net.heads["quality"].bias.fill_(1.0)          # random weights, but peaks above the threshold
    out = predict_view_grasps(model, mug, n=3, bins=48)
    assert out["depth"].shape == (48, 48) and len(out["grasps"]) == len(out["rects"]) >= 1
    for rect, g in zip(out["rects"], out["grasps"]):
        assert 0 <= rect[0] < 48 and 0 <= rect[1] < 48
        assert g.width == pytest.approx(rect[3] * out["info"]["L"] / 48)
        assert np.allclose(g.pose[:3, 2], -out["info"]["R"][out["info"]["plane"][2]])
