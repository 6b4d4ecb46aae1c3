"""The Cornell Grasping Dataset, read as distributed.

Layout (any folder depth under the root; the distribution uses numbered folders ``01`` .. ``10``)::

    ROOT/01/pcd0100r.png        RGB image, 640 × 480
    ROOT/01/pcd0100.txt         PCD v0.7 ASCII point cloud, fields ``x y z rgb index`` (millimetres)
    ROOT/01/pcd0100cpos.txt     positive rectangles: 4 lines ``x y`` per rectangle
    ROOT/01/pcd0100cneg.txt     negative rectangles, same format
    ROOT/01/pcd0100d.tiff       depth image, float32 metres — written by `zoo data convert cornell ROOT`

Conventions, as the GG-CNN line of readers interprets the files:

- a point's pixel is given by its ``index`` field: ``row = index // 640``, ``col = index % 640``
  (the image width; taken from the RGB image when there is one);
- the depth of a pixel is the point's distance from the camera, ``sqrt(x² + y² + z²) / 1000``
  metres; pixels without a point are missing and are inpainted with OpenCV when converting;
- a rectangle is 4 corner lines; corners 0 → 1 are one gripper plate edge and run along the grasp
  axis (their length is the opening, their direction the angle), 1 → 2 along the jaw — the corner
  order of :func:`zoo.geometry.rect_to_corners`, so :func:`read_cornell_rectangles` gives rows
  ``(cx, cy, angle, width, jaw)`` in the file's own image pixels (angle counter-clockwise on
  screen, in ``[-pi/2, pi/2)``).

The real files contain a few rectangles with ``NaN`` corners (e.g. in ``pcd0132cpos.txt`` and
``pcd0165cpos.txt``): those groups are skipped, counted, and reported in a warning naming the
file. A malformed line or a last group of fewer than 4 corners is a :class:`~zoo.errors.DataError`
naming the file and line. Negative rectangles are read and kept on the dataset
(:meth:`CornellDataset.negatives`) but never used as positives.

Samples are batched as :mod:`datamodules.planar` documents: depth in metres and RGB in ``[0, 1]``;
normalisation (depth minus its per-image mean, clipped to ``[-1, 1]``; RGB minus its per-image
channel means) is the model's job (:func:`zoo.planar.preprocess.normalise_image`). The crop is a
``image_size`` square of native pixels (300 × 300 as in GG-CNN), centred on the image centre by
default or on the ground-truth rectangles with ``crop="grasps"`` (what the reference readers do,
test time included; see :class:`~datamodules.planar.base.PlanarDataset`).
"""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import cv2
import numpy as np

from datamodules.images import check_image_size, read_depth_image, read_rgb_image, read_text_lines
from datamodules.planar.base import FilePlanarDataset
from zoo.errors import DataError
from zoo.geometry import rect_from_corners
from zoo.imaging import inpaint_depth

__all__ = [
    "CORNELL_SHAPE",
    "CornellDataset",
    "read_cornell_rectangles",
    "read_pcd",
    "pcd_to_depth",
    "convert_cornell",
    "cornell_id",
]

CORNELL_SHAPE = (480, 640)  # (H, W)
_CPOS = re.compile(r"^pcd(\d+)cpos\.txt$")
_PCD = re.compile(r"^pcd(\d+)\.txt$")


def cornell_id(name: str) -> str:
    """Normalise an image id: ``100``, ``0100``, ``pcd0100`` and ``pcd0100r.png`` all give ``pcd0100``."""
    m = re.fullmatch(r"(?:pcd)?(\d+)(?:r\.png|d\.tiff|cpos\.txt|cneg\.txt|\.txt)?", str(name).strip())
    return f"pcd{int(m.group(1)):04d}" if m else str(name).strip()


