"""Grasp rectangles from the synthetic planar shapes: the pixel rules of the ground truth.

A shape (:mod:`datamodules.geometry.shapes`) lists its grasps in its local metric frame as
``(u, v, alpha, thickness, rotatable)``; :class:`GraspRules` turns them into image rectangles
``(cx, cy, angle, width, jaw)`` (:mod:`zoo.geometry.rectangles`) and keeps those a parallel-jaw
gripper can make: ``width = thickness (px) + 2 margin_px`` at most ``max_opening_px``, the centre on
its own object, each finger (the two ends of the opening, sampled at the middle and both ends of
the jaw) inside the image on the table or on its own object well below the grasped surface, and,
with ``exclusive`` (clutter), nothing but the own object between the fingers. ``jaw = jaw_ratio *
width`` clipped to ``jaw_range_px``. The negatives are the bad grasps of the module docstring of
:mod:`datamodules.geometry.planar_scenes`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from datamodules.geometry.shapes import HalfJaw
from datamodules.geometry.tabletop import PlacedObject
from zoo.geometry.rectangles import wrap_angle

__all__ = ["GraspRules", "finger_points", "rects_f32"]

_HALF_PI = math.pi / 2


def _f32_inside(x: float, towards: float) -> np.float32:
    """The float32 nearest ``x`` on the side of ``towards``: ``>= x`` if ``towards > x``, else ``< x``."""
    y = np.float32(x)
    while (float(y) - x) * (towards - x) < 0 or (towards < x and float(y) >= x):
        y = np.nextafter(y, np.float32(towards))
    return y


_ANGLE_LO32 = _f32_inside(-_HALF_PI, 0.0)  # smallest float32 >= -pi/2
_ANGLE_HI32 = _f32_inside(_HALF_PI, 0.0)  # largest float32 < pi/2


def rects_f32(r: np.ndarray) -> np.ndarray:
    """float64 rectangles -> float32, keeping angles in [-pi/2, pi/2) after the rounding."""
    out = np.asarray(r, np.float32).reshape(-1, 5).copy()
    np.clip(out[:, 2], _ANGLE_LO32, _ANGLE_HI32, out=out[:, 2])
    return out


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


@dataclass(frozen=True)
class GraspRules:
    """The ground-truth rules of an image of ``size`` ``(H, W)`` (see the module docstring).

    ``exclusive``: also drop a grasp when anything but its own object lies between the fingers
    (the scenes set it when objects may overlap or debris lies on the table).
    """

    size: tuple
    max_opening_px: float = 150.0
    margin_px: float = 6.0
    jaw_ratio: float = 0.5
    jaw_range_px: tuple = (4.0, 80.0)
    exclusive: bool = False

    def half_jaw(self, s: float) -> HalfJaw:
        """The half finger size (metres) the shapes keep clear of a part's ends, at ``s`` pixels per metre."""
        m, ratio, (jlo, jhi) = self.margin_px, self.jaw_ratio, self.jaw_range_px

        def hj(thickness: float) -> float:
            return min(max(ratio * (thickness * s + 2 * m), jlo), jhi) / (2 * s)

        return hj

    def to_pixel(self, local: list[tuple], cx, cy, theta, s) -> np.ndarray:
        """Local grasps ``(u, v, alpha, thickness, ...)`` of an object at ``(cx, cy, theta, s)``
        -> ``(G, 5)`` float64 pixel rectangles."""
        a = np.asarray([g[:4] for g in local], np.float64).reshape(-1, 4)
        c, sn = math.cos(theta), math.sin(theta)
        px = cx + s * (a[:, 0] * c - a[:, 1] * sn)
        py = cy + s * (-a[:, 0] * sn - a[:, 1] * c)
        width = a[:, 3] * s + 2 * self.margin_px
        jaw = np.clip(self.jaw_ratio * width, *self.jaw_range_px)
        return np.stack([px, py, wrap_angle(theta + a[:, 2]), width, jaw], -1)

    finger_points = staticmethod(finger_points)

    def positives(self, rng: np.random.Generator, objects: Sequence[PlacedObject], mask: np.ndarray,
                  height: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The kept ground-truth grasps of ``objects`` (``rng`` draws the positions each shape
        lists) in the scene of ``mask`` (object ids) and ``height`` (above the table): ``(rects
        (G, 5) float32, object id (G,) int16, whether a 90-degree turn surely makes it bad (G,))``."""
        H, W = self.size
        rects, ids, rots = [], [], []
        for oid, (shape, cx, cy, theta, s, _) in enumerate(objects, start=1):
            local = shape.grasps(rng, self.half_jaw(s))
            if not local:
                continue
            rects.append(self.to_pixel(local, cx, cy, theta, s))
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
        pts = np.rint(finger_points(r)).reshape(len(r), -1, 2).astype(np.intp)  # (G, 6, 2)
        px, py = pts[..., 0], pts[..., 1]
        keep &= ((px >= 0) & (px < W) & (py >= 0) & (py < H)).all(1)
        px, py = np.clip(px, 0, W - 1), np.clip(py, 0, H - 1)
        m = mask[py, px]
        ok = (m == 0) | ((m == oid[:, None]) & (height[py, px] <= 0.5 * h_centre[:, None]))
        keep &= ok.all(1)
        if self.exclusive:  # nothing but the own object between the fingers
            ax = np.stack([np.cos(r[:, 2]), -np.sin(r[:, 2])], -1)
            t = np.linspace(-0.5, 0.5, 17)[None, :, None] * r[:, 3, None, None]
            pts = np.rint(r[:, None, :2] + t * ax[:, None]).astype(np.intp)
            between = mask[np.clip(pts[..., 1], 0, H - 1), np.clip(pts[..., 0], 0, W - 1)]
            keep &= ((between == 0) | (between == oid[:, None])).all(1)
        return rects_f32(r[keep]), oid[keep], rot[keep]

    def negatives(self, rng: np.random.Generator, objects: Sequence[PlacedObject], pos: np.ndarray,
                  rot_ok: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """A handful of bad grasps ``(M, 5)`` float32 of the scene whose positives are ``pos`` (with
        :meth:`positives`' ``rot_ok``): on empty table, across a part too wide for the gripper,
        positives turned by 90 degrees and, if that gives too few, positives too narrow for their
        part; none that (nearly) coincides with a positive."""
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
                wide.append(self.to_pixel(sp, cx, cy, theta, s))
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
        return rects_f32(neg[~clash])

    def object_grasps(self, shape, cx: float, cy: float, theta: float, s: float,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground-truth rectangles of one object alone on a flat table, by these rules.

        ``shape`` is a :func:`~datamodules.geometry.shapes.draw_shape` object whose local origin
        projects to pixel ``(cx, cy)``, turned by ``theta`` (counter-clockwise on screen, as in the
        scenes) at ``s`` pixels per metre (the scale at the object's top, as the scenes use);
        ``rng`` draws the grasp positions (the shape's ``grasps``). The object is drawn into an
        empty ``size`` image with the scenes' footprint rule and the positives are kept by the
        scenes' rules (:meth:`positives`). Returns ``(rects (G, 5) float32, mask (H, W) int16 with
        the object as 1, height (H, W) float32)``.
        """
        H, W = self.size
        dx = np.arange(W, dtype=np.float32)[None, :] - np.float32(cx)
        dy = np.arange(H, dtype=np.float32)[:, None] - np.float32(cy)
        c, sn = math.cos(theta) / s, math.sin(theta) / s
        inside, h = shape.render(dx * c - dy * sn, -dx * sn - dy * c)
        mask = inside.astype(np.int16)
        height = np.where(inside, np.broadcast_to(h, inside.shape), 0.0).astype(np.float32)
        objects = [PlacedObject(shape, float(cx), float(cy), float(theta), float(s), (0, H, 0, W))]
        rects, _, _ = self.positives(rng, objects, mask, height)
        return rects, mask, height
