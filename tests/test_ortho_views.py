"""Planar scenes as orthographic views (zoo/ortho/training_views.py, data=synthetic_ortho)."""
import math

import numpy as np
import pytest

from zoo.ortho.training_views import OrthoViewGenerator


def _extent_along(mask, x, y, angle):
    """Length (pixels) of the run of object pixels through (x, y) along the grasp axis."""
    d = np.array([math.cos(angle), -math.sin(angle)])
    ts = np.arange(-200, 200, 0.5)
    px, py = np.round(x + ts * d[0]).astype(int), np.round(y + ts * d[1]).astype(int)
    ok = (px >= 0) & (px < mask.shape[1]) & (py >= 0) & (py < mask.shape[0])
    inside = np.zeros(ts.shape, bool)
    inside[ok] = mask[py[ok], px[ok]]
    i0 = int(np.argmin(np.abs(ts)))
    if not inside[i0]:
        return None
    lo = hi = i0
    while lo > 0 and inside[lo - 1]:
        lo -= 1
    while hi < len(ts) - 1 and inside[hi + 1]:
        hi += 1
    return ts[hi] - ts[lo]


def test_box_grasps_move_into_the_view_across_the_box():
    """Box grasps close across the box with ``margin_px`` of clearance on each side; in the view
    (the camera's pixel size at the table, the box top a little nearer: x Z/h) they still do."""
    g = OrthoViewGenerator(size=300, shapes=["box"], seed=0)
    margin = g.base.margin_px
    for i in range(4):
        s = g.sample(i)
        assert s["depth"].shape == (300, 300) and s["view"]["planes"][0] == "XoY"
        assert s["view"]["pixel"] == pytest.approx(0.65 / (300 * 0.65 / 0.45))
        mask = s["mask"] > 0
        assert len(s["grasps"]) >= 1 and len(s["grasp_object"]) == len(s["grasps"])
        for x, y, angle, width, jaw in s["grasps"]:
            ext = _extent_along(mask, x, y, angle)
            assert ext is not None                                     # the centre lies on the object
            assert width - ext == pytest.approx(2 * margin, abs=4.0)  # across the box, at its width


def test_samples_are_deterministic_and_the_datamodule_builds():
    from datamodules.planar import PlanarGraspDataModule
    from zoo.errors import ConfigError

    g = OrthoViewGenerator(size=96, seed=3, max_opening_px=60)
    a, b = g.sample(2), g.sample(2)
    assert np.array_equal(a["depth"], b["depth"]) and np.array_equal(a["grasps"], b["grasps"])
    dm = PlanarGraspDataModule(source="synthetic", image_size=96, n_train=2, n_val=1, n_test=1, batch_size=2,
                               num_workers=0, generator={"max_opening_px": 60}, generator_factory=OrthoViewGenerator)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["image"].shape[-2:] == (96, 96)
    with pytest.raises(ConfigError, match="data.generator_factory"):
        PlanarGraspDataModule(source="synthetic", image_size=96, n_train=2, n_val=1, n_test=1,
                              generator_factory="side")


# -- training labels against the simulator's mapping of a view rectangle -------------------------------
def _true_grasps(base, cam):
    """The base scene's camera-image labels as camera-frame grasps: ``(centre, closing axis, opening m)``."""
    depth, obj = base["depth"], (base["mask"] > 0) & (base["depth"] > 0)
    out = []
    for cx, cy, angle, width, _ in base["grasps"]:
        r0, c0 = int(round(cy)), int(round(cx))
        win = (slice(r0 - 2, r0 + 3), slice(c0 - 2, c0 + 3))
        Z = float(np.median(depth[win][obj[win]]))
        centre = np.array([(cx - cam.cx) * Z / cam.fx, (cy - cam.cy) * Z / cam.fy, Z])
        out.append((centre, np.array([math.cos(angle), -math.sin(angle), 0.0]), width * Z / cam.fx))
    return out


