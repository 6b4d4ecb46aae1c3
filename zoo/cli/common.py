"""What every verb of ``zoo`` shares: the :class:`Verb` record, config composition, run
directories, trainers, checkpoint loading, ``--help`` text and the one error path.

Overrides use Hydra's syntax (``model=ggcnn2 trainer.max_epochs=3 +foo=1``); ``--cfg job`` prints
the composed config and exits. A bad override, an unknown key or an out-of-range value is a
one-line error naming the key, with exit status 2 (:func:`run_verb`).
"""
from __future__ import annotations

import fcntl
import inspect
import os
import re
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from zoo.errors import ConfigError, DataError
from zoo.hparams import translate_overrides
from zoo.provenance import write as write_provenance

__all__ = ["CONFIG_DIR", "Verb", "UsageError", "run_verb", "error_line", "quiet_libraries", "compose", "compose_verb",
           "split_args", "instantiate", "check_target", "check_targets", "ALLOWED_TARGETS", "ALLOW_TARGETS_ENV", "print_cfg",
           "new_run_dir", "resolve_run", "write_run_config", "build_trainer", "RUN_LOCK", "RunLock", "lock_run", "is_inside",
           "check_new_run_dir", "claim_run_dir", "check_no_symlinks",
           "metrics_table", "scalar_metrics", "load_checkpoint", "check_checkpoint", "check_types", "Interrupted",
           "RESUME_ALLOWED", "RESUME_LOG", "run_dir_of", "run_config", "resume_changes", "record_resume", "apply_changes",
           "override_keys", "take_from_run", "verb_help", "config_keys", "check_output_path", "is_path_key",
           "quote_path_overrides", "PATH_KEYS"]

CONFIG_DIR = Path(os.environ.get("GRASPZOO_CONFIGS", Path(__file__).resolve().parents[2] / "configs"))


class UsageError(Exception):
    """A command-line mistake; printed as one line."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) that a verb stopped cleanly; the message says where and how to go on."""


@dataclass(frozen=True)
class Verb:
    """One ``zoo`` verb: what ``zoo --help`` lists, what ``zoo NAME --help`` prints, what runs.

    ``run`` takes the argument list after the verb and returns the exit status. ``config`` names
    ``configs/<config>.yaml``, whose keys (with their comments) ``zoo NAME --help`` lists;
    ``options`` documents verbs that take ``--options`` instead. ``subverbs`` maps a first
    word (``zoo plan report``) to its one-line help. ``trial`` is the verb's objective for
    ``zoo sweep`` specs with ``verb: NAME`` (a :class:`zoo.sweep.TrialRunner`), ``None`` if it
    cannot be swept.
    """

    name: str
    help: str
    run: Callable[[list[str]], int]
    usage: str = ""
    config: str | None = None
    options: str | Callable[[], str] = ""
    subverbs: dict = field(default_factory=dict)
    examples: tuple[str, ...] = ()
    trial: object | None = None


def error_line(verb: str, exc: BaseException) -> str:
    """``zoo VERB: error: MESSAGE`` on one line (a multi-line message is joined)."""
    text = " ".join(part.strip() for part in str(exc).splitlines() if part.strip()) or type(exc).__name__
    return f"zoo {verb}: error: {text}"


