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
    ent, var = view_entropy(views), view_variance(views)
    order = view_order(views)
    assert order[0] == int(np.argmax(ent))
    assert var[order[1]] >= var[order[2]]
    by_entropy = view_order(views, "entropy")
    assert list(by_entropy) == list(np.argsort(-ent, kind="stable"))
    d = good_descriptor(cloud, bins=15).reshape(3, 15, 15)
    assert np.allclose(d, views[order])
    assert view_entropy(d[:1])[0] == pytest.approx(ent.max())


def test_entropy_and_variance_by_hand():
    v = np.zeros((1, 4, 4))
    v[0, 0, 0] = v[0, 3, 3] = 0.5                       # two bins: 1 bit; corners far apart
    assert view_entropy(v)[0] == pytest.approx(1.0)
    centre = np.array([0.125, 0.875])
    assert view_variance(v)[0] == pytest.approx(2 * np.var(centre))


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
    for k, name in enumerate(info["planes"]):
        u, v, w = PLANES[name]
        ref = np.zeros((n, n))
        for q in local:                                 # brute force, one point at a time
            c = min(int((q[u] - lo[u]) / L * n), n - 1)
            r = min(int((q[v] - lo[v]) / L * n), n - 1)
            ref[r, c] = max(ref[r, c], 1 - (local[:, w].max() - q[w]) / (1.1 * L))
        assert np.allclose(views[k], ref)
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
