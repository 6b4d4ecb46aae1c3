"""Fast inference path (zoo.planar.fast) and batched decoding: same function as the training path."""
import itertools
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from zoo.planar import GGCNN, GGCNN2, GaussianGCNN, GRConvNet
from zoo.planar.decode import _box_max, decode_at_peaks, decode_grasps, find_peaks, gaussian_blur
from zoo.planar.fast import FastPlanarNet, PhaseConvTranspose


def randomise(model, seed=0):
    """Random BN statistics / affine parameters (so BN folding is exercised) and non-zero DCN offsets."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                n = m.num_features
                m.running_mean.copy_(0.1 * torch.randn(n, generator=g))
                m.running_var.copy_(0.5 + torch.rand(n, generator=g))
                m.weight.copy_(0.5 + torch.rand(n, generator=g))
                m.bias.copy_(0.1 * torch.randn(n, generator=g))
            if type(m).__name__ == "DeformConvBNReLU":
                m.offset.weight.normal_(0, 0.3, generator=g)
                m.offset.bias.normal_(0, 0.5, generator=g)
    return model.eval()


def training_maps(model, x):
    return model(x, all_scales=False) if isinstance(model, GaussianGCNN) else model(x)


def assert_same_maps(model, x, tol=1e-4):
    fast = model.to_inference()
    assert isinstance(fast, FastPlanarNet)
    with torch.inference_mode():
        ref = training_maps(model, x)
        got = fast(x)
    assert set(got) == set(ref)
    for k in ref:
        assert got[k].shape == ref[k].shape, k
        assert (got[k] - ref[k]).abs().max().item() <= tol, k


@pytest.mark.parametrize("cls,sizes", [
    (GGCNN, [(300, 300), (144, 168)]),
    (GGCNN2, [(300, 300), (61, 77)]),
    (lambda: GRConvNet(), [(224, 224)]),
    (lambda: GRConvNet(channels=8, input_mode="rgbd"), [(61, 77), (224, 224)]),
])
def test_fast_path_equals_training_path(cls, sizes):
    torch.manual_seed(0)
    model = randomise(cls())
    for h, w in sizes:
        x = 0.5 + 0.3 * torch.rand(1 if h * w > 60000 else 2, model.input_channels, h, w)
        assert_same_maps(model, x)


@pytest.mark.parametrize("dcn,glff,ggt", list(itertools.product([False, True], repeat=3)))
@pytest.mark.parametrize("scales", [1, 3])
def test_fast_path_every_gaussian_gcnn_flag_combination(dcn, glff, ggt, scales):
    torch.manual_seed(1)
    model = randomise(GaussianGCNN(dcn=dcn, glff=glff, ggt=ggt, scales=scales, channels=4))
    h, w = (64, 64) if scales == 1 else (50, 77)
    assert_same_maps(model, 0.5 + 0.3 * torch.rand(2, 1, h, w))


def test_fast_path_default_gaussian_gcnn_at_224():
    torch.manual_seed(2)
    model = randomise(GaussianGCNN())
    assert_same_maps(model, 0.5 + 0.3 * torch.rand(1, 1, 224, 224))


@pytest.mark.parametrize("k,s,p,op", [(9, 3, 3, 1), (5, 2, 2, 1), (3, 2, 1, 1), (4, 2, 1, 0), (4, 2, 1, 1),
                                      (4, 2, 2, 1), (9, 1, 4, 0), (2, 2, 0, 0), (3, 3, 0, 2), (7, 3, 5, 0),
                                      (1, 2, 0, 1)])
@pytest.mark.parametrize("relu", [False, True])
def test_phase_convolution_equals_transposed_convolution(k, s, p, op, relu):
    torch.manual_seed(k * 100 + s * 10 + p)
    convt = torch.nn.ConvTranspose2d(3, 5, k, stride=s, padding=p, output_padding=op)
    phase = PhaseConvTranspose(convt, relu=relu)
    for n in (3, 6, 11):
        x = torch.randn(2, 3, n, n + 3)
        with torch.no_grad():
            ref = convt(x).relu() if relu else convt(x)
            got = phase(x.contiguous(memory_format=torch.channels_last))
        assert got.shape == ref.shape
        assert torch.allclose(got, ref, atol=1e-5)


@pytest.mark.parametrize("cls", [GGCNN, lambda: GaussianGCNN(dcn=True, glff=True, ggt=True)])
def test_batches_run_in_cache_sized_chunks_give_the_same_maps(cls):
    torch.manual_seed(0)
    fast = randomise(cls()).to_inference()
    assert fast.bytes_per_pixel >= 4 * 8                   # at least an 8-channel float map per pixel
    x = 0.5 + 0.3 * torch.rand(5, 1, 48, 48)
    with torch.inference_mode():
        fast.chunk_bytes = 0
        whole = fast(x)
        assert fast._chunk_size(x) == 5
        fast.chunk_bytes = int(2.5 * fast.bytes_per_pixel * 48 * 48)
        assert fast._chunk_size(x) == 2                     # chunks of 2, 2, 1
        chunked = fast(x)
    for k in whole:
        assert chunked[k].shape == whole[k].shape
        torch.testing.assert_close(chunked[k], whole[k], atol=1e-5, rtol=0)


def test_training_path_and_weights_untouched():
    model = GRConvNet(channels=8).train()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    fast = model.to_inference()
    assert model.training and not fast.training
    after = model.state_dict()
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)
    assert not any(p.requires_grad for p in fast.parameters())


def scene(shape, seed):
    rng = np.random.default_rng(seed)
    d = (0.7 + 0.002 * rng.standard_normal(shape)).astype(np.float32)
    y, x = rng.integers(10, shape[0] - 40), rng.integers(10, shape[1] - 40)
    d[y:y + 30, x:x + 18] = 0.64
    d[5:9, 5:9] = 0.0       # a hole to inpaint
    return d


def test_predict_grasps_fast_equals_training_path_and_batches():
    torch.manual_seed(0)
    model = GGCNN(quality_threshold=0.0)
    with torch.no_grad():
        model.net.heads["quality"].bias.fill_(1.0)        # random weights: lift quality above the threshold
    depths = [scene((120, 132), s) for s in range(3)]
    fast_rows = [model.predict_grasps(d, n=4) for d in depths]
    model.fast_inference = False
    slow_rows = [model.predict_grasps(d, n=4) for d in depths]
    model.fast_inference = True
    for a, b in zip(fast_rows, slow_rows):
        assert a.shape == b.shape and len(a) > 0
        np.testing.assert_allclose(a, b, atol=1e-4)
    batched = model.predict_grasps(depths + [scene((96, 108), 7)], n=4)     # two sizes in one call
    stacked = model.predict_grasps(np.stack(depths), n=4)
    assert isinstance(batched, list) and len(batched) == 4 and len(stacked) == 3
    for a, b, c in zip(fast_rows, batched, stacked):
        np.testing.assert_allclose(a, b, atol=1e-4)
        np.testing.assert_allclose(a, c, atol=1e-4)
    np.testing.assert_allclose(batched[3], model.predict_grasps(scene((96, 108), 7), n=4), atol=1e-4)


def test_inference_cache_follows_weight_changes():
    torch.manual_seed(0)
    model = GGCNN(quality_threshold=0.0)
    with torch.no_grad():
        model.net.heads["quality"].bias.fill_(1.0)
    d = scene((96, 96), 1)
    first = model.predict_grasps(d, n=3)
    assert len(first) == 3
    with torch.no_grad():
        for p in model.net.decoder.parameters():
            p.add_(0.3 * torch.randn_like(p))            # in place, as an optimiser step
    changed = model.predict_grasps(d, n=3)
    model.fast_inference = False
    np.testing.assert_allclose(changed, model.predict_grasps(d, n=3), atol=1e-4)
    assert changed.shape != first.shape or not np.allclose(changed, first)


# -- decoding ---------------------------------------------------------------------------------------
def brute_force_peaks(q: np.ndarray, n: int, window: int, threshold: float) -> list[tuple[int, int]]:
    """peak_local_max-style reference: a pixel is a peak when it is > threshold and the maximum of
    its window (clipped at the border); the n highest, as (row, col)."""
    h, w = q.shape
    r = window // 2
    peaks = []
    for y in range(h):
        for x in range(w):
            v = q[y, x]
            if v > threshold and v >= q[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1].max():
                peaks.append((v, y, x))
    peaks.sort(key=lambda t: -t[0])
    return [(y, x) for _, y, x in peaks[:n]]


def blur_np(x: np.ndarray, sigma: float) -> np.ndarray:
    r = max(1, math.ceil(3 * sigma))
    t = np.arange(-r, r + 1)
    k = np.exp(-0.5 * (t / sigma) ** 2)
    k /= k.sum()
    p = np.pad(x.astype(np.float64), r, mode="reflect")
    rows = sum(k[i] * p[:, i:i + x.shape[1]] for i in range(2 * r + 1))
    return sum(k[i] * rows[i:i + x.shape[0]] for i in range(2 * r + 1))


def peak_maps(b, h, w, peaks_per_image, seed, separation):
    """Sums of Gaussian blobs with distinct heights at centres more than ``separation`` apart."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    maps = np.zeros((b, h, w))
    for i in range(b):
        centres = []
        for _ in range(10000):
            if len(centres) == peaks_per_image:
                break
            c = rng.integers(0, [h, w])
            if all(np.hypot(*(c - o)) > separation for o in centres):
                centres.append(c)
        assert len(centres) == peaks_per_image, "test setup: peaks do not fit"
        heights = rng.permutation(np.linspace(0.3, 0.95, peaks_per_image))
        for (cy, cx), a in zip(centres, heights):
            maps[i] += a * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * 3.0 ** 2))
    return maps


