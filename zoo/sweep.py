"""``zoo sweep SPEC.yaml``: Optuna studies whose trials are ``zoo fit`` runs; ``zoo sweep report``.

A spec (YAML, see ``sweeps/``)::

    study: gaussian_sigma          # default: the file stem
    base: [model=gaussian_gcnn]    # Hydra overrides of every trial
    space:                         # config key -> distribution
      model.targets.sigma_q: {type: float, low: 0.04, high: 0.2, log: true}
      model.angle_bins: {type: categorical, choices: [6, 12, 18]}
    metric: val/acc
    direction: maximize            # | minimize
    sampler: {type: tpe, seed: 0}  # | {type: grid} | {type: repeat, configs: [{k: v}, ...], seeds: [0, 1, 2]}
    pruner: {type: median, n_warmup_steps: 1}   # | {type: threshold, lower, upper} | {type: none}
    trials: 20                     # target number of COMPLETE + PRUNED trials
    sizes: {smoke: [...], full: [...]}          # picked with size=smoke|full (default smoke)
    verb: fit                      # | classify: trials are `zoo classify` evaluations (zoo/ortho/cli.py),
                                   #   the metric one of its metrics (instance_accuracy, class_accuracy)

Storage: ``sqlite:///<spec dir>/<study>.db`` by default; ``--workers N`` (N > 1) starts N worker
processes on a ``JournalFileBackend(<spec dir>/<study>.journal)``; ``--storage URL`` takes any
SQLAlchemy URL (``postgresql://...``), with heartbeats so that the trials of killed workers are
failed and retried. Rerunning a command resumes the study: only the missing trials are run.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from zoo.errors import ConfigError

FIELDS = ("study", "description", "base", "space", "metric", "direction", "sampler", "pruner", "trials", "sizes", "verb")
SPEC_VERBS = ("fit", "classify")
PARAM_TYPES = ("float", "int", "categorical")
PARAM_FIELDS = {"type", "low", "high", "log", "step", "choices"}
SAMPLERS = ("tpe", "grid", "repeat", "random")
PRUNERS = ("median", "threshold", "none")
HEARTBEAT_S = 60
STALL_FAILURES = 3          # a worker stops after this many failed trials in a row


def _err(field_: str, msg: str) -> ConfigError:
    return ConfigError(f"spec.{field_}", msg)


@dataclass
class Spec:
    path: Path
    study: str
    base: list[str]
    space: dict
    metric: str
    direction: str
    sampler: dict
    pruner: dict
    trials: int
    sizes: dict
    size: str = "smoke"
    extra: list[str] = field(default_factory=list)
    verb: str = "fit"

    @property
    def root(self) -> Path:
        return self.path.parent

    def overrides(self) -> list[str]:
        return list(self.base) + list(self.sizes.get(self.size, [])) + list(self.extra)

    def grid(self) -> dict | None:
        """The search space of a grid/repeat sampler (param -> list of values); ``None`` for TPE."""
        kind = self.sampler["type"]
        if kind == "repeat":
            return {"config": list(range(len(self.sampler["configs"]))), "seed": list(self.sampler["seeds"])}
        if kind != "grid":
            return None
        out = {}
        for key, p in self.space.items():
            if p["type"] == "categorical":
                out[key] = list(p["choices"])
            else:
                step = p["step"]
                n = int(math.floor((p["high"] - p["low"]) / step + 1e-9)) + 1
                vals = [p["low"] + i * step for i in range(n)]
                out[key] = [int(v) for v in vals] if p["type"] == "int" else [float(v) for v in vals]
        return out

    def n_target(self) -> int:
        grid = self.grid()
        if grid is None:
            return self.trials
        size = 1
        for v in grid.values():
            size *= len(v)
        return min(self.trials, size)


def _check_param(key: str, p) -> dict:
    where = f"space.{key}"
    if not isinstance(p, dict):
        raise _err(where, f"expected a mapping such as {{type: float, low: 0.1, high: 1.0}}, got {p!r}")
    unknown = set(p) - PARAM_FIELDS
    if unknown:
        raise _err(f"{where}.{sorted(unknown)[0]}", f"unknown field; expected one of {', '.join(sorted(PARAM_FIELDS))}")
    kind = p.get("type")
    if kind not in PARAM_TYPES:
        raise _err(f"{where}.type", f"expected one of {', '.join(PARAM_TYPES)}, got {kind!r}")
    p = dict(p)
    if kind == "categorical":
        choices = p.get("choices")
        if not isinstance(choices, list) or not choices:
            raise _err(f"{where}.choices", "expected a non-empty list")
        for c in choices:
            if not (c is None or isinstance(c, (bool, int, float, str))):
                raise _err(f"{where}.choices", f"choices must be numbers, strings or booleans, got {c!r}")
        return p
    for b in ("low", "high"):
        if not isinstance(p.get(b), (int, float)) or isinstance(p.get(b), bool):
            raise _err(f"{where}.{b}", f"expected a number, got {p.get(b)!r}")
    if p["low"] > p["high"]:
        raise _err(f"{where}.low", f"low ({p['low']}) > high ({p['high']})")
    p["log"] = bool(p.get("log", False))
    if p["log"] and p["low"] <= 0:
        raise _err(f"{where}.low", f"log scale needs low > 0, got {p['low']}")
    if p.get("step") is not None:
        if not isinstance(p["step"], (int, float)) or p["step"] <= 0:
            raise _err(f"{where}.step", f"expected a positive number, got {p['step']!r}")
        if p["log"]:
            raise _err(f"{where}.step", "step and log cannot be combined")
    if kind == "int":
        for b in ("low", "high"):
            if int(p[b]) != p[b]:
                raise _err(f"{where}.{b}", f"int parameter needs an integer, got {p[b]}")
            p[b] = int(p[b])
        p["step"] = int(p.get("step") or 1)
    return p


def _overrides(value, where: str) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _err(where, f"expected a list of Hydra overrides such as [model=ggcnn], got {value!r}")
    return list(value)


def load_spec(path: str | Path, size: str = "smoke", extra: list[str] | None = None, study: str | None = None) -> Spec:
    """Read and validate a spec; every problem is a ``ConfigError('spec.<field>', ...)``."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep spec not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"spec ({path})", f"not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"spec ({path})", "expected a mapping of fields")
    unknown = [k for k in raw if k not in FIELDS]
    if unknown:
        raise _err(str(unknown[0]), f"unknown field; expected one of {', '.join(FIELDS)}")
    name = study or raw.get("study") or path.stem
    if not isinstance(name, str) or not name.replace("-", "_").replace(".", "_").isidentifier():
        raise _err("study", f"expected a name of letters, digits, '_', '-' or '.', got {name!r}")
    sampler = raw.get("sampler") or {"type": "tpe", "seed": 0}
    if not isinstance(sampler, dict) or sampler.get("type") not in SAMPLERS:
        got = sampler.get("type") if isinstance(sampler, dict) else sampler
        raise _err("sampler.type", f"expected one of {', '.join(SAMPLERS)}, got {got!r}")
    space_raw = raw.get("space") or {}
    if not isinstance(space_raw, dict):
        raise _err("space", f"expected a mapping of config key -> distribution, got {space_raw!r}")
    if sampler["type"] != "repeat" and not space_raw:
        raise _err("space", "is empty; name at least one config key to search")
    space = {str(k): _check_param(str(k), v) for k, v in space_raw.items()}
    if sampler["type"] == "grid":
        for k, p in space.items():
            if p["type"] == "float" and p.get("step") is None:
                raise _err(f"space.{k}", "a grid needs categorical choices or a step for float parameters")
    if sampler["type"] == "repeat":
        configs, seeds = sampler.get("configs"), sampler.get("seeds")
        if not isinstance(configs, list) or not configs or not all(isinstance(c, dict) for c in configs):
            raise _err("sampler.configs", "expected a non-empty list of {config key: value} mappings")
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
            raise _err("sampler.seeds", "expected a non-empty list of integer seeds")
        if len(set(seeds)) != len(seeds):
            raise _err("sampler.seeds", f"has repeated seeds: {seeds}")
    metric = raw.get("metric", "val/acc")
    if not isinstance(metric, str) or not metric:
        raise _err("metric", f"expected a logged metric name such as val/acc, got {metric!r}")
    direction = raw.get("direction", "maximize")
    if direction not in ("maximize", "minimize"):
        raise _err("direction", f"expected maximize or minimize, got {direction!r}")
    pruner = raw.get("pruner") or {"type": "median"}
    if not isinstance(pruner, dict) or pruner.get("type", "median") not in PRUNERS:
        got = pruner.get("type") if isinstance(pruner, dict) else pruner
        raise _err("pruner.type", f"expected one of {', '.join(PRUNERS)}, got {got!r}")
    pruner = {"type": "median", **pruner}
    if pruner["type"] == "threshold" and pruner.get("lower") is None and pruner.get("upper") is None:
        raise _err("pruner", "a threshold pruner needs lower and/or upper")
    trials = raw.get("trials", 10)
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        raise _err("trials", f"expected an integer >= 1, got {trials!r}")
    sizes = raw.get("sizes") or {}
    if not isinstance(sizes, dict):
        raise _err("sizes", "expected a mapping such as {smoke: [...], full: [...]}")
    sizes = {str(k): _overrides(v, f"sizes.{k}") for k, v in sizes.items()}
    if sizes and size not in sizes:
        raise _err("sizes", f"no size {size!r}; available: {', '.join(sizes)}")
    verb = raw.get("verb", "fit")
    if verb not in SPEC_VERBS:
        raise _err("verb", f"expected one of {', '.join(SPEC_VERBS)}, got {verb!r}")
    return Spec(path=path, study=name, base=_overrides(raw.get("base"), "base"), space=space, metric=metric,
                direction=direction, sampler=dict(sampler), pruner=pruner, trials=trials, sizes=sizes, size=size,
                extra=list(extra or []), verb=verb)


