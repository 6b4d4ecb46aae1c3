"""Seeded procedural top-down depth scenes for planar grasp learning, and a Cornell-format writer.

:class:`SyntheticPlanarGenerator` renders a table seen straight down by a pinhole depth camera
with one to a few objects on it (boxes, cylinders, ellipses, L and T shapes, sticks and mugs
seen from above) and computes ground-truth grasp rectangles from each object's geometry.
``generator.sample(i)`` depends only on ``(generator.seed, i)``: every call builds a fresh
``numpy.random.Generator`` from that pair, so samples are reproducible whatever the call order,
the worker process or the number of workers.

Conventions (shared with :mod:`zoo.geometry.rectangles`): pixel ``(row, col)`` has its centre at
``x = col, y = row`` (x right, y down); a grasp is a row ``(cx, cy, angle, width, jaw)`` with the
angle of the grasp axis counter-clockwise on screen, wrapped to ``[-pi/2, pi/2)``, ``width`` the
opening along the axis and ``jaw`` the finger size across it.

Ground-truth rules, per shape (``m`` = ``margin_px`` of finger clearance on each side):

* box - across the short side at several positions along the long axis; across the long side
  only where it fits the gripper;
* cylinder - standing (a disk from above): through the centre at several angles; lying (a
  curved height profile): across the diameter at several positions along its length;
* ellipse - across the minor axis near the centre (chord widths), and across the major axis
  through the centre where it fits;
* l_shape / t_shape - across each rectangular arm, at positions clear of the junction;
* stick - across the stick at several positions along its length;
* ring_handle (a mug) - across the handle bar, across the ring wall (rim grasps: one finger
  inside the mug) and across the whole body, away from the handle.

Two more shapes are not drawn by default (``EXTRA_SHAPES``; name them in ``shapes``):

* arc - a curved bar (a bent tube, a banana seen from above: an annular sector): across the
  bar, radially, at several positions along the curve;
* wire - a thin flat bar only 0.5-1x the usual thinnest part (2-4 px at the default scale):
  across it at several positions along its length.

Clutter options (off by default): ``overlap > 0`` lets an object rest partly on objects placed
before it (it is lifted onto the highest point beneath it and occludes what it covers; each
earlier object keeps at least half of its visible area), and ``debris`` scatters small,
ungraspable bumps on the table (``mask`` -1). With either option on, a grasp is also dropped when
anything but its own object lies between the fingers.

``width = part thickness (px) + 2 m``; a grasp is kept only if ``width <= max_opening_px``, its
centre lies on its own object and each finger (the two ends of the opening, sampled at the middle
and both ends of the jaw) lands inside the image on the table or on its own object well below the
grasped surface (a finger never lands on another object). ``jaw = jaw_ratio * width`` clipped to
``jaw_range_px``. Every scene has at least one positive grasp.

Negatives are a handful of bad grasps: rectangles on empty table, across the long side of a part
too wide for the gripper (opening = ``max_opening_px``), positives turned by 90 degrees (wrong
angle) and, if that gives too few, positives with an opening narrower than the part.

:func:`write_cornell_sample` / :func:`make_cornell_dataset` store samples in the layout of the
Cornell grasping dataset (``NN/pcdXXXXr.png``, ``pcdXXXX.txt`` PCD v0.7 ASCII cloud,
``pcdXXXXcpos.txt`` / ``cneg.txt`` corners and the derived ``pcdXXXXd.tiff`` depth image).
"""
from __future__ import annotations

import csv
import json
import math
import numbers
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from datamodules.planar.shapes import EXTRA_SHAPES, SHAPES, HalfJaw, draw_shape
from zoo.geometry.rectangles import rect_from_corners, rect_to_corners, wrap_angle
from zoo.imaging import inpaint_depth

__all__ = [
    "SHAPES",
    "EXTRA_SHAPES",
    "CORNELL_SIZE",
    "Camera",
    "SyntheticPlanarGenerator",
    "draw_shape",
    "write_cornell_sample",
    "make_cornell_dataset",
    "pack_rgb",
    "rect_from_corners",
    "rect_to_corners",
]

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

_HALF_PI = math.pi / 2


