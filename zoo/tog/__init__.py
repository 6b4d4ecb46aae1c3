"""Task-oriented 6-DoF grasping (TOG): PointNet++ point ops, TOG-v1 (coupled), TOG-v2 (decoupled,
with an affordance head) and, lazily, the Affordance-VP view planner (``zoo.tog.viewplan``)."""
from zoo.tog.module import TOGModule
from zoo.tog.pointops import (FeaturePropagation, SetAbstraction, SetAbstractionMSG, ball_query, farthest_point_sample,
                              group, index_points, knn, square_distance, three_interpolate)
from zoo.tog.v1 import TOGv1
from zoo.tog.v2 import TOGv2, representative_point

__all__ = [
    "TOGv1", "TOGv2", "TOGModule", "AffordanceVP", "representative_point",
    "farthest_point_sample", "ball_query", "knn", "index_points", "group", "square_distance", "three_interpolate",
    "SetAbstraction", "SetAbstractionMSG", "FeaturePropagation",
]

_LAZY = {"AffordanceVP": "zoo.tog.viewplan"}


def __getattr__(name: str):
    """``AffordanceVP`` is imported from ``zoo.tog.viewplan`` on first use (that module may not exist yet)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'zoo.tog' has no attribute {name!r}")
