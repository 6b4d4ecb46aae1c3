"""Planar samples: the dataset bases, the augmentation and the collate function.

:class:`PlanarDataset` turns one raw sample of a source (depth in metres, optional RGB, grasp
rectangles in that image's pixels) into a training sample; :func:`collate_planar` stacks samples
into the batch documented in :mod:`datamodules.planar`. :class:`FilePlanarDataset` is the base of
the on-disk readers (:mod:`datamodules.planar.cornell`, :mod:`datamodules.planar.jacquard`);
:class:`SyntheticPlanarDataset` serves the generator of :mod:`datamodules.planar.synthetic`.
"""
from __future__ import annotations

import copy
import math
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from datamodules.images import image_header_problem
from datamodules.loaders import sample_rng_seed
from datamodules.splits import read_object_map
from zoo.errors import DataError
from zoo.geometry import rect_to_corners, wrap_angle
from zoo.imaging import inpaint_depth

__all__ = ["AUGMENT_DEFAULTS", "CROPS", "augment_affine", "transform_rects", "PlanarDataset", "SyntheticPlanarDataset",
           "FilePlanarDataset", "collate_planar"]

AUGMENT_DEFAULTS: dict[str, Any] = {"rotate": 180.0, "scale": (0.9, 1.1), "shift": 20.0}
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

    def __getitem__(self, key) -> dict:
        # ``key``: an index, or ``(index, epoch_seed)`` from the training loader's SeededSampler
        i, aug_seed = sample_rng_seed(key)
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
            rng = np.random.default_rng(aug_seed)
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
    """Samples ``indices`` of a :class:`~datamodules.planar.synthetic.SyntheticPlanarGenerator`.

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
    - ``empty``: ids of images left out because no positive rectangle remained;
    - ``corrupt``: image file -> why it is unreadable (its header checked when indexing).

    :meth:`subset` gives the dataset of some of the samples (the DataModule's splits).
    """

    record_affine = True
    source = "files"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.samples: list[dict] = []
        self.skipped: dict[str, int] = {}
        self.empty: list[str] = []
        self.corrupt: dict[str, str] = {}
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
        # the images this input mode reads: a corrupt header is named and the image left out now,
        # not found later by a DataLoader worker
        needed = [k for k in files if (k == "rgb" and self.input != "depth") or (k in ("tiff", "depth") and self.input != "rgb")]
        for k in needed:
            f = files[k]
            problem = image_header_problem(f) if f is not None and Path(f).is_file() else None
            if problem:
                self.corrupt[str(f)] = problem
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
        if self.corrupt:
            files = sorted(self.corrupt)
            listed = ", ".join(f"{f} ({self.corrupt[f]})" for f in files[:5])
            more = f" and {len(files) - 5} more" if len(files) > 5 else ""
            warnings.warn(f"{name}: left out {len(files)} images whose file is unreadable: {listed}{more} "
                          f"(see dataset.corrupt)", stacklevel=3)
        if not self.samples:
            raise DataError(f"{getattr(self, 'root', '')}: no image with a positive rectangle"
                            + (f" and a readable file ({len(self.corrupt)} unreadable)" if self.corrupt else ""))

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, stacklevel=3)

    def set_objects(self, mapping_file, normalise=None) -> None:
        """Take object ids from an ``image_id,object_id`` file; every image must be listed."""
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
