"""Planar grasp data: the synthetic generator, the Cornell and Jacquard readers, one DataModule.

Modules: :mod:`~datamodules.planar.base` (dataset bases, augmentation, collate),
:mod:`~datamodules.planar.synthetic` (the procedural scenes of :mod:`datamodules.geometry` as a
source, and the Cornell-format writer), :mod:`~datamodules.planar.cornell`,
:mod:`~datamodules.planar.jacquard` (on-disk readers) and :mod:`~datamodules.planar.datamodule`
(:class:`PlanarGraspDataModule`, ``data=synthetic_planar | cornell | jacquard``). They import the
shared :mod:`datamodules.geometry`, :mod:`datamodules.images`, :mod:`datamodules.splits`,
:mod:`datamodules.loaders`, and of the rest of GraspZoo only :mod:`zoo.errors`,
:mod:`zoo.geometry` and :mod:`zoo.imaging`.

Raw sample
----------
Every source yields raw geometry, never model targets (each model encodes its own targets from
the rectangles, so an ablation such as ±GGT changes only the model). ``PlanarDataset.load(i)``
returns a dict:

- ``depth``: float32 ``(H, W)``, metres (the Cornell files: distance from the camera; the
  synthetic scenes: z-depth by default); 0 or NaN marks a missing pixel. None for ``input=rgb``;
- ``rgb``: uint8 ``(H, W, 3)`` in RGB order, or None;
- ``grasps``: float32 ``(G, 5)`` positive rectangles ``(cx, cy, angle, width, jaw)`` in that image's
  pixels; ``negatives`` (file readers) the same for negative rectangles, never used as positives;
- ``id``, ``object_id`` (object-wise splits), ``path`` (the source file; ``""`` for synthetic);
- optionally ``frame``: the 2×3 affine from the source file's pixels to those of the returned
  arrays (a reader that resizes on load, as Jacquard's; identity otherwise).

Batch
-----
:class:`~datamodules.planar.base.PlanarDataset` inpaints missing depth
(:func:`zoo.imaging.inpaint_depth`), augments image and rectangles together (training only:
rotation, scale, shift) and crops an ``image_size`` square; :func:`collate_planar` stacks samples
into

- ``image``: float32 ``(B, C, H, W)`` with ``H = W = image_size``; ``C`` is 1 (``input=depth``),
  3 (``rgb``) or 4 (``rgbd``, depth first) as :data:`zoo.imaging.INPUT_CHANNELS` says. Depth is in
  metres *before* normalisation (the model normalises: depth minus its per-image mean, clipped to
  ``[-1, 1]``; RGB minus its per-image channel means — :func:`zoo.planar.preprocess.normalise_image`);
  RGB channels are in ``[0, 1]``;
- ``grasps``: float32 ``(B, G, 5)`` rows ``(cx, cy, angle, width, jaw)`` in network-input pixels
  and radians, padded with NaN rows to the largest count in the batch (``G >= 1``). ``cx, cy``: the
  centre, x right and y down (pixel ``(row, col)`` is the point ``x = col, y = row``); ``angle``: of
  the grasp axis, counter-clockwise on screen, in ``[-pi/2, pi/2)``; ``width``: the gripper opening
  along that axis; ``jaw``: the finger size across it (:mod:`zoo.geometry.rectangles`);
- ``meta``: dict of lists of length ``B`` — ``id``, ``object_id``, ``path``; the file readers add
  ``affine``, 6 floats (row-major 2×3) mapping the source file's pixels to the network-input
  pixels of the sample (:func:`~datamodules.planar.jacquard.grasps_to_source` inverts it).
"""
from datamodules.geometry.shapes import EXTRA_SHAPES, SHAPES, draw_shape
from datamodules.geometry.tabletop import Camera
from datamodules.planar.base import (AUGMENT_DEFAULTS, CROPS, FilePlanarDataset, PlanarDataset, SyntheticPlanarDataset,
                                     augment_affine, collate_planar, transform_rects)
from datamodules.planar.cornell import CornellDataset, convert_cornell, read_cornell_rectangles
from datamodules.planar.datamodule import SOURCES, PlanarGraspDataModule
from datamodules.planar.jacquard import (JacquardDataset, JacquardPredictionWriter, grasps_to_source,
                                         read_jacquard_grasps, write_jacquard_grasps)
from datamodules.planar.synthetic import SyntheticPlanarGenerator, make_cornell_dataset

__all__ = [
    "AUGMENT_DEFAULTS", "CROPS", "SOURCES", "augment_affine", "transform_rects", "collate_planar",
    "PlanarDataset", "SyntheticPlanarDataset", "FilePlanarDataset", "PlanarGraspDataModule",
    "CornellDataset", "read_cornell_rectangles", "convert_cornell",
    "JacquardDataset", "read_jacquard_grasps", "write_jacquard_grasps", "JacquardPredictionWriter", "grasps_to_source",
    "SHAPES", "EXTRA_SHAPES", "Camera", "SyntheticPlanarGenerator", "draw_shape", "make_cornell_dataset",
]
