"""The optimiser group of every zoo model and the one ``configure_optimizers`` they all return.

:class:`Optim` is the ``optim`` hyper-parameter group of every trained zoo model (the keys a user
writes as ``model.optim.lr=...``): ``optimizer`` (``adam`` or ``adamw``), ``lr``, ``weight_decay``,
``scheduler`` and ``min_lr_ratio``. A thread gives only its defaults: a frozen subclass that
re-declares the fields whose default differs (:class:`zoo.planar.hparams.Optim`: Adam at a constant
rate; :class:`zoo.tog.hparams.Optim`: AdamW, weight decay 1e-4, cosine), so the fields, their
order in a checkpoint, their checks and their error keys are the same everywhere.

:func:`configure_optimizers` is what every model's ``configure_optimizers`` returns: the optimiser
over ``module.parameters()`` (one parameter group, in the module's order) with the schedule of
``scheduler``: ``constant``, or ``cosine`` decay over all of the run's optimiser steps, from ``lr``
to ``lr * min_lr_ratio``, stepped every batch. A cosine run's last epochs change the weights little,
which is what lets a fixed-budget study end on a plateau.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from zoo.errors import check
from zoo.hparams import HParams

__all__ = ["OPTIMIZERS", "SCHEDULERS", "Optim", "check_schedule", "configure_optimizers"]

#: ``optim.optimizer`` -> the torch optimiser it builds
OPTIMIZERS: dict[str, type[torch.optim.Optimizer]] = {"adam": torch.optim.Adam, "adamw": torch.optim.AdamW}
SCHEDULERS = ("constant", "cosine")
_FALLBACK_STEPS = 1000      # a module used outside a Trainer (no step count to decay over)


def check_schedule(scheduler: str, min_lr_ratio: float, prefix: str) -> None:
    """ConfigError unless ``scheduler`` is known and ``0 <= min_lr_ratio <= 1``."""
    check(scheduler in SCHEDULERS, f"{prefix}.scheduler", f"must be one of {list(SCHEDULERS)}, got {scheduler!r}")
    check(0 <= min_lr_ratio <= 1, f"{prefix}.min_lr_ratio", f"must be in [0, 1], got {min_lr_ratio}")


@dataclass(frozen=True)
class Optim(HParams):
    """The optimiser (``adam`` | ``adamw``), its learning rate and weight decay (Adam's is an L2
    term in the gradient, AdamW's a decoupled decay), and the schedule: ``constant`` or ``cosine``
    (decay over the run's optimiser steps to ``lr·min_lr_ratio``). A thread's subclass sets its
    defaults (see the module docstring); checkpoints written before ``optimizer`` was an option
    store no value for it and load with their thread's default, the optimiser they trained with."""

    optimizer: str = "adam"
    lr: float = 1e-3
    weight_decay: float = 0.0
    scheduler: str = "constant"
    min_lr_ratio: float = 0.01

    def check(self, prefix: str) -> None:
        check(self.optimizer in OPTIMIZERS, f"{prefix}.optimizer",
              f"must be one of {list(OPTIMIZERS)}, got {self.optimizer!r}")
        check(self.lr > 0, f"{prefix}.lr", f"must be > 0, got {self.lr}")
        check(self.weight_decay >= 0, f"{prefix}.weight_decay", f"must be >= 0, got {self.weight_decay}")
        check_schedule(self.scheduler, self.min_lr_ratio, prefix)


def configure_optimizers(module: torch.nn.Module, hp: Optim, **options: Any):
    """``configure_optimizers``'s return for ``module`` with the group ``hp``: the optimiser of
    ``hp.optimizer`` over ``module.parameters()`` with ``lr`` and ``weight_decay`` (``options``: more
    keyword arguments of the optimiser, e.g. ``fused``), alone for ``constant``, or with its cosine
    schedule to ``hp.lr * hp.min_lr_ratio`` stepped every batch."""
    opt = OPTIMIZERS[hp.optimizer](module.parameters(), lr=hp.lr, weight_decay=hp.weight_decay, **options)
    if hp.scheduler == "constant":
        return opt
    trainer = getattr(module, "_trainer", None)
    steps = max(1, int(trainer.estimated_stepping_batches)) if trainer is not None else _FALLBACK_STEPS
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=hp.lr * hp.min_lr_ratio)
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}
