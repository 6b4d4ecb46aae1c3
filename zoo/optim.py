"""The optimiser and learning-rate schedule of every zoo LightningModule's ``configure_optimizers``.

Each model's ``optim`` hyper-parameter group names the learning rate, the weight decay and the
schedule: ``constant`` or ``cosine`` (cosine decay over all of the run's optimiser steps, from
``lr`` to ``lr * min_lr_ratio``, stepped every batch). A cosine run's last epochs change the
weights little, which is what lets a fixed-budget study end on a plateau.
"""
from __future__ import annotations

import torch

from zoo.errors import check

__all__ = ["SCHEDULERS", "check_schedule", "configure"]

SCHEDULERS = ("constant", "cosine")
_FALLBACK_STEPS = 1000      # a module used outside a Trainer (no step count to decay over)


def check_schedule(scheduler: str, min_lr_ratio: float, prefix: str) -> None:
    """ConfigError unless ``scheduler`` is known and ``0 <= min_lr_ratio <= 1``."""
    check(scheduler in SCHEDULERS, f"{prefix}.scheduler", f"must be one of {list(SCHEDULERS)}, got {scheduler!r}")
    check(0 <= min_lr_ratio <= 1, f"{prefix}.min_lr_ratio", f"must be in [0, 1], got {min_lr_ratio}")


def configure(module, optimizer_class: type[torch.optim.Optimizer], hp, **options):
    """``optimizer_class(module.parameters(), lr=hp.lr, weight_decay=hp.weight_decay, **options)`` with the
    schedule of ``hp.scheduler`` (``constant`` or ``cosine`` to ``hp.lr * hp.min_lr_ratio``), as
    ``configure_optimizers`` returns it."""
    opt = optimizer_class(module.parameters(), lr=hp.lr, weight_decay=hp.weight_decay, **options)
    if hp.scheduler == "constant":
        return opt
    trainer = getattr(module, "_trainer", None)
    steps = max(1, int(trainer.estimated_stepping_batches)) if trainer is not None else _FALLBACK_STEPS
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=hp.lr * hp.min_lr_ratio)
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
