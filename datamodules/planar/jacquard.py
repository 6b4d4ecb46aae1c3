"""The Jacquard dataset, read as distributed, and predictions written in its grasp format.

Layout (the object folders may sit in any sub-folder, e.g. ``Jacquard_Dataset_0`` .. ``_11``)::

    ROOT/<object>/<i>_<object>_RGB.png             RGB image, 1024 × 1024
    ROOT/<object>/<i>_<object>_perfect_depth.tiff  rendered depth, float32 metres
    ROOT/<object>/<i>_<object>_stereo_depth.tiff   simulated stereo depth (not read)
    ROOT/<object>/<i>_<object>_mask.png            object mask (not read)
    ROOT/<object>/<i>_<object>_grasps.txt          one grasp per line: x;y;theta;opening;jaw

The object of an image is its folder's name, so object-wise splits need no mapping file.

Grasp lines give the centre ``x;y`` in pixels (x right, image y pointing down), ``theta`` in
degrees measured in those image axes — so a positive ``theta`` turns the grasp axis from +x
towards +y, i.e. *clockwise* on screen — the ``opening`` (along the grasp axis) and the ``jaw``
size (across it), in pixels. GraspZoo's angle is counter-clockwise on screen
(:mod:`zoo.geometry.rectangles`), hence ``angle = -radians(theta)`` (wrapped to
``[-pi/2, pi/2)``), as the GG-CNN reader flips it. :func:`read_jacquard_grasps` returns rows
``(cx, cy, angle, width, jaw)`` in the file's own pixels; :class:`JacquardDataset` rescales images
and rectangles to the DataModule's ``image_size``: the network sees the whole image, as the
GG-CNN / GR-ConvNet Jacquard readers resize it, so there is no crop to centre and ``crop=centre``
and ``crop=grasps`` give the same samples (augmentation then rotates, scales and shifts it). Depth
is in metres and RGB in ``[0, 1]`` in batches; the model normalises (depth minus its per-image
mean, clipped to ``[-1, 1]``; RGB minus its per-image channel means).

:class:`JacquardPredictionWriter` writes the top grasp of every test image in the same line
format, in the original image's pixels — the input of Jacquard's simulated grasp test
(``zoo test ... data=jacquard +jacquard_output=DIR``).
"""
from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import cv2
import lightning as L
import numpy as np

from datamodules.images import read_depth_image, read_rgb_image, read_text_lines
from datamodules.planar.base import FilePlanarDataset
from zoo.errors import DataError
from zoo.geometry import wrap_angle

__all__ = [
    "JACQUARD_SIZE",
    "JacquardDataset",
    "read_jacquard_grasps",
    "write_jacquard_grasps",
    "JacquardPredictionWriter",
    "grasps_to_source",
]

JACQUARD_SIZE = 1024
_FLOAT32_MAX = float(np.finfo(np.float32).max)
#: what :func:`read_jacquard_grasps` skips and counts
SKIPPED = "grasps with non-finite values, values beyond float32 or an opening / jaw <= 0"
_GRASPS = re.compile(r"^(.+)_grasps\.txt$")


# ------------------------------------------------------------------------------------------------
# grasp files
# ------------------------------------------------------------------------------------------------
def read_jacquard_grasps(path: str | Path, return_skipped: bool = False, warn: bool = True):
    """Read a ``*_grasps.txt`` file -> ``(G, 5)`` float32 ``(cx, cy, angle, width, jaw)``.

    In the file's own pixels; ``angle = -radians(theta)`` wrapped to ``[-pi/2, pi/2)`` (Jacquard's
    theta is clockwise on screen, GraspZoo's angle counter-clockwise). Lines with a non-finite
    value, a value beyond the float32 range or an opening or jaw that is not positive (no
    rectangle: a model would learn no positive pixel from it) are skipped, counted and warned
    about (``return_skipped=True`` returns ``(rects, n_skipped)``); a line that is not 5 numbers
    separated by ``;`` is a :class:`DataError` naming the file and line. Trailing blank lines are
    allowed.
    """
    path = Path(path)
    lines = read_text_lines(path, "grasp file")
    rows = np.empty((len(lines), 5), np.float64)
    for n, line in enumerate(lines, 1):
        f = line.strip().split(";")
        try:
            if len(f) != 5:
                raise ValueError
            rows[n - 1] = [float(v) for v in f]
        except ValueError:
            raise DataError(f"{path}:{n}: expected 'x;y;theta;opening;jaw' (5 numbers), got {line.strip()!r}") from None
    bad = ~(np.isfinite(rows) & (np.abs(rows) <= _FLOAT32_MAX)).all(1) | ~((rows[:, 3] > 0) & (rows[:, 4] > 0))
    skipped = int(bad.sum())
    if skipped and warn:
        warnings.warn(f"{path}: skipped {skipped} of {len(rows)} {SKIPPED}", stacklevel=2)
    rows = rows[~bad]
    out = np.empty((len(rows), 5), np.float32)
    out[:, 0], out[:, 1] = rows[:, 0], rows[:, 1]
    out[:, 2] = wrap_angle(-np.radians(rows[:, 2]))
    out[:, 3], out[:, 4] = rows[:, 3], rows[:, 4]
    return (out, skipped) if return_skipped else out


