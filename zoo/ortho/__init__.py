"""Orthographic objects: GOOD descriptor, orthographic depth views, χ² K-NN, grasps on views.

GOOD (Kasaei et al. 2016), OrthographicNet's views (Kasaei 2019) and GG-CNN grasps on the most
informative view; see :mod:`zoo.ortho.good`, :mod:`zoo.ortho.knn` and :mod:`zoo.ortho.grasps`.
"""
from zoo.ortho.good import good_descriptor, local_reference_frame, orthographic_views
from zoo.ortho.grasps import ViewGrasp, predict_view_grasps, view_depth_image, view_grasp_to_6dof
from zoo.ortho.knn import KNNClassifier, chi2_distances, classification_metrics, object_features

__all__ = ["good_descriptor", "orthographic_views", "KNNClassifier", "local_reference_frame", "view_grasp_to_6dof",
           "ViewGrasp", "predict_view_grasps", "view_depth_image", "chi2_distances", "classification_metrics",
           "object_features"]
