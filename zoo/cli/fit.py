"""``zoo fit [overrides]``: train a model; also the objective of ``zoo sweep`` specs (``verb: fit``)."""
from __future__ import annotations

import json
from pathlib import Path

from zoo.cli.common import Verb, build_trainer, compose, compose_verb, instantiate, metrics_table, quiet_libraries, \
    resolve_run, scalar_metrics, write_run_config
from zoo.errors import ConfigError
from zoo.sweep import TrialRunner

__all__ = ["VERB", "fit_run", "run", "TRIAL"]


def fit_run(cfg, choices: dict, extra_callbacks: list | None = None):
    """Train one composed ``fit`` config; returns ``(trainer, summary)`` (also used by ``zoo sweep``)."""
    if cfg.get("ckpt_path") and not Path(cfg.ckpt_path).is_file():
        raise ConfigError("ckpt_path", f"checkpoint not found: {cfg.ckpt_path}")
    quiet_libraries()
    import lightning as L

    run_dir = resolve_run(cfg, choices, "fit")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = instantiate(cfg.data, "data")
    model = instantiate(cfg.model, "model")
    write_run_config(cfg, "fit")
    trainer = build_trainer(cfg, extra_callbacks)
    trainer.fit(model, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    metrics = scalar_metrics(trainer, "val/")
    ckpt_cb = trainer.checkpoint_callback
    summary = {
        "run_dir": str(run_dir),
        "best_checkpoint": getattr(ckpt_cb, "best_model_path", "") or None,
        "last_checkpoint": str(run_dir / "checkpoints" / "last.ckpt") if (run_dir / "checkpoints" / "last.ckpt").is_file() else None,
        "epochs": trainer.current_epoch,
        "val": metrics,
    }
    (run_dir / "fit_summary.json").write_text(json.dumps(summary, indent=2))
    return trainer, summary


def run(argv: list[str]) -> int:
    """``zoo fit [--cfg job] [overrides]``."""
    cfg, choices, _ = compose_verb(argv, "fit")
    if cfg is None:
        return 0
    trainer, summary = fit_run(cfg, choices)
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
    value = trainer.callback_metrics.get(metric)
    if value is None:
        raise ConfigError("spec.metric", f"{metric!r} was not logged; logged: {', '.join(sorted(trainer.callback_metrics))}")
    return float(value), summary["val"]


TRIAL = TrialRunner(compose=_compose, run=_trial)

VERB = Verb(
    name="fit",
    help="train a model (resume with ckpt_path=RUN/checkpoints/last.ckpt)",
    run=run,
    config="fit",
    examples=("zoo fit model=ggcnn2 data.batch_size=16 trainer.max_epochs=5",
              "zoo fit experiment=demo run_dir=checkpoints/demo",
              "zoo fit ckpt_path=checkpoints/ggcnn/RUN/checkpoints/last.ckpt trainer.max_epochs=10"),
    trial=TRIAL,
)
