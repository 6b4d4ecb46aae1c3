"""Grasp geometry: planar rectangles (corners, exact IoU, angle difference, matching)."""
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
