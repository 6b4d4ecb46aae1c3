"""Planar grasps on the most informative orthographic view, mapped back to 6-DoF grasps.

The study that fed orthographic depth views of an object to GG-CNN (Kasaei and co-workers, after
OrthographicNet, Kasaei 2019) renders the view GOOD ranks first as a depth image, runs a planar
grasp network on it and lifts the best rectangle back to the object:

- :func:`view_depth_image` renders the first view (:func:`zoo.ortho.good.orthographic_views`) as
  a depth image in the units the planar models are trained on (metres): a virtual orthographic
  camera looks along ``−w`` from ``camera_distance`` (default 0.5 m, about the Cornell/GG-CNN
  camera height) in front of the object's nearest point, so a pixel holds
  ``camera_distance + (w_max − w) · scale`` with ``w`` the nearest surface in that pixel and
  ``scale`` metres per cloud unit (1.0 for clouds in metres, e.g. the synthetic and restaurant
  objects; set it for ModelNet meshes, whose units are arbitrary). Background is the "table"
  plane at the object's far side, ``camera_distance + (w_max − w_min) · scale``. Sparse clouds
  leave empty pixels inside the silhouette; a grey closing of the nearness map (dilation fills a
  hole with the nearest neighbouring surface, erosion restores the outline) with a square kernel
  of ``close`` pixels fills them — by default ``bins / √N`` rounded up to odd, the typical gap
  between N surface points spread over a ``bins × bins`` view.
- :func:`predict_view_grasps` runs any planar model's ``predict_grasps`` on that image.
- :func:`view_grasp_to_6dof` maps a rectangle ``(cx, cy, angle, width, jaw[, quality])`` of the
  view back to a 4 × 4 gripper pose in the cloud's own frame: the approach (pose z axis) is
  orthogonal to the projection plane, pointing into the object (``−w``); the centre lies on the
  nearest surface under the rectangle centre, ``insertion`` cloud units deeper; the closing axis
  (pose x axis) is the rectangle's grasp axis ``cos a · u − sin a · v`` (pixel x = column = u,
  pixel y = row = v, angle counter-clockwise on screen as in :mod:`zoo.geometry.rectangles`); pose
  y = z × x. Width and jaw are converted from pixels to metres with the pixel size ``L / bins``
  times ``scale``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from zoo.errors import ConfigError, DataError
from zoo.ortho.good import DEPTH_MARGIN, PLANES, check_points, orthographic_views, to_frame

__all__ = ["ViewGrasp", "view_depth_image", "predict_view_grasps", "view_grasp_to_6dof"]


class ViewGrasp(NamedTuple):
    """A 6-DoF grasp from a view: ``pose`` 4 × 4 (x closing, z approach), ``width``/``jaw`` metres."""

    pose: np.ndarray
    width: float
    jaw: float
    quality: float


def _auto_close(bins: int, n_points: int) -> int:
    k = int(math.ceil(bins / math.sqrt(max(n_points, 1))))
    return k if k % 2 else k + 1


def view_depth_image(points, bins: int = 300, camera_distance: float = 0.5, scale: float = 1.0,
                     close: int | None = None) -> tuple[np.ndarray, dict]:
    """The most informative view as a float32 ``(bins, bins)`` depth image in metres, and its geometry.

    The returned ``info`` is :func:`orthographic_views`' plus ``camera_distance``, ``scale``,
    ``pixel`` (metres per pixel), ``plane`` (``(u, v, w)`` frame axes of the view) and ``close``.
    """
    if not camera_distance > 0:
        raise ConfigError("camera_distance", f"must be > 0 metres, got {camera_distance}")
    if not scale > 0:
        raise ConfigError("scale", f"must be > 0 metres per unit, got {scale}")
    p = check_points(points)
    views, info = orthographic_views(p, bins=bins, kind="depth", return_info=True)
    near = views[0].astype(np.float32)
    k = _auto_close(info["bins"], len(p)) if close is None else int(close)
    if k < 1:
        raise ConfigError("close", f"must be >= 1 pixel (1 = no closing), got {close}")
    if k > 1:
        import cv2

        near = cv2.morphologyEx(near, cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))
    plane = PLANES[info["planes"][0]]
    L = info["L"]
    local_w = to_frame(p, info["origin"], info["R"])[:, plane[2]]
    extent = float(local_w.max() - local_w.min())
    behind = (1.0 - near) * (1.0 + DEPTH_MARGIN) * L           # w_max - w, cloud units
    depth = np.where(near > 0, camera_distance + behind * scale, camera_distance + extent * scale)
    info = {**info, "camera_distance": float(camera_distance), "scale": float(scale),
            "pixel": L / info["bins"] * scale, "plane": plane, "close": k}
    return depth.astype(np.float32), info


def view_grasp_to_6dof(rect, view_info: dict, points, insertion: float = 0.0) -> ViewGrasp:
    """A view rectangle -> :class:`ViewGrasp` in the cloud's frame (see the module docstring).

    ``view_info`` comes from :func:`view_depth_image`; ``points`` is the same cloud (the nearest
    surface under the centre is looked up among the points whose projection lies within
    ``max(1.5 px, 1.5 × the nearest projected point's distance)`` of the centre).
    """
    r = np.asarray(rect, dtype=np.float64).reshape(-1)
    if r.size < 5 or not np.isfinite(r[:5]).all():
        raise DataError(f"rect must be (cx, cy, angle, width, jaw[, quality]) with finite values, got {r.tolist()}")
    p = check_points(points)
    u_ax, v_ax, w_ax = view_info["plane"]
    R, origin, n, L, lo = view_info["R"], view_info["origin"], view_info["bins"], view_info["L"], view_info["lo"]
    px = L / n                                                 # cloud units per pixel
    cx, cy, angle, width, jaw = r[:5]
    u = lo[u_ax] + (cx + 0.5) * px                             # pixel c covers [c, c+1) -> its centre is c + 0.5
    v = lo[v_ax] + (cy + 0.5) * px
    local = to_frame(p, origin, R)
    d = np.hypot(local[:, u_ax] - u, local[:, v_ax] - v)
    radius = max(1.5 * px, 1.5 * float(d.min()))
    w = float(local[d <= radius, w_ax].max()) - float(insertion)
    centre = np.zeros(3)
    centre[[u_ax, v_ax, w_ax]] = (u, v, w)
    e = np.eye(3)
    closing = math.cos(angle) * e[u_ax] - math.sin(angle) * e[v_ax]
    approach = -e[w_ax]
    rot_local = np.stack([closing, np.cross(approach, closing), approach], 1)   # columns x, y, z
    pose = np.eye(4)
    pose[:3, :3] = R.T @ rot_local
    pose[:3, 3] = origin + R.T @ centre
    scale = view_info.get("scale", 1.0)
    quality = float(r[5]) if r.size > 5 else float("nan")
    return ViewGrasp(pose=pose, width=float(width * px * scale), jaw=float(jaw * px * scale), quality=quality)


def predict_view_grasps(model, points, n: int = 5, bins: int | None = None, camera_distance: float = 0.5,
                        scale: float = 1.0, close: int | None = None, insertion: float = 0.0) -> dict:
    """``model.predict_grasps`` on the most informative depth view, each rectangle lifted to 6-DoF.

    ``bins`` defaults to the model's input size (300 for GG-CNN). Returns ``{"rects": (k, 6)
    view pixels, "grasps": [ViewGrasp], "depth": (bins, bins) metres, "info": view geometry}``.
    """
    if bins is None:
        bins = int(getattr(model, "input_size", (300, 300))[0])
    depth, info = view_depth_image(points, bins=bins, camera_distance=camera_distance, scale=scale, close=close)
    rects = np.asarray(model.predict_grasps(depth, n=n))
    grasps = [view_grasp_to_6dof(row, info, points, insertion=insertion) for row in rects]   # n grasps, not points
    return {"rects": rects, "grasps": grasps, "depth": depth, "info": info}
