"""Oriented grasp rectangles in image pixels.

A rectangle is a row ``(cx, cy, angle, width, jaw)``:

* ``cx, cy`` — centre in pixels, x to the right, y down (image convention);
* ``angle`` — direction of the grasp axis (the line the fingers close along), in radians,
  counter-clockwise as seen on screen (so the axis direction in pixel coordinates is
  ``(cos a, -sin a)``), wrapped to ``[-pi/2, pi/2)``: a parallel-jaw grasp is symmetric under
  a half turn;
* ``width`` — gripper opening, the rectangle's side along the grasp axis;
* ``jaw`` — finger size, the side across the grasp axis.

Corners follow the Cornell files as the GG-CNN line of readers interprets them: corner 0 -> 1
runs along the grasp axis (its length is the opening, its direction the angle), corner 1 -> 2
runs along the jaw. Corners 0-1 and 3-2 are the two edges swept by the gripper plates' tips.

Every function takes a ``numpy.ndarray`` or a ``torch.Tensor`` with any leading batch shape and
returns the same kind.
"""
from __future__ import annotations

import math

import numpy as np
import torch

__all__ = ["wrap_angle", "rect_to_corners", "rect_from_corners", "angle_difference"]


def _ns(a):
    return torch if isinstance(a, torch.Tensor) else np


def wrap_angle(angle):
    """Wrap grasp angles to ``[-pi/2, pi/2)`` (period pi)."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


def angle_difference(a, b):
    """Absolute difference of grasp angles modulo pi, in ``[0, pi/2]``."""
    d = (a - b) % math.pi
    xp = _ns(d)
    return xp.minimum(d, math.pi - d)


def rect_to_corners(r):
    """``(..., 5)`` rectangles -> ``(..., 4, 2)`` corners as ``(x, y)``.

    Corner 0 -> 1 is along the grasp axis (length ``width``), corner 1 -> 2 along the jaw.
    """
    xp = _ns(r)
    cx, cy, a, w, j = (r[..., i] for i in range(5))
    ax, ay = xp.cos(a), -xp.sin(a)        # unit grasp axis in pixel coordinates (y down)
    jx, jy = -ay, ax                      # unit jaw direction (axis rotated by +90 deg on screen)
    hw, hj = w / 2, j / 2
    p0 = (cx - hw * ax - hj * jx, cy - hw * ay - hj * jy)
    p1 = (cx + hw * ax - hj * jx, cy + hw * ay - hj * jy)
    p2 = (cx + hw * ax + hj * jx, cy + hw * ay + hj * jy)
    p3 = (cx - hw * ax + hj * jx, cy - hw * ay + hj * jy)
    pts = [xp.stack(p, -1) for p in (p0, p1, p2, p3)]
    return xp.stack(pts, -2)


def rect_from_corners(c):
    """``(..., 4, 2)`` corners -> ``(..., 5)`` rectangles; inverse of :func:`rect_to_corners`.

    Works for any quadrilateral given in that order (e.g. hand-labelled, slightly skewed
    rectangles): the centre is the mean of the corners, the angle and width come from the
    mean of edges 0->1 and 3->2, the jaw from the mean of edges 1->2 and 0->3.
    """
    xp = _ns(c)
    centre = c.mean(-2)
    axis = ((c[..., 1, :] - c[..., 0, :]) + (c[..., 2, :] - c[..., 3, :])) / 2
    jaw = ((c[..., 2, :] - c[..., 1, :]) + (c[..., 3, :] - c[..., 0, :])) / 2
    angle = wrap_angle(xp.arctan2(-axis[..., 1], axis[..., 0]))
    width = xp.hypot(axis[..., 0], axis[..., 1])
    jaw_len = xp.hypot(jaw[..., 0], jaw[..., 1])
    return xp.stack([centre[..., 0], centre[..., 1], angle, width, jaw_len], -1)
