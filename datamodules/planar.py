"""The planar grasp DataModule and its batch contract.

Every planar source (the synthetic generator here; the Cornell and Jacquard readers) yields raw
geometry: a depth image in metres, optionally an RGB image, and the positive grasp rectangles in
that image's pixels. The dataset turns it into one training sample — missing depth inpainted,
image and rectangles augmented together (rotation, scale, shift), cropped to ``image_size`` —
and :func:`collate_planar` stacks samples into the batch of DESIGN.md:

- ``image``: float32 ``(B, C, H, W)``; channel 0 is depth in metres (before normalisation, which
  the model does) for ``input=depth|rgbd``; RGB channels are in ``[0, 1]``;
- ``grasps``: float32 ``(B, G, 5)`` rows ``(cx, cy, angle, width, jaw)``, padded with NaN rows;
- ``meta``: dict of lists — ``id``, ``object_id``, ``path``.
"""
from __future__ import annotations

import copy
import json
import math
import warnings
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from torch.utils.data import Dataset

from datamodules.loaders import SplitLoaders
from zoo.errors import ConfigError, DataError, check
from zoo.geometry import rect_to_corners, wrap_angle
from zoo.planar.preprocess import INPUT_CHANNELS, inpaint_depth

__all__ = [
    "AUGMENT_DEFAULTS", "SOURCES", "CROPS", "augment_affine", "transform_rects", "PlanarDataset", "SyntheticPlanarDataset",
    "FilePlanarDataset", "collate_planar", "PlanarGraspDataModule",
]

AUGMENT_DEFAULTS: dict[str, Any] = {"rotate": 180.0, "scale": (0.9, 1.1), "shift": 20.0}
SOURCES = ("synthetic", "cornell", "jacquard")
CROPS = ("centre", "grasps")