def compose_for(spec: Spec, overrides: list[str]):
    """Compose the config of the spec's verb (``fit`` or ``classify``) with ``overrides``."""
    if spec.verb == "classify":
        from zoo.ortho.cli import compose_classify

        return compose_classify(overrides)
    from zoo.cli import compose

    return compose("fit", overrides)


# -- optuna objects -----------------------------------------------------------------------------------
def _sampler(spec: Spec, worker: int = 0):
    import optuna

    kind = spec.sampler["type"]
    seed = spec.sampler.get("seed")
    seed = None if seed is None else int(seed) + worker
    if kind in ("grid", "repeat"):
        return _GridSampler(spec.grid(), seed=seed)
    if kind == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)


def _grid_sampler_class():
    import optuna

    class GridSampler(optuna.samplers.GridSampler):
        """Optuna's grid; the worker loop (not ``study.stop``) ends a study when its grid is used up."""

        def after_trial(self, study, trial, state, values) -> None:
            return None

    return GridSampler


def _GridSampler(grid, seed=None):
    return _grid_sampler_class()(grid, seed=seed)


def _pruner(spec: Spec):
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
    try:
        return RDBStorage(url, heartbeat_interval=HEARTBEAT_S, grace_period=2 * HEARTBEAT_S,
                          heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=3))
    except Exception as exc:
        raise ConfigError("--storage", f"cannot open {url}: {str(exc).strip().splitlines()[0]}") from None


