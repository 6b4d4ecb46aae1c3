"""``zoo fit [overrides]``: train a model; also the objective of ``zoo sweep`` specs (``verb: fit``)."""
from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from zoo.cli.common import Interrupted, Verb, metrics_table, print_cfg, quiet_libraries, split_args
from zoo.errors import CheckpointError, ConfigError
from zoo.provenance import write as write_provenance
from zoo.registry import get, read_checkpoint
from zoo.runs import (RESUME_ALLOWED, RESUME_LOG, apply_changes, build_trainer, check_new_run_dir, check_no_symlinks,
                      check_targets, check_types, claim_run_dir, compose, discard_failed_start, flat, instantiate, is_inside,
                      lock_run, missing_folder, record_resume, resolve_run, resume_changes, run_config, run_dir_of,
                      scalar_metrics, write_run_config)
from zoo.sweep import TrialRunner
from zoo.typecheck import _target

__all__ = ["VERB", "fit_run", "resume_config", "run", "TRIAL"]


def _completed(ckpt: Path) -> tuple[int, int]:
    """``(completed epochs, global step)`` of an end-of-epoch checkpoint such as ``last.ckpt``."""
    from zoo.loggers import resume_point  # local: light entry point

    epoch, step = resume_point(ckpt)
    return epoch + 1, step


def _resume_command(run_dir: Path) -> str:
    prog = "python -m zoo" if sys.argv and sys.argv[0].endswith("__main__.py") else "zoo"
    return f"{prog} fit resume={shlex.quote(str(run_dir))}"


def _interrupted_line(trainer, run_dir: Path) -> str:
    """Where a run stopped on Ctrl-C, what ``last.ckpt`` holds and how to resume (one line)."""
    where = f"interrupted in epoch {trainer.current_epoch + 1} of {trainer.max_epochs} at step {trainer.global_step}"
    last = run_dir / "checkpoints" / "last.ckpt"
    if not last.is_file():
        return (f"{where}, before the first checkpoint (checkpoints/last.ckpt is written at the end of each epoch): "
                f"nothing to resume in {run_dir}")
    epochs, step = _completed(last)
    return f"{where}; {last} holds epoch {epochs} (step {step}), the last completed one; resume with: {_resume_command(run_dir)}"


def fit_run(cfg, choices: dict, extra_callbacks: list | None = None, resumed: dict | None = None):
    """Train one composed ``fit`` config; returns ``(trainer, summary)`` (also used by ``zoo sweep``).

    ``resumed`` (from :func:`resume_config`) marks a resume of an existing run: its ``config.yaml``
    is kept and the resume, with any allowed change, is appended to ``resume_overrides.yaml``.
    Ctrl-C stops training cleanly and raises :class:`~zoo.cli.common.Interrupted` saying at which
    epoch and step, what ``last.ckpt`` holds and the command that resumes.
    """
    if cfg.get("ckpt_path") and not Path(cfg.ckpt_path).is_file():
        raise ConfigError("ckpt_path", f"checkpoint not found: {cfg.ckpt_path}")
    check_types(cfg)
    quiet_libraries()
    import lightning as L

    from lightning.pytorch.utilities import rank_zero_only

    run_dir = resolve_run(cfg, choices, "fit")
    first = rank_zero_only.rank == 0        # DDP runs this script once per process; the first one owns the folder
    if resumed is None and first:
        check_new_run_dir(run_dir, "run_dir", "fit")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = instantiate(cfg.data, "data")
    model = instantiate(cfg.model, "model")
    lock = None
    new = resumed is None and first
    created = missing_folder(run_dir) if new else None
    if first:
        lock = claim_run_dir(run_dir, "run_dir", "fit") if resumed is None else lock_run(run_dir, "resume")
    try:
        return _fit_locked(cfg, run_dir, datamodule, model, extra_callbacks, resumed, first)
    except Exception:
        # a failed start (trainer=gpu without a GPU, a logger's missing library) leaves no folder of only config.yaml
        if new and discard_failed_start(run_dir, created, lock):
            lock = None
        raise
    finally:
        if lock is not None:
            lock.release()


