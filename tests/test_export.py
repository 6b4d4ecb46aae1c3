"""Export of the planar models (zoo.planar.export, the verb in zoo/cli/export.py): ONNX (onnxruntime) and TorchScript parity."""
import json

import numpy as np
import pytest
import torch

from zoo.errors import ConfigError
from zoo.planar import GGCNN, GGCNN2, GaussianGCNN, GRConvNet
from zoo.planar.export import export_model, run_exported

MODELS = {
    "ggcnn": (lambda: GGCNN(), [(1, 96, 96), (3, 72, 120)]),
    "ggcnn2": (lambda: GGCNN2(), [(1, 64, 64), (2, 48, 88)]),
    "grconvnet": (lambda: GRConvNet(channels=8), [(1, 64, 64), (2, 40, 76)]),
    "gaussian_gcnn_full": (lambda: GaussianGCNN(channels=4), [(1, 64, 64), (2, 48, 80)]),
    "gaussian_gcnn_baseline": (lambda: GaussianGCNN(channels=4, dcn=False, glff=False, ggt=False), [(2, 32, 64)]),
}


def randomise(model, seed=0):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.copy_(0.1 * torch.randn(m.num_features, generator=g))
                m.running_var.copy_(0.5 + torch.rand(m.num_features, generator=g))
            if type(m).__name__ == "DeformConvBNReLU":          # sampling off the regular grid
                m.offset.weight.normal_(0, 0.3, generator=g)
                m.offset.bias.normal_(0, 0.5, generator=g)
    return model.eval()


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
@pytest.mark.parametrize("name", list(MODELS))
def test_exported_maps_equal_the_pytorch_model(tmp_path, name, fmt):
    torch.manual_seed(0)
    build, shapes = MODELS[name]
    model = randomise(build())
    info = export_model(model, tmp_path / f"m.{fmt}", fmt, size=shapes[0][1])
    assert info["size_multiple"] == model.size_multiple
    for b, h, w in shapes:                                    # dynamic batch and spatial axes
        x = 0.5 + 0.3 * torch.rand(b, model.input_channels, h, w)
        with torch.inference_mode():
            ref = model(x, all_scales=False) if isinstance(model, GaussianGCNN) else model(x)
        got = run_exported(tmp_path / f"m.{fmt}", fmt, x)
        assert set(got) == set(ref) == set(info["outputs"])
        for k in ref:
            assert got[k].shape == tuple(ref[k].shape)
            assert np.abs(got[k] - ref[k].numpy()).max() <= 1e-4, k


def test_onnx_deformable_convolution_is_the_standard_operator_and_metadata(tmp_path):
    import onnx

    model = randomise(GaussianGCNN(channels=4))
    export_model(model, tmp_path / "m.onnx", "onnx", size=32)
    proto = onnx.load(str(tmp_path / "m.onnx"))
    ops = {n.op_type for n in proto.graph.node}
    assert "DeformConv" in ops and "DepthToSpace" in ops and "ConvTranspose" not in ops
    assert {p.key: p.value for p in proto.metadata_props}["size_multiple"] == "16"
    assert max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")) >= 19


def test_export_refuses_what_it_cannot_do(tmp_path):
    with pytest.raises(ConfigError, match="model.dcn"):
        export_model(GaussianGCNN(channels=4), tmp_path / "m.onnx", "onnx", opset=17, size=32)
    with pytest.raises(ConfigError, match="format"):
        export_model(GGCNN(), tmp_path / "m.x", "tflite")
    export_model(GaussianGCNN(channels=4, dcn=False), tmp_path / "ok.onnx", "onnx", opset=17, size=32)


def test_zoo_export_cli(tmp_path, capsys):
    from zoo.cli import main

    import lightning as L

    model = GGCNN2()
    trainer = L.Trainer(max_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(model)
    ckpt = tmp_path / "m.ckpt"
    trainer.save_checkpoint(ckpt)
    capsys.readouterr()
    assert main(["export", f"ckpt={ckpt}", "format=onnx", f"out={tmp_path / 'm.onnx'}", "size=64"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["out"] == str(tmp_path / "m.onnx") and summary["max_abs_diff"] <= 1e-4
    assert summary["outputs"] == ["quality", "cos", "sin", "width"]
    x = 0.5 + 0.3 * torch.rand(2, 1, 48, 52)
    got = run_exported(tmp_path / "m.onnx", "onnx", x)
    with torch.inference_mode():
        ref = model.eval()(x)
    assert all(np.abs(got[k] - ref[k].numpy()).max() <= 1e-4 for k in ref)
    assert main(["export", f"ckpt={ckpt}", "format=tflite"]) == 2
    assert "format" in capsys.readouterr().err
    assert main(["export", "format=onnx"]) == 2
    assert "ckpt" in capsys.readouterr().err
    assert main(["export", f"ckpt={ckpt}", "format=torchscript"]) == 0          # default file next to the checkpoint
    assert json.loads(capsys.readouterr().out)["out"] == str(tmp_path / "m.torchscript.pt")
    assert (tmp_path / "m.torchscript.pt").is_file()