def _open_study(spec: Spec, storage, worker: int = 0):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name=spec.study, storage=storage, load_if_exists=True,
                                direction=spec.direction, sampler=_sampler(spec, worker), pruner=_pruner(spec))
    if study.direction.name.lower() != spec.direction:
        raise _err("direction", f"the stored study {spec.study!r} is {study.direction.name.lower()}; the spec says {spec.direction}")
    return study


@contextlib.contextmanager
def _lock(path: Path | None):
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
def _pg_lock(storage, study: str):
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


def _study_lock(spec: Spec, storage, storage_url: str):
    """The lock that serialises ``ask`` across workers for this storage."""
    if "://" not in storage_url or storage_url.startswith("sqlite:"):
        return _lock(spec.root / f".{spec.study}.lock")
    if storage_url.startswith("postgresql"):
        return _pg_lock(storage, spec.study)
    return _lock(None)


def _counts(study) -> dict:
    from optuna.trial import TrialState

    out = {s.name: 0 for s in TrialState}
    for t in study.get_trials(deepcopy=False):
        out[t.state.name] += 1
    return out


def _override_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def trial_overrides(spec: Spec, trial) -> tuple[list[str], dict]:
    """Suggest the trial's parameters; returns ``(overrides, params as config key -> value)``."""
    kind = spec.sampler["type"]
    grid = spec.grid()
    if kind == "repeat":
        i = trial.suggest_categorical("config", grid["config"])
        seed = trial.suggest_categorical("seed", grid["seed"])
        params = dict(spec.sampler["configs"][i])
        return [f"{k}={_override_value(v)}" for k, v in params.items()] + [f"seed={seed}"], {**params, "seed": seed}
    params = {}
    for key, p in spec.space.items():
        if grid is not None:
            params[key] = trial.suggest_categorical(key, grid[key])
        elif p["type"] == "categorical":
            params[key] = trial.suggest_categorical(key, p["choices"])
        elif p["type"] == "int":
            params[key] = trial.suggest_int(key, p["low"], p["high"], step=p["step"], log=p["log"])
        else:
            params[key] = trial.suggest_float(key, float(p["low"]), float(p["high"]), step=p.get("step"), log=p["log"])
    return [f"{k}={_override_value(v)}" for k, v in params.items()], params


