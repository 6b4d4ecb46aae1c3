"""Fast training path of the planar networks (zoo.planar.fast_train): the same loss, the same
gradient of every parameter and the same Adam steps as the plain modules, for every model and
Gaussian-GCNN flag combination; parameters, state_dict and checkpoints unchanged."""
import copy
import dataclasses
import itertools

import pytest
import torch
from torch import nn

from zoo.planar import GGCNN, GGCNN2, GaussianGCNN, GRConvNet
from zoo.planar import fast_train as ft

GAUSSIAN_FLAGS = [dict(dcn=d, glff=g, ggt=t, scales=s)
                  for d, g, t, s in itertools.product((False, True), (False, True), (False, True), (1, 3))]


def batch(model, size, n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    img = 0.6 + 0.1 * torch.rand(n, model.input_channels, size, size, generator=g, dtype=torch.float64)
    grasps = torch.full((n, 3, 5), float("nan"), dtype=torch.float64)
    for i in range(n):
        grasps[i, 0] = torch.tensor([0.4 * size + i, 0.5 * size, 0.4 * i - 0.3, 0.4 * size, 0.2 * size])
        grasps[i, 1] = torch.tensor([0.6 * size, 0.35 * size + i, 0.9 - 0.2 * i, 0.3 * size, 0.15 * size])
    return img, grasps


def make(cls, offsets=True, **kw):
    torch.manual_seed(0)
    model = cls(**kw).double()
    if offsets:       # non-zero DCN offsets: the sampling points leave the pixel grid
        g = torch.Generator().manual_seed(1)
        with torch.no_grad():
            for m in model.modules():
                if type(m).__name__ == "DeformConvBNReLU":
                    m.offset.weight.normal_(0, 0.1, generator=g)
                    m.offset.bias.normal_(0, 0.3, generator=g)
    return model


def pair(model):
    plain, fast = copy.deepcopy(model), copy.deepcopy(model)
    plain.net.fast_train, fast.net.fast_train = False, True
    return plain, fast


def loss_and_grads(model, img, grasps, seed=2):
    model.zero_grad(set_to_none=True)
    torch.manual_seed(seed)          # the same dropout masks on both paths
    loss = model.compute_loss(model(img), grasps)["loss"]
    loss.backward()
    return loss.detach(), {n: p.grad.detach().clone() for n, p in model.named_parameters()}


def assert_close_grads(ref, got, rtol=1e-4):
    # per tensor relative to its largest entry; a floor relative to the model's largest
    # gradient covers tensors whose exact gradient is 0 (a bias before batch norm)
    top = max(g.abs().max().item() for g in ref.values())
    for name, g in ref.items():
        err = (got[name] - g).abs().max().item()
        scale = max(g.abs().max().item(), 1e-8 * top)
        assert err <= rtol * scale, f"{name}: gradient differs by {err:.3g} (largest entry {g.abs().max().item():.3g})"


def check_parity(model, size, steps=3):
    img, grasps = batch(model, size)
    plain, fast = pair(model)
    lp, gp = loss_and_grads(plain, img, grasps)
    lf, gf = loss_and_grads(fast, img, grasps)
    assert torch.isfinite(lp) and lp > 0
    assert abs(lf.item() - lp.item()) <= 1e-10 * abs(lp.item())
    assert gp.keys() == gf.keys() and len(gp) == len(list(model.parameters()))
    assert_close_grads(gp, gf)
    # batch-norm running statistics move the same way
    for (n, a), (_, b) in zip(plain.named_buffers(), fast.named_buffers()):
        assert torch.allclose(a.float(), b.float(), rtol=1e-6, atol=1e-9), n
    # a short Adam run gives the same parameters
    plain.hp = dataclasses.replace(plain.hp, fast_train=False)
    for m in (plain, fast):
        opt = m.configure_optimizers()           # the fast path's is Adam's fused kernel
        assert bool(opt.defaults.get("fused")) is m.hp.fast_train
        for k in range(steps):
            opt.zero_grad()
            torch.manual_seed(10 + k)
            m.compute_loss(m(img), grasps)["loss"].backward()
            opt.step()
    start = model.state_dict()
    moved = 0
    for (n, a), (_, b) in zip(plain.named_parameters(), fast.named_parameters()):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-9), f"{n} differs after {steps} Adam steps"
        moved += not torch.equal(a, start[n])
    assert moved > len(start) // 2          # the steps did train


