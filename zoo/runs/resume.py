"""Run folders of ``zoo fit``: the configuration a run was trained with, and what a resume may change.

A run folder holds ``config.yaml`` (the resolved config it was started with, never rewritten),
``checkpoints/`` and, once it has been resumed with an allowed change, ``resume_overrides.yaml``
(:data:`RESUME_LOG`: one entry per resume: when, from which checkpoint, and each key changed with
its old and new value). :func:`run_config` is ``config.yaml`` with those changes applied in order:
the config the run trains with now, which a resume restores and which ``zoo test`` reads its model
and data from (:func:`zoo.runs.checkpoints.take_from_run`).

A resume continues the run's own config; a command-line value that differs from it is refused
unless its key is in :data:`RESUME_ALLOWED` (keys that extend training or do not change what is
computed). :func:`resume_changes` finds what the command line changed by composing it twice, with
and without the user's overrides, so group choices (``model=``, ``experiment=``), ``+key=`` and
``~key`` count as well as plain ``key=value``.
"""
from __future__ import annotations

import time
from pathlib import Path

from zoo.errors import ConfigError

__all__ = ["RESUME_ALLOWED", "RESUME_LOG", "MISSING", "run_config", "relocate", "apply_changes", "flat",
           "resume_changes", "describe", "record_resume"]

#: Keys a resume may change: ``trainer.max_epochs`` / ``trainer.max_steps`` extend training;
#: ``data.num_workers`` does not change what is trained (the sampler draws every random number in
#: the main process, see ``datamodules/loaders.py``); ``runs_root`` has no effect on a resume;
#: ``model.fast_train`` picks how the same function and gradients are computed (``zoo/planar/fast_train.py``).
RESUME_ALLOWED: tuple[str, ...] = ("trainer.max_epochs", "trainer.max_steps", "data.num_workers", "runs_root",
                                   "model.fast_train")
RESUME_LOG = "resume_overrides.yaml"
#: keys that name the run and the checkpoint rather than what is trained
_OWN_KEYS = ("run_dir", "ckpt_path", "resume", "ckpt", "name")
#: what :func:`flat` and :func:`resume_changes` hold for a key a config does not have
MISSING = object()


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
        new, default, old = g.get(key, MISSING), d.get(key, MISSING), r.get(key, MISSING)
        given_here = new != default or any(key == n or key.startswith(n + ".") for n in named)
        if not given_here or new == old:
            continue                                    # not set by the command line, or set to the run's value
        if key in RESUME_ALLOWED and new is not MISSING:
            allowed[key] = (None if old is MISSING else old, new)
        else:
            refused.append(key)
    return allowed, refused


def describe(value) -> str:
    """``repr(value)``, or ``(absent)`` for :data:`MISSING`."""
    return "(absent)" if value is MISSING else repr(value)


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
