"""Gaussian-guided GCNN: flags, GGT targets, decoding, training, checkpoints, ablation configs."""
import itertools
import math
import subprocess
import sys

import numpy as np
import pytest
import torch
from torchvision.ops import DeformConv2d

from zoo.errors import ConfigError
from zoo.geometry import angle_difference, rect_match
from zoo.planar import GaussianGCNN
from zoo.planar.decode import angle_from_bins, bin_centres, find_peaks, gaussian_blur, gaussian_blur_at, grasps_to_metric
from zoo.planar.gaussian_gcnn import ABLATIONS, GlobalFeatureAggregation, LocalFeatureEnhancement
from zoo.planar.targets import angle_bin_labels, ggcnn_targets, ggt_targets, rect_local_coords, scale_rects

# also stated in the module docstring of zoo/planar/gaussian_gcnn.py
PARAMS = {"baseline": 2_003_612, "glff": 2_346_332, "ggt": 2_019_788, "dcn": 2_034_752,
          "glff_ggt": 2_362_508, "full": 2_393_648}


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def rect(cx, cy, a, w, j):
    return torch.tensor([[[cx, cy, a, w, j]]], dtype=torch.float32)


@pytest.fixture(scope="module")
def batch():
    from datamodules.planar import PlanarGraspDataModule

    dm = PlanarGraspDataModule(n_train=2, n_val=2, n_test=2, batch_size=2, num_workers=0, image_size=64)
    return next(iter(dm.val_dataloader()))


def test_parameter_counts_of_the_ablation_rows():
    assert {name: n_params(GaussianGCNN(**flags)) for name, flags in ABLATIONS.items()} == PARAMS
    assert n_params(GaussianGCNN(scales=1)) == 2_376_328
    assert n_params(GaussianGCNN()) == PARAMS["full"]          # the default is the full model


def test_describe_lists_every_ablation_row():
    from zoo.registry import describe

    rows = {r["name"]: r["parameters"] for r in describe()}
    assert rows["gaussian_gcnn"] == PARAMS["full"]
    assert {k: rows[f"gaussian_gcnn:{k}"] for k in ABLATIONS} == PARAMS