def write_jacquard_grasps(path: str | Path, rects: np.ndarray) -> None:
    """Write ``(G, 5)`` GraspZoo rectangles as Jacquard grasp lines ``x;y;theta;opening;jaw``.

    ``theta = -degrees(angle)``, in ``(-90, 90]`` — the inverse of :func:`read_jacquard_grasps`.
    """
    r = np.asarray(rects, np.float64).reshape(-1, 5)
    theta = np.round((-np.degrees(r[:, 2]) + 90.0) % 180.0 - 90.0, 3)   # [-90, 90) at the printed precision
    theta = np.where(theta <= -90.0, theta + 180.0, theta) + 0.0         # (-90, 90], no "-0.000"
    lines = [f"{x:.3f};{y:.3f};{t:.3f};{w:.3f};{j:.3f}\n" for (x, y, _, w, j), t in zip(r, theta)]
    Path(path).write_text("".join(lines))


# ------------------------------------------------------------------------------------------------
# dataset
# ------------------------------------------------------------------------------------------------
def _resize(img: np.ndarray, size: tuple[int, int], depth: bool) -> np.ndarray:
    """Area-average ``img`` to ``size`` = (W, H); for depth, missing pixels (0) do not count."""
    if img.shape[1] == size[0] and img.shape[0] == size[1]:
        return img
    if not depth:
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    valid = (img > 0).astype(np.float32)
    num = cv2.resize(img * valid, size, interpolation=cv2.INTER_AREA)
    den = cv2.resize(valid, size, interpolation=cv2.INTER_AREA)
    return np.where(den > 1e-6, num / np.maximum(den, 1e-6), 0.0).astype(np.float32)


class JacquardDataset(FilePlanarDataset):
    """Every image of a Jacquard copy under ``root`` (see the module docstring for the layout).

    Grasp files are read when the dataset is built; images when a sample is loaded, then resized
    (area average) so that the longer side is ``image_size``, and the rectangles with them
    (``frame`` in the loaded sample maps file pixels to the resized ones). ``object_id`` is the
    object folder's name unless ``objects_csv`` maps images (``<i>_<object>``) to objects.
    Keyword arguments as :class:`~datamodules.planar.base.PlanarDataset`.
    """

    source = "jacquard"

    def __init__(self, root: str | Path, objects_csv: str | Path | None = None, **kwargs):
        super().__init__(**kwargs)
        self.root = Path(root)
        if not self.root.is_dir():
            raise DataError(f"{self.root}: not a directory (expected the root of a Jacquard copy)")
        files = sorted((p for p in self.root.rglob("*_grasps.txt") if _GRASPS.match(p.name)),
                       key=lambda p: (p.parent.name, p.name))
        if not files:
            raise DataError(f"{self.root}: no Jacquard images found (expected <object>/<i>_<object>_grasps.txt files)")
        seen: dict[str, Path] = {}
        for gfile in files:
            sid = _GRASPS.match(gfile.name).group(1)
            if sid in seen:
                raise DataError(f"{gfile}: image {sid} is also at {seen[sid]}")
            seen[sid] = gfile
            grasps, n_bad = read_jacquard_grasps(gfile, return_skipped=True, warn=False)
            if n_bad:
                self.skipped[str(gfile)] = n_bad
            rgb = gfile.with_name(f"{sid}_RGB.png")
            tiff = gfile.with_name(f"{sid}_perfect_depth.tiff")
            if self.input != "rgb" and not tiff.is_file():
                raise DataError(f"{tiff}: depth image not found")
            if self.input != "depth" and not rgb.is_file():
                raise DataError(f"{rgb}: RGB image not found (needed for input={self.input!r})")
            self._add(sid, gfile.parent.name, gfile, grasps, np.zeros((0, 5), np.float32), rgb=rgb, tiff=tiff)
        self._report(SKIPPED)
        if objects_csv is not None:
            self.set_objects(objects_csv)

    def load(self, i: int) -> dict:
        s = self.samples[i]
        depth = read_depth_image(s["tiff"]) if self.input != "rgb" else None
        rgb = read_rgb_image(s["rgb"]) if self.input != "depth" else None
        if depth is not None and rgb is not None and depth.shape != rgb.shape[:2]:
            raise DataError(f"{s['rgb']}: RGB image is {rgb.shape[1]}x{rgb.shape[0]} but its depth image is "
                            f"{depth.shape[1]}x{depth.shape[0]}")
        h, w = (depth if depth is not None else rgb).shape[:2]
        f = self.image_size / max(h, w)
        size = (max(1, round(w * f)), max(1, round(h * f)))
        fx, fy = size[0] / w, size[1] / h
        # cv2.resize maps pixel centres: x' = (x + 0.5) * fx - 0.5
        frame = np.array([[fx, 0.0, 0.5 * fx - 0.5], [0.0, fy, 0.5 * fy - 0.5]])
        if depth is not None:
            depth = _resize(depth, size, depth=True)
        if rgb is not None:
            rgb = _resize(rgb, size, depth=False)
        g = s["grasps"].astype(np.float64).copy()
        g[:, :2] = g[:, :2] @ frame[:, :2].T + frame[:, 2]
        g[:, 3:5] *= math.sqrt(fx * fy)
        return {"depth": depth, "rgb": rgb, "grasps": g.astype(np.float32), "frame": frame,
                "id": s["id"], "object_id": s["object_id"], "path": str(s["path"])}