def augment_affine(
    height: int, width: int, out_size: int, rotate_deg: float = 0.0, scale: float = 1.0, shift: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """2×3 affine map from a ``height × width`` source to an ``out_size`` square crop.

    The source point ``centre + shift`` lands on the crop's centre; the image is rotated
    counter-clockwise on screen by ``rotate_deg`` and scaled by ``scale`` about it.
    """
    cx, cy = (width - 1) / 2 + shift[0], (height - 1) / 2 + shift[1]
    m = cv2.getRotationMatrix2D((cx, cy), rotate_deg, scale)
    m[:, 2] += np.array([(out_size - 1) / 2 - cx, (out_size - 1) / 2 - cy])
    return m


def transform_rects(rects: np.ndarray, m: np.ndarray, rotate_deg: float, scale: float) -> np.ndarray:
    """Apply the affine ``m`` (built by :func:`augment_affine`) to ``(G, 5)`` rectangles."""
    out = rects.copy()
    out[:, :2] = rects[:, :2] @ m[:, :2].T + m[:, 2]
    out[:, 2] = wrap_angle(rects[:, 2] + math.radians(rotate_deg))
    out[:, 3:5] = rects[:, 3:5] * scale
    return out


class PlanarDataset(Dataset):
    """Base of the planar datasets: subclasses implement ``__len__`` and ``load(i)``.

    ``load`` returns a dict with ``depth`` (H, W) float32 metres (0/NaN = missing), ``rgb``
    (H, W, 3) uint8 or None, ``grasps`` (G, 5) float32, ``id``, ``object_id`` and ``path``; and
    optionally ``frame``, the 2×3 affine from the source file's pixels to those of the arrays
    returned (a reader that resizes on load, as the Jacquard one does; identity by default).

    The crop (``image_size`` square, source pixels at scale 1) is centred on:

    - ``crop="centre"`` (default): the image centre. It does not look at the labels, so it is
      the honest choice at test time;
    - ``crop="grasps"``: the mean of the ground-truth rectangles' corners, moved as little as
      needed to keep the crop inside the image — what the GG-CNN and GR-ConvNet Cornell readers
      do in every split, test included. It uses the ground truth to decide where to look, so
      test numbers obtained with it are optimistic; it is here to reproduce published numbers.

    Training samples then get a random rotation, scale and shift about that centre.
    """

    #: file-based readers set this: ``meta`` then also carries ``affine``, the 2×3 map (6 floats,
    #: row-major) from the source file's pixels to the network-input pixels of the sample
    record_affine: bool = False

    def __init__(self, image_size: int = 300, input: str = "depth", augment: dict | None = None, train: bool = False,
                 crop: str = "centre"):
        if crop not in CROPS:
            raise ValueError(f"crop must be one of {list(CROPS)}, got {crop!r}")
        self.image_size = int(image_size)
        self.input = input
        self.train = train
        self.crop = crop
        self.augment = {**AUGMENT_DEFAULTS, **(augment or {})}

    def load(self, i: int) -> dict:
        raise NotImplementedError

    def _draw_transform(self, rng: np.random.Generator) -> tuple[float, float, tuple[float, float]]:
        a = self.augment
        rot = float(rng.uniform(-a["rotate"], a["rotate"])) if a["rotate"] else 0.0
        lo, hi = a["scale"]
        scale = float(rng.uniform(lo, hi))
        s = float(a["shift"])
        shift = (float(rng.uniform(-s, s)), float(rng.uniform(-s, s))) if s else (0.0, 0.0)
        return rot, scale, shift

    def __getitem__(self, i: int) -> dict:
        raw = self.load(i)
        depth = inpaint_depth(raw["depth"]) if self.input != "rgb" else None
        rgb = raw.get("rgb")
        if self.input != "depth" and rgb is None:
            raise ValueError(f"{raw.get('path') or raw['id']}: input={self.input!r} needs an RGB image, none found")
        h, w = (depth if depth is not None else rgb).shape[:2]
        grasps = np.asarray(raw["grasps"], dtype=np.float32).reshape(-1, 5)
        base = self._crop_offset(grasps, h, w)
        transforms = [(0.0, 1.0, (0.0, 0.0))]
        if self.train:
            # the global torch RNG is seeded by Lightning per run and per worker
            rng = np.random.default_rng(int(torch.randint(0, 2**31 - 1, (1,)).item()))
            transforms.insert(0, self._draw_transform(rng))
        for rot, scale, shift in transforms:
            m = augment_affine(h, w, self.image_size, rot, scale, (base[0] + shift[0], base[1] + shift[1]))
            g = transform_rects(grasps, m, rot, scale)
            inside = (g[:, 0] >= 0) & (g[:, 0] <= self.image_size - 1) & (g[:, 1] >= 0) & (g[:, 1] <= self.image_size - 1)
            if inside.any() or len(grasps) == 0:
                break   # an augmentation that pushes every grasp out of the crop falls back to the plain crop
        g = g[inside]
        size = (self.image_size, self.image_size)
        chans = []
        if depth is not None:
            chans.append(cv2.warpAffine(depth, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[None])
        if self.input != "depth":
            c = cv2.warpAffine(np.ascontiguousarray(rgb), m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            chans.append(np.transpose(c.astype(np.float32) / 255.0, (2, 0, 1)))
        meta = {"id": raw["id"], "object_id": raw.get("object_id", raw["id"]), "path": raw.get("path", "")}
        if self.record_affine:
            frame = np.asarray(raw.get("frame", np.eye(2, 3)), np.float64)
            total = m @ np.vstack([frame, [0.0, 0.0, 1.0]])
            meta["affine"] = [float(v) for v in total.ravel()]
        return {
            "image": torch.from_numpy(np.concatenate(chans, 0).astype(np.float32)),
            "grasps": torch.from_numpy(g.astype(np.float32)),
            "meta": meta,
        }

    def _crop_offset(self, grasps: np.ndarray, h: int, w: int) -> tuple[float, float]:
        """Offset of the crop centre from the image centre (``(0, 0)`` for ``crop="centre"``)."""
        if self.crop == "centre" or len(grasps) == 0:
            return 0.0, 0.0
        centre = rect_to_corners(grasps.astype(np.float64)).reshape(-1, 2).mean(0)
        out = []
        for c, n in ((centre[0], w), (centre[1], h)):
            half = (self.image_size - 1) / 2
            lo, hi = half, n - 1 - half   # crop inside the image where it fits, as the references clamp it
            c = float(np.clip(c, lo, hi)) if lo <= hi else (n - 1) / 2
            out.append(c - (n - 1) / 2)
        return out[0], out[1]


class SyntheticPlanarDataset(PlanarDataset):
    """Samples ``indices`` of a :class:`~datamodules.synthetic_planar.SyntheticPlanarGenerator`.

    Each sample is a pure function of the generator's seed and its index, so the data are the
    same whatever the number of workers or the order of access.
    """

    def __init__(self, generator, indices, **kwargs):
        super().__init__(**kwargs)
        self.generator = generator
        self.indices = list(indices)

    def __len__(self) -> int:
        return len(self.indices)

    def load(self, i: int) -> dict:
        index = self.indices[i]
        s = self.generator.sample(index)
        sid = f"synthetic-{self.generator.seed}-{index:06d}"
        return {"depth": s["depth"], "rgb": s["rgb"], "grasps": s["grasps"], "id": sid, "object_id": sid, "path": ""}


class FilePlanarDataset(PlanarDataset):
    """Base of the readers of on-disk datasets (Cornell, Jacquard): an index of samples.

    A subclass scans its root in ``__init__``, calling :meth:`_add` per image (rectangles are read
    then, so a malformed file fails before any training) and :meth:`_report` at the end, and
    implements ``load(i)``. The index is a list of dicts ``self.samples`` with at least ``id``,
    ``object_id``, ``path``, ``grasps`` and ``negatives``. Bad items are never dropped in silence:

    - ``skipped``: rectangle file -> number of rectangles skipped in it (e.g. NaN corners);
    - ``empty``: ids of images left out because no positive rectangle remained.

    :meth:`subset` gives the dataset of some of the samples (the DataModule's splits).
    """

    record_affine = True
    source = "files"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.samples: list[dict] = []
        self.skipped: dict[str, int] = {}
        self.empty: list[str] = []
        self._warned: set[str] = set()

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def ids(self) -> list[str]:
        return [s["id"] for s in self.samples]

    @property
    def object_ids(self) -> list[str]:
        return [s["object_id"] for s in self.samples]

    def negatives(self, i: int) -> np.ndarray:
        """Negative rectangles of sample ``i`` (file pixels; loaded, never used as positives)."""
        return self.samples[i]["negatives"]

    def _add(self, sid: str, object_id: str, path, grasps: np.ndarray, negatives: np.ndarray, **files) -> None:
        if len(grasps) == 0:
            self.empty.append(sid)
            return
        self.samples.append({"id": sid, "object_id": str(object_id), "path": path, "grasps": grasps,
                             "negatives": negatives, **files})

    def _report(self, what: str) -> None:
        """Warn once about everything skipped while scanning (names the files and counts)."""
        name = type(self).__name__
        if self.skipped:
            files = sorted(self.skipped)
            listed = ", ".join(f"{f} ({self.skipped[f]})" for f in files[:5])
            more = f" and {len(files) - 5} more files" if len(files) > 5 else ""
            warnings.warn(f"{name}: skipped {sum(self.skipped.values())} {what} in {len(files)} files: "
                          f"{listed}{more} (see dataset.skipped)", stacklevel=3)
        if self.empty:
            listed = ", ".join(self.empty[:5]) + (f" and {len(self.empty) - 5} more" if len(self.empty) > 5 else "")
            warnings.warn(f"{name}: left out {len(self.empty)} images with no positive rectangle: {listed} "
                          f"(see dataset.empty)", stacklevel=3)
        if not self.samples:
            raise DataError(f"{getattr(self, 'root', '')}: no image with a positive rectangle")

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, stacklevel=3)

    def set_objects(self, mapping_file, normalise=None) -> None:
        """Take object ids from an ``image_id,object_id`` file; every image must be listed."""
        from datamodules.splits import read_object_map

        mapping = read_object_map(mapping_file, normalise=normalise)
        missing = [s["id"] for s in self.samples if s["id"] not in mapping]
        if missing:
            listed = ", ".join(missing[:5]) + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
            raise DataError(f"{mapping_file}: no object id for {len(missing)} of {len(self.samples)} images: {listed}")
        for s in self.samples:
            s["object_id"] = mapping[s["id"]]

    def subset(self, indices, train: bool | None = None) -> "FilePlanarDataset":
        """A dataset of ``samples[i] for i in indices`` (sharing files and settings)."""
        out = copy.copy(self)
        out.samples = [self.samples[i] for i in indices]
        out._warned = self._warned
        if train is not None:
            out.train = bool(train)
        return out


def collate_planar(items: list[dict]) -> dict:
    """Stack samples; pad ``grasps`` with NaN rows to the largest count in the batch."""
    g = max(1, max(len(it["grasps"]) for it in items))
    grasps = torch.full((len(items), g, 5), math.nan)
    for k, it in enumerate(items):
        grasps[k, : len(it["grasps"])] = it["grasps"]
    meta = {key: [it["meta"][key] for it in items] for key in items[0]["meta"]}
    return {"image": torch.stack([it["image"] for it in items]), "grasps": grasps, "meta": meta}


class PlanarGraspDataModule(SplitLoaders, L.LightningDataModule):
    """Planar grasp data from a configured source.

    Args:
        source: ``synthetic`` (procedural scenes, see :mod:`datamodules.synthetic_planar`),
            ``cornell`` (:mod:`datamodules.cornell`) or ``jacquard`` (:mod:`datamodules.jacquard`).
        input: ``depth`` (1 channel) | ``rgb`` (3) | ``rgbd`` (4, depth first). Batches carry depth
            in metres and RGB in ``[0, 1]``; the model normalises them as GG-CNN / GR-ConvNet do
            (depth minus its per-image mean, clipped to ``[-1, 1]``; RGB minus its per-image
            channel means — :func:`zoo.planar.preprocess.normalise_image`).
        image_size: side of the square crop fed to the network (300 as in GG-CNN). Cornell: a
            crop of native pixels; Jacquard: the whole image resized to this side.
        batch_size, num_workers: loader settings (workers are persistent).
        seed: seed of the generator (and of the splits of file-based sources).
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
        n_train: int = 2000,
        n_val: int = 200,
        n_test: int = 200,
        augment: dict | None = None,
        generator: dict | None = None,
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
        from datamodules.splits import _check_settings

        check(source in SOURCES, "data.source", f"unknown source {source!r}; expected one of: {', '.join(SOURCES)}")
        check(input in INPUT_CHANNELS, "data.input", f"must be one of {sorted(INPUT_CHANNELS)}, got {input!r}")
        check(int(image_size) >= 32, "data.image_size", f"must be >= 32 pixels, got {image_size}")
        check(int(batch_size) >= 1, "data.batch_size", f"must be >= 1, got {batch_size}")
        check(int(num_workers) >= 0, "data.num_workers", f"must be >= 0, got {num_workers}")
        for key, n in (("n_train", n_train), ("n_val", n_val), ("n_test", n_test)):
            check(int(n) >= 1, f"data.{key}", f"must be >= 1, got {n}")
        check(crop in CROPS, "data.crop", f"must be one of {list(CROPS)}, got {crop!r}")
        _check_settings(split, folds, fold, val_fraction, test_fraction)
        if source != "synthetic":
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
        self.sizes = {"train": int(n_train), "val": int(n_val), "test": int(n_test)}
        self.augment = aug
        self.generator_kwargs = dict(generator or {})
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

    def _synthetic(self) -> dict[str, PlanarDataset]:
        from datamodules.synthetic_planar import SyntheticPlanarGenerator

        kwargs = {"size": (self.image_size, self.image_size), **self.generator_kwargs, "seed": self.seed}
        views = kwargs.pop("views", "top")      # ortho: the scenes as orthographic views (datamodules/ortho_views.py)
        if views not in ("top", "ortho"):
            raise ConfigError("data.generator.views", f"must be top or ortho, got {views!r}")
        make = SyntheticPlanarGenerator
        if views == "ortho":
            from datamodules.ortho_views import OrthoViewGenerator as make
        try:
            gen = make(**kwargs)
        except (TypeError, ValueError) as exc:
            raise ConfigError("data.generator", str(exc)) from None
        out, start = {}, 0
        for split in ("train", "val", "test"):
            idx = range(start, start + self.sizes[split])
            start += self.sizes[split]
            out[split] = SyntheticPlanarDataset(
                gen, idx, image_size=self.image_size, input=self.input, augment=self.augment, train=split == "train",
                crop=self.crop,
            )
        return out

    def _files(self) -> dict[str, PlanarDataset]:
        from datamodules.splits import make_split

        if self.source == "cornell":
            from datamodules.cornell import CornellDataset as cls
        else:
            from datamodules.jacquard import JacquardDataset as cls
        full = cls(self.root, objects_csv=self.objects_csv, image_size=self.image_size, input=self.input,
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
