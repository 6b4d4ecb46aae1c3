"""Run folders: where a run writes, the lock it holds while it writes, and the checks on output paths.

A run folder ``<runs_root>/<name>/<timestamp>`` (:func:`new_run_dir`, :func:`resolve_run`) holds the
config it ran with (``config.yaml`` for ``zoo fit``, ``<verb>_config.yaml`` otherwise:
:func:`write_run_config`), ``provenance.json`` and what the verb writes. While a process writes it, it
holds an exclusive lock on ``RUN/.zoo.lock`` (:func:`lock_run`); a new run takes only a folder that
holds nothing (:func:`claim_run_dir`), and a start that failed before writing results leaves no folder
behind (:func:`discard_failed_start`). Every refusal is a ``ConfigError`` naming the config key.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
import time
from pathlib import Path

from zoo.errors import ConfigError
from zoo.provenance import write as write_provenance

__all__ = ["is_inside", "new_run_dir", "resolve_run", "write_run_config", "RUN_LOCK", "RunLock", "lock_run",
           "check_new_run_dir", "claim_run_dir", "START_FILES", "missing_folder", "discard_failed_start",
           "check_no_symlinks", "run_dir_of", "check_output_path"]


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


# -- locks and new folders ----------------------------------------------------------------------------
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


def run_dir_of(ckpt) -> Path | None:
    """The run directory of a checkpoint ``RUN/checkpoints/X.ckpt`` (``RUN`` holds ``config.yaml``), else ``None``."""
    p = Path(str(ckpt))
    run = p.parent.parent
    return run if p.parent.name == "checkpoints" and (run / "config.yaml").is_file() else None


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
