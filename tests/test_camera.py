"""Real camera frames: camera files, RealSense-style RGB-D frames and metric 6-DoF grasps.

The test writes a RealSense-style frame (640 x 480, 16-bit PNG depth in millimetres with holes,
aligned colour image) of a scene with known geometry: a 10 x 5 x 4 cm box on a table 0.70 m
below a camera looking straight down, turned by 30 degrees. A stand-in network that reads the
box from the depth it is shown (centre, short axis, width in its own pixels) lets the test check
the rescaling to the training pixel size, the crop, the mapping back to the original pixels and
the metric grasp in the camera and robot frames.
"""
import json
import math

import cv2
import numpy as np
import pytest
import torch
from torch import nn

import zoo
from zoo import registry
from zoo.errors import DataError
from zoo.interop.camera import camera_from_dict, load_camera, predict_frame, read_frame
from zoo.planar.module import PlanarGraspModule

W, H = 640, 480
CAM = {"fx": 610.0, "fy": 620.0, "cx": 318.2, "cy": 241.7, "depth_scale": 0.001,
       "pose": [[1, 0, 0, 0.5], [0, -1, 0, 0.1], [0, 0, -1, 0.7], [0, 0, 0, 1]]}
TABLE, BOX_H = 0.70, 0.04
BOX_C, BOX_L, BOX_S, BOX_YAW = (0.04, -0.03), 0.10, 0.05, math.radians(30)
TRAIN_PX = 0.0015


def _inside(x, y):
    c, s = math.cos(BOX_YAW), math.sin(BOX_YAW)
    dx, dy = x - BOX_C[0], y - BOX_C[1]
    return (np.abs(dx * c + dy * s) <= BOX_L / 2) & (np.abs(-dx * s + dy * c) <= BOX_S / 2)


