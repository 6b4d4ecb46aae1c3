"""Pictures a person can read: the affordance field coloured on its own range with a colour bar
stating it; `zoo predict vis=maps` puts the quality, angle and width maps beside the grasps; what a
grasp's quality is, said in the predict output."""
import json

import cv2
import lightning as L
import numpy as np
import torch

from zoo.viz import draw_view_plan


def _cloud(n=300, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-0.05, 0.05, (n, 3))
    return pts, pts[:, 0]                     # the affordance rises along x


def test_affordance_is_coloured_on_its_range_with_a_colour_bar(tmp_path):
    pts, x = _cloud()
    unit = (x - x.min()) / np.ptp(x)                          # spans 0 .. 1
    narrow = 0.18 + 0.06 * unit                                # a trained model's 0.18 .. 0.24
    size = 200
    a = draw_view_plan(pts, unit, size=size)
    b = draw_view_plan(pts, narrow, size=size)
    panels = 3 * size + 3 * 2
    assert a.shape == b.shape and a.shape[1] > panels
    np.testing.assert_array_equal(a[:, :panels], b[:, :panels])   # the same colours: the range is stretched
    hsv = cv2.cvtColor(b[:, :panels], cv2.COLOR_BGR2HSV)
    red = ((hsv[..., 0] < 8) | (hsv[..., 0] > 170)) & (hsv[..., 1] > 150)
    blue = (np.abs(hsv[..., 0].astype(int) - 120) < 12) & (hsv[..., 1] > 150)
    assert red.sum() > 50 and blue.sum() > 50                  # not all blue
    bar_a, bar_b = a[:, panels:], b[:, panels:]
    assert not np.array_equal(bar_a, bar_b)                    # the bar's labels state each range
    ramp = cv2.cvtColor(bar_b[30:-30, 10:20], cv2.COLOR_BGR2HSV)[..., 0].astype(int)
    assert ramp[0].mean() < 10 and abs(ramp[-1].mean() - 120) < 15    # red (high) at the top, blue (low) below


def _ggcnn_checkpoint(tmp_path):
    from zoo.planar import GGCNN

    torch.manual_seed(0)
    model = GGCNN()
    ckpt = tmp_path / "ggcnn.ckpt"
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams), "zoo_model": "ggcnn",
                "pytorch-lightning_version": L.__version__}, ckpt)
    return model, ckpt


def test_predict_maps_are_in_the_input_pixels_and_drawn_beside_the_grasps(tmp_path):
    from zoo.charts import grasp_maps
    from zoo.viz import draw_grasps

    model, _ = _ggcnn_checkpoint(tmp_path)
    depth = np.full((90, 130), 0.6, np.float32)
    depth[30:60, 40:90] = 0.55
    maps = model.eval().predict_maps(depth)
    assert set(maps) == {"quality", "angle", "width"}
    assert all(m.shape == depth.shape and m.dtype == np.float32 for m in maps.values())
    assert np.abs(maps["angle"]).max() <= np.pi / 2 + 1e-6
    grasps = np.array([[65.0, 45.0, 0.3, 30.0, 15.0, 0.9]])
    overlay = cv2.cvtColor(draw_grasps(depth, grasps), cv2.COLOR_BGR2RGB)
    path = grasp_maps(tmp_path / "maps.png", overlay, maps, grasps, title="depth.npy")
    picture = cv2.imread(str(path))
    assert picture is not None and picture.shape[1] > 3 * picture.shape[0]      # grasps + three maps side by side
    assert "exceed 1" in type(model).predict_grasps.__doc__ and "not a" in type(model).predict_grasps.__doc__
