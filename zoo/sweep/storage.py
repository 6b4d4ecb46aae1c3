"""Optuna storages, samplers, pruners and locks of a sweep.

Every use of an Optuna private API is in this file: the trial heartbeat (:func:`heartbeat`) and
the failing of trials whose local worker died (:func:`reap`).
"""
from __future__ import annotations

import contextlib
import os
import socket
from pathlib import Path

from zoo.errors import ConfigError
from zoo.sweep.spec import Spec

__all__ = ["HEARTBEAT_S", "trial_seed", "make_sampler", "make_pruner", "default_storage", "open_storage", "open_study", "load_study",
           "file_lock", "pg_lock", "study_lock", "counts", "reap", "boot_time", "heartbeat"]

HEARTBEAT_S = 60


def trial_seed(seed: int, number: int) -> int:
    """The sampler seed of trial ``number`` of a study seeded ``seed`` (decorrelated by numpy's SeedSequence)."""
    import numpy as np

    return int(np.random.SeedSequence([int(seed) % 2**63, int(number)]).generate_state(1)[0])


def _per_trial_sampler_class():
    import optuna

    class PerTrialSampler(optuna.samplers.BaseSampler):
        """A sampler made afresh for each trial, seeded from (study seed, trial number).

        A sampler seeded once per process draws the same points in every process that starts
        with that seed: two workers of one study, or a study resumed later. Trial numbers are
        unique within a study, so seeding by them gives each trial its own draws, and a study
        (with its history) is reproduced trial by trial from its seed.
        """

        def __init__(self, make, seed: int):
            self._make, self._seed = make, int(seed)
            self._number, self._sampler = None, None

        def _for(self, trial):
            if trial.number != self._number:
                self._number, self._sampler = trial.number, self._make(trial_seed(self._seed, trial.number))
            return self._sampler

        def infer_relative_search_space(self, study, trial):
            return self._for(trial).infer_relative_search_space(study, trial)

        def sample_relative(self, study, trial, search_space):
            return self._for(trial).sample_relative(study, trial, search_space)

        def sample_independent(self, study, trial, param_name, param_distribution):
            return self._for(trial).sample_independent(study, trial, param_name, param_distribution)

        def before_trial(self, study, trial) -> None:
            self._for(trial).before_trial(study, trial)

        def after_trial(self, study, trial, state, values) -> None:
            self._for(trial).after_trial(study, trial, state, values)

        def reseed_rng(self) -> None:       # the seed of each trial is fixed by its number
            return None

    return PerTrialSampler


def make_sampler(spec: Spec):
    """The Optuna sampler of a spec. A seeded TPE or random sampler is seeded per trial (from the
    spec's seed and the trial number, :func:`trial_seed`), so concurrent workers and resumed
    studies draw new points; the grid samplers pick among the points not yet run."""
    import optuna

    kind = spec.sampler["type"]
    seed = spec.sampler.get("seed")
    if kind in ("grid", "repeat"):
        return _GridSampler(spec.grid(), seed=seed)
    make = optuna.samplers.RandomSampler if kind == "random" else optuna.samplers.TPESampler
    if seed is None:
        return make()
    return _per_trial_sampler_class()(lambda s: make(seed=s), seed)


def _grid_sampler_class():
    import optuna

    class GridSampler(optuna.samplers.GridSampler):
        """Optuna's grid; the worker loop (not ``study.stop``) ends a study when its grid is used up."""

        def after_trial(self, study, trial, state, values) -> None:
            return None

    return GridSampler


def _GridSampler(grid, seed=None):
    return _grid_sampler_class()(grid, seed=seed)


def make_pruner(spec: Spec):
    """The Optuna pruner of a spec."""
    import optuna

    p = spec.pruner
    warm = int(p.get("n_warmup_steps", 0))
    if p["type"] == "none":
        return optuna.pruners.NopPruner()
    if p["type"] == "threshold":
        return optuna.pruners.ThresholdPruner(lower=p.get("lower"), upper=p.get("upper"), n_warmup_steps=warm)
    return optuna.pruners.MedianPruner(n_startup_trials=int(p.get("n_startup_trials", 2)), n_warmup_steps=warm)


def default_storage(spec_root: Path, study: str, workers: int = 1) -> str:
    """SQLite next to the spec for one process; the journal file for several (or when one exists)."""
    journal = spec_root / f"{study}.journal"
    db = spec_root / f"{study}.db"
    if workers > 1 or (journal.exists() and not db.exists()):
        return str(journal.resolve())
    return f"sqlite:///{db.resolve()}"


def open_storage(url: str):
    """A storage URL or path -> an optuna storage (journal files for ``*.journal`` paths)."""
    import optuna
    from optuna.storages import JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
    from optuna.storages.journal import JournalFileBackend

    if url.startswith("journal:") or url.endswith(".journal"):
        path = url.split(":", 1)[1] if url.startswith("journal:") else url
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(path))
    if "://" not in url:
        raise ConfigError("--storage", f"expected a SQLAlchemy URL (sqlite:///F.db, postgresql://...) or a .journal file, got {url!r}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    import warnings

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    import random
    import time

    for attempt in range(CREATE_RETRIES + 1):
        try:
            return RDBStorage(url, heartbeat_interval=HEARTBEAT_S, grace_period=2 * HEARTBEAT_S,
                              heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3))
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            if attempt < CREATE_RETRIES and _creation_race(first):
                time.sleep(random.uniform(0.05, 0.3))
                continue
            raise ConfigError("--storage", f"cannot open {url}: {first}") from None


