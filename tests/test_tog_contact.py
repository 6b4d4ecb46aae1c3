"""TOG-v2's compiled grasp-head kernels (zoo/tog/contact.py) against the torch path they replace."""
import numpy as np
import pytest
import torch

from zoo.geometry.poses import control_points
from zoo.tog import TOGv2, contact
from zoo.tog.pointops import knn

pytestmark = [pytest.mark.usefixtures("one_thread"),
              pytest.mark.skipif(not contact.available(), reason="numba is not installed")]


def brute_knn_sets(query, xyz, k):
    d2 = ((query[:, None].astype(np.float64) - xyz[None].astype(np.float64)) ** 2).sum(-1)
    return np.sort(d2, 1)[:, :k], d2


def random_poses(n, gen, spread=0.05):
    q = torch.randn(n, 4, generator=gen)
    q = q / q.norm(dim=1, keepdim=True)
    w, x, y, z = q.unbind(1)
    rot = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                       2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                       2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1).view(n, 3, 3)
    poses = torch.eye(4).repeat(n, 1, 1)
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = torch.randn(n, 3, generator=gen) * spread
    return poses


@pytest.mark.parametrize("shape", ["ellipsoid", "flat", "line", "duplicates", "tiny"])
def test_grid_knn_is_exact(shape):
    rng = np.random.default_rng(3)
    n = {"tiny": 17, "duplicates": 300}.get(shape, 700)
    xyz = rng.normal(size=(n, 3))
    if shape == "ellipsoid":
        xyz = xyz / np.linalg.norm(xyz, axis=1, keepdims=True) * [1.6, 1.0, 0.8]
    elif shape == "flat":
        xyz[:, 2] = 0.0
    elif shape == "line":
        xyz[:, 1:] = 0.0
    elif shape == "duplicates":
        xyz = np.concatenate([xyz, xyz[rng.integers(0, n, 400)]])
    xyz = xyz.astype(np.float32)
    # queries on, near and far from the cloud (tens of cloud sizes away)
    query = np.concatenate([xyz[:50] + rng.normal(size=xyz[:50].shape) * 0.01, rng.normal(size=(300, 3)) * 2,
                            rng.normal(size=(20, 3)) * 40]).astype(np.float32)
    for k in (1, 4, 16, 17):
        if k > len(xyz):
            continue
        idx, ambiguous = contact.grid_knn(query, xyz, k)
        want, d2 = brute_knn_sets(query, xyz, k)
        got = np.sort(np.take_along_axis(d2, idx, 1), 1)
        assert idx.shape == (len(query), k) and (idx >= 0).all() and (idx < len(xyz)).all()
        assert all(len(set(row)) == k for row in idx), "an index repeats within a row"
        np.testing.assert_array_equal(got, want)
        if shape == "duplicates":
            assert not ambiguous.all()


def test_grid_knn_flags_ties_at_the_kth_neighbour():
    # query at the origin, points on a sphere: every distance ties -> flagged (unless k = N)
    xyz = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [3, 0, 0]], np.float32)
    q = np.zeros((1, 3), np.float32)
    assert contact.grid_knn(q, xyz, 2)[1][0]
    assert not contact.grid_knn(q, xyz, 6)[1][0]          # the 7th is well beyond the 6th
    # the same point twice at the boundary is no ambiguity (same coordinates, same features)
    xyz2 = np.array([[1, 0, 0], [2, 0, 0], [2, 0, 0], [5, 0, 0]], np.float32)
    assert not contact.grid_knn(q, xyz2, 2)[1][0]
    with pytest.raises(ValueError, match="k=5"):
        contact.grid_knn(q, xyz2, 5)
    with pytest.raises(ValueError, match="finite"):
        contact.grid_knn(np.full((1, 3), np.nan, np.float32), xyz2, 2)


def perturbed_v2(seed=0, **kwargs):
    """A TOG-v2 with random weights and LayerNorm affines away from their (1, 0) init, negative
    scales included, so that no step of the fused kernel can lean on the initial values."""
    torch.manual_seed(seed)
    model = TOGv2(**kwargs).eval()
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.LayerNorm):
                m.weight.copy_(torch.randn_like(m.weight))
                m.bias.copy_(torch.randn_like(m.bias) * 0.5)
    return model