def _fit_locked(cfg, run_dir: Path, datamodule, model, extra_callbacks, resumed, first: bool):
    """:func:`fit_run` once the run folder is locked."""
    if resumed is not None:
        if first:
            record_resume(run_dir, cfg.ckpt_path, resumed["changed"])
            write_provenance(run_dir, "fit")    # appended to the run's provenance.json ("later")
    else:
        write_run_config(cfg, "fit")
    extra = list(extra_callbacks or [])
    if cfg.get("test_best"):
        from zoo.callbacks import test_items_callback  # local: light entry point

        extra.append(test_items_callback(model, str(run_dir / TEST_ITEMS)))
    trainer = build_trainer(cfg, extra)
    try:
        return _fit_trainer(trainer, cfg, run_dir, datamodule, model)
    finally:
        _finish_wandb(trainer)


def _finish_wandb(trainer) -> None:
    """End the W&B run of each ``WandbLogger``: Lightning leaves it open, and the next run of this
    process (a sweep's next trial) would log into it."""
    from lightning.pytorch.loggers import WandbLogger

    for logger in trainer.loggers:
        if isinstance(logger, WandbLogger) and getattr(logger, "_experiment", None) is not None:
            logger.experiment.finish()


def _fit_trainer(trainer, cfg, run_dir: Path, datamodule, model):
    """:func:`_fit_locked` once its trainer is built: train, then the summary (and ``test_best``)."""
    try:
        trainer.fit(model, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    except SystemExit:
        if not trainer.interrupted:     # Lightning exits with status 1 after a KeyboardInterrupt
            raise
        raise Interrupted(_interrupted_line(trainer, run_dir)) from None
    metrics = scalar_metrics(trainer, "val/")
    ckpt_cb = _best_checkpointer(trainer, cfg)
    summary = {
        "run_dir": str(run_dir),
        "best_checkpoint": getattr(ckpt_cb, "best_model_path", "") or None,
        "last_checkpoint": str(run_dir / "checkpoints" / "last.ckpt") if (run_dir / "checkpoints" / "last.ckpt").is_file() else None,
        "epochs": trainer.current_epoch,
        "val": metrics,
        "logged": scalar_metrics(trainer, ""),
    }
    plateau = _plateau(trainer)
    if plateau is not None:
        summary["converged"] = plateau.converged
        summary["stopped_epoch"] = plateau.stopped_epoch
    if cfg.get("test_best"):
        summary.update(_test_best(trainer, model, datamodule, cfg, summary["best_checkpoint"], run_dir))
    (run_dir / "fit_summary.json").write_text(json.dumps(summary, indent=2))
    return trainer, summary


TEST_ITEMS = "test_items.csv"


def _best_checkpointer(trainer, cfg):
    """The ``ModelCheckpoint`` that keeps the best checkpoint by ``monitor.metric`` (else Lightning's first one)."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    want = str((cfg.get("monitor") or {}).get("metric") or "")
    for cb in trainer.callbacks:
        if isinstance(cb, ModelCheckpoint) and cb.monitor == want:
            return cb
    return trainer.checkpoint_callback


def _plateau(trainer):
    from zoo.callbacks import Plateau  # local: light entry point

    return next((cb for cb in trainer.callbacks if isinstance(cb, Plateau)), None)


def _test_best(trainer, model, datamodule, cfg, best: str | None, run_dir: Path) -> dict:
    """``test_best=true``: test the best checkpoint (chosen on validation by ``monitor.metric``, never on
    test); writes ``test_metrics.json`` and (the :class:`~zoo.callbacks.TestItems` callback)
    ``test_items.csv``; returns the summary's ``test``, ``test_checkpoint``, ``test_items`` and ``test_set``."""
    metric = (cfg.get("monitor") or {}).get("metric")
    if not best or not Path(best).is_file():
        raise ConfigError("test_best", f"no best checkpoint by monitor.metric={metric!r} was written in {run_dir} "
                                       "(is the metric logged at validation?)")
    trainer.test(model, datamodule=datamodule, ckpt_path=best, verbose=False)
    test = scalar_metrics(trainer, "test/")
    dm = datamodule
    test_set = {"source": getattr(dm, "source", None), "seed": getattr(dm, "test_seed", getattr(dm, "seed", None)),
                "n": len(dm.datasets["test"]) if getattr(dm, "datasets", None) and "test" in dm.datasets else None,
                "image_size": getattr(dm, "image_size", None)}
    out = {"test": test, "test_checkpoint": str(best), "test_items": str(run_dir / TEST_ITEMS), "test_set": test_set}
    (run_dir / "test_metrics.json").write_text(json.dumps({"ckpt": str(best), "test": test, "test_set": test_set}, indent=2))
    return out


def _key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0]


