"""``zoo predict ckpt=PATH input=FILE|DIR|GLOB``: grasps of depth images (one overlay, or JSON lines)."""
from __future__ import annotations

import glob as globlib
import json
import re
import sys
from pathlib import Path

import numpy as np

from zoo.charts import grasp_maps
from zoo.cli.common import Verb, compose_verb
from zoo.errors import ConfigError, DataError
from zoo.runs import check_output_path, load_checkpoint
from zoo.runtime import retain_freed_memory
from zoo.typecheck import check_value

__all__ = ["VERB", "run", "DEPTH_SUFFIXES", "IMAGE_SUFFIXES", "min_input_side", "small_image_warning"]


def run(argv: list[str]) -> int:
    """``zoo predict ckpt=PATH input=FILE`` (one image: overlay PNG + JSON on stdout), or streaming:
    ``input=DIR`` or ``input='GLOB'`` -> one JSON line per image in ``output=FILE.jsonl``, images
    read and predicted ``batch_size`` at a time under a progress bar; unreadable files are skipped,
    counted and named at the end."""
    cfg, _, _ = compose_verb(argv, "predict")
    if cfg is None:
        return 0
    from omegaconf import MissingMandatoryValue

    try:
        ckpt, inp = cfg.ckpt, cfg.input
    except MissingMandatoryValue as exc:
        key = re.search(r"full_key: (\S+)", str(exc))
        raise ConfigError(key.group(1) if key else "predict", "is required (zoo predict ckpt=PATH input=FILE)") from None
    _positive_int(cfg, "n")
    _max_pixels(cfg)
    if cfg.get("camera"):          # a camera frame: metric grasps (zoo.interop.camera)
        return predict_camera(cfg)
    retain_freed_memory()          # an inference process: reuse freed feature maps (see its docstring)

    streaming = Path(str(inp)).is_dir() or globlib.has_magic(str(inp))
    if streaming:
        return _predict_stream(cfg)
    import cv2

    from datamodules.images import read_depth_image, read_rgb_image  # local: light entry point
    from zoo.viz import draw_grasps  # local: light entry point

    out = Path(cfg.output) if cfg.get("output") else Path(inp).with_name(Path(inp).stem + "_grasps.png")
    check_output_path(out, "output", IMAGE_SUFFIXES)       # before the checkpoint is loaded
    vis = str(cfg.get("vis") or "grasps")
    if vis not in ("grasps", "maps"):
        raise ConfigError("vis", f"must be grasps (the overlay) or maps (the overlay beside the quality, angle and "
                                 f"width maps), got {vis!r}")
    model = load_checkpoint(ckpt, "planar", "predict", cfg.device)
    model.fast_inference = bool(cfg.get("fast", True))
    limit = _max_pixels(cfg)
    depth = read_depth_image(inp, limit) if getattr(model.hparams, "input_mode", "depth") != "rgb" else None
    rgb = read_rgb_image(cfg.rgb, limit) if cfg.get("rgb") and not _rgb_ignored(model, cfg) else None
    image = depth if depth is not None else rgb
    small = small_image_warning(model, [(Path(str(inp)), image.shape[:2])])
    if small:
        print(small, file=sys.stderr)
    grasps = model.predict_grasps(depth, rgb=rgb, n=int(cfg.n))
    out.parent.mkdir(parents=True, exist_ok=True)
    background = depth if depth is not None else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    overlay = draw_grasps(background, grasps)
    if vis == "maps":
        grasp_maps(out, cv2.cvtColor(overlay, cv2.COLOR_BGR2RGB), model.predict_maps(depth, rgb=rgb), grasps,
                   title=f"{Path(str(inp)).name}: {Path(str(ckpt)).name}")
    elif not cv2.imwrite(str(out), overlay) or not out.is_file():
        raise ConfigError("output", f"could not write the overlay {out}")
    keys = ("cx", "cy", "angle", "width", "jaw", "quality")
    result = {"input": str(inp), "ckpt": str(ckpt), "overlay": str(out),
              "grasps": [dict(zip(keys, map(float, np.round(row, 5)))) for row in grasps],
              "quality": QUALITY_NOTE}
    print(json.dumps(result, indent=2))
    return 0