@pytest.mark.parametrize("case,threads", [("default", 1), ("resampled", 1), ("near", 1), ("default", 2)])
def test_fast_grasp_logits_match_the_torch_path(case, threads):
    gen = torch.Generator().manual_seed(1)
    model = perturbed_v2()
    n_pts = 300 if case == "resampled" else 1024  # resampled: the cloud holds repeated points
    pts = torch.randn(n_pts, 3, generator=gen)
    pts = pts / pts.norm(dim=1, keepdim=True) * torch.tensor([0.08, 0.05, 0.04])
    poses = random_poses(1500, gen, spread=0.01 if case == "near" else 0.05)
    cps = torch.as_tensor(control_points(poses), dtype=torch.float32)[None]
    with torch.no_grad():
        enc = model.encode(model.resample(pts)[None], torch.tensor([0]), torch.tensor([-1]))
        ref = model.grasp_logits(enc, cps, reference=True)
        torch.set_num_threads(threads)  # two: the kernels split the queries over two threads
        fast = model.grasp_logits(enc, cps)
        torch.set_num_threads(1)
    assert fast.shape == ref.shape == (1, 1500)
    assert (torch.sigmoid(fast) - torch.sigmoid(ref)).abs().max() <= 1e-5
    assert (fast - ref).abs().max() <= 1e-4 * max(1.0, ref.abs().max().item())


def test_score_uses_the_kernels_and_agrees_with_the_torch_path(monkeypatch):
    gen = torch.Generator().manual_seed(2)
    model = perturbed_v2(seed=1, knn=8, contact_width=16, width=8)
    pts = torch.randn(1024, 3, generator=gen) * 0.04
    poses = random_poses(700, gen)
    calls = []
    real = contact.contact_features
    monkeypatch.setattr(contact, "contact_features", lambda *a, **kw: calls.append(1) or real(*a, **kw))
    torch.set_num_threads(2)  # the kernels split the queries over the intra-op threads (the fixture restores 1)
    fast = model.score(pts.numpy(), 0, poses.numpy())
    torch.set_num_threads(1)
    assert calls, "score() did not use the compiled kernels"
    monkeypatch.setenv("GRASPZOO_NO_NUMBA", "1")
    calls.clear()
    plain = model.score(pts.numpy(), 0, poses.numpy())
    assert not calls
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-5)


def test_training_forward_keeps_the_differentiable_path(monkeypatch):
    model = perturbed_v2(seed=2).train()
    monkeypatch.setattr(contact, "contact_features", lambda *a, **kw: pytest.fail("kernel used under autograd"))
    gen = torch.Generator().manual_seed(3)
    pts = torch.randn(2, 1024, 3, generator=gen) * 0.04
    cps = torch.as_tensor(control_points(random_poses(2 * 8, gen).view(2, 8, 4, 4)), dtype=torch.float32)
    enc = model.encode(pts, torch.tensor([0, 1]), torch.tensor([0, 1]))
    model.grasp_logits(enc, cps).sum().backward()
    assert model.contact_in.weight.grad is not None and model.contact_in.weight.grad.abs().sum() > 0


def test_ambiguous_queries_take_the_torch_neighbours():
    # control points at the centre of a ring of equidistant points: the k-th neighbour is a tie
    model = perturbed_v2(seed=3, knn=5)
    ang = torch.linspace(0, 2 * np.pi, 33)[:-1]
    ring = torch.stack([ang.cos(), ang.sin(), torch.zeros_like(ang)], 1) * 0.03
    pts = torch.cat([ring, torch.randn(1024 - 32, 3, generator=torch.Generator().manual_seed(4)) * 0.02 + 0.2])
    poses = torch.eye(4).repeat(3, 1, 1)
    cps = torch.as_tensor(control_points(poses), dtype=torch.float32)[None]
    cps[0, :, :, :] = 0.0  # all six control points at the ring's centre
    with torch.no_grad():
        enc = model.encode(pts[None], torch.tensor([0]), torch.tensor([-1]))
        q = (cps / model.hparams.coord_scale).reshape(-1, 3)
        assert contact.grid_knn(q.numpy(), enc["xyz"][0].numpy(), 5)[1].all()
        ref = model.grasp_logits(enc, cps, reference=True)
        fast = model.grasp_logits(enc, cps)
    torch.testing.assert_close(fast, ref, rtol=0, atol=1e-5)
    assert knn(q[None], enc["xyz"], 5)[1].shape == (1, 18, 5)


