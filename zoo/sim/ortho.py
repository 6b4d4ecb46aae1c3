"""Orthographic-view grasping in the simulator (``zoo simulate ... views=ortho``), step by step.

The pipeline of the orthographic thread (GG-CNN on GOOD's most informative view, approach
orthogonal to that view), with the frame conventions of every step:

1. **Camera -> cloud** (:func:`camera_points`): every pixel of the top-down depth image with a
   valid depth is back-projected (:func:`zoo.sim.execute.pixel_to_world`); the points more than
   ``min_height`` (5 mm) above the table are the object. World metres, z up.
2. **Cloud -> GOOD frame and view** (:func:`zoo.ortho.grasps.view_depth_image`): the view GOOD
   ranks first, computed with ``order_bins`` (15, GOOD's default) bins per side: at the image
   size (300) nearly every point has a bin of its own, so all three views have an entropy of
   about ``log2 N`` and the "most informative" one would be a matter of rounding. The viewer is
   put on the side of the view plane that faces the camera (``toward`` = camera − centroid): the
   GOOD frame's sign rules make ``+w`` point down into the table about half the time, and a view
   from below shows the inside of a partial cloud and asks for an approach through the table.
3. **View -> depth image** at the camera's pixel size at the table (``pixel = z_cam / f``
   metres per pixel, :func:`view_pixel`), ``size × size`` pixels (the model's input size), the
   object at the centre: a planar model trained on that camera sees the object at the size it
   was trained on. (A view that fills the image makes a 10 cm object 300 pixels wide — several
   times anything in the training data — and turns the model's widths, in pixels, into openings
   of a few millimetres.) Depth values are metres (nearest surface at ``camera_distance``, the
   background at the object's far side); the planar models centre each image on its mean, so
   only the relief matters, as in the camera images. The background is the table (``support``):
   each empty pixel holds the depth at which its ray meets the table, as in a camera image; the
   plane at the cloud's far side would be the top face itself for a box seen from above, which
   would then vanish from the image.
4. **Planar model** on that image -> rectangles ``(cx, cy, angle, width, jaw, quality)``.
5. **Rectangle -> 6-DoF** (:func:`zoo.ortho.grasps.view_grasp_to_6dof`): the approach is
   orthogonal to the view plane, into the object; the centre is the nearest surface under the
   rectangle centre; the closing axis is the rectangle's axis in the plane; width in metres.
6. **6-DoF -> gripper pose** (:func:`gripper_pose`): the gripper's z axis points away from the
   object (the view pose's z reversed, its y reversed to stay right-handed); the fingertips go
   ``grasp_depth`` beyond the surface along the approach; then the whole gripper (fingers at the
   executed opening and palm, :func:`zoo.sim.gripper.lowest_point`) is raised until its lowest
   point is ``table_clearance`` above the table — for a top-down grasp that is the fingertips,
   for a side grasp the lower finger or the palm's end, which would otherwise be driven into the
   table. A grasp whose approach rises (``from_below``) is not executed.
7. **Execution**: :func:`zoo.sim.execute.execute_grasp` moves along the pose's own approach.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from zoo.errors import ConfigError
from zoo.ortho.good import ORDERS
from zoo.ortho.grasps import predict_view_grasps
from zoo.sim.execute import GraspPose, pixel_to_world
from zoo.sim.gripper import lowest_point

__all__ = ["camera_points", "view_pixel", "gripper_pose", "ortho_planner", "ortho_options", "ORDER_BINS", "TABLE"]

ORDER_BINS = 15           # bins per side of the GOOD distributions that rank the views
MIN_POINTS = 10
TABLE = ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))   # the table plane z = 0, normal up


def camera_points(depth: np.ndarray, camera, min_height: float = 0.005) -> np.ndarray:
    """``(N, 3)`` world points of the depth image's pixels more than ``min_height`` above the table."""

    d = np.asarray(depth, np.float64)
    h, w = d.shape
    vv, uu = np.mgrid[0:h, 0:w]
    pts = pixel_to_world(uu, vv, d, camera).reshape(-1, 3)
    keep = (d.reshape(-1) > 0) & (pts[:, 2] > float(min_height))
    return pts[keep]


