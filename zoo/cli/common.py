"""What every verb of ``zoo`` shares: the :class:`Verb` record, config composition, run
directories, trainers, checkpoint loading, ``--help`` text and the one error path.

Overrides use Hydra's syntax (``model=ggcnn2 trainer.max_epochs=3 +foo=1``); ``--cfg job`` prints
the composed config and exits. A bad override, an unknown key or an out-of-range value is a
one-line error naming the key, with exit status 2 (:func:`run_verb`).
"""
from __future__ import annotations

import os
import re
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from zoo.errors import ConfigError, DataError

__all__ = ["CONFIG_DIR", "Verb", "UsageError", "run_verb", "error_line", "quiet_libraries", "compose", "compose_verb",
           "split_args", "instantiate", "print_cfg", "new_run_dir", "resolve_run", "write_run_config", "build_trainer",
           "metrics_table", "scalar_metrics", "load_checkpoint", "check_checkpoint", "check_types", "Interrupted", "verb_help", "config_keys"]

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


def instantiate(node, key: str, **kwargs):
    """``hydra.utils.instantiate``; any failure becomes a ``ConfigError`` naming ``key``."""
    from hydra.utils import instantiate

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
def new_run_dir(root: Path, name: str, suffix: str = "") -> Path:
    """A fresh ``<root>/<name>/<timestamp><suffix>`` (``-1``, ``-2``, ... if taken); not created."""
    stamp = time.strftime("%Y%m%d-%H%M%S") + suffix
    path = root / name / stamp
    k = 1
    while path.exists():
        path = root / name / f"{stamp}-{k}"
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
                cfg.run_dir = str(new_run_dir(Path(cfg.runs_root), cfg.name, "-test" if verb == "test" else ""))
    return Path(cfg.run_dir)


def write_run_config(cfg, verb: str) -> None:
    """Create the run directory and save the resolved config (after the config has been validated)."""
    from omegaconf import OmegaConf

    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / ("config.yaml" if verb == "fit" else f"{verb}_config.yaml")).write_text(OmegaConf.to_yaml(cfg, resolve=True))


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
        plain = OmegaConf.to_container(cfg, resolve=True)
    except Exception:           # an interpolation that does not resolve: reported where it is used
        plain = OmegaConf.to_container(cfg, resolve=False)
    check_config_types(plain)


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
