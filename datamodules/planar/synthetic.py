"""The synthetic planar source: the seeded scene generator and a Cornell-format writer.

The scenes are geometry and live in :mod:`datamodules.geometry` (the simulator and the
orthographic training views import them from there): :class:`SyntheticPlanarGenerator`
(:mod:`datamodules.geometry.planar_scenes`, whose docstring gives the ground-truth rules), its
shapes (:mod:`datamodules.geometry.shapes`), camera, layout and sensor
(:mod:`datamodules.geometry.tabletop`) and rectangle rules (:mod:`datamodules.geometry.planar_grasps`).
This module is what the planar DataModule's ``data=synthetic_planar`` source and ``zoo data make
synthetic_planar`` use: the generator and the names of its ``shapes`` option (re-exported), and the
writer.

:func:`write_cornell_sample` / :func:`make_cornell_dataset` store samples in the layout of the
Cornell grasping dataset (``NN/pcdXXXXr.png``, ``pcdXXXX.txt`` PCD v0.7 ASCII cloud,
``pcdXXXXcpos.txt`` / ``cneg.txt`` corners and the derived ``pcdXXXXd.tiff`` depth image).

Names that moved to :mod:`datamodules.geometry` (``Camera``, ``draw_shape``, ``HalfJaw``) are still
importable from here, with a ``DeprecationWarning`` naming their new module.
"""
from __future__ import annotations

import csv
import json
import numbers
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from datamodules.geometry.planar_scenes import SyntheticPlanarGenerator
from datamodules.geometry.shapes import EXTRA_SHAPES, SHAPES
from zoo.geometry.rectangles import rect_from_corners, rect_to_corners, wrap_angle  # noqa: F401 - as before
from zoo.imaging import inpaint_depth
from zoo.moved import moved

if TYPE_CHECKING:
    from datamodules.geometry.tabletop import Camera

__all__ = [
    "SHAPES",
    "EXTRA_SHAPES",
    "CORNELL_SIZE",
    "SyntheticPlanarGenerator",
    "write_cornell_sample",
    "make_cornell_dataset",
    "estimate_cornell_bytes",
    "pack_rgb",
    "rect_from_corners",
    "rect_to_corners",
]

#: names that moved to the geometry package -> their module (imported from here with a DeprecationWarning)
MOVED: dict[str, str] = {
    "Camera": "datamodules.geometry.tabletop",
    **dict.fromkeys(("draw_shape", "HalfJaw"), "datamodules.geometry.shapes"),
}


def __getattr__(name: str):
    return moved(__name__, MOVED, name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(MOVED))


CORNELL_SIZE = (480, 640)  # (H, W): Cornell's 640 x 480 images
PCD_HEADER = (
    "# .PCD v.7 - Point Cloud Data file format\n"
    "FIELDS x y z rgb index\n"
    "SIZE 4 4 4 4 4\n"
    "TYPE F F F F U\n"
    "COUNT 1 1 1 1 1\n"
    "WIDTH {n}\n"
    "HEIGHT 1\n"
    "POINTS {n}\n"
    "DATA ascii\n"
)


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


# --------------------------------------------------------------------------------------------
# Cornell writer
# --------------------------------------------------------------------------------------------
def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """``(..., 3)`` uint8 RGB -> the Cornell/PCL ``rgb`` field value ``(R << 16) | (G << 8) | B``.

    Cornell's ASCII files store it as a float number with that integer value (exact in float32,
    being below 2**24); unpack with ``int(value) >> 16 & 255`` etc.
    """
    c = np.asarray(rgb).astype(np.uint32)
    return (c[..., 0] << 16) | (c[..., 1] << 8) | c[..., 2]


def _write_rects(path: Path, rects: np.ndarray) -> None:
    rects = np.asarray(rects, np.float64).reshape(-1, 5)
    corners = rect_to_corners(rects).reshape(-1, 2)
    with open(path, "w") as f:
        if len(corners):
            f.write(("%.3f %.3f\n" * len(corners)) % tuple(corners.ravel().tolist()))


DEPTH_KINDS = ("distance", "z")


CLOUD_KINDS = ("ascii", "binary", "none")     #: how the point cloud ``pcdXXXX.txt`` is written (none: not at all)
_RECORD = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4"), ("index", "<u4")])


def _binary_records(table: np.ndarray) -> np.ndarray:
    """The ``(N, 5)`` cloud table as ``DATA binary`` records (20 bytes a point; ``rgb`` the float value of
    :func:`pack_rgb`'s integer, as the ASCII files hold it)."""
    rec = np.empty(len(table), _RECORD)
    for k, name in enumerate(_RECORD.names):
        rec[name] = table[:, k]
    return rec


