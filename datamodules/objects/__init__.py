"""Object point clouds of the orthographic thread: ModelNet10, the restaurant objects, synthetic objects.

Modules: :mod:`~datamodules.objects.readers` (OFF and PCD files, surface sampling),
:mod:`~datamodules.objects.datasets` (the datasets, ``objects=modelnet10 | restaurant |
synthetic_objects``) and :mod:`~datamodules.objects.splits`. Of the rest of GraspZoo they import
only :mod:`zoo.errors`.

Item contract
-------------
Every dataset is a sequence of items, ``dataset[i]`` (or ``dataset.item(i)``) a dict

- ``points``: float32 ``(N, 3)``, metres, in the object's (or the sensor's) frame; ``N`` may vary
  between items (partial views, un-subsampled PCD files);
- ``label``: int, an index into ``dataset.classes``;
- ``instance_id``: str, the physical object (views of one object share it);
- ``path``: str, the file read or, for generated items, ``synthetic:<instance>/view<k>``,

with ``classes``, ``labels`` (n,), ``instance_ids`` and ``paths`` on the dataset. There is no
DataModule and no batching: the orthographic thread (``zoo/ortho``, ``zoo classify``) describes
each cloud on its own. Splits (:mod:`~datamodules.objects.splits`: :func:`kfold_splits`,
:func:`train_test_split`, and :func:`partition_scheme` naming the thesis's two schemes ``cv10`` and
``holdout3x80``) are grouped by ``instance_id`` — views of one object never land on both
sides — and stratified by class.

Datasets
--------

- :class:`ModelNet10Dataset` — Wu et al. 2015, layout ``<root>/<class>/{train,test}/<class>_NNNN.off``.
  OFF meshes are read by :func:`~datamodules.objects.readers.read_off` (which accepts the header joined to the counts, as in
  ``OFF490 518 0``, found in some ModelNet files) and ``n_points`` points are sampled on the surface,
  area-weighted, seeded per item (:func:`sample_surface`). The dataset's own train/test split is
  :meth:`ModelNet10Dataset.fixed_split`.
- :class:`RestaurantDataset` — the restaurant RGB-D object dataset of the GOOD papers (Kasaei et
  al.), layout ``<root>/<Category>/…/*.pcd`` (10 categories); PCD files are read by
  :func:`~datamodules.objects.readers.read_pcd` (ASCII and binary ``DATA``, fields ``x y z`` plus any others). The instance of
  a file is the folder under its category that holds it (the file stem when it lies directly in
  the category folder).
- :class:`SyntheticObjectDataset` — the restaurant categories (bottle, bowl, flask, fork, knife,
  mug, plate, spoon, teapot, vase) as parametric meshes with random dimensions (metres), randomly
  rotated, sampled like ModelNet; ``partial=True`` keeps only the points visible from a random
  viewpoint (a z-buffer), as an RGB-D camera would see one side.

Bad files: :meth:`ObjectDataset.load` skips an item whose file is malformed and counts it in
``dataset.skipped`` (a list of ``(path, message)``), or raises with ``on_error="raise"``; the
readers raise :class:`~zoo.errors.DataError` naming the file and line.
"""
from datamodules.objects.datasets import (OBJECT_CLASSES, ModelNet10Dataset, ObjectDataset, RestaurantDataset,
                                          SyntheticObjectDataset, object_mesh, visible_points)
from datamodules.objects.readers import read_off, read_pcd, sample_surface
from datamodules.objects.splits import PARTITION_SCHEMES, kfold_splits, partition_scheme, train_test_split

__all__ = ["OBJECT_CLASSES", "read_off", "read_pcd", "sample_surface", "ObjectDataset", "ModelNet10Dataset",
           "RestaurantDataset", "SyntheticObjectDataset", "object_mesh", "visible_points", "kfold_splits",
           "partition_scheme", "PARTITION_SCHEMES",
           "train_test_split"]
