"""GraspZoo's data layer: DataModules and dataset readers, one package per research thread.

- :mod:`datamodules.planar` — depth / RGB-D images and grasp rectangles (synthetic scenes,
  Cornell, Jacquard);
- :mod:`datamodules.tog` — part-labelled object clouds, tasks and 6-DoF grasps (synthetic,
  TaskGrasp);
- :mod:`datamodules.objects` — object point clouds for classification (ModelNet10, restaurant
  objects, synthetic).

Each package's docstring is its data contract (what a sample and a batch hold, shapes, units,
frames). Shared pieces: :mod:`datamodules.geometry` (the synthetic sources' shapes, scenes and
objects, which the simulator and the view-planning scenes import too), :mod:`datamodules.images`
(depth / RGB image files), :mod:`datamodules.splits` (image- and object-wise splits),
:mod:`datamodules.loaders` (the train / val / test DataLoaders). The data layer yields raw geometry, never model targets, and
imports no model package (``zoo.planar``, ``zoo.tog``, ``zoo.ortho``, ``zoo.sim``) nor Hydra:
only :mod:`zoo.errors`, :mod:`zoo.geometry` and :mod:`zoo.imaging` (``tests/test_architecture.py``
checks it). See ARCHITECTURE.md.
"""