#: what a grasp's ``quality`` is, said in every single-image result
QUALITY_NOTE = ("the smoothed quality map at the grasp centre: the network's regression of its training target (1 on a "
                "grasp's centre line, 0 off it), unclipped - a ranking score that may exceed 1, not a probability")
DEPTH_SUFFIXES = (".tiff", ".tif", ".png", ".npy", ".exr")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")    # what the overlay can be written as


def _positive_int(cfg, key: str) -> int:
    """``cfg[key]`` as an integer >= 1, or ``ConfigError(key, ...)``."""
    value = cfg.get(key)
    check_value(key, value, int)
    if int(value) < 1:
        raise ConfigError(key, f"must be >= 1, got {value}")
    return int(value)


def _rgb_ignored(model, cfg) -> bool:
    """Whether ``rgb=`` is given to a depth-only model: then it is not read, and a warning says so."""
    mode = getattr(model.hparams, "input_mode", "depth")
    if mode != "depth" or not cfg.get("rgb"):
        return False
    print(f"zoo predict: warning: rgb={cfg.rgb} is ignored: the checkpoint's model reads depth only "
          "(input_mode='depth'); its grasps come from the depth image alone", file=sys.stderr)
    return True


def _max_pixels(cfg) -> int:
    """``max_megapixels`` (the largest input image decoded) as a pixel count, or ``ConfigError``."""
    value = cfg.get("max_megapixels", 100)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0 or value == float("inf"):
        raise ConfigError("max_megapixels", f"must be a number > 0 (megapixels of the largest input image), got {value!r}")
    return int(value * 1_000_000)


def min_input_side(model) -> int:
    """The smallest image side the model's grasps mean anything on: below the non-maximum
    suppression window the whole image is one window, and below the network's size multiple the
    image is padded up to a single cell of its coarsest feature map."""
    return max(int(getattr(model, "size_multiple", 1)), _nms_window(model))


def _nms_window(model) -> int:
    hp = getattr(model, "hp", None)
    return int(hp.decoding.nms_window) if hp is not None and hasattr(hp, "decoding") else 1


def small_image_warning(model, shapes: list[tuple[Path, tuple[int, int]]]) -> str | None:
    """One warning line for the images (``(path, (height, width))``) smaller than the model's
    minimum (:func:`min_input_side`), or ``None``."""
    side = min_input_side(model)
    small = [(p, hw) for p, hw in shapes if min(hw) < side]
    if not small:
        return None
    name = getattr(model, "zoo_name", None) or type(model).__name__
    (p, (h, w)), more = small[0], len(small) - 1
    also = f" (and {more} more image{'s' if more > 1 else ''})" if more else ""
    return (f"zoo predict: warning: {p} is {w}x{h} pixels{also}, smaller than the {side}x{side} minimum of {name} "
            f"(model.decoding.nms_window={_nms_window(model)}, size multiple {model.size_multiple}); expect few or no grasps")


def _stream_inputs(inp: str) -> tuple[list[Path], Path]:
    """``input=`` of streaming mode -> (sorted files, default output file)."""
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
    from datamodules.images import read_depth_image  # local: light entry point

    if cfg.get("rgb"):
        raise ConfigError("rgb", "streaming mode (input=DIR or a glob) reads depth images only; predict RGB "
                                 "models one file at a time")
    batch_size = _positive_int(cfg, "batch_size")
    limit = _max_pixels(cfg)
    files, default_out = _stream_inputs(str(cfg.input))
    out = Path(cfg.output) if cfg.get("output") else default_out
    check_output_path(out, "output", (".jsonl",))          # JSON lines; checked before the checkpoint is loaded
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    model = load_checkpoint(cfg.ckpt, "planar", "predict", cfg.device)
    mode = getattr(model.hparams, "input_mode", "depth")
    if mode != "depth":
        raise ConfigError("input", f"streaming mode reads depth images only; the checkpoint's model has input_mode={mode!r}")
    model.fast_inference = bool(cfg.get("fast", True))
    n = int(cfg.n)
    keys = ("cx", "cy", "angle", "width", "jaw", "quality")
    skipped: list[tuple[str, str]] = []
    small: list[tuple[Path, tuple[int, int]]] = []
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
                    batch.append((p, read_depth_image(p, limit)))
                except (DataError, OSError, ValueError) as exc:
                    skipped.append((str(p), str(exc)))
            small.extend((p, d.shape[:2]) for p, d in batch)
            for p, rows in predict(batch) if batch else []:
                grasps = [dict(zip(keys, map(float, np.round(row, 5)))) for row in rows]
                fh.write(json.dumps({"input": str(p), "grasps": grasps}) + "\n")
                written += 1
            fh.flush()
            bar.update(task, advance=len(files[start:start + batch_size]), skipped=len(skipped))
    for path, reason in skipped:
        console.print(f"skipped {path}: {reason}", markup=False, highlight=False, soft_wrap=True)
    warning = small_image_warning(model, small)
    if warning:
        console.print(warning, markup=False, highlight=False)
    summary = {"ckpt": str(cfg.ckpt), "output": str(out), "images": len(files), "written": written,
               "skipped": len(skipped), "skipped_files": [{"file": p, "reason": r} for p, r in skipped]}
    print(json.dumps(summary, indent=2))
    return 0


