"""Lightning callbacks shared by every GraspZoo run."""
from __future__ import annotations

import csv
import json
import math
import random
from pathlib import Path

import lightning as L
import numpy as np
import torch
from lightning.pytorch.trainer.states import TrainerFn

from zoo.errors import ConfigError, check

__all__ = ["RNGState", "EMA", "PreciseBN", "Plateau", "plateau_check", "cosine_lr_ratio", "TestItems", "TOGTestItems", "test_items_callback"]


class RNGState(L.Callback):
    """Save the random number generators in every checkpoint and restore them on resume.

    Lightning checkpoints hold the weights, optimiser and loop counters but not the global RNG
    states, so a run resumed from ``last.ckpt`` would shuffle and augment the rest of its epochs
    differently from an uninterrupted run. With this callback (in every ``callbacks`` config) a run
    killed mid-epoch and resumed with ``ckpt_path=.../last.ckpt`` finishes with the same metrics
    as the uninterrupted run of the same seed (CPU, ``trainer.deterministic=true``): the states
    are taken when the checkpoint is written, at the end of an epoch, and the resumed run starts
    the next epoch from them. The states are plain lists and tensors, so checkpoints still load
    with torch's default ``weights_only``.
    """

    def state_dict(self) -> dict:
        name, keys, pos, has_gauss, cached = np.random.get_state()
        version, internal, gauss = random.getstate()
        state = {
            "torch": torch.get_rng_state(),
            "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
            "python": [list(internal), version, gauss],
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: dict) -> None:
        if not state:
            return
        torch.set_rng_state(state["torch"])
        name, keys, pos, has_gauss, cached = state["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
        internal, version, gauss = state["python"]
        random.setstate((version, tuple(internal), gauss))
        if "cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda"])


class EMA(L.pytorch.callbacks.EMAWeightAveraging):
    """Lightning's exponential moving average of the weights (``decay`` per optimiser step), with
    which every validation runs and every checkpoint's ``state_dict`` is written (the weights being
    trained are kept beside them, to resume). It is meant to smooth what the last few Adam steps do
    to the validation accuracy: on the 2-core study protocol the plain weights moved the top-1
    accuracy of 500 validation scenes by 5 points between the last two epochs at a learning rate of
    2e-5. The decay must suit the run's length: at 0.998 (about 500 steps) a 1,500-step run ended
    10 points under its plain weights, still rising (studies/gaussian_ablation/README.md).

    Unlike Lightning's own callback, testing, validating or predicting from a checkpoint uses the
    averaged weights it holds (Lightning reloads the weights being trained whenever the callback has
    been set up, which after ``fit`` would test those instead).
    """

    def on_load_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        if trainer.state.fn == TrainerFn.FITTING:
            super().on_load_checkpoint(trainer, pl_module, checkpoint)


class PreciseBN(L.Callback):
    """Before every validation, each batch-norm layer's running statistics are recomputed as the
    plain average over the first ``batches`` training batches (forward passes with only the
    batch-norm layers in training mode, no gradient; weights, dropout and the random streams
    untouched), so the model that is validated, checkpointed and tested is a function of its
    weights, not of the last few training batches: with PyTorch's running average (momentum 0.1)
    the statistics follow the last ~10 batches, and on the 2-core study protocol
    (configs/experiment/study_cpu.yaml) re-estimating them alone moved the validation accuracy of
    one checkpoint by 4 points. Training itself is unchanged (training uses batch statistics).

    ``batches``: training batches averaged (0: off). A module with batch-norm layers must have
    ``statistics_step(batch)`` (a forward pass of one batch on its device; the planar and TOG
    modules have it).
    """

    def __init__(self, batches: int = 100):
        if not isinstance(batches, int) or isinstance(batches, bool) or batches < 0:
            raise ConfigError("callbacks.precise_bn.batches", f"must be an integer >= 0, got {batches!r}")
        self.batches = batches

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        if trainer.sanity_checking or self.batches == 0:
            return
        layers = [m for m in pl_module.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)
                  and m.track_running_stats]
        if not layers:
            return
        step = getattr(pl_module, "statistics_step", None)
        if step is None:
            raise ConfigError("callbacks.precise_bn", f"{type(pl_module).__name__} has no statistics_step(batch); "
                                                      "remove callbacks.precise_bn for it")
        loader = trainer.train_dataloader
        momenta = [m.momentum for m in layers]
        rng = torch.get_rng_state()                   # the training sampler draws its epoch seed from it
        try:
            for m in layers:
                m.reset_running_stats()
                m.momentum = None                     # cumulative average over the batches below
                m.train()
            with torch.no_grad():
                for i, batch in enumerate(loader):
                    if i >= self.batches:
                        break
                    step(pl_module.transfer_batch_to_device(batch, pl_module.device, 0))
        finally:
            torch.set_rng_state(rng)
            for m, momentum in zip(layers, momenta):
                m.momentum = momentum
                m.eval()