def view_pixel(camera) -> float:
    """Metres per pixel of the camera at the table (``z / fx``): the scale the model was trained at."""
    return float(camera.z) / float(camera.fx)


def gripper_pose(grasp, params, max_opening: float, rect=None):
    """A :class:`~zoo.ortho.grasps.ViewGrasp` in world metres -> :class:`~zoo.sim.execute.GraspPose`,
    or ``"from_below"`` when its approach rises (step 6 of the module docstring)."""

    pose = np.asarray(grasp.pose, np.float64)
    rot = pose[:3, :3] @ np.diag([1.0, -1.0, -1.0])     # gripper z away from the object
    if rot[2, 2] < -1e-9:                                # the approach rises: it comes from under the table
        return "from_below"
    opening = float(min(grasp.width, max_opening))
    tip = pose[:3, 3] + pose[:3, 2] * params.grasp_depth
    low = tip[2] + lowest_point(rot, opening)
    if low < params.table_clearance:
        tip[2] += params.table_clearance - low
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    r = tuple(float(x) for x in np.asarray(rect, np.float64).reshape(-1)) if rect is not None else ()
    return GraspPose(position=tuple(float(c) for c in tip), yaw=float(yaw), opening=opening, width=float(grasp.width),
                     jaw=float(grasp.jaw), surface_z=float(pose[2, 3]), quality=float(grasp.quality), rect=r,
                     clipped=bool(grasp.width > max_opening), rotation=tuple(float(x) for x in rot.ravel()),
                     view_normal=tuple(float(x) for x in -pose[:3, 2]))


def ortho_options(node) -> dict:
    """The ``ortho`` node of ``configs/simulate.yaml`` -> keyword arguments of :func:`ortho_planner`
    (``order_bins``, ``order``, ``pixel``), or ``ConfigError("ortho.KEY", ...)``."""

    opts = dict(node or {})
    unknown = sorted(set(opts) - {"order_bins", "order", "pixel"})
    if unknown:
        raise ConfigError(f"ortho.{unknown[0]}", "unknown key; expected order_bins, order, pixel")
    b = opts.get("order_bins", ORDER_BINS)
    if isinstance(b, bool) or not isinstance(b, int) or b < 1:
        raise ConfigError("ortho.order_bins", f"must be an integer >= 1, got {b!r}")
    if opts.get("order", "reference") not in ORDERS:
        raise ConfigError("ortho.order", f"must be one of {', '.join(ORDERS)}, got {opts.get('order')!r}")
    px = opts.get("pixel")
    if px is not None and not (isinstance(px, (int, float)) and not isinstance(px, bool) and px > 0):
        raise ConfigError("ortho.pixel", f"must be > 0 metres per pixel or null (the camera's), got {px!r}")
    return opts


def ortho_planner(model, camera, params, max_opening: float, n: int, order_bins: int = ORDER_BINS,
                  pixel: float | None = None, size: int | None = None, order: str = "reference") -> Callable:
    """``plan(depth, rgb) -> (view image, rows, poses)`` for :func:`zoo.sim.execute.run_protocol`.

    ``model``: anything with ``predict_grasps(depth, n=)`` (a planar zoo model); ``pixel``: metres
    per view pixel (default :func:`view_pixel` of ``camera``); ``size``: view pixels per side
    (default the model's ``input_size``, else 300). See the module docstring for the steps.
    """

    px = view_pixel(camera) if pixel is None else float(pixel)
    side = int(size or getattr(model, "input_size", (300, 300))[0])
    eye = np.array([camera.x, camera.y, camera.z], np.float64)

    def plan(depth, rgb):
        pts = camera_points(depth, camera)
        if len(pts) < MIN_POINTS:
            return depth, np.zeros((0, 6)), []
        out = predict_view_grasps(model, pts, n=n, bins=side, pixel=px, toward=eye - pts.mean(0),
                                  order_bins=order_bins, order=order, support=TABLE)
        rows = np.asarray(out["rects"], np.float64).reshape(-1, 6)
        poses = [gripper_pose(g, params, max_opening, r) for r, g in zip(rows, out["grasps"])]
        return out["depth"], rows, poses

    return plan
