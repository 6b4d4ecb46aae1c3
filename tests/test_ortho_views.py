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
