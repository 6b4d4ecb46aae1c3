import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from zoo.errors import ConfigError
from zoo.geometry import angle_difference, rect_match
from zoo.planar import GGCNN, GGCNN2
from zoo.planar.decode import decode_grasps, find_peaks
from zoo.planar.targets import ggcnn_targets, rect_local_coords


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def test_published_parameter_counts():
    assert n_params(GGCNN()) == 62_420
    assert n_params(GGCNN2()) == 66_676


@pytest.mark.parametrize("cls", [GGCNN, GGCNN2])
@pytest.mark.parametrize("mode,channels", [("depth", 1), ("rgbd", 4)])
def test_maps_have_input_size(cls, mode, channels):
    m = cls(input_mode=mode)
    out = m(torch.rand(2, channels, 300, 300))
    assert set(out) == {"quality", "cos", "sin", "width"}
    assert all(v.shape == (2, 1, 300, 300) for v in out.values())


def test_bad_hyperparameters_name_the_key():
    with pytest.raises(ConfigError, match="model.targets.max_width"):
        GGCNN(max_width=0)
    with pytest.raises(ConfigError, match="model.input_mode"):
        GGCNN(input_mode="lidar")
    with pytest.raises(ConfigError, match="model.decoding.quality_sigma"):
        GGCNN(quality_sigma=-1)


def rect(cx, cy, a, w, j):
    return torch.tensor([[[cx, cy, a, w, j]]], dtype=torch.float32)


def test_ggcnn_targets_middle_third():
    a = 0.3
    t = ggcnn_targets(rect(100, 80, a, 60, 30), (200, 200), max_width=150)
    ax, ay = math.cos(a), -math.sin(a)
    jx, jy = -ay, ax

    def at(u, v):
        x, y = 100 + u * ax + v * jx, 80 + u * ay + v * jy
        return int(round(y)), int(round(x))

    q = t["quality"][0, 0]
    assert q[at(0, 0)] == 1 and q[at(8, 0)] == 1 and q[at(0, 12)] == 1
    assert q[at(14, 0)] == 0 and q[at(-14, 0)] == 0      # beyond the middle third (±10 px)
    assert q[at(0, 18)] == 0                              # beyond the jaw
    r, c = at(0, 0)
    assert t["cos"][0, 0, r, c] == pytest.approx(math.cos(2 * a), abs=1e-6)
    assert t["sin"][0, 0, r, c] == pytest.approx(math.sin(2 * a), abs=1e-6)
    assert t["width"][0, 0, r, c] == pytest.approx(60 / 150, abs=1e-6)
    assert t["cos"][0, 0].abs().sum() > 0 and t["cos"][0, 0][q == 0].abs().max() == 0


def test_targets_ignore_nan_padding_and_later_rectangles_win():
    g = torch.tensor([[[50, 50, 0.0, 60, 30], [50, 50, 1.0, 60, 30], [math.nan] * 5]], dtype=torch.float32)
    t = ggcnn_targets(g, (100, 100))
    assert torch.isfinite(t["cos"]).all()
    assert t["cos"][0, 0, 50, 50] == pytest.approx(math.cos(2.0), abs=1e-6)
    empty = ggcnn_targets(torch.full((1, 3, 5), math.nan), (40, 40))
    assert empty["quality"].sum() == 0


@pytest.mark.parametrize("cls", [GGCNN, GGCNN2])
@pytest.mark.parametrize("a", [-1.2, -0.4, 0.0, 0.7, 1.5])
def test_decoding_recovers_the_rectangle_of_a_target_map(cls, a):
    m = cls()
    g = rect(140, 160, a, 72, 36)
    t = ggcnn_targets(g, (300, 300), max_width=m.hp.targets.max_width)
    rows = m.decode(t, n=3)
    best = rows[0, 0]
    # GG-CNN's binary label is flat over the middle third: the centre is recovered to within
    # that band (the Gaussian-guided labels of GaussianGCNN peak on the centre line itself)
    u, v = rect_local_coords(g, best[None, :2])
    assert abs(float(u)) <= 72 / 6 and abs(float(v)) <= 36 / 2
    assert float(angle_difference(best[2], torch.tensor(a))) < math.radians(1)
    assert abs(best[3] - 72) <= 1.5 and best[4] == pytest.approx(best[3] * 0.5)
    assert rect_match(best[:5], g[0])                # counts as correct under the rectangle metric
    assert torch.isnan(rows[0, 1:]).all()   # one plateau, one peak


