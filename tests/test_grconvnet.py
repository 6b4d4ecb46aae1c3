"""GR-ConvNet: the published architecture, its loss, decoding, checkpoints and ablation row."""
import math
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from zoo.errors import ConfigError
from zoo.geometry import rect_match
from zoo.planar import GRConvNet
from zoo.planar.blocks import ResidualBlock
from zoo.planar.targets import ggcnn_targets


def n_params(m):
    return sum(p.numel() for p in m.parameters())


def test_published_parameter_count():
    assert n_params(GRConvNet(input_mode="rgbd")) == 1_900_900      # the paper's 1.9 M (RGB-D)
    assert n_params(GRConvNet()) == 1_893_124
    assert n_params(GRConvNet(channels=16)) == 475_268


def test_published_layers():
    net = GRConvNet(input_mode="rgbd", dropout=0.1).net
    assert (net.conv1.kernel_size, net.conv1.in_channels, net.conv1.out_channels) == ((9, 9), 4, 32)
    assert [(c.kernel_size, c.stride, c.out_channels) for c in (net.conv2, net.conv3)] == [((4, 4), (2, 2), 64), ((4, 4), (2, 2), 128)]
    assert len(net.residual) == 5 and all(isinstance(b, ResidualBlock) for b in net.residual)
    ups = [m for m in net.modules() if isinstance(m, nn.ConvTranspose2d)]
    assert [(u.kernel_size, u.stride, u.out_channels) for u in ups] == [((4, 4), (2, 2), 64), ((4, 4), (2, 2), 32), ((9, 9), (1, 1), 32)]
    assert net.dropout.p == 0.1
    assert set(net.heads) == {"quality", "cos", "sin", "width"}
    assert all(h.kernel_size == (2, 2) and h.out_channels == 1 for h in net.heads.values())


@pytest.mark.parametrize("shape", [(224, 224), (96, 96), (50, 77)])
def test_maps_have_input_size(shape):
    out = GRConvNet(channels=8).eval()(torch.rand(2, 1, *shape))
    assert set(out) == {"quality", "cos", "sin", "width"}
    assert all(v.shape == (2, 1, *shape) for v in out.values())


@pytest.mark.parametrize("kwargs,key", [(dict(channels=0), "model.channels"), (dict(channels=2.5), "model.channels"),
                                        (dict(dropout=1.0), "model.dropout"), (dict(max_width=-1), "model.targets.max_width")])
def test_bad_values_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        GRConvNet(**kwargs)


def test_loss_is_the_sum_of_smooth_l1_losses():
    torch.manual_seed(0)
    m = GRConvNet(channels=8)
    g = torch.tensor([[[40.0, 30.0, 0.5, 30.0, 15.0]]])
    out = m(torch.rand(1, 1, 64, 64))
    t = ggcnn_targets(g, (64, 64))
    parts = m.compute_loss(out, g)
    for k in ("quality", "cos", "sin", "width"):
        assert torch.allclose(parts[k], F.smooth_l1_loss(out[k], t[k]))
    assert torch.allclose(parts["loss"], sum(parts[k] for k in ("quality", "cos", "sin", "width")))


@pytest.mark.parametrize("a", [-1.2, 0.0, 0.9])
def test_decoding_a_target_map_returns_its_rectangle(a):
    m = GRConvNet()
    g = torch.tensor([[[120.0, 90.0, a, 60.0, 30.0]]])
    best = m.decode(ggcnn_targets(g, (224, 224)), n=2)[0, 0]
    assert rect_match(best[:5], g[0]) and abs(best[3] - 60) <= 1.5


def test_ablation_row_trains_tests_saves_and_reloads_in_a_fresh_process(tmp_path, quiet_trainer):
    import lightning as L
    from hydra.utils import instantiate

    from zoo.cli import compose

    cfg, _ = compose("fit", ["experiment=ablation_grconvnet", "data.image_size=64", "data.n_train=4", "data.n_val=2",
                             "data.n_test=2", "data.batch_size=2", "data.num_workers=0", "model.channels=8"])
    assert cfg.name == "ablation_grconvnet" and cfg.model._target_ == "zoo.planar.GRConvNet"
    L.seed_everything(0, verbose=False)
    dm, model = instantiate(cfg.data), instantiate(cfg.model)
    trainer = quiet_trainer(3)
    trainer.fit(model, datamodule=dm)
    metrics = trainer.test(model, datamodule=dm, verbose=False)[0]
    assert {"test/acc_iou25", "test/acc_iou45_ang15", "test/acc_iou35_ang20"} <= set(metrics)
    path = tmp_path / "g.ckpt"
    trainer.save_checkpoint(path)
    x = torch.rand(1, 1, 64, 64, generator=torch.Generator().manual_seed(1))
    np.save(tmp_path / "x.npy", x.numpy())
    with torch.no_grad():
        np.save(tmp_path / "ref.npy", model.eval()(x)["quality"].numpy())
    code = f"""
import numpy as np, torch, zoo
from zoo.planar import GRConvNet
x = torch.from_numpy(np.load(r"{tmp_path / 'x.npy'}"))
ref = np.load(r"{tmp_path / 'ref.npy'}")
for m in (zoo.load(r"{path}"), GRConvNet.load_from_checkpoint(r"{path}").eval()):
    assert type(m) is GRConvNet and m.hp.channels == 8 and m.hp.dropout == 0.1
    with torch.no_grad():
        assert np.allclose(m(x)["quality"].numpy(), ref, atol=1e-5)
    rows = m.predict_grasps(np.full((70, 90), 0.7, np.float32), n=2)
    assert rows.ndim == 2 and rows.shape[1] == 6
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")
    assert math.isfinite(metrics["test/loss"])
