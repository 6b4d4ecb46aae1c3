"""``zoo export ckpt=PATH format=onnx|torchscript out=FILE``: a planar model for deployment.

The command line of :mod:`zoo.planar.export` (which holds the export itself and knows no config).
"""
from __future__ import annotations

import json
from pathlib import Path

from zoo.cli.common import Verb, compose_verb
from zoo.errors import ConfigError
from zoo.runs import check_output_path, load_checkpoint
from zoo.typecheck import check_value

__all__ = ["VERB", "run"]


def run(argv: list[str]) -> int:
    """``zoo export ckpt=PATH [format=onnx|torchscript] [out=FILE] [opset=19] [size=N] [check=true]``."""
    from omegaconf import MissingMandatoryValue

    from zoo.planar.export import FORMATS, check_export, export_model  # local: light entry point

    cfg, _, _ = compose_verb(argv, "export")
    if cfg is None:
        return 0
    try:
        ckpt = cfg.ckpt
    except MissingMandatoryValue:
        raise ConfigError("ckpt", "is required (zoo export ckpt=PATH format=onnx|torchscript out=FILE)") from None
    fmt = str(cfg.format)
    if fmt not in FORMATS:
        raise ConfigError("format", f"must be one of {', '.join(FORMATS)}, got {fmt!r}")
    check_value("size", cfg.get("size"), int)
    check_value("opset", cfg.get("opset"), int)
    check_value("tolerance", cfg.get("tolerance"), float)
    if cfg.get("size") is not None and int(cfg.size) < 1:
        raise ConfigError("size", f"must be >= 1 pixel, got {cfg.size}")
    default = Path(str(ckpt)).with_suffix(".onnx" if fmt == "onnx" else ".torchscript.pt")
    out = check_output_path(Path(cfg.out) if cfg.get("out") else default, "out")    # before any work
    model = load_checkpoint(ckpt, "planar", "export")
    summary = export_model(model, out, fmt, opset=int(cfg.opset), size=cfg.get("size"))
    summary["ckpt"] = str(ckpt)
    if cfg.get("check", True):
        diff = check_export(model, out, fmt, size=cfg.get("size"))
        summary["max_abs_diff"] = diff
        if not diff <= float(cfg.tolerance):
            raise RuntimeError(f"{out}: exported maps differ from the model's by {diff:.3g} > tolerance {cfg.tolerance}")
    print(json.dumps(summary, indent=2))
    return 0


VERB = Verb(
    name="export",
    help="a planar model's fast inference network as ONNX or TorchScript",
    run=run,
    usage="zoo export ckpt=PATH [format=onnx|torchscript] [out=FILE] [--cfg job] [KEY=VALUE ...]",
    config="export",
    examples=("zoo export ckpt=checkpoints/demo/checkpoints/last.ckpt format=onnx out=ggcnn.onnx",
              "zoo export ckpt=PATH format=torchscript size=320"),
)
