"""Partial views of point clouds: what a pinhole camera sees (z-buffer hidden-point removal) and
cameras on a hemisphere around an object.

Views. :func:`render_partial` renders a view from a camera pose (OpenCV axes, camera-to-world):
every point is projected to a pinhole image grid and splatted, a point is visible when it is
within a tolerance of the z-buffer at its own pixel, and Gaussian depth noise moves the visible
points along their rays. :func:`hemisphere_cameras` places cameras on the upper hemisphere around
a target, looking at it. The synthetic TOG objects (:mod:`datamodules.geometry.tog_objects`) and
the occluded view-planning scenes (:mod:`zoo.tog.scenes`) render their views with them.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from zoo.geometry.poses import look_at

__all__ = ["PartialView", "render_partial", "hemisphere_cameras"]


class PartialView(NamedTuple):
    """A rendered view: visible ``points (M, 3)`` (input frame, with depth noise), their ``index``
    into the input cloud, and the ``depth`` image (``(H, W)`` z-buffer in metres, 0 = empty)."""

    points: np.ndarray
    index: np.ndarray
    depth: np.ndarray


def render_partial(points: np.ndarray, camera_pose: np.ndarray, *, image_size: tuple[int, int] = (128, 128),
                   fov_deg: float = 45.0, splat: int = 1, depth_tol: float = 0.005, noise_std: float = 0.001,
                   near: float = 0.01, rng: np.random.Generator | None = None) -> PartialView:
    """The points of ``points (N, 3)`` a pinhole camera at ``camera_pose`` sees, with depth noise.

    ``camera_pose`` is camera-to-world (OpenCV axes, as :func:`zoo.geometry.look_at` builds).
    Hidden-point removal by a point z-buffer: every point is projected to the ``image_size``
    (H, W) grid (focal length from the vertical ``fov_deg``) and splatted over a
    ``(2 splat + 1)^2`` pixel neighbourhood (so a surface sampled sparser than the pixel grid
    still occludes what lies behind it); a point is visible when its depth is within
    ``depth_tol`` of the buffer at its own pixel. Any point set works — one object, or a scene
    with occluders (pass the union and keep the indices you care about). Visible points are
    moved along their viewing rays by Gaussian noise of ``noise_std`` metres in depth
    (``rng`` draws it; ``noise_std = 0`` or ``rng=None`` gives exact points).
    """
    pts = np.asarray(points, dtype=np.float64)
    pose = np.asarray(camera_pose, dtype=np.float64)
    h, w = int(image_size[0]), int(image_size[1])
    rot, t = pose[:3, :3], pose[:3, 3]
    pc = (pts - t) @ rot                                   # camera coordinates
    z = pc[:, 2]
    f = (h / 2) / math.tan(math.radians(fov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = np.floor(f * pc[:, 0] / z + w / 2).astype(np.int64, copy=False) if len(pts) else np.zeros(0, np.int64)
        row = np.floor(f * pc[:, 1] / z + h / 2).astype(np.int64, copy=False) if len(pts) else np.zeros(0, np.int64)
    front = z > near
    inside = front & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    zbuf = np.full(h * w, np.inf)
    ids = np.flatnonzero(inside)
    offs = np.arange(-int(splat), int(splat) + 1)
    dr, dc = np.meshgrid(offs, offs, indexing="ij")
    rr = (row[ids, None] + dr.ravel()[None]).ravel()
    cc = (col[ids, None] + dc.ravel()[None]).ravel()
    zz = np.repeat(z[ids], dr.size)
    ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    np.minimum.at(zbuf, rr[ok] * w + cc[ok], zz[ok])
    visible = ids[z[ids] <= zbuf[row[ids] * w + col[ids]] + depth_tol]
    out = pc[visible]
    if rng is not None and noise_std > 0 and len(visible):
        dz = rng.normal(0.0, noise_std, len(visible))
        out = out * ((out[:, 2] + dz) / out[:, 2])[:, None]
    depth = np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(h, w)
    return PartialView(out @ rot.T + t, visible, depth)


def hemisphere_cameras(n: int, rng: np.random.Generator, distance=(0.5, 0.7), elevation_deg=(20.0, 70.0),
                       target=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``n`` camera poses ``(n, 4, 4)`` on the upper hemisphere around ``target``, looking at it.

    Azimuths are evenly spaced with a random offset (views that differ), elevation and
    distance uniform in their ranges.
    """
    az = rng.uniform(0, 2 * math.pi) + 2 * math.pi * np.arange(n) / max(n, 1)
    el = np.radians(rng.uniform(elevation_deg[0], elevation_deg[1], n))
    dist = rng.uniform(distance[0], distance[1], n)
    eye = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1) * dist[:, None]
    return look_at(eye + np.asarray(target), target)