CREATE_RETRIES = 20     # attempts at opening a storage that another process is creating at the same time
_RACE = ("UNIQUE constraint failed", "already exists", "database is locked", "duplicate key value")


def _creation_race(message: str) -> bool:
    """Whether opening a storage failed because another process created its schema at the same
    moment (two first starts on one new database): opening it again then succeeds."""
    return any(text in message for text in _RACE)


def open_study(spec: Spec, storage):
    """Create or load the spec's study; a stored direction that differs from the spec's is refused."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=spec.study, storage=storage, load_if_exists=True,
                                direction=spec.direction, sampler=make_sampler(spec), pruner=make_pruner(spec))
    if study.direction.name.lower() != spec.direction:
        raise ConfigError("spec.direction", f"the stored study {spec.study!r} is {study.direction.name.lower()}; the spec says {spec.direction}")
    return study


@contextlib.contextmanager
def file_lock(path: Path | None):
    """An exclusive file lock (local storages): counting trials and asking for one is atomic."""
    if path is None:
        yield
        return
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@contextlib.contextmanager
def pg_lock(storage, study: str):
    """A PostgreSQL session advisory lock keyed by the study name: the same atomic count-and-ask
    for workers on many machines (the server is the one thing they share)."""
    import zlib

    from sqlalchemy import text

    key = zlib.crc32(f"graspzoo-sweep:{study}".encode())
    with storage.engine.connect() as conn:
        conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": key})
        try:
            yield
        finally:
            conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": key})
            conn.commit()


def study_lock(spec: Spec, storage, storage_url: str):
    """The lock that serialises ``ask`` across workers for this storage."""
    if "://" not in storage_url or storage_url.startswith("sqlite:"):
        return file_lock(spec.root / f".{spec.study}.lock")
    if storage_url.startswith("postgresql"):
        return pg_lock(storage, spec.study)
    return file_lock(None)


def counts(study) -> dict:
    """Trial state name -> number of trials in the study."""
    from optuna.trial import TrialState

    out = {s.name: 0 for s in TrialState}
    for t in study.get_trials(deepcopy=False):
        out[t.state.name] += 1
    return out


def boot_time() -> float | None:
    """When this machine booted (seconds since the epoch, Linux ``/proc/stat``); ``None`` where unknown."""
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("btime "):
                    return float(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def reap(study) -> None:
    """Fail RUNNING trials whose worker is gone and queue them again; queue interrupted trials again.

    RDB storages do this by heartbeat (``fail_stale_trials``); for local storages a trial whose
    worker process (on this host) no longer exists is failed at once and its parameters re-enqueued.
    A RUNNING trial that started before the machine last booted (:func:`boot_time`) is dead too,
    even if some process now has its worker's pid. A trial stopped by Ctrl-C (failed with
    ``error: interrupted``) is re-enqueued once: a grid or repeat sampler counts a failed trial's
    point as visited and would never draw it again, so a study interrupted and resumed would
    otherwise end with that point missing and a random point run twice instead.
    """
    import warnings

    import optuna
    from optuna.trial import TrialState

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        optuna.storages.fail_stale_trials(study)
    warnings.filterwarnings("ignore", message=r".*Heartbeat of storage is supposed to be used.*")
    host, booted = socket.gethostname(), boot_time()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        w = t.user_attrs.get("worker") or {}
        if w.get("host") != host or not isinstance(w.get("pid"), int):
            continue
        # a worker that started its trial before this machine booted is gone, whatever now runs
        # under its pid (after a reboot the same launch sequence hands out the same pids)
        before_boot = booted is not None and t.datetime_start is not None and t.datetime_start.timestamp() < booted
        if before_boot or (w["pid"] != os.getpid() and not _alive(w["pid"])):
            try:
                study._storage.set_trial_user_attr(t._trial_id, "error", f"worker {w['pid']} died")
                study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
            except Exception:        # another worker got there first
                continue
            if t.params:
                study.enqueue_trial(t.params, user_attrs={"retry_of": t.number}, skip_if_exists=False)
    trials = study.get_trials(deepcopy=False)
    retried = {t.user_attrs.get("retry_of") for t in trials}
    for t in trials:
        if t.state == TrialState.FAIL and t.user_attrs.get("error") == "interrupted" and t.params and t.number not in retried:
            study.enqueue_trial(t.params, user_attrs={"retry_of": t.number}, skip_if_exists=False)




@contextlib.contextmanager
def heartbeat(trial, storage):
    """Beat the trial's heartbeat while the block runs (RDB storages with ``heartbeat_interval``)."""
    from optuna.storages._heartbeat import get_heartbeat_thread

    with get_heartbeat_thread(trial._trial_id, storage):
        yield


def load_study(study_name: str, url: str):
    """The stored study ``study_name`` of the storage at ``url``; ``ConfigError('study', ...)`` if absent
    (a SQLite or journal file that does not exist is not created)."""
    import optuna

    local = url[len("sqlite:///"):] if url.startswith("sqlite:///") else url.split(":", 1)[1] if url.startswith("journal:") \
        else url if url.endswith(".journal") else None
    if local is not None and not Path(local).is_file():
        raise ConfigError("study", f"no study {study_name!r}: {local} does not exist")

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        return optuna.load_study(study_name=study_name, storage=open_storage(url))
    except KeyError:
        raise ConfigError("study", f"no study {study_name!r} in {url}") from None