def plateau_check(values, *, min_delta: float, patience: int, trend_window: int,
                  lr_ratio: float | None = None, lr_fraction: float | None = None) -> tuple[bool, str]:
    """Whether the validation ``values`` (oldest first) meet the plateau rule, and why not.

    Exact arithmetic: values and ``min_delta`` are taken in millionths (integers), so a span of
    exactly ``min_delta`` (0.474 - 0.464 with ``min_delta`` 0.01) is not a plateau, whatever the
    floats say. The rule holds when all three of these do:

    - **span**: the last ``patience`` values span less than ``min_delta``;
    - **trend**: the least-squares line through the last ``trend_window`` values (the rule needs
      that many) rises by less than ``min_delta`` across that window (a falling trend passes: a
      run past its best keeps its best checkpoint), so a curve still climbing slowly, each step
      under ``min_delta``, is not taken for a plateau;
    - **learning rate**: ``lr_ratio`` (the schedule's current learning rate over its start) is at
      most ``lr_fraction``; either None (no schedule, or the condition off) skips it.

    Returns ``(True, "")`` or ``(False, reason)`` with the first condition that failed.
    """
    need = max(patience, trend_window)
    if len(values) < need:
        return False, f"{len(values)} of {need} validations"
    micro = [int(round(float(v) * 1_000_000)) for v in values]
    delta = int(round(float(min_delta) * 1_000_000))
    last = micro[-patience:]
    if max(last) - min(last) >= delta:
        return False, f"span {(max(last) - min(last)) / 1e6:.6f} >= {min_delta}"
    ys = micro[-trend_window:]
    n = len(ys)
    if n >= 3:                                                                 # 2 points: the span said it
        xs = range(n)
        sxy = n * sum(x * y for x, y in zip(xs, ys)) - sum(xs) * sum(ys)      # n * S_xy, an integer
        sxx = n * sum(x * x for x in xs) - sum(xs) ** 2                        # n * S_xx > 0
        if (n - 1) * sxy >= delta * sxx:                                      # rise = (n-1) S_xy / S_xx >= delta
            return False, f"rising: trend {(n - 1) * sxy / sxx / 1e6:+.6f} over the last {n} validations"
    if lr_ratio is not None and lr_fraction is not None and lr_ratio > lr_fraction:
        return False, f"learning rate at {lr_ratio:.3f} of its start > {lr_fraction}"
    return True, ""


def cosine_lr_ratio(epoch: int, max_epochs: int, min_lr_ratio: float = 0.0) -> float:
    """The learning rate after epoch index ``epoch`` over its start, for :mod:`zoo.optim`'s cosine
    schedule over ``max_epochs`` epochs (stepped every batch, so the ratio depends only on the share
    of the run done): ``m + (1 - m) (1 + cos(pi (epoch + 1) / max_epochs)) / 2``."""
    t = min(1.0, (epoch + 1) / max(1, max_epochs))
    return min_lr_ratio + (1 - min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))