# ------------------------------------------------------------------------------------------------
# predictions in Jacquard's format
# ------------------------------------------------------------------------------------------------
def grasps_to_source(rects: np.ndarray, affine) -> np.ndarray:
    """Map ``(G, >=5)`` rectangles from network-input pixels back to the source file's pixels.

    ``affine``: the 6 numbers of ``batch["meta"]["affine"]`` (file pixels -> network pixels, a
    rotation, isotropic scale and shift). Extra columns (quality) are kept.
    """
    a = np.asarray(affine, np.float64).reshape(2, 3)
    lin, t = a[:, :2], a[:, 2]
    scale = math.sqrt(abs(np.linalg.det(lin)))
    rot = math.atan2(lin[0, 1], lin[0, 0])   # counter-clockwise on screen (cv2.getRotationMatrix2D)
    r = np.asarray(rects, np.float64).copy()
    r[:, :2] = (r[:, :2] - t) @ np.linalg.inv(lin).T
    r[:, 2] = wrap_angle(r[:, 2] - rot)
    r[:, 3:5] /= scale
    return r


class JacquardPredictionWriter(L.Callback):
    """Write each test image's predicted grasps to ``DIR/<id>_grasps.txt`` in Jacquard's format.

    Reads the ``{"grasps": (B, k, 6)}`` that the planar modules' ``test_step`` returns (network
    pixels) and ``batch["meta"]["affine"]`` to map them back to the original image's pixels. An
    image whose prediction is empty (no peak above the quality threshold) gets an empty file and
    is counted in ``no_grasp``.
    """

    def __init__(self, out_dir: str | Path):
        super().__init__()
        self.out_dir = Path(out_dir)
        self.written = 0
        self.no_grasp: list[str] = []

    def on_test_start(self, trainer, pl_module) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)

    def on_test_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        meta = batch["meta"]
        if "affine" not in meta:
            raise DataError("jacquard_output: the test batches carry no meta['affine'] (use data=jacquard)")
        if not isinstance(outputs, dict) or "grasps" not in outputs:
            raise ValueError("jacquard_output: the model's test_step must return {'grasps': (B, k, 6)}")
        preds = outputs["grasps"].detach().float().cpu().numpy()
        for b, sid in enumerate(meta["id"]):
            rows = preds[b][np.isfinite(preds[b]).all(1)]
            if len(rows) == 0:
                self.no_grasp.append(sid)
            rows = grasps_to_source(rows[:, :5], meta["affine"][b]) if len(rows) else np.zeros((0, 5))
            write_jacquard_grasps(self.out_dir / f"{sid}_grasps.txt", rows)
            self.written += 1

    def on_test_end(self, trainer, pl_module) -> None:
        if self.no_grasp:
            warnings.warn(f"jacquard_output: {len(self.no_grasp)} of {self.written} test images have no grasp "
                          f"above the quality threshold (empty files), e.g. {self.no_grasp[0]}", stacklevel=2)
