"""6-DoF gripper poses, gripper control points and camera poses.

The parallel-jaw gripper frame used throughout GraspZoo's task-oriented (TOG) thread:

* origin at the palm centre;
* ``+z`` = approach direction (palm -> object);
* ``+x`` = closing direction (from one finger to the other);
* ``+y`` = ``z x x`` (right-handed);
* the fingers span ``z in [depth/2, depth]`` at ``x = +-width/2``, fingertips at ``z = depth``;
  the object is held between the fingers around ``z = 0.75 depth`` (:data:`GRASP_DEPTH_RATIO`).

A grasp is a 4x4 homogeneous pose mapping gripper coordinates to the points' frame. The six
*control points* (the wrist, the palm centre and the finger bases and tips, as the 6-DoF
GraspNet family of Mousavian et al. 2019 summarises a gripper for pose distances and as the
TOG models encode a grasp) are the pose applied to

``[[0, 0, 0], [0, 0, d/2], [w/2, 0, d/2], [-w/2, 0, d/2], [w/2, 0, d], [-w/2, 0, d]]``.

Cameras follow the OpenCV convention: ``+z`` forward (the viewing direction), ``+x`` right,
``+y`` down in the image; a camera pose maps camera coordinates to world coordinates.

Every function taking poses or points accepts ``numpy.ndarray`` or ``torch.Tensor`` with any
leading batch shape and returns the same kind (``look_at`` and the small builders are numpy).
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = [
    "GRIPPER_WIDTH",
    "GRIPPER_DEPTH",
    "GRASP_DEPTH_RATIO",
    "canonical_control_points",
    "control_points",
    "transform_points",
    "invert_pose",
    "look_at",
    "rotation_z",
    "grasp_pose",
]

#: maximum opening of the parallel-jaw gripper, metres (a Franka-hand class gripper)
GRIPPER_WIDTH = 0.08
#: finger length from the palm to the fingertips along the approach axis, metres
GRIPPER_DEPTH = 0.06
#: where along the approach axis (as a fraction of the depth) a grasped object sits
GRASP_DEPTH_RATIO = 0.75


def _ns(a):
    return torch if isinstance(a, torch.Tensor) else np


def canonical_control_points(width: float = GRIPPER_WIDTH, depth: float = GRIPPER_DEPTH) -> np.ndarray:
    """The six control points ``(6, 3)`` of the gripper in its own frame (float64)."""
    w, d = float(width), float(depth)
    return np.array([[0, 0, 0], [0, 0, d / 2], [w / 2, 0, d / 2], [-w / 2, 0, d / 2], [w / 2, 0, d], [-w / 2, 0, d]],
                    dtype=np.float64)


def transform_points(poses, points):
    """Apply 4x4 ``poses (..., 4, 4)`` to ``points (..., N, 3)``; leading shapes broadcast.

    ``out[..., n, :] = R @ points[..., n, :] + t``. A single pose ``(4, 4)`` with a cloud
    ``(N, 3)`` gives ``(N, 3)``; poses ``(G, 4, 4)`` with one cloud ``(N, 3)`` give ``(G, N, 3)``
    (use ``points[None]`` / ``poses[:, None]`` to broadcast otherwise).
    """
    ns = _ns(poses)
    if ns is torch:
        points = torch.as_tensor(points, dtype=poses.dtype, device=poses.device)
        rot = poses[..., :3, :3].transpose(-1, -2)
    else:
        points = np.asarray(points)
        rot = np.swapaxes(poses[..., :3, :3], -1, -2)
    return points @ rot + poses[..., None, :3, 3]


def control_points(poses, width: float = GRIPPER_WIDTH, depth: float = GRIPPER_DEPTH):
    """Control points ``(..., 6, 3)`` of grasps ``poses (..., 4, 4)`` (see the module docstring)."""
    canon = canonical_control_points(width, depth)
    if isinstance(poses, torch.Tensor):
        canon = torch.as_tensor(canon, dtype=poses.dtype, device=poses.device)
    else:
        poses = np.asarray(poses)
        canon = canon.astype(poses.dtype if np.issubdtype(poses.dtype, np.floating) else np.float64)
    return transform_points(poses, canon)


def invert_pose(poses):
    """Inverse of rigid poses ``(..., 4, 4)`` (``[R^T, -R^T t]``), numpy or torch."""
    ns = _ns(poses)
    rt = poses[..., :3, :3].transpose(-1, -2) if ns is torch else np.swapaxes(poses[..., :3, :3], -1, -2)
    out = poses.clone() if ns is torch else np.array(poses, copy=True)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ poses[..., :3, 3, None])[..., 0]
    out[..., 3, :3] = 0
    out[..., 3, 3] = 1
    return out


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def look_at(eye, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world poses ``(..., 4, 4)`` of cameras at ``eye (..., 3)`` looking at ``target``.

    OpenCV convention: the camera's ``+z`` points from ``eye`` to ``target``, ``+x`` is
    ``normalise(z x up)`` (image right) and ``+y = z x x`` (image down), so the world's ``up``
    appears upward in the image. When the view direction is (anti)parallel to ``up`` the
    world axis least aligned with it serves as ``up`` instead, so every pose is well defined.
    ``eye``, ``target`` and ``up`` broadcast against each other.
    """
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    shape = np.broadcast_shapes(eye.shape, target.shape, up.shape)
    eye, target, up = (np.broadcast_to(a, shape) for a in (eye, target, up))
    fwd = target - eye
    if np.any(np.linalg.norm(fwd, axis=-1) < 1e-12):
        raise ValueError("look_at: eye and target coincide")
    z = _normalise(fwd)
    x = np.cross(z, up)
    bad = np.linalg.norm(x, axis=-1) < 1e-6 * np.maximum(np.linalg.norm(up, axis=-1), 1e-12)
    if np.any(bad):
        alt = np.eye(3)[np.argmin(np.abs(z), axis=-1)]
        x = np.where(bad[..., None], np.cross(z, alt), x)
    x = _normalise(x)
    y = np.cross(z, x)
    out = np.zeros(shape[:-1] + (4, 4))
    out[..., :3, 0], out[..., :3, 1], out[..., :3, 2], out[..., :3, 3] = x, y, z, eye
    out[..., 3, 3] = 1.0
    return out