class Plateau(L.Callback):
    """Stop training once the monitored validation metric has reached a plateau.

    After each validation (the sanity check excluded) the value of ``monitor`` and the learning
    rate's share of its start are appended to a history. Once at least ``min_epochs`` epochs are
    complete, training stops when :func:`plateau_check` holds: the last ``patience`` values span
    less than ``min_delta`` (exact, in millionths: a span of exactly ``min_delta`` is not a
    plateau), the least-squares trend of the last ``trend_window`` values rises by less than
    ``min_delta`` (a curve still climbing a little each epoch is not a plateau), and the schedule's
    learning rate is at most ``lr_fraction`` of its start (no stop early in a cosine schedule,
    whose learning rate is still large; a run with no schedule skips this condition; ``null``
    turns it off). With the study defaults (``configs/callbacks/study.yaml``: 1 point, 3
    validations, a trend over 5, a quarter of the start) a 40-epoch cosine run cannot stop before
    epoch 27 and a 24-epoch one before epoch 16. The history is kept in checkpoints, so a resumed
    run applies the rule to the whole run. A run that has not started to learn (e.g. flat at 0)
    meets the rule too: set ``min_epochs`` past the epoch where every compared configuration has
    started to learn (the report's learning curves show it). Values are recorded to 6 decimals.

    At the end of fit ``dirpath/convergence.json`` (when ``dirpath`` is given) records
    ``converged`` (true: the rule stopped the run or held at its last validation; false: it ran to
    the end of its schedule without reaching a plateau), the epoch it stopped after, the rule, why
    the rule did not hold at the last validation (``last_reason``) and the history; :meth:`summary`
    returns the same dict.
    """

    FILE = "convergence.json"

    def __init__(self, monitor: str = "val/acc", min_delta: float = 0.01, patience: int = 3, min_epochs: int = 1,
                 dirpath: str | None = None, trend_window: int = 5, lr_fraction: float | None = 0.25):
        check(isinstance(monitor, str) and bool(monitor), "callbacks.plateau.monitor",
              f"expected a logged metric name such as val/acc, got {monitor!r}")
        check(float(min_delta) > 0, "callbacks.plateau.min_delta", f"must be > 0, got {min_delta}")
        check(int(patience) >= 2, "callbacks.plateau.patience", f"must be >= 2 validations, got {patience}")
        check(int(min_epochs) >= 0, "callbacks.plateau.min_epochs", f"must be >= 0, got {min_epochs}")
        check(int(trend_window) >= int(patience), "callbacks.plateau.trend_window",
              f"must be >= patience ({patience}), got {trend_window}")
        check(lr_fraction is None or 0 < float(lr_fraction) <= 1, "callbacks.plateau.lr_fraction",
              f"must be in (0, 1] or null, got {lr_fraction}")
        self.monitor, self.min_delta = monitor, float(min_delta)
        self.patience, self.min_epochs = int(patience), int(min_epochs)
        self.trend_window = int(trend_window)
        self.lr_fraction = None if lr_fraction is None else float(lr_fraction)
        self.dirpath = dirpath
        self.history: list[list] = []       # [epoch, value, lr ratio or None] per validation
        self.converged = False
        self.stopped_epoch: int | None = None
        self.last_reason = ""

    def plateaued(self, values: list[float], lr_ratio: float | None = None) -> bool:
        """Whether ``values`` (and the learning-rate share ``lr_ratio``) meet :func:`plateau_check`."""
        return self.check(values, lr_ratio)[0]

    def check(self, values: list[float], lr_ratio: float | None = None) -> tuple[bool, str]:
        return plateau_check(values, min_delta=self.min_delta, patience=self.patience,
                             trend_window=self.trend_window, lr_ratio=lr_ratio, lr_fraction=self.lr_fraction)

    @staticmethod
    def lr_ratio(trainer) -> float | None:
        """The first optimiser's learning rate over its start, or None when the run has no schedule."""
        if not getattr(trainer, "lr_scheduler_configs", None):
            return None
        group = trainer.optimizers[0].param_groups[0]
        start = group.get("initial_lr") or 0.0
        return float(group["lr"]) / float(start) if start > 0 else None

    def on_validation_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking:
            return
        value = trainer.callback_metrics.get(self.monitor)
        if value is None:
            raise ConfigError("callbacks.plateau.monitor", f"{self.monitor!r} was not logged; logged: "
                                                           f"{', '.join(sorted(trainer.callback_metrics))}")
        epoch = int(trainer.current_epoch)
        ratio = self.lr_ratio(trainer)
        self.history.append([epoch, round(float(value), 6), None if ratio is None else round(ratio, 6)])
        ok, self.last_reason = self.check([h[1] for h in self.history], ratio)
        if epoch + 1 < self.min_epochs:
            self.last_reason = f"epoch {epoch + 1} of min_epochs {self.min_epochs}"
        elif ok:
            self.converged = True
            self.stopped_epoch = epoch
            trainer.should_stop = True

    def summary(self) -> dict:
        return {"converged": self.converged, "stopped_epoch": self.stopped_epoch,
                "epochs_validated": len({h[0] for h in self.history}),
                "rule": {"monitor": self.monitor, "min_delta": self.min_delta, "patience": self.patience,
                         "min_epochs": self.min_epochs, "trend_window": self.trend_window,
                         "lr_fraction": self.lr_fraction},
                "last_reason": self.last_reason,
                "history": [{"epoch": h[0], self.monitor: h[1], "lr_ratio": h[2] if len(h) > 2 else None}
                            for h in self.history]}

    def on_fit_end(self, trainer, pl_module) -> None:
        if self.dirpath and trainer.is_global_zero:
            out = Path(self.dirpath)
            out.mkdir(parents=True, exist_ok=True)
            (out / self.FILE).write_text(json.dumps(self.summary(), indent=1) + "\n")

    def state_dict(self) -> dict:
        return {"history": [list(h) for h in self.history], "converged": self.converged,
                "stopped_epoch": self.stopped_epoch}

    def load_state_dict(self, state: dict) -> None:
        if state:
            self.history = [[int(h[0]), float(h[1]), (None if len(h) < 3 or h[2] is None else float(h[2]))]
                            for h in state.get("history", [])]
            self.converged = bool(state.get("converged", False))
            self.stopped_epoch = state.get("stopped_epoch")


