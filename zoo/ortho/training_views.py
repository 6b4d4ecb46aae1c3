"""Planar training scenes seen as GOOD's most informative orthographic view (``data=synthetic_ortho``).

``zoo simulate ... views=ortho`` (:mod:`zoo.sim.ortho`) shows a planar model not the camera image
but the object's most informative orthographic view, rendered at the camera's pixel size with the
table as background. :class:`OrthoViewGenerator` renders the procedural scenes of
:class:`~datamodules.geometry.planar_scenes.SyntheticPlanarGenerator` the same way, so that a model can
be fitted on the images it will be shown:

1. a scene with one object (``min_objects = max_objects = 1`` by default, as in the simulator);
2. its object pixels back-projected into the camera frame (``Camera.backproject``); the table
   plane fitted (least squares) to the table pixels, as the scene's table may be tilted;
3. :func:`zoo.ortho.grasps.view_depth_image` with the simulator's settings: GOOD's view order with
   ``order_bins`` (15) bins, the viewer on the camera's side, ``camera height / fx`` metres per
   pixel, the table as background, ``size × size`` pixels;
4. every labelled rectangle (and negative) moved into that view: its centre (the pixel's 3-D
   point at the depth seen there) and its grasp axis (parallel to the image plane at that depth)
   are expressed in the view's frame; the angle is that of the axis in the view plane, the width
   its projected length, in view pixels. Rectangles whose centre leaves the view are dropped.

The scenes' rectangles are top-down grasps, which are the view's grasps only when the view looks
down on the object: a scene whose first view is more than ``max_tilt`` degrees (30) off the
camera axis is replaced by the next scene of its block of ``RETRIES`` base scenes (scene ``i`` is
the first suitable one of base scenes ``RETRIES·i … RETRIES·i + RETRIES − 1``; the objects of the
generator, seen from above as height maps, nearly always give a top view). ``sample(i)`` depends
only on ``(seed, i)``, as the base generator's.
"""
from __future__ import annotations

import math

import numpy as np

from datamodules.geometry.planar_scenes import SyntheticPlanarGenerator
from zoo.geometry.rectangles import wrap_angle
from zoo.ortho.grasps import view_depth_image

__all__ = ["OrthoViewGenerator", "RETRIES"]

RETRIES = 8


