"""Loggers of GraspZoo runs: Lightning's CSV logger, made to continue a resumed run's log."""
from __future__ import annotations

import csv
import os
from pathlib import Path

from lightning.fabric.loggers.logger import rank_zero_experiment
from lightning.pytorch.loggers import CSVLogger as _LightningCSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter

__all__ = ["CSVLogger", "resume_point"]


def resume_point(ckpt_path: str | Path) -> tuple[int, int]:
    """``(epoch, global_step)`` stored in a Lightning checkpoint (read without loading the weights)."""
    import torch

    state = torch.load(str(ckpt_path), map_location="cpu", weights_only=True)
    return int(state.get("epoch", 0)), int(state.get("global_step", 0))


def _keep(row: dict, epoch: int, step: int) -> bool:
    """Whether a row logged before an interruption is part of the history up to the checkpoint."""
    try:
        e = int(float(row["epoch"])) if row.get("epoch") not in (None, "") else None
        s = int(float(row["step"])) if row.get("step") not in (None, "") else None
    except ValueError:
        return True
    if e is None:
        return s is None or s <= step
    return e < epoch or (e == epoch and (s is None or s <= step))


class _ContinuingWriter(ExperimentWriter):
    """Lightning's CSV writer, except that it continues an existing ``metrics.csv`` of a resumed run."""

    def __init__(self, log_dir: str, resume: tuple[int, int] | None):
        self._resume = resume
        super().__init__(log_dir=log_dir)

    def _check_log_dir_exists(self) -> None:
        if self._resume is None or not os.path.isfile(self.metrics_file_path):
            super()._check_log_dir_exists()       # a new run: Lightning's behaviour (a fresh file)
            return
        epoch, step = self._resume
        with open(self.metrics_file_path, newline="") as f:
            reader = csv.DictReader(f)
            keys = list(reader.fieldnames or [])
            rows = [r for r in reader if _keep(r, epoch, step)]
        tmp = self.metrics_file_path + ".tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=keys)
            writer.writeheader()
            writer.writerows(rows)
        os.replace(tmp, self.metrics_file_path)
        self.metrics_keys = sorted(keys)


class CSVLogger(_LightningCSVLogger):
    """Lightning's ``CSVLogger`` (``logs/metrics.csv``) that keeps a resumed run's history.

    Lightning's logger deletes an existing ``metrics.csv`` when it starts, so resuming a run
    would lose every row before the checkpoint. Given ``resume_ckpt`` (``zoo fit`` passes the
    checkpoint it resumes from), the rows up to that checkpoint's epoch and step are kept and the
    resumed run appends after them; rows that the interrupted process wrote after the checkpoint
    are dropped, because the resumed run logs those steps again. The finished file therefore holds
    each step once, as an uninterrupted run's would.
    """

    def __init__(self, save_dir, name: str = "logs", version: str | int | None = "", resume_ckpt: str | None = None,
                 **kwargs):
        super().__init__(save_dir, name=name, version=version, **kwargs)
        self._resume = resume_point(resume_ckpt) if resume_ckpt else None

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        if self._experiment is not None:
            return self._experiment
        self._fs.makedirs(self.root_dir, exist_ok=True)
        self._experiment = _ContinuingWriter(self.log_dir, self._resume)
        return self._experiment
