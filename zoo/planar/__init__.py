"""Planar grasp detection: dense quality/angle/width maps -> oriented grasp rectangles.

The names below are the published models' public names. A model added later needs no line here: its
config names its class by module (``zoo.planar.<name>.<Class>``) and ``zoo.registry.MODELS`` lists it
(ARCHITECTURE.md, "Where a change goes").
"""
from zoo.planar.gaussian_gcnn import GaussianGCNN
from zoo.planar.ggcnn import GGCNN
from zoo.planar.ggcnn2 import GGCNN2
from zoo.planar.grconvnet import GRConvNet
from zoo.planar.module import PlanarGraspModule

__all__ = ["GGCNN", "GGCNN2", "GRConvNet", "GaussianGCNN", "PlanarGraspModule"]
