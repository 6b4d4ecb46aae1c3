"""The planar grasp DataModule: a configured source split into train / val / test loaders.

The batch contract is documented in :mod:`datamodules.planar`.
"""
from __future__ import annotations

import json
from pathlib import Path

import lightning as L

from datamodules.loaders import SplitLoaders
from datamodules.planar.base import AUGMENT_DEFAULTS, CROPS, PlanarDataset, SyntheticPlanarDataset, collate_planar
from datamodules.planar.cornell import CornellDataset
from datamodules.planar.jacquard import JacquardDataset
from datamodules.planar.synthetic import SyntheticPlanarGenerator
from datamodules.splits import check_settings, make_split
from zoo.errors import ConfigError, check
from zoo.imaging import INPUT_CHANNELS

__all__ = ["SOURCES", "PlanarGraspDataModule"]

SOURCES = ("synthetic", "cornell", "jacquard")
MAX_IMAGE_SIZE = 4096       # data.image_size's largest side: a batch of larger crops exhausts any GPU
#: source -> reader of the on-disk datasets
READERS = {"cornell": CornellDataset, "jacquard": JacquardDataset}


class PlanarGraspDataModule(SplitLoaders, L.LightningDataModule):
    """Planar grasp data from a configured source.

    Args:
        source: ``synthetic`` (procedural scenes, see :mod:`datamodules.planar.synthetic`),
            ``cornell`` (:mod:`datamodules.planar.cornell`) or ``jacquard`` (:mod:`datamodules.planar.jacquard`).
        input: ``depth`` (1 channel) | ``rgb`` (3) | ``rgbd`` (4, depth first). Batches carry depth
            in metres and RGB in ``[0, 1]``; the model normalises them as GG-CNN / GR-ConvNet do
            (depth minus its per-image mean, clipped to ``[-1, 1]``; RGB minus its per-image
            channel means — :func:`zoo.planar.preprocess.normalise_image`).
        image_size: side of the square crop fed to the network (300 as in GG-CNN; 32 to
            ``MAX_IMAGE_SIZE``). Cornell: a
            crop of native pixels; Jacquard: the whole image resized to this side.
        batch_size, num_workers: loader settings (workers are persistent).
        seed: seed of the generator (and of the splits of file-based sources).
        test_seed: synthetic source only: seed of the generator that draws the test scenes
            (``None``: ``seed``, the same generator as train and val). Setting it makes the test
            images the same for every ``seed``, so runs of different seeds are compared on the
            same images (a seed study); the test scenes keep their indices after train and val,
            so with ``test_seed == seed`` they are exactly those of ``test_seed=None``. File-based
            sources draw the test part with the split's ``seed`` and refuse another ``test_seed``.
        n_train, n_val, n_test: split sizes for the synthetic source.
        augment: ``rotate`` (max degrees, uniform ±), ``scale`` ([lo, hi]), ``shift`` (max pixels);
            applied to training samples only, image and rectangles together.
        generator: keyword arguments of the synthetic generator (its ``size`` defaults to
            ``image_size``).
        root: folder of the Cornell / Jacquard copy (required for those sources).
        split: ``image`` (images shuffled into parts) or ``object`` (no object in two parts);
            see :mod:`datamodules.splits`.
        folds, fold: ``folds > 1`` for k-fold cross-validation, testing on fold ``fold``;
            ``folds = 1`` uses ``test_fraction``.
        val_fraction, test_fraction: shares of images (or objects) for validation and test.
        objects_csv: ``image_id,object_id`` mapping file. Needed for ``split=object`` on Cornell,
            whose file names do not say which object an image shows; Jacquard's object folders do.
        crop: centre of the crop — ``centre`` (default: the image centre, never looks at the
            labels) or ``grasps`` (the centre of the ground-truth rectangles, as the GG-CNN /
            GR-ConvNet readers centre every crop, test included; it uses the labels to choose
            where to look, so its test numbers are optimistic). Jacquard images are resized whole
            to ``image_size``, so both give the same crop there.
        run_dir: where to record the split (``split.json``: settings and ids per part); the CLI
            passes its run directory. None: not recorded.
    """

    collate = staticmethod(collate_planar)

    def __init__(
        self,
        source: str = "synthetic",
        input: str = "depth",
        image_size: int = 300,
        batch_size: int = 8,
        num_workers: int = 1,
        seed: int = 0,
        test_seed: int | None = None,
        n_train: int = 2000,
        n_val: int = 200,
        n_test: int = 200,
        augment: dict | None = None,
        generator: dict | None = None,
        generator_factory=None,
        root: str | None = None,
        pin_memory: bool = False,
        split: str = "image",
        folds: int = 1,
        fold: int = 0,
        val_fraction: float = 0.1,
        test_fraction: float = 0.1,
        objects_csv: str | None = None,
        crop: str = "centre",
        run_dir: str | None = None,
    ):
        super().__init__()
        check(source in SOURCES, "data.source", f"unknown source {source!r}; expected one of: {', '.join(SOURCES)}")
        check(input in INPUT_CHANNELS, "data.input", f"must be one of {sorted(INPUT_CHANNELS)}, got {input!r}")
        check(32 <= int(image_size) <= MAX_IMAGE_SIZE, "data.image_size", f"must be 32 to {MAX_IMAGE_SIZE} pixels, got {image_size}")
        check(int(batch_size) >= 1, "data.batch_size", f"must be >= 1, got {batch_size}")
        check(int(num_workers) >= 0, "data.num_workers", f"must be >= 0, got {num_workers}")
        for key, n in (("n_train", n_train), ("n_val", n_val), ("n_test", n_test)):
            check(int(n) >= 1, f"data.{key}", f"must be >= 1, got {n}")
        check(crop in CROPS, "data.crop", f"must be one of {list(CROPS)}, got {crop!r}")
        check_settings(split, folds, fold, val_fraction, test_fraction)
        check(test_seed is None or (isinstance(test_seed, int) and not isinstance(test_seed, bool)), "data.test_seed",
              f"must be an integer or null, got {test_seed!r}")
        if source != "synthetic":
            check(test_seed is None or int(test_seed) == int(seed), "data.test_seed",
                  f"is for the synthetic source (its own generator for the test scenes); {source} draws the test part "
                  f"with the split's seed ({seed}): leave test_seed null")
            check(root is not None and str(root) != "", "data.root",
                  f"is required for source={source}: the folder of your {source.capitalize()} copy (data.root=/path)")
            check(Path(root).is_dir(), "data.root", f"not a directory: {root}")
            if objects_csv is not None:
                check(Path(objects_csv).is_file(), "data.objects_csv", f"file not found: {objects_csv}")
            if split == "object" and source == "cornell" and objects_csv is None:
                hint = Path(root) / "objects.csv"
                raise ConfigError("data.objects_csv", "split=object on Cornell needs an image_id,object_id mapping "
                                  "file (Cornell's file names do not name the object)"
                                  + (f"; found {hint}: data.objects_csv={hint}" if hint.is_file() else ""))
        aug = {**AUGMENT_DEFAULTS, **(augment or {})}
        unknown = set(aug) - set(AUGMENT_DEFAULTS)
        check(not unknown, "data.augment", f"unknown keys {sorted(unknown)}; expected {sorted(AUGMENT_DEFAULTS)}")
        check(aug["rotate"] >= 0, "data.augment.rotate", f"must be >= 0 degrees, got {aug['rotate']}")
        check(len(aug["scale"]) == 2 and 0 < aug["scale"][0] <= aug["scale"][1], "data.augment.scale",
              f"must be [lo, hi] with 0 < lo <= hi, got {aug['scale']}")
        check(aug["shift"] >= 0, "data.augment.shift", f"must be >= 0 pixels, got {aug['shift']}")
        self.source, self.input, self.image_size = source, input, int(image_size)
        self.batch_size, self.num_workers, self.seed = int(batch_size), int(num_workers), int(seed)
        self.test_seed = self.seed if test_seed is None else int(test_seed)
        self.sizes = {"train": int(n_train), "val": int(n_val), "test": int(n_test)}
        self.augment = aug
        self.generator_kwargs = dict(generator or {})
        if generator_factory is not None and not callable(generator_factory):
            raise ConfigError("data.generator_factory", f"must be a generator class (a _target_ with _partial_: true), "
                                                        f"got {generator_factory!r}")
        self.generator_factory = generator_factory or SyntheticPlanarGenerator
        self.root = root
        self.pin_memory = pin_memory
        self.split_settings = {"split": split, "folds": int(folds), "fold": int(fold),
                               "val_fraction": float(val_fraction), "test_fraction": float(test_fraction)}
        self.objects_csv = objects_csv
        self.crop = crop
        self.run_dir = run_dir
        self.split_record: dict | None = None
        self.datasets: dict[str, PlanarDataset] = {}

    @property
    def channels(self) -> int:
        return INPUT_CHANNELS[self.input]

    @property
    def pixel_size(self) -> float | None:
        """Metres per pixel of the images at the working distance (synthetic: at the table, as the
        crops keep the generator's pixels); ``None`` where the source does not say."""
        gen = getattr(self.datasets.get("train"), "generator", None)
        if gen is None and self.source == "synthetic":
            kwargs = {"size": (self.image_size, self.image_size), **self.generator_kwargs, "seed": self.seed}
            gen = self.generator_factory(**kwargs)
        return None if gen is None else float(gen.camera.height / gen.camera.fx)

    def _synthetic(self) -> dict[str, PlanarDataset]:
        kwargs = {"size": (self.image_size, self.image_size), **self.generator_kwargs, "seed": self.seed}
        try:
            gen = self.generator_factory(**kwargs)
        except (TypeError, ValueError) as exc:
            raise ConfigError("data.generator", str(exc)) from None
        test_gen = gen
        if self.test_seed != self.seed:
            test_gen = self.generator_factory(**{**kwargs, "seed": self.test_seed})
        out, start = {}, 0
        for split in ("train", "val", "test"):
            idx = range(start, start + self.sizes[split])
            start += self.sizes[split]
            out[split] = SyntheticPlanarDataset(
                test_gen if split == "test" else gen, idx, image_size=self.image_size, input=self.input, augment=self.augment, train=split == "train",
                crop=self.crop,
            )
        return out

    def _files(self) -> dict[str, PlanarDataset]:
        full = READERS[self.source](self.root, objects_csv=self.objects_csv, image_size=self.image_size, input=self.input,
                   augment=self.augment, train=False, crop=self.crop)
        st = self.split_settings
        parts = make_split(full.ids, full.object_ids, mode=st["split"], folds=st["folds"], fold=st["fold"],
                           val_fraction=st["val_fraction"], test_fraction=st["test_fraction"], seed=self.seed)
        ids, objs = full.ids, full.object_ids
        self.split_record = {
            "source": self.source,
            "root": str(Path(self.root).resolve()),
            **st,
            "seed": self.seed,
            "objects_csv": None if self.objects_csv is None else str(Path(self.objects_csv).resolve()),
            "input": self.input,
            "image_size": self.image_size,
            "crop": self.crop,
            "counts": {k: len(v) for k, v in parts.items()},
            "objects": {k: sorted({objs[i] for i in v}) for k, v in parts.items()},
            "ids": {k: [ids[i] for i in v] for k, v in parts.items()},
            "skipped": dict(full.skipped),
            "empty": list(full.empty),
            "corrupt": dict(full.corrupt),
        }
        return {k: full.subset(v, train=k == "train") for k, v in parts.items()}

    def setup(self, stage: str | None = None) -> None:
        if self.datasets:
            return
        self.datasets = self._synthetic() if self.source == "synthetic" else self._files()
        if self.split_record is not None and self.run_dir:
            trainer = getattr(self, "trainer", None)
            if trainer is None or trainer.is_global_zero:
                out = Path(self.run_dir)
                out.mkdir(parents=True, exist_ok=True)
                (out / "split.json").write_text(json.dumps(self.split_record, indent=1) + "\n")