# ------------------------------------------------------------------------------------------------
# rectangles
# ------------------------------------------------------------------------------------------------
def read_cornell_rectangles(path: str | Path, return_skipped: bool = False, warn: bool = True):
    """Read a ``pcdNNNNcpos.txt`` / ``cneg.txt`` file -> ``(G, 5)`` float32 rectangles.

    Rows ``(cx, cy, angle, width, jaw)`` in the file's own image pixels. Groups with a NaN (or
    infinite) coordinate are skipped and counted; a warning names the file and the count (unless
    ``warn=False``, for callers that report it themselves). With ``return_skipped=True`` the
    function returns ``(rects, n_skipped)``. Trailing blank lines are
    allowed; any other line that is not two numbers, or a last group of fewer than 4 corners, is
    a :class:`DataError` naming the file and line.
    """
    path = Path(path)
    lines = read_text_lines(path, "rectangle file")
    values = np.empty((len(lines), 2), np.float64)
    for n, line in enumerate(lines, 1):
        f = line.split()
        try:
            if len(f) != 2:
                raise ValueError
            values[n - 1] = float(f[0]), float(f[1])
        except ValueError:
            raise DataError(f"{path}:{n}: expected a corner 'x y' (two numbers), got {line.strip()!r}") from None
    if len(lines) % 4:
        k = len(lines) % 4
        first = len(lines) - k + 1
        raise DataError(
            f"{path}:{len(lines)}: truncated rectangle: the last group (lines {first}-{len(lines)}) "
            f"has {k} of 4 corners"
        )
    corners = values.reshape(-1, 4, 2)
    bad = ~np.isfinite(corners).all(axis=(1, 2))
    skipped = int(bad.sum())
    if skipped and warn:
        warnings.warn(f"{path}: skipped {skipped} of {len(corners)} rectangles with NaN corners", stacklevel=2)
    rects = rect_from_corners(corners[~bad]).astype(np.float32).reshape(-1, 5)
    return (rects, skipped) if return_skipped else rects


