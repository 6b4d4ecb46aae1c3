"""Rectangle accuracy metric and its collection."""
import math
import warnings

import pytest
import torch
from torchmetrics import MetricCollection

from zoo.metrics import RectangleAccuracy, rectangle_accuracy_collection

NAN = float("nan")
GT = [50.0, 40.0, 0.3, 40.0, 20.0]


def _shift(r, along_axis):
    r = list(r)
    r[0] += along_axis * math.cos(r[2])
    r[1] -= along_axis * math.sin(r[2])
    return r


def _iou_shift(iou, width=40.0):
    """Shift along the axis giving two equal rectangles this IoU."""
    return width * (1 - iou) / (1 + iou)


def _far(r):
    return _shift(r, 500.0)


def _batch():
    """Four images; images 0 and 3 are correct at the default thresholds."""
    nan_row = [NAN] * 5
    turned = list(GT)
    turned[2] += math.radians(40)                            # right place, wrong angle
    preds = torch.tensor([
        _shift(GT, 2.0),                                     # matches its gt
        turned,                                              # angle off by 40 degrees
        _shift(GT, _iou_shift(0.2)),                         # IoU 0.2 only
        GT,                                                  # matches its second gt
    ])
    gts = torch.tensor([
        [GT, nan_row, nan_row],
        [GT, nan_row, nan_row],
        [GT, nan_row, nan_row],
        [_far(GT), GT, nan_row],
    ])
    return preds, gts


def test_known_batch():
    m = RectangleAccuracy()
    preds, gts = _batch()
    m.update(preds, gts)
    assert m.correct.item() == 2 and m.total.item() == 4
    out = m.compute()
    assert out.is_floating_point() and out.item() == pytest.approx(0.5)


def test_thresholds_change_the_result():
    preds, gts = _batch()
    loose = RectangleAccuracy(iou_threshold=0.15, angle_threshold=math.radians(45))
    loose.update(preds, gts)
    assert loose.compute().item() == pytest.approx(1.0)
    strict = RectangleAccuracy(iou_threshold=0.95)
    strict.update(preds, gts)
    assert strict.compute().item() == pytest.approx(0.25)    # only the exact copy in image 3


def test_nan_padding_and_nan_preds():
    m = RectangleAccuracy()
    nan_row = [NAN] * 5
    preds = torch.tensor([GT, [NAN] * 5, GT])
    gts = torch.tensor([
        [nan_row, nan_row, GT],                              # padding before the real gt
        [GT, nan_row, nan_row],                              # NaN prediction: wrong
        [nan_row, nan_row, nan_row],                         # no ground truth: wrong, counted
    ])
    m.update(preds, gts)
    assert (m.correct.item(), m.total.item()) == (1, 3)


def test_only_top1_is_used():
    preds = torch.tensor([
        [_far(GT), GT, GT],                                  # right answer only at rank 1
        [GT, _far(GT), _far(GT)],                            # right answer at rank 0
    ])
    gts = torch.tensor([[GT], [GT]])
    m = RectangleAccuracy()
    m.update(preds, gts)
    assert (m.correct.item(), m.total.item()) == (1, 2)
    m2 = RectangleAccuracy()
    m2.update(preds[:, 0], gts)                              # (B, 5) gives the same
    assert m2.compute() == m.compute()


def test_accumulates_and_resets():
    m = RectangleAccuracy()
    preds, gts = _batch()
    m.update(preds, gts)
    m.update(preds[:1], gts[:1])
    assert m.compute().item() == pytest.approx(3 / 5)
    m.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert m.compute().item() == 0.0


def test_empty_is_zero():
    m = RectangleAccuracy()
    m.update(torch.zeros(0, 5), torch.zeros(0, 3, 5))
    assert m.total.item() == 0 and m.compute().item() == 0.0