def _check_run_config(own, run: Path, name: str, ckpt: Path, key: str) -> None:
    """A run's own config, before a resume uses it: its model is the checkpoint's, every target is one
    GraspZoo instantiates, and the checkpoint and log folders are inside the run."""
    from omegaconf import OmegaConf

    try:
        plain = OmegaConf.to_container(own, resolve=True)
    except Exception:
        plain = OmegaConf.to_container(own, resolve=False)
    check_targets(plain)
    model = plain.get("model") if isinstance(plain.get("model"), dict) else {}
    target = _target(str(model.get("_target_", "")))
    if target is not None and target is not get(name):
        raise ConfigError(key, f"{ckpt} holds a {name} model, {run / 'config.yaml'} trains {model.get('_target_')}: "
                               "not this run's checkpoint")
    for group, leaf in (("callbacks", "dirpath"), ("logger", "save_dir")):
        for k, node in (plain.get(group) or {}).items():
            where = node.get(leaf) if isinstance(node, dict) else None
            if isinstance(where, str) and not is_inside(where, run):
                raise ConfigError(f"{group}.{k}.{leaf}", f"{run / 'config.yaml'} writes to {where}, outside the run "
                                                         f"folder {run}: a resume writes only inside it")


def resume_config(cfg, overrides: list[str]):
    """``(cfg, resumed)`` for ``resume=RUN`` or ``ckpt_path=CKPT``; ``resumed`` is ``None`` for a new run.

    With a run directory (``RUN/config.yaml`` beside ``RUN/checkpoints/``) the config is the run's
    own (:func:`zoo.runs.run_config`); a command-line value that differs from it is refused unless
    its key is in :data:`zoo.runs.RESUME_ALLOWED`. A bare checkpoint (no run directory) resumes
    with the command line's config in a new run directory, if its model is the config's.
    """
    from omegaconf import open_dict

    res, ckpt = cfg.get("resume"), cfg.get("ckpt_path")
    if res and ckpt:
        raise ConfigError("resume", "give resume=RUN or ckpt_path=CKPT, not both")
    if not res and not ckpt:
        return cfg, None
    key = "resume" if res else "ckpt_path"
    if res:
        run = Path(str(res))
        if not (run / "config.yaml").is_file():
            raise ConfigError("resume", f"{run}: not a run directory of zoo fit (no config.yaml)" if run.is_dir()
                              else f"run directory not found: {run}")
        ckpt = run / "checkpoints" / "last.ckpt"
        if not ckpt.is_file():
            raise ConfigError("resume", f"{run}: no checkpoints/last.ckpt (it is written at the end of each epoch); "
                                        "start the run again")
    else:
        ckpt = Path(str(ckpt))
        run = run_dir_of(ckpt)
    try:
        raw = read_checkpoint(ckpt)
    except CheckpointError as exc:
        raise ConfigError(key, str(exc)) from None
    name = raw["zoo_model"]
    missing = [k for k in ("optimizer_states", "loops", "epoch", "global_step") if k not in raw]
    del raw
    if missing:                         # an imported or exported model: Lightning would fail after the log is cut
        raise ConfigError(key, f"{ckpt}: a {name} model without the training state a resume needs (no "
                               f"{', '.join(missing)}): not a checkpoint zoo fit wrote; to train from its weights start "
                               f"a new run")
    if run is None:                     # a checkpoint outside a run directory: the command line's config
        target = _target(str(cfg.model.get("_target_", "")))
        if target is not None and target is not get(name):
            raise ConfigError("model", f"{ckpt} holds a {name} model, the config's model is {cfg.model._target_}: "
                                       f"give model={name}")
        print(f"zoo fit: {ckpt} is not in a run directory (no config.yaml two levels up): resuming it with the "
              "command line's config in a new run directory")
        return cfg, None
    if cfg.get("run_dir") and Path(str(cfg.run_dir)).resolve() != run.resolve():
        raise ConfigError("run_dir", f"a resume continues in the checkpoint's run directory {run}, got run_dir={cfg.run_dir}")
    check_no_symlinks(run, key)
    own = run_config(run)
    _check_run_config(own, run, name, ckpt, key)
    with open_dict(own):
        own.ckpt_path, own.resume = str(ckpt), None
        for node in (own.get("logger") or {}).values():
            if node is not None and "resume_ckpt" in node:
                node.resume_ckpt = str(ckpt)      # the CSV log keeps its rows up to this checkpoint
    defaults, _ = compose("fit", [o for o in overrides if _key(o) in ("ckpt_path", "resume")])
    for c in (cfg, defaults):
        with open_dict(c):
            c.run_dir, c.ckpt_path, c.resume = str(run), str(ckpt), None
    allowed, refused = resume_changes(cfg, defaults, own, [_key(o) for o in overrides])
    if refused:
        user = [_key(o) for o in overrides if _key(o) not in ("ckpt_path", "resume")]
        named = [u for u in user if any(r == u or r.startswith(u + ".") for r in refused)] or refused
        k = named[0]
        leaf = next((r for r in refused if r == k or r.startswith(k + ".")), refused[0])
        old, new = flat(own).get(leaf, "(absent)"), flat(cfg).get(leaf, "(absent)")
        more = f" (and {', '.join(named[1:4])}{', ...' if len(named) > 4 else ''})" if len(named) > 1 else ""
        raise ConfigError(k, f"a resume of {run} keeps the run's config ({leaf}={old!r} there, {new!r} given){more}; "
                             f"only {', '.join(RESUME_ALLOWED)} may change on resume (start a new run for other changes)")
    apply_changes(own, {k: new for k, (_, new) in allowed.items()})
    epochs, step = _completed(ckpt)
    changes = "; ".join(f"{k}: {o!r} -> {n!r}" for k, (o, n) in allowed.items())
    line = (f"zoo fit: resuming {run} from {ckpt} ({epochs} epoch(s) done, step {step}) with the run's config.yaml"
            + (f"; changed {changes} (recorded in {run / RESUME_LOG})" if changes else ""))
    return own, {"run_dir": run, "ckpt": ckpt, "changed": allowed, "epochs": epochs, "line": line}