@pytest.mark.parametrize("n", [64, 134, 1024])
def test_point_op_kernels_give_the_torch_indices(n):
    from zoo.tog.pointops import ball_query, farthest_point_sample, reference_ops, square_distance

    gen = torch.Generator().manual_seed(n)
    x = torch.randn(3, n, 3, generator=gen) * 0.05
    x[:, n // 2:] = x[:, : n - n // 2]  # repeated points: ties everywhere
    centres = x[:, :20]
    d2 = square_distance(centres, x)
    with reference_ops():
        want_fps = [farthest_point_sample(x, min(100, n), first) for first in (1, 6)]
        want_bq = [ball_query(x, centres, r, 16, d2=d2) for r in (1e-4, 0.02, 0.3)]
        want_knn = knn(centres, x, 5)
    for first, want in zip((1, 6), want_fps):
        assert torch.equal(farthest_point_sample(x, min(100, n), first), want)
    # more samples than points (they repeat) and fewer points than ball-query slots
    with reference_ops():
        want_more = farthest_point_sample(x[:, :40], 64)
        want_few = ball_query(x[:, :10], centres, 0.05, 16)
    assert torch.equal(farthest_point_sample(x[:, :40], 64), want_more)
    assert torch.equal(ball_query(x[:, :10], centres, 0.05, 16), want_few)
    for r, want in zip((1e-4, 0.02, 0.3), want_bq):
        assert torch.equal(ball_query(x, centres, r, 16, d2=d2), want)
    d, i = knn(centres, x, 5)
    assert torch.equal(d, want_knn[0])
    # equal distances may come in another order than topk's: compare the distances they select
    assert torch.equal(torch.gather(square_distance(centres, x), -1, i), want_knn[0])


def _batch(b=4, g=16, seed=0):
    gen = torch.Generator().manual_seed(seed)
    pts = torch.randn(b, 1024, 3, generator=gen)
    pts = pts / pts.norm(dim=-1, keepdim=True) * torch.tensor([0.08, 0.05, 0.04])
    cps = torch.as_tensor(control_points(random_poses(b * g, gen).view(b, g, 4, 4)), dtype=torch.float32)
    labels = torch.randint(-1, 2, (b, g), generator=gen).float()
    labels[:, 0] = 1.0
    return {"points": pts, "task": torch.arange(b) % 3, "object_class": torch.arange(b) % 2, "control_points": cps, "labels": labels}


@pytest.mark.parametrize("name,kwargs", [("v2", {}), ("v2", {"affordance_weight": 0.0, "graph": True}), ("v1", {}),
                                         ("v1", {"graph": False, "grasp_chunk": 7})])
def test_training_gradients_match_the_original_ops(name, kwargs):
    """Loss and every parameter's gradient of a training step: the kernels, ``index_select`` and
    ``max`` pooling against the original torch ops (``reference_ops``), <= 1e-4 relative."""
    from zoo.tog import TOGv1
    from zoo.tog.pointops import reference_ops

    torch.manual_seed(0)
    model = (perturbed_v2(**kwargs) if name == "v2" else TOGv1(**kwargs)).train()
    batch = _batch()

    def step():
        model.zero_grad()
        torch.manual_seed(7)  # class dropout
        loss = model.compute_loss(model(batch), batch)["loss"]
        loss.backward()
        return loss.detach(), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}

    with reference_ops():
        loss_ref, grads_ref = step()
    loss, grads = step()
    assert grads.keys() == grads_ref.keys() and len(grads) > 10
    torch.testing.assert_close(loss, loss_ref, rtol=1e-5, atol=0)
    for n, g in grads_ref.items():
        err = (grads[n] - g).norm() / g.norm().clamp_min(1e-12)
        assert err <= 1e-4, f"{n}: relative gradient error {err:.2e}"


def test_kernels_run_in_a_forked_child_after_the_parent_used_its_threads():
    import multiprocessing as mp

    rng = np.random.default_rng(0)
    xyz, q = rng.normal(size=(200, 3)).astype(np.float32), rng.normal(size=(600, 3)).astype(np.float32)
    torch.set_num_threads(2)
    want = contact.grid_knn(q, xyz, 4)[0]  # 600 queries over two threads: the pool exists now
    torch.set_num_threads(1)
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        got = pool.apply_async(_child_knn, (q, xyz)).get(timeout=120)
    np.testing.assert_array_equal(np.sort(got, 1), np.sort(want, 1))


def _child_knn(q, xyz):
    torch.set_num_threads(2)
    return contact.grid_knn(q, xyz, 4)[0]


