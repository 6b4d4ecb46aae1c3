"""Runs as a library: what every verb of ``zoo`` (and a study's script, or a user's code) does with a run.

- :mod:`zoo.runs.config` — compose ``configs/<verb>.yaml`` with Hydra overrides (:func:`compose`),
  instantiate a config node whose every ``_target_`` is allow-listed (:func:`instantiate`,
  :func:`check_targets`), type-check a composed config (:func:`check_types`);
- :mod:`zoo.runs.folders` — run folders (:func:`new_run_dir`, :func:`resolve_run`,
  :func:`write_run_config`), their locks (:func:`lock_run`, :func:`claim_run_dir`), undoing a failed
  start (:func:`discard_failed_start`), output paths checked before any work (:func:`check_output_path`);
- :mod:`zoo.runs.resume` — the config a ``zoo fit`` run trains with (:func:`run_config`) and what a
  resume may change (:data:`RESUME_ALLOWED`, :func:`resume_changes`, :func:`record_resume`);
- :mod:`zoo.runs.checkpoints` — checkpoints loaded or checked for a thread (:func:`load_checkpoint`,
  :func:`check_checkpoint`), the one a run tested (:func:`tested_checkpoint`), a checkpoint evaluated
  as trained (:func:`take_from_run`);
- :mod:`zoo.runs.training` — the Lightning ``Trainer`` of a composed ``fit`` config (:func:`build_trainer`).

The command line (:mod:`zoo.cli`) is built on this package; nothing here imports it. Every refusal is a
one-line :class:`~zoo.errors.ConfigError` naming the config key. Hydra and OmegaConf are imported only
inside the functions that use them.
"""
from __future__ import annotations

from zoo.runs.checkpoints import check_checkpoint, load_checkpoint, take_from_run, tested_checkpoint
from zoo.runs.config import (ALLOW_TARGETS_ENV, ALLOWED_TARGETS, CONFIG_DIR, ComposeError, check_target, check_targets,
                             check_types, compose, hydra_message, instantiate, override_keys)
from zoo.runs.folders import (RUN_LOCK, START_FILES, RunLock, check_new_run_dir, check_no_symlinks, check_output_path,
                              claim_run_dir, discard_failed_start, is_inside, lock_run, missing_folder, new_run_dir,
                              resolve_run, run_dir_of, write_run_config)
from zoo.runs.resume import (MISSING, RESUME_ALLOWED, RESUME_LOG, apply_changes, describe, flat, record_resume, relocate,
                             resume_changes, run_config)
from zoo.runs.training import build_trainer, scalar_metrics

__all__ = [
    # config
    "CONFIG_DIR", "ComposeError", "compose", "hydra_message", "override_keys", "ALLOWED_TARGETS", "ALLOW_TARGETS_ENV",
    "check_target", "check_targets", "instantiate", "check_types",
    # folders
    "is_inside", "new_run_dir", "resolve_run", "write_run_config", "RUN_LOCK", "RunLock", "lock_run",
    "check_new_run_dir", "claim_run_dir", "START_FILES", "missing_folder", "discard_failed_start", "check_no_symlinks",
    "run_dir_of", "check_output_path",
    # resume
    "RESUME_ALLOWED", "RESUME_LOG", "MISSING", "run_config", "relocate", "apply_changes", "flat", "resume_changes",
    "describe", "record_resume",
    # checkpoints
    "load_checkpoint", "check_checkpoint", "tested_checkpoint", "take_from_run",
    # training
    "build_trainer", "scalar_metrics",
]
