"""Composing a verb's config and instantiating what it names, allow-listed.

:func:`compose` reads ``configs/<name>.yaml`` (:data:`CONFIG_DIR`) with Hydra overrides
(``model=ggcnn2 trainer.max_epochs=3 +foo=1``); a bad override, an unknown key or group choice is
a one-line :class:`ComposeError` naming the key. :func:`instantiate` is the one place GraspZoo
builds objects from a config: every ``_target_`` must be a class of :data:`ALLOWED_TARGETS` (or one
the user allows in ``GRASPZOO_ALLOW_TARGETS``), checked before anything is imported
(:func:`check_target`, :func:`check_targets`); :func:`check_types` checks a composed config's values
against the constructors' annotations before anything is built.

Hydra and OmegaConf are imported inside the functions that use them, so that importing this module
(``zoo --help``) loads neither.
"""
from __future__ import annotations

import inspect
import os
import re
from pathlib import Path

from zoo.errors import ConfigError
from zoo.hparams import translate_overrides
from zoo.registry import hparams_classes
from zoo.typecheck import check_config_types

__all__ = ["CONFIG_DIR", "ComposeError", "hydra_message", "compose", "override_keys", "ALLOWED_TARGETS",
           "ALLOW_TARGETS_ENV", "check_target", "check_targets", "instantiate", "check_types"]

#: the Hydra configs every verb composes (``GRASPZOO_CONFIGS`` points elsewhere)
CONFIG_DIR = Path(os.environ.get("GRASPZOO_CONFIGS", Path(__file__).resolve().parents[2] / "configs"))


class ComposeError(ConfigError):
    """A config that does not compose (a bad override, an unknown key or group choice, no config folder);
    the message is one line naming the key (``key`` is ``""`` where none is known)."""

    def __init__(self, message: str, key: str = ""):
        self.key = key
        ValueError.__init__(self, message)


def hydra_message(exc: BaseException) -> str:
    """Condense a Hydra/OmegaConf error into one line that names the key."""
    return _hydra_error(exc)[1]


def _hydra_error(exc: BaseException) -> tuple[str, str]:
    """``(key, hydra_message)`` of a Hydra/OmegaConf error; ``key`` is ``""`` where the error names none."""
    text = str(exc).strip()
    cause = str(exc.__cause__ or "")
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines:
        return "", type(exc).__name__
    m = re.search(r"Could not override '([^']+)'", text)
    if m:
        key = m.group(1)
        if "not in struct" in cause or "To append" in text:
            return key, f"{key}: unknown config key (to add a new key use +{key}=...)"
        reason = cause.strip().splitlines()[0] if cause.strip() else lines[0]
        return key, f"{key}: {reason}"
    m = re.search(r"Could not find '([^']+)'", text)
    if m:
        group, _, choice = m.group(1).rpartition("/")
        options = re.search(r"Available options in '[^']+':(.*?)(Config search path|$)", text, re.S)
        avail = ", ".join(options.group(1).split()) if options else ""
        return group or m.group(1), f"{group or m.group(1)}: no config named {choice!r}" + (f"; available: {avail}" if avail else "")
    if type(exc).__name__ == "OverrideParseException":
        return "", f"bad override syntax: {lines[0]}"
    m = re.search(r"full_key: (\S+)", text)
    if m:
        return m.group(1), f"{m.group(1)}: {lines[0]}"
    return "", " ".join(lines[:2])


def compose(config_name: str, overrides: list[str]):
    """Compose ``configs/<config_name>.yaml`` with overrides; returns ``(cfg, choices)``.

    The flat model keys of earlier versions (``model.sigma_q=``) are rewritten to their group first
    (:func:`zoo.hparams.translate_overrides` over every zoo model's hyper-parameters, which are
    imported only when an override may need them). Every failure is a :class:`ComposeError`.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf, open_dict

    if not CONFIG_DIR.is_dir():
        raise ComposeError(f"config directory not found: {CONFIG_DIR} (set GRASPZOO_CONFIGS)", "GRASPZOO_CONFIGS")
    if config_name != "classify":      # the zoo models' flat keys of earlier versions -> their groups
        overrides = translate_overrides(list(overrides), hparams_classes)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    except Exception as exc:  # Hydra raises several types; all are user errors here
        key, message = _hydra_error(exc)
        raise ComposeError(message, key) from None
    choices = dict(OmegaConf.to_container(cfg.hydra.runtime.choices)) if "hydra" in cfg else {}
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


def override_keys(overrides: list[str]) -> list[str]:
    """The keys (or config groups) that command-line overrides name: ``+a.b=1`` -> ``a.b``, ``~x`` -> ``x``."""
    return [o.lstrip("+~").split("=", 1)[0].split("@", 1)[0] for o in overrides]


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
    (``zoo.runs.config.os.system``) is refused too. ``key`` is the config key, ``data._target_``.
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


def check_types(cfg) -> None:
    """Type-check a composed config against the constructors of its ``_target_`` nodes
    (:func:`zoo.typecheck.check_config_types`) before anything is instantiated; a
    ``ConfigError`` names the key (``data.batch_size: must be an integer, got 1.5``)."""
    from omegaconf import OmegaConf

    try:
        plain, unresolved = OmegaConf.to_container(cfg, resolve=True), False
    except Exception:           # an interpolation that does not resolve: reported where it is used
        plain, unresolved = OmegaConf.to_container(cfg, resolve=False), True
    check_targets(plain, unresolved=unresolved)        # before check_config_types imports any target's module
    check_config_types(plain)
