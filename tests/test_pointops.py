"""PointNet++ point ops against brute-force references (zoo/tog/pointops.py)."""
import numpy as np
import pytest
import torch

from zoo.tog.pointops import (FeaturePropagation, SetAbstraction, SetAbstractionMSG, ball_query, farthest_point_sample,
                              group, index_points, knn, square_distance, three_interpolate)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


pytestmark = pytest.mark.usefixtures("one_thread")


def cloud(b=2, n=200, seed=0, scale=0.1, dtype=torch.float64, device="cpu"):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(b, n, 3, generator=g, dtype=dtype) * scale).to(device)


def brute_fps(x: np.ndarray, n: int, first: int = 1) -> list[int]:
    picked = list(range(first))
    while len(picked) < n:
        d = np.array([min(np.sum((p - x[q]) ** 2) for q in picked) for p in x])
        picked.append(int(np.argmax(d)))
    return picked


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("first", [1, 4])
def test_fps_is_greedy_farthest(device, first):
    x = cloud(2, 60, seed=1, device=device)
    idx = farthest_point_sample(x, 20, first=first)
    assert idx.shape == (2, 20) and idx.dtype == torch.long
    for b in range(2):
        assert idx[b].tolist() == brute_fps(x[b].cpu().numpy(), 20, first)
        assert len(set(idx[b].tolist())) == 20


def test_fps_bad_first():
    with pytest.raises(ValueError, match="first"):
        farthest_point_sample(cloud(1, 10), 5, first=6)


@pytest.mark.parametrize("device", DEVICES)
def test_ball_query_exact_in_radius_padded_with_first(device):
    x = cloud(2, 300, seed=2, device=device)
    centres = torch.cat([x[:, :40], torch.full((2, 1, 3), 5.0, dtype=x.dtype, device=device)], 1)  # last: far from all
    radius, k = 0.025, 16
    idx = ball_query(x, centres, radius, k).cpu()
    d = torch.cdist(centres, x).cpu()
    n_full = n_partial = 0
    for b in range(2):
        for m in range(centres.shape[1]):
            inside = (d[b, m] <= radius).nonzero()[:, 0].tolist()
            if not inside:  # documented: the nearest point in every slot
                assert idx[b, m].tolist() == [int(d[b, m].argmin())] * k
                continue
            expect = inside[:k] + [inside[0]] * max(0, k - len(inside))
            assert idx[b, m].tolist() == expect
            n_full += len(inside) >= k
            n_partial += len(inside) < k
    assert n_full and n_partial  # both cases exercised


def test_ball_query_k_larger_than_cloud():
    x = cloud(1, 5, seed=3)
    idx = ball_query(x, x[:, :2], 10.0, 8)
    assert idx[0, 0].tolist() == [0, 1, 2, 3, 4, 0, 0, 0]


