"""Run directories of ``zoo fit``: the configuration a run was trained with, and what a resume may change.

A run directory holds ``config.yaml`` (the resolved config it was started with, never rewritten),
``checkpoints/`` and, once it has been resumed with an allowed change, ``resume_overrides.yaml``
(one entry per resume: when, from which checkpoint, and each key changed with its old and new
value). :func:`run_config` is ``config.yaml`` with those changes applied in order: the config the
run trains with now, which a resume restores and which ``zoo test`` reads its model and data from.

A resume continues the run's own config; a command-line value that differs from it is refused
unless its key is in :data:`RESUME_ALLOWED` (keys that extend training or do not change what is
computed). :func:`resume_changes` finds what the command line changed by composing it twice,
with and without the user's overrides, so group choices (``model=``, ``experiment=``), ``+key=``
and ``~key`` count as well as plain ``key=value``.
"""
from __future__ import annotations

import time
from pathlib import Path

from zoo.errors import ConfigError

__all__ = ["RESUME_ALLOWED", "RESUME_LOG", "run_dir_of", "run_config", "relocate", "flat", "resume_changes",
           "record_resume", "apply_changes", "override_keys", "take_from_run"]

#: Keys a resume may change: ``trainer.max_epochs`` / ``trainer.max_steps`` extend training;
#: ``data.num_workers`` does not change what is trained (the sampler draws every random number in
#: the main process, see ``datamodules/loaders.py``); ``runs_root`` has no effect on a resume.
RESUME_ALLOWED: tuple[str, ...] = ("trainer.max_epochs", "trainer.max_steps", "data.num_workers", "runs_root")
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


def take_from_run(cfg, ckpt, overrides: list[str], verb: str = "test") -> str:
    """Make a composed ``fit`` config evaluate ``ckpt`` as it was trained; returns the line saying what was taken.

    The model is the checkpoint's: its run's ``model`` node (``RUN/config.yaml`` beside
    ``RUN/checkpoints/``) or, for a bare checkpoint, its stored hyper-parameters. ``model=`` naming
    another model, or a ``model.KEY=`` that differs from the trained value, is a ``ConfigError``.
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
    for key in keys:
        if key.startswith("model."):
            sub = key[len("model."):]
            new = OmegaConf.select(cfg, key, default=None, throw_on_resolution_failure=False)
            if sub not in trained or trained[sub] != new:
                raise ConfigError(key, f"zoo {verb} evaluates the checkpoint's {name} as trained "
                                       f"({sub}={trained.get(sub, '(absent)')!r}); leave out {key}=")
    explicit = {k for k in keys if k.startswith("data.")}
    told = "data" in keys or "experiment" in keys
    with open_dict(cfg):
        cfg.model = OmegaConf.create(model)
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