class TestItems(L.Callback):
    """Per-image test results: ``path`` gets one CSV row per test image.

    Columns: ``item`` (position in the test split), ``id`` (the image's id, from the batch's
    ``meta``), one 0/1 column per metric of the module's ``test_metrics`` collection (keys as
    :func:`zoo.metrics.rectangle_accuracy_collection` names them: ``acc_iou25`` ... at 30°,
    ``acc_iou25_ang15`` ...), computed by each metric's own
    :meth:`~zoo.metrics.rectangle.RectangleAccuracy.hits`, and the top-1 grasp ``cx, cy, angle,
    width, jaw, quality`` (network-input pixels, radians; empty when no grasp was above the
    threshold). The module's ``test_step`` must return ``{"grasps": (B, N, 6)}`` ranked best first.
    One process only: each DDP rank would see a shard of the split.
    """

    GRASP = ("cx", "cy", "angle", "width", "jaw", "quality")

    def __init__(self, path: str):
        self.path = path
        self.rows: list[dict] = []
        self.keys: list[str] = []

    def on_test_start(self, trainer, pl_module) -> None:
        if trainer.world_size > 1:
            raise ConfigError("test_best", f"per-image test results need one process, the trainer has {trainer.world_size}")
        metrics = getattr(pl_module, "test_metrics", None)
        keys = list(metrics.keys(keep_base=True)) if metrics is not None and hasattr(metrics, "keys") else []
        if not keys or not all(hasattr(metrics[k], "hits") for k in keys):
            raise ConfigError("test_best", f"per-image test results need rectangle-accuracy test metrics (the planar "
                                           f"models'); {type(pl_module).__name__} has none")
        self.rows = []
        self.keys = keys

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        top = outputs["grasps"][:, 0]
        gts = batch["grasps"]
        hits = {k: pl_module.test_metrics[k].hits(top[:, :5], gts).cpu().numpy() for k in self.keys}
        ids = (batch.get("meta") or {}).get("id") or [""] * top.shape[0]
        rows = top.detach().cpu().double().numpy()
        for i in range(top.shape[0]):
            row = {"item": len(self.rows), "id": ids[i]}
            row.update({k: int(bool(h[i])) for k, h in hits.items()})
            row.update({g: ("" if not np.isfinite(rows[i, j]) else f"{rows[i, j]:.6g}") for j, g in enumerate(self.GRASP)})
            self.rows.append(row)

    def on_test_end(self, trainer, pl_module) -> None:
        out = Path(self.path)
        out.parent.mkdir(parents=True, exist_ok=True)
        fields = list(self.rows[0]) if self.rows else ["item", "id"]
        with open(out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(self.rows)


class TOGTestItems(L.Callback):
    """Per-grasp test results of a task-oriented grasping model: ``path`` gets one CSV row per
    labelled grasp of every test sample.

    Columns: ``item`` (the sample's position in the test split), ``id`` (``instance/view/task``),
    ``instance_id``, ``class_name``, ``task_name``, ``view`` (−1: complete cloud), ``grasp`` (index
    in the sample), ``score`` (the model's probability), ``label`` (0/1; grasps labelled −1 are left
    out) and ``stage2`` (TaskGrasp's Stage-2 flag of the pair: 1/0, empty when not known). Enough to
    recompute the instance / class / task mAP (:mod:`zoo.metrics.grouped_map`) on any subset of
    the test samples, e.g. the paired bootstrap over instances of :mod:`zoo.sweep.seeds`. The
    module's ``test_step`` must return ``{"scores": (B, G)}``. One process only.
    """

    FIELDS = ("item", "id", "instance_id", "class_name", "task_name", "view", "grasp", "score", "label", "stage2")

    def __init__(self, path: str):
        self.path = path
        self.rows: list[dict] = []
        self.samples = 0

    def on_test_start(self, trainer, pl_module) -> None:
        if trainer.world_size > 1:
            raise ConfigError("test_best", f"per-grasp test results need one process, the trainer has {trainer.world_size}")
        self.rows, self.samples = [], 0

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        scores = outputs["scores"].detach().cpu().double().numpy()
        labels = batch["labels"].detach().cpu().numpy()
        metas = batch.get("meta") or [{}] * len(scores)
        for b in range(scores.shape[0]):
            m = metas[b]
            inst, task, view = str(m.get("instance_id", "")), str(m.get("task_name", "")), int(m.get("view", -1))
            stage2 = m.get("stage2")
            for j in np.flatnonzero(labels[b] >= 0):
                self.rows.append({"item": self.samples, "id": f"{inst}/{view}/{task}", "instance_id": inst,
                                  "class_name": str(m.get("class_name", "")), "task_name": task, "view": view,
                                  "grasp": int(j), "score": f"{scores[b, j]:.6g}", "label": int(labels[b, j]),
                                  "stage2": "" if stage2 is None else int(bool(stage2))})
            self.samples += 1

    def on_test_end(self, trainer, pl_module) -> None:
        out = Path(self.path)
        out.parent.mkdir(parents=True, exist_ok=True)
        with open(out, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.FIELDS))
            w.writeheader()
            w.writerows(self.rows)


def test_items_callback(module, path: str) -> L.Callback:
    """The per-item test-results callback for ``module``: :class:`TOGTestItems` for the task-oriented
    grasping models (``thread == "tog"``), else :class:`TestItems` (rectangle metrics)."""
    return TOGTestItems(path) if getattr(module, "thread", "") == "tog" else TestItems(path)
