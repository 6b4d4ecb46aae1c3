"""The trial loop of a sweep: :func:`run_worker` asks the study for trials and runs each with the
verb's :class:`TrialRunner`; :func:`run_workers` starts worker processes."""
from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from zoo.errors import ConfigError
from zoo.sweep.report import locate_runs
from zoo.sweep.spec import Spec, hydra_quote, trial_overrides
from zoo.sweep.storage import (counts, heartbeat, kill_point, load_study, next_point, open_storage, open_study, reap, study_lock,
                               worker_record)

__all__ = ["TrialRunner", "run_trial", "run_worker", "run_workers", "trial_setup", "config_key", "ran_config", "reuse_index", "reuse_trial",
           "STALL_FAILURES"]

STALL_FAILURES = 3          # a worker stops after this many failed trials in a row


@dataclass(frozen=True)
class TrialRunner:
    """How one verb runs a sweep trial in this process; each sweepable verb of ``zoo.cli`` registers one.

    ``compose(overrides) -> (cfg, choices)`` composes the verb's config; ``run(cfg, choices, trial,
    metric) -> (value, metrics)`` runs it and returns the objective and every metric it logged
    (raising ``optuna.TrialPruned`` to prune, ``ConfigError('spec.metric', ...)`` when ``metric``
    is not among them); ``overrides`` are appended to every trial's overrides; ``report_extras(study,
    out_dir, spec)`` adds what is the verb's own to ``zoo sweep report`` once the report is written
    (``zoo classify``'s accuracy-per-value plots); the seed-study sections of a research thread come
    from that thread's report plug-in instead (:mod:`zoo.sweep.plugins`), chosen by what the trials
    recorded, since one verb (``fit``) trains every thread; ``config_file`` is the name of the resolved
    config the verb writes into a trial's run folder (what ``reuse`` compares).
    """

    compose: Callable[[list[str]], tuple]
    run: Callable[..., tuple[float, dict]]
    overrides: tuple[str, ...] = ()
    report_extras: Callable | None = None
    config_file: str = "config.yaml"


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
    that trial is failed and the error raised, since every other trial would fail the same way.
    SIGTERM stops it as Ctrl-C does (the trial is recorded as interrupted and run again on resume)."""
    with _terminate_as_interrupt():
        return _run_worker(spec, storage_url, runner, worker, log)


def _run_worker(spec: Spec, storage_url: str, runner: TrialRunner, worker: int, log) -> dict:
    import optuna
    from optuna.trial import TrialState

    storage = open_storage(storage_url)
    study = open_study(spec, storage)
    target = spec.n_target()
    failures = ran = reused = 0
    quiet = lambda *a, **k: None        # noqa: E731 - the index is logged once, then refreshed quietly
    while failures < STALL_FAILURES:
        with study_lock(spec, storage, storage_url) as exclusive:
            reap(study, exclusive)
            c = counts(study)
            if c["COMPLETE"] + c["PRUNED"] + c["RUNNING"] >= target:
                break
            if spec.sampler["type"] == "repeat" and not c["WAITING"]:
                point = next_point(spec, study.get_trials(deepcopy=False))
                if point is None:           # every point is held (by trials of another worker)
                    break
                study.enqueue_trial(point, skip_if_exists=False)
                kill_point("enqueue")
            trial = study.ask()
            kill_point("ask")
            # the heartbeat first: a trial with a worker record always has one (reap, other machines)
            trial.set_user_attr("heartbeat", time.time())
            trial.set_user_attr("worker", worker_record())
            kill_point("record")
        source = None
        try:
            with heartbeat(trial, storage):
                # rebuilt for each trial: trials of the other studies completed since are found too
                reusable = reuse_index(spec, storage_url, runner, log if ran == 0 and not reused else quiet) if spec.reuse else {}
                source = reusable.get(config_key(runner, trial_setup(spec, trial, runner)[0])) if reusable else None
                if source is not None:
                    value = reuse_trial(spec, trial, runner, *source)
                else:
                    ran += 1
                    value = run_trial(spec, trial, runner)
                kill_point("run")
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
        if source is not None:
            reused += 1
            log(f"trial {trial.number}: the same configuration as trial {source[1].number} of study {source[0]}, "
                f"reused: {spec.metric} = {value:.4f}")
            continue
        failures = 0
        log(f"trial {trial.number}: {spec.metric} = {value:.4f}")
    if failures >= STALL_FAILURES:
        log(f"worker {worker}: stopped after {failures} failed trials in a row")
    return {"ran": ran, **counts(study)}


def config_key(runner: TrialRunner, overrides: list[str], ran: dict | None = None) -> str:
    """The config that ``overrides`` compose to, as canonical JSON with the run directory left out:
    two trials with the same key run the same training (the same code given).

    ``ran`` is the config a trial ran with (its run folder's resolved config): every value it holds
    for a key of today's composed config is keyed instead of today's, so a trial that ran before a
    default changed keys the value it trained with, not the new default (keys added since keep
    today's value; interpolations follow the keys they name; the run's name and folder are left out)."""
    import json

    from omegaconf import OmegaConf

    cfg, _ = runner.compose([o for o in overrides if not o.startswith("run_dir=")])
    tree = OmegaConf.to_container(cfg, resolve=False)
    tree.pop("run_dir", None)
    if ran is not None:
        _as_ran(tree, ran, RUN_NAMING)
    return json.dumps(tree, sort_keys=True, default=str)


RUN_NAMING = ("run_dir", "name")    # top-level keys that name a run and its folder, not what it trains


def _as_ran(tree: dict, ran: dict, skip=()) -> None:
    """Put the values of ``ran`` into ``tree`` (in place) at the keys both hold, except ``skip`` and
    interpolations (``${...}``, resolved in ``ran``)."""
    for k, v in tree.items():
        if k in skip or not isinstance(ran, dict) or k not in ran:
            continue
        if isinstance(v, dict) and isinstance(ran[k], dict):
            _as_ran(v, ran[k])
        elif not (isinstance(v, str) and "${" in v):
            tree[k] = ran[k]


def ran_config(spec: Spec, trial, study: str, name: str = "config.yaml") -> dict | None:
    """The resolved config trial ``trial`` of study ``study`` ran with: the file ``name`` (the trial
    runner's ``config_file``) of its run folder, found where it was recorded or moved with the spec
    (:func:`zoo.sweep.report.locate_runs`); ``None`` when there is none."""
    import yaml

    run = locate_runs([trial], spec, study)[0].user_attrs.get("run_dir")
    path = Path(run) / name if run else None
    if path is None or not path.is_file():
        return None
    ran = yaml.safe_load(path.read_text())
    return ran if isinstance(ran, dict) else None


def _reused_study(name: str, spec: Spec, storage_url: str):
    """Study ``name`` of the spec's ``reuse`` list: in this study's storage, else in its own default
    storage next to the spec (``NAME.journal`` or ``NAME.db``); ``None`` when neither holds it."""
    urls = [storage_url, str((spec.root / f"{name}.journal").resolve()), f"sqlite:///{(spec.root / f'{name}.db').resolve()}"]
    for url in dict.fromkeys(urls):
        try:
            return load_study(name, url)
        except ConfigError:
            continue
    return None


def reuse_index(spec: Spec, storage_url: str, runner: TrialRunner, log=print) -> dict:
    """:func:`config_key` -> ``(study name, trial)`` over the complete trials of the studies that
    the spec's ``reuse`` names (a trial that tested its checkpoint, when the spec tests), each keyed
    by the config it ran with (:func:`ran_config`): a trial whose run folder holds no config file is
    left out (and counted in the log line)."""
    index: dict = {}
    for name in spec.reuse:
        other = _reused_study(name, spec, storage_url)
        if other is None:
            log(f"reuse: no study {name!r} in {storage_url} or next to the spec; nothing is reused from it")
            continue
        from optuna.trial import TrialState

        found, unknown = 0, 0
        for t in other.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if not t.user_attrs.get("overrides") or (spec.test and not t.user_attrs.get("test_items")):
                continue
            ran = ran_config(spec, t, name, runner.config_file)
            if ran is None:             # what it trained cannot be checked against today's defaults
                unknown += 1
                continue
            index.setdefault(config_key(runner, t.user_attrs["overrides"], ran), (name, t))
            found += 1
        log(f"reuse: {found} complete trials of study {name} may stand for trials of this one"
            + (f"; {unknown} left out: no config file in their run folders to tell what they trained" if unknown else ""))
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


STOP_S = 120            # how long ``run_workers`` waits for signalled workers before it kills them


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM raises KeyboardInterrupt in the main thread while the block runs: a stopped worker
    records its trial as interrupted (queued again on resume), as Ctrl-C does."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(f"stopped by {signal.Signals(signum).name}; rerun the command to resume the study")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_workers(argv: list[str], storage_url: str, n: int, timeout: float | None = None) -> list[int]:
    """Run ``n`` worker processes (``python -m zoo sweep ... --worker i``) and wait for them.

    ``argv`` is the parent's command line; its own ``--storage`` (if any) is replaced by the resolved
    ``storage_url`` so that every worker's command line names the storage once. A SIGTERM or SIGHUP
    to this process is passed on to the workers, which record their trials as interrupted; it then
    waits for them (at most ``STOP_S``, then kills them) and raises KeyboardInterrupt: no worker
    outlives the command."""
    base, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--storage":
            skip = True
        elif not a.startswith("--storage="):
            base.append(a)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH", "")])}
    procs, caught = [], []

    def forward(signum, frame):
        caught.append(signum)
        for p in procs:
            if p.poll() is None:
                p.send_signal(signum)

    main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, forward) for s in (signal.SIGTERM, signal.SIGHUP)} if main else {}
    try:
        for i in range(n):
            if caught:
                break
            cmd = [sys.executable, "-m", "zoo", "sweep", *base, "--storage", storage_url, "--worker", str(i)]
            procs.append(subprocess.Popen(cmd, env=env))
            time.sleep(0.2)
        if caught:                      # a signal that came while a worker was being started
            forward(caught[0], None)
        began, stop_by = time.monotonic(), None
        while any(p.poll() is None for p in procs):
            if caught and stop_by is None:
                stop_by = time.monotonic() + STOP_S
            if stop_by is not None and time.monotonic() > stop_by:
                break
            if timeout is not None and time.monotonic() - began > timeout:
                raise subprocess.TimeoutExpired(cmd, timeout)
            time.sleep(0.2)
        codes = [p.wait() if p.poll() is not None else None for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        for s, handler in previous.items():
            signal.signal(s, handler)
    if caught:
        raise KeyboardInterrupt(f"stopped by {signal.Signals(caught[0]).name}: the {len(procs)} workers were stopped; "
                                f"rerun the command to resume the study")
    return codes