@pytest.mark.parametrize("device", DEVICES)
def test_knn_equals_sorted_cdist(device):
    x, q = cloud(2, 150, seed=4, device=device), cloud(2, 30, seed=5, device=device)
    d2, idx = knn(q, x, 7)
    d = torch.cdist(q, x)
    ref_d, ref_i = d.sort(-1)
    assert torch.equal(idx, ref_i[..., :7])
    torch.testing.assert_close(d2.sqrt(), ref_d[..., :7], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(square_distance(q, x), d ** 2, rtol=1e-9, atol=1e-12)


def test_knn_too_many():
    with pytest.raises(ValueError, match="k=9"):
        knn(cloud(1, 3), cloud(1, 8), 9)


def test_index_points_and_group():
    x = cloud(2, 50, seed=6)
    f = torch.randn(2, 50, 4, dtype=x.dtype)
    idx = torch.randint(0, 50, (2, 5, 3))
    c = x[:, :5]
    out = group(x, f, c, idx)
    assert out.shape == (2, 5, 3, 7)
    for b in range(2):
        for m in range(5):
            for j in range(3):
                i = idx[b, m, j]
                torch.testing.assert_close(out[b, m, j], torch.cat([x[b, i] - c[b, m], f[b, i]]))
    assert torch.equal(index_points(f, idx[:, 0, 0]), f[torch.arange(2), idx[:, 0, 0]])
    assert group(x, None, c, idx).shape == (2, 5, 3, 3)


@pytest.mark.parametrize("device", DEVICES)
def test_three_interpolate_is_inverse_distance_weighting(device):
    known, dense = cloud(2, 40, seed=7, device=device), cloud(2, 25, seed=8, device=device)
    feats = torch.randn(2, 40, 5, dtype=known.dtype, generator=torch.Generator().manual_seed(0)).to(device)
    out = three_interpolate(dense, known, feats).cpu()
    known, dense, feats = known.cpu(), dense.cpu(), feats.cpu()
    for b in range(2):
        for n in range(25):
            d = ((known[b] - dense[b, n]) ** 2).sum(-1).sqrt()
            near = d.argsort()[:3]
            w = 1.0 / (d[near] ** 2 + 1e-8)
            ref = (w[:, None] * feats[b, near]).sum(0) / w.sum()
            torch.testing.assert_close(out[b, n], ref, rtol=1e-9, atol=1e-9)
    # a single known point (a global feature) is broadcast to every point
    one = three_interpolate(dense, known[:, :1], feats[:, :1])
    assert torch.equal(one, feats[:, :1].expand(-1, 25, -1))


def test_set_abstraction_matches_manual_grouping():
    torch.manual_seed(0)
    x = cloud(2, 120, seed=9, dtype=torch.float32)
    f = torch.randn(2, 120, 2)
    sa = SetAbstraction(16, 0.03, 8, 2, [8, 12]).eval()
    new_xyz, new_f = sa(x, f)
    assert new_xyz.shape == (2, 16, 3) and new_f.shape == (2, 16, 12)
    fps = farthest_point_sample(x, 16)
    for b in range(2):
        assert torch.equal(new_xyz[b], x[b, fps[b]])
        for m in (0, 7, 15):
            c = new_xyz[b, m]
            inside = ((x[b] - c).norm(dim=-1) <= 0.03).nonzero()[:, 0][:8]
            rows = torch.cat([x[b, inside] - c, f[b, inside]], -1)  # padding repeats a row: max unchanged
            torch.testing.assert_close(new_f[b, m], sa.mlp(rows).amax(0), rtol=1e-5, atol=1e-5)
    g_xyz, g_f = SetAbstraction(None, None, None, 2, [8], group_all=True)(x, f)
    assert g_xyz.shape == (2, 1, 3) and g_f.shape == (2, 1, 8)


def test_msg_concatenates_scales_and_fp_shapes():
    torch.manual_seed(0)
    x = cloud(2, 100, seed=10, dtype=torch.float32)
    msg = SetAbstractionMSG(20, [0.02, 0.05], [4, 8], 0, [[6], [10]]).eval()
    new_xyz, new_f = msg(x)
    assert new_f.shape == (2, 20, 16) and msg.out_channels == 16
    single = SetAbstraction(20, 0.05, 8, 0, [10]).eval()
    single.mlp.load_state_dict(msg.mlps[1].state_dict())
    torch.testing.assert_close(single(x)[1], new_f[..., 6:])
    fp = FeaturePropagation(16 + 3, [7])
    assert fp(x, new_xyz, x, new_f).shape == (2, 100, 7)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cpu_and_cuda_agree():
    x = cloud(2, 300, seed=11, dtype=torch.float32)
    for fn in (lambda y: farthest_point_sample(y, 32), lambda y: ball_query(y, y[:, :20], 0.02, 8),
               lambda y: knn(y[:, :20], y, 5)[1]):
        assert torch.equal(fn(x), fn(x.cuda()).cpu())
