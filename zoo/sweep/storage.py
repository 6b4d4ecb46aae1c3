"""Optuna storages, samplers, pruners and locks of a sweep.

Every use of an Optuna private API is in this file: the trial heartbeat (:func:`heartbeat`) and
the failing and re-queueing of trials whose worker died (:func:`reap`).
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import threading
import time
from pathlib import Path

from zoo.errors import ConfigError
from zoo.sweep.spec import Spec, repeat_distributions, repeat_points

__all__ = ["HEARTBEAT_S", "GRACE_S", "KILL_ENV", "trial_seed", "make_sampler", "make_pruner", "default_storage", "open_storage",
           "open_study", "load_study", "next_point", "file_lock", "pg_lock", "study_lock", "counts", "reap", "boot_time", "heartbeat",
           "worker_record", "kill_point"]

HEARTBEAT_S = 60            # a running trial's worker refreshes the trial's ``heartbeat`` attribute this often
GRACE_S = 3 * HEARTBEAT_S   # a trial whose heartbeat is older than this is dead (its worker stopped beating)
KILL_ENV = "GRASPZOO_SWEEP_KILL_AT"


def kill_point(name: str) -> None:
    """Test hook: SIGKILL this process here when ``$GRASPZOO_SWEEP_KILL_AT`` is ``name`` (the tests kill
    a worker between every two storage writes of a trial's life and check that nothing is lost)."""
    if os.environ.get(KILL_ENV) == name:
        os.kill(os.getpid(), signal.SIGKILL)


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
    studies draw new points; the grid sampler picks among the points not yet run, and a repeat
    study's points are queued one by one by the worker (:func:`next_point`), so that seeds and
    configurations added to its spec are run on resume."""
    import optuna

    kind = spec.sampler["type"]
    seed = spec.sampler.get("seed")
    if kind == "repeat":            # every trial is queued with its point (:func:`next_point`): nothing is drawn
        return optuna.samplers.RandomSampler(seed=seed)
    if kind == "grid":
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
    from optuna.storages import JournalStorage, RDBStorage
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
            # no Optuna heartbeat: :func:`heartbeat` and :func:`reap` do it for every storage (Optuna's
            # journal storage has none, and its retry callback loses the point of a reaper killed
            # between failing a trial and queueing it again)
            return RDBStorage(url)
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
    """An exclusive file lock (local storages): counting trials and asking for one is atomic. Yields
    whether the lock is held (``False`` for ``path=None``, no lock)."""
    if path is None:
        yield False
        return
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield True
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
            yield True
        finally:
            conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": key})
            conn.commit()


def study_lock(spec: Spec, storage, storage_url: str):
    """The lock that serialises ``ask`` across workers for this storage; ``with`` it yields whether it
    is exclusive (other SQLAlchemy databases have none: ``False``). A lock is released when its
    holder dies (``flock``; a PostgreSQL session lock with its connection)."""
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


def _read(path: str) -> str | None:
    try:
        return os.readlink(path) if path.startswith("/proc/self/ns/") else Path(path).read_text().strip()
    except OSError:
        return None


def worker_record() -> dict:
    """Who runs a trial: host and pid, and the boot id and pid namespace that make the pid meaningful
    (containers that share a hostname have pid namespaces of their own; ``None`` where unknown)."""
    return {"host": socket.gethostname(), "pid": os.getpid(), "boot_id": _read("/proc/sys/kernel/random/boot_id"),
            "pidns": _read("/proc/self/ns/pid")}


def _died(t, me: dict, now: float, booted: float | None, exclusive: bool) -> str | None:
    """Why the RUNNING trial ``t`` is dead (its ``error``), or ``None`` while its worker may live."""
    w = t.user_attrs.get("worker")
    start = t.datetime_start.timestamp() if t.datetime_start is not None else now
    if not isinstance(w, dict):
        # asked and recorded under one lock: seen unrecorded by the lock's holder, its asker died
        return "worker died before it recorded itself" if exclusive or now - start > GRACE_S else None
    pid, beat = w.get("pid"), t.user_attrs.get("heartbeat")
    if w.get("boot_id") and w.get("pidns") and (w["boot_id"], w["pidns"]) == (me["boot_id"], me["pidns"]) \
            and isinstance(pid, int):
        # this boot, this pid namespace: the pid says it at once
        return None if pid == me["pid"] or _alive(pid) else f"worker {pid} died"
    if isinstance(beat, (int, float)):
        # another machine, container or boot: only the heartbeat tells
        age = now - float(beat)
        return f"worker {pid} on {w.get('host')} died (no heartbeat for {age:.0f} s)" if age > GRACE_S else None
    # a record of host and pid alone (a worker of an earlier GraspZoo): the pid on the same host
    if w.get("host") != me["host"] or not isinstance(pid, int):
        return None
    # a worker that started its trial before this machine booted is gone, whatever now runs under
    # its pid (after a reboot the same launch sequence hands out the same pids)
    if (booted is not None and start < booted) or (pid != me["pid"] and not _alive(pid)):
        return f"worker {pid} died"
    return None


def _retried(t) -> bool:
    """Whether the failed trial ``t`` is run again: its worker died or it was interrupted."""
    error = str(t.user_attrs.get("error", ""))
    return error == "interrupted" or (error.startswith("worker ") and " died" in error)


def _point(study, t) -> dict:
    """The parameters trial ``t`` runs: suggested, fixed by the queue, or its grid point (a trial
    killed before its first suggestion has only the grid id the sampler gave it)."""
    if t.params:
        return dict(t.params)
    if t.system_attrs.get("fixed_params"):
        return dict(t.system_attrs["fixed_params"])
    sampler, grid_id = study.sampler, t.system_attrs.get("grid_id")
    grids, names = getattr(sampler, "_all_grids", None), getattr(sampler, "_param_names", None)
    if grid_id is None or grids is None or names is None or t.system_attrs.get("search_space") != getattr(sampler, "_search_space", None):
        return {}
    return dict(zip(names, grids[grid_id]))


def next_point(spec: Spec, trials) -> dict | None:
    """The next point ``{"config": i, "seed": s}`` of a repeat study (:func:`zoo.sweep.spec.repeat_points`)
    that no trial holds (complete, pruned, running or queued), those never tried before those that
    failed; ``None`` when every point is held. A study that cannot record the spec's points
    (:func:`zoo.sweep.spec.repeat_distributions`) is refused here, before a trial is asked. A trial that recorded its configuration's name under
    another place in the spec's list is refused (``ConfigError('spec.sampler.configs')``): trials
    record a configuration by its place, so new configurations go at the end."""
    from optuna.trial import TrialState

    repeat_distributions(spec, trials)      # a study that cannot record the spec's points is refused before any trial
    names = spec.config_names()
    held, failed = set(), set()
    for t in trials:
        p = dict(t.params) or dict(t.system_attrs.get("fixed_params") or {})
        if "config" not in p or "seed" not in p:
            continue
        name = (t.user_attrs.get("config") or {}).get("name")
        i = p["config"]
        if name is not None and not (0 <= i < len(names) and names[i] == name):
            now = f"names it {names[i]!r}" if 0 <= i < len(names) else f"has {len(names)} configurations"
            raise ConfigError("spec.sampler.configs", f"trial {t.number} of study {spec.study!r} ran configuration {name!r} as "
                                                      f"number {i} of the list, and the spec now {now}: add configurations at the "
                                                      f"end of the list, without removing or reordering any")
        (failed if t.state == TrialState.FAIL else held).add((i, p["seed"]))
    points = [p for p in repeat_points(spec) if (p["config"], p["seed"]) not in held]
    points.sort(key=lambda p: (p["config"], p["seed"]) in failed)
    return points[0] if points else None


def reap(study, exclusive: bool = False) -> None:
    """Fail RUNNING trials whose worker is gone; queue every failed trial of a dead worker or of an
    interrupt again, exactly once.

    A trial is dead when its worker's pid is gone (only where the pid means something: the worker
    ran on this boot of this machine, in this pid namespace), else when its ``heartbeat``
    (:func:`heartbeat`, a timestamp the worker refreshes from a thread) is older than ``GRACE_S``.
    A trial without a worker record is dead when ``exclusive`` (the caller holds the study lock
    under which trials are asked and recorded) or once it is ``GRACE_S`` old. A record of host and
    pid alone (an earlier GraspZoo) is dead when that pid is gone on this host or the trial started
    before the machine last booted (:func:`boot_time`), even if some process now has that pid.

    A grid or repeat sampler counts a failed trial's point as visited and never draws it again, so
    such a trial is queued again with its point (:func:`_point`) and ``retry_of`` set to its number.
    The queueing is keyed by that number, not done once after the failing: a process killed between
    the two (or between a trial's ask and its record) leaves a state the next call completes, and a
    point is neither lost nor run twice.
    """
    from optuna.trial import TrialState

    me, booted, now = worker_record(), boot_time(), time.time()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        why = _died(t, me, now, booted, exclusive)
        if why is None:
            continue
        try:
            study._storage.set_trial_user_attr(t._trial_id, "error", why)
            kill_point("reap-error")
            study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
        except Exception:        # another worker got there first
            continue
        kill_point("reap-fail")
    trials = study.get_trials(deepcopy=False)
    retried = {t.user_attrs.get("retry_of") for t in trials} | {t.system_attrs.get("failed_trial") for t in trials}
    for t in trials:
        if t.state == TrialState.FAIL and _retried(t) and t.number not in retried:
            params = _point(study, t)
            if params:
                study.enqueue_trial(params, user_attrs={"retry_of": t.number}, skip_if_exists=False)
                kill_point("reap-enqueue")


@contextlib.contextmanager
def heartbeat(trial, storage, interval: float = HEARTBEAT_S):
    """Refresh the trial's ``heartbeat`` attribute (seconds since the epoch) every ``interval`` from a
    thread while the block runs, for any storage: :func:`reap` fails the trial once it is older than
    ``GRACE_S`` (a worker on another machine or in another container, whose pid says nothing here)."""
    stop = threading.Event()

    def beat():
        while not stop.wait(interval):
            try:
                storage.set_trial_user_attr(trial._trial_id, "heartbeat", time.time())
            except Exception:        # the trial was finished (or the storage went away): nothing left to beat
                return

    storage.set_trial_user_attr(trial._trial_id, "heartbeat", time.time())
    thread = threading.Thread(target=beat, name=f"heartbeat-{trial.number}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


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
