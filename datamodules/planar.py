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

import math
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from zoo.errors import ConfigError, check
from zoo.geometry import wrap_angle
from zoo.planar.preprocess import INPUT_CHANNELS, inpaint_depth

__all__ = ["AUGMENT_DEFAULTS", "augment_affine", "PlanarDataset", "SyntheticPlanarDataset", "collate_planar", "PlanarGraspDataModule"]

AUGMENT_DEFAULTS: dict[str, Any] = {"rotate": 180.0, "scale": (0.9, 1.1), "shift": 20.0}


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
    (H, W, 3) uint8 or None, ``grasps`` (G, 5) float32, ``id``, ``object_id`` and ``path``.
    """

    def __init__(self, image_size: int = 300, input: str = "depth", augment: dict | None = None, train: bool = False):
        self.image_size = int(image_size)
        self.input = input
        self.train = train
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
        transforms = [(0.0, 1.0, (0.0, 0.0))]
        if self.train:
            # the global torch RNG is seeded by Lightning per run and per worker
            rng = np.random.default_rng(int(torch.randint(0, 2**31 - 1, (1,)).item()))
            transforms.insert(0, self._draw_transform(rng))
        for rot, scale, shift in transforms:
            m = augment_affine(h, w, self.image_size, rot, scale, shift)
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
        return {
            "image": torch.from_numpy(np.concatenate(chans, 0).astype(np.float32)),
            "grasps": torch.from_numpy(g.astype(np.float32)),
            "meta": {"id": raw["id"], "object_id": raw.get("object_id", raw["id"]), "path": raw.get("path", "")},
        }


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


def collate_planar(items: list[dict]) -> dict:
    """Stack samples; pad ``grasps`` with NaN rows to the largest count in the batch."""
    g = max(1, max(len(it["grasps"]) for it in items))
    grasps = torch.full((len(items), g, 5), math.nan)
    for k, it in enumerate(items):
        grasps[k, : len(it["grasps"])] = it["grasps"]
    meta = {key: [it["meta"][key] for it in items] for key in items[0]["meta"]}
    return {"image": torch.stack([it["image"] for it in items]), "grasps": grasps, "meta": meta}


class PlanarGraspDataModule(L.LightningDataModule):
    """Planar grasp data from a configured source.

    Args:
        source: ``synthetic`` (procedural scenes, see :mod:`datamodules.synthetic_planar`).
        input: ``depth`` | ``rgb`` | ``rgbd``.
        image_size: side of the square crop fed to the network (300 as in GG-CNN).
        batch_size, num_workers: loader settings (workers are persistent).
        seed: seed of the generator (and of the splits of file-based sources).
        n_train, n_val, n_test: split sizes for the synthetic source.
        augment: ``rotate`` (max degrees, uniform ±), ``scale`` ([lo, hi]), ``shift`` (max pixels);
            applied to training samples only, image and rectangles together.
        generator: keyword arguments of the synthetic generator (its ``size`` defaults to
            ``image_size``).
    """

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
    ):
        super().__init__()
        check(source in ("synthetic",), "data.source", f"unknown source {source!r}; expected one of: synthetic")
        check(input in INPUT_CHANNELS, "data.input", f"must be one of {sorted(INPUT_CHANNELS)}, got {input!r}")
        check(int(image_size) >= 32, "data.image_size", f"must be >= 32 pixels, got {image_size}")
        check(int(batch_size) >= 1, "data.batch_size", f"must be >= 1, got {batch_size}")
        check(int(num_workers) >= 0, "data.num_workers", f"must be >= 0, got {num_workers}")
        for key, n in (("n_train", n_train), ("n_val", n_val), ("n_test", n_test)):
            check(int(n) >= 1, f"data.{key}", f"must be >= 1, got {n}")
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
        self.datasets: dict[str, PlanarDataset] = {}

    @property
    def channels(self) -> int:
        return INPUT_CHANNELS[self.input]

    def _synthetic(self) -> dict[str, PlanarDataset]:
        from datamodules.synthetic_planar import SyntheticPlanarGenerator

        kwargs = {"size": (self.image_size, self.image_size), **self.generator_kwargs, "seed": self.seed}
        try:
            gen = SyntheticPlanarGenerator(**kwargs)
        except (TypeError, ValueError) as exc:
            raise ConfigError("data.generator", str(exc)) from None
        out, start = {}, 0
        for split in ("train", "val", "test"):
            idx = range(start, start + self.sizes[split])
            start += self.sizes[split]
            out[split] = SyntheticPlanarDataset(
                gen, idx, image_size=self.image_size, input=self.input, augment=self.augment, train=split == "train"
            )
        return out

    def setup(self, stage: str | None = None) -> None:
        if not self.datasets:
            self.datasets = self._synthetic()

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        self.setup()
        return DataLoader(
            self.datasets[split],
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            collate_fn=collate_planar,
            pin_memory=self.pin_memory,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)