# --------------------------------------------------------------------------------------------
# camera
# --------------------------------------------------------------------------------------------
@dataclass
class Camera:
    """Pinhole camera looking straight down at the table (optical axis = table normal, untilted).

    ``fx, fy, cx, cy`` in pixels (pixel centres at integer coordinates), ``height`` = distance
    from the camera centre to the table in metres. A pixel ``(row, col)`` with z-depth ``Z``
    back-projects to ``X = (col - cx) Z / fx``, ``Y = (row - cy) Z / fy`` in the camera frame.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    height: float

    @classmethod
    def from_fov(cls, size: tuple[int, int], height: float, fov_metres: float) -> "Camera":
        """Camera whose image (``size`` = (H, W)) spans ``fov_metres`` of table along its width."""
        h, w = size
        f = w * height / fov_metres
        return cls(fx=float(f), fy=float(f), cx=(w - 1) / 2.0, cy=(h - 1) / 2.0, height=float(height))

    def to_dict(self) -> dict:
        return asdict(self)

    def backproject(self, depth: np.ndarray) -> np.ndarray:
        """``(H, W)`` z-depth -> ``(H, W, 3)`` camera-frame points in the depth's unit."""
        h, w = depth.shape
        xn = (np.arange(w, dtype=np.float64) - self.cx) / self.fx
        yn = (np.arange(h, dtype=np.float64) - self.cy) / self.fy
        return np.stack([depth * xn[None, :], depth * yn[:, None], depth.astype(np.float64)], -1)


# --------------------------------------------------------------------------------------------
# generator
# --------------------------------------------------------------------------------------------
def _f32_inside(x: float, towards: float) -> np.float32:
    """The float32 nearest ``x`` on the side of ``towards``: ``>= x`` if ``towards > x``, else ``< x``."""
    y = np.float32(x)
    while (float(y) - x) * (towards - x) < 0 or (towards < x and float(y) >= x):
        y = np.nextafter(y, np.float32(towards))
    return y


_ANGLE_LO32 = _f32_inside(-_HALF_PI, 0.0)  # smallest float32 >= -pi/2
_ANGLE_HI32 = _f32_inside(_HALF_PI, 0.0)  # largest float32 < pi/2


def _rects_f32(r: np.ndarray) -> np.ndarray:
    """float64 rectangles -> float32, keeping angles in [-pi/2, pi/2) after the rounding."""
    out = np.asarray(r, np.float32).reshape(-1, 5).copy()
    np.clip(out[:, 2], _ANGLE_LO32, _ANGLE_HI32, out=out[:, 2])
    return out


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(float(x))


def _range_pair(value, name: str, integer: bool) -> tuple:
    """Validate a ``(min, max)`` pair: ints >= 0 (``integer``) or reals > 0, with min <= max."""
    try:
        pair = tuple(value)
    except TypeError:
        pair = ()
    ok = _is_int if integer else _is_real
    if len(pair) != 2 or not all(ok(x) and (x >= 0 if integer else x > 0) for x in pair) or pair[0] > pair[1]:
        rule = "ints with 0 <= min <= max" if integer else "with 0 < min <= max"
        raise ValueError(f"{name} must be (min, max) {rule}, got {value!r}")
    return pair


