"""The trial loop of a sweep: :func:`run_worker` asks the study for trials and runs each with the
verb's :class:`TrialRunner`; :func:`run_workers` starts worker processes."""
from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from zoo.errors import ConfigError
from zoo.sweep.spec import Spec, hydra_quote, trial_overrides
from zoo.sweep.storage import counts, heartbeat, open_storage, open_study, reap, study_lock

__all__ = ["TrialRunner", "run_trial", "run_worker", "run_workers", "trial_setup", "config_key", "reuse_index", "reuse_trial",
           "STALL_FAILURES"]

STALL_FAILURES = 3          # a worker stops after this many failed trials in a row


@dataclass(frozen=True)
class TrialRunner:
    """How one verb runs a sweep trial in this process; each sweepable verb of ``zoo.cli`` registers one.

    ``compose(overrides) -> (cfg, choices)`` composes the verb's config; ``run(cfg, choices, trial,
    metric) -> (value, metrics)`` runs it and returns the objective and every metric it logged
    (raising ``optuna.TrialPruned`` to prune, ``ConfigError('spec.metric', ...)`` when ``metric``
    is not among them); ``overrides`` are appended to every trial's overrides; ``report_extras(study,
    out_dir, spec)`` adds the verb's sections to ``zoo sweep report``.
    """

    compose: Callable[[list[str]], tuple]
    run: Callable[..., tuple[float, dict]]
    overrides: tuple[str, ...] = ()
    report_extras: Callable | None = None


def trial_setup(spec: Spec, trial, runner: TrialRunner) -> tuple[list[str], dict, Path]:
    """A trial's whole override list (the spec's, the trial's parameters, its run directory, the
    runner's), its parameters and its run directory."""
    overrides, params = trial_overrides(spec, trial)
    run_dir = (spec.root / "runs" / spec.study / f"trial-{trial.number:04d}").resolve()
    plain = re.fullmatch(r"[\w/.\-:~+@%]*", str(run_dir), re.ASCII)    # else quoted for Hydra (spaces, accents, ...)
    all_overrides = spec.overrides() + overrides + [f"run_dir={run_dir if plain else hydra_quote(str(run_dir))}", *runner.overrides]
    return all_overrides, params, run_dir


def run_trial(spec: Spec, trial, runner: TrialRunner) -> float:
    """One trial in this process: the spec's overrides plus the trial's parameters, run by ``runner``."""
    all_overrides, params, run_dir = trial_setup(spec, trial, runner)
    trial.set_user_attr("run_dir", str(run_dir))
    trial.set_user_attr("overrides", all_overrides)
    trial.set_user_attr("config", {k: v for k, v in params.items()})
    cfg, choices = runner.compose(all_overrides)
    with warnings.catch_warnings():
        # Optuna's Lightning pruning callback warns at each validation when the metric is missing;
        # the runner raises ConfigError('spec.metric') for it after the run, which stops the study
        warnings.filterwarnings("ignore", message=r".*is not in the evaluation logs for pruning.*")
        value, metrics = runner.run(cfg, choices, trial, spec.metric)
    value = float(value)
    trial.set_user_attr("metric", value)
    trial.set_user_attr("val", metrics)
    return value


def run_worker(spec: Spec, storage_url: str, runner: TrialRunner, worker: int = 0, log=print) -> dict:
    """Ask for and run trials (each by ``runner``) until the study holds ``spec.n_target()``
    COMPLETE + PRUNED (+ RUNNING) trials. A trial whose composed configuration equals that of a
    complete trial of a study the spec's ``reuse`` names is not run: that trial is recorded in its
    place (:func:`reuse_trial`). A failed trial is recorded and the study goes on, except
    when the runner says that ``spec.metric`` was not logged (``ConfigError('spec.metric', ...)``):
    that trial is failed and the error raised, since every other trial would fail the same way."""
    import optuna
    from optuna.trial import TrialState

    storage = open_storage(storage_url)
    study = open_study(spec, storage)
    target = spec.n_target()
    failures = ran = reused = 0
    quiet = lambda *a, **k: None        # noqa: E731 - the index is logged once, then refreshed quietly
    while failures < STALL_FAILURES:
        with study_lock(spec, storage, storage_url):
            reap(study)
            c = counts(study)
            if c["COMPLETE"] + c["PRUNED"] + c["RUNNING"] >= target:
                break
            trial = study.ask()
            trial.set_user_attr("worker", {"host": socket.gethostname(), "pid": os.getpid()})
        # rebuilt for each trial: trials of the other studies completed since are found too
        reusable = reuse_index(spec, storage_url, runner, log if ran == 0 and not reused else quiet) if spec.reuse else {}
        if reusable:
            source = reusable.get(config_key(runner, trial_setup(spec, trial, runner)[0]))
            if source is not None:
                value = reuse_trial(spec, trial, runner, *source)
                study.tell(trial, value)
                reused += 1
                log(f"trial {trial.number}: the same configuration as trial {source[1].number} of study {source[0]}, "
                    f"reused: {spec.metric} = {value:.4f}")
                continue
        ran += 1
        with heartbeat(trial, storage):
            try:
                value = run_trial(spec, trial, runner)
            except optuna.TrialPruned as exc:
                study.tell(trial, state=TrialState.PRUNED)
                log(f"trial {trial.number}: pruned ({exc})")
                failures = 0
                continue
            except KeyboardInterrupt:
                trial.set_user_attr("error", "interrupted")
                study.tell(trial, state=TrialState.FAIL)
                raise
            except Exception as exc:  # a failed run is recorded, the study goes on
                msg = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
                trial.set_user_attr("error", msg)
                study.tell(trial, state=TrialState.FAIL)
                if isinstance(exc, ConfigError) and exc.key == "spec.metric":
                    raise                       # no trial can give this metric: the study stops here
                log(f"trial {trial.number}: failed: {msg}")
                failures += 1
                continue
        study.tell(trial, value)
        failures = 0
        log(f"trial {trial.number}: {spec.metric} = {value:.4f}")
    if failures >= STALL_FAILURES:
        log(f"worker {worker}: stopped after {failures} failed trials in a row")
    return {"ran": ran, **counts(study)}


