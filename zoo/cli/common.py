"""What only the command line has: the :class:`Verb` record, the one error path and its exit
codes, argument splitting, ``--help`` text and the quoting of path values for Hydra.

Overrides use Hydra's syntax (``model=ggcnn2 trainer.max_epochs=3 +foo=1``); ``--cfg job`` prints
the composed config and exits. A bad override, an unknown key or an out-of-range value is a
one-line error naming the key, with exit status 2 (:func:`run_verb`).

What a verb does with a run - composing its config, instantiating allow-listed targets, run folders
and their locks, resumes, checkpoints, output paths - is the library :mod:`zoo.runs`, which studies
and users' code import too. The names that lived here before keep working for one release
(:data:`MOVED`, with a ``DeprecationWarning`` naming their new place).
"""
from __future__ import annotations

import re
import sys
import warnings
from dataclasses import dataclass, field
from typing import Callable

from zoo.errors import ConfigError, DataError
from zoo.moved import moved
from zoo.runs import config as configs
from zoo.sweep.spec import hydra_quote

__all__ = ["Verb", "UsageError", "Interrupted", "run_verb", "error_line", "quiet_libraries", "compose_verb",
           "split_args", "print_cfg", "metrics_table", "verb_help", "config_keys", "is_path_key",
           "quote_path_overrides", "PATH_KEYS", "PATH_LEAVES", "MOVED"]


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


# -- arguments and printed output ---------------------------------------------------------------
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


def compose_verb(argv: list[str], config_name: str):
    """Overrides -> ``(cfg, choices, overrides)``; ``None`` for cfg when ``--cfg job`` printed it."""
    overrides, show = split_args(argv)
    cfg, choices = configs.compose(config_name, overrides)
    if show:
        print_cfg(cfg)
        return None, choices, overrides
    return cfg, choices, overrides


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


# -- help ---------------------------------------------------------------------------------------------
def config_keys(config_name: str) -> tuple[list[tuple[str, str, str]], list[tuple[str, str, list[str]]]]:
    """The documented keys of ``configs/<config_name>.yaml``, read from the file itself (no Hydra).

    Returns ``(keys, groups)``: ``keys`` are ``(dotted key, default, comment)`` of the top level
    and one level of nesting; ``groups`` are ``(group, default choice, available choices)`` of its
    ``defaults:`` list.
    """
    path = configs.CONFIG_DIR / f"{config_name}.yaml"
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
                folder = configs.CONFIG_DIR / group.split("@")[0].lstrip("/")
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
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        quoted = f"{key}={hydra_quote(value)}"
        raise UsageError(f"{key}: Hydra cannot read the value {value!r} ({reason}); quote it for Hydra: {quoted} "
                         f"(in a shell: \"{quoted}\")") from None


# -- names that moved to zoo.runs ----------------------------------------------------------------------
#: the public names this module held before :mod:`zoo.runs` -> the module of ``zoo.runs`` that holds each now
MOVED: dict[str, str] = {
    **dict.fromkeys(("CONFIG_DIR", "hydra_message", "compose", "ALLOWED_TARGETS", "ALLOW_TARGETS_ENV", "check_target",
                     "check_targets", "instantiate", "check_types", "override_keys"), "zoo.runs.config"),
    **dict.fromkeys(("is_inside", "new_run_dir", "resolve_run", "write_run_config", "RUN_LOCK", "RunLock", "lock_run",
                     "check_new_run_dir", "claim_run_dir", "START_FILES", "missing_folder", "discard_failed_start",
                     "check_no_symlinks", "run_dir_of", "check_output_path"), "zoo.runs.folders"),
    **dict.fromkeys(("RESUME_ALLOWED", "RESUME_LOG", "run_config", "relocate", "apply_changes", "flat", "resume_changes",
                     "describe", "record_resume"), "zoo.runs.resume"),
    **dict.fromkeys(("load_checkpoint", "check_checkpoint", "take_from_run"), "zoo.runs.checkpoints"),
    **dict.fromkeys(("build_trainer", "scalar_metrics"), "zoo.runs.training"),
}


def __getattr__(name: str):
    return moved(__name__, MOVED, name, home="zoo.runs")
