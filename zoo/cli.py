"""``python -m zoo VERB [options] [hydra overrides]``.

Verbs: ``fit``, ``test``, ``predict``, ``models``, ``data``, ``sweep``. Overrides use Hydra's syntax
(``model=ggcnn2 trainer.max_epochs=3 +foo=1``); ``--cfg job`` prints the composed config and
exits. A bad override, an unknown key or an out-of-range value is a one-line error naming the
key, with exit status 2.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
import warnings
from pathlib import Path

from zoo.errors import ConfigError, DataError
from zoo.hparams import translate_overrides

CONFIG_DIR = Path(os.environ.get("GRASPZOO_CONFIGS", Path(__file__).resolve().parent.parent / "configs"))
VERBS = ("fit", "test", "predict", "models", "data", "sweep", "classify", "simulate", "plan", "export")

USAGE = """usage: zoo VERB [--cfg job] [overrides ...]

verbs:
  fit       train a model            zoo fit model=ggcnn2 data.batch_size=16 trainer.max_epochs=5
  test      evaluate a checkpoint    zoo test ckpt=checkpoints/ggcnn/RUN/checkpoints/last.ckpt
  predict   grasps of a depth image  zoo predict ckpt=PATH input=depth.tiff n=5
  models    list the zoo
  data      make/convert datasets    zoo data make synthetic_planar --out DIR --n 100
                                     zoo data convert cornell ROOT [--force]
  sweep     Optuna study of fit runs zoo sweep sweeps/gaussian_sigma.yaml [--trials N] [--workers N]
                                       [--storage URL] [--study NAME] [size=smoke|full] [overrides ...]
                                     zoo sweep report NAME_or_SPEC [--storage URL]

