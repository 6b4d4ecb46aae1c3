"""``zoo test ckpt=PATH [overrides]``: evaluate a checkpoint on a DataModule's test split.

The model and, unless the command line says otherwise, the data configuration (data group, image
size, input, split and its seed) are the checkpoint's run's (``RUN/config.yaml``); a bare
checkpoint's model comes from its stored hyper-parameters (:func:`zoo.runs.take_from_run`).
One line says what was taken.
"""
from __future__ import annotations

import json

from zoo.cli.common import Verb, compose_verb, metrics_table, quiet_libraries
from zoo.errors import ConfigError
from zoo.runs import (build_trainer, check_new_run_dir, check_types, claim_run_dir, instantiate, load_checkpoint, resolve_run,
                      scalar_metrics, take_from_run, write_run_config)

__all__ = ["VERB", "run"]


def run(argv: list[str]) -> int:
    """``zoo test ckpt=PATH [overrides]``."""
    cfg, choices, overrides = compose_verb(argv, "fit")
    if cfg is None:
        return 0
    if not cfg.get("ckpt"):
        raise ConfigError("ckpt", "zoo test needs ckpt=PATH to a checkpoint")
    quiet_libraries()
    import lightning as L
    from lightning.pytorch.utilities import rank_zero_only
    from omegaconf import open_dict

    taken = take_from_run(cfg, cfg.ckpt, overrides, "test")
    check_types(cfg)
    model = load_checkpoint(cfg.ckpt, None, "test")
    with open_dict(cfg):
        cfg.name = cfg.name or model.zoo_name
    print(taken)
    extra = []
    if cfg.get("jacquard_output"):
        if cfg.data.get("source") != "jacquard":
            raise ConfigError("jacquard_output", f"writes Jacquard grasp files, needs data=jacquard (source is {cfg.data.get('source')!r})")
        from datamodules.planar.jacquard import JacquardPredictionWriter  # local: light entry point

        extra.append(JacquardPredictionWriter(cfg.jacquard_output))
    run_dir = resolve_run(cfg, choices, "test")
    first = rank_zero_only.rank == 0        # DDP runs this script once per process; the first one owns the folder
    if first:
        check_new_run_dir(run_dir, "run_dir", "test")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = instantiate(cfg.data, "data")
    lock = claim_run_dir(run_dir, "run_dir", "test") if first else None
    try:
        write_run_config(cfg, "test")
        trainer = build_trainer(cfg, extra)
        trainer.test(model, datamodule=datamodule, verbose=False)
        metrics = scalar_metrics(trainer, "test/")
        (run_dir / "test_metrics.json").write_text(json.dumps({"ckpt": str(cfg.ckpt), "test": metrics}, indent=2))
    finally:
        if lock is not None:
            lock.release()
    if trainer.is_global_zero:
        metrics_table(f"test: {cfg.ckpt}", metrics)
        if extra:
            print(f"Jacquard grasp files: {extra[0].written} in {extra[0].out_dir}")
        print(f"run directory: {run_dir}")
    return 0



VERB = Verb(
    name="test",
    help="evaluate a checkpoint on the test split",
    run=run,
    usage="zoo test ckpt=PATH [--cfg job] [KEY=VALUE ...]",
    config="fit",
    examples=("zoo test ckpt=checkpoints/ggcnn/RUN/checkpoints/last.ckpt      # model and data as RUN/config.yaml",
              "zoo test ckpt=checkpoints/tog_v2/RUN/checkpoints/last.ckpt data=synthetic_tog",
              "zoo test ckpt=PATH data.image_size=300                         # another image size",
              "zoo test ckpt=PATH data=jacquard data.root=DIR jacquard_output=OUT"),
)
