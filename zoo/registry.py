"""The zoo: model name -> LightningModule class, and loading of any zoo checkpoint."""
from __future__ import annotations

import importlib
from pathlib import Path

import torch

__all__ = ["MODELS", "models", "get", "load", "describe"]

# name -> "module:Class"; imported on first use so that `import zoo` stays light.
MODELS: dict[str, str] = {
    "ggcnn": "zoo.planar.ggcnn:GGCNN",
    "ggcnn2": "zoo.planar.ggcnn2:GGCNN2",
    "grconvnet": "zoo.planar.grconvnet:GRConvNet",
    "gaussian_gcnn": "zoo.planar.gaussian_gcnn:GaussianGCNN",
    "tog_v1": "zoo.tog.v1:TOGv1",
    "tog_v2": "zoo.tog.v2:TOGv2",
}


def models() -> list[str]:
    """Names of the models in the zoo."""
    return sorted(MODELS)


def get(name: str):
    """The LightningModule class registered under ``name``."""
    if name not in MODELS:
        raise KeyError(f"unknown model {name!r}; the zoo has: {', '.join(models())}")
    module, cls = MODELS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def load(path: str | Path, map_location: str | torch.device = "cpu"):
    """Load any zoo checkpoint into its LightningModule class, in eval mode.

    Works in a fresh process with no config: the class is named in the checkpoint and the
    hyper-parameters it stores are plain Python values, so torch's default ``weights_only``
    loading applies.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt or foreign file
        raise ValueError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    name = ckpt.get("zoo_model") if isinstance(ckpt, dict) else None
    if not name:
        raise ValueError(f"{path}: not a GraspZoo checkpoint (no 'zoo_model' entry)")
    model = get(name).load_from_checkpoint(path, map_location=map_location)
    # metres per pixel of the training images at their working distance, where recorded
    model.pixel_size = ckpt.get("zoo_pixel_size")
    return model.eval()


def describe() -> list[dict]:
    """One row per model: name, thread, parameter count (default constructor), input size.

    A class with ``variants`` (name -> constructor flags, e.g. the ablation rows of
    :class:`~zoo.planar.GaussianGCNN`) gets one more row per variant, named ``model:variant``.
    """
    rows = []
    for name in models():
        cls = get(name)
        configs = [(name, {})] + [(f"{name}:{v}", flags) for v, flags in getattr(cls, "variants", {}).items()]
        for row_name, flags in configs:
            model = cls(**flags)
            rows.append({
                "name": row_name,
                "thread": cls.thread,
                "parameters": sum(p.numel() for p in model.parameters()),
                "input": "x".join(str(s) for s in cls.input_size) + f" {getattr(model.hparams, 'input_mode', '')}".rstrip(),
            })
    return rows