def config_key(runner: TrialRunner, overrides: list[str]) -> str:
    """The config that ``overrides`` compose to, as canonical JSON with the run directory left out:
    two trials with the same key run the same training (the same code given)."""
    import json

    from omegaconf import OmegaConf

    cfg, _ = runner.compose([o for o in overrides if not o.startswith("run_dir=")])
    tree = OmegaConf.to_container(cfg, resolve=False)
    tree.pop("run_dir", None)
    return json.dumps(tree, sort_keys=True, default=str)


def _reused_study(name: str, spec: Spec, storage_url: str):
    """Study ``name`` of the spec's ``reuse`` list: in this study's storage, else in its own default
    storage next to the spec (``NAME.journal`` or ``NAME.db``); ``None`` when neither holds it."""
    from zoo.sweep.storage import load_study

    urls = [storage_url, str((spec.root / f"{name}.journal").resolve()), f"sqlite:///{(spec.root / f'{name}.db').resolve()}"]
    for url in dict.fromkeys(urls):
        try:
            return load_study(name, url)
        except ConfigError:
            continue
    return None


def reuse_index(spec: Spec, storage_url: str, runner: TrialRunner, log=print) -> dict:
    """:func:`config_key` -> ``(study name, trial)`` over the complete trials of the studies that
    the spec's ``reuse`` names (a trial that tested its checkpoint, when the spec tests)."""
    index: dict = {}
    for name in spec.reuse:
        other = _reused_study(name, spec, storage_url)
        if other is None:
            log(f"reuse: no study {name!r} in {storage_url} or next to the spec; nothing is reused from it")
            continue
        from optuna.trial import TrialState

        found = 0
        for t in other.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if not t.user_attrs.get("overrides") or (spec.test and not t.user_attrs.get("test_items")):
                continue
            index.setdefault(config_key(runner, t.user_attrs["overrides"]), (name, t))
            found += 1
        log(f"reuse: {found} complete trials of study {name} may stand for trials of this one")
    return index


def reuse_trial(spec: Spec, trial, runner: TrialRunner, name: str, source) -> float:
    """Record ``source`` (a complete trial of study ``name`` with this trial's configuration) as
    this trial: its value, figures and run directory, and ``reused_from``; returns its value."""
    overrides, params, _ = trial_setup(spec, trial, runner)
    for key, val in source.user_attrs.items():
        if key not in ("worker", "config", "overrides", "reused_from"):
            trial.set_user_attr(key, val)
    trial.set_user_attr("config", dict(params))
    trial.set_user_attr("overrides", [o for o in overrides if not o.startswith("run_dir=")] + [f"run_dir={source.user_attrs['run_dir']}"])
    trial.set_user_attr("reused_from", {"study": name, "trial": source.number})
    return float(source.value)


def run_workers(argv: list[str], storage_url: str, n: int, timeout: float | None = None) -> list[int]:
    """Run ``n`` worker processes (``python -m zoo sweep ... --worker i``) and wait for them.

    ``argv`` is the parent's command line; its own ``--storage`` (if any) is replaced by the resolved
    ``storage_url`` so that every worker's command line names the storage once."""
    base, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--storage":
            skip = True
        elif not a.startswith("--storage="):
            base.append(a)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")])}
    procs = []
    for i in range(n):
        cmd = [sys.executable, "-m", "zoo", "sweep", *base, "--storage", storage_url, "--worker", str(i)]
        procs.append(subprocess.Popen(cmd, env=env))
        time.sleep(0.2)
    codes = []
    try:
        for p in procs:
            codes.append(p.wait(timeout=timeout))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return codes