def predict_camera(cfg) -> int:
    """``zoo predict camera=FILE input=DEPTH [rgb=COLOUR] [pixel_size=M] [distance=M]``: metric grasps as JSON."""
    import cv2

    from zoo.interop.camera import load_camera, predict_frame, read_frame  # local: light entry point
    from zoo.viz import draw_grasps  # local: light entry point

    try:
        camera = load_camera(cfg.camera)
    except DataError as exc:            # not there, not a camera file: name the option
        raise ConfigError("camera", str(exc)) from None
    out = Path(cfg.output) if cfg.get("output") else Path(cfg.input).with_name(Path(cfg.input).stem + "_grasps.png")
    check_output_path(out, "output", IMAGE_SUFFIXES)       # before the checkpoint is loaded
    model = load_checkpoint(cfg.ckpt, "planar", "predict", device=cfg.device)
    model.fast_inference = bool(cfg.get("fast", True))
    mode = getattr(model.hparams, "input_mode", "depth")
    if mode != "depth" and not cfg.get("rgb"):
        raise ConfigError("rgb", f"the checkpoint's model reads input_mode={mode!r}: give rgb=COLOUR_IMAGE")
    rgb_path = None if _rgb_ignored(model, cfg) else cfg.get("rgb")
    depth, rgb = read_frame(cfg.input, camera, rgb_path, max_pixels=_max_pixels(cfg))
    pixel_size = cfg.get("pixel_size")
    if pixel_size is not None and not float(pixel_size) > 0:
        raise ConfigError("pixel_size", f"must be > 0 metres per pixel, got {pixel_size}")
    result = predict_frame(model, depth, camera, rgb=rgb, n=int(cfg.n),
                           pixel_size=None if pixel_size is None else float(pixel_size),
                           distance=None if cfg.get("distance") is None else float(cfg.distance))
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = np.array([[g["pixel"][k] for k in ("cx", "cy", "angle", "width", "jaw", "quality")] for g in result["grasps"]]).reshape(-1, 6)
    background = np.clip(depth, 0, None) if mode != "rgb" else cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(out), draw_grasps(background, rows)):
        raise ConfigError("output", f"could not write the overlay {out}")
    if result["view"]["pixel_size"] is None:
        result["view"]["note"] = ("the checkpoint records no training pixel size (zoo import pixel_size=M, or "
                                  "pixel_size=M here): the frame was used at its own scale")
    print(json.dumps({"input": str(cfg.input), "rgb": cfg.get("rgb"), "camera": str(cfg.camera), "ckpt": str(cfg.ckpt),
                      "overlay": str(out), **result}, indent=2))
    return 0


VERB = Verb(
    name="predict",
    help="grasps of a depth image (or a folder / glob of them, as JSON lines)",
    run=run,
    usage="zoo predict ckpt=PATH input=FILE|DIR|'GLOB' [--cfg job] [KEY=VALUE ...]",
    config="predict",
    examples=("zoo predict ckpt=PATH input=depth.tiff n=5",
              "zoo predict ckpt=PATH input=scenes/ output=grasps.jsonl batch_size=16"),
)
