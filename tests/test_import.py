"""`zoo import`: foreign GR-ConvNet / GG-CNN / GG-CNN2 checkpoints -> GraspZoo checkpoints.

The stand-in classes below rebuild the original networks' layouts (attribute names, layer
settings, forward computation) under the original module names, so the tests can write the
files those projects write: whole-module pickles (zip and legacy serialisation) and state dicts.
They are removed from ``sys.modules`` before importing, so the import cannot lean on them.
"""
import hashlib
import json
import os
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

import zoo
from zoo.errors import DataError
from zoo.interop.foreign import ForeignPickleError, import_checkpoint, read_foreign
from zoo.planar.preprocess import normalise_image

ROOT = Path(__file__).resolve().parent.parent
PEER = ROOT.parent / "shared" / "peer-weights"
PEER_FILE = PEER / "grconvnet3-cornell-rgbd-ch16-epoch_30_iou_0.97"
PEER_REF = PEER / "grconvnet3-cornell-rgbd-ch16-reference.npz"
HEADS = {"quality": "pos_output", "cos": "cos_output", "sin": "sin_output", "width": "width_output"}


# -- stand-ins of the original networks -------------------------------------------------------------
class ResidualBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Conv2d(c, c, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, c, 3, padding=1)
        self.bn2 = nn.BatchNorm2d(c)

    def forward(self, x):
        return x + self.bn2(self.conv2(F.relu(self.bn1(self.conv1(x)))))


class GenerativeResnet(nn.Module):
    def __init__(self, input_channels=4, channel_size=32, dropout=False, prob=0.0, conv6_padding=4):
        super().__init__()
        c = channel_size
        self.conv1, self.bn1 = nn.Conv2d(input_channels, c, 9, padding=4), nn.BatchNorm2d(c)
        self.conv2, self.bn2 = nn.Conv2d(c, 2 * c, 4, stride=2, padding=1), nn.BatchNorm2d(2 * c)
        self.conv3, self.bn3 = nn.Conv2d(2 * c, 4 * c, 4, stride=2, padding=1), nn.BatchNorm2d(4 * c)
        for i in range(1, 6):
            setattr(self, f"res{i}", ResidualBlock(4 * c))
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, 4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, 4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, 9, stride=1, padding=conv6_padding)
        for name in HEADS.values():
            setattr(self, name, nn.Conv2d(c, 1, 2))
        self.dropout = dropout
        for name in ("pos", "cos", "sin", "wid"):
            setattr(self, f"dropout_{name}", nn.Dropout(p=prob))

    def forward(self, x):
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.bn3(self.conv3(x)))
        for i in range(1, 6):
            x = getattr(self, f"res{i}")(x)
        x = F.relu(self.bn4(self.conv4(x)))
        x = F.relu(self.bn5(self.conv5(x)))
        x = self.conv6(x)
        drops = dict(zip(HEADS, ("pos", "cos", "sin", "wid")))
        return {k: getattr(self, name)(getattr(self, f"dropout_{drops[k]}")(x) if self.dropout else x)
                for k, name in HEADS.items()}


class GGCNN(nn.Module):
    def __init__(self, input_channels=1):
        super().__init__()
        f, k, s = (32, 16, 8, 8, 16, 32), (9, 5, 3, 3, 5, 9), (3, 2, 2, 2, 2, 3)
        self.conv1 = nn.Conv2d(input_channels, f[0], k[0], stride=s[0], padding=3)
        self.conv2 = nn.Conv2d(f[0], f[1], k[1], stride=s[1], padding=2)
        self.conv3 = nn.Conv2d(f[1], f[2], k[2], stride=s[2], padding=1)
        self.convt1 = nn.ConvTranspose2d(f[2], f[3], k[3], stride=s[3], padding=1, output_padding=1)
        self.convt2 = nn.ConvTranspose2d(f[3], f[4], k[4], stride=s[4], padding=2, output_padding=1)
        self.convt3 = nn.ConvTranspose2d(f[4], f[5], k[5], stride=s[5], padding=3, output_padding=1)
        for name in HEADS.values():
            setattr(self, name, nn.Conv2d(f[5], 1, kernel_size=2))

    def forward(self, x):
        for layer in (self.conv1, self.conv2, self.conv3, self.convt1, self.convt2, self.convt3):
            x = F.relu(layer(x))
        return {k: getattr(self, name)(x) for k, name in HEADS.items()}


