"""Evaluation metrics for grasp learning."""
from zoo.metrics.grouped_map import GroupedMAP
from zoo.metrics.rectangle import RectangleAccuracy, rectangle_accuracy_collection

__all__ = ["RectangleAccuracy", "rectangle_accuracy_collection", "GroupedMAP"]
