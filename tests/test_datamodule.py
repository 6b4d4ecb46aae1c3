import math

import cv2
import numpy as np
import pytest
import torch

from datamodules.planar import PlanarGraspDataModule, augment_affine, collate_planar, transform_rects
from zoo.errors import ConfigError
from zoo.geometry import rect_to_corners


def small_dm(**kw):
    args = dict(n_train=6, n_val=4, n_test=2, batch_size=3, num_workers=0, image_size=160)
    args.update(kw)
    return PlanarGraspDataModule(**args)


def test_batch_contract_depth():
    batch = next(iter(small_dm().train_dataloader()))
    img, g = batch["image"], batch["grasps"]
    assert img.dtype == torch.float32 and img.shape == (3, 1, 160, 160)
    assert torch.isfinite(img).all() and (img > 0).all()          # metres, holes inpainted
    assert g.dtype == torch.float32 and g.ndim == 3 and g.shape[0] == 3 and g.shape[2] == 5
    valid = torch.isfinite(g).all(-1)
    assert valid.any(1).all()                                      # every image keeps a grasp
    assert torch.isnan(g[~valid]).all()                            # padding rows are all-NaN
    a = g[valid][:, 2]
    assert (a >= -math.pi / 2).all() and (a < math.pi / 2).all()
    assert set(batch["meta"]) == {"id", "object_id", "path"} and len(batch["meta"]["id"]) == 3


def test_batch_contract_rgbd():
    dm = small_dm(input="rgbd")
    assert dm.channels == 4
    img = next(iter(dm.val_dataloader()))["image"]
    assert img.shape[1] == 4
    assert (img[:, 1:] >= 0).all() and (img[:, 1:] <= 1).all()


def test_same_seed_same_data_other_seed_other_data():
    a = next(iter(small_dm(seed=1).val_dataloader()))
    b = next(iter(small_dm(seed=1).val_dataloader()))
    c = next(iter(small_dm(seed=2).val_dataloader()))
    assert torch.equal(a["image"], b["image"]) and torch.equal(a["grasps"].nan_to_num(-1), b["grasps"].nan_to_num(-1))
    assert not torch.equal(a["image"], c["image"])


def test_training_augmentation_is_seeded_by_torch():
    dm = small_dm()
    dm.setup()
    ds = dm.datasets["train"]
    torch.manual_seed(5)
    x = ds[0]["image"]
    torch.manual_seed(5)
    assert torch.equal(ds[0]["image"], x)
    torch.manual_seed(6)
    assert not torch.equal(ds[0]["image"], x)


@pytest.mark.parametrize("rot,scale,shift", [(90.0, 1.0, (0.0, 0.0)), (-37.0, 1.2, (10.0, -5.0)), (150.0, 0.8, (-8.0, 12.0))])
def test_augmentation_moves_image_and_rectangles_together(rot, scale, shift):
    h, w, out = 200, 240, 160
    r = np.array([[110.0, 95.0, 0.4, 50.0, 20.0]])
    img = np.zeros((h, w), np.float32)
    for k, (x, y) in enumerate(rect_to_corners(r)[0]):   # mark the corners, each with its own value
        cv2.circle(img, (int(round(x)), int(round(y))), 2, float(k + 1), -1)
    m = augment_affine(h, w, out, rot, scale, shift)
    warped = cv2.warpAffine(img, m, (out, out), flags=cv2.INTER_NEAREST)
    corners = rect_to_corners(transform_rects(r, m, rot, scale))[0]
    marks = []
    for k in range(4):
        ys, xs = np.nonzero(warped == k + 1)
        assert len(xs), f"corner {k} fell outside the crop"
        marks.append((xs.mean(), ys.mean()))
    # the angle wraps to [-pi/2, pi/2): a half turn relabels corner k as corner k + 2
    errors = [max(np.hypot(*(np.array(marks[k]) - corners[(k + s) % 4])) for k in range(4)) for s in (0, 2)]
    assert min(errors) < 1.5, errors


def test_collate_pads_with_nan():
    items = [
        {"image": torch.zeros(1, 8, 8), "grasps": torch.ones(2, 5), "meta": {"id": "a", "object_id": "a", "path": ""}},
        {"image": torch.zeros(1, 8, 8), "grasps": torch.ones(0, 5), "meta": {"id": "b", "object_id": "b", "path": ""}},
    ]
    b = collate_planar(items)
    assert b["grasps"].shape == (2, 2, 5)
    assert torch.isnan(b["grasps"][1]).all() and (b["grasps"][0] == 1).all()


@pytest.mark.parametrize("kw,key", [
    ({"source": "kinect"}, "data.source"),
    ({"input": "ir"}, "data.input"),
    ({"batch_size": 0}, "data.batch_size"),
    ({"augment": {"scale": [1.2, 0.8]}}, "data.augment.scale"),
    ({"augment": {"flip": True}}, "data.augment"),
    ({"generator": {"max_objects": 0}}, "data.generator"),
])
def test_bad_values_name_the_key(kw, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        small_dm(**kw).setup()
