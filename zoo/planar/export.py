"""Export of a planar model for deployment (ONNX or TorchScript); the verb is ``zoo export`` (zoo/cli/export.py).

What is exported is the model's fast inference network (:func:`zoo.planar.fast.to_inference`):
raw ``(B, C, H, W)`` image in metres (normalisation included) -> the full-resolution maps, named
as the model's output keys (``quality``, ``cos``, ``sin``, ``width``; ``angle`` instead of
``cos``/``sin`` for a Gaussian-GCNN with GGT). Batch and spatial axes are dynamic; ``H`` and
``W`` must be multiples of the model's size multiple (GG-CNN 12, GG-CNN2 and GR-ConvNet 4,
Gaussian-GCNN 16 - ``predict_grasps`` pads to it; the ONNX graph is traced at a multiple, so
the pad-and-crop for other sizes is not in it); the multiple is stored in the ONNX metadata
(``size_multiple``) and as the TorchScript module's ``size_multiple`` attribute.

Formats:

- ``onnx``: the legacy (TorchScript-based) ``torch.onnx.export`` at ``opset`` (default 19),
  because the dynamo exporter needs ``onnxscript``, which GraspZoo does not depend on.
  Deformable convolution (Gaussian-GCNN ``dcn=true``): torchvision registers no ONNX symbolic
  for ``deform_conv2d`` (checked for torchvision 0.29), so :func:`register_deform_conv_symbolic`
  maps it to the standard ONNX ``DeformConv`` operator (opset >= 19), which onnxruntime's CPU
  provider runs; a lower ``opset`` with ``dcn=true`` is refused naming ``model.dcn``.
- ``torchscript``: ``torch.jit.script`` of the inference network (control flow kept, so any
  size works there), saved with ``torch.jit.save``; it needs ``import torchvision`` before
  ``torch.jit.load`` when the model has deformable convolutions.

``check=true`` (default) runs the exported file once on a random input and compares its maps
with the PyTorch model's (``max_abs_diff`` in the printed summary; > ``tolerance`` is an error).
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch

from zoo._optional import import_optional
from zoo.errors import ConfigError

__all__ = ["export_model", "register_deform_conv_symbolic", "run_exported", "check_export", "FORMATS", "DEFORM_MIN_OPSET"]

FORMATS = ("onnx", "torchscript")
DEFORM_MIN_OPSET = 19      # ONNX DeformConv was added in opset 19
_REGISTERED: set[int] = set()


def register_deform_conv_symbolic(opset: int = DEFORM_MIN_OPSET) -> None:
    """Map ``torchvision::deform_conv2d`` to ONNX ``DeformConv`` for the TorchScript-based exporter."""
    if opset in _REGISTERED:
        return
    from torch.onnx import symbolic_helper as sh

    @sh.parse_args("v", "v", "v", "v", "v", "i", "i", "i", "i", "i", "i", "i", "i", "b")
    def deform_conv2d(g, x, weight, offset, mask, bias, stride_h, stride_w, pad_h, pad_w, dil_h, dil_w,
                      n_weight_grps, n_offset_grps, use_mask):
        sizes = sh._get_tensor_sizes(weight)
        if sizes is None or any(s is None for s in sizes[-2:]):
            raise RuntimeError("DeformConv export needs a weight of known shape")
        inputs = [x, weight, offset, bias] + ([mask] if use_mask else [])
        return g.op("DeformConv", *inputs, dilations_i=[dil_h, dil_w], group_i=n_weight_grps,
                    kernel_shape_i=list(sizes[-2:]), offset_group_i=n_offset_grps,
                    pads_i=[pad_h, pad_w, pad_h, pad_w], strides_i=[stride_h, stride_w])

    torch.onnx.register_custom_op_symbolic("torchvision::deform_conv2d", deform_conv2d, opset)
    _REGISTERED.add(opset)


def _example(model, size: int | None, batch: int = 1, seed: int = 0) -> torch.Tensor:
    m = int(model.size_multiple)
    side = int(size) if size else int(model.input_size[0])
    side = -(-side // m) * m
    g = torch.Generator().manual_seed(seed)
    return 0.5 + 0.3 * torch.rand(batch, model.input_channels, side, side, generator=g)


def _has_dcn(model) -> bool:
    return bool(getattr(model.hparams, "dcn", False))


def export_model(model, out: str | Path, fmt: str = "onnx", opset: int = 19, size: int | None = None) -> dict:
    """Export ``model`` (a planar zoo entry) to ``out``; returns a summary (names, axes, multiple).

    Raises :class:`~zoo.errors.ConfigError` for an unknown ``format``, or an ``opset`` without
    ``DeformConv`` for a model with deformable convolutions.
    """
    if fmt not in FORMATS:
        raise ConfigError("format", f"must be one of {', '.join(FORMATS)}, got {fmt!r}")
    model = model.eval()
    fast = model.to_inference().cpu()
    x = _example(model, size)
    with torch.inference_mode():
        names = list(fast(x).keys())
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = {"format": fmt, "out": str(out), "input": "image", "outputs": names,
               "input_shape": ["batch", model.input_channels, "height", "width"],
               "size_multiple": int(model.size_multiple), "model": model.zoo_name}
    if fmt == "torchscript":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)     # torch.jit is deprecated but still the format asked for
            torch.jit.save(torch.jit.script(fast), str(out))
        return summary
    opset = int(opset)
    if _has_dcn(model):
        if opset < DEFORM_MIN_OPSET:
            raise ConfigError("model.dcn", f"deformable convolutions export as ONNX DeformConv, which needs "
                                           f"opset >= {DEFORM_MIN_OPSET} (got opset={opset}); raise opset or "
                                           f"export a dcn=false model")
        register_deform_conv_symbolic(opset)
    axes = {0: "batch", 2: "height", 3: "width"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(fast, (x,), str(out), dynamo=False, opset_version=opset, input_names=["image"],
                          output_names=names, dynamic_axes={"image": axes, **{k: axes for k in names}},
                          do_constant_folding=True)
    onnx = import_optional("onnx")
    proto = onnx.load(str(out))
    for key, value in (("size_multiple", str(model.size_multiple)), ("zoo_model", model.zoo_name),
                       ("outputs", ",".join(names))):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.save(proto, str(out))
    summary["opset"] = opset
    return summary


def run_exported(path: str | Path, fmt: str, x: torch.Tensor) -> dict[str, np.ndarray]:
    """Maps of an exported file on ``x`` (onnxruntime on the CPU, or the TorchScript module)."""
    if fmt == "torchscript":
        import torchvision  # noqa: F401  (registers torchvision::deform_conv2d for the loaded module)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            module = torch.jit.load(str(path))
        with torch.inference_mode():
            return {k: v.numpy() for k, v in module(x).items()}
    ort = import_optional("onnxruntime")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    return dict(zip(names, sess.run(names, {"image": x.numpy()})))


def check_export(model, path: str | Path, fmt: str, size: int | None = None, batch: int = 2) -> float:
    """Max absolute difference between the exported file's maps and ``model``'s on a random input."""
    x = _example(model, size, batch=batch, seed=1)
    with torch.inference_mode():
        ref = model.eval()(x) if not hasattr(model.net, "strides") else model.eval()(x, all_scales=False)
    got = run_exported(path, fmt, x)
    missing = set(ref) - set(got)
    if missing:
        raise RuntimeError(f"{path}: exported model lacks outputs {sorted(missing)}")
    return max(float(np.abs(got[k] - ref[k].numpy()).max()) for k in ref)