@pytest.mark.parametrize("shape", [(64, 64), (50, 77)])
def test_maps_of_every_scale(shape):
    torch.manual_seed(0)
    h, w = shape
    out = GaussianGCNN()(torch.rand(2, 1, h, w) * 0.1 + 0.6)
    assert out["quality"].shape == (2, 1, h, w) and out["angle"].shape == (2, 18, h, w)
    assert out["s2/angle"].shape == (2, 18, -(-h // 2), -(-w // 2))
    assert out["s4/width"].shape == (2, 1, -(-h // 4), -(-w // 4))
    single = GaussianGCNN(scales=1, ggt=False, angle_bins=8)(torch.rand(1, 1, h, w))
    assert set(single) == {"quality", "cos", "sin", "width"}
    full_only = GaussianGCNN().eval()(torch.rand(1, 1, h, w), all_scales=False)
    assert set(full_only) == {"quality", "angle", "width"}


def test_dcn_has_deformable_convolutions_whose_offsets_get_gradients(batch):
    torch.manual_seed(0)
    m = GaussianGCNN(dcn=True)
    deform = [mod for mod in m.modules() if isinstance(mod, DeformConv2d)]
    assert len(deform) == 2
    assert not any(isinstance(mod, DeformConv2d) for mod in GaussianGCNN(dcn=False).modules())
    loss = m.compute_loss(m(batch["image"]), batch["grasps"])["loss"]
    loss.backward()
    offset_convs = [blk.offset for blk in m.net.down4]
    for conv in offset_convs:
        assert conv.weight.grad is not None and conv.weight.grad.abs().sum() > 0
    # one optimiser step moves the sampling points off the regular grid
    torch.optim.SGD(m.parameters(), lr=0.1).step()
    with torch.no_grad():
        offsets = offset_convs[0](m.net.down3(m.net.down2(m.net.down1(m.net.stem(torch.rand(1, 1, 64, 64))))))
    assert offsets.abs().max() > 0


def test_glff_changes_the_module_and_aggregates_globally():
    on, off = GaussianGCNN(glff=True), GaussianGCNN(glff=False)
    kinds = lambda m: {type(x) for x in m.modules()}  # noqa: E731
    assert {GlobalFeatureAggregation, LocalFeatureEnhancement} <= kinds(on)
    assert not ({GlobalFeatureAggregation, LocalFeatureEnhancement} & kinds(off))
    assert n_params(on) > n_params(off)
    torch.manual_seed(0)
    gfab = GlobalFeatureAggregation(8).eval()
    x = torch.rand(1, 8, 40, 40)
    y = x.clone()
    y[..., 30:, 30:] += 1.0                       # change the far corner only
    a, b = gfab(x), gfab(y)
    assert not torch.allclose(a[..., :5, :5], b[..., :5, :5])   # reaches the other corner (GAP)


# ------------------------------------------------------------------------------ GGT targets
def at(cx, cy, a, u, v):
    ax, ay = math.cos(a), -math.sin(a)
    return int(round(cy + u * ay + v * ax)), int(round(cx + u * ax - v * ay))


def test_ggt_quality_peaks_on_the_centre_line_and_decays_as_a_gaussian():
    a, w, j = 0.3, 60.0, 30.0
    t = ggt_targets(rect(100, 80, a, w, j), (200, 200), sigma_q=1 / 12, sigma_jaw=math.inf)
    q = t["quality"][0, 0]
    assert q.max() == pytest.approx(1.0)
    assert q[at(100, 80, a, 0, 0)] == pytest.approx(1.0, abs=0.02)
    # along each line across the centre line the maximum is on it, and the Gaussian's value is met
    g = rect(100, 80, a, w, j)
    for v in (-12, 0, 8):
        vals = [float(q[at(100, 80, a, u, v)]) for u in range(-9, 10)]
        assert int(np.argmax(vals)) in (8, 9, 10)
    ys, xs = torch.nonzero(q > 0, as_tuple=True)
    u, vv = rect_local_coords(g, torch.stack([xs, ys], -1).float())
    expected = torch.exp(-0.5 * (u[0, 0] / (w / 12)) ** 2)
    assert torch.allclose(q[ys, xs], expected, atol=1e-5)
    assert (u.abs() <= w / 6 + 1e-4).all() and (vv.abs() <= j / 2 + 1e-4).all()   # only the central band
    assert q[at(100, 80, a, 14, 0)] == 0 and q[at(100, 80, a, 0, 18)] == 0


@pytest.mark.parametrize("a", [0.0, -math.pi / 2, math.pi / 4, -math.pi / 4])
def test_ggt_targets_are_symmetric_across_the_centre_line_and_the_axis(a):
    c = 50
    t = ggt_targets(rect(c, c, a, 40, 24), (101, 101))
    for key in ("quality", "angle", "width"):
        m = t[key][0]
        if a == 0.0:                      # centre line vertical: mirror left-right
            mirror, axis_mirror = m.flip(-1), m.flip(-2)
        elif a == -math.pi / 2:           # centre line horizontal
            mirror, axis_mirror = m.flip(-2), m.flip(-1)
        elif a == math.pi / 4:            # centre line along the main diagonal
            mirror, axis_mirror = m.transpose(-1, -2), m.flip(-1).flip(-2).transpose(-1, -2)
        else:
            mirror, axis_mirror = m.flip(-1).flip(-2).transpose(-1, -2), m.transpose(-1, -2)
        assert torch.allclose(m, mirror, atol=1e-5), key
        assert torch.allclose(m, axis_mirror, atol=1e-5), key
    assert t["quality"][0, 0, c, c] == pytest.approx(1.0)


@pytest.mark.parametrize("a", [-math.pi / 2 + 1e-3, -1.2, -0.01, 0.03, 0.5, 1.4, math.pi / 2 - 1e-3])
@pytest.mark.parametrize("bins", [18, 7])
def test_ggt_angle_label_peaks_at_the_right_bin(a, bins):
    t = ggt_targets(rect(40, 40, a, 40, 20), (80, 80), angle_bins=bins, sigma_a=1.0)
    lab = t["angle"][0, :, 40, 40]
    k = int(math.floor((a + math.pi / 2) * bins / math.pi)) % bins
    assert int(lab.argmax()) == k
    assert lab.max() > math.exp(-0.125) - 1e-6                    # within half a bin of its centre
    assert (t["angle"][0][:, t["quality"][0, 0] == 0] == 0).all()  # nothing outside the band
    assert t["width"][0, 0, 40, 40] == pytest.approx(40 / 150)


def test_ggt_angle_label_on_a_bin_edge_ties_its_two_bins():
    # the label is a Gaussian of the distance to each bin's centre (so that soft-argmax reads
    # angles between bin centres): an angle on an edge (0 rad with K = 18) is equally near both
    lab = ggt_targets(rect(40, 40, 0.0, 40, 20), (80, 80), angle_bins=18)["angle"][0, :, 40, 40]
    top2 = lab.topk(2)
    assert sorted(top2.indices.tolist()) == [8, 9] and top2.values[0] == pytest.approx(float(top2.values[1]))


def test_angle_labels_are_circular_gaussians_symmetric_about_the_angle():
    centres = bin_centres(18)
    lab = angle_bin_labels(centres[[0, 9]], 18, sigma=1.5)
    assert torch.allclose(lab[0, 1:4], lab[0, [17, 16, 15]])   # wraps around: bin 0's neighbours are 1 and 17
    assert torch.allclose(lab[1, 10:13], lab[1, [8, 7, 6]])
    assert lab[0, 0] == pytest.approx(1.0) and lab[0, 1] == pytest.approx(math.exp(-0.5 / 1.5 ** 2))


def test_ggt_overlaps_take_the_best_quality_and_its_rectangle():
    g = torch.tensor([[[50, 50, 0.1, 60, 30], [56, 50, 1.0, 60, 30], [math.nan] * 5]])
    t = ggt_targets(g, (100, 100), angle_bins=18, angle_overlap="best")
    assert torch.isfinite(t["angle"]).all()
    # at (56, 50) the second rectangle's centre (1.0) beats the first's band (u = 6: e^-0.5*(6/5)^2)
    assert t["quality"][0, 0, 50, 56] == pytest.approx(1.0)
    assert int(t["angle"][0, :, 50, 56].argmax()) == int((1.0 + math.pi / 2) * 18 / math.pi)
    assert int(t["angle"][0, :, 50, 48].argmax()) == 9                   # the first's own centre region (0.1 rad)
    assert ggt_targets(torch.full((1, 2, 5), math.nan), (30, 30))["quality"].sum() == 0


def test_targets_of_every_scale_come_from_the_same_rectangles():
    g = rect(101.5, 61.5, 0.4, 48, 24)
    m = GaussianGCNN()
    for stride in (1, 2, 4):
        size = (-(-160 // stride), -(-200 // stride))
        t = m.encode_targets(g, size, stride)
        q = t["quality"][0, 0]
        y, x = divmod(int(q.argmax()), size[1])
        cx, cy = (101.5 + 0.5) / stride - 0.5, (61.5 + 0.5) / stride - 0.5
        assert abs(x - cx) <= 0.5 + 1e-6 and abs(y - cy) <= 0.5 + 1e-6, stride
        assert t["width"][0, 0, y, x] == pytest.approx(48 / 150)   # width in input pixels at every scale
    assert torch.equal(scale_rects(g, 1.0), g)
    assert torch.allclose(scale_rects(g, 0.5)[0, 0], torch.tensor([50.5, 30.5, 0.4, 24.0, 12.0]))


def test_without_ggt_the_targets_are_ggcnn_s():
    g = rect(60, 50, -0.7, 45, 20)
    t = GaussianGCNN(ggt=False).encode_targets(g, (120, 120))
    ref = ggcnn_targets(g, (120, 120))
    assert set(t) == {"quality", "cos", "sin", "width"}
    assert all(torch.equal(t[k], ref[k]) for k in ref)


# ------------------------------------------------------------------------------ decoding
@pytest.mark.parametrize("a", [-math.pi / 2, -1.2, -0.4, 0.0, 0.17, 0.7, 1.5])
@pytest.mark.parametrize("readout", ["soft", "argmax"])
def test_decoding_a_ggt_target_map_returns_its_rectangle(a, readout):
    m = GaussianGCNN(angle_readout=readout)
    for cx, cy in ((140.3, 160.7), (61.0, 49.5)):
        g = rect(cx, cy, a, 72, 36)
        rows = m.decode(m.ideal_outputs(m.encode_targets(g, (300, 300))), n=3)
        best = rows[0, 0]
        assert abs(best[0] - cx) <= 1 and abs(best[1] - cy) <= 1             # within a pixel
        assert float(angle_difference(best[2], torch.tensor(a))) <= math.pi / 18   # within one bin
        assert abs(best[3] - 72) <= 1.5
        assert rect_match(best[:5], g[0], iou=0.45, angle=math.radians(15))
        assert torch.isnan(rows[0, 1:]).all()                                # one peak


@pytest.mark.parametrize("readout", ["soft", "argmax"])
def test_decode_reads_the_bins_at_the_peaks_as_the_whole_maps_would(readout):
    torch.manual_seed(0)
    m = GaussianGCNN(angle_readout=readout, quality_threshold=0.0, nms_window=9)
    out = {"quality": torch.rand(2, 1, 40, 52), "angle": torch.rand(2, 18, 40, 52), "width": torch.rand(2, 1, 40, 52)}
    rows = m.decode(out, n=6)
    q, angle, width = m.grasp_maps(out)
    _, idx = find_peaks(q, 6, 9, 0.0)
    assert torch.isfinite(rows).all()
    assert torch.allclose(rows[..., 2], torch.gather(angle.reshape(2, -1), 1, idx), atol=1e-5)
    assert torch.allclose(rows[..., 3], torch.gather(width.reshape(2, -1), 1, idx))


@pytest.mark.parametrize("h,w,sigma", [(30, 41, 2.0), (5, 7, 2.0), (20, 20, 0.0)])
def test_gaussian_blur_at_matches_the_blurred_maps(h, w, sigma):
    torch.manual_seed(1)
    x = torch.rand(2, 3, h, w)
    idx = torch.randint(0, h * w, (2, 5))
    idx[0, 0], idx[1, 0] = 0, h * w - 1                      # corners: the border padding
    ref = torch.gather(gaussian_blur(x, sigma).reshape(2, 3, -1), 2, idx[:, None].expand(2, 3, 5))
    assert torch.allclose(gaussian_blur_at(x, idx, sigma), ref, atol=1e-6)


def test_soft_argmax_reads_between_bins_and_wraps():
    k = 18
    centres = bin_centres(k)
    for a in (-1.55, -0.3, 0.05, 1.56):
        scores = angle_bin_labels(torch.tensor([a]), k, 1.0).view(1, k, 1, 1)
        soft = angle_from_bins(scores, "soft", window=2)[0, 0, 0]
        hard = angle_from_bins(scores, "argmax")[0, 0, 0]
        assert float(angle_difference(soft, torch.tensor(a))) < math.radians(1.0)
        assert float(angle_difference(hard, torch.tensor(a))) <= math.pi / (2 * k) + 1e-6
        assert -math.pi / 2 <= soft < math.pi / 2 and float(hard) in centres.tolist()
    with pytest.raises(ValueError, match="readout"):
        angle_from_bins(torch.rand(1, 4, 2, 2), "mean")


def test_grasps_to_metric_uses_the_intrinsics_and_the_depth():
    depth = np.full((100, 120), 0.5, np.float32)
    depth[40:45, 50:55] = 0                                 # a hole next to the second centre
    rows = np.array([[59.5, 49.5, 0.0, 100, 40, 0.9], [50, 40, math.pi / 2, 50, 20, 0.5], [0, 0, 0, 0, 0, 0]])
    rows[2] = np.nan
    out = grasps_to_metric(rows, depth, fx=500, fy=400, cx=59.5, cy=49.5)
    assert out.shape == (3, 7)
    np.testing.assert_allclose(out[0], [0, 0, 0.5, 0, 0.1, 40 * 0.5 / 400, 0.9], atol=1e-9)
    assert out[1, 2] == pytest.approx(0.5)                  # median of the valid pixels around it
    assert out[1, 4] == pytest.approx(50 * 0.5 / 400) and out[1, 5] == pytest.approx(20 * 0.5 / 500)
    assert np.isnan(out[2]).all()
    assert np.isnan(grasps_to_metric(rows[:1], np.zeros((100, 120)), 500, 500, 60, 50)).all()
    with pytest.raises(ValueError, match="fx"):
        grasps_to_metric(rows, depth, fx=0, fy=1, cx=0, cy=0)


def test_predict_grasps_any_size_and_in_metres():
    from datamodules.planar.synthetic import SyntheticPlanarGenerator

    gen = SyntheticPlanarGenerator(size=(90, 110), seed=1)
    depth = gen.sample(0)["depth"]
    m = GaussianGCNN(quality_threshold=0.0)
    with torch.no_grad():
        m.net.heads["1"]["quality"].bias.fill_(0.5)    # untrained: make sure some peak clears the threshold
    rows = m.predict_grasps(depth, n=3)
    assert rows.shape[1] == 6 and 1 <= len(rows) <= 3 and np.isfinite(rows).all()
    assert (rows[:, 0] < 110).all() and (rows[:, 1] < 90).all() and (np.diff(rows[:, 5]) <= 0).all()
    assert not m._finest_only
    metric = m.predict_grasps_metric(depth, gen.camera, n=3)
    assert metric.shape == (len(rows), 7)
    assert np.allclose(metric[:, 2], gen.camera_height, atol=0.15)
    with pytest.raises(ValueError, match="fx, fy, cx, cy"):
        m.predict_grasps_metric(depth, {"fx": 1.0}, n=1)


# ------------------------------------------------------------------------------ config & loss
@pytest.mark.parametrize("kwargs,key", [
    (dict(scales=2), "model.scales"),
    (dict(angle_bins=1), "model.angle_bins"),
    (dict(sigma_q=0), "model.targets.sigma_q"),
    (dict(targets={"sigma_q": 0}), "model.targets.sigma_q"),
    (dict(targets={"sigma_q": 0.1}, sigma_q=0.2), "model.sigma_q"),      # given twice
    (dict(targets={"sigmaq": 0.1}), "model.targets.sigmaq"),             # unknown option of a group
    (dict(loss=3), "model.loss"),
    (dict(sigma_a=-1.0), "model.targets.sigma_a"),
    (dict(sigma_jaw=float("nan")), "model.targets.sigma_jaw"),
    (dict(dcn="yes"), "model.dcn"),
    (dict(channels=0), "model.channels"),
    (dict(scale_weights=[1.0]), "model.loss.scale_weights"),
    (dict(scale_weights="abc"), "model.loss.scale_weights"),
    (dict(head_weights=[1.0, -1.0, 1.0]), "model.loss.head_weights"),
    (dict(angle_readout="mean"), "model.decoding.angle_readout"),
    (dict(dropout=1.0), "model.dropout"),
    (dict(band=0), "model.targets.band"),
    (dict(angle_loss="bce"), "model.loss.angle_loss"),
    (dict(angle_reduction="max"), "model.loss.angle_reduction"),
    (dict(angle_pixels="band"), "model.loss.angle_pixels"),
    (dict(positive_weight=0.0), "model.loss.positive_weight"),
    (dict(angle_init="zeros"), "model.angle_init"),
])
def test_bad_values_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        GaussianGCNN(**kwargs)


def test_loss_is_weighted_over_scales(batch):
    torch.manual_seed(0)
    m = GaussianGCNN(scale_weights=[1.0, 0.0, 0.0]).eval()
    single = GaussianGCNN(scales=1).eval()
    single.net.load_state_dict(m.net.state_dict(), strict=False)
    out = m(batch["image"])
    a = m.compute_loss(out, batch["grasps"])
    b = single.compute_loss({k: v for k, v in out.items() if "/" not in k}, batch["grasps"])
    assert all(torch.allclose(a[k], b[k]) for k in ("quality", "angle", "width", "loss"))
    w = GaussianGCNN(scale_weights=[1.0, 0.5, 0.25]).eval()
    w.load_state_dict(m.state_dict())
    assert w.compute_loss(out, batch["grasps"])["loss"] > a["loss"]


def test_full_model_fits_one_batch(batch, train_steps):
    torch.manual_seed(0)
    losses = train_steps(GaussianGCNN(), batch, steps=25, lr=2e-3)
    assert losses[-1] < 0.3 * losses[0]


def test_every_flag_combination_trains_saves_and_reloads_in_a_fresh_process(tmp_path, batch):
    import lightning as L

    trainer = L.Trainer(max_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    x = torch.rand(1, 1, 48, 48, generator=torch.Generator().manual_seed(3)) * 0.1 + 0.6
    np.save(tmp_path / "x.npy", x.numpy())
    combos = list(itertools.product([False, True], [False, True], [False, True], [1, 3]))
    for i, (dcn, glff, ggt, scales) in enumerate(combos):
        torch.manual_seed(i)
        m = GaussianGCNN(dcn=dcn, glff=glff, ggt=ggt, scales=scales, angle_bins=12, nms_window=15)
        opt = torch.optim.Adam(m.parameters(), lr=1e-3)
        for _ in range(2):
            loss = m.compute_loss(m(batch["image"]), batch["grasps"])["loss"]
            assert torch.isfinite(loss)
            opt.zero_grad()
            loss.backward()
            opt.step()
        trainer.strategy.connect(m)
        trainer.save_checkpoint(tmp_path / f"m{i}.ckpt")
        with torch.no_grad():
            np.save(tmp_path / f"ref{i}.npy", m.eval()(x)["quality"].numpy())
    code = f"""
import numpy as np, torch, zoo
from zoo.planar import GaussianGCNN
x = torch.from_numpy(np.load(r"{tmp_path / 'x.npy'}"))
combos = {combos!r}
for i, (dcn, glff, ggt, scales) in enumerate(combos):
    ref = np.load(r"{tmp_path}/ref%d.npy" % i)
    path = r"{tmp_path}/m%d.ckpt" % i
    for m in (zoo.load(path), GaussianGCNN.load_from_checkpoint(path).eval()):
        assert type(m) is GaussianGCNN and not m.training
        hp = m.hp
        assert (hp.dcn, hp.glff, hp.ggt, hp.scales, hp.angle_bins, hp.decoding.nms_window) == (dcn, glff, ggt, scales, 12, 15)
        with torch.no_grad():
            assert np.allclose(m(x)["quality"].numpy(), ref, atol=1e-5), i
print("ok", len(combos))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok 16")


# ------------------------------------------------------------------------------ experiments
def compose_experiment(name, *extra):
    from zoo.cli import compose

    cfg, _ = compose("fit", [f"experiment={name}", *extra])
    return cfg


@pytest.mark.parametrize("row", sorted(ABLATIONS))
def test_ablation_experiments_set_the_flags_of_their_row(row):
    from hydra.utils import instantiate

    cfg = compose_experiment(f"ablation_{row}")
    assert cfg.name == f"ablation_{row}"
    assert cfg.model._target_ == "zoo.planar.GaussianGCNN"
    assert {k: cfg.model[k] for k in ("glff", "ggt", "dcn")} == ABLATIONS[row]
    assert cfg.data.generator.overlap > 0 and "arc" in cfg.data.generator.shapes   # the hard preset
    model = instantiate(cfg.model)
    assert n_params(model) == PARAMS[row]
    assert isinstance(model.hparams.loss["scale_weights"], list)


def test_ablation_row_fits_and_tests_with_the_threshold_table(tmp_path, quiet_trainer):
    import lightning as L
    from hydra.utils import instantiate

    cfg = compose_experiment("ablation_full", "data.image_size=64", "data.n_train=4", "data.n_val=2",
                             "data.n_test=2", "data.batch_size=2", "data.num_workers=0")
    L.seed_everything(0, verbose=False)
    dm, model = instantiate(cfg.data), instantiate(cfg.model)
    trainer = quiet_trainer(2)
    trainer.fit(model, datamodule=dm)
    metrics = trainer.test(model, datamodule=dm, verbose=False)[0]
    for iou in (25, 30, 35, 40, 45):
        for ang in (30, 20, 15):
            key = f"test/acc_iou{iou}" if ang == 30 else f"test/acc_iou{iou}_ang{ang}"
            assert 0.0 <= metrics[key] <= 1.0, key
    assert math.isfinite(metrics["test/loss"])


def test_gaussian_blur_at_reads_strided_channel_slices():
    """Channel slices of a channels-last map (a network's stacked heads) need no copy first."""
    torch.manual_seed(2)
    x = torch.rand(2, 5, 23, 31).contiguous(memory_format=torch.channels_last)
    view = x[:, 1:4]
    assert not view.is_contiguous()
    idx = torch.randint(0, 23 * 31, (2, 7))
    ref = torch.gather(gaussian_blur(view.contiguous(), 1.5).reshape(2, 3, -1), 2, idx[:, None].expand(2, 3, 7))
    torch.testing.assert_close(gaussian_blur_at(view, idx, 1.5), ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("size", [96, 192])
@pytest.mark.parametrize("opening", [12.0, 16.0, 24.0, 40.0])
def test_a_net_outputting_the_ggt_targets_decodes_to_their_rectangles_at_the_study_sizes(size, opening):
    # the study's images (96-192 px) hold rectangles of 12-50 px: the quality Gaussian is then only
    # 1-4 px wide, and the decoder's smoothing must still leave a peak above the threshold, at the
    # rectangle's centre, with its angle and width
    m = GaussianGCNN(scales=1, dcn=False, glff=False)
    for a in torch.linspace(-math.pi / 2, math.pi / 2, 13)[:-1].tolist():
        cx, cy = size * 0.4 + 0.3, size * 0.55 - 0.2
        g = rect(cx, cy, a, opening, opening / 2)
        best = m.decode(m.ideal_outputs(m.encode_targets(g, (size, size))), n=1)[0, 0]
        assert torch.isfinite(best).all(), (size, opening, a)
        # within 1.5 px: along the jaw the label decays so little that pixel rounding across the
        # centre line can move the peak by a pixel there
        assert math.hypot(best[0] - cx, best[1] - cy) <= 1.5
        assert float(angle_difference(best[2], torch.tensor(a))) < math.radians(3)
        assert abs(best[3] - opening) <= 0.05 * opening + 0.5
        assert rect_match(best[:5], g[0], iou=0.45, angle=math.radians(15))


def _random_outputs(model, batch, seed=0):
    torch.manual_seed(seed)
    h, w = batch["image"].shape[-2:]
    k = model.hp.angle_bins
    return {"quality": torch.rand(2, 1, h, w), "angle": torch.rand(2, k, h, w), "width": torch.rand(2, 1, h, w)}


def test_angle_loss_reductions_scale_the_summed_bins(batch):
    summed = GaussianGCNN(scales=1, angle_reduction="sum")
    out = _random_outputs(summed, batch)
    la = summed.compute_loss(out, batch["grasps"])["angle"]
    mean = GaussianGCNN(scales=1, angle_reduction="mean").compute_loss(out, batch["grasps"])["angle"]
    energy = GaussianGCNN(scales=1, angle_reduction="energy").compute_loss(out, batch["grasps"])["angle"]
    assert torch.allclose(mean, la / 18)
    # the label's energy: sum_k exp(-d_k^2 / sigma^2) over the bin distances d_k, ~ sqrt(pi) sigma
    assert torch.allclose(energy, la / sum(math.exp(-(d ** 2)) for d in range(-9, 9)))
    assert abs(sum(math.exp(-(d ** 2)) for d in range(-9, 9)) - math.sqrt(math.pi)) < 1e-3


def test_angle_loss_on_graspable_pixels_ignores_the_bins_elsewhere(batch):
    m = GaussianGCNN(scales=1, angle_loss="smooth_l1", angle_pixels="graspable")
    out = _random_outputs(m, batch)
    band = m.encode_targets(batch["grasps"], batch["image"].shape[-2:])["quality"] > 0
    other = dict(out, angle=torch.where(band, out["angle"], out["angle"] + 5.0))
    assert torch.allclose(m.compute_loss(out, batch["grasps"])["angle"], m.compute_loss(other, batch["grasps"])["angle"])
    everywhere = GaussianGCNN(scales=1, angle_loss="smooth_l1", angle_pixels="all")
    assert everywhere.compute_loss(other, batch["grasps"])["angle"] > everywhere.compute_loss(out, batch["grasps"])["angle"]


def test_positive_weight_scales_the_quality_loss_of_graspable_pixels(batch):
    plain, heavy = GaussianGCNN(scales=1), GaussianGCNN(scales=1, positive_weight=3.0)
    out = _random_outputs(plain, batch)
    t = plain.encode_targets(batch["grasps"], batch["image"].shape[-2:])
    per_px = torch.nn.functional.smooth_l1_loss(out["quality"], t["quality"], reduction="none")
    pos = (per_px * (t["quality"] > 0)).mean()
    q0, q3 = plain.compute_loss(out, batch["grasps"])["quality"], heavy.compute_loss(out, batch["grasps"])["quality"]
    assert pos > 0 and torch.allclose(q3, q0 + 2 * pos)


def test_harmonic_angle_init_starts_the_bins_as_one_smooth_function_of_the_angle():
    from zoo.planar.gaussian_gcnn import harmonic_init_

    torch.manual_seed(0)
    conv = harmonic_init_(torch.nn.Conv2d(16, 18, 3, padding=1))
    x = torch.randn(1, 16, 12, 12)
    out = conv(x)[0].reshape(18, -1)                                          # (K, P)
    sv = torch.linalg.svdvals(out)
    assert sv[3] < 1e-4 * sv[0] and sv[2] > 1e-2 * sv[0]                       # a constant and one harmonic
    phi = 2 * bin_centres(18)
    basis = torch.stack([torch.ones(18), torch.cos(phi), torch.sin(phi)], 1)
    coef = torch.linalg.lstsq(basis, out).solution                            # (3, P)
    assert torch.allclose(basis @ coef, out, atol=1e-5)
    # the best bin is the bin of the harmonic's direction, as a cos/sin head would read it
    direction = 0.5 * torch.atan2(coef[2], coef[1])
    best = bin_centres(18)[out.argmax(0)]
    assert (angle_difference(best, direction) <= math.pi / 36 + 1e-5).all()
    # each bin keeps the default initialisation's spread
    ref = torch.nn.Conv2d(16, 18, 3, padding=1).weight.std()
    assert 0.8 < float(conv.weight.detach().std() / ref.detach()) < 1.25
    # the model option reaches every scale's angle head and only with ggt
    m = GaussianGCNN(angle_init="harmonic")
    for heads in m.net.heads.values():
        w = heads["angle"].weight.reshape(18, -1)
        assert torch.linalg.svdvals(w)[3] < 1e-4 * torch.linalg.svdvals(w)[0]
    assert "angle" not in GaussianGCNN(ggt=False, angle_init="harmonic").net.heads["1"]


def test_softmax_ce_angle_loss_is_the_cross_entropy_to_the_normalised_label_and_decodes(batch):
    m = GaussianGCNN(scales=1, angle_loss="softmax_ce")
    out = _random_outputs(m, batch)
    t = m.encode_targets(batch["grasps"], batch["image"].shape[-2:])
    label = t["angle"] / t["angle"].sum(1, keepdim=True).clamp(min=1e-12)
    ce = -(label * torch.log_softmax(out["angle"], 1)).sum(1)
    assert torch.allclose(m.compute_loss(out, batch["grasps"])["angle"], ce.mean())
    # outside every band the label is 0: the bins there cost nothing
    band = t["quality"] > 0
    other = dict(out, angle=torch.where(band, out["angle"], 5 * out["angle"]))
    assert torch.allclose(m.compute_loss(other, batch["grasps"])["angle"], ce.mean())
    # logits whose softmax is the label decode to the rectangle (the readout takes the softmax)
    g = rect(50.3, 40.6, 0.4, 30, 15)
    t = m.encode_targets(g, (96, 96))
    best = m.decode(dict(t, angle=torch.log(t["angle"].clamp(min=1e-6))), n=1)[0, 0]
    assert float(angle_difference(best[2], torch.tensor(0.4))) < math.radians(3)


def _unpadded(grasps, size):
    """``((B, G, H, W), valid rows, rectangles with padding zeroed, (H*W, 2) pixel centres)``."""
    h, w = size
    valid = torch.isfinite(grasps).all(-1)
    safe = torch.where(valid[..., None], grasps, torch.zeros_like(grasps))
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    return (*grasps.shape[:2], h, w), valid, safe, torch.stack([xs.reshape(-1), ys.reshape(-1)], -1)


def _max_angle_labels_one_rectangle_at_a_time(grasps, size, bins=18, sigma_a=1.0, band=1.0 / 3.0):
    """The angle label of angle_overlap="max" written out rectangle by rectangle over every pixel."""
    (b, g, h, w), valid, safe, grid = _unpadded(grasps, size)
    labels = angle_bin_labels(safe[..., 2], bins, sigma_a)
    out = torch.zeros(b, h * w, bins)
    for j in range(g):
        r = safe[:, j : j + 1]
        u, v = rect_local_coords(r, grid)
        inside = (u.abs() <= r[..., 3:4] * band / 2) & (v.abs() <= r[..., 4:5] / 2) & valid[:, j : j + 1, None]
        out = torch.maximum(out, inside[:, 0, :, None] * labels[:, j, None, :])
    return out.permute(0, 2, 1).reshape(b, bins, h, w)


@pytest.mark.parametrize("size,bins", [((96, 96), 18), ((48, 40), 6), ((24, 24), 36)])
def test_angle_overlap_max_equals_the_per_rectangle_maximum_bit_for_bit(size, bins):
    gen = torch.Generator().manual_seed(sum(size) + bins)
    b, g = 3, 23
    h, w = size
    grasps = torch.stack([torch.rand(b, g, generator=gen) * w, torch.rand(b, g, generator=gen) * h,
                          (torch.rand(b, g, generator=gen) - 0.5) * math.pi,
                          4 + torch.rand(b, g, generator=gen) * w / 2, 2 + torch.rand(b, g, generator=gen) * h / 4], -1)
    grasps[0, 15:] = float("nan")     # NaN padding
    grasps[1, 3] = float("nan")       # a hole in the middle
    grasps[2, :, :2] = grasps[2, :1, :2]   # every rectangle on one centre: many overlaps
    t = ggt_targets(grasps, size, angle_bins=bins, angle_overlap="max")
    assert torch.equal(t["angle"], _max_angle_labels_one_rectangle_at_a_time(grasps, size, bins))
    assert t["angle"].is_contiguous() and t["angle"].shape == (b, bins, h, w)
    empty = ggt_targets(torch.full((2, 4, 5), float("nan")), size, angle_bins=bins, angle_overlap="max")
    assert empty["angle"].abs().sum() == 0 and empty["angle"].shape == (2, bins, h, w)


def _maps_one_rectangle_at_a_time(grasps, size, band=1.0 / 3.0, sigma_q=1.0 / 3.0, sigma_jaw=1.0, max_width=150.0):
    """GGT quality / width (the first rectangle of the largest quality wins) and GG-CNN's owner
    (the last rectangle wins), rectangle by rectangle over every pixel."""
    (b, g, h, w), valid, safe, grid = _unpadded(grasps, size)
    best = torch.zeros(b, h * w)
    first = torch.full((b, h * w), -1)
    last = torch.full((b, h * w), -1)
    for j in range(g):
        r = safe[:, j : j + 1]
        u, v = rect_local_coords(r, grid)
        inside = ((u.abs() <= r[..., 3:4] * band / 2) & (v.abs() <= r[..., 4:5] / 2) & valid[:, j : j + 1, None])[:, 0]
        q = torch.exp(-0.5 * (u / (sigma_q * r[..., 3:4])) ** 2 - 0.5 * (v / (sigma_jaw * r[..., 4:5])) ** 2)[:, 0]
        better = inside & (q > best)
        best = torch.where(better, q, best)
        first = torch.where(better, j, first)
        last = torch.where(inside, j, last)
    width = torch.gather(safe[..., 3], 1, first.clamp(min=0)) / max_width
    return best.reshape(b, 1, h, w), torch.where(first >= 0, width.clamp(0, 1), 0).reshape(b, 1, h, w), last.reshape(b, h, w)


@pytest.mark.parametrize("huge", [False, True])
def test_band_windows_render_what_the_whole_grid_renders(huge):
    """Targets look only at a window around each rectangle (zoo.planar.targets.band_members); a
    huge rectangle makes the window the whole image. Either way the maps are the per-rectangle ones,
    bands cut by the image border included."""
    gen = torch.Generator().manual_seed(7)
    b, g, h, w = 2, 12, 40, 56
    grasps = torch.stack([torch.rand(b, g, generator=gen) * (w + 10) - 5, torch.rand(b, g, generator=gen) * (h + 10) - 5,
                          (torch.rand(b, g, generator=gen) - 0.5) * math.pi,
                          3 + torch.rand(b, g, generator=gen) * 30, 2 + torch.rand(b, g, generator=gen) * 10], -1)
    grasps[1, :, :2] = grasps[1, :1, :2] + torch.rand(g, 2, generator=gen)   # overlaps: ties of the owner rules
    grasps[0, -3:] = float("nan")
    if huge:
        grasps[1, 5, 3:5] = torch.tensor([400.0, 300.0])
    quality, width, last = _maps_one_rectangle_at_a_time(grasps, (h, w), sigma_q=0.1)
    t = ggt_targets(grasps, (h, w), sigma_q=0.1, angle_overlap="best")
    assert torch.allclose(t["quality"], quality, rtol=0, atol=1e-6) and torch.equal(t["quality"] > 0, quality > 0)
    assert torch.allclose(t["width"], width, rtol=0, atol=1e-6)
    c = ggcnn_targets(grasps, (h, w))
    assert torch.equal(c["quality"][:, 0] > 0, last >= 0)
    ref_angle = torch.gather(torch.nan_to_num(grasps[..., 2]), 1, last.reshape(b, -1).clamp(min=0)).reshape(b, h, w)
    assert torch.allclose(c["cos"][:, 0], torch.where(last >= 0, torch.cos(2 * ref_angle), 0), atol=1e-6)


def test_angle_overlap_max_labels_every_valid_angle_where_bands_overlap():
    a0, a1 = 0.0, 1.2
    g = torch.tensor([[[40.0, 40.0, a0, 30.0, 20.0], [40.0, 40.0, a1, 30.0, 20.0]]])
    both = ggt_targets(g, (80, 80), angle_overlap="max")
    best = ggt_targets(g, (80, 80), angle_overlap="best")
    lab0, lab1 = (angle_bin_labels(torch.tensor(a), 18, 1.0) for a in (a0, a1))
    assert torch.allclose(both["angle"][0, :, 40, 40], torch.maximum(lab0, lab1))      # two modes
    one = best["angle"][0, :, 40, 40]
    assert torch.allclose(one, lab0) or torch.allclose(one, lab1)                      # one of them
    # where only one band holds the pixel (along the first rectangle's jaw), its label alone
    assert torch.allclose(both["angle"][0, :, 48, 40], lab0)
    for key in ("quality", "width"):                                                   # only the angle changes
        assert torch.equal(both[key], best[key])
    assert both["angle"][0, :, 5, 5].abs().sum() == 0
    assert GaussianGCNN(angle_overlap="max").encode_targets(g, (80, 80))["angle"].equal(both["angle"])
    with pytest.raises(ConfigError, match=r"model\.targets\.angle_overlap"):
        GaussianGCNN(angle_overlap="mean")


def test_checkpoints_written_before_the_cross_entropy_default_load_with_the_loss_they_were_trained_with():
    m = GaussianGCNN(scales=1)
    assert (m.hp.loss.angle_loss, m.hp.loss.angle_pixels, m.hp.targets.angle_overlap) == ("softmax_ce", "graspable", "max")
    # a flat checkpoint of an earlier version, and a grouped one without the three options
    for stored in ({"ggt": True, "sigma_q": 0.1, "scales": 1}, {"ggt": True, "loss": {"angle_reduction": "sum"}, "targets": {}}):
        old = GaussianGCNN(scales=1)
        old.on_load_checkpoint({"hyper_parameters": stored})
        assert (old.hp.loss.angle_loss, old.hp.loss.angle_pixels, old.hp.targets.angle_overlap) == ("smooth_l1", "all", "best")
        assert old.hparams["loss"]["angle_loss"] == "smooth_l1" and old.hparams["targets"]["angle_overlap"] == "best"
        scores = torch.rand(1, 18, 4, 4)
        assert old._bin_scores(scores).equal(scores)            # the regressed bins are read as they are
    # a checkpoint that stores them keeps them
    new = GaussianGCNN(scales=1)
    new.on_load_checkpoint({"hyper_parameters": m.hparams})
    assert new.hp == m.hp


def test_a_checkpoint_without_sigma_q_loads_with_the_one_it_was_trained_with():
    """σ_q's default changed from 1/12 to 1/3 (chosen on validation data): a checkpoint that stores
    no σ_q was trained with 1/12 and gets it back; one that stores a σ_q keeps it."""
    from zoo.planar.hparams import GaussianTargets

    assert GaussianTargets.sigma_q == pytest.approx(1 / 3)
    ckpt = {"hyper_parameters": GaussianGCNN(channels=4, ggt=True, scales=1).hp.as_dict()}
    stored = dict(ckpt["hyper_parameters"]["targets"])
    ckpt["hyper_parameters"]["targets"] = {k: v for k, v in stored.items() if k != "sigma_q"}
    fresh = GaussianGCNN(channels=4, ggt=True, scales=1)
    fresh.on_load_checkpoint(ckpt)
    assert fresh.hp.targets.sigma_q == pytest.approx(1 / 12)
    ckpt["hyper_parameters"]["targets"] = dict(stored, sigma_q=0.2)
    kept = GaussianGCNN(channels=4, ggt=True, scales=1, targets={"sigma_q": 0.2})   # as Lightning builds it
    kept.on_load_checkpoint(ckpt)
    assert kept.hp.targets.sigma_q == pytest.approx(0.2)
