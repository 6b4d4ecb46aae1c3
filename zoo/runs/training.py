"""The Lightning ``Trainer`` of a composed ``fit`` config, and the scalar metrics it logged."""
from __future__ import annotations

import torch

from zoo.runs.config import instantiate

__all__ = ["build_trainer", "scalar_metrics"]


def build_trainer(cfg, extra_callbacks: list | None = None):
    """The Lightning ``Trainer`` of a composed ``fit`` config (callbacks, loggers, run directory), every
    node instantiated through :func:`zoo.runs.config.instantiate` (allow-listed targets)."""
    callbacks = [instantiate(c, f"callbacks.{k}") for k, c in cfg.callbacks.items() if c is not None]
    callbacks += list(extra_callbacks or [])
    loggers = [instantiate(c, f"logger.{k}") for k, c in cfg.logger.items() if c is not None]
    if cfg.get("matmul_precision"):
        torch.set_float32_matmul_precision(cfg.matmul_precision)
    return instantiate(cfg.trainer, "trainer", callbacks=callbacks, logger=loggers or False, default_root_dir=cfg.run_dir)


def scalar_metrics(trainer, prefix: str) -> dict:
    """The trainer's scalar ``callback_metrics`` whose names start with ``prefix``, as floats."""
    return {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(prefix) and getattr(v, "numel", lambda: 1)() == 1}