@pytest.mark.parametrize("cls, kw, size", [
    (GGCNN, {}, 36), (GGCNN, {}, 40), (GGCNN2, {}, 32), (GGCNN2, {"input_mode": "rgbd"}, 28),
    (GRConvNet, {"channels": 4, "dropout": 0.0}, 30), (GRConvNet, {"channels": 4, "dropout": 0.3}, 32),
])
def test_fast_training_path_gradients_and_steps_equal_the_plain_path(cls, kw, size):
    check_parity(make(cls, **kw), size)


@pytest.mark.parametrize("flags", GAUSSIAN_FLAGS, ids=lambda f: "-".join(f"{k}{int(v)}" for k, v in f.items()))
def test_fast_training_path_every_gaussian_gcnn_flag_combination(flags):
    check_parity(make(GaussianGCNN, channels=4, angle_bins=6, **flags), 40)


def test_fast_training_path_gaussian_gcnn_dcn_at_its_zero_offset_start_and_dropout():
    # the offsets start at zero (every sampling point on the pixel grid); dropout masks agree
    check_parity(make(GaussianGCNN, offsets=False, channels=4, angle_bins=6, dropout=0.2), 36)
    check_parity(make(GaussianGCNN, channels=4, angle_bins=6, dcn=True, glff=False, ggt=False, scales=1,
                      loss={"angle_loss": "softmax_ce", "positive_weight": 2.0}), 32)


@pytest.mark.parametrize("k, s, p, op", [(3, 2, 1, 1), (5, 2, 2, 1), (9, 3, 3, 1), (4, 2, 1, 1), (4, 2, 2, 1),
                                         (9, 1, 4, 0), (4, 2, 1, 0), (3, 3, 0, 0)])
@pytest.mark.parametrize("relu", [False, True])
def test_phase_transposed_convolution_gradcheck(k, s, p, op, relu):
    torch.manual_seed(0)
    m = nn.ConvTranspose2d(3, 2, k, stride=s, padding=p, output_padding=op).double()
    x = torch.randn(2, 3, 5, 6, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    ref = m(x)
    ref = ref.relu() if relu else ref
    got = ft.conv_transpose(x, m, relu=relu)
    assert got.shape == ref.shape and torch.allclose(got, ref, atol=1e-12)
    assert got.is_contiguous(memory_format=torch.channels_last)
    x.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: ft.conv_transpose(t, m, relu=relu), (x,))
    assert torch.autograd.gradcheck(lambda w: ft.conv_transpose(x.detach(), _with_weight(m, w), relu=relu),
                                    (m.weight.detach().clone().requires_grad_(True),))


def _with_weight(m, w):
    clone = copy.deepcopy(m)
    del clone.weight
    clone.weight = w
    return clone


def test_merged_heads_equal_the_separate_heads_and_send_gradients_to_each():
    torch.manual_seed(0)
    heads = nn.ModuleDict({"a": nn.Conv2d(5, 1, 3, padding=1), "b": nn.Conv2d(5, 4, 3, padding=1, bias=False),
                           "c": nn.Conv2d(5, 1, 3, padding=1)}).double()
    x = torch.randn(2, 5, 7, 7, dtype=torch.float64, requires_grad=True)
    got = ft.heads(x, heads, crop=(1, 2))
    for name, h in heads.items():
        assert torch.allclose(got[name], h(x)[:, :, 1:-2, 1:-2])
    sum(v.square().sum() for v in got.values()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in heads.parameters())