def run_classify_trial(spec: Spec, trial) -> float:
    """One ``classify`` evaluation in this process (no intermediate values, so never pruned)."""
    from zoo.ortho.cli import classify_run

    overrides, params = trial_overrides(spec, trial)
    run_dir = (spec.root / "runs" / spec.study / f"trial-{trial.number:04d}").resolve()
    all_overrides = spec.overrides() + overrides + [f"run_dir={run_dir}", "progress=false"]
    trial.set_user_attr("run_dir", str(run_dir))
    trial.set_user_attr("overrides", all_overrides)
    trial.set_user_attr("config", {k: v for k, v in params.items()})
    cfg, choices = compose_for(spec, all_overrides)
    summary = classify_run(cfg, choices)
    if spec.metric not in summary["metrics"]:
        raise ConfigError("spec.metric", f"{spec.metric!r} is not a classify metric; expected one of {', '.join(sorted(summary['metrics']))}")
    value = float(summary["metrics"][spec.metric])
    trial.set_user_attr("metric", value)
    trial.set_user_attr("val", summary["metrics"])
    return value


def run_trial(spec: Spec, trial) -> float:
    """One ``fit`` run in this process (``classify`` for such specs); raises ``optuna.TrialPruned`` when pruned."""
    if spec.verb == "classify":
        return run_classify_trial(spec, trial)
    from optuna_integration import PyTorchLightningPruningCallback

    from zoo.cli import compose, fit_run

    overrides, params = trial_overrides(spec, trial)
    run_dir = (spec.root / "runs" / spec.study / f"trial-{trial.number:04d}").resolve()
    all_overrides = spec.overrides() + overrides + [f"run_dir={run_dir}"]
    trial.set_user_attr("run_dir", str(run_dir))
    trial.set_user_attr("overrides", all_overrides)
    trial.set_user_attr("config", {k: v for k, v in params.items()})
    cfg, choices = compose("fit", all_overrides)
    trainer, summary = fit_run(cfg, choices, [PyTorchLightningPruningCallback(trial, monitor=spec.metric)])
    value = trainer.callback_metrics.get(spec.metric)
    if value is None:
        raise ConfigError("spec.metric", f"{spec.metric!r} was not logged; logged: {', '.join(sorted(trainer.callback_metrics))}")
    value = float(value)
    trial.set_user_attr("metric", value)
    trial.set_user_attr("val", summary["val"])
    return value


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _reap(study) -> None:
    """Fail RUNNING trials whose worker is gone and queue them again.

    RDB storages do this by heartbeat (``fail_stale_trials``); for local storages a trial whose
    worker process (on this host) no longer exists is failed at once and its parameters re-enqueued.
    """
    import warnings

    import optuna
    from optuna.trial import TrialState

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        optuna.storages.fail_stale_trials(study)
    warnings.filterwarnings("ignore", message=r".*Heartbeat of storage is supposed to be used.*")
    host = socket.gethostname()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        w = t.user_attrs.get("worker") or {}
        if w.get("host") == host and isinstance(w.get("pid"), int) and w["pid"] != os.getpid() and not _alive(w["pid"]):
            try:
                study._storage.set_trial_user_attr(t._trial_id, "error", f"worker {w['pid']} died")
                study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
            except Exception:        # another worker got there first
                continue
            if t.params:
                study.enqueue_trial(t.params, user_attrs={"retry_of": t.number}, skip_if_exists=False)


