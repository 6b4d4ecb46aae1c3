"""Checkpoints as the verbs take them: loaded or checked for a thread, found from a run's test record,
and evaluated as trained (:func:`take_from_run`: the model and data a ``zoo test`` of a checkpoint uses).

Every failure is a ``ConfigError`` naming the config key (``ckpt`` unless told) and the file.
"""
from __future__ import annotations

import json
from pathlib import Path

from zoo.errors import CheckpointError, ConfigError
from zoo.registry import THREAD_VERBS, get, load, read_checkpoint
from zoo.runs.config import override_keys
from zoo.runs.folders import run_dir_of
from zoo.runs.resume import MISSING, run_config
from zoo.typecheck import _target

__all__ = ["load_checkpoint", "check_checkpoint", "tested_checkpoint", "take_from_run"]


def load_checkpoint(path, thread: str | None, verb: str, device: str = "cpu", key: str = "ckpt"):
    """Load a zoo checkpoint for ``zoo VERB``; with ``thread`` (``planar``, ``tog``) the model must be of it.

    Every failure is a ``ConfigError(key, ...)`` naming the file and the reason
    (:func:`zoo.registry.load`): not found, empty, truncated, not a checkpoint, not a GraspZoo
    checkpoint, or a model of another thread and the verbs that take it.
    """
    try:
        return load(Path(str(path)), map_location=device, thread=thread, verb=verb)
    except CheckpointError as exc:
        raise ConfigError(key, str(exc)) from None


def check_checkpoint(path, thread: str | None, verb: str, key: str = "ckpt") -> str:
    """Check, without loading the weights, that ``path`` is a zoo checkpoint of ``thread`` for ``zoo VERB``;
    returns its model's name. Failures are a ``ConfigError(key, ...)`` as :func:`load_checkpoint`'s."""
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


def tested_checkpoint(metrics, key: str = "run_dir") -> str:
    """The checkpoint a run's ``RUN/test_metrics.json`` (``metrics``) says was tested, found again under the
    run's own ``checkpoints/`` when the run folder has moved. An unreadable record or a missing checkpoint
    is a ``ConfigError(key, ...)`` naming the record."""
    metrics = Path(str(metrics))
    try:
        ckpt = Path(json.loads(metrics.read_text())["ckpt"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(key, f"{metrics}: unreadable test record ({type(exc).__name__}: {exc})") from None
    here = metrics.parent / "checkpoints" / ckpt.name
    if here.is_file():
        return str(here)
    if ckpt.is_file():
        return str(ckpt)
    raise ConfigError(key, f"{metrics}: the tested checkpoint {ckpt} is missing")


def _short(data) -> str:
    target = str(data.get("_target_", "?")).rsplit(".", 1)[-1]
    return f"{data.get('source', '?')} ({target})"


_DATA_SHOWN = ("image_size", "input", "split", "fold", "seed")


def _nested(tree: dict, dotted: str):
    """``tree["a"]["b"]`` for ``"a.b"``, or :data:`~zoo.runs.resume.MISSING`."""
    node = tree
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return MISSING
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
            if old is MISSING or old != new:
                raise ConfigError(key, f"zoo {verb} evaluates the checkpoint's {name} as trained "
                                       f"({sub}={'(absent)' if old is MISSING else repr(old)}); leave out {key}= "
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
            value = OmegaConf.select(cfg, key, default=MISSING, throw_on_resolution_failure=False)
            sub = key[len("data."):]
            if value is MISSING:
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