def test_batched_decoder_equals_brute_force_peaks_and_per_image_loop():
    b, h, w, window = 4, 70, 90, 11
    q = peak_maps(b, h, w, 6, seed=3, separation=2 * window)
    rng = np.random.default_rng(4)
    cos_sin = rng.uniform(-1, 1, (b, 2, h, w))
    width = rng.uniform(0.1, 0.5, (b, 1, h, w))
    t = lambda a: torch.tensor(a, dtype=torch.float32)  # noqa: E731
    kw = dict(n=8, window=window, threshold=0.2, quality_sigma=0.0, angle_sigma=1.5, width_sigma=1.0, max_width=150.0)
    rows = decode_at_peaks(t(q[:, None]), t(cos_sin), t(width), **kw)
    assert rows.shape == (b, 8, 6)
    for i in range(b):
        ref = brute_force_peaks(q[i], 8, window, 0.2)
        found = rows[i][torch.isfinite(rows[i, :, 0])]
        assert [(int(r[1]), int(r[0])) for r in found] == ref               # same peaks, same order
        cs = np.stack([blur_np(cos_sin[i, c], 1.5) for c in range(2)])
        wd = blur_np(width[i, 0], 1.0) * 150
        for r in found:
            y, x = int(r[1]), int(r[0])
            assert float(r[2]) == pytest.approx(0.5 * math.atan2(cs[1, y, x], cs[0, y, x]), abs=1e-5)
            assert float(r[3]) == pytest.approx(wd[y, x], abs=1e-3)
            assert float(r[4]) == pytest.approx(0.5 * float(r[3]))
            assert float(r[5]) == pytest.approx(q[i, y, x], abs=1e-6)
        one = decode_at_peaks(t(q[i:i + 1, None]), t(cos_sin[i:i + 1]), t(width[i:i + 1]), **kw)
        assert torch.allclose(one[0], rows[i], equal_nan=True, atol=1e-5)