def test_merge_states_like_ddp():
    """Two ranks updating halves and summing their states equal one metric on everything."""
    g = torch.Generator().manual_seed(0)
    b = 40
    gts = torch.tensor(GT).repeat(b, 3, 1)
    gts[:, :, :2] += torch.randn(b, 3, 2, generator=g) * 10
    gts[:, 2] = NAN
    preds = gts[:, 0].clone()
    preds[:, :2] += torch.randn(b, 2, generator=g) * 12
    preds[:, 2] += torch.randn(b, generator=g) * 0.6

    full = RectangleAccuracy()
    full.update(preds, gts)
    assert 0 < full.correct.item() < b

    rank0, rank1 = RectangleAccuracy(), RectangleAccuracy()
    rank0.update(preds[:15], gts[:15])
    rank1.update(preds[15:], gts[15:])
    # what the "sum" reduction does across processes
    assert rank0.correct + rank1.correct == full.correct
    assert rank0.total + rank1.total == full.total
    rank0.merge_state(rank1)
    assert rank0.compute() == full.compute()


def test_metric_flags_and_states():
    m = RectangleAccuracy()
    assert RectangleAccuracy.higher_is_better is True
    assert RectangleAccuracy.full_state_update is False
    assert m._reductions["correct"] is not None and m._reductions["total"] is not None
    assert m.correct.dtype == torch.long and m.total.dtype == torch.long


@pytest.mark.parametrize("kwargs,name", [
    ({"iou_threshold": 0.0}, "iou_threshold"),
    ({"iou_threshold": 1.0}, "iou_threshold"),
    ({"iou_threshold": -0.2}, "iou_threshold"),
    ({"iou_threshold": float("nan")}, "iou_threshold"),
    ({"iou_threshold": "0.25"}, "iou_threshold"),
    ({"angle_threshold": 0.0}, "angle_threshold"),
    ({"angle_threshold": math.pi / 2 + 1e-6}, "angle_threshold"),
    ({"angle_threshold": 30}, "angle_threshold"),           # degrees by mistake
    ({"angle_threshold": True}, "angle_threshold"),
])
def test_threshold_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        RectangleAccuracy(**kwargs)


def test_angle_threshold_upper_bound_allowed():
    RectangleAccuracy(angle_threshold=math.pi / 2)


def test_shape_validation():
    m = RectangleAccuracy()
    with pytest.raises(ValueError, match="preds"):
        m.update(torch.zeros(2, 4), torch.zeros(2, 1, 5))
    with pytest.raises(ValueError, match="gts"):
        m.update(torch.zeros(2, 5), torch.zeros(3, 1, 5))
    with pytest.raises(ValueError, match="gts"):
        m.update(torch.zeros(2, 5), torch.zeros(2, 5))


def test_collection_keys():
    c = rectangle_accuracy_collection()
    assert isinstance(c, MetricCollection)
    assert set(c.keys()) == {"acc_iou25", "acc_iou30", "acc_iou35", "acc_iou40", "acc_iou45"}
    c = rectangle_accuracy_collection(ious=(0.25, 0.5), angles=(math.radians(30), math.radians(20)),
                                      prefix="val/")
    preds, gts = _batch()
    out = c(preds, gts)
    assert set(out) == {"val/acc_iou25", "val/acc_iou50", "val/acc_iou25_ang20", "val/acc_iou50_ang20"}
    with pytest.raises(ValueError, match="repeat"):
        rectangle_accuracy_collection(ious=(0.25, 0.251))


def test_collection_values_and_independent_states():
    """Metrics that agree on a first batch must still diverge later (no shared compute groups)."""
    c = rectangle_accuracy_collection()
    c.update(torch.tensor([GT]), torch.tensor([[GT]]))               # IoU 1: all correct
    pred = _shift(GT, _iou_shift(0.32))                              # IoU 0.32
    c.update(torch.tensor([pred]), torch.tensor([[GT]]))
    out = {k: v.item() for k, v in c.compute().items()}
    assert out == pytest.approx({"acc_iou25": 1.0, "acc_iou30": 1.0, "acc_iou35": 0.5,
                                 "acc_iou40": 0.5, "acc_iou45": 0.5})
    for k, metric in c.items():
        assert metric.iou_threshold == pytest.approx(int(k[-2:]) / 100)
