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


# -- labels on grasps never overlap ----------------------------------------------------------------------
def _record_labels(monkeypatch):
    """Every text cv2.putText writes, as its box ``(x0, y0, x1, y1)`` in pixels."""
    boxes, real = [], cv2.putText

    def put_text(img, text, org, font, scale, colour, thickness=1, *args, **kwargs):
        (w, h), base = cv2.getTextSize(text, font, scale, thickness)
        boxes.append((text, (org[0], org[1] - h, org[0] + w, org[1] + base)))
        return real(img, text, org, font, scale, colour, thickness, *args, **kwargs)

    monkeypatch.setattr(cv2, "putText", put_text)
    return boxes


def _overlapping(boxes):
    return [(a, b) for i, (a, ba) in enumerate(boxes) for b, bb in boxes[i + 1:]
            if ba[0] < bb[2] and bb[0] < ba[2] and ba[1] < bb[3] and bb[1] < ba[3]]


def test_labels_of_close_grasps_do_not_overlap(monkeypatch):
    from zoo.viz import draw_grasps

    depth = np.full((120, 160), 0.6, np.float32)
    # eight grasps whose centres lie within 6 px of each other: every label would start at centre + (4, -4)
    centres = [(80, 60), (83, 61), (81, 64), (85, 65), (78, 62), (82, 58), (86, 60), (79, 66)]
    grasps = np.array([[x, y, 0.2 * i, 30.0, 12.0, 0.9 - 0.05 * i] for i, (x, y) in enumerate(centres)])
    boxes = _record_labels(monkeypatch)
    img = draw_grasps(depth, grasps)
    assert [t for t, _ in boxes] == [f"{i + 1} {0.9 - 0.05 * i:.2f}" for i in range(8)]     # every grasp labelled
    assert not _overlapping(boxes), f"labels overlap: {_overlapping(boxes)}"
    h, w = img.shape[:2]
    assert all(0 <= b[0] and 0 <= b[1] and b[2] <= w and b[3] <= h for _, b in boxes)      # inside the picture
    for x, y in centres:                                                                    # no label hides a centre
        assert not any(b[0] <= x < b[2] and b[1] <= y < b[3] for _, b in boxes)
    first = boxes[0][1]                                                                     # the best keeps its place
    assert abs(first[0] - (centres[0][0] + 4)) <= 3 and abs(first[3] - (centres[0][1] - 4)) <= 4


def test_label_placer_fills_the_picture_then_drops_rather_than_overlaps():
    from zoo.viz import LabelPlacer, boxes_overlap

    placer = LabelPlacer((120, 160))
    img = np.zeros((120, 160, 3), np.uint8)
    drawn = [placer.draw(img, f"{k} 0.50", (80, 60)) for k in range(60)]        # all at one anchor
    placed = [b for b in drawn if b is not None]
    assert len(placed) > 12 and placer.dropped == 60 - len(placed) > 0           # the picture is full: some dropped
    assert not any(boxes_overlap(a, b) for i, a in enumerate(placed) for b in placed[i + 1:])
    assert all(0 <= b[0] and 0 <= b[1] and b[2] <= 160 and b[3] <= 120 for b in placed)
    assert all(img[b[1]:b[3], b[0]:b[2]].max() == 255 for b in placed)           # each written in its box


def test_rank_labels_of_close_cloud_grasps_do_not_overlap(monkeypatch, tmp_path):
    from zoo.interop.cloud_grasps import draw_cloud_grasps

    rng = np.random.default_rng(0)
    points = rng.uniform(-0.05, 0.05, (400, 3)) * [1.0, 0.6, 0.2]
    poses = np.repeat(np.eye(4)[None], 6, 0)
    for k in range(6):                                  # six grasps 2 mm apart, the same approach
        poses[k, :3, 3] = [0.002 * k, 0.001 * k, 0.0]
    boxes = _record_labels(monkeypatch)
    path = draw_cloud_grasps(tmp_path / "cloud.png", points, poses, scores=np.linspace(0.9, 0.4, 6), size=320)
    assert cv2.imread(str(path)) is not None
    texts = [t for t, _ in boxes]
    assert texts == ["best score 0.900", "1", "2", "3", "4", "5", "6"]
    assert not _overlapping(boxes), f"labels overlap: {_overlapping(boxes)}"