def render_frame(tmp_path, holes=True):
    """Write depth.png (uint16 mm, 0 = hole), color.png and camera.yaml; returns their paths."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    xn, yn = (u - CAM["cx"]) / CAM["fx"], (v - CAM["cy"]) / CAM["fy"]
    top = TABLE - BOX_H
    depth = np.full((H, W), TABLE)
    hits_top = _inside(xn * top, yn * top)
    hits_box = _inside(xn * TABLE, yn * TABLE) | hits_top
    lo, hi = np.full((H, W), top), np.full((H, W), TABLE)     # first z on each ray inside the box (its wall)
    for _ in range(30):
        mid = (lo + hi) / 2
        inside = _inside(xn * mid, yn * mid)
        hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
    wall = _inside(xn * TABLE, yn * TABLE) & ~hits_top
    depth[wall] = hi[wall]
    depth[hits_top] = top
    rng = np.random.default_rng(0)
    mm = np.rint(depth * 1000).astype(np.uint16)
    if holes:
        mm[rng.random((H, W)) < 0.02] = 0          # speckle dropouts
        mm[:40, :60] = 0                           # a region the camera did not see
    colour = np.where(hits_box[..., None], [30, 30, 200], [120, 120, 120]).astype(np.uint8)   # BGR: red box
    colour = np.clip(colour + rng.normal(0, 3, colour.shape), 0, 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "depth.png"), mm)
    cv2.imwrite(str(tmp_path / "color.png"), colour)
    import yaml

    (tmp_path / "camera.yaml").write_text(yaml.safe_dump(CAM))
    return tmp_path / "depth.png", tmp_path / "color.png", tmp_path / "camera.yaml"


class BoxReader(nn.Module):
    """Maps of one grasp across the raised region of a normalised depth image: quality peaks at its
    centroid, the grasp axis is its short axis, the width its extent along that axis."""

    def __init__(self):
        super().__init__()
        self.seen = None

    def forward(self, x):
        b, _, h, w = x.shape
        d = x[:, 0]
        raised = (d < d.flatten(1).median(1).values.view(b, 1, 1) - 0.01).float()
        vv, uu = torch.meshgrid(torch.arange(h, dtype=x.dtype), torch.arange(w, dtype=x.dtype), indexing="ij")
        m = raised.sum((1, 2)).clamp(min=1)
        mu, mv = (raised * uu).sum((1, 2)) / m, (raised * vv).sum((1, 2)) / m
        du, dv = uu - mu.view(b, 1, 1), vv - mv.view(b, 1, 1)
        cov = torch.stack([(raised * du * du).sum((1, 2)), (raised * du * dv).sum((1, 2)),
                           (raised * dv * dv).sum((1, 2))], 1) / m[:, None]
        vals, vecs = torch.linalg.eigh(torch.stack([cov[:, [0, 1]], cov[:, [1, 2]]], 1))
        ex, ey = vecs[:, 0, 0], vecs[:, 1, 0]                # the short axis (smallest eigenvalue)
        width_px = torch.sqrt(12 * vals[:, 0])
        angle = torch.atan2(-ey, ex)
        self.seen = {"shape": (h, w), "width_px": float(width_px[0])}
        q = torch.exp(-(du ** 2 + dv ** 2) / (2 * 4.0 ** 2))[:, None]
        ones = torch.ones_like(q)
        return {"quality": q, "cos": torch.cos(2 * angle).view(b, 1, 1, 1) * ones,
                "sin": torch.sin(2 * angle).view(b, 1, 1, 1) * ones,
                "width": (width_px / 150.0).view(b, 1, 1, 1) * ones}


class CameraOracle(PlanarGraspModule):
    zoo_name = "camera_oracle"
    input_size = (160, 160)

    def build_network(self):
        return BoxReader()


def _oracle(pixel_size=TRAIN_PX):
    model = CameraOracle(quality_sigma=0.0, angle_sigma=0.0, width_sigma=0.0).eval()
    model.fast_inference = False
    model.pixel_size = pixel_size
    return model


def _expected_closing():
    return np.array([-math.sin(BOX_YAW), math.cos(BOX_YAW), 0.0])


def test_camera_file_and_frame_reading(tmp_path):
    depth_png, color_png, cam_yaml = render_frame(tmp_path)
    cam = load_camera(cam_yaml)
    assert (cam.fx, cam.fy, cam.depth_scale) == (610.0, 620.0, 0.001) and cam.pose.shape == (4, 4)
    depth, rgb = read_frame(depth_png, cam, color_png)
    assert depth.dtype == np.float32 and depth.shape == (H, W) and rgb.shape == (H, W, 3)
    assert (depth[:40, :60] == 0).all()                                   # holes stay 0
    assert abs(float(np.median(depth[depth > 0])) - TABLE) < 1e-6
    assert rgb[int(CAM["cy"] - 0.03 / 0.66 * CAM["fy"]), int(CAM["cx"] + 0.04 / 0.66 * CAM["fx"]), 0] > 150   # red box (RGB)
    scaled = camera_from_dict({**CAM, "depth_scale": 0.0001, "depth_range": [0.05, 1]}, "cam")   # 0.07 m: below the default range
    assert abs(float(np.median(read_frame(depth_png, scaled)[0])) - TABLE / 10) < 1e-6
    (tmp_path / "bad.json").write_text(json.dumps({"fx": 600, "fy": 600, "cx": 320}))
    with pytest.raises(DataError, match=r"bad.json: missing cy"):
        load_camera(tmp_path / "bad.json")
    with pytest.raises(DataError, match="pose is not a rigid transform"):
        camera_from_dict({**CAM, "pose": np.diag([2.0, 1, 1, 1]).tolist()}, "cam")
    cv2.imwrite(str(tmp_path / "small.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(DataError, match="aligned to the depth image"):
        read_frame(depth_png, cam, tmp_path / "small.png")


def test_metric_grasp_of_a_box_on_a_table(tmp_path):
    depth_png, color_png, cam_yaml = render_frame(tmp_path)
    cam = load_camera(cam_yaml)
    depth, rgb = read_frame(depth_png, cam, color_png)
    model = _oracle()
    res = predict_frame(model, depth, cam, rgb=rgb, n=1)
    view = res["view"]
    assert abs(view["distance"] - TABLE) < 1e-6
    assert view["scale"][0] == pytest.approx(TABLE / CAM["fx"] / TRAIN_PX, rel=0.01)
    assert view["crop"][2:] == [160, 160]
    # the network saw the box top at the training pixel size (nearer than the table by BOX_H)
    seen = model.net.seen
    assert seen["shape"] == (160, 160)
    assert seen["width_px"] == pytest.approx(BOX_S / (TRAIN_PX * (TABLE - BOX_H) / TABLE), rel=0.1)
    g = res["grasps"][0]
    u_true = CAM["cx"] + BOX_C[0] / (TABLE - BOX_H) * CAM["fx"]
    v_true = CAM["cy"] + BOX_C[1] / (TABLE - BOX_H) * CAM["fy"]
    assert abs(g["pixel"]["cx"] - u_true) < 2.5 and abs(g["pixel"]["cy"] - v_true) < 2.5
    c = g["camera"]
    assert np.allclose(c["centre"], [BOX_C[0], BOX_C[1], TABLE - BOX_H], atol=0.003)
    assert c["width"] == pytest.approx(BOX_S, rel=0.1)
    pose = np.array(c["pose"])
    assert abs(float(pose[:3, 0] @ _expected_closing())) > 0.995             # closes across the short side
    assert np.allclose(pose[:3, 2], [0, 0, 1])                               # approaches along the view
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)
    r = g["robot"]
    assert np.allclose(r["centre"], [0.5 + BOX_C[0], 0.1 - BOX_C[1], BOX_H], atol=0.003)   # top of the box
    assert np.allclose(np.array(r["pose"])[:3, 2], [0, 0, -1])                          # straight down
    # without a training pixel size the frame is used at its own scale, and says so
    res1 = predict_frame(_oracle(None), depth, cam, rgb=rgb, n=1)
    assert res1["view"]["scale"] == [1.0, 1.0] and res1["view"]["pixel_size"] is None
    assert np.allclose(res1["grasps"][0]["camera"]["centre"], c["centre"], atol=0.004)


def test_zoo_predict_camera_prints_metric_grasps(tmp_path, monkeypatch, capsys):
    depth_png, color_png, cam_yaml = render_frame(tmp_path)
    model = _oracle()
    ckpt = tmp_path / "oracle.ckpt"
    import lightning as L

    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams),
                "zoo_model": "camera_oracle", "pytorch-lightning_version": L.__version__,
                "zoo_pixel_size": TRAIN_PX}, ckpt)
    monkeypatch.setitem(registry.MODELS, "camera_oracle", f"{__name__}:CameraOracle")
    assert zoo.load(ckpt).pixel_size == TRAIN_PX
    from zoo.cli import main

    rc = main(["predict", f"ckpt={ckpt}", f"input={depth_png}", f"rgb={color_png}", f"camera={cam_yaml}", "n=1",
               "fast=false", f"output={tmp_path / 'overlay.png'}"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["view"]["pixel_size"] == TRAIN_PX and (tmp_path / "overlay.png").is_file()
    assert np.allclose(out["grasps"][0]["robot"]["centre"], [0.5 + BOX_C[0], 0.1 - BOX_C[1], BOX_H], atol=0.003)
    rc = main(["predict", f"ckpt={ckpt}", f"input={depth_png}", f"camera={tmp_path / 'none.yaml'}"])
    assert rc == 2 and "none.yaml: camera file not found" in capsys.readouterr().err


def test_checkpoints_of_synthetic_training_record_their_pixel_size(tmp_path):
    from datamodules.planar import PlanarGraspDataModule

    dm = PlanarGraspDataModule(source="synthetic", image_size=96, generator={"fov_metres": 0.3})
    assert dm.pixel_size == pytest.approx(0.3 / 96)
    from zoo.planar.ggcnn import GGCNN

    class _T:          # what on_save_checkpoint reads of the trainer
        datamodule = dm

    model = GGCNN()
    model._trainer = _T()
    ckpt = {}
    model.on_save_checkpoint(ckpt)
    assert ckpt["zoo_pixel_size"] == pytest.approx(0.3 / 96)