def test_grid_knn_does_not_depend_on_query_order_or_threads():
    # the search of each query starts from a bound carried over from the previous query (in the
    # order of query_order), and the queries are split over the threads: neither changes a set
    rng = np.random.default_rng(5)
    xyz = rng.normal(size=(900, 3)).astype(np.float32)
    xyz = xyz / np.linalg.norm(xyz, axis=1, keepdims=True) * [1.6, 1.0, 0.8]
    query = np.concatenate([rng.normal(size=(1500, 3)) * 2, xyz[:300] + 1e-3, rng.normal(size=(200, 3)) * 30]).astype(np.float32)
    want = np.sort(brute_knn_sets(query, xyz, 16)[0], 1)
    d2 = brute_knn_sets(query, xyz, 16)[1]
    shuffle = rng.permutation(len(query))
    for threads in (1, 2):
        torch.set_num_threads(threads)
        idx, flag = contact.grid_knn(query, xyz, 16)
        idx_s, flag_s = contact.grid_knn(query[shuffle], xyz, 16)
        torch.set_num_threads(1)
        np.testing.assert_array_equal(np.sort(np.take_along_axis(d2, idx, 1), 1), want)
        np.testing.assert_array_equal(np.sort(idx_s, 1), np.sort(idx[shuffle], 1))
        np.testing.assert_array_equal(flag_s, flag[shuffle])
    perm = contact._kernels().query_order(query.astype(np.float64), 0.5)
    assert np.array_equal(np.sort(perm), np.arange(len(query)))


def _pooled_torch(pre, query, wx, idx, ln1, lin, ln2):
    h = torch.from_numpy(pre)[torch.from_numpy(idx)] - (torch.from_numpy(query) @ torch.from_numpy(wx).T)[:, None]
    return torch.relu(ln2(lin(torch.relu(ln1(h))))).amax(1)


@pytest.mark.parametrize("threads,chunk", [(1, 1024), (1, 100), (2, 1024), (2, 77)])
def test_pooled_contacts_match_the_torch_ops(monkeypatch, threads, chunk):
    # blocks of CHUNK queries (a last one shorter), one or two threads: the torch formula to 1e-5,
    # and torch's thread count as it was
    torch.manual_seed(0)
    ln1, lin, ln2 = torch.nn.LayerNorm(24), torch.nn.Linear(24, 20), torch.nn.LayerNorm(20)
    with torch.no_grad():
        for norm in (ln1, ln2):
            norm.weight.copy_(torch.randn_like(norm.weight))  # negative scales: the max of LN2 flips to a min
            norm.bias.copy_(torch.randn_like(norm.bias))
    rng = np.random.default_rng(1)
    pre = rng.normal(size=(500, 24)).astype(np.float32)
    query = rng.normal(size=(1111, 3)).astype(np.float32)
    wx = rng.normal(size=(24, 3)).astype(np.float32)
    idx = rng.integers(0, 500, size=(1111, 7))
    monkeypatch.setattr(contact, "CHUNK", chunk)
    torch.set_num_threads(threads)
    got = contact.pooled_contacts(pre, query, wx, idx, ln1, lin, ln2)
    assert torch.get_num_threads() == threads
    torch.set_num_threads(1)
    with torch.no_grad():
        want = _pooled_torch(pre, query, wx, idx, ln1, lin, ln2).numpy()
    assert got.shape == (1111, 20) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)


def test_score_takes_every_grasp_in_one_call_on_the_kernels(monkeypatch):
    # score_chunk bounds the torch path's (6G, k, C) tensor; the kernels hold a block of queries
    # at a time, so score() hands them every grasp at once, with the torch path's scores
    gen = torch.Generator().manual_seed(6)
    model = perturbed_v2(seed=4, knn=8, contact_width=16, width=8, score_chunk=64)
    pts = torch.randn(1024, 3, generator=gen) * 0.04
    poses = random_poses(300, gen)
    calls = []
    real = contact.contact_features
    monkeypatch.setattr(contact, "contact_features", lambda *a, **kw: calls.append(a[2].shape[0]) or real(*a, **kw))
    fast = model.score(pts.numpy(), 0, poses.numpy())
    assert calls == [300 * 6]
    with contact.torch_only():
        plain = model.score(pts.numpy(), 0, poses.numpy())
    np.testing.assert_allclose(fast, plain, rtol=0, atol=1e-5)