def test_fast_train_is_the_default_and_a_switch_and_state_dicts_are_the_same():
    for cls in (GGCNN, GGCNN2, GRConvNet, GaussianGCNN):
        on, off = cls(), cls(fast_train=False)
        assert on.net.fast_train is True and off.net.fast_train is False
        assert on.hparams["fast_train"] is True and off.hparams["fast_train"] is False
        assert on.state_dict().keys() == off.state_dict().keys()
        # a checkpoint of either path loads into the other
        off.load_state_dict(on.state_dict())
        for (n, a), (_, b) in zip(on.state_dict().items(), off.state_dict().items()):
            assert torch.equal(a, b), n


def test_unsupported_layers_are_an_explicit_error():
    with pytest.raises(NotImplementedError, match="fast training path: unsupported layer"):
        ft.sequential(torch.zeros(1, 2, 4, 4), nn.Sequential(nn.Conv2d(2, 2, 1), nn.GELU()))
    with pytest.raises(NotImplementedError, match="unsupported transposed convolution"):
        ft.conv_transpose(torch.zeros(1, 2, 4, 4), nn.ConvTranspose2d(2, 2, 3, stride=(1, 2)))


def test_gaussian_angle_targets_are_the_best_rectangles_labels_per_pixel():
    """ggt_targets gathers each rectangle's K labels per pixel: equal to labelling every pixel
    with the angle of the rectangle that gives its quality (one rectangle at a time here)."""
    import math

    from zoo.planar.targets import angle_bin_labels, ggt_targets, pixel_grid, rect_local_coords

    g = torch.Generator().manual_seed(3)
    h = w = 40
    rects = torch.stack([10 + 20 * torch.rand(2, 6, generator=g), 10 + 20 * torch.rand(2, 6, generator=g),
                         math.pi * (torch.rand(2, 6, generator=g) - 0.5), 8 + 10 * torch.rand(2, 6, generator=g),
                         3 + 5 * torch.rand(2, 6, generator=g)], -1)
    rects[1, 4:] = float("nan")
    t = ggt_targets(rects, (h, w), angle_bins=9, sigma_q=1 / 12, sigma_a=1.0, angle_overlap="best")
    grid = pixel_grid(h, w)
    for b in range(2):
        best = torch.zeros(h * w)
        angle = torch.zeros(9, h * w)
        for j in range(6):
            r = rects[b:b + 1, j:j + 1]
            if not torch.isfinite(r).all():
                continue
            u, v = rect_local_coords(r, grid)
            u, v = u[0, 0], v[0, 0]
            wid, jaw = r[0, 0, 3], r[0, 0, 4]
            inside = (u.abs() <= wid / 3 / 2) & (v.abs() <= jaw / 2)
            q = torch.exp(-0.5 * (u / (wid / 12)) ** 2 - 0.5 * (v / jaw) ** 2)
            better = inside & (q > best)
            best = torch.where(better, q, best)
            angle[:, better] = angle_bin_labels(r[0, 0, 2:3], 9, 1.0)[0][:, None]
        assert torch.allclose(t["quality"][b, 0].reshape(-1), best, atol=1e-6)
        assert torch.allclose(t["angle"][b].reshape(9, -1), angle, atol=1e-6)
        assert (angle.sum(0) > 0).sum() > 50          # the rectangles do cover pixels


def test_separable_rectangle_coordinates_equal_the_per_pixel_ones_bit_for_bit():
    from zoo.planar.targets import pixel_grid, rect_local_coords, rect_local_coords_grid

    g = torch.Generator().manual_seed(4)
    rects = torch.stack([40 * torch.rand(3, 5, generator=g), 30 * torch.rand(3, 5, generator=g),
                         3 * torch.rand(3, 5, generator=g) - 1.5, 10 * torch.rand(3, 5, generator=g),
                         5 * torch.rand(3, 5, generator=g)], -1)
    u, v = rect_local_coords(rects, pixel_grid(31, 43))
    us, vs = rect_local_coords_grid(rects, 31, 43)
    assert torch.equal(u, us) and torch.equal(v, vs)