def test_decode_at_peaks_equals_decode_of_whole_smoothed_maps():
    torch.manual_seed(0)
    q = gaussian_blur(torch.rand(3, 1, 60, 80), 3.0) * 2 - 0.4
    cs, wd = torch.randn(3, 2, 60, 80), torch.rand(3, 1, 60, 80)
    fast = decode_at_peaks(q, cs, wd, n=5, window=9, threshold=0.1, quality_sigma=2.0, angle_sigma=2.0,
                           width_sigma=1.0, max_width=100.0)
    qs = gaussian_blur(q, 2.0)[:, 0]
    c2 = gaussian_blur(cs, 2.0)
    ref = decode_grasps(qs, 0.5 * torch.atan2(c2[:, 1], c2[:, 0]), gaussian_blur(wd, 1.0)[:, 0] * 100.0, n=5,
                        window=9, threshold=0.1)
    assert torch.isfinite(ref[..., 0]).sum() >= 3
    assert torch.allclose(fast, ref, atol=1e-4, equal_nan=True)


@pytest.mark.parametrize("window", [3, 5, 9, 21, 33])
def test_box_max_with_nan_and_inf_equals_max_pool(window):
    x = torch.rand(2, 37, 45)
    x[0, 3, 4], x[1, 20, 30], x[1, 0, 0] = math.nan, math.inf, -math.inf
    ref = F.max_pool2d(x[:, None], window, stride=1, padding=window // 2)[:, 0]
    assert torch.equal(torch.isnan(_box_max(x, window)), torch.isnan(ref))
    assert torch.equal(torch.nan_to_num(_box_max(x, window)), torch.nan_to_num(ref))


def test_find_peaks_is_batched_on_the_device_of_the_maps():
    q = torch.tensor(peak_maps(3, 40, 50, 3, seed=5, separation=20), dtype=torch.float32)
    scores, idx = find_peaks(q, n=3, window=7, threshold=0.2)
    for i in range(3):
        s1, i1 = find_peaks(q[i:i + 1], n=3, window=7, threshold=0.2)
        assert torch.equal(s1[0], scores[i]) and torch.equal(i1[0], idx[i])


def plateau_aware_peaks(q: np.ndarray, window: int, threshold: float) -> dict[int, float]:
    """Reference of find_peaks' plateau rule: the brute-force peaks, of which a peak is dropped
    when another peak with a smaller raster index lies in its window; flat index -> value."""
    h, w = q.shape
    r = window // 2
    peak0 = {(y, x) for y in range(h) for x in range(w)
             if q[y, x] > threshold and q[y, x] >= q[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1].max()}
    kept = {}
    for y, x in peak0:
        if not any((py, px) != (y, x) and abs(py - y) <= r and abs(px - x) <= r and py * w + px < y * w + x
                   for py, px in peak0):
            kept[y * w + x] = float(q[y, x])
    return kept


@pytest.mark.parametrize("seed", range(6))
def test_find_peaks_on_plateaus_and_ties_equals_the_reference(seed):
    """Quantised maps (many equal values: plateaus, and ties between distant peaks) exercise the
    plateau pass; smooth maps with distinct values take the shortcut. Both must give the best n of
    the reference peaks (equal values in any order)."""
    rng = np.random.default_rng(seed)
    b, h, w, n, window = 3, 23, 29, 6, 5
    levels = rng.integers(0, 5, (b, h, w)) / 4.0 if seed % 2 == 0 else rng.random((b, h, w))
    q = torch.tensor(levels, dtype=torch.float32)
    scores, idx = find_peaks(q, n=n, window=window, threshold=0.1)
    for i in range(b):
        ref = plateau_aware_peaks(levels[i].astype(np.float32), window, 0.1)
        best = sorted(ref.values(), reverse=True)[:n]
        got = [(int(j), float(s)) for s, j in zip(scores[i], idx[i]) if s > -math.inf]
        assert sorted((s for _, s in got), reverse=True) == pytest.approx(best)
        assert len({j for j, _ in got}) == len(got)
        assert all(j in ref and ref[j] == pytest.approx(s) for j, s in got)


RETAIN_CHECK = r"""
import ctypes, sys, torch
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
def mapped_while_alive():
    x = torch.empty(4 << 20)                 # a 16 MiB feature map
    m = libc.mallinfo2().hblkhd
    del x
    return m
before = mapped_while_alive()
from zoo.planar.fast import retain_freed_memory
assert retain_freed_memory() and retain_freed_memory()
after = mapped_while_alive()
print(before, after)
sys.exit(0 if before >= 16 << 20 and after < 16 << 20 else 1)
"""


@pytest.mark.skipif(not hasattr(__import__("os"), "confstr") or "glibc" not in (
    __import__("os").confstr("CS_GNU_LIBC_VERSION") or "").lower(), reason="glibc's allocator only")
def test_retain_freed_memory_serves_feature_maps_from_the_heap():
    """After retain_freed_memory() a 16 MiB tensor comes from the reusable heap, not a fresh mmap
    (a subprocess: the setting is process-wide)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", RETAIN_CHECK], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("stride,padding,dilation", [(1, 1, 1), (2, 1, 1), (1, 2, 2), (2, 0, 1)])
def test_sampled_deformable_convolution_equals_torchvision(stride, padding, dilation):
    """Offsets large enough to leave the image (zero corners) and fractional everywhere."""
    import torchvision  # noqa: F401  (registers the operator)
    from zoo.planar.fast import deform_conv2d_sampled

    g = torch.Generator().manual_seed(stride * 10 + padding + dilation)
    x = torch.rand(3, 5, 11, 9, generator=g)
    weight, bias = torch.randn(7, 5, 3, 3, generator=g), torch.randn(7, generator=g)
    ho = (11 + 2 * padding - dilation * 2 - 1) // stride + 1
    wo = (9 + 2 * padding - dilation * 2 - 1) // stride + 1
    offset = 3.0 * torch.randn(3, 18, ho, wo, generator=g)
    ref = torch.ops.torchvision.deform_conv2d(x, weight, offset, torch.zeros(3, 1), bias, stride, stride, padding,
                                              padding, dilation, dilation, 1, 1, False)
    got = deform_conv2d_sampled(x, weight, offset, bias, (stride, stride), (padding, padding), (dilation, dilation))
    torch.testing.assert_close(got, ref, atol=1e-4, rtol=1e-4)


def test_every_planar_zoo_model_has_its_own_fast_body():
    """Each planar entry of the zoo (and each of its variants) builds its fast path from its
    network's ``fast_body()``, and that path gives the training path's maps: a new planar model
    without a fast body fails here instead of silently running the slow path."""
    import zoo
    from zoo.planar.fast import FastBody
    from zoo.registry import get

    planar = [name for name in zoo.models() if get(name).thread == "planar"]
    assert {"ggcnn", "ggcnn2", "grconvnet", "gaussian_gcnn"} <= set(planar)
    x = torch.rand(1, 1, 48, 48, generator=torch.Generator().manual_seed(5)) * 0.2 + 0.6
    for name in planar:
        cls = get(name)
        small = {"channels": 4} if "channels" in __import__("inspect").signature(cls.__init__).parameters else {}
        for flags in [{}, *getattr(cls, "variants", {}).values()]:
            torch.manual_seed(0)
            model = randomise(cls(**small, **flags))
            assert type(model).fast_inference, name
            assert callable(getattr(model.net, "fast_body", None)), f"{name}: network has no fast_body()"
            spec = model.net.fast_body()
            assert isinstance(spec, FastBody) and spec.pad_multiple >= 1, name
            assert_same_maps(model, x)


def test_a_network_without_a_fast_body_is_an_explicit_error():
    class Plain(GGCNN):
        def build_network(self):
            return _NoFastBody(super().build_network())

    class _NoFastBody(torch.nn.Module):
        def __init__(self, net):
            super().__init__()
            self.inner = net

        def forward(self, x):
            return self.inner(x)

    model = Plain().eval()
    depth = np.full((48, 48), 0.7, np.float32)
    with pytest.raises(NotImplementedError, match="_NoFastBody.*fast_body.*fast_inference = False"):
        model.predict_grasps(depth)
    model.fast_inference = False                 # the documented way to run the training network
    assert isinstance(model.predict_grasps(depth), np.ndarray)


def test_allocator_tuning_lives_in_zoo_runtime_and_the_old_path_still_works():
    import zoo.planar.fast
    import zoo.runtime

    assert zoo.planar.fast.retain_freed_memory is zoo.runtime.retain_freed_memory