def write_cornell_sample(root, number: int, sample: dict, camera: Camera, depth_kind: str = "distance",
                         cloud: str = "ascii") -> str:
    """Write ``sample`` as Cornell image ``number`` under ``root/<number // 100:02d>/``.

    Files: ``pcdXXXXr.png`` (colour), ``pcdXXXX.txt`` (PCD v0.7, ``cloud="ascii"`` as Cornell's files
    (about 40 bytes a pixel), ``"binary"`` as ``DATA binary`` records (20 bytes a pixel, read by
    :func:`datamodules.planar.cornell.read_pcd` alike) or ``"none"``: not written (the depth tiff is what
    training reads): ``x y z`` in millimetres in
    the camera frame back-projected from the z-depth, ``rgb`` packed as in :func:`pack_rgb`,
    ``index = row * W + col``; pixels without depth are left out), ``pcdXXXXcpos.txt`` /
    ``pcdXXXXcneg.txt`` (4 corner lines ``x y`` per rectangle, :func:`rect_to_corners` order) and
    ``pcdXXXXd.tiff`` (float32 metres, holes inpainted): with ``depth_kind="distance"`` the
    distance from the camera per pixel — what ``zoo data convert cornell`` derives from the point
    cloud, the GG-CNN convention — or with ``"z"`` the z-depth the synthetic DataModule trains on
    (up to ~5% less at the image corners). Returns ``"pcdXXXX"``.
    """
    if not (_is_int(number) and number >= 0):
        raise ValueError(f"number must be a non-negative int, got {number!r}")
    if depth_kind not in DEPTH_KINDS:
        raise ValueError(f"depth_kind must be one of {DEPTH_KINDS}, got {depth_kind!r}")
    if cloud not in CLOUD_KINDS:
        raise ValueError(f"cloud must be one of {CLOUD_KINDS}, got {cloud!r}")
    folder = Path(root) / f"{number // 100:02d}"
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"pcd{number:04d}"
    depth = np.asarray(sample["depth"], np.float32)
    rgb = np.asarray(sample["rgb"], np.uint8)
    H, W = depth.shape
    if rgb.shape != (H, W, 3):
        raise ValueError(f"sample['rgb'] must have shape {(H, W, 3)}, got {rgb.shape}")

    if not cv2.imwrite(str(folder / f"{stem}r.png"), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"could not write {folder / f'{stem}r.png'}")

    idx = np.flatnonzero(depth.ravel() > 0)
    z = depth.ravel()[idx].astype(np.float64)
    rows, cols = np.divmod(idx, W)
    table = np.empty((idx.size, 5), np.float64)
    table[:, 0] = (cols - camera.cx) * z / camera.fx * 1000.0
    table[:, 1] = (rows - camera.cy) * z / camera.fy * 1000.0
    table[:, 2] = z * 1000.0
    table[:, 3] = pack_rgb(rgb.reshape(-1, 3)[idx])
    table[:, 4] = idx
    if cloud == "ascii":
        line = "%.3f %.3f %.3f %.8g %d\n"
        with open(folder / f"{stem}.txt", "w") as f:
            f.write(PCD_HEADER.format(n=idx.size))
            chunk = 65536  # format in C a chunk at a time (one % over many lines)
            for k in range(0, idx.size, chunk):
                block = table[k:k + chunk]
                f.write((line * len(block)) % tuple(block.ravel().tolist()))
    elif cloud == "binary":
        with open(folder / f"{stem}.txt", "wb") as f:
            f.write(PCD_HEADER.format(n=idx.size).replace("DATA ascii", "DATA binary").encode())
            f.write(_binary_records(table).tobytes())

    _write_rects(folder / f"{stem}cpos.txt", sample["grasps"])
    _write_rects(folder / f"{stem}cneg.txt", sample.get("negatives", np.zeros((0, 5))))

    # the derived depth image holds the distance per pixel, as `zoo data convert cornell` makes it
    # from the point cloud (the GG-CNN convention), so both routes give the same file
    if depth_kind == "distance":
        image = np.zeros_like(depth)
        image.ravel()[idx] = np.sqrt((table[:, :3] ** 2).sum(1)) / 1000.0
    else:
        image = depth
    filled = inpaint_depth(image)
    if not cv2.imwrite(str(folder / f"{stem}d.tiff"), filled.astype(np.float32)):
        raise OSError(f"could not write {folder / f'{stem}d.tiff'}")
    return stem


_WORKER_STATE: dict = {}


def _worker_init(out: str, generator: "SyntheticPlanarGenerator", start: int, depth_kind: str = "distance",
                 cloud: str = "ascii") -> None:
    _WORKER_STATE.update(out=out, generator=generator, start=start, depth_kind=depth_kind, cloud=cloud)