def _check_against_truth(vg, truth, cam, points=None):
    """A 6-DoF grasp from a view rectangle is one of the box's true grasps: approached along the
    camera axis, closing across the box, centred on the top face; at a true grasp's centre, or (with
    ``points``, for a model's grasp) anywhere along the box, across it as a true grasp is.
    Returns the opening's error (metres)."""
    pose = vg.pose
    px = cam.height / cam.fx
    assert pose[:3, 2] @ np.array([0.0, 0.0, 1.0]) > math.cos(math.radians(5))   # along the camera axis, into the table
    if points is None:
        j = int(np.argmin([np.linalg.norm(pose[:3, 3] - c) for c, _, _ in truth]))
    else:
        j = int(np.argmax([abs(pose[:3, 0] @ a) for _, a, _ in truth]))
    centre, axis, opening = truth[j]
    assert abs(pose[:3, 0] @ axis) > math.cos(math.radians(5))                   # closing across the box
    lateral = pose[:3, 3][:2] - centre[:2]
    if points is None:
        assert np.linalg.norm(lateral) < 2 * px                                  # within 2 pixels on the table
    else:
        assert abs(lateral @ axis[:2]) < 2 * px                                  # across the box through its middle
        assert np.hypot(*(points[:, :2] - pose[:3, 3][:2]).T).min() < 2 * px     # on the box
    assert abs(pose[2, 3] - centre[2]) < 0.004                               # on the top face (1 mm noise)
    return vg.width - opening


def test_box_view_labels_map_back_to_the_boxs_true_grasps():
    """What ``zoo simulate views=ortho`` does with a rectangle of the view
    (:func:`zoo.ortho.grasps.view_grasp_to_6dof` with the view's geometry and the object's points)
    turns every training label of a box view into one of the box's true grasps: its camera-image
    label back-projected (the centre on the top face, the closing axis across the box, the opening
    ``width · Z / f`` metres), approached along the camera axis."""
    from zoo.ortho.grasps import view_grasp_to_6dof

    g = OrthoViewGenerator(size=192, shapes=["box"], seed=1)
    cam = g.camera
    checked = 0
    for i in range(4):
        s = g.sample(i)
        base = g.base.sample(s["base_index"])
        pts = cam.backproject(base["depth"])[(base["mask"] > 0) & (base["depth"] > 0)]
        truth = _true_grasps(base, cam)
        for rect in s["grasps"]:
            err = _check_against_truth(view_grasp_to_6dof(rect, s["view"], pts), truth, cam)
            assert abs(err) < 0.003                                           # the same opening, metres
            checked += 1
    assert checked >= 8


def test_a_model_fitted_on_box_views_grasps_the_box_as_labelled():
    """A GG-CNN fitted for a few seconds on box views (the central 96-pixel crops of 192-pixel
    views, as ``experiment=ortho_demo``) predicts, on the whole view that the simulator's pipeline
    renders from the scene's points (:func:`zoo.ortho.grasps.predict_view_grasps` with the camera's
    pixel size, the viewer on the camera's side and the table as background), a rectangle that the
    simulator's mapping turns into one of the box's true grasps."""
    torch = pytest.importorskip("torch")
    from zoo.ortho.grasps import predict_view_grasps
    from zoo.ortho.training_views import _fit_table
    from zoo.planar import GGCNN

    g = OrthoViewGenerator(size=192, shapes=["box"], seed=1)
    cam = g.camera
    samples = [g.sample(i) for i in range(4)]
    lo = (192 - 96) // 2
    image = torch.stack([torch.from_numpy(s["depth"][lo:lo + 96, lo:lo + 96].copy())[None] for s in samples])
    rects = torch.full((4, max(len(s["grasps"]) for s in samples), 5), math.nan)
    for k, s in enumerate(samples):
        r = torch.from_numpy(s["grasps"].copy())
        r[:, :2] -= lo
        rects[k, : len(r)] = r
    torch.manual_seed(0)
    model = GGCNN(input_mode="depth")
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(300):
        opt.zero_grad()
        model.compute_loss(model(image), rects)["loss"].backward()
        opt.step()
    model.eval()
    for s in samples[:2]:
        base = g.base.sample(s["base_index"])
        P = cam.backproject(base["depth"])
        pts = P[(base["mask"] > 0) & (base["depth"] > 0)]
        table = _fit_table(P[(base["mask"] == 0) & (base["depth"] > 0)])
        out = predict_view_grasps(model, pts, n=1, bins=192, pixel=cam.height / cam.fx, toward=-pts.mean(0),
                                  support=table, order_bins=15)
        assert np.abs(out["depth"] - s["depth"]).max() < 1e-6                 # the training view itself
        assert len(out["grasps"]) == 1, "no grasp above the quality threshold"
        err = _check_against_truth(out["grasps"][0], _true_grasps(base, cam), cam, points=pts)
        # the opening clears the box itself (a label is the box plus margin_px on each side) and fits
        # the gripper (12 cm)
        margin = 2 * g.base.margin_px * cam.height / cam.fx
        assert err > -margin and out["grasps"][0].width < 0.12
