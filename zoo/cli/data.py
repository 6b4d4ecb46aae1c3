"""``zoo data make|convert``: write a synthetic dataset, or derive files a dataset reader needs."""
from __future__ import annotations

import argparse
import re

from zoo.cli.common import UsageError, Verb, check_output_path
from zoo.errors import ConfigError

__all__ = ["VERB", "run"]


class _Parser(argparse.ArgumentParser):
    """argparse that raises its complaint as one :class:`UsageError` line instead of printing usage."""

    def error(self, message):
        raise UsageError(f"{message} (see zoo data --help)")


def _parsers() -> tuple[argparse.ArgumentParser, dict]:
    """The parser of ``zoo data`` and its sub-parsers by action."""
    parser = _Parser(prog="zoo data", description="make or convert datasets")
    sub = parser.add_subparsers(dest="action", required=True)
    make = sub.add_parser("make", help="write a synthetic dataset to disk")
    make.add_argument("kind", choices=["synthetic_planar"])
    make.add_argument("--out", required=True, help="output directory (refused if it holds files, unless --force)")
    make.add_argument("--force", action="store_true",
                      help="write into a folder that holds files (files of the same names are replaced)")
    make.add_argument("--n", type=int, default=100, help="number of images")
    make.add_argument("--seed", type=int, default=0)
    make.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (Cornell's 640x480 by default)")
    make.add_argument("--depth", choices=["distance", "z"], default="distance",
                      help="what the depth tiffs hold: distance per pixel (Cornell's convention, default) or z-depth (what the synthetic DataModule trains on)")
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
    out = check_output_path(args.out, "--out", directory=True)
    if out.is_dir() and any(out.iterdir()) and not args.force:
        n = sum(1 for _ in out.iterdir())
        raise ConfigError("--out", f"{out} is not empty ({n} entr{'y' if n == 1 else 'ies'}); "
                                   f"give an empty or new folder, or --force to write into it")
    from datamodules.planar.synthetic import SyntheticPlanarGenerator, make_cornell_dataset

    width, height = int(m.group(1)), int(m.group(2))
    gen = SyntheticPlanarGenerator(size=(height, width), seed=args.seed)
    ids = make_cornell_dataset(args.out, args.n, gen, progress=True, depth_kind=args.depth)
    print(f"wrote {len(ids)} images in Cornell's layout to {args.out}")
    return 0



VERB = Verb(
    name="data",
    help="make or convert datasets",
    run=run,
    usage="zoo data make synthetic_planar --out DIR [--n N] ... | zoo data convert cornell ROOT [--force]",
    options=_options,
    subverbs={"make": "write a synthetic dataset to disk (Cornell's layout)",
              "convert": "derive files a reader needs (Cornell: depth tiffs from the point clouds)"},
    examples=("zoo data make synthetic_planar --out data/synth --n 100",
              "zoo data convert cornell data/cornell"),
)