def _worker_write(i: int) -> str:
    st = _WORKER_STATE
    gen = st["generator"]
    return write_cornell_sample(st["out"], st["start"] + i, gen.sample(i), gen.camera, st["depth_kind"], st["cloud"])


def estimate_cornell_bytes(n: int, generator: "SyntheticPlanarGenerator", cloud: str = "ascii") -> int:
    """About how many bytes :func:`make_cornell_dataset` writes for ``n`` images: sample 0 encoded in
    memory (PNG, TIFF, rectangle files and the cloud: exact for ``binary``, Cornell's 40 bytes a point
    for ``ascii``) times ``n``. Nothing is written."""
    if cloud not in CLOUD_KINDS:
        raise ValueError(f"cloud must be one of {CLOUD_KINDS}, got {cloud!r}")
    if n <= 0:
        return 0
    s = generator.sample(0)
    depth = np.asarray(s["depth"], np.float32)
    points = int((depth > 0).sum())
    png = len(cv2.imencode(".png", np.ascontiguousarray(np.asarray(s["rgb"], np.uint8)[..., ::-1]))[1])
    tiff = len(cv2.imencode(".tiff", depth)[1])
    rects = 4 * 16 * (len(s["grasps"]) + len(s.get("negatives", ())))
    header = len(PCD_HEADER.format(n=points))
    pcd = {"ascii": header + 40 * points, "binary": header + _RECORD.itemsize * points, "none": 0}[cloud]
    return n * (png + tiff + rects + pcd)


def make_cornell_dataset(out, n: int, generator: SyntheticPlanarGenerator | None = None,
                         start: int = 100, progress: bool = True, workers: int = 1,
                         depth_kind: str = "distance", cloud: str = "ascii") -> list[str]:
    """Write ``generator.sample(0 .. n-1)`` as Cornell images numbered ``start .. start+n-1``.

    Also writes ``camera.json`` (intrinsics, image size, units) and ``objects.csv``
    (``image_id,object_id``; the object id is the sample index - every synthetic scene is its
    own object set). Without a generator, one of Cornell's size (640 x 480) is used.
    ``workers > 1`` writes in that many processes (same files: samples depend only on their
    index). ``depth_kind`` chooses what the depth tiffs hold and ``cloud`` how the point clouds are
    written (see :func:`write_cornell_sample`; :func:`estimate_cornell_bytes` says how much that is).
    Returns the written ids (``pcd0100``, ...), in order.
    """
    if not (_is_int(n) and n >= 0):
        raise ValueError(f"n must be a non-negative int, got {n!r}")
    if not (_is_int(start) and start >= 0):
        raise ValueError(f"start must be a non-negative int, got {start!r}")
    if not (_is_int(workers) and workers >= 1):
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if depth_kind not in DEPTH_KINDS:
        raise ValueError(f"depth_kind must be one of {DEPTH_KINDS}, got {depth_kind!r}")
    if cloud not in CLOUD_KINDS:
        raise ValueError(f"cloud must be one of {CLOUD_KINDS}, got {cloud!r}")
    if generator is None:
        generator = SyntheticPlanarGenerator(size=CORNELL_SIZE)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cam = generator.camera
    H, W = generator.size
    meta = dict(cam.to_dict(), image_width=W, image_height=H, depth_unit=f"m ({'distance per pixel' if depth_kind == 'distance' else 'z-depth'})",
                pcd_unit="mm (camera frame)", seed=generator.seed, generator=repr(generator))
    (out / "camera.json").write_text(json.dumps(meta, indent=2) + "\n")

    def results():
        if workers == 1 or n <= 1:
            _worker_init(str(out), generator, start, depth_kind, cloud)
            try:
                for i in range(n):
                    yield _worker_write(i)
            finally:
                _WORKER_STATE.clear()
        else:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(workers, initializer=_worker_init,
                                     initargs=(str(out), generator, start, depth_kind, cloud)) as pool:
                yield from pool.map(_worker_write, range(n), chunksize=max(1, min(16, n // (4 * workers))))

    ids: list[str] = []
    if progress:
        from rich.progress import Progress

        with Progress() as bar:
            task = bar.add_task("writing Cornell samples", total=n)
            for stem in results():
                ids.append(stem)
                bar.advance(task)
    else:
        ids.extend(results())

    with open(out / "objects.csv", "w", newline="") as f:
        wr = csv.writer(f)
        wr.writerow(["image_id", "object_id"])
        wr.writerows((stem, str(i)) for i, stem in enumerate(ids))
    return ids