def _fit_table(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plane ``Z = aX + bY + c`` through camera-frame table points -> ``(point, normal towards the camera)``."""
    A = np.c_[points[:, 0], points[:, 1], np.ones(len(points))]
    (a, b, c), *_ = np.linalg.lstsq(A, points[:, 2], rcond=None)
    n = np.array([a, b, -1.0])
    return np.array([0.0, 0.0, c]), n / np.linalg.norm(n)


class OrthoViewGenerator:
    """:class:`~datamodules.geometry.planar_scenes.SyntheticPlanarGenerator` scenes as orthographic views.

    Args:
        order_bins: bins of the GOOD distributions that rank the views (15, as the simulator).
        max_tilt: largest angle (degrees) between the view direction and the camera axis.
        **kwargs: the base generator's (``size``, ``shapes``, ``camera_height``, ``seed``, ...);
            ``min_objects`` and ``max_objects`` default to 1.
    """

    def __init__(self, order_bins: int = 15, max_tilt: float = 30.0, **kwargs):

        kwargs.setdefault("min_objects", 1)
        kwargs.setdefault("max_objects", 1)
        if isinstance(order_bins, bool) or not isinstance(order_bins, int) or order_bins < 1:
            raise ValueError(f"order_bins must be an integer >= 1, got {order_bins!r}")
        if not 0 < float(max_tilt) <= 90:
            raise ValueError(f"max_tilt must be in (0, 90] degrees, got {max_tilt!r}")
        self.base = SyntheticPlanarGenerator(**kwargs)
        self.order_bins, self.max_tilt = int(order_bins), float(max_tilt)
        self.seed, self.size = self.base.seed, self.base.size

    @property
    def camera(self):
        return self.base.camera

    def __repr__(self) -> str:
        return f"OrthoViewGenerator({self.base!r}, order_bins={self.order_bins})"

    def sample(self, index: int) -> dict:
        """Scene ``index`` as a view: the base generator's keys, ``depth`` the view (metres) and the
        rectangles in view pixels; ``view`` holds the view geometry (``R``, ``plane``, ``side``, ...,
        all that :func:`zoo.ortho.grasps.view_grasp_to_6dof` needs to map a rectangle back, with the
        scene's object points in the camera frame as the cloud)."""
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"index must be a non-negative int, got {index!r}")
        for k in range(RETRIES):
            out = self._view(self.base.sample(int(index) * RETRIES + k))
            if out is not None:
                out["base_index"] = int(index) * RETRIES + k          # the base scene it was made from
                return out
        raise RuntimeError(f"no top view among base scenes {index * RETRIES}..{index * RETRIES + RETRIES - 1}")

    # ---------------------------------------------------------------------------------------
    def _view(self, s: dict):
        cam = self.base.camera
        depth, mask = s["depth"], s["mask"]
        P = cam.backproject(depth)
        obj = (mask > 0) & (depth > 0)
        table = (mask == 0) & (depth > 0)
        if obj.sum() < 10 or table.sum() < 10:
            return None
        pts = P[obj]
        support = _fit_table(P[table])
        size = int(self.size[0])
        pixel = cam.height / cam.fx
        view, info = view_depth_image(pts, bins=size, pixel=pixel, toward=-pts.mean(0), support=support,
                                      order_bins=self.order_bins)
        R, w, side = info["R"], info["plane"][2], info["side"]
        if side * R[w] @ np.array([0.0, 0.0, -1.0]) < math.cos(math.radians(self.max_tilt)):
            return None
        grasps, keep = self._move(s["grasps"], depth, obj, info, cam)
        if not len(grasps):
            return None
        negatives, _ = self._move(s["negatives"], depth, depth > 0, info, cam)
        vmask = (view < view.max() - 1e-6).astype(np.int16)
        return {"depth": view.astype(np.float32), "rgb": np.zeros((size, size, 3), np.uint8),
                "grasps": grasps, "negatives": negatives, "mask": vmask, "shapes": list(s["shapes"]),
                "grasp_object": np.asarray(s["grasp_object"])[keep],
                "view": {k: info[k] for k in ("R", "origin", "plane", "side", "image_lo", "pixel", "planes",
                                              "units_per_pixel", "scale", "size")}}

    @staticmethod
    def _move(rects, depth, valid, info, cam) -> tuple[np.ndarray, np.ndarray]:
        """Camera-image rectangles ``(G, 5)`` -> view rectangles and the indices kept."""
        r = np.asarray(rects, np.float64).reshape(-1, 5)
        H, W = depth.shape
        R, origin, (col, row, _), lo, units = info["R"], info["origin"], info["plane"], info["image_lo"], info["units_per_pixel"]
        size = info["size"]
        out, kept = [], []
        for i, (cx, cy, angle, width, jaw) in enumerate(r):
            c0, r0 = int(round(cx)), int(round(cy))
            win = (slice(max(r0 - 2, 0), min(r0 + 3, H)), slice(max(c0 - 2, 0), min(c0 + 3, W)))
            z = depth[win][valid[win]]
            if z.size == 0:
                continue
            Z = float(np.median(z))
            p = np.array([(cx - cam.cx) * Z / cam.fx, (cy - cam.cy) * Z / cam.fy, Z])
            axis = np.array([math.cos(angle), -math.sin(angle), 0.0])
            q, a = R @ (p - origin), R @ axis
            u = (q[col] - lo[0]) / units - 0.5
            v = (q[row] - lo[1]) / units - 0.5
            if not (0 <= u <= size - 1 and 0 <= v <= size - 1):
                continue
            m = Z / cam.fx / units                                  # camera pixels at Z -> view pixels
            out.append([u, v, float(wrap_angle(math.atan2(-a[row], a[col]))), width * m * math.hypot(a[col], a[row]),
                        jaw * m])
            kept.append(i)
        return np.asarray(out, np.float32).reshape(-1, 5), np.asarray(kept, np.int64)