class GGCNN2(nn.Module):
    def __init__(self, input_channels=1):
        super().__init__()
        f = (16, 16, 32, 16)
        self.features = nn.Sequential(
            nn.Conv2d(input_channels, f[0], 11, padding=5), nn.ReLU(inplace=True),
            nn.Conv2d(f[0], f[0], 5, padding=2), nn.ReLU(inplace=True),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(f[0], f[1], 5, padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(f[1], f[1], 5, padding=2), nn.ReLU(inplace=True),
            nn.MaxPool2d(2, 2),
            nn.Conv2d(f[1], f[2], 5, dilation=2, padding=4), nn.ReLU(inplace=True),
            nn.Conv2d(f[2], f[2], 5, dilation=4, padding=8), nn.ReLU(inplace=True),
            nn.UpsamplingBilinear2d(scale_factor=2),
            nn.Conv2d(f[2], f[3], 3, padding=1), nn.ReLU(inplace=True),
            nn.UpsamplingBilinear2d(scale_factor=2),
            nn.Conv2d(f[3], f[3], 3, padding=1), nn.ReLU(inplace=True),
        )
        for name in HEADS.values():
            setattr(self, name, nn.Conv2d(f[3], 1, kernel_size=1))

    def forward(self, x):
        x = self.features(x)
        return {k: getattr(self, name)(x) for k, name in HEADS.items()}


STANDINS = {  # class -> the module it lives in in the original repository
    ResidualBlock: "inference.models.grconvnet3", GenerativeResnet: "inference.models.grconvnet3",
    GGCNN: "models.ggcnn", GGCNN2: "models.ggcnn2",
}


@pytest.fixture
def foreign_modules(monkeypatch):
    """Lend the stand-ins their original module names while the test writes files, then withdraw them."""
    made = {}
    for cls, modname in STANDINS.items():
        parts = modname.split(".")
        for i in range(1, len(parts) + 1):
            name = ".".join(parts[:i])
            if name not in made:
                made[name] = types.ModuleType(name)
        setattr(made[modname], cls.__name__, cls)
        monkeypatch.setattr(cls, "__module__", modname)
    for name, mod in made.items():
        monkeypatch.setitem(sys.modules, name, mod)

    def withdraw():
        for name in made:
            sys.modules.pop(name, None)

    return withdraw


def _randomised(net: nn.Module, seed: int = 0) -> nn.Module:
    """Random weights and batch-norm statistics, eval mode (so the check covers every tensor)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in net.state_dict().items():
            if t.dtype.is_floating_point:
                if name.endswith("running_var"):
                    t.copy_(0.5 + torch.rand(t.shape, generator=g))
                else:
                    t.copy_(0.2 * torch.randn(t.shape, generator=g))
    return net.eval()


def _max_diff(a: dict, b: dict, relative: bool = False) -> float:
    return max(float((a[k] - b[k]).abs().max()) / (max(1.0, float(a[k].abs().max())) if relative else 1.0)
               for k in HEADS)


def _check_same_maps(original: nn.Module, ckpt: Path, channels: int, size: int) -> None:
    x = torch.randn(2, channels, size, size, generator=torch.Generator().manual_seed(1))
    model = zoo.load(ckpt)
    with torch.no_grad():
        want = original(x)
        net = model.net
        fast = getattr(net, "fast_train", False)
        if fast:
            net.fast_train = False
        assert _max_diff(want, net(x)) < 1e-5                 # the plain training path: the original function
        if fast:                                                # the fast training path (model.fast_train, default):
            net.fast_train = True                               # phase convolutions, rounding of another order
            assert _max_diff(want, net(x), relative=True) < 1e-5
        # the fast inference path normalises raw input itself
        raw = x + 0.5
        normalised = normalise_image(raw, model.hparams.input_mode)
        assert _max_diff(original(normalised), model.to_inference()(raw), relative=True) < 1e-5


# -- the shared GR-ConvNet file of the original project -----------------------------------------------------
@pytest.mark.skipif(not PEER_FILE.is_file(), reason=f"the original GR-ConvNet checkpoint is not here: {PEER_FILE} "
                    "(the shared/peer-weights folder beside the checkout)")
def test_shared_grconvnet_reproduces_the_reference_maps(tmp_path, run_zoo):
    out = tmp_path / "grconvnet.ckpt"
    res = run_zoo("import", PEER_FILE, f"out={out}", "pixel_size=0.0015")
    assert res.returncode == 0, res.stderr
    assert "input_mode: rgbd (4 input channels" in res.stdout and "channels: 16" in res.stdout
    assert "dropout: 0.1" in res.stdout
    ckpt = torch.load(out, map_location="cpu", weights_only=True)
    record = ckpt["zoo_import"]
    assert record["sha256"] == hashlib.sha256(PEER_FILE.read_bytes()).hexdigest()
    assert record["serialisation"] == "legacy" and record["kind"] == "module"
    assert record["foreign_class"] == "inference.models.grconvnet3.GenerativeResnet"
    assert ckpt["zoo_pixel_size"] == 0.0015
    model = zoo.load(out)
    assert model.hparams.input_mode == "rgbd" and model.hparams.channels == 16
    ref = np.load(PEER_REF)
    x = torch.from_numpy(ref["input"])
    with torch.no_grad():
        maps = model.net(x)
        # the fast inference path normalises its raw input itself: same maps as the network on that
        raw = x + torch.tensor([0.6, 0.4, 0.5, 0.45]).view(1, 4, 1, 1)
        fast, slow = model.inference_maps(raw), model.net(normalise_image(raw, "rgbd"))
    for name in HEADS:
        assert np.abs(maps[name].numpy() - ref[name]).max() <= 1e-5, name
        assert float((fast[name] - slow[name]).abs().max()) <= 1e-4, name
    # zoo predict runs on it
    import cv2

    depth = np.full((120, 160), 0.6, np.float32)
    depth[40:80, 50:110] = 0.55
    cv2.imwrite(str(tmp_path / "d.png"), (depth * 1000).astype(np.uint16))
    cv2.imwrite(str(tmp_path / "c.png"), np.full((120, 160, 3), 128, np.uint8))
    res = run_zoo("predict", f"ckpt={out}", f"input={tmp_path / 'd.png'}", f"rgb={tmp_path / 'c.png'}", "n=2")
    assert res.returncode == 0, res.stderr
    assert len(json.loads(res.stdout)["grasps"]) >= 1


# -- files written here in the original projects' layouts ------------------------------------------------
@pytest.mark.filterwarnings("ignore:Couldn't retrieve source code")
@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy"])
def test_grconvnet_whole_module_any_width_dropout_off(tmp_path, foreign_modules, legacy):
    net = _randomised(GenerativeResnet(input_channels=1, channel_size=8, dropout=False, prob=0.3))
    src = tmp_path / "grconvnet_depth_ch8"
    torch.save(net, src, _use_new_zipfile_serialization=not legacy)
    foreign_modules()
    assert "inference.models.grconvnet3" not in sys.modules
    summary = import_checkpoint(src, out=tmp_path / "out.ckpt")
    assert summary["hparams"]["input_mode"] == "depth" and summary["hparams"]["channels"] == 8
    assert summary["hparams"]["dropout"] == 0.0                   # built with dropout off
    assert summary["serialisation"] == ("legacy" if legacy else "zip")
    _check_same_maps(net, tmp_path / "out.ckpt", 1, 32)


def test_grconvnet_rgb_dropout_on_and_state_dict(tmp_path, foreign_modules):
    net = _randomised(GenerativeResnet(input_channels=3, channel_size=4, dropout=True, prob=0.25), seed=3)
    torch.save(net, tmp_path / "whole")
    torch.save(net.state_dict(), tmp_path / "sd.pt")
    foreign_modules()
    whole = import_checkpoint(tmp_path / "whole", out=tmp_path / "whole.ckpt")
    assert whole["hparams"]["input_mode"] == "rgb" and whole["hparams"]["dropout"] == 0.25
    sd = import_checkpoint(tmp_path / "sd.pt", out=tmp_path / "sd.ckpt")
    assert sd["kind"] == "state_dict" and sd["hparams"]["channels"] == 4
    for ckpt in ("whole.ckpt", "sd.ckpt"):
        _check_same_maps(net, tmp_path / ckpt, 3, 36)          # 36: padded to 36 inside, no crop needed


@pytest.mark.filterwarnings("ignore:Couldn't retrieve source code")
@pytest.mark.parametrize("cls,size", [(GGCNN, 48), (GGCNN2, 32)], ids=["ggcnn", "ggcnn2"])
@pytest.mark.parametrize("layout", ["state_dict", "module_zip", "module_legacy"])
def test_ggcnn_family_state_dicts_and_whole_modules(tmp_path, foreign_modules, cls, size, layout):
    net = _randomised(cls(input_channels=1), seed=5)
    src = tmp_path / "foreign.pt"
    if layout == "state_dict":
        torch.save(net.state_dict(), src)
    else:
        torch.save(net, src, _use_new_zipfile_serialization=layout == "module_zip")
    foreign_modules()
    summary = import_checkpoint(src, out=tmp_path / "out.ckpt")
    assert summary["zoo_model"] == cls.__name__.lower()
    assert summary["hparams"]["input_mode"] == "depth"
    assert summary["kind"] == ("state_dict" if layout == "state_dict" else "module")
    _check_same_maps(net, tmp_path / "out.ckpt", 1, size)


def test_layer_settings_that_differ_are_refused(tmp_path, foreign_modules):
    net = GenerativeResnet(input_channels=1, channel_size=4, conv6_padding=3)    # same tensor shapes
    torch.save(net, tmp_path / "odd")
    foreign_modules()
    with pytest.raises(DataError, match=r"layer 'conv6' has padding=\(3, 3\)"):
        import_checkpoint(tmp_path / "odd")


# -- what must not load ----------------------------------------------------------------------------------------
class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy"])
def test_malicious_pickle_is_refused_and_nothing_runs(tmp_path, run_zoo, legacy):
    marker = tmp_path / "pwned"
    src = tmp_path / "evil.pt"
    torch.save({"conv1.weight": torch.zeros(1), "payload": _Evil(marker)}, src,
               _use_new_zipfile_serialization=not legacy)
    assert not marker.exists()
    with pytest.raises(ForeignPickleError, match=r"refusing to unpickle (posix|os|nt)\.system"):
        read_foreign(src)
    res = run_zoo("import", src, f"out={tmp_path / 'x.ckpt'}")
    assert res.returncode == 2
    assert "system" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not marker.exists() and not (tmp_path / "x.ckpt").exists()


def test_unknown_classes_and_non_checkpoints_name_the_problem(tmp_path):
    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = nn.Conv2d(1, 1, 1)

    Net.__module__, Net.__qualname__ = __name__, "Net"
    sys.modules[__name__].Net = Net
    try:
        torch.save(Net(), tmp_path / "net.pt")
    finally:
        del sys.modules[__name__].Net
    with pytest.raises(ForeignPickleError, match=rf"{__name__}\.Net"):
        read_foreign(tmp_path / "net.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="junk.pt: not a readable torch checkpoint"):
        import_checkpoint(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(DataError, match="none of GR-ConvNet's"):
        import_checkpoint(tmp_path / "other.pt")
