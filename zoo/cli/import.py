"""``zoo import SOURCE [out=FILE] [model=grconvnet|ggcnn|ggcnn2] [pixel_size=M] [KEY=VALUE ...]``.

Converts a checkpoint of the original GR-ConvNet, GG-CNN or GG-CNN2 code into a GraspZoo
checkpoint (see :mod:`zoo.interop.foreign`) and prints what was inferred. Further ``KEY=VALUE``
pairs are GraspZoo hyper-parameters of the model (e.g. ``max_width=150``).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from zoo.cli.common import UsageError, Verb
from zoo.errors import ConfigError
from zoo.runs import check_output_path

__all__ = ["VERB", "run_import", "USAGE"]

USAGE = "usage: zoo import SOURCE [out=FILE.ckpt] [model=grconvnet|ggcnn|ggcnn2] [pixel_size=METRES_PER_PIXEL] [KEY=VALUE ...]"


def _value(key: str, text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def parse_args(argv) -> dict:
    """``argv`` (list of tokens, or an already parsed mapping) -> ``{source, out, model, pixel_size, hparams}``."""
    if isinstance(argv, dict):
        opts = dict(argv)
    else:
        opts = {}
        for tok in argv:
            if tok in ("-h", "--help"):
                print(USAGE)
                raise SystemExit(0)
            if tok.startswith("-"):
                raise ConfigError(tok, f"unknown option ({USAGE})")
            key, eq, value = tok.partition("=")
            if not eq:
                if "source" in opts:
                    raise ConfigError("source", f"given twice ({opts['source']!r} and {tok!r})")
                opts["source"] = tok
            else:
                opts[key.lstrip("+")] = value
    if not opts.get("source"):
        raise ConfigError("source", f"zoo import needs the file to convert ({USAGE})")
    source = Path(str(opts.pop("source")))
    out = opts.pop("out", None)
    out = Path(str(out)) if out else Path("checkpoints") / "imported" / f"{source.name}.ckpt"
    model = opts.pop("model", None)
    pixel_size = opts.pop("pixel_size", None)
    if pixel_size is not None:
        try:
            pixel_size = float(pixel_size)
        except ValueError:
            raise ConfigError("pixel_size", f"must be metres per pixel, got {pixel_size!r}") from None
        if not pixel_size > 0:
            raise ConfigError("pixel_size", f"must be > 0 metres per pixel, got {pixel_size}")
    hparams = {k: _value(k, v) if isinstance(v, str) else v for k, v in opts.items()}
    return {"source": source, "out": out, "model": model, "pixel_size": pixel_size, "hparams": hparams}


def _refuse_existing(out: Path) -> None:
    """``zoo import`` writes only new files: an existing ``out`` (its source, a trained ``last.ckpt``, a link) is refused."""
    if os.path.lexists(out):
        what = "a folder" if out.is_dir() else "a symbolic link" if out.is_symlink() else "a file"
        raise ConfigError("out", f"{out} exists ({what}); zoo import does not overwrite: give another out=FILE.ckpt "
                                 "(or remove that file)")


def _publish(tmp: Path, out: Path) -> None:
    """Move the written ``tmp`` to ``out`` unless ``out`` appeared meanwhile (a hard link fails on an existing name)."""
    try:
        os.link(tmp, out)
    except FileExistsError:
        _refuse_existing(out)
        raise
    except OSError:                 # a file system without hard links
        _refuse_existing(out)
        os.replace(tmp, out)


def run_import(argv_or_cfg) -> int:
    """The ``zoo import`` verb: convert, print the inferred settings (and a JSON summary), return 0."""
    args = parse_args(argv_or_cfg)
    from zoo.interop.foreign import import_checkpoint  # local: light entry point

    if not args["source"].is_file():
        raise FileNotFoundError(f"source: checkpoint not found: {args['source']}")
    out = args["out"]
    _refuse_existing(out)
    check_output_path(out, "out")           # a folder that cannot be made names out=, not an errno
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.importing"
    try:
        summary = import_checkpoint(args["source"], out=tmp, model=args["model"],
                                    pixel_size=args["pixel_size"], **args["hparams"])
        _publish(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    summary["out"] = str(out)
    print(f"{summary['family']} {summary['kind'].replace('_', ' ')} ({summary['serialisation']} serialisation"
          + (f", {summary['foreign_class']}" if summary["foreign_class"] else "") + f"), {summary['tensors']} tensors")
    for key, how in summary["inferred"].items():
        print(f"  {key}: {how}")
    if summary.get("pixel_size") is None:
        print("  pixel_size: not recorded (give pixel_size=M for zoo predict camera=...)")
    else:
        print(f"  pixel_size: {summary['pixel_size']} m/px (given)")
    print(f"wrote GraspZoo checkpoint ({summary['zoo_model']}): {summary['out']}")
    keep = ("zoo_model", "out", "source", "sha256", "kind", "serialisation", "hparams", "inferred", "pixel_size")
    print(json.dumps({k: summary.get(k) for k in keep}, indent=2))
    return 0


def _run(argv: list[str]) -> int:
    if not argv:
        raise UsageError(f"zoo import needs the checkpoint to convert ({USAGE})")
    return run_import(argv)


VERB = Verb(
    name="import",
    help="convert a GR-ConvNet / GG-CNN / GG-CNN2 checkpoint of the original code (nothing in it runs)",
    run=_run,
    usage=USAGE.removeprefix("usage: "),
    options=("SOURCE: the foreign file (state dict or whole-module pickle, zip or legacy). out=FILE.ckpt (default: "
             "beside SOURCE), model=grconvnet|ggcnn|ggcnn2 (default: inferred), pixel_size=M (metres per pixel at the "
             "working distance, for zoo predict camera=...), KEY=VALUE: further GraspZoo hyper-parameters."),
    examples=("zoo import cornell-rgbd.pt out=checkpoints/grconvnet_cornell.ckpt pixel_size=0.0012",),
)