def test_find_peaks_suppresses_neighbours_and_thresholds():
    q = torch.zeros(1, 50, 50)
    q[0, 10, 10], q[0, 12, 12], q[0, 40, 40], q[0, 30, 5] = 0.9, 0.8, 0.7, 0.1
    q[0, 20:24, 30:36] = 0.5       # a flat plateau smaller than the window: one peak, its first pixel
    scores, idx = find_peaks(q, n=5, window=7, threshold=0.2)
    assert scores[0, :3].tolist() == pytest.approx([0.9, 0.7, 0.5])
    assert idx[0, :3].tolist() == [10 * 50 + 10, 40 * 50 + 40, 20 * 50 + 30]
    assert torch.isinf(scores[0, 3:]).all()
    rows = decode_grasps(q, torch.zeros_like(q), torch.full_like(q, 30.0), n=5, window=7)
    assert rows.shape == (1, 5, 6) and torch.isnan(rows[0, 3:]).all()
    assert rows[0, 0, :2].tolist() == [10, 10]


def test_fit_one_batch_lowers_the_loss(train_steps):
    from datamodules.planar import PlanarGraspDataModule

    torch.manual_seed(0)
    dm = PlanarGraspDataModule(n_train=4, n_val=4, n_test=1, batch_size=4, num_workers=0, image_size=144)
    batch = next(iter(dm.val_dataloader()))
    losses = train_steps(GGCNN(), batch, steps=80, lr=3e-3)
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.parametrize("shape", [(300, 300), (250, 333), (480, 640)])
def test_predict_grasps_any_size(shape):
    m = GGCNN()
    rng = np.random.default_rng(0)
    depth = (0.7 + 0.01 * rng.standard_normal(shape)).astype(np.float32)
    depth[50:60, 50:60] = 0.0   # a hole
    depth[100:150, 120:140] = 0.62
    rows = m.predict_grasps(depth, n=4)
    assert rows.ndim == 2 and rows.shape[1] == 6 and len(rows) <= 4
    assert np.isfinite(rows).all()
    if len(rows):
        assert (rows[:, 0] >= 0).all() and (rows[:, 0] < shape[1]).all()
        assert (rows[:, 1] >= 0).all() and (rows[:, 1] < shape[0]).all()
        assert (np.diff(rows[:, 5]) <= 0).all()     # best first


def test_predict_grasps_rejects_bad_input():
    m = GGCNN()
    with pytest.raises(ValueError, match="depth"):
        m.predict_grasps(np.zeros((0, 10), np.float32))
    with pytest.raises(ValueError, match="no valid pixel"):
        m.predict_grasps(np.full((40, 40), np.nan, np.float32))
    with pytest.raises(ValueError, match="RGB"):
        GGCNN(input_mode="rgbd").predict_grasps(np.ones((40, 40), np.float32))


@pytest.mark.parametrize("cls", [GGCNN, GGCNN2])
def test_checkpoint_round_trip_in_a_fresh_process(tmp_path, cls):
    import lightning as L

    torch.manual_seed(0)
    model = cls(lr=2e-3, nms_window=15)
    trainer = L.Trainer(max_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(model)
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    x = torch.rand(1, 1, 96, 96, generator=torch.Generator().manual_seed(3))
    np.save(tmp_path / "x.npy", x.numpy())
    np.save(tmp_path / "ref.npy", model.eval()(x)["quality"].detach().numpy())
    code = f"""
import numpy as np, torch, zoo
from {cls.__module__} import {cls.__name__}
x = torch.from_numpy(np.load(r"{tmp_path / 'x.npy'}"))
ref = np.load(r"{tmp_path / 'ref.npy'}")
for m in (zoo.load(r"{path}"), {cls.__name__}.load_from_checkpoint(r"{path}")):
    assert not m.training or m is not None
    m.eval()
    assert m.hp.decoding.nms_window == 15 and m.hp.optim.lr == 2e-3
    assert np.allclose(m(x)["quality"].detach().numpy(), ref, atol=1e-6)
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")


def test_load_rejects_foreign_files(tmp_path):
    import zoo

    with pytest.raises(FileNotFoundError):
        zoo.load(tmp_path / "missing.ckpt")
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.ckpt"):
        zoo.load(bad)
    torch.save({"state_dict": {}}, tmp_path / "plain.ckpt")
    with pytest.raises(ValueError, match="not a GraspZoo checkpoint"):
        zoo.load(tmp_path / "plain.ckpt")


@pytest.mark.parametrize("window", [1, 3, 7, 21])
def test_separable_box_max_equals_the_square_max_pool(window):
    from zoo.planar.decode import _box_max

    x = torch.rand(3, 41, 57)
    ref = torch.nn.functional.max_pool2d(x[:, None], window, stride=1, padding=window // 2)[:, 0]
    assert torch.equal(_box_max(x, window), ref)
