"""The table of the synthetic planar scenes: the top-down camera, objects laid out on a (tilted)
table, and the depth sensor that sees them.

- :class:`Camera`: the pinhole looking straight down (ARCHITECTURE.md, Cameras);
- :class:`PlacedObject`: a :func:`~datamodules.geometry.shapes.draw_shape` object at its pixel
  position, turn and scale;
- :class:`Tabletop`: the table plane's depth and the layout rule — objects dropped at random
  poses, inside the image border, apart by ``min_gap_px`` or (``overlap > 0``) resting on the
  objects beneath them — and the ungraspable debris;
- :class:`DepthSensor`: Gaussian depth noise, missing depth at edges and in blobs, and the colour
  image (table texture, object colours shaded by height, sensor grain).

Every function draws from the ``numpy.random.Generator`` it is given, in a fixed order, so a scene
is a pure function of its stream (:class:`~datamodules.geometry.planar_scenes.SyntheticPlanarGenerator`
seeds one per scene).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple, Sequence

import cv2
import numpy as np

from datamodules.geometry.shapes import draw_shape

__all__ = ["Camera", "PlacedObject", "Tabletop", "DepthSensor"]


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


class PlacedObject(NamedTuple):
    """An object on the table: its shape, the pixel ``(cx, cy)`` its local origin projects to, its
    turn ``theta`` (counter-clockwise on screen), ``s`` pixels per metre at its top, and ``roi``
    ``(y0, y1, x0, x1)``, the image window that holds it."""

    shape: Any
    cx: float
    cy: float
    theta: float
    s: float
    roi: tuple


class Tabletop:
    """The table seen by ``camera`` in an image of ``size`` ``(H, W)`` and the layout of objects on it.

    ``margin_px``: finger clearance (objects keep ``ceil(margin_px) + 2`` pixels from the image
    border); ``min_gap_px``: free gap between objects that may not overlap; ``overlap``: largest
    fraction of a new object's footprint that may lie on objects placed before it.
    """

    def __init__(self, size: tuple[int, int], camera: Camera, margin_px: float, min_gap_px: int, overlap: float):
        self.size = (int(size[0]), int(size[1]))
        self.camera = camera
        self.overlap = float(overlap)
        self.min_gap_px = int(min_gap_px)
        h, w = self.size
        self._xn = ((np.arange(w) - camera.cx) / camera.fx).astype(np.float32)[None, :]
        self._yn = ((np.arange(h) - camera.cy) / camera.fy).astype(np.float32)[:, None]
        self.border = int(math.ceil(margin_px)) + 2
        k = 2 * self.min_gap_px + 1
        self._gap_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))

    def table_depth(self, gx: float, gy: float) -> np.ndarray:
        """``(H, W)`` float32 z-depth of the table plane ``Z = h + gx X + gy Y`` (slopes ``gx, gy``)."""
        table = (np.float32(1.0) - np.float32(gy) * self._yn) - np.float32(gx) * self._xn  # (H, W)
        np.divide(np.float32(self.camera.height), table, out=table)  # plane Z = h + gx X + gy Y, exactly
        return table

    def place(self, rng: np.random.Generator, shapes: Sequence[str], n_objects: int,
              table: np.ndarray) -> tuple[list[PlacedObject], np.ndarray, np.ndarray]:
        """Lay out up to ``n_objects`` objects (names drawn uniformly from ``shapes``, 25 tries each)
        on ``table`` (:meth:`table_depth`). Returns ``(objects, height (H, W) float32 above the
        table, mask (H, W) int16 object ids, 0 = table)``."""
        H, W = self.size
        cam = self.camera
        b = self.border
        height = np.zeros((H, W), np.float32)
        mask = np.zeros((H, W), np.int16)
        occupied = np.zeros((H, W), np.uint8)
        objects: list[PlacedObject] = []
        min_part = 4.0 * cam.height / cam.fx  # thin parts at least ~4 px wide
        for _ in range(n_objects):
            name = shapes[int(rng.integers(len(shapes)))]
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
                    lift = self.lift(inside, mask[y0:y1, x0:x1], height[y0:y1, x0:x1], mask)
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
                objects.append(PlacedObject(shape, cx, cy, theta, s, (y0, y1, x0, x1)))
                break
        return objects, height, mask

    def lift(self, inside, mask_roi, height_roi, mask):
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

    def scatter_debris(self, rng: np.random.Generator, mask: np.ndarray, height: np.ndarray,
                       debris: tuple[int, int]) -> None:
        """``debris`` ``(min, max)`` small bumps (radius 1.5-4 px, 3-12 mm high) on free table,
        marked -1 in ``mask`` (both arrays are changed in place)."""
        H, W = self.size
        scale = max(1.0, min(H, W) / 300.0)
        bump = np.zeros((H, W), np.uint8)
        for _ in range(int(rng.integers(debris[0], debris[1] + 1))):
            bump[:] = 0
            axes = (max(1, int(round(rng.uniform(1.5, 4) * scale))), max(1, int(round(rng.uniform(1.5, 4) * scale))))
            centre = (int(rng.integers(W)), int(rng.integers(H)))
            cv2.ellipse(bump, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
            free = bump.view(bool) & (mask == 0)
            height[free] = np.float32(rng.uniform(0.003, 0.012))
            mask[free] = -1


class DepthSensor:
    """What the camera returns of a scene of ``size`` ``(H, W)``: ``noise_std`` metres of Gaussian
    depth noise, missing depth at edges (``hole_prob``) and in ``hole_blobs`` ``(min, max)`` blobs,
    and a colour image.

    The noise is read from a bank drawn once from ``seed`` (a window at a random offset and
    orientation per image: standard-normal draws per pixel would dominate the cost); the colour
    image's grain comes from the same bank.
    """

    def __init__(self, size: tuple[int, int], seed: int, noise_std: float, hole_prob: float,
                 hole_blobs: tuple[int, int]):
        self.size = (int(size[0]), int(size[1]))
        self.noise_std = float(noise_std)
        self.hole_prob = float(hole_prob)
        self.hole_blobs = (int(hole_blobs[0]), int(hole_blobs[1]))
        h, w = self.size
        self._k3 = np.ones((3, 3), np.uint8)
        bank = np.random.default_rng([int(seed), 0x5EED]).standard_normal((2 * h, 2 * w), dtype=np.float32)
        self._noise_bank = bank
        self._rgb_noise_bank = np.clip(np.rint(4.0 * bank + 128.0), 0, 255).astype(np.uint8)

    def depth(self, rng: np.random.Generator, clean: np.ndarray) -> np.ndarray:
        """The measured ``(H, W)`` float32 depth of the exact z-depth ``clean`` (0 = no return)."""
        H, W = self.size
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
        return depth

    def colour(self, rng: np.random.Generator, objects: Sequence[PlacedObject], mask: np.ndarray,
               height: np.ndarray, debris: bool = False) -> np.ndarray:
        """``(H, W, 3)`` uint8 colour image: a smooth table texture, each object one colour shaded
        by its height, the debris (``mask`` -1, when ``debris``) one colour, and the sensor grain."""
        H, W = self.size
        base = rng.uniform(80, 200, 3) * rng.uniform([0.9, 0.8, 0.6], [1.0, 1.0, 1.0])
        small = np.clip(base + rng.normal(0.0, 10.0, (5, 5, 3)), 0, 255).astype(np.uint8)
        img = cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)  # smooth table texture
        for oid, (shape, cx, cy, theta, s, (y0, y1, x0, x1)) in enumerate(objects, start=1):
            inside = mask[y0:y1, x0:x1] == oid
            col = rng.uniform(25, 235, 3)
            shade = 0.7 + 0.3 * (height[y0:y1, x0:x1][inside] / shape.top)
            img[y0:y1, x0:x1][inside] = np.clip(shade[:, None] * col[None, :], 0, 255).astype(np.uint8)
        if debris and (mask < 0).any():
            img[mask < 0] = rng.uniform(40, 220, 3).astype(np.uint8)
        oy, ox = int(rng.integers(H + 1)), int(rng.integers(W + 1))
        grain = cv2.cvtColor(np.ascontiguousarray(self._rgb_noise_bank[oy:oy + H, ox:ox + W]), cv2.COLOR_GRAY2BGR)
        return cv2.addWeighted(img, 1.0, grain, 1.0, -128.0)