class SyntheticPlanarGenerator:
    """Seeded procedural generator of top-down depth scenes with ground-truth grasp rectangles.

    Args:
        size: image size ``(H, W)`` (an int for a square image). Cornell's 640 x 480 images are
            ``CORNELL_SIZE = (480, 640)``.
        min_objects, max_objects: number of objects per scene (fewer if they do not fit).
        shapes: shape names to draw from (uniformly; repeat a name to weight it), see ``SHAPES``
            and ``EXTRA_SHAPES``.
        camera_height: camera-to-table distance, metres.
        fov_metres: width of table seen across the image width at the table, metres.
        noise_std: standard deviation of the Gaussian depth noise, metres.
        hole_prob: probability that a pixel at a depth edge returns nothing.
        hole_blobs: ``(min, max)`` number of random missing-depth blobs per image.
        max_opening_px: widest gripper opening; wider grasps are dropped.
        margin_px: finger clearance added to each side of the grasped part.
        jaw_ratio: jaw (finger size) as a fraction of the grasp width ...
        jaw_range_px: ... clipped to this range of pixels.
        tilt: largest table slope (dZ/dX, dZ/dY), drawn uniformly per scene.
        min_gap_px: minimum free gap between objects (when they may not overlap).
        overlap: largest fraction of a new object's footprint that may lie on objects placed
            before it (0: objects never touch); see the module docstring.
        debris: ``(min, max)`` number of small ungraspable bumps on the table per scene.
        seed: non-negative int; ``sample(i)`` depends only on ``(seed, i)``.
    """

    def __init__(
        self,
        size: int | Sequence[int] = (300, 300),
        min_objects: int = 1,
        max_objects: int = 3,
        shapes: Sequence[str] = SHAPES,
        camera_height: float = 0.65,
        fov_metres: float = 0.45,
        noise_std: float = 0.001,
        hole_prob: float = 0.35,
        max_opening_px: float = 150,
        margin_px: float = 6.0,
        jaw_ratio: float = 0.5,
        seed: int = 0,
        hole_blobs: Sequence[int] = (1, 6),
        jaw_range_px: Sequence[float] = (4.0, 80.0),
        tilt: float = 0.02,
        min_gap_px: int = 3,
        overlap: float = 0.0,
        debris: Sequence[int] = (0, 0),
    ):
        if _is_int(size):
            size = (size, size)
        try:
            size = tuple(size)
        except TypeError:
            raise ValueError(f"size must be (H, W) positive ints, got {size!r}") from None
        if len(size) != 2 or not all(_is_int(s) and s > 0 for s in size):
            raise ValueError(f"size must be (H, W) positive ints, got {size!r}")
        if not (_is_int(min_objects) and min_objects >= 1):
            raise ValueError(f"min_objects must be an int >= 1, got {min_objects!r}")
        if not (_is_int(max_objects) and max_objects >= 1):
            raise ValueError(f"max_objects must be an int >= 1, got {max_objects!r}")
        if min_objects > max_objects:
            raise ValueError(f"min_objects ({min_objects!r}) must be <= max_objects ({max_objects!r})")
        if isinstance(shapes, str):
            shapes = (shapes,)
        shapes = tuple(shapes)
        if not shapes:
            raise ValueError(f"shapes must name at least one shape of {SHAPES}, got {shapes!r}")
        for s in shapes:
            if s not in SHAPES + EXTRA_SHAPES:
                raise ValueError(f"shapes: unknown shape name {s!r}; known: {SHAPES + EXTRA_SHAPES}")
        for name, val in (("camera_height", camera_height), ("fov_metres", fov_metres)):
            if not (_is_real(val) and val > 0):
                raise ValueError(f"{name} must be a positive number, got {val!r}")
        if not (_is_real(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be >= 0, got {noise_std!r}")
        if not (_is_real(hole_prob) and 0 <= hole_prob <= 1):
            raise ValueError(f"hole_prob must be in [0, 1], got {hole_prob!r}")
        hb = _range_pair(hole_blobs, "hole_blobs", integer=True)
        if not (_is_real(margin_px) and margin_px >= 0):
            raise ValueError(f"margin_px must be >= 0, got {margin_px!r}")
        if not (_is_real(max_opening_px) and max_opening_px > 2 * margin_px):
            raise ValueError(
                f"max_opening_px must be a number > 2 * margin_px ({2 * margin_px!r}), got {max_opening_px!r}")
        if not (_is_real(jaw_ratio) and jaw_ratio > 0):
            raise ValueError(f"jaw_ratio must be > 0, got {jaw_ratio!r}")
        jr = _range_pair(jaw_range_px, "jaw_range_px", integer=False)
        if not (_is_real(tilt) and 0 <= tilt < 0.3):
            raise ValueError(f"tilt must be in [0, 0.3), got {tilt!r}")
        if not (_is_int(min_gap_px) and min_gap_px >= 0):
            raise ValueError(f"min_gap_px must be an int >= 0, got {min_gap_px!r}")
        if not (_is_int(seed) and seed >= 0):
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        if not (_is_real(overlap) and 0 <= overlap <= 0.9):
            raise ValueError(f"overlap must be in [0, 0.9], got {overlap!r}")
        db = _range_pair(debris, "debris", integer=True)

        self.size = (int(size[0]), int(size[1]))
        self.min_objects, self.max_objects = int(min_objects), int(max_objects)
        self.shapes = shapes
        self.camera_height = float(camera_height)
        self.fov_metres = float(fov_metres)
        self.noise_std = float(noise_std)
        self.hole_prob = float(hole_prob)
        self.hole_blobs = (int(hb[0]), int(hb[1]))
        self.max_opening_px = float(max_opening_px)
        self.margin_px = float(margin_px)
        self.jaw_ratio = float(jaw_ratio)
        self.jaw_range_px = (float(jr[0]), float(jr[1]))
        self.tilt = float(tilt)
        self.min_gap_px = int(min_gap_px)
        self.overlap = float(overlap)
        self.debris = (int(db[0]), int(db[1]))
        self.seed = int(seed)

        self._camera = Camera.from_fov(self.size, self.camera_height, self.fov_metres)
        h, w = self.size
        cam = self._camera
        self._xn = ((np.arange(w) - cam.cx) / cam.fx).astype(np.float32)[None, :]
        self._yn = ((np.arange(h) - cam.cy) / cam.fy).astype(np.float32)[:, None]
        self._border = int(math.ceil(self.margin_px)) + 2
        k = 2 * self.min_gap_px + 1
        self._gap_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self._k3 = np.ones((3, 3), np.uint8)
        # Gaussian noise bank (drawn once from the seed): each sample reads a window of it at a
        # random offset and orientation - standard-normal draws per pixel would dominate the cost.
        bank = np.random.default_rng([self.seed, 0x5EED]).standard_normal((2 * h, 2 * w), dtype=np.float32)
        self._noise_bank = bank
        self._rgb_noise_bank = np.clip(np.rint(4.0 * bank + 128.0), 0, 255).astype(np.uint8)

    @property
    def camera(self) -> Camera:
        return self._camera

    def __repr__(self) -> str:
        return (f"SyntheticPlanarGenerator(size={self.size}, objects={self.min_objects}..{self.max_objects}, "
                f"shapes={self.shapes}, seed={self.seed})")

    # ---------------------------------------------------------------------------------------
    def sample(self, index: int) -> dict:
        """Scene number ``index`` (deterministic in ``(seed, index)``).

        Returns a dict with ``depth`` float32 (H, W) z-depth in metres (0 = no return), ``rgb``
        uint8 (H, W, 3), ``grasps`` float32 (G, 5) with G >= 1, ``negatives`` float32 (M, 5),
        ``mask`` int16 (H, W) object ids (0 = table), ``shapes`` list of str (object i + 1 in
        ``mask``), and ``grasp_object`` int16 (G,) the object id of each grasp.
        """
        if not (_is_int(index) and index >= 0):
            raise ValueError(f"index must be a non-negative int, got {index!r}")
        rng = np.random.default_rng([self.seed, int(index)])
        for _ in range(64):
            scene = self._scene(rng)
            if scene is not None:
                return scene
        raise RuntimeError(f"could not generate a scene with a feasible grasp for index {index} "
                           f"(check max_opening_px={self.max_opening_px}, size={self.size})")

    # ---------------------------------------------------------------------------------------
    def _scene(self, rng: np.random.Generator):
        H, W = self.size
        cam = self._camera
        b = self._border
        gx, gy = rng.uniform(-self.tilt, self.tilt, 2)
        table = (np.float32(1.0) - np.float32(gy) * self._yn) - np.float32(gx) * self._xn  # (H, W)
        np.divide(np.float32(cam.height), table, out=table)  # plane Z = h + gx X + gy Y, exactly

        height = np.zeros((H, W), np.float32)
        mask = np.zeros((H, W), np.int16)
        occupied = np.zeros((H, W), np.uint8)
        objects = []  # (shape, cx, cy, theta, s, (y0, y1, x0, x1))
        n_obj = int(rng.integers(self.min_objects, self.max_objects + 1))
        min_part = 4.0 * cam.height / cam.fx  # thin parts at least ~4 px wide
        for _ in range(n_obj):
            name = self.shapes[int(rng.integers(len(self.shapes)))]
            for _attempt in range(25):
                shape = draw_shape(name, rng, min_part)
                theta = rng.uniform(-math.pi, math.pi)
                cx = rng.uniform(b, W - 1 - b)
                cy = rng.uniform(b, H - 1 - b)
                s = cam.fx / (float(table[int(round(cy)), int(round(cx))]) - shape.top)
                r_px = shape.radius * s + 1.5
                x0, x1 = max(0, int(cx - r_px)), min(W, int(math.ceil(cx + r_px)) + 1)
                y0, y1 = max(0, int(cy - r_px)), min(H, int(math.ceil(cy + r_px)) + 1)
                if x1 <= x0 or y1 <= y0:
                    continue
                dx = np.arange(x0, x1, dtype=np.float32)[None, :] - cx
                dy = np.arange(y0, y1, dtype=np.float32)[:, None] - cy
                c, sn = math.cos(theta) / s, math.sin(theta) / s
                u = dx * c - dy * sn
                v = -dx * sn - dy * c
                inside, h = shape.render(u, v)
                rows = np.flatnonzero(inside.any(1))
                if rows.size == 0:
                    continue
                cols = np.flatnonzero(inside.any(0))
                if (y0 + rows[0] < b or y0 + rows[-1] > H - 1 - b
                        or x0 + cols[0] < b or x0 + cols[-1] > W - 1 - b):
                    continue  # touches (or leaves) the image border
                lift = 0.0
                if (occupied[y0:y1, x0:x1].view(bool) & inside).any():
                    if not self.overlap:
                        continue  # overlaps (or is too close to) an object already placed
                    lift = self._lift(inside, mask[y0:y1, x0:x1], height[y0:y1, x0:x1], mask)
                    if lift is None:
                        continue  # would cover too much
                oid = len(objects) + 1
                hroi = height[y0:y1, x0:x1]
                hroi[inside] = np.broadcast_to(h, inside.shape)[inside] + np.float32(lift)
                mask[y0:y1, x0:x1][inside] = oid
                g = self.min_gap_px
                if g:
                    ry0, ry1, rx0, rx1 = max(0, y0 - g), min(H, y1 + g), max(0, x0 - g), min(W, x1 + g)
                    occupied[ry0:ry1, rx0:rx1] |= cv2.dilate(
                        (mask[ry0:ry1, rx0:rx1] > 0).astype(np.uint8), self._gap_kernel)
                else:
                    occupied[y0:y1, x0:x1] |= inside.astype(np.uint8)
                objects.append((shape, cx, cy, theta, s, (y0, y1, x0, x1)))
                break
        if not objects:
            return None
        if self.debris[1]:
            self._scatter_debris(rng, mask, height)

        grasps, gobj, rot_ok = self._positives(rng, objects, mask, height)
        if len(grasps) == 0:
            return None
        negatives = self._negatives(rng, objects, grasps, rot_ok, mask)

        # ---- sensor: depth, noise, holes
        clean = table - height
        if self.noise_std > 0:
            oy, ox = int(rng.integers(H + 1)), int(rng.integers(W + 1))
            noise = self._noise_bank[oy:oy + H, ox:ox + W]
            fy, fx = rng.integers(2, size=2)
            noise = noise[:: -1 if fy else 1, :: -1 if fx else 1]
            depth = clean + np.float32(self.noise_std) * noise
        else:
            depth = clean.copy()
        holes = np.zeros((H, W), np.uint8)
        edge_idx = np.empty(0, np.intp)
        if self.hole_prob > 0 or self.hole_blobs[1] > 0:
            jump = cv2.dilate(clean, self._k3) - cv2.erode(clean, self._k3)
            edge_idx = np.flatnonzero(jump > 0.008)
        if self.hole_prob > 0 and edge_idx.size:
            drop = edge_idx[rng.random(edge_idx.size) < self.hole_prob]
            holes.ravel()[drop] = 1
        n_blobs = int(rng.integers(self.hole_blobs[0], self.hole_blobs[1] + 1))
        if n_blobs:
            scale = max(1.0, min(H, W) / 300.0)
            for k in range(n_blobs):
                if edge_idx.size and rng.random() < 0.5:  # a blob on an object's edge
                    i = int(edge_idx[rng.integers(edge_idx.size)])
                    centre = (i % W, i // W)
                else:
                    centre = (int(rng.integers(W)), int(rng.integers(H)))
                axes = (max(1, int(rng.uniform(1, 5) * scale)), max(1, int(rng.uniform(1, 4) * scale)))
                cv2.ellipse(holes, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        depth[holes.view(bool)] = 0.0

        rgb = self._colour(rng, objects, mask, height)
        return {
            "depth": depth,
            "rgb": rgb,
            "grasps": grasps,
            "negatives": negatives,
            "mask": mask,
            "shapes": [o[0].name for o in objects],
            "grasp_object": gobj,
        }

    # ---------------------------------------------------------------------------------------
    def _lift(self, inside, mask_roi, height_roi, mask):
        """Height the new object (footprint ``inside`` in the ROI) rests at on the objects beneath,
        or None if it would cover more than ``overlap`` of its footprint or half of an earlier
        object's visible area."""
        under = inside & (mask_roi > 0)
        if not under.any():
            return 0.0  # only within the gap: touching is fine when overlapping is
        if under.sum() > self.overlap * inside.sum():
            return None
        ids, covered = np.unique(mask_roi[under], return_counts=True)
        visible = np.bincount(mask[mask > 0].ravel(), minlength=int(ids.max()) + 1)[ids]
        if (covered > 0.5 * visible).any():
            return None
        return float(height_roi[under].max())

    def _scatter_debris(self, rng, mask, height) -> None:
        """Small bumps (radius 1.5-4 px, 3-12 mm high) on free table, marked -1 in ``mask``."""
        H, W = self.size
        scale = max(1.0, min(H, W) / 300.0)
        bump = np.zeros((H, W), np.uint8)
        for _ in range(int(rng.integers(self.debris[0], self.debris[1] + 1))):
            bump[:] = 0
            axes = (max(1, int(round(rng.uniform(1.5, 4) * scale))), max(1, int(round(rng.uniform(1.5, 4) * scale))))
            centre = (int(rng.integers(W)), int(rng.integers(H)))
            cv2.ellipse(bump, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
            free = bump.view(bool) & (mask == 0)
            height[free] = np.float32(rng.uniform(0.003, 0.012))
            mask[free] = -1

    def object_grasps(self, shape, cx: float, cy: float, theta: float, s: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground-truth rectangles of one object alone on a flat table, by this generator's rules.

        ``shape`` is a :func:`draw_shape` object whose local origin projects to pixel ``(cx, cy)``,
        turned by ``theta`` (counter-clockwise on screen, as in the scenes) at ``s`` pixels per
        metre (the scale at the object's top, as the scenes use); ``rng`` draws the grasp
        positions (:meth:`_Shape.grasps`). The object is drawn into an empty ``size`` image with
        the scenes' footprint rule and the positives are kept by the scenes' rules (opening,
        centre on the object, fingers on the table or well below the grasped surface). Returns
        ``(rects (G, 5) float32, mask (H, W) int16 with the object as 1, height (H, W) float32)``.
        """
        H, W = self.size
        dx = np.arange(W, dtype=np.float32)[None, :] - np.float32(cx)
        dy = np.arange(H, dtype=np.float32)[:, None] - np.float32(cy)
        c, sn = math.cos(theta) / s, math.sin(theta) / s
        inside, h = shape.render(dx * c - dy * sn, -dx * sn - dy * c)
        mask = inside.astype(np.int16)
        height = np.where(inside, np.broadcast_to(h, inside.shape), 0.0).astype(np.float32)
        objects = [(shape, float(cx), float(cy), float(theta), float(s), (0, H, 0, W))]
        rects, _, _ = self._positives(rng, objects, mask, height)
        return rects, mask, height

    def half_jaw(self, s: float) -> HalfJaw:
        """The half finger size (metres) the shapes keep clear of a part's ends, at ``s`` pixels per metre."""
        return self._half_jaw(s)

    def _to_pixel(self, local: list[tuple], cx, cy, theta, s) -> np.ndarray:
        """Local grasps ``(u, v, alpha, thickness, ...)`` -> ``(G, 5)`` pixel rectangles."""
        a = np.asarray([g[:4] for g in local], np.float64).reshape(-1, 4)
        c, sn = math.cos(theta), math.sin(theta)
        px = cx + s * (a[:, 0] * c - a[:, 1] * sn)
        py = cy + s * (-a[:, 0] * sn - a[:, 1] * c)
        width = a[:, 3] * s + 2 * self.margin_px
        jaw = np.clip(self.jaw_ratio * width, *self.jaw_range_px)
        return np.stack([px, py, wrap_angle(theta + a[:, 2]), width, jaw], -1)

    def _half_jaw(self, s: float) -> HalfJaw:
        m, ratio, (jlo, jhi) = self.margin_px, self.jaw_ratio, self.jaw_range_px

        def hj(thickness: float) -> float:
            return min(max(ratio * (thickness * s + 2 * m), jlo), jhi) / (2 * s)

        return hj

    @staticmethod
    def finger_points(rects: np.ndarray) -> np.ndarray:
        """``(G, 5)`` -> ``(G, 2, 3, 2)`` finger sample points: for each end of the opening, the
        middle and both ends of the jaw, as ``(x, y)``."""
        r = np.asarray(rects, np.float64).reshape(-1, 5)
        ca, sa = np.cos(r[:, 2]), np.sin(r[:, 2])
        axis = np.stack([ca, -sa], -1)  # (G, 2)
        jawd = np.stack([sa, ca], -1)
        ends = r[:, None, :2] + np.array([-1.0, 1.0])[None, :, None] * (r[:, 3, None, None] / 2) * axis[:, None]
        offs = np.array([0.0, -1.0, 1.0])[None, :, None] * (r[:, 4, None, None] / 2) * jawd[:, None]
        return ends[:, :, None, :] + offs[:, None, :, :]

    def _positives(self, rng, objects, mask, height):
        H, W = self.size
        rects, ids, rots = [], [], []
        for oid, (shape, cx, cy, theta, s, _) in enumerate(objects, start=1):
            local = shape.grasps(rng, self._half_jaw(s))
            if not local:
                continue
            rects.append(self._to_pixel(local, cx, cy, theta, s))
            ids.append(np.full(len(local), oid, np.int16))
            rots.append(np.array([g[4] for g in local], bool))
        if not rects:
            return np.zeros((0, 5), np.float32), np.zeros(0, np.int16), np.zeros(0, bool)
        r = np.concatenate(rects)
        oid = np.concatenate(ids)
        rot = np.concatenate(rots)
        keep = r[:, 3] <= self.max_opening_px
        ci = np.rint(r[:, 0]).astype(np.intp)
        cj = np.rint(r[:, 1]).astype(np.intp)
        inb = (ci >= 0) & (ci < W) & (cj >= 0) & (cj < H)
        keep &= inb
        ci, cj = np.clip(ci, 0, W - 1), np.clip(cj, 0, H - 1)
        keep &= mask[cj, ci] == oid
        h_centre = height[cj, ci]
        pts = np.rint(self.finger_points(r)).reshape(len(r), -1, 2).astype(np.intp)  # (G, 6, 2)
        px, py = pts[..., 0], pts[..., 1]
        keep &= ((px >= 0) & (px < W) & (py >= 0) & (py < H)).all(1)
        px, py = np.clip(px, 0, W - 1), np.clip(py, 0, H - 1)
        m = mask[py, px]
        ok = (m == 0) | ((m == oid[:, None]) & (height[py, px] <= 0.5 * h_centre[:, None]))
        keep &= ok.all(1)
        if self.overlap or self.debris[1]:  # nothing but the own object between the fingers
            ax = np.stack([np.cos(r[:, 2]), -np.sin(r[:, 2])], -1)
            t = np.linspace(-0.5, 0.5, 17)[None, :, None] * r[:, 3, None, None]
            pts = np.rint(r[:, None, :2] + t * ax[:, None]).astype(np.intp)
            between = mask[np.clip(pts[..., 1], 0, H - 1), np.clip(pts[..., 0], 0, W - 1)]
            keep &= ((between == 0) | (between == oid[:, None])).all(1)
        return _rects_f32(r[keep]), oid[keep], rot[keep]

    def _negatives(self, rng, objects, pos, rot_ok, mask):
        H, W = self.size
        m, mo = self.margin_px, self.max_opening_px
        jlo, jhi = self.jaw_range_px
        out = []
        # 1) on the empty table, with no object within the opening
        # (distance to the nearest object on a 4x coarser grid - conservative, and cheap)
        hc, wc = max(1, H // 4), max(1, W // 4)
        sy, sx = H / hc, W / wc
        occ = cv2.resize((mask > 0).astype(np.uint8) * np.uint8(255), (wc, hc),
                         interpolation=cv2.INTER_AREA)  # > 0 wherever a cell holds some object
        dist = cv2.distanceTransform((occ == 0).astype(np.uint8), cv2.DIST_L2, 3) * min(sx, sy) - 1.5 * max(sx, sy)
        cand = np.flatnonzero(dist.ravel() >= 14)
        for _ in range(int(rng.integers(1, 3)) if cand.size else 0):
            i = int(cand[rng.integers(cand.size)])
            d = float(dist.ravel()[i])
            w = rng.uniform(16.0, max(16.0, min(0.6 * mo, 2 * (d - 4))))
            x, y = (i % wc + rng.uniform(0.2, 0.8)) * sx, (i // wc + rng.uniform(0.2, 0.8)) * sy
            out.append((x, y, rng.uniform(-_HALF_PI, _HALF_PI), w, self.jaw_ratio * w))
        # 2) across the long side of a part too wide for the gripper
        wide = []
        for shape, cx, cy, theta, s, _ in objects:
            sp = [g for g in shape.spans() if g[3] * s + 2 * m > mo]
            if sp:
                wide.append(self._to_pixel(sp, cx, cy, theta, s))
        if wide:
            wide = np.concatenate(wide)
            for k in rng.permutation(len(wide))[: int(rng.integers(1, 3))]:
                out.append((wide[k, 0], wide[k, 1], wide[k, 2], mo, self.jaw_ratio * mo))
        # 3) wrong angle: a positive turned by 90 degrees
        cands = np.flatnonzero(rot_ok)
        for k in rng.permutation(cands)[: int(rng.integers(1, 3))]:
            g = pos[k]
            out.append((g[0], g[1], g[2] + _HALF_PI, g[3], g[4]))
        # 4) too narrow: the fingers close on the part
        if len(out) < 3:
            for k in rng.permutation(len(pos))[: 3 - len(out)]:
                g = pos[k]
                w = max(0.5 * (g[3] - 2 * m), 2.0)
                out.append((g[0], g[1], g[2], w, self.jaw_ratio * w))
        if not out:
            return np.zeros((0, 5), np.float32)
        neg = np.asarray(out, np.float64)
        neg[:, 2] = wrap_angle(neg[:, 2])
        neg[:, 4] = np.clip(neg[:, 4], jlo, jhi)
        # never label as bad something that (nearly) coincides with a positive
        d = np.hypot(neg[:, None, 0] - pos[None, :, 0], neg[:, None, 1] - pos[None, :, 1])
        da = np.abs(wrap_angle(neg[:, None, 2] - pos[None, :, 2]))
        dw = np.abs(neg[:, None, 3] - pos[None, :, 3]) / pos[None, :, 3]
        clash = ((d < 0.3 * pos[None, :, 3]) & (da < math.pi / 6) & (dw < 0.35)).any(1)
        return _rects_f32(neg[~clash])

    def _colour(self, rng, objects, mask, height):
        H, W = self.size
        base = rng.uniform(80, 200, 3) * rng.uniform([0.9, 0.8, 0.6], [1.0, 1.0, 1.0])
        small = np.clip(base + rng.normal(0.0, 10.0, (5, 5, 3)), 0, 255).astype(np.uint8)
        img = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)  # smooth table texture
        for oid, (shape, cx, cy, theta, s, (y0, y1, x0, x1)) in enumerate(objects, start=1):
            inside = mask[y0:y1, x0:x1] == oid
            col = rng.uniform(25, 235, 3)
            shade = 0.7 + 0.3 * (height[y0:y1, x0:x1][inside] / shape.top)
            img[y0:y1, x0:x1][inside] = np.clip(shade[:, None] * col[None, :], 0, 255).astype(np.uint8)
        if self.debris[1] and (mask < 0).any():
            img[mask < 0] = rng.uniform(40, 220, 3).astype(np.uint8)
        oy, ox = int(rng.integers(H + 1)), int(rng.integers(W + 1))
        grain = cv2.cvtColor(np.ascontiguousarray(self._rgb_noise_bank[oy:oy + H, ox:ox + W]), cv2.COLOR_GRAY2BGR)
        return cv2.addWeighted(img, 1.0, grain, 1.0, -128.0)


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