def run(argv: list[str]) -> int:
    """``zoo fit [--cfg job] [overrides]``; ``resume=RUN`` or ``ckpt_path=CKPT`` continue a run."""
    overrides, show = split_args(argv)
    cfg, choices = compose("fit", overrides)
    cfg, resumed = resume_config(cfg, overrides)
    if show:
        print_cfg(cfg)
        return 0
    if resumed is not None:
        check_types(cfg)
        print(resumed["line"])
        max_epochs = cfg.trainer.get("max_epochs")
        if max_epochs is not None and int(max_epochs) >= 0 and resumed["epochs"] >= int(max_epochs) \
                and cfg.trainer.get("max_steps", -1) in (None, -1):
            print(f"zoo fit: {resumed['run_dir']} has finished its {max_epochs} epochs; train on with: "
                  f"{_resume_command(resumed['run_dir'])} trainer.max_epochs=N (N > {max_epochs})")
            return 0
    trainer, summary = fit_run(cfg, choices, resumed=resumed)
    metrics = summary["val"]
    if trainer.is_global_zero:
        if metrics:
            metrics_table(f"validation after epoch {trainer.current_epoch}", metrics)
        print(f"run directory: {summary['run_dir']}")
        if summary["best_checkpoint"]:
            print(f"best checkpoint: {summary['best_checkpoint']}")
    return 0


def _compose(overrides: list[str]):
    return compose("fit", overrides)


def _trial(cfg, choices: dict, trial, metric: str) -> tuple[float, dict]:
    """One sweep trial: a ``fit`` run with Optuna's pruning callback on ``metric``."""
    from optuna_integration import PyTorchLightningPruningCallback

    trainer, summary = fit_run(cfg, choices, [PyTorchLightningPruningCallback(trial, monitor=metric)])
    logged = summary["logged"]          # at the end of fit (before any test of the best checkpoint)
    value = logged.get(metric)
    if value is None:
        raise ConfigError("spec.metric", f"{metric!r} was not logged; logged: {', '.join(sorted(logged))}")
    for key in ("converged", "stopped_epoch", "test", "test_items", "test_checkpoint", "test_set"):
        if key in summary:
            trial.set_user_attr(key, summary[key])
    trial.set_user_attr("epochs", summary["epochs"])
    return float(value), summary["val"]


TRIAL = TrialRunner(compose=_compose, run=_trial)

VERB = Verb(
    name="fit",
    help="train a model (resume a run with resume=RUN: its own config, from checkpoints/last.ckpt)",
    run=run,
    config="fit",
    examples=("zoo fit model=ggcnn2 data.batch_size=16 trainer.max_epochs=5",
              "zoo fit experiment=demo run_dir=checkpoints/demo",
              "zoo fit resume=checkpoints/ggcnn/RUN                          # the run's config.yaml, from last.ckpt",
              "zoo fit resume=checkpoints/ggcnn/RUN trainer.max_epochs=10    # extend (recorded in resume_overrides.yaml)"),
    trial=TRIAL,
)