def run_worker(spec: Spec, storage_url: str, worker: int = 0, log=print) -> dict:
    """Ask for and run trials until the study holds ``spec.n_target()`` COMPLETE + PRUNED (+ RUNNING) trials."""
    import optuna
    from optuna.trial import TrialState

    storage = open_storage(storage_url)
    study = _open_study(spec, storage, worker)
    target = spec.n_target()
    failures = ran = 0
    while failures < STALL_FAILURES:
        with _study_lock(spec, storage, storage_url):
            _reap(study)
            c = _counts(study)
            if c["COMPLETE"] + c["PRUNED"] + c["RUNNING"] >= target:
                break
            trial = study.ask()
            trial.set_user_attr("worker", {"host": socket.gethostname(), "pid": os.getpid()})
        from optuna.storages._heartbeat import get_heartbeat_thread

        ran += 1
        with get_heartbeat_thread(trial._trial_id, storage):
            try:
                value = run_trial(spec, trial)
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
                log(f"trial {trial.number}: failed: {msg}")
                failures += 1
                continue
        study.tell(trial, value)
        failures = 0
        log(f"trial {trial.number}: {spec.metric} = {value:.4f}")
    if failures >= STALL_FAILURES:
        log(f"worker {worker}: stopped after {failures} failed trials in a row")
    return {"ran": ran, **_counts(study)}


# -- command line -------------------------------------------------------------------------------------
def _parse(argv: list[str]) -> dict:
    from zoo.cli import UsageError

    opts = {"spec": None, "trials": None, "workers": 1, "storage": None, "study": None, "worker": None,
            "size": "smoke", "extra": []}
    it = iter(argv)
    for a in it:
        key, _, val = a.partition("=") if a.startswith("--") else (a, "", "")
        if key in ("--trials", "--workers", "--storage", "--study", "--worker"):
            val = val or next(it, None)
            if val is None:
                raise UsageError(f"{key} needs a value")
            name = key[2:]
            if name in ("trials", "workers", "worker"):
                try:
                    opts[name] = int(val)
                except ValueError:
                    raise UsageError(f"{key} takes an integer, got {val!r}") from None
                if opts[name] < (0 if name == "worker" else 1):
                    raise UsageError(f"{key} must be >= 1, got {val}")
            else:
                opts[name] = val
        elif a in ("-h", "--help"):
            print(__doc__)
            raise SystemExit(0)
        elif a.startswith("-"):
            raise UsageError(f"unknown option {a!r} for zoo sweep")
        elif a.startswith("size="):
            opts["size"] = a.split("=", 1)[1]
        elif "=" in a:
            opts["extra"].append(a)
        elif opts["spec"] is None:
            opts["spec"] = a
        else:
            raise UsageError(f"unexpected argument {a!r} (one SPEC.yaml, then options and key=value overrides)")
    if opts["spec"] is None:
        raise UsageError("zoo sweep needs a spec: zoo sweep sweeps/NAME.yaml (or zoo sweep report NAME)")
    return opts