def rotation_z(angle) -> np.ndarray:
    """4x4 rotations about ``+z`` by ``angle`` radians (any shape ``S`` -> ``S + (4, 4)``)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = out[..., 3, 3] = 1.0
    return out


def grasp_pose(centre, closing, approach, depth_ratio=GRASP_DEPTH_RATIO, depth: float = GRIPPER_DEPTH) -> np.ndarray:
    """Gripper poses ``(..., 4, 4)`` holding ``centre`` between the fingers.

    ``closing`` becomes the gripper's ``+x`` and ``approach`` (orthogonalised against it) its
    ``+z``; the palm is placed at ``centre - depth_ratio * depth * z`` so that the centre sits at
    ``z = depth_ratio * depth`` in the gripper frame.
    """
    c = np.asarray(centre, dtype=np.float64)
    x = _normalise(np.asarray(closing, dtype=np.float64))
    a = np.asarray(approach, dtype=np.float64)
    z = _normalise(a - np.sum(a * x, -1, keepdims=True) * x)
    y = np.cross(z, x)
    ratio = np.asarray(depth_ratio, dtype=np.float64)[..., None]
    shape = np.broadcast_shapes(c.shape, x.shape, z.shape)
    out = np.zeros(shape[:-1] + (4, 4))
    out[..., :3, 0], out[..., :3, 1], out[..., :3, 2] = x, y, z
    out[..., :3, 3] = c - ratio * float(depth) * z
    out[..., 3, 3] = 1.0
    return out