# ------------------------------------------------------------------------------------------------
# point clouds
# ------------------------------------------------------------------------------------------------
def read_pcd(path: str | Path) -> tuple[list[str], np.ndarray, int]:
    """Read a PCD (v0.7) file, ``DATA ascii`` or ``DATA binary`` (what ``zoo data make synthetic_planar``
    writes by default) -> ``(fields, data (N, F) float64, first data line number)``."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: point cloud not found")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataError(f"{path}: not a readable PCD file ({exc})") from None
    head = raw.split(b"\nDATA binary", 1)
    if len(head) == 2 and b"\nDATA ascii" not in head[0]:
        return _read_binary_pcd(path, raw)
    try:
        lines = raw.decode().splitlines()
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a readable ASCII PCD file ({exc})") from None
    fields: list[str] | None = None
    start = None
    for n, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        key, _, rest = s.partition(" ")
        if key == "FIELDS":
            fields = rest.split()
        elif key == "DATA":
            if rest.strip() != "ascii":
                raise DataError(f"{path}:{n}: only ASCII and binary PCD files are supported, got 'DATA {rest.strip()}'")
            start = n + 1
            break
        elif not key.isupper():
            raise DataError(f"{path}:{n}: expected a PCD header line or 'DATA ascii', got {s[:60]!r}")
    if start is None:
        raise DataError(f"{path}: not a PCD file (no 'DATA ascii' line)")
    if fields is None or not {"x", "y", "z", "index"} <= set(fields):
        raise DataError(f"{path}: PCD FIELDS must include x y z index, got {fields}")
    body = lines[start - 1:]
    while body and not body[-1].strip():
        body.pop()
    nf = len(fields)
    try:
        data = np.loadtxt(body, dtype=np.float64, ndmin=2, comments=None) if body else np.zeros((0, nf))
        if data.shape[1] != nf:
            raise ValueError
    except ValueError:
        for k, line in enumerate(body):
            f = line.split()
            try:
                if len(f) != nf:
                    raise ValueError
                [float(v) for v in f]
            except ValueError:
                raise DataError(f"{path}:{start + k}: expected {nf} numbers ({' '.join(fields)}), got {line.strip()[:80]!r}") from None
        raise DataError(f"{path}: could not parse the point data") from None
    return fields, data, start


_PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
              ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8"}


def _read_binary_pcd(path: Path, raw: bytes) -> tuple[list[str], np.ndarray, int]:
    """:func:`read_pcd` of a ``DATA binary`` file (little-endian records, one value per field)."""
    end = raw.index(b"\nDATA binary") + 1
    stop = raw.find(b"\n", end)
    if stop < 0:
        raise DataError(f"{path}: binary PCD ends in its DATA line")
    header: dict[str, list[str]] = {}
    lines = raw[:stop].decode("ascii", errors="replace").splitlines()
    for n, line in enumerate(lines, 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        key, *vals = s.split()
        if not key.isupper():
            raise DataError(f"{path}:{n}: expected a PCD header line or 'DATA binary', got {s[:60]!r}")
        header[key] = vals
    fields = header.get("FIELDS")
    if not fields or not {"x", "y", "z", "index"} <= set(fields):
        raise DataError(f"{path}: PCD FIELDS must include x y z index, got {fields}")
    sizes, types = header.get("SIZE", []), header.get("TYPE", [])
    counts = header.get("COUNT", ["1"] * len(fields))
    if not (len(sizes) == len(types) == len(counts) == len(fields)) or any(c != "1" for c in counts):
        raise DataError(f"{path}: binary PCD needs one SIZE, TYPE and COUNT 1 per field (FIELDS {' '.join(fields)})")
    try:
        dtype = np.dtype([(f"f{k}", _PCD_TYPES[(t, int(z))]) for k, (t, z) in enumerate(zip(types, sizes))])
        points = int(header.get("POINTS", ["-1"])[0])
    except (KeyError, ValueError):
        raise DataError(f"{path}: unsupported PCD SIZE {' '.join(sizes)} / TYPE {' '.join(types)}") from None
    body = raw[stop + 1:]
    if points < 0 or len(body) != points * dtype.itemsize:
        raise DataError(f"{path}: binary PCD holds {len(body)} data bytes, POINTS {points} x {dtype.itemsize} bytes expected")
    records = np.frombuffer(body, dtype)
    data = np.stack([records[name].astype(np.float64) for name in dtype.names], 1) if points else np.zeros((0, len(fields)))
    return fields, data, len(lines) + 1


def pcd_to_depth(path: str | Path, shape: tuple[int, int] = CORNELL_SHAPE) -> np.ndarray:
    """Cornell point cloud -> ``shape`` float32 depth image, metres, 0 where no point.

    Pixel of a point: ``row = index // W``, ``col = index % W``; depth: its distance from the
    camera, ``sqrt(x² + y² + z²) / 1000`` (millimetres to metres), as the GG-CNN reader computes
    it. Points with a non-finite coordinate are left out; an index outside the image is a
    :class:`DataError` naming the file and line.
    """
    fields, data, start = read_pcd(path)
    h, w = shape
    xyz = data[:, [fields.index(c) for c in "xyz"]]
    index = data[:, fields.index("index")]
    ok = np.isfinite(xyz).all(1)
    bad = ~np.isfinite(index) | (index < 0) | (index >= h * w) | (index != np.round(index))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise DataError(f"{path}:{start + k}: point index {data[k, fields.index('index')]:g} is not a pixel of a {w}x{h} image")
    idx = index[ok].astype(np.int64)
    depth = np.zeros(h * w, np.float32)
    depth[idx] = (np.sqrt((xyz[ok] ** 2).sum(1)) / 1000.0).astype(np.float32)
    return depth.reshape(h, w)


def _image_shape(rgb_path: Path, default=CORNELL_SHAPE) -> tuple[int, int]:
    if rgb_path.is_file():
        check_image_size(rgb_path)
        img = cv2.imread(str(rgb_path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DataError(f"{rgb_path}: not a readable image (corrupt or unsupported encoding)")
        return int(img.shape[0]), int(img.shape[1])
    return default


def convert_cornell(root: str | Path, force: bool = False, progress: bool = True) -> dict:
    """Write ``pcdNNNNd.tiff`` (float32 metres, holes inpainted) next to every ``pcdNNNN.txt``.

    Existing tiffs are kept unless ``force``. The image size is the RGB image's (640 × 480 when
    there is none). Returns ``{"converted": n, "skipped": n, "files": [...]}``.
    """
    root = Path(root)
    if not root.is_dir():
        raise DataError(f"{root}: not a directory (expected the root of a Cornell copy)")
    clouds = sorted((p for p in root.rglob("pcd*.txt") if _PCD.match(p.name)), key=lambda p: p.name)
    if not clouds:
        raise DataError(f"{root}: no Cornell point clouds found (expected NN/pcdNNNN.txt files)")
    done, skipped, written = 0, 0, []

    def one(pcd: Path) -> None:
        nonlocal done, skipped
        out = pcd.with_name(pcd.stem + "d.tiff")
        if out.exists() and not force:
            skipped += 1
            return
        depth = pcd_to_depth(pcd, _image_shape(pcd.with_name(pcd.stem + "r.png")))
        if not (depth > 0).any():
            raise DataError(f"{pcd}: point cloud has no valid point")
        if not cv2.imwrite(str(out), inpaint_depth(depth).astype(np.float32)):
            raise DataError(f"{out}: could not write the depth image")
        done += 1
        written.append(str(out))

    if progress:
        from rich.progress import Progress

        with Progress() as bar:
            task = bar.add_task("Cornell point clouds -> depth", total=len(clouds))
            for pcd in clouds:
                one(pcd)
                bar.advance(task)
    else:
        for pcd in clouds:
            one(pcd)
    return {"converted": done, "skipped": skipped, "files": written}


# ------------------------------------------------------------------------------------------------
# dataset
# ------------------------------------------------------------------------------------------------
class CornellDataset(FilePlanarDataset):
    """Every image of a Cornell copy under ``root`` (see the module docstring for the layout).

    Rectangle files are read (and checked) when the dataset is built; images when a sample is
    loaded. Depth comes from ``pcdNNNNd.tiff`` when present, otherwise from the point cloud (slow:
    run ``zoo data convert cornell ROOT`` once). ``skipped`` maps each rectangle file with NaN
    groups to their count; ``empty`` lists images left out because no positive rectangle
    remained. ``objects_csv``: an ``image_id,object_id`` mapping (see
    :func:`datamodules.splits.read_object_map`); without one every image is its own object.

    Keyword arguments as :class:`~datamodules.planar.base.PlanarDataset` (``image_size``, ``input``,
    ``augment``, ``train``, ``crop``).
    """

    source = "cornell"

    def __init__(self, root: str | Path, objects_csv: str | Path | None = None, **kwargs):
        super().__init__(**kwargs)
        self.root = Path(root)
        if not self.root.is_dir():
            raise DataError(f"{self.root}: not a directory (expected the root of a Cornell copy)")
        files = sorted((p for p in self.root.rglob("pcd*cpos.txt") if _CPOS.match(p.name)), key=lambda p: p.name)
        if not files:
            raise DataError(f"{self.root}: no Cornell images found (expected NN/pcdNNNNcpos.txt files)")
        seen: dict[str, Path] = {}
        for cpos in files:
            sid = cornell_id(cpos.name)
            if sid in seen:
                raise DataError(f"{cpos}: image {sid} is also at {seen[sid]}")
            seen[sid] = cpos
            grasps, n_bad = read_cornell_rectangles(cpos, return_skipped=True, warn=False)
            cneg = cpos.with_name(sid + "cneg.txt")
            neg, n_bad_neg = (read_cornell_rectangles(cneg, return_skipped=True, warn=False) if cneg.is_file()
                              else (np.zeros((0, 5), np.float32), 0))
            for p, n in ((cpos, n_bad), (cneg, n_bad_neg)):
                if n:
                    self.skipped[str(p)] = n
            rgb, tiff, pcd = (cpos.with_name(sid + suffix) for suffix in ("r.png", "d.tiff", ".txt"))
            if self.input != "rgb" and not tiff.is_file() and not pcd.is_file():
                raise DataError(f"{tiff}: depth image not found, and no point cloud {pcd.name} to make it from")
            if self.input != "depth" and not rgb.is_file():
                raise DataError(f"{rgb}: RGB image not found (needed for input={self.input!r})")
            self._add(sid, sid, cpos, grasps, neg, rgb=rgb, tiff=tiff, pcd=pcd)
        self._report("rectangles with NaN corners")
        if objects_csv is not None:
            self.set_objects(objects_csv, normalise=cornell_id)

    def load(self, i: int) -> dict:
        s = self.samples[i]
        depth = rgb = None
        if self.input != "depth":
            rgb = read_rgb_image(s["rgb"])
        if self.input != "rgb":
            if s["tiff"].is_file():
                depth = read_depth_image(s["tiff"])
            else:
                self._warn_once(
                    "pcd", f"{self.root}: no depth tiffs (e.g. {s['tiff'].name}); reading point clouds on the fly is "
                    f"slow - run `zoo data convert cornell {self.root}` once"
                )
                shape = rgb.shape[:2] if rgb is not None else _image_shape(s["rgb"])
                depth = pcd_to_depth(s["pcd"], shape)
                if not (depth > 0).any():
                    raise DataError(f"{s['pcd']}: point cloud has no valid point")
        if depth is not None and rgb is not None and depth.shape != rgb.shape[:2]:
            raise DataError(f"{s['rgb']}: RGB image is {rgb.shape[1]}x{rgb.shape[0]} but its depth image is "
                            f"{depth.shape[1]}x{depth.shape[0]}")
        return {"depth": depth, "rgb": rgb, "grasps": s["grasps"], "negatives": s["negatives"],
                "id": s["id"], "object_id": s["object_id"], "path": str(s["path"])}
