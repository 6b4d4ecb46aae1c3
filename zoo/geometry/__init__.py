"""Grasp geometry: planar rectangles (corners, exact IoU, angle difference, matching) and 6-DoF
grasp poses (:mod:`zoo.geometry.poses`)."""
from zoo.geometry.rectangles import angle_difference, rect_from_corners, rect_to_corners, wrap_angle
from zoo.geometry.iou import rect_iou, rect_match, rect_match_batch

__all__ = [
    "angle_difference",
    "rect_from_corners",
    "rect_to_corners",
    "wrap_angle",
    "rect_iou",
    "rect_match",
    "rect_match_batch",
]
from zoo.geometry import poses as _poses
from zoo.geometry.poses import (
    GRASP_DEPTH_RATIO,
    GRIPPER_DEPTH,
    GRIPPER_WIDTH,
    canonical_control_points,
    control_points,
    grasp_pose,
    invert_pose,
    look_at,
    rotation_z,
    transform_points,
)

__all__ += _poses.__all__
