"""Planar grasps on the most informative orthographic view, mapped back to 6-DoF grasps.

The study that fed orthographic depth views of an object to GG-CNN (Kasaei and co-workers, after
OrthographicNet, Kasaei 2019) renders the view GOOD ranks first as a depth image, runs a planar
grasp network on it and lifts the best rectangle back to the object:

- :func:`view_depth_image` renders the first view (:func:`zoo.ortho.good.orthographic_views`) as
  a depth image in the units the planar models are trained on (metres): a virtual orthographic
  camera looks along the projection axis from ``camera_distance`` (default 0.5 m, about the
  Cornell/GG-CNN camera height) in front of the object's nearest point, so a pixel holds
  ``camera_distance + (h_max − h) · scale`` with ``h`` the nearest surface in that pixel measured
  towards the viewer and ``scale`` metres per cloud unit (1.0 for clouds in metres, e.g. the
  synthetic and restaurant objects; set it for ModelNet meshes, whose units are arbitrary). The
  viewer is on the ``+w`` side of the view plane, or on the side a given ``toward`` direction
  points to (``info["side"]`` = ±1). By default the view fills the image (``L / bins`` per pixel)
  and the background is the plane at the object's far side, ``camera_distance + (h_max − h_min) ·
  scale``; ``pixel=`` sets metres per pixel (the object centred, at the size a camera of that
  pixel size gives it) and ``support=`` a plane (the table) that the background rays meet. Sparse
  clouds leave empty pixels inside the silhouette; a grey closing of the nearness map (dilation
  fills a hole with the nearest neighbouring surface, erosion restores the outline) with a square
  kernel of ``close`` pixels fills them — by default the typical gap between the points, rounded
  up to odd: ``bins / √N`` when the view fills the image, twice ``√(silhouette box area / N)``
  pixels with ``pixel=``.
- :func:`predict_view_grasps` runs any planar model's ``predict_grasps`` on that image.
- :func:`view_grasp_to_6dof` maps a rectangle ``(cx, cy, angle, width, jaw[, quality])`` of the
  view back to a 4 × 4 gripper pose in the cloud's own frame: the approach (pose z axis) is
  orthogonal to the projection plane, pointing into the object (``−side · w``); the centre lies
  on the nearest surface under the rectangle centre, ``insertion`` cloud units deeper; the
  closing axis (pose x axis) is the rectangle's grasp axis ``cos a · c − sin a · r`` with ``c``,
  ``r`` the frame axes of the image columns and rows (``info["plane"]``; pixel x = column, pixel y
  = row, angle counter-clockwise on screen as in :mod:`zoo.geometry.rectangles`); pose y = z × x.
  Width and jaw are converted from pixels to metres with the pixel size.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from zoo.errors import ConfigError, DataError
from zoo.ortho.good import DEPTH_MARGIN, check_points, orthographic_views, to_frame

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
                     close: int | None = None, pixel: float | None = None, toward=None,
                     order_bins: int | None = None, order: str = "reference", support=None) -> tuple[np.ndarray, dict]:
    """The most informative view as a float32 ``(bins, bins)`` depth image in metres, and its geometry.

    ``pixel=None`` (default): the view fills the image, ``L / bins`` cloud units per pixel (the
    OrthographicNet views). ``pixel=P``: ``P`` metres per pixel, the image centred on the centre of
    the cloud's extent in the view plane, so that an object has the size in pixels a camera with
    that pixel size gives it (what a planar model trained on such a camera expects); points
    outside the image are left out. ``toward``: a direction in the cloud's coordinates (e.g. from
    the object to the sensor); the viewer is put on the side of the view plane it points to (the
    visible, reachable side), i.e. the view looks along ``−w`` when ``R[w] · toward >= 0`` and along
    ``+w`` otherwise; ``None`` keeps the ``+w`` side. ``order_bins``: the bins of the GOOD
    distributions that rank the views (default ``bins``); ``order``: their rule
    (:func:`zoo.ortho.good.view_order`). ``support``: ``(point, normal)`` of the plane the object
    stands on (the table), in the cloud's coordinates; background pixels then hold the depth at
    which their ray meets that plane (between the nearest surface and ``L`` behind the farthest
    point), as a camera sees the table around an object, instead of the plane at the object's far
    side — which for a cloud seen from one side (a box's top face) is the object's own surface,
    so that the object would vanish from the image.

    The returned ``info`` is :func:`orthographic_views`' plus ``camera_distance``, ``scale``,
    ``pixel`` (metres per pixel), ``units_per_pixel`` (cloud units), ``plane`` (frame axes of the
    image columns, rows and of the projection), ``image_lo`` (cloud units of the lower edges of
    column 0 and row 0 along those axes), ``side`` (+1: viewer on the ``+w`` side, −1: on the
    ``−w`` side), ``size`` (pixels) and ``close``.
    """
    if not camera_distance > 0:
        raise ConfigError("camera_distance", f"must be > 0 metres, got {camera_distance}")
    if not scale > 0:
        raise ConfigError("scale", f"must be > 0 metres per unit, got {scale}")
    if pixel is not None and not pixel > 0:
        raise ConfigError("pixel", f"must be > 0 metres per pixel (or null: the view fills the image), got {pixel}")
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or int(bins) < 2:
        raise ConfigError("bins", f"must be an integer >= 2 pixels, got {bins!r}")
    size = int(bins)
    p = check_points(points)
    _, info = orthographic_views(p, bins=int(order_bins or size), kind="count", order=order, return_info=True)
    col, row, w = (int(a) for a in info["image_axes"][0])
    R, origin, L = info["R"], info["origin"], info["L"]
    local = to_frame(p, origin, R)
    side = 1.0
    if toward is not None:
        t = np.asarray(toward, np.float64).reshape(-1)
        if t.shape != (3,) or not np.isfinite(t).all() or not np.linalg.norm(t) > 0:
            raise DataError(f"toward must be a non-zero finite 3-vector, got {t.tolist()}")
        side = 1.0 if float(R[w] @ t) >= 0 else -1.0
    if pixel is None:
        units = L / size
        lo = np.array([info["lo"][col], info["lo"][row]])
    else:
        units = float(pixel) / scale
        mid = (local[:, [col, row]].min(0) + local[:, [col, row]].max(0)) / 2
        lo = mid - size / 2 * units
    h = side * local[:, w]                                        # height towards the viewer
    c = np.floor((local[:, col] - lo[0]) / units).astype(np.int64)
    r = np.floor((local[:, row] - lo[1]) / units).astype(np.int64)
    if pixel is None:                                             # the support holds every point
        c, r = np.clip(c, 0, size - 1), np.clip(r, 0, size - 1)
    inside = (c >= 0) & (c < size) & (r >= 0) & (r < size)
    if not inside.any():
        raise DataError(f"no point of the cloud falls inside the {size} x {size} view at {pixel} m per pixel")
    near = np.zeros(size * size)
    # nearness in (0, 1]: 1 on the surface nearest the viewer, above 0 on the farthest (a margin)
    np.maximum.at(near, r[inside] * size + c[inside], 1.0 - (h.max() - h[inside]) / ((1.0 + DEPTH_MARGIN) * L))
    near = near.reshape(size, size).astype(np.float32)
    if close is None and pixel is None:
        k = _auto_close(size, len(p))
    elif close is None:                                           # twice the typical gap between the points
        box = np.ptp(local[inside][:, [col, row]], 0) / units + 1
        k = int(math.ceil(2 * math.sqrt(float(box[0] * box[1]) / int(inside.sum()))))
        k = k if k % 2 else k + 1
    else:
        k = int(close)
    if k < 1:
        raise ConfigError("close", f"must be >= 1 pixel (1 = no closing), got {close}")
    if k > 1:
        import cv2

        near = cv2.morphologyEx(near, cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))
    extent = float(h.max() - h.min())
    behind = (1.0 - near) * (1.0 + DEPTH_MARGIN) * L             # h_max - h, cloud units
    back = np.full((size, size), extent)
    if support is not None:
        back = _support_depth(support, R, origin, (col, row, w), side, float(h.max()), lo, units, size, extent, L)
    depth = np.where(near > 0, camera_distance + behind * scale, camera_distance + back * scale)
    info = {**info, "camera_distance": float(camera_distance), "scale": float(scale), "pixel": units * scale,
            "units_per_pixel": units, "plane": (col, row, w), "image_lo": lo, "side": side, "size": size, "close": k}
    return depth.astype(np.float32), info


def _support_depth(support, R, origin, axes, side, h_max, lo, units, size, extent, L) -> np.ndarray:
    """Per pixel, the distance behind the nearest surface level at which the view ray meets the plane."""
    try:
        x0, normal = (np.asarray(a, np.float64).reshape(3) for a in support)
    except (TypeError, ValueError):
        raise DataError(f"support must be (point, normal), two 3-vectors, got {support!r}") from None
    if not (np.isfinite(x0).all() and np.isfinite(normal).all() and np.linalg.norm(normal) > 0):
        raise DataError(f"support must be a finite point and a non-zero normal, got {support!r}")
    col, row, w = axes
    nf = R @ normal                                              # the normal in frame coordinates
    u = lo[0] + (np.arange(size) + 0.5) * units
    v = lo[1] + (np.arange(size) + 0.5) * units
    # ray of pixel (r, c): frame point q(t) with q[col] = u_c, q[row] = v_r, q[w] = side (h_max - t)
    # the plane's signed distance (times |normal|) at q(t) is num - den t
    num = float(normal @ (origin - x0)) + nf[col] * u[None, :] + nf[row] * v[:, None] + nf[w] * side * h_max
    den = side * nf[w]
    cap = extent + L
    if abs(den) < 1e-9 * float(np.linalg.norm(normal)):         # rays parallel to the plane: above it, never met
        return np.where(num >= 0, cap, 0.0)
    return np.clip(num / den, 0.0, cap)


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
    R, origin = view_info["R"], view_info["origin"]
    if "units_per_pixel" in view_info:
        px, lo_u, lo_v = view_info["units_per_pixel"], *view_info["image_lo"]
    else:                                                      # orthographic_views' own geometry
        px = view_info["L"] / view_info["bins"]
        lo_u, lo_v = view_info["lo"][u_ax], view_info["lo"][v_ax]
    side = float(view_info.get("side", 1.0))
    cx, cy, angle, width, jaw = r[:5]
    u = lo_u + (cx + 0.5) * px                                 # pixel c covers [c, c+1) -> its centre is c + 0.5
    v = lo_v + (cy + 0.5) * px
    local = to_frame(p, origin, R)
    d = np.hypot(local[:, u_ax] - u, local[:, v_ax] - v)
    radius = max(1.5 * px, 1.5 * float(d.min()))
    h = float((side * local[d <= radius, w_ax]).max()) - float(insertion)   # nearest surface, then deeper
    centre = np.zeros(3)
    centre[[u_ax, v_ax, w_ax]] = (u, v, side * h)
    e = np.eye(3)
    closing = math.cos(angle) * e[u_ax] - math.sin(angle) * e[v_ax]
    approach = -side * e[w_ax]
    rot_local = np.stack([closing, np.cross(approach, closing), approach], 1)   # columns x, y, z
    pose = np.eye(4)
    pose[:3, :3] = R.T @ rot_local
    pose[:3, 3] = origin + R.T @ centre
    scale = view_info.get("scale", 1.0)
    quality = float(r[5]) if r.size > 5 else float("nan")
    return ViewGrasp(pose=pose, width=float(width * px * scale), jaw=float(jaw * px * scale), quality=quality)


def predict_view_grasps(model, points, n: int = 5, bins: int | None = None, camera_distance: float = 0.5,
                        scale: float = 1.0, close: int | None = None, insertion: float = 0.0,
                        pixel: float | None = None, toward=None, order_bins: int | None = None,
                        order: str = "reference", support=None) -> dict:
    """``model.predict_grasps`` on the most informative depth view, each rectangle lifted to 6-DoF.

    ``bins`` defaults to the model's input size (300 for GG-CNN); ``pixel``, ``toward``,
    ``order_bins``, ``order``, ``support``: see :func:`view_depth_image`. Returns ``{"rects": (k, 6) view
    pixels, "grasps": [ViewGrasp], "depth": (bins, bins) metres, "info": view geometry}``.
    """
    if bins is None:
        bins = int(getattr(model, "input_size", (300, 300))[0])
    depth, info = view_depth_image(points, bins=bins, camera_distance=camera_distance, scale=scale, close=close,
                                   pixel=pixel, toward=toward, order_bins=order_bins, order=order,
                                   support=support)
    rects = np.asarray(model.predict_grasps(depth, n=n))
    grasps = [view_grasp_to_6dof(row, info, points, insertion=insertion) for row in rects]   # n grasps, not points
    return {"rects": rects, "grasps": grasps, "depth": depth, "info": info}