Overrides are Hydra syntax; `--cfg job` prints the composed config.
"""


class UsageError(Exception):
    """A command-line mistake; printed as one line."""


def _quiet_libraries() -> None:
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
def _hydra_message(exc: BaseException) -> str:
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
    if config_name != "classify":      # the zoo models' flat keys of earlier versions -> their groups
        overrides = translate_overrides(list(overrides))
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name=config_name, overrides=list(overrides), return_hydra_config=True)
    except Exception as exc:  # Hydra raises several types; all are user errors here
        raise UsageError(_hydra_message(exc)) from None
    choices = dict(OmegaConf.to_container(cfg.hydra.runtime.choices)) if "hydra" in cfg else {}
    with open_dict(cfg):
        del cfg["hydra"]
    return cfg, choices


def _instantiate(node, key: str, **kwargs):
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


def _print_cfg(cfg) -> None:
    from omegaconf import OmegaConf

    print(OmegaConf.to_yaml(cfg), end="")


def _split_args(argv: list[str]) -> tuple[list[str], bool]:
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
        elif a in ("-h", "--help"):
            print(USAGE)
            raise SystemExit(0)
        elif a.startswith("-"):
            raise UsageError(f"unknown option {a!r} (overrides are key=value)")
        else:
            overrides.append(a)
    return overrides, show


# -- run directories --------------------------------------------------------------------------------
def _new_run_dir(root: Path, name: str, suffix: str = "") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S") + suffix
    path = root / name / stamp
    k = 1
    while path.exists():
        path = root / name / f"{stamp}-{k}"
        k += 1
    return path


def _resolve_run(cfg, choices: dict, verb: str) -> Path:
    """Fill in ``cfg.name`` and ``cfg.run_dir`` (nothing is created yet)."""
    from omegaconf import open_dict

    with open_dict(cfg):
        cfg.name = cfg.name or choices.get("model") or "run"
        if cfg.run_dir is None:
            resume = Path(cfg.ckpt_path) if (verb == "fit" and cfg.get("ckpt_path")) else None
            if resume is not None and (resume.parent.parent / "config.yaml").is_file():
                cfg.run_dir = str(resume.parent.parent)
            else:
                cfg.run_dir = str(_new_run_dir(Path(cfg.runs_root), cfg.name, "-test" if verb == "test" else ""))
    return Path(cfg.run_dir)


def _write_run_config(cfg, verb: str) -> None:
    """Create the run directory and save the resolved config (after the config has been validated)."""
    from omegaconf import OmegaConf

    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / ("config.yaml" if verb == "fit" else f"{verb}_config.yaml")).write_text(OmegaConf.to_yaml(cfg, resolve=True))


def _build_trainer(cfg, extra_callbacks: list | None = None):
    callbacks = [_instantiate(c, f"callbacks.{k}") for k, c in cfg.callbacks.items() if c is not None]
    callbacks += list(extra_callbacks or [])
    loggers = [_instantiate(c, f"logger.{k}") for k, c in cfg.logger.items() if c is not None]
    if cfg.get("matmul_precision"):
        import torch

        torch.set_float32_matmul_precision(cfg.matmul_precision)
    return _instantiate(cfg.trainer, "trainer", callbacks=callbacks, logger=loggers or False, default_root_dir=cfg.run_dir)


def _metrics_table(title: str, metrics: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k in sorted(metrics):
        table.add_row(k, f"{metrics[k]:.4f}")
    Console(stderr=False).print(table)


def _scalar_metrics(trainer, prefix: str) -> dict:
    return {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(prefix) and getattr(v, "numel", lambda: 1)() == 1}


# -- verbs ------------------------------------------------------------------------------------------
def _compose_verb(argv: list[str], config_name: str):
    """Overrides -> ``(cfg, choices, overrides)``; ``None`` for cfg when ``--cfg job`` printed it."""
    overrides, show = _split_args(argv)
    cfg, choices = compose(config_name, overrides)
    if show:
        _print_cfg(cfg)
        return None, choices, overrides
    return cfg, choices, overrides


def fit_run(cfg, choices: dict, extra_callbacks: list | None = None):
    """Train one composed ``fit`` config; returns ``(trainer, summary)`` (also used by ``zoo sweep``)."""
    if cfg.get("ckpt_path") and not Path(cfg.ckpt_path).is_file():
        raise ConfigError("ckpt_path", f"checkpoint not found: {cfg.ckpt_path}")
    _quiet_libraries()
    import lightning as L

    run_dir = _resolve_run(cfg, choices, "fit")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = _instantiate(cfg.data, "data")
    model = _instantiate(cfg.model, "model")
    _write_run_config(cfg, "fit")
    trainer = _build_trainer(cfg, extra_callbacks)
    trainer.fit(model, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    metrics = _scalar_metrics(trainer, "val/")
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


def cmd_fit(argv: list[str]) -> int:
    cfg, choices, _ = _compose_verb(argv, "fit")
    if cfg is None:
        return 0
    trainer, summary = fit_run(cfg, choices)
    metrics = summary["val"]
    if trainer.is_global_zero:
        if metrics:
            _metrics_table(f"validation after epoch {trainer.current_epoch}", metrics)
        print(f"run directory: {summary['run_dir']}")
        if summary["best_checkpoint"]:
            print(f"best checkpoint: {summary['best_checkpoint']}")
    return 0


def cmd_test(argv: list[str]) -> int:
    cfg, choices, overrides = _compose_verb(argv, "fit")
    if cfg is None:
        return 0
    if not cfg.get("ckpt"):
        raise ConfigError("ckpt", "zoo test needs ckpt=PATH to a checkpoint")
    _quiet_libraries()
    import lightning as L
    from omegaconf import open_dict

    import zoo

    model = zoo.load(cfg.ckpt)
    mode = getattr(model.hparams, "input_mode", None)
    with open_dict(cfg):
        if mode and not any(o.startswith("data.input=") for o in overrides):
            cfg.data.input = mode
        cfg.name = cfg.name or model.zoo_name
    extra = []
    if cfg.get("jacquard_output"):
        if cfg.data.get("source") != "jacquard":
            raise ConfigError("jacquard_output", f"writes Jacquard grasp files, needs data=jacquard (source is {cfg.data.get('source')!r})")
        from datamodules.planar.jacquard import JacquardPredictionWriter

        extra.append(JacquardPredictionWriter(cfg.jacquard_output))
    run_dir = _resolve_run(cfg, choices, "test")
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    datamodule = _instantiate(cfg.data, "data")
    _write_run_config(cfg, "test")
    trainer = _build_trainer(cfg, extra)
    trainer.test(model, datamodule=datamodule, verbose=False)
    metrics = _scalar_metrics(trainer, "test/")
    (run_dir / "test_metrics.json").write_text(json.dumps({"ckpt": str(cfg.ckpt), "test": metrics}, indent=2))
    if trainer.is_global_zero:
        _metrics_table(f"test: {cfg.ckpt}", metrics)
        if extra:
            print(f"Jacquard grasp files: {extra[0].written} in {extra[0].out_dir}")
        print(f"run directory: {run_dir}")
    return 0


def cmd_predict(argv: list[str]) -> int:
    """``zoo predict ckpt=PATH input=FILE`` (one image: overlay PNG + JSON on stdout), or streaming:
    ``input=DIR`` or ``input='GLOB'`` -> one JSON line per image in ``output=FILE.jsonl``, images
    read and predicted ``batch_size`` at a time under a progress bar; unreadable files are skipped,
    counted and named at the end."""
    cfg, _, _ = _compose_verb(argv, "predict")
    if cfg is None:
        return 0
    from omegaconf import MissingMandatoryValue

    try:
        ckpt, inp = cfg.ckpt, cfg.input
    except MissingMandatoryValue as exc:
        key = re.search(r"full_key: (\S+)", str(exc))
        raise ConfigError(key.group(1) if key else "predict", "is required (zoo predict ckpt=PATH input=FILE)") from None
    if int(cfg.n) < 1:
        raise ConfigError("n", f"must be >= 1, got {cfg.n}")
    import glob as globlib

    from zoo.planar.fast import retain_freed_memory

    retain_freed_memory()          # an inference process: reuse freed feature maps (see its docstring)

    streaming = Path(str(inp)).is_dir() or globlib.has_magic(str(inp))
    if streaming:
        return _predict_stream(cfg)
    import cv2
    import numpy as np

    import zoo
    from datamodules.images import read_depth_image, read_rgb_image
    from zoo.viz import draw_grasps

    model = zoo.load(ckpt, map_location=cfg.device)
    model.fast_inference = bool(cfg.get("fast", True))
    depth = read_depth_image(inp) if getattr(model.hparams, "input_mode", "depth") != "rgb" else None
    rgb = read_rgb_image(cfg.rgb) if cfg.get("rgb") else None
    grasps = model.predict_grasps(depth, rgb=rgb, n=int(cfg.n))
    out = Path(cfg.output) if cfg.get("output") else Path(inp).with_name(Path(inp).stem + "_grasps.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    background = depth if depth is not None else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    cv2.imwrite(str(out), draw_grasps(background, grasps))
    keys = ("cx", "cy", "angle", "width", "jaw", "quality")
    result = {"input": str(inp), "ckpt": str(ckpt), "overlay": str(out),
              "grasps": [dict(zip(keys, map(float, np.round(row, 5)))) for row in grasps]}
    print(json.dumps(result, indent=2))
    return 0


DEPTH_SUFFIXES = (".tiff", ".tif", ".png", ".npy", ".exr")


def _stream_inputs(inp: str) -> tuple[list[Path], Path]:
    """``input=`` of streaming mode -> (sorted files, default output file)."""
    import glob as globlib

    path = Path(inp)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in DEPTH_SUFFIXES
                       and not p.stem.endswith("_grasps"))
        where = f"directory {path} (looking for {', '.join(DEPTH_SUFFIXES)})"
        default = path / "grasps.jsonl"
    else:
        files = sorted(Path(p) for p in globlib.glob(inp, recursive=True) if Path(p).is_file())
        where = f"pattern {inp!r}"
        stem = inp[: min((inp.find(c) for c in "*?[" if c in inp), default=len(inp))]
        default = Path(stem).parent / "grasps.jsonl" if stem else Path("grasps.jsonl")
    if not files:
        raise ConfigError("input", f"no depth images in {where}")
    return files, default


def _predict_stream(cfg) -> int:
    from datamodules.images import read_depth_image

    if cfg.get("rgb"):
        raise ConfigError("rgb", "streaming mode (input=DIR or a glob) reads depth images only; predict RGB "
                                 "models one file at a time")
    batch_size = int(cfg.get("batch_size", 8))
    if batch_size < 1:
        raise ConfigError("batch_size", f"must be >= 1, got {batch_size}")
    files, default_out = _stream_inputs(str(cfg.input))
    out = Path(cfg.output) if cfg.get("output") else default_out
    if out.suffix.lower() != ".jsonl":
        raise ConfigError("output", f"streaming mode writes JSON lines: expected a .jsonl file, got {out}")
    import numpy as np
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    import zoo

    model = zoo.load(cfg.ckpt, map_location=cfg.device)
    mode = getattr(model.hparams, "input_mode", "depth")
    if mode != "depth":
        raise ConfigError("input", f"streaming mode reads depth images only; the checkpoint's model has input_mode={mode!r}")
    model.fast_inference = bool(cfg.get("fast", True))
    n = int(cfg.n)
    keys = ("cx", "cy", "angle", "width", "jaw", "quality")
    skipped: list[tuple[str, str]] = []
    written = 0
    console = Console(stderr=True)
    out.parent.mkdir(parents=True, exist_ok=True)

    def predict(batch: list[tuple[Path, "np.ndarray"]]) -> list[tuple[Path, "np.ndarray"]]:
        try:
            rows = model.predict_grasps([d for _, d in batch], n=n)
            return [(p, r) for (p, _), r in zip(batch, rows)]
        except (ValueError, RuntimeError):      # find the image at fault, keep the others
            done = []
            for p, d in batch:
                try:
                    done.append((p, model.predict_grasps(d, n=n)))
                except (ValueError, RuntimeError) as exc:
                    skipped.append((str(p), str(exc).splitlines()[0] if str(exc) else type(exc).__name__))
            return done

    columns = (TextColumn("[bold]predict"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[skipped]} skipped"),
               TimeElapsedColumn(), TimeRemainingColumn())
    with out.open("w") as fh, Progress(*columns, console=console, disable=not cfg.get("progress", True)) as bar:
        task = bar.add_task("predict", total=len(files), skipped=0)
        for start in range(0, len(files), batch_size):
            batch = []
            for p in files[start:start + batch_size]:
                try:
                    batch.append((p, read_depth_image(p)))
                except (DataError, OSError, ValueError) as exc:
                    skipped.append((str(p), str(exc)))
            for p, rows in predict(batch) if batch else []:
                grasps = [dict(zip(keys, map(float, np.round(row, 5)))) for row in rows]
                fh.write(json.dumps({"input": str(p), "grasps": grasps}) + "\n")
                written += 1
            fh.flush()
            bar.update(task, advance=len(files[start:start + batch_size]), skipped=len(skipped))
    for path, reason in skipped:
        console.print(f"skipped {path}: {reason}", markup=False, highlight=False)
    summary = {"ckpt": str(cfg.ckpt), "output": str(out), "images": len(files), "written": written,
               "skipped": len(skipped), "skipped_files": [{"file": p, "reason": r} for p, r in skipped]}
    print(json.dumps(summary, indent=2))
    return 0


def cmd_models(argv: list[str]) -> int:
    if argv:
        raise UsageError(f"zoo models takes no arguments, got {' '.join(argv)}")
    from rich.console import Console
    from rich.table import Table

    from zoo.registry import describe

    table = Table(title="GraspZoo models")
    for col, justify in (("name", "left"), ("thread", "left"), ("parameters", "right"), ("input", "left")):
        table.add_column(col, justify=justify)
    for row in describe():
        table.add_row(row["name"], row["thread"], f"{row['parameters']:,}", row["input"])
    Console().print(table)
    return 0


def cmd_data(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="zoo data", description="make or convert datasets")
    sub = parser.add_subparsers(dest="action", required=True)
    make = sub.add_parser("make", help="write a synthetic dataset to disk")
    make.add_argument("kind", choices=["synthetic_planar"])
    make.add_argument("--out", required=True, help="output directory")
    make.add_argument("--n", type=int, default=100, help="number of images")
    make.add_argument("--seed", type=int, default=0)
    make.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (Cornell's 640x480 by default)")
    make.add_argument("--depth", choices=["distance", "z"], default="distance",
                      help="what the depth tiffs hold: distance per pixel (Cornell's convention, default) or z-depth (what the synthetic DataModule trains on)")
    conv = sub.add_parser("convert", help="derive files a reader needs (Cornell: depth tiffs from the point clouds)")
    conv.add_argument("kind", choices=["cornell"])
    conv.add_argument("root", help="root folder of the dataset copy")
    conv.add_argument("--force", action="store_true", help="rewrite depth images that exist")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        if exc.code:
            raise UsageError("bad arguments to zoo data (see zoo data --help)") from None
        raise
    if args.action == "convert":
        from datamodules.planar.cornell import convert_cornell

        res = convert_cornell(args.root, force=args.force, progress=True)
        print(f"Cornell depth images in {args.root}: {res['converted']} converted, "
              f"{res['skipped']} skipped (already there; --force rewrites them)")
        return 0
    if args.n < 1:
        raise ConfigError("--n", f"must be >= 1, got {args.n}")
    m = re.fullmatch(r"(\d+)x(\d+)", args.size)
    if not m:
        raise ConfigError("--size", f"expected WIDTHxHEIGHT such as 640x480, got {args.size!r}")
    from datamodules.planar.synthetic import SyntheticPlanarGenerator, make_cornell_dataset

    width, height = int(m.group(1)), int(m.group(2))
    gen = SyntheticPlanarGenerator(size=(height, width), seed=args.seed)
    ids = make_cornell_dataset(args.out, args.n, gen, progress=True, depth_kind=args.depth)
    print(f"wrote {len(ids)} images in Cornell's layout to {args.out}")
    return 0


def cmd_sweep(argv: list[str]) -> int:
    from zoo.sweep import cmd_sweep as run_sweep

    return run_sweep(argv)


# Verbs that live beside their thread: "module:function", imported when the verb is used, each
# taking the argument list and returning the exit status.
LAZY_HANDLERS = {
    "classify": "zoo.ortho.cli:cmd_classify",
    "simulate": "zoo.sim.cli:cmd_simulate",
    "plan": "zoo.tog.plan_cli:cmd_plan",
    "export": "zoo.planar.export:cmd_export",
}


def _lazy(target: str):
    def handler(argv: list[str]) -> int:
        import importlib

        module, func = target.split(":")
        return getattr(importlib.import_module(module), func)(argv)

    return handler


HANDLERS = {"fit": cmd_fit, "test": cmd_test, "predict": cmd_predict, "models": cmd_models, "data": cmd_data,
            "sweep": cmd_sweep, **{verb: _lazy(target) for verb, target in LAZY_HANDLERS.items()}}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(USAGE)
        return 0
    verb, rest = argv[0], argv[1:]
    if verb not in HANDLERS:
        print(f"zoo: error: unknown verb {verb!r}; expected one of: {', '.join(VERBS)}", file=sys.stderr)
        return 2
    try:
        return int(HANDLERS[verb](rest) or 0)
    except (UsageError, ConfigError, DataError, FileNotFoundError) as exc:
        print(f"zoo {verb}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"zoo {verb}: interrupted", file=sys.stderr)
        return 130