def run_verb(verb: Verb, argv: list[str]) -> int:
    """Run ``verb`` on ``argv``: the one place where a user's mistake (:class:`UsageError`,
    :class:`~zoo.errors.ConfigError`, :class:`~zoo.errors.DataError`, a missing file) becomes one
    line on stderr and exit status 2; Ctrl-C is status 130."""
    try:
        return int(verb.run(list(argv)) or 0)
    except (UsageError, ConfigError, DataError, FileNotFoundError) as exc:
        print(error_line(verb.name, exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"zoo {verb.name}: {str(exc) or 'interrupted'}", file=sys.stderr)
        return 130


def quiet_libraries() -> None:
    """Silence the Lightning warnings that do not concern a ``zoo`` user."""
    warnings.filterwarnings("ignore", message=r".*does not have many workers.*")
    warnings.filterwarnings("ignore", message=r".*number of training batches.*is smaller than the logging interval.*")
    warnings.filterwarnings("ignore", message=r".*Experiment logs directory .* exists and is not empty.*")
    warnings.filterwarnings("ignore", message=r".*Checkpoint directory .* exists and is not empty.*")
    warnings.filterwarnings("ignore", message=r".*GPU available but not used.*")
    warnings.filterwarnings("ignore", message=r".*treespec, LeafSpec.*")
    warnings.filterwarnings("ignore", category=UserWarning, module=r"lightning\.pytorch\.trainer\.connectors\.data_connector")
    import logging

    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.pytorch.accelerators.cuda", "lightning.fabric.utilities.seed"):
        logging.getLogger(name).setLevel(logging.WARNING)


# -- config composition ---------------------------------------------------------------------------
def hydra_message(exc: BaseException) -> str:
    """Condense a Hydra/OmegaConf error into one line that names the key."""
    text = str(exc).strip()
    cause = str(exc.__cause__ or "")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        return type(exc).__name__
    m = re.search(r"Could not override '([^']+)'", text)
    if m:
        key = m.group(1)
        if "not in struct" in cause or "To append" in text:
            return f"{key}: unknown config key (to add a new key use +{key}=...)"
        reason = cause.strip().splitlines()[0] if cause.strip() else lines[0]
        return f"{key}: {reason}"
    m = re.search(r"Could not find '([^']+)'", text)
    if m:
        group, _, choice = m.group(1).rpartition("/")
        options = re.search(r"Available options in '[^']+':(.*?)(Config search path|$)", text, re.S)
        avail = ", ".join(options.group(1).split()) if options else ""
        return f"{group or m.group(1)}: no config named {choice!r}" + (f"; available: {avail}" if avail else "")
    if type(exc).__name__ == "OverrideParseException":
        return f"bad override syntax: {lines[0]}"
    m = re.search(r"full_key: (\S+)", text)
    if m:
        return f"{m.group(1)}: {lines[0]}"
    return " ".join(lines[:2])


def compose(config_name: str, overrides: list[str]):
    """Compose ``configs/<config_name>.yaml`` with overrides; returns ``(cfg, choices)``."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf, open_dict

    if not CONFIG_DIR.is_dir():
        raise UsageError(f"config directory not found: {CONFIG_DIR} (set GRASPZOO_CONFIGS)")
    if config_name != "classify":      # the zoo models' flat keys of earlier versions -> their groups
        overrides = translate_overrides(list(overrides))
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    except Exception as exc:  # Hydra raises several types; all are user errors here
        raise UsageError(hydra_message(exc)) from None
    choices = dict(OmegaConf.to_container(cfg.hydra.runtime.choices)) if "hydra" in cfg else {}
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


# -- what a config may instantiate -----------------------------------------------------------------
#: ``(dotted prefix of a target, package its class must be defined in)``: GraspZoo's own classes and
#: the Lightning classes its configs name (the Trainer, callbacks, loggers)
ALLOWED_TARGETS: tuple[tuple[str, str], ...] = (
    ("zoo", "zoo"), ("datamodules", "datamodules"), ("lightning.pytorch.Trainer", "lightning.pytorch.trainer"),
    ("lightning.pytorch.callbacks", "lightning.pytorch.callbacks"), ("lightning.pytorch.loggers", "lightning.pytorch.loggers"))
#: comma-separated dotted names of more targets (``my_pkg`` allows ``my_pkg.MyCallback``), set by the user
ALLOW_TARGETS_ENV = "GRASPZOO_ALLOW_TARGETS"
_DOTTED = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def check_target(path, key: str) -> None:
    """Refuse, before anything is imported, a ``_target_`` that GraspZoo does not instantiate.

    A config (``configs/``, the command line, a run folder's ``config.yaml``) may name a class of
    :data:`ALLOWED_TARGETS` - one defined in ``zoo`` or ``datamodules``, Lightning's ``Trainer``,
    callbacks and loggers - or a name the user allows in the environment variable
    ``GRASPZOO_ALLOW_TARGETS`` (comma-separated; ``crash_callback`` allows ``crash_callback.X``).
    A name that reaches something imported into an allowed module from elsewhere
    (``zoo.cli.common.os.system``) is refused too. ``key`` is the config key, ``data._target_``.
    """
    if not isinstance(path, str) or not _DOTTED.fullmatch(path):
        raise ConfigError(key, f"must be the dotted name of a class, got {path!r}")
    extra = [e.strip() for e in os.environ.get(ALLOW_TARGETS_ENV, "").split(",") if e.strip()]
    rules = [(p, m, True) for p, m in ALLOWED_TARGETS if _under(path, p)]
    rules += [(e, e.split(".")[0], False) for e in extra if _under(path, e)]
    allowed = ", ".join(f"{p}.*" if p != "lightning.pytorch.Trainer" else p for p, _ in ALLOWED_TARGETS)
    if not rules:
        raise ConfigError(key, f"{path} is not a target GraspZoo instantiates (classes of {allowed}); to allow it, "
                               f"set {ALLOW_TARGETS_ENV}={path.rsplit('.', 1)[0] if '.' in path else path}")
    from hydra.utils import get_object

    try:
        obj = get_object(path)
    except Exception:
        return                  # not found: instantiation reports it, naming the key
    module = str(getattr(obj, "__module__", None) or "")
    for _, package, classes_only in rules:
        if _under(module, package) and (inspect.isclass(obj) or not classes_only):
            return
    what = f"a {'class' if inspect.isclass(obj) else type(obj).__name__} of {module or 'no module'}"
    raise ConfigError(key, f"{path} is {what}, not a class defined in {rules[0][1]}; GraspZoo instantiates only "
                           f"classes of {allowed} (to allow more, set {ALLOW_TARGETS_ENV})")


def check_targets(node, key: str = "", unresolved: bool = False) -> None:
    """:func:`check_target` for every ``_target_`` in a plain (container) config, nested ones included;
    ``unresolved``: the config's interpolations were left as written, and a ``${...}`` target is left
    to :func:`instantiate`, which resolves its node and checks it before instantiating."""
    if isinstance(node, list):
        for i, v in enumerate(node):
            check_targets(v, f"{key}[{i}]" if key else str(i), unresolved)
    elif isinstance(node, dict):
        if "_target_" in node and not (unresolved and "${" in str(node["_target_"])):
            check_target(node["_target_"], f"{key}._target_" if key else "_target_")
        for k, v in node.items():
            if k != "_target_":
                check_targets(v, f"{key}.{k}" if key else str(k), unresolved)


def instantiate(node, key: str, **kwargs):
    """``hydra.utils.instantiate`` of a config node whose every ``_target_`` is allowed (:func:`check_target`);
    the one place GraspZoo instantiates configs. Any failure becomes a ``ConfigError`` naming ``key``."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    try:
        plain = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
    except Exception as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(key, msg) from None
    check_targets(plain, key)
    try:
        return instantiate(node, **kwargs)
    except Exception as exc:
        cause = exc
        while cause.__cause__ is not None:
            cause = cause.__cause__
        if isinstance(cause, ConfigError):
            raise cause from None
        msg = str(cause).strip().splitlines()[0] if str(cause).strip() else type(cause).__name__
        raise ConfigError(key, msg) from None


def print_cfg(cfg) -> None:
    """Print a composed config as YAML (``--cfg job``)."""
    from omegaconf import OmegaConf

    print(OmegaConf.to_yaml(cfg), end="")


def split_args(argv: list[str]) -> tuple[list[str], bool]:
    """Arguments -> ``(overrides, show)``; ``show`` is true for ``--cfg job``."""
    overrides, show = [], False
    it = iter(argv)
    for a in it:
        if a == "--cfg":
            what = next(it, None)
            if what != "job":
                raise UsageError("--cfg takes 'job'")
            show = True
        elif a.startswith("--cfg="):
            if a.split("=", 1)[1] != "job":
                raise UsageError("--cfg takes 'job'")
            show = True
        elif a.startswith("-"):
            raise UsageError(f"unknown option {a!r} (overrides are key=value)")
        else:
            overrides.append(a)
    return overrides, show


# -- run directories --------------------------------------------------------------------------------
def is_inside(path, root) -> bool:
    """Whether ``path`` is ``root`` or below it, ``..`` and absolute parts taken into account (by name, as
    written: a symbolic link the user made inside ``root`` is theirs to make)."""
    root = os.path.normpath(os.path.abspath(str(root)))
    path = os.path.normpath(os.path.abspath(str(path)))
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def new_run_dir(root: Path, name: str, suffix: str = "", key: str = "name") -> Path:
    """A fresh ``<root>/<name>/<timestamp><suffix>`` (``-1``, ``-2``, ... if taken); not created.

    ``name`` must keep the folder inside ``root``: ``../x`` or an absolute path is a ``ConfigError(key, ...)``."""
    stamp = time.strftime("%Y%m%d-%H%M%S") + suffix
    path = Path(root) / str(name) / stamp
    if not is_inside(path, root):
        raise ConfigError(key, f"{name!r} would put the run folder at {os.path.normpath(os.path.abspath(path))}, outside "
                               f"runs_root {root}; give a name of folders below it (no '..', not absolute)")
    k = 1
    while path.exists():
        path = Path(root) / str(name) / f"{stamp}-{k}"
        k += 1
    return path


RUN_LOCK = ".zoo.lock"          #: the lock file of a run folder while a process writes it


class RunLock:
    """An exclusive ``fcntl.flock`` on ``RUN/.zoo.lock`` held while this process writes the run folder.

    The kernel releases it when the process ends, however it ends, so the lock of a killed run never
    blocks the next one; the file itself stays (it holds the pid of the last writer)."""

    def __init__(self, fd: int, path: Path):
        self.fd, self.path = fd, path

    def release(self) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_run(run_dir, key: str = "run_dir") -> RunLock:
    """Create ``run_dir`` if needed and lock it (:class:`RunLock`); a folder another live process holds is
    a ``ConfigError(key, ...)`` naming that process."""
    run = Path(str(run_dir))
    run.mkdir(parents=True, exist_ok=True)
    path = run / RUN_LOCK
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o644)
    except OSError as exc:
        raise ConfigError(key, f"cannot lock {path}: {exc.strerror or exc}"
                               + (" (a symbolic link)" if path.is_symlink() else "")) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.read(fd, 64).decode(errors="replace").strip()
        os.close(fd)
        raise ConfigError(key, f"{run} is being written by another zoo process (pid {holder or '?'}, lock {path}); "
                               f"wait for it to finish, or choose another folder") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return RunLock(fd, path)


def check_new_run_dir(run_dir, key: str = "run_dir", verb: str = "fit") -> None:
    """Refuse a run folder that already holds something (a finished or running run): ``zoo VERB`` writes only
    new folders; ``zoo fit resume=RUN`` continues a run. Nothing is created."""
    run = Path(str(run_dir))
    if run.is_symlink() and not run.exists():
        raise ConfigError(key, f"{run} is a broken symbolic link")
    if run.exists() and not run.is_dir():
        raise ConfigError(key, f"{run} is a file, not a folder")
    if not run.is_dir():
        return
    held = sorted(p.name for p in run.iterdir() if p.name != RUN_LOCK)
    if held:
        shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
        how = (f"continue that run with zoo fit resume={run}, or choose another {key}"
               if verb == "fit" and (run / "config.yaml").is_file() else f"choose another {key} (or remove that folder)")
        raise ConfigError(key, f"{run} already holds {shown}: zoo {verb} writes a new run folder; {how}")


def claim_run_dir(run_dir, key: str = "run_dir", verb: str = "fit") -> RunLock:
    """A new run folder for ``zoo VERB``: created and locked (:func:`lock_run`), refused if it holds
    anything (:func:`check_new_run_dir`, checked again once locked: of two processes given one folder,
    one runs and the other is refused)."""
    check_new_run_dir(run_dir, key, verb)
    lock = lock_run(run_dir, key)
    try:
        check_new_run_dir(run_dir, key, verb)
    except ConfigError:
        lock.release()
        raise
    return lock


#: what a start writes before training: a run folder holding only these (and empty folders) has no results
START_FILES = frozenset({RUN_LOCK, "config.yaml", "provenance.json", "provenance.diff"})


def missing_folder(path) -> Path | None:
    """The outermost folder of ``path`` (itself included) that does not exist yet, or ``None``: what
    creating ``path`` with its parents creates."""
    p, top = Path(str(path)), None
    while not p.exists() and not p.is_symlink() and p != p.parent:
        top, p = p, p.parent
    return top


def discard_failed_start(run_dir, created: Path | None, lock: "RunLock | None" = None) -> bool:
    """Undo a new run's start that failed before writing anything but its start files (:data:`START_FILES`:
    config and provenance; a missing GPU or logger library fails there), so that the same command runs
    again once fixed; returns whether it was undone. The folder goes with the empty parents it made when
    this process created it (``created``: :func:`missing_folder` before the start, the run folder or an
    ancestor); a folder that was there (empty: a new run's folder) keeps only its lock file. A folder
    holding anything else (a checkpoint, a log) is left as it is. ``lock`` (held on the folder) is
    released once the start files are gone."""
    run = Path(str(run_dir))
    if not run.is_dir() or run.is_symlink() or (created is not None and not is_inside(run, created)):
        return False
    files, folders = [], []
    for folder, dirs, names in os.walk(run):
        for name in dirs:
            p = Path(folder) / name
            if p.is_symlink():
                return False
            folders.append(p)
        for name in names:
            p = Path(folder) / name
            if Path(folder) != run or name not in START_FILES or p.is_symlink():
                return False
            files.append(p)
    for p in files:
        if p.name != RUN_LOCK:
            p.unlink()
    if lock is not None:
        lock.release()
    if created is None:
        return True
    for p in files:
        if p.name == RUN_LOCK:
            p.unlink(missing_ok=True)
    try:
        for p in sorted(folders, key=lambda f: len(f.parts), reverse=True):
            p.rmdir()
        p = run
        while True:
            p.rmdir()
            if p == created or not is_inside(p.parent, created):
                break
            p = p.parent
    except OSError:         # something appeared meanwhile (another process's file): leave it
        pass
    return True


def check_no_symlinks(run_dir, key: str) -> None:
    """Refuse a run folder with a symbolic link inside it (zoo would write through it, outside the folder)."""
    run = Path(str(run_dir))
    for folder, dirs, files in os.walk(run):
        for name in sorted(dirs + files):
            p = Path(folder) / name
            if p.is_symlink():
                raise ConfigError(key, f"{p} is a symbolic link (to {os.readlink(p)}); zoo does not write through links "
                                       f"in a run folder: replace it by the file or folder itself")


def resolve_run(cfg, choices: dict, verb: str) -> Path:
    """Fill in ``cfg.name`` and ``cfg.run_dir`` (nothing is created yet)."""
    from omegaconf import open_dict

    with open_dict(cfg):
        cfg.name = cfg.name or choices.get("model") or "run"
        if cfg.run_dir is None:
            resume = Path(cfg.ckpt_path) if (verb == "fit" and cfg.get("ckpt_path")) else None
            if resume is not None and (resume.parent.parent / "config.yaml").is_file():
                cfg.run_dir = str(resume.parent.parent)
            else:
                check_output_path(cfg.runs_root, "runs_root", directory=True)    # an unwritable root names the key
                cfg.run_dir = str(new_run_dir(Path(cfg.runs_root), cfg.name, "-test" if verb == "test" else ""))
        else:
            check_output_path(cfg.run_dir, "run_dir", directory=True)
    return Path(cfg.run_dir)


def write_run_config(cfg, verb: str) -> None:
    """Create the run directory and save the resolved config (after the config has been validated)."""
    from omegaconf import OmegaConf

    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / ("config.yaml" if verb == "fit" else f"{verb}_config.yaml")
    if path.is_symlink():
        raise ConfigError("run_dir", f"{path} is a symbolic link; zoo does not write through links in a run folder")
    path.write_text(OmegaConf.to_yaml(cfg, resolve=True))
    write_provenance(run_dir, verb)         # provenance.json: the code, libraries and machine of the run


def build_trainer(cfg, extra_callbacks: list | None = None):
    """The Lightning ``Trainer`` of a composed ``fit`` config (callbacks, loggers, run directory)."""
    callbacks = [instantiate(c, f"callbacks.{k}") for k, c in cfg.callbacks.items() if c is not None]
    callbacks += list(extra_callbacks or [])
    loggers = [instantiate(c, f"logger.{k}") for k, c in cfg.logger.items() if c is not None]
    if cfg.get("matmul_precision"):
        import torch

        torch.set_float32_matmul_precision(cfg.matmul_precision)
    return instantiate(cfg.trainer, "trainer", callbacks=callbacks, logger=loggers or False, default_root_dir=cfg.run_dir)


def metrics_table(title: str, metrics: dict) -> None:
    """Print ``metrics`` as a rich table."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k in sorted(metrics):
        table.add_row(k, f"{metrics[k]:.4f}")
    Console(stderr=False).print(table)


def scalar_metrics(trainer, prefix: str) -> dict:
    """The trainer's scalar ``callback_metrics`` whose names start with ``prefix``, as floats."""
    return {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(prefix) and getattr(v, "numel", lambda: 1)() == 1}


# -- verbs ------------------------------------------------------------------------------------------
def compose_verb(argv: list[str], config_name: str):
    """Overrides -> ``(cfg, choices, overrides)``; ``None`` for cfg when ``--cfg job`` printed it."""
    overrides, show = split_args(argv)
    cfg, choices = compose(config_name, overrides)
    if show:
        print_cfg(cfg)
        return None, choices, overrides
    return cfg, choices, overrides


# -- checkpoints -------------------------------------------------------------------------------------
def load_checkpoint(path, thread: str | None, verb: str, device: str = "cpu", key: str = "ckpt"):
    """Load a zoo checkpoint for ``zoo VERB``; with ``thread`` (``planar``, ``tog``) the model must be of it.

    Every failure is a ``ConfigError(key, ...)`` naming the file and the reason
    (:func:`zoo.registry.load`): not found, empty, truncated, not a checkpoint, not a GraspZoo
    checkpoint, or a model of another thread and the verbs that take it.
    """
    from zoo.errors import CheckpointError
    from zoo.registry import load

    try:
        return load(Path(str(path)), map_location=device, thread=thread, verb=verb)
    except CheckpointError as exc:
        raise ConfigError(key, str(exc)) from None


def check_checkpoint(path, thread: str | None, verb: str, key: str = "ckpt") -> str:
    """Check, without loading the weights, that ``path`` is a zoo checkpoint of ``thread`` for ``zoo VERB``;
    returns its model's name. Failures are a ``ConfigError(key, ...)`` as :func:`load_checkpoint`'s."""
    from zoo.errors import CheckpointError
    from zoo.registry import THREAD_VERBS, get, read_checkpoint

    try:
        name = read_checkpoint(Path(str(path)))["zoo_model"]
    except CheckpointError as exc:
        raise ConfigError(key, str(exc)) from None
    got = get(name).thread
    if thread is not None and got != thread:
        takes = ", ".join(f"zoo {v}" for v in THREAD_VERBS.get(got, ()))
        raise ConfigError(key, f"{path}: a {name} checkpoint (a {got} model); zoo {verb} needs a {thread} model; "
                               f"{name} checkpoints are for: {takes}")
    return name


def check_types(cfg) -> None:
    """Type-check a composed config against the constructors of its ``_target_`` nodes
    (:func:`zoo.typecheck.check_config_types`) before anything is instantiated; a
    ``ConfigError`` names the key (``data.batch_size: must be an integer, got 1.5``)."""
    from omegaconf import OmegaConf

    from zoo.typecheck import check_config_types

    try:
        plain, unresolved = OmegaConf.to_container(cfg, resolve=True), False
    except Exception:           # an interpolation that does not resolve: reported where it is used
        plain, unresolved = OmegaConf.to_container(cfg, resolve=False), True
    check_targets(plain, unresolved=unresolved)        # before check_config_types imports any target's module
    check_config_types(plain)


# -- run directories: what a resume restores and may change, what zoo test takes -----------------------
# Run directories of ``zoo fit``: the configuration a run was trained with, and what a resume may change.
#
# A run directory holds ``config.yaml`` (the resolved config it was started with, never rewritten),
# ``checkpoints/`` and, once it has been resumed with an allowed change, ``resume_overrides.yaml``
# (one entry per resume: when, from which checkpoint, and each key changed with its old and new
# value). :func:`run_config` is ``config.yaml`` with those changes applied in order: the config the
# run trains with now, which a resume restores and which ``zoo test`` reads its model and data from.
#
# A resume continues the run's own config; a command-line value that differs from it is refused
# unless its key is in :data:`RESUME_ALLOWED` (keys that extend training or do not change what is
# computed). :func:`resume_changes` finds what the command line changed by composing it twice,
# with and without the user's overrides, so group choices (``model=``, ``experiment=``), ``+key=``
# and ``~key`` count as well as plain ``key=value``.

#: Keys a resume may change: ``trainer.max_epochs`` / ``trainer.max_steps`` extend training;
#: ``data.num_workers`` does not change what is trained (the sampler draws every random number in
#: the main process, see ``datamodules/loaders.py``); ``runs_root`` has no effect on a resume;
#: ``model.fast_train`` picks how the same function and gradients are computed (``zoo/planar/fast_train.py``).
RESUME_ALLOWED: tuple[str, ...] = ("trainer.max_epochs", "trainer.max_steps", "data.num_workers", "runs_root",
                                   "model.fast_train")
RESUME_LOG = "resume_overrides.yaml"
#: keys that name the run and the checkpoint rather than what is trained
_OWN_KEYS = ("run_dir", "ckpt_path", "resume", "ckpt", "name")


def run_dir_of(ckpt) -> Path | None:
    """The run directory of a checkpoint ``RUN/checkpoints/X.ckpt`` (``RUN`` holds ``config.yaml``), else ``None``."""
    p = Path(str(ckpt))
    run = p.parent.parent
    return run if p.parent.name == "checkpoints" and (run / "config.yaml").is_file() else None


def relocate(node, old: str, new: str):
    """Replace the path prefix ``old`` by ``new`` in every string of a plain dict/list (a moved run)."""
    if isinstance(node, dict):
        return {k: relocate(v, old, new) for k, v in node.items()}
    if isinstance(node, list):
        return [relocate(v, old, new) for v in node]
    if isinstance(node, str) and old and (node == old or node.startswith(old.rstrip("/") + "/")):
        return new + node[len(old.rstrip("/")):] if node != old else new
    return node


def _load_yaml(path: Path, what: str):
    from omegaconf import OmegaConf

    try:
        return OmegaConf.load(path)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(what, f"{path}: not a readable YAML file ({first})") from None


def run_config(run_dir):
    """The config ``run_dir`` trains with: its ``config.yaml`` plus the changes of its earlier resumes,
    paths re-pointed to where the run is now (a moved or copied run). A ``DictConfig``."""
    from omegaconf import OmegaConf

    run = Path(str(run_dir))
    cfg = _load_yaml(run / "config.yaml", "run_dir")
    for entry in _resume_entries(run):
        apply_changes(cfg, {k: v[1] for k, v in (entry.get("changed") or {}).items()})
    old = cfg.get("run_dir")
    if old and Path(str(old)).resolve() != run.resolve():
        cfg = OmegaConf.create(relocate(OmegaConf.to_container(cfg), str(old), str(run)))
    cfg.run_dir = str(run)
    return cfg


def _resume_entries(run: Path) -> list:
    from omegaconf import OmegaConf

    log = run / RESUME_LOG
    if not log.is_file():
        return []
    entries = OmegaConf.to_container(_load_yaml(log, "resume"))
    return list(entries or [])


def apply_changes(cfg, changes: dict) -> None:
    """Set each dotted ``key: value`` of ``changes`` in the ``DictConfig`` ``cfg``."""
    from omegaconf import OmegaConf, open_dict

    with open_dict(cfg):
        for key, value in changes.items():
            OmegaConf.update(cfg, key, value, merge=False, force_add=True)


_MISSING = object()


def flat(cfg, prefix: str = "") -> dict:
    """``{dotted key: value}`` of a config's leaves (lists are leaves), resolved where they resolve."""
    from omegaconf import DictConfig, OmegaConf

    out = {}
    keys = cfg.keys() if isinstance(cfg, DictConfig) else []
    for k in keys:
        key = f"{prefix}{k}"
        try:
            v = cfg[k]
        except Exception:                   # an interpolation that does not resolve here
            v = OmegaConf.to_container(cfg, resolve=False).get(k)
        if isinstance(v, DictConfig):
            out.update(flat(v, key + "."))
            if not len(v):
                out[key] = {}
        else:
            try:
                out[key] = OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v
            except Exception:
                out[key] = OmegaConf.to_container(v, resolve=False)
    return out


def resume_changes(given, defaults, run_cfg, named: list[str] = ()) -> tuple[dict, list[str]]:
    """What a resume's command line changes in the run's config.

    ``given`` is the config composed with the user's overrides, ``defaults`` the same with none of
    them (both with the same ``run_dir`` / ``ckpt_path``), ``run_cfg`` the run's :func:`run_config`.
    A key the command line set (``given`` differs from ``defaults`` there) to a value other than
    the run's is a change, as is any key under ``named`` (the keys and groups the overrides name:
    a value given equal to the default is still given). Returns ``(allowed, refused)``: ``{key: (run's value, new value)}`` for
    the keys of :data:`RESUME_ALLOWED`, and the other changed keys, in order.
    """
    g, d, r = flat(given), flat(defaults), flat(run_cfg)
    allowed, refused = {}, []
    for key in list(g) + [k for k in d if k not in g]:
        if key.split(".")[0] in _OWN_KEYS:
            continue
        new, default, old = g.get(key, _MISSING), d.get(key, _MISSING), r.get(key, _MISSING)
        given_here = new != default or any(key == n or key.startswith(n + ".") for n in named)
        if not given_here or new == old:
            continue                                    # not set by the command line, or set to the run's value
        if key in RESUME_ALLOWED and new is not _MISSING:
            allowed[key] = (None if old is _MISSING else old, new)
        else:
            refused.append(key)
    return allowed, refused


def describe(value) -> str:
    return "(absent)" if value is _MISSING else repr(value)


def record_resume(run_dir, ckpt, changed: dict) -> Path:
    """Append one entry to ``RUN/resume_overrides.yaml``: time, checkpoint, ``{key: [old, new]}``."""
    from omegaconf import OmegaConf

    run = Path(str(run_dir))
    entries = _resume_entries(run)
    entries.append({"time": time.strftime("%Y-%m-%d %H:%M:%S"), "ckpt": str(ckpt),
                    "changed": {k: [old, new] for k, (old, new) in changed.items()}})
    path = run / RESUME_LOG
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(OmegaConf.to_yaml(OmegaConf.create(entries)))
    tmp.replace(path)
    return path


def override_keys(overrides: list[str]) -> list[str]:
    """The keys (or config groups) that command-line overrides name: ``+a.b=1`` -> ``a.b``, ``~x`` -> ``x``."""
    return [o.lstrip("+~").split("=", 1)[0].split("@", 1)[0] for o in overrides]


def _short(data) -> str:
    target = str(data.get("_target_", "?")).rsplit(".", 1)[-1]
    return f"{data.get('source', '?')} ({target})"


_DATA_SHOWN = ("image_size", "input", "split", "fold", "seed")


def _nested(tree: dict, dotted: str):
    """``tree["a"]["b"]`` for ``"a.b"``, or ``_MISSING``."""
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


def take_from_run(cfg, ckpt, overrides: list[str], verb: str = "test") -> str:
    """Make a composed ``fit`` config evaluate ``ckpt`` as it was trained; returns the line saying what was taken.

    The model is the checkpoint's: its run's ``model`` node (``RUN/config.yaml`` beside
    ``RUN/checkpoints/``) or, for a bare checkpoint, its stored hyper-parameters. ``model=`` naming
    another model, or a ``model.KEY=`` that differs from the trained value, is a ``ConfigError``;
    ``model.decoding.*`` (how maps become grasps: threshold, smoothing, suppression window) may be
    given, and applies.
    The data configuration is the run's (image size, input, split and its seed, data group) with
    the command line's ``data.KEY=`` values on top; ``data=`` (or ``experiment=``) naming another
    DataModule or source uses that one, at the run's image size and input unless they are given.
    """
    from omegaconf import OmegaConf, open_dict

    from zoo.errors import CheckpointError
    from zoo.registry import get, read_checkpoint
    from zoo.typecheck import _target

    try:
        raw = read_checkpoint(ckpt)
    except CheckpointError as exc:
        raise ConfigError("ckpt", str(exc)) from None
    name = raw["zoo_model"]
    cls = get(name)
    keys = override_keys(overrides)
    run = run_dir_of(ckpt)
    if run is not None:
        own = run_config(run)
        model = OmegaConf.to_container(own.model, resolve=False)
    else:
        own = None
        model = {"_target_": f"{cls.__module__}.{cls.__name__}", **dict(raw.get("hyper_parameters") or {})}
    trained = {k: v for k, v in model.items() if not str(k).startswith("_")}
    del raw
    if "model" in keys or "experiment" in keys:
        target = _target(str(cfg.model.get("_target_", ""))) if cfg.get("model") else None
        if target is not None and target is not cls:
            given = next((o.split("=", 1)[1] for o in overrides if override_keys([o])[0] == "model"), cfg.model._target_)
            raise ConfigError("model", f"{ckpt} holds a {name} model, not {given}: zoo {verb} takes the model from the "
                                       f"checkpoint (leave out model=)")
    decoding = {}
    for key in keys:
        if key.startswith("model."):
            sub = key[len("model."):]
            new = OmegaConf.select(cfg, key, default=None, throw_on_resolution_failure=False)
            # how maps become grasps, and which path computes the same network: not trained settings
            if sub.startswith("decoding.") or sub == "fast_train":
                decoding[sub] = new
                continue
            old = _nested(trained, sub)
            if old is _MISSING or old != new:
                raise ConfigError(key, f"zoo {verb} evaluates the checkpoint's {name} as trained "
                                       f"({sub}={'(absent)' if old is _MISSING else repr(old)}); leave out {key}= "
                                       f"(model.decoding.* may change)")
    explicit = {k for k in keys if k.startswith("data.")}
    told = "data" in keys or "experiment" in keys
    with open_dict(cfg):
        cfg.model = OmegaConf.create(model)
        for sub, value in decoding.items():
            OmegaConf.update(cfg.model, sub, value, force_add=True)
        if own is None:
            mode = trained.get("input_mode")
            if mode and "data.input" not in explicit and "input" in cfg.data:
                cfg.data.input = mode
            return (f"zoo {verb}: {ckpt} is not in a run directory (no config.yaml two levels up): model {name} from the "
                    f"checkpoint's hyper-parameters, data {_short(cfg.data)} from the command line")
        ran = own.data
        same = all(str(cfg.data.get(k)) == str(ran.get(k)) for k in ("_target_", "source"))
        if told and not same:
            carried = {k: ran[k] for k in ("image_size", "input") if k in ran and k in cfg.data and f"data.{k}" not in explicit}
            for k, v in carried.items():
                cfg.data[k] = v
            shown = ", ".join(f"{k}={v}" for k, v in carried.items())
            return (f"zoo {verb}: model {name} from {run / 'config.yaml'}; data {_short(cfg.data)} from the command line"
                    + (f", at the training {shown}" if shown else ""))
        data = OmegaConf.create(OmegaConf.to_container(ran, resolve=False))
        for key in sorted(explicit):
            value = OmegaConf.select(cfg, key, default=_MISSING, throw_on_resolution_failure=False)
            sub = key[len("data."):]
            if value is _MISSING:
                parent, _, leaf = sub.rpartition(".")
                node = OmegaConf.select(data, parent) if parent else data
                if node is not None and leaf in node:
                    del node[leaf]
            else:
                OmegaConf.update(data, sub, value, merge=False, force_add=True)
        if "run_dir" in data:
            data.run_dir = "${run_dir}"          # files of the data module (split.json) go to this run
        cfg.data = data
        if own.get("monitor") is not None:
            cfg.monitor = own.monitor
    shown = ", ".join(f"{k}={data[k]}" + ("" if f"data.{k}" not in explicit else " (given)") for k in _DATA_SHOWN if k in data)
    given = sorted(k for k in explicit if k[len("data."):] not in _DATA_SHOWN)
    return (f"zoo {verb}: model {name} and data {_short(data)} from {run / 'config.yaml'}: {shown}"
            + (f"; {', '.join(given)} from the command line" if given else ""))


# -- help ---------------------------------------------------------------------------------------------
def config_keys(config_name: str) -> tuple[list[tuple[str, str, str]], list[tuple[str, str, list[str]]]]:
    """The documented keys of ``configs/<config_name>.yaml``, read from the file itself (no Hydra).

    Returns ``(keys, groups)``: ``keys`` are ``(dotted key, default, comment)`` of the top level
    and one level of nesting; ``groups`` are ``(group, default choice, available choices)`` of its
    ``defaults:`` list.
    """
    path = CONFIG_DIR / f"{config_name}.yaml"
    keys: list[list[str]] = []
    groups: list[tuple[str, str, list[str]]] = []
    parent, in_defaults, comment_col = None, False, None
    for raw in path.read_text().splitlines():
        line = raw.rstrip()
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if not stripped:
            continue
        if stripped.startswith("#"):
            if keys and comment_col is not None and indent >= comment_col and keys[-1][2]:
                keys[-1][2] += " " + stripped.lstrip("#").strip()       # a comment continued on the next line
            continue
        comment_col = None
        if in_defaults and indent > 0 and stripped.startswith("- "):
            entry = stripped[2:].split("#")[0].strip()
            if ":" in entry:
                group, choice = (x.strip() for x in entry.split(":", 1))
                folder = CONFIG_DIR / group.split("@")[0].lstrip("/")
                options = sorted(f.stem for f in folder.glob("*.yaml")) if folder.is_dir() else []
                groups.append((group, choice, options))
            continue
        m = re.match(r"([A-Za-z_][\w]*):\s*(.*)$", stripped)
        if m is None:
            continue
        name, value = m.group(1), m.group(2)
        value, _, comment = value.partition("#")
        if indent == 0:
            in_defaults = name == "defaults"
            parent = name if not value.strip() else None
            if in_defaults:
                continue
            dotted = name
        elif parent is not None and indent <= 2:
            dotted = f"{parent}.{name}"
        else:
            continue
        keys.append([dotted, value.strip(), comment.strip()])
        if comment.strip():
            comment_col = raw.index("#")
    return [tuple(k) for k in keys], groups


def verb_help(verb: Verb) -> str:
    """``zoo NAME --help``: usage, one-line help, sub-verbs, the verb's keys or options, examples."""
    lines = [f"usage: {verb.usage or f'zoo {verb.name} [--cfg job] [KEY=VALUE ...]'}", "", verb.help]
    if verb.subverbs:
        lines += ["", "sub-verbs:"] + [f"  zoo {verb.name} {k:<10} {v}" for k, v in verb.subverbs.items()]
    options = verb.options() if callable(verb.options) else verb.options
    if options:
        lines += ["", options.rstrip("\n")]
    if verb.config:
        keys, groups = config_keys(verb.config)
        if groups:
            lines += ["", f"config groups (GROUP=CHOICE; configs/<group>/):"]
            for group, choice, options_ in groups:
                avail = f"  [{', '.join(options_)}]" if options_ else ""
                lines.append(f"  {group}={choice}{avail}")
        if keys:
            width = min(28, max(len(k) + len(v) + 1 for k, v, _ in keys))
            lines += ["", f"keys (KEY=VALUE; defaults from configs/{verb.config}.yaml):"]
            for key, value, comment in keys:
                if not value and not comment:
                    continue                    # a mapping without a comment: its keys follow
                shown = f"{key}={value}" if value else f"{key}.*"
                lines.append(f"  {shown:<{width}}  {comment}".rstrip())
        lines += ["", f"Overrides are Hydra syntax; `zoo {verb.name} --cfg job` prints the whole composed config."]
    if verb.examples:
        lines += ["", "examples:"] + [f"  {e}" for e in verb.examples]
    return "\n".join(lines)


# -- destinations ------------------------------------------------------------------------------------
def check_output_path(path, key: str, suffixes: tuple[str, ...] | None = None, directory: bool = False) -> Path:
    """Check, before any work, that ``zoo`` can write ``path`` (the value of config key ``key``); returns it.

    A file destination must not be a directory, must end in one of ``suffixes`` when they are given
    (lower-case, with the dot), and must be writable: an existing file opens for appending (nothing is
    changed), otherwise a scratch file is created and removed in the nearest folder that exists (the
    missing folders below it are made by the writer) - so a read-only file system or an immutable
    folder is found even for root. ``directory=True``: a folder destination, which must not be a file
    and whose nearest existing folder must be writable. Every failure is ``ConfigError(key, ...)``
    naming the path and the reason.
    """
    import tempfile

    if path is None or not str(path).strip():
        raise ConfigError(key, "needs a path")
    p = Path(str(path)).expanduser()
    if directory:
        if p.exists() and not p.is_dir():
            raise ConfigError(key, f"{p} is a file; expected a folder")
    else:
        if p.is_dir():
            want = f" ending in {', '.join(suffixes)}" if suffixes else ""
            raise ConfigError(key, f"{p} is a directory; expected a file name{want}")
        if suffixes and p.suffix.lower() not in suffixes:
            got = f"{p.suffix!r}" if p.suffix else "no extension"
            raise ConfigError(key, f"{p} has {got}; expected a file ending in {', '.join(suffixes)}")
        if p.exists():
            try:
                open(p, "ab").close()
            except OSError as exc:
                raise ConfigError(key, f"cannot write {p}: {exc.strerror or exc}") from None
            return p
    folder = p if directory else p.parent
    folder = folder if str(folder) else Path(".")
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ConfigError(key, f"cannot create {p}: {folder} is a file, not a folder")
    try:
        tempfile.TemporaryFile(dir=folder, prefix=".zoo-write-check-").close()
    except OSError as exc:
        raise ConfigError(key, f"cannot write {p}: folder {folder} is not writable ({exc.strerror or exc})") from None
    return p


# -- path values on the command line -----------------------------------------------------------------
PATH_KEYS = ("input", "output", "rgb", "ckpt", "ckpt_path", "resume", "out", "results", "run_dir", "runs_root",
             "jacquard_output")
PATH_LEAVES = ("root", "dirpath", "save_dir")      # data.root, objects.root, data.taskgrasp.root, ...
_PLAIN = re.compile(r"[\w/.\-:~+@%*?]*", re.ASCII)  # what Hydra reads unquoted exactly as typed


def is_path_key(key: str) -> bool:
    """Whether the config key ``key`` (``+``/``~`` prefixes allowed) holds a file or folder path."""
    bare = key.lstrip("+~")
    return bare in PATH_KEYS or bare.rsplit(".", 1)[-1] in PATH_LEAVES


def quote_path_overrides(argv: list[str]) -> list[str]:
    """Make ``key=value`` arguments with spaces, non-ASCII or other special characters readable by Hydra.

    The value of a path key (:func:`is_path_key`) is quoted for Hydra (``input=/data/my scans/é.tiff``
    works unquoted); a value already quoted, or holding an interpolation ``${...}``, is left as it is.
    Any other ``key=value`` that Hydra cannot read is refused with a :class:`UsageError` that says
    how to quote it. Arguments without ``=`` and options are passed through.
    """
    from zoo.sweep.spec import hydra_quote

    out = []
    for arg in argv:
        key, eq, value = arg.partition("=")
        if not eq or arg.startswith("-") or not key or _PLAIN.fullmatch(value) or value[:1] in ("'", '"') or "${" in value:
            out.append(arg)
        elif is_path_key(key):
            out.append(f"{key}={hydra_quote(value)}")
        else:
            _check_override_syntax(key, value, arg)
            out.append(arg)
    return out


def _check_override_syntax(key: str, value: str, arg: str) -> None:
    """A :class:`UsageError` saying how to quote ``value`` when Hydra cannot read ``key=value``."""
    if value[:1] in ("[", "{"):
        return                  # a list or mapping: Hydra's own error names what is wrong in it
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        OverridesParser.create().parse_override(arg)
    except Exception as exc:
        from zoo.sweep.spec import hydra_quote

        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        quoted = f"{key}={hydra_quote(value)}"
        raise UsageError(f"{key}: Hydra cannot read the value {value!r} ({reason}); quote it for Hydra: {quoted} "
                         f"(in a shell: \"{quoted}\")") from None