def _find_spec(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        return p
    for root in (Path("sweeps"), Path(__file__).resolve().parent.parent / "sweeps"):
        if (root / f"{name}.yaml").is_file():
            return root / f"{name}.yaml"
    raise FileNotFoundError(f"no sweep spec {name!r} (looked for sweeps/{name}.yaml)")


def cmd_sweep(argv: list[str]) -> int:
    if argv and argv[0] == "report":
        return cmd_report(argv[1:])
    opts = _parse(argv)
    spec = load_spec(_find_spec(opts["spec"]), size=opts["size"], extra=opts["extra"], study=opts["study"])
    if opts["trials"] is not None:
        spec.trials = opts["trials"]
    storage_url = opts["storage"] or default_storage(spec.root, spec.study, opts["workers"])
    from zoo.cli import _quiet_libraries

    _quiet_libraries()
    compose_for(spec, spec.overrides())     # a bad base/size override is refused before any trial
    for key in spec.space:                  # and so is a space key that is not in the config
        compose_for(spec, spec.overrides() + [f"{key}={_override_value(_first_value(spec, key))}"])
    if spec.sampler["type"] == "repeat":    # and so is a repeat configuration's key
        for cfg in spec.sampler["configs"]:
            compose_for(spec, spec.overrides() + [f"{k}={_override_value(v)}" for k, v in cfg.items()])
    if opts["worker"] is not None:
        res = run_worker(spec, storage_url, opts["worker"])
        print(json.dumps(res))
        return 0
    study = _open_study(spec, open_storage(storage_url))   # created once, before the workers join
    before = _counts(study)
    print(f"study {spec.study}: {before['COMPLETE'] + before['PRUNED']} of {spec.n_target()} trials done; storage {storage_url}")
    if opts["workers"] == 1:
        run_worker(spec, storage_url, 0)
    else:
        run_workers(argv, storage_url, opts["workers"])
    c = _counts(study)
    print(f"study {spec.study}: {c['COMPLETE']} complete, {c['PRUNED']} pruned, {c['FAIL']} failed "
          f"(target {spec.n_target()}); report: zoo sweep report {spec.path}" + (f" --storage {opts['storage']}" if opts["storage"] else ""))
    try:
        best = study.best_trial
        print(f"best: trial {best.number} {spec.metric} = {best.value:.4f} {json.dumps(best.user_attrs.get('config', best.params))}")
    except ValueError:
        pass
    return 0


def _first_value(spec: Spec, key: str):
    p = spec.space[key]
    return p["choices"][0] if p["type"] == "categorical" else p["low"]


def run_workers(argv: list[str], storage_url: str, n: int, timeout: float | None = None) -> list[int]:
    """Run ``n`` worker processes (``python -m zoo sweep ... --worker i``) and wait for them."""
    base = [a for a in argv]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parent.parent), os.environ.get("PYTHONPATH", "")])}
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


def cmd_report(argv: list[str]) -> int:
    from zoo.cli import UsageError

    name, storage, size, study_opt = None, None, "smoke", None
    it = iter(argv)
    for a in it:
        if a in ("--storage", "--study") or a.startswith(("--storage=", "--study=")):
            key = a.split("=", 1)[0]
            val = a.split("=", 1)[1] if "=" in a else next(it, None)
            if val is None:
                raise UsageError(f"{key} needs a value")
            if key == "--storage":
                storage = val
            else:
                study_opt = val
        elif a.startswith("-"):
            raise UsageError(f"unknown option {a!r} for zoo sweep report")
        elif a.startswith("size="):
            size = a.split("=", 1)[1]
        elif name is None:
            name = a
        else:
            raise UsageError(f"unexpected argument {a!r}")
    if name is None:
        raise UsageError("zoo sweep report needs a study: zoo sweep report NAME_or_SPEC [--storage URL] [--study NAME]")
    try:
        spec = load_spec(_find_spec(name), size=size, study=study_opt)
    except FileNotFoundError:
        if storage is None:
            raise
        spec = None
    study_name = spec.study if spec else name
    root = spec.root if spec else Path("sweeps")
    url = storage or default_storage(root, study_name)
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.load_study(study_name=study_name, storage=open_storage(url))
    except KeyError:
        raise ConfigError("study", f"no study {study_name!r} in {url}") from None
    from zoo.sweep_report import write_report

    out = write_report(study, root / "reports" / study_name, spec)
    if spec is not None and spec.verb == "classify":
        from zoo.ortho.cli import classify_report_extras

        classify_report_extras(study, out.parent, spec)
    print(f"report: {out}")
    return 0
