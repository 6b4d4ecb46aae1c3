"""``zoo data make|convert``: write a synthetic dataset, or derive files a dataset reader needs."""
from __future__ import annotations

import argparse
import re
from pathlib import Path

from zoo.cli.common import UsageError, Verb
from zoo.errors import ConfigError
from zoo.runs import check_output_path

__all__ = ["VERB", "run"]


class _Parser(argparse.ArgumentParser):
    """argparse that raises its complaint as one :class:`UsageError` line instead of printing usage."""

    def error(self, message):
        raise UsageError(f"{message} (see zoo data --help)")


LIMIT_GB = 2.0      #: zoo data make synthetic_planar writes more than this only with --yes


def _human(n: int) -> str:
    """``n`` bytes in kB / MB / GB (powers of 1000)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _parsers() -> tuple[argparse.ArgumentParser, dict]:
    """The parser of ``zoo data`` and its sub-parsers by action."""
    parser = _Parser(prog="zoo data", description="make or convert datasets")
    sub = parser.add_subparsers(dest="action", required=True)
    make = sub.add_parser("make", help="write a synthetic dataset to disk")
    make.add_argument("kind", choices=["synthetic_planar", "kuka_diverse"])
    make.add_argument("--out", required=True, help="output directory (refused if it holds files, unless --force)")
    make.add_argument("--force", action="store_true",
                      help="write into a folder that holds files (files of the same names are replaced)")
    make.add_argument("--n", type=int, default=100, help="number of images")
    make.add_argument("--seed", type=int, default=0)
    make.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (Cornell's 640x480 by default)")
    make.add_argument("--depth", choices=["distance", "z"], default="distance",
                      help="what the depth tiffs hold: distance per pixel (Cornell's convention, default) or z-depth (what the synthetic DataModule trains on)")
    make.add_argument("--cloud", choices=["binary", "ascii", "none"], default="binary",
                      help="synthetic_planar's point clouds pcdNNNN.txt: binary PCD (default; 20 bytes a pixel, 6 MB an image "
                           "at 640x480), ascii PCD (Cornell's own format, 12 MB an image) or none (depth tiff, RGB and "
                           "rectangles only, 1.5 MB an image: what training reads)")
    make.add_argument("--yes", action="store_true",
                      help=f"write even when the estimate (printed first) is above {LIMIT_GB:g} GB")
    kuka = make.add_argument_group("kuka_diverse (Jacquard's layout, labelled by simulated grasps; resumable)")
    kuka.add_argument("--objects", default=None,
                      help="random_urdfs numbers, ranges and named objects, e.g. 1,2,3,4,10 or 0-99,duck (default: all 1,000 and the named ones)")
    kuka.add_argument("--scenes-per-object", type=int, default=None,
                      help="scenes of every object (default: the full set's 2,000 train / 300 test scenes, 3 per named object)")
    kuka.add_argument("--workers", type=int, default=1, help="processes labelling scenes in parallel (one per core)")
    kuka.add_argument("--from-labels", action="append", default=None, metavar="FILE",
                      help="re-render the scenes of a labels file (labels/<split>.npz, or a folder of them) without physics")
    kuka.add_argument("--image-size", type=int, default=1024, help="square image side in pixels (Jacquard's 1024)")
    kuka.add_argument("--positions", type=int, default=40, help="candidate grasp centres on the object mask per scene")
    kuka.add_argument("--angles", type=int, default=12, help="candidate angles over 180 degrees")
    kuka.add_argument("--openings", default="0.05,0.08,0.11", help="candidate openings in metres, comma-separated")
    kuka.add_argument("--budget", type=int, default=40, help="grasps executed per scene")
    conv = sub.add_parser("convert", help="derive files a reader needs (Cornell: depth tiffs from the point clouds)")
    conv.add_argument("kind", choices=["cornell"])
    conv.add_argument("root", help="root folder of the dataset copy")
    conv.add_argument("--force", action="store_true", help="rewrite depth images that exist")
    return parser, {"make": make, "convert": conv}


def _options() -> str:
    return "\n\n".join(p.format_help().rstrip() for p in _parsers()[1].values())


def run(argv: list[str]) -> int:
    """``zoo data make|convert ...``."""
    parser, _ = _parsers()
    args = parser.parse_args(argv)
    if args.action == "convert":
        from datamodules.planar.cornell import convert_cornell  # local: light entry point

        res = convert_cornell(args.root, force=args.force, progress=True)
        print(f"Cornell depth images in {args.root}: {res['converted']} converted, "
              f"{res['skipped']} skipped (already there; --force rewrites them)")
        return 0
    if args.kind == "kuka_diverse":
        return _kuka_diverse(args)
    if args.n < 1:
        raise ConfigError("--n", f"must be >= 1, got {args.n}")
    m = re.fullmatch(r"(\d+)x(\d+)", args.size)
    if not m:
        raise ConfigError("--size", f"expected WIDTHxHEIGHT such as 640x480, got {args.size!r}")
    out = check_output_path(args.out, "--out", directory=True)
    if out.is_dir() and any(out.iterdir()) and not args.force:
        n = sum(1 for _ in out.iterdir())
        raise ConfigError("--out", f"{out} is not empty ({n} entr{'y' if n == 1 else 'ies'}); "
                                   f"give an empty or new folder, or --force to write into it")
    # local: light entry point
    from datamodules.planar.synthetic import SyntheticPlanarGenerator, estimate_cornell_bytes, make_cornell_dataset

    width, height = int(m.group(1)), int(m.group(2))
    gen = SyntheticPlanarGenerator(size=(height, width), seed=args.seed)
    size = estimate_cornell_bytes(args.n, gen, args.cloud)
    print(f"zoo data make: {args.n} images of {width}x{height} ({args.cloud} point clouds) to {args.out}: "
          f"about {_human(size)} ({_human(size // max(args.n, 1))} an image)", flush=True)
    if size > LIMIT_GB * 1e9 and not args.yes:
        raise ConfigError("--n", f"about {_human(size)} would be written, above the {LIMIT_GB:g} GB limit: give --yes "
                                 f"to write it, or fewer images (--n), --cloud none or a smaller --size")
    ids = make_cornell_dataset(args.out, args.n, gen, progress=True, depth_kind=args.depth, cloud=args.cloud)
    print(f"wrote {len(ids)} images in Cornell's layout to {args.out}")
    return 0


def _kuka_diverse(args) -> int:
    """``zoo data make kuka_diverse``: label (or, with --from-labels, re-render) into --out, skipping finished scenes."""
    # local: light entry point
    from zoo.sim.labelling import LabelParams, make_kuka_diverse, parse_objects, render_from_labels

    out = check_output_path(args.out, "--out", directory=True)
    if out.is_dir() and any(out.iterdir()) and not (out / "labels" / "settings.json").is_file() and not args.force:
        raise ConfigError("--out", f"{out} holds files but no kuka_diverse labels; give an empty or new folder, "
                                   f"a folder to resume, or --force to write into it")
    if args.workers < 1:
        raise ConfigError("--workers", f"must be >= 1, got {args.workers}")
    if args.from_labels:
        files = []
        for item in args.from_labels:
            p = Path(item)
            files += sorted(p.glob("*.npz")) if p.is_dir() else [p]
        if not files:
            raise ConfigError("--from-labels", f"no labels file (*.npz) in {', '.join(args.from_labels)}")
        res = render_from_labels(out, files, workers=args.workers)
        print(f"kuka_diverse in {out}: {res['done']} scenes, {len(res['labelled'])} rendered from the labels, "
              f"{res['skipped']} already there")
        return 0
    if args.scenes_per_object is not None and args.scenes_per_object < 1:
        raise ConfigError("--scenes-per-object", f"must be >= 1, got {args.scenes_per_object}")
    try:
        openings = tuple(float(w) for w in args.openings.split(","))
    except ValueError:
        raise ConfigError("--openings", f"expected metres separated by commas, got {args.openings!r}") from None
    params = LabelParams(seed=args.seed, image_size=args.image_size, positions=args.positions, angles=args.angles,
                         openings=openings, budget=args.budget)
    res = make_kuka_diverse(out, parse_objects(args.objects), params, args.scenes_per_object, workers=args.workers)
    n = len(res["labelled"])
    secs = sum(r["seconds"] for r in res["labelled"])
    print(f"kuka_diverse in {out}: {res['done']} scenes, {n} labelled ({secs / max(n, 1):.1f} s of one core each), "
          f"{res['skipped']} already there; labels in {', '.join(str(p) for p in res['files'].values())}")
    return 0



VERB = Verb(
    name="data",
    help="make or convert datasets",
    run=run,
    usage="zoo data make synthetic_planar --out DIR [--n N] ... | zoo data make kuka_diverse --out DIR [--objects ...] "
          "[--workers N] [--from-labels FILE] | zoo data convert cornell ROOT [--force]",
    options=_options,
    subverbs={"make": "write a synthetic dataset to disk (Cornell's layout; kuka_diverse: Jacquard's, labelled in simulation)",
              "convert": "derive files a reader needs (Cornell: depth tiffs from the point clouds)"},
    examples=("zoo data make synthetic_planar --out data/synth --n 100",
              "zoo data make kuka_diverse --out data/kuka_diverse --workers 16",
              "zoo data convert cornell data/cornell"),
)
