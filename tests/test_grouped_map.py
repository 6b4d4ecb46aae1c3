"""GroupedMAP against scikit-learn's average_precision_score (zoo/metrics/grouped_map.py)."""
import numpy as np
import pytest
import torch
from sklearn.metrics import average_precision_score

from zoo.metrics import GroupedMAP
from zoo.metrics.grouped_map import grouped_average_precision


def data(n=600, groups=7, seed=0, ties=True):
    g = torch.Generator().manual_seed(seed)
    scores = torch.rand(n, generator=g)
    if ties:
        scores = (scores * 12).round() / 12  # many tied scores
    labels = (torch.rand(n, generator=g) < 0.35).long()
    grp = torch.randint(0, groups, (n,), generator=g) * 10 + 3  # non-contiguous ids
    labels[grp == 23] = 0  # one group without a positive
    return scores, labels, grp


def sklearn_per_group(scores, labels, grp):
    out = {}
    for k in torch.unique(grp).tolist():
        m = grp == k
        if labels[m].sum() > 0:
            out[k] = average_precision_score(labels[m].numpy(), scores[m].numpy())
    return out


@pytest.mark.parametrize("ties", [False, True])
def test_matches_sklearn_per_group_and_mean(ties):
    scores, labels, grp = data(ties=ties)
    metric = GroupedMAP()
    for i in range(0, len(scores), 97):  # several updates
        metric.update(scores[i:i + 97], labels[i:i + 97], grp[i:i + 97])
    value = metric.compute()
    ref = sklearn_per_group(scores, labels, grp)
    assert metric.skipped == 1 and 23 not in ref
    ids, ap, npos = metric.per_group
    for k, a, p in zip(ids.tolist(), ap.tolist(), npos.tolist()):
        if k == 23:
            assert np.isnan(a) and p == 0
        else:
            assert a == pytest.approx(ref[k], abs=1e-9)
    assert float(value) == pytest.approx(np.mean(list(ref.values())), abs=1e-6)


def test_ignore_index_and_single_group():
    scores = torch.tensor([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    labels = torch.tensor([1, -1, 0, 1, -1, 0])
    m = GroupedMAP()
    m.update(scores, labels, torch.zeros(6, dtype=torch.long))
    # kept: (0.9, 1), (0.7, 0), (0.6, 1), (0.4, 0) -> AP = (1/1 + 2/3) / 2
    assert float(m.compute()) == pytest.approx((1 + 2 / 3) / 2)
    assert float(m.compute()) == pytest.approx(average_precision_score([1, 0, 1, 0], [0.9, 0.7, 0.6, 0.4]))


def test_no_positive_anywhere_is_nan_and_counted():
    m = GroupedMAP()
    m.update(torch.rand(5), torch.zeros(5, dtype=torch.long), torch.tensor([0, 0, 1, 1, 2]))
    assert torch.isnan(m.compute()) and m.skipped == 3


def test_states_concatenate_like_ddp():
    """Per-process states merged (what DDP's gather does with cat states) give the global figure."""
    scores, labels, grp = data(seed=3)
    whole = GroupedMAP()
    whole.update(scores, labels, grp)
    ranks = [GroupedMAP(), GroupedMAP()]
    ranks[0].update(scores[::2], labels[::2], grp[::2])
    ranks[1].update(scores[1::2], labels[1::2], grp[1::2])
    assert all(ranks[0]._reductions[k].__name__ == "dim_zero_cat" for k in ("scores", "labels", "groups"))
    ranks[0].merge_state(ranks[1])
    assert float(ranks[0].compute()) == pytest.approx(float(whole.compute()), abs=1e-7)


def test_reset_and_bad_input():
    m = GroupedMAP()
    m.update(torch.rand(4), torch.tensor([1, 0, 1, 0]), torch.zeros(4, dtype=torch.long))
    m.reset()
    m.update(torch.tensor([0.2, 0.9]), torch.tensor([1, 0]), torch.zeros(2, dtype=torch.long))
    assert float(m.compute()) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="one shape"):
        m.update(torch.rand(3), torch.ones(2), torch.zeros(3))
    with pytest.raises(ValueError, match="labels must be"):
        m.update(torch.rand(2), torch.tensor([2, 0]), torch.zeros(2))


def test_function_handles_empty_input():
    ids, ap, npos = grouped_average_precision(torch.zeros(0), torch.zeros(0), torch.zeros(0, dtype=torch.long))
    assert len(ids) == len(ap) == len(npos) == 0
