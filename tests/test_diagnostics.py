"""The miss breakdown on hand-built predictions whose causes are known."""
import math

import pytest
import torch

from zoo.planar.diagnostics import MISS_CLASSES, classify_misses, miss_breakdown

NAN = [math.nan] * 5


def _gts(*rows):
    return torch.tensor([list(rows) + [NAN]], dtype=torch.float64)


def test_each_hand_built_miss_gets_its_cause():
    gt = [50.0, 50.0, 0.0, 30.0, 15.0]
    preds = torch.tensor([
        gt,                                        # hit
        NAN,                                       # no grasp
        [50.0, 50.0, math.radians(60), 30.0, 15.0],  # right place, 60 degrees off
        [51.0, 50.0, math.radians(10), 90.0, 45.0],  # right place and angle, three times too wide
        [51.0, 50.0, math.radians(80), 90.0, 45.0],  # angle and width wrong: the angle is named
        [150.0, 150.0, 0.0, 30.0, 15.0],           # wrong place
        [50.0, 62.0, 0.0, 30.0, 15.0],             # 12 px along the jaw (jaw 15): wrong place
    ], dtype=torch.float64)
    gts = _gts(gt).expand(len(preds), -1, -1)
    names = [MISS_CLASSES[i] for i in classify_misses(preds, gts)]
    assert names == ["hit", "none", "angle", "width", "angle", "place", "place"]
    assert miss_breakdown(preds, gts) == {"hit": 1, "none": 1, "angle": 2, "width": 1, "place": 2}


def test_a_miss_is_an_angle_miss_only_when_every_rectangle_there_is_off():
    here_off = [50.0, 50.0, math.radians(45), 30.0, 15.0]
    elsewhere = [10.0, 10.0, 0.0, 30.0, 15.0]
    pred = torch.tensor([[50.0, 50.0, 0.0, 60.0, 30.0]], dtype=torch.float64)   # too wide too
    assert miss_breakdown(pred, _gts(here_off, elsewhere))["angle"] == 1
    # a second rectangle at the same place within the angle: then the width is what is wrong
    here_ok = [50.0, 50.0, math.radians(10), 30.0, 15.0]
    assert miss_breakdown(pred, _gts(here_off, here_ok))["width"] == 1


def test_thresholds_move_images_between_hit_and_their_cause():
    gt = [50.0, 50.0, 0.0, 30.0, 15.0]
    pred = torch.tensor([[50.0, 50.0, math.radians(20), 30.0, 15.0]], dtype=torch.float64)
    assert miss_breakdown(pred, _gts(gt))["hit"] == 1
    assert miss_breakdown(pred, _gts(gt), angle=math.radians(15))["angle"] == 1
    ranked = pred[:, None].expand(-1, 3, -1)                                   # (B, N, 5): row 0 counts
    assert miss_breakdown(ranked, _gts(gt))["hit"] == 1


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="gts must have shape"):
        classify_misses(torch.zeros(2, 5), torch.zeros(3, 1, 5))
    with pytest.raises(ValueError, match="preds must have shape"):
        classify_misses(torch.zeros(2, 4), torch.zeros(2, 1, 5))
