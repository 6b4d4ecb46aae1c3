"""Optuna studies whose trials are runs of a ``zoo`` verb (``zoo sweep SPEC.yaml``; ``zoo sweep report``).

A spec (YAML, see ``sweeps/``)::

    study: gaussian_sigma          # default: the file stem
    base: [model=gaussian_gcnn]    # Hydra overrides of every trial
    space:                         # config key -> distribution
      model.targets.sigma_q: {type: float, low: 0.04, high: 0.2, log: true}
      model.angle_bins: {type: categorical, choices: [6, 12, 18]}
    metric: val/acc
    direction: maximize            # | minimize
    sampler: {type: tpe, seed: 0}  # | {type: grid} | {type: repeat, configs: [{k: v}, ...], seeds: [0, 1, 2]}
                                   #   (tpe/random: seeded per trial from seed and the trial number)
    pruner: {type: median, n_warmup_steps: 1}   # | {type: threshold, lower, upper} | {type: none}
    trials: 20                     # target number of COMPLETE + PRUNED trials
    sizes: {smoke: [...], full: [...]}          # picked with size=smoke|full (default smoke)
    verb: fit                      # | classify: trials are `zoo classify` evaluations (zoo/cli/classify.py),
                                   #   the metric one of its metrics (instance_accuracy, class_accuracy)

Storage: ``sqlite:///<spec dir>/<study>.db`` by default; ``--workers N`` (N > 1) starts N worker
processes on a ``JournalFileBackend(<spec dir>/<study>.journal)``; ``--storage URL`` takes any
SQLAlchemy URL (``postgresql://...``), with heartbeats so that the trials of killed workers are
failed and retried. Rerunning a command resumes the study: only the missing trials are run.

The package: :mod:`~zoo.sweep.spec` (parsing and validation), :mod:`~zoo.sweep.storage` (Optuna
storages, samplers, pruners, locks; the only user of Optuna private APIs),
:mod:`~zoo.sweep.worker` (the trial loop), :mod:`~zoo.sweep.report` and :mod:`~zoo.sweep.seeds`
(the generic tables and statistics). It knows no verb: the command line (:mod:`zoo.cli.sweep`)
passes the :class:`TrialRunner` that the spec's verb registers (``Verb.trial`` in
``zoo/cli/<verb>.py``). It knows no thread either: a seed study's test sections come from the report
plug-in of the trials' thread, which :data:`zoo.registry.REPORTS` names and :mod:`~zoo.sweep.plugins`
imports by name.
"""

from zoo.sweep.report import grid_table, plot_points, write_report
from zoo.sweep.spec import FIELDS, PARAM_TYPES, PRUNERS, SAMPLERS, Spec, find_spec, load_spec, override_value, trial_overrides
from zoo.sweep.storage import HEARTBEAT_S, default_storage, load_study, open_storage, open_study
from zoo.sweep.worker import STALL_FAILURES, TrialRunner, run_trial, run_worker, run_workers

__all__ = ["Spec", "load_spec", "find_spec", "trial_overrides", "override_value", "default_storage", "open_storage",
           "open_study", "load_study", "TrialRunner", "run_trial", "run_worker", "run_workers", "write_report",
           "plot_points", "grid_table", "FIELDS", "PARAM_TYPES", "SAMPLERS", "PRUNERS", "HEARTBEAT_S", "STALL_FAILURES"]
