"""Task-oriented grasping (TOG) data: the synthetic part-labelled benchmark, the TaskGrasp reader, one DataModule.

Modules: :mod:`~datamodules.tog.synthetic` (the procedural objects of :mod:`datamodules.geometry`
as a source: tasks, samples, splits, the semantic graph), :mod:`~datamodules.tog.taskgrasp` (the
TaskGrasp release) and :mod:`~datamodules.tog.datamodule` (:class:`TOGDataModule`, ``data=synthetic_tog
| taskgrasp``). Of the rest of GraspZoo they import only :mod:`zoo.errors` and :mod:`zoo.geometry` (poses and the
gripper frame of :mod:`zoo.geometry.poses`: approach ``+z``, closing ``+x``, metres).

Record and batch
----------------
A *raw source* — :class:`~datamodules.tog.synthetic.SyntheticTOGDataset` or
:class:`~datamodules.tog.taskgrasp.TaskGraspDataset` — has ``items`` (one dict per sample with at
least ``instance_id``, ``class_name``, ``task``) and ``record(i)``, a dict with

- ``points (P, 3)`` float32, object-centred metres; ``part_labels (P,)`` int64 (-1 = unknown);
- ``grasps (Gi, 4, 4)`` poses in the gripper frame of :mod:`zoo.geometry.poses`, same frame;
- ``labels (Gi,)`` float32 in {0, 1}; ``task``, ``class_name``, ``instance_id``, ``view`` (-1 =
  complete cloud) and ``camera_pose`` (4x4 or None); optionally ``stage2`` (TaskGrasp) and
  ``task_part`` (synthetic: the id in ``PARTS`` of the part the task's grasps must hold, −1 for
  none).

:class:`~datamodules.tog.datamodule.TOGSamples` turns records into contract samples
(``num_points`` points drawn without replacement, or with replacement from a smaller cloud;
``grasps_per_sample`` grasps padded with identity poses labelled -1; train-only augmentation: a
rotation about ``+z`` of points and grasps together, point jitter) and :func:`collate_tog` stacks
them into

- ``points`` float32 ``(B, N, 3)``; ``part_labels`` int64 ``(B, N)``; ``task_part`` int8 ``(B, N)``:
  1 on the points of the part the sample's task must be grasped by, 0 elsewhere (all 0 for an
  incompatible object-task pair), −1 everywhere when the source knows no parts (TaskGrasp);
- ``task``, ``object_class`` int64 ``(B,)`` (ids into ``dm.tasks`` / ``dm.classes``);
- ``grasps`` float32 ``(B, G, 4, 4)``: each the pose of the gripper frame in the object frame;
  ``control_points`` float32 ``(B, G, 6, 3)``: the six gripper control points of
  :func:`zoo.geometry.poses.control_points` in the object frame, metres;
- ``labels`` float32 ``(B, G)`` in {1, 0, -1}; ``meta``: list of ``B`` dicts (``instance_id``,
  ``class_name``, ``task_name``, ``view``, ``camera_pose`` as a nested list or None; TaskGrasp
  samples read with ``task1_results.txt`` also ``stage2``: whether the sample's object-task pair
  is a Stage-2 pair).

Semantic graph
--------------
:class:`~datamodules.tog.datamodule.TOGDataModule` also gives ``dm.graph``: a
:class:`~datamodules.tog.graph.SemanticGraph` (nodes ``(kind, name)`` for tasks, classes and the
concepts relating them, typed undirected edges ``(E, 2)``) or None (``data.graph=none``, or a
TaskGrasp copy without its ``knowledge_graph`` edge lists). Its task and class nodes are named
as ``dm.tasks`` / ``dm.classes``; every one keeps its edges whatever the split. It is the same for
every batch, so it travels with the DataModule (and a checkpoint), not in each batch.

Every source is brought to that one gripper frame before it reaches a batch (TaskGrasp's own
frame is mapped by :data:`~datamodules.tog.taskgrasp.TASKGRASP_TO_GRIPPER`).
"""
from datamodules.geometry.views import render_partial
from datamodules.tog.datamodule import (AUGMENT_DEFAULTS, GRAPHS, SOURCES, SPLITS, VIEWS, TOGDataModule, TOGSamples,
                                        collate_tog)
from datamodules.tog.graph import SemanticGraph, read_edge_list
from datamodules.tog.synthetic import (CLASSES, PARTS, TASK_PARTS, TASKS, SyntheticTOGDataset, SyntheticTOGGenerator,
                                       synthetic_graph, tog_split)
from datamodules.tog.taskgrasp import (TASKGRASP_TO_GRIPPER, TaskGraspDataset, parse_annotation, read_taskgrasp_graph,
                                       taskgrasp_vocab)

__all__ = [
    "AUGMENT_DEFAULTS", "GRAPHS", "SOURCES", "SPLITS", "VIEWS", "SemanticGraph", "read_edge_list", "synthetic_graph",
    "read_taskgrasp_graph", "TOGSamples", "collate_tog", "TOGDataModule",
    "CLASSES", "TASKS", "PARTS", "TASK_PARTS", "SyntheticTOGGenerator", "SyntheticTOGDataset", "render_partial", "tog_split",
    "TaskGraspDataset", "TASKGRASP_TO_GRIPPER", "parse_annotation", "taskgrasp_vocab",
]
