"""Seeded procedural task-oriented grasping (TOG) benchmark: part-labelled objects, tasks, 6-DoF grasps.

The synthetic counterpart of TaskGrasp (Murali et al. 2020): the same question — *which of these
stable grasps of this object suits this task?* — on objects whose parts are known exactly, so the
ground truth is a geometric rule instead of a crowd vote.

The objects are geometry and live in :mod:`datamodules.geometry` (the view-planning scenes import
them from there): the classes, parts, tasks and primitives (:mod:`datamodules.geometry.parts`,
whose docstring gives the task rule), the antipodal grasps and their held parts
(:mod:`datamodules.geometry.antipodal`), the partial views (:mod:`datamodules.geometry.views`) and
the instances, a pure function of ``(seed, class, instance)``
(:class:`~datamodules.geometry.tog_objects.SyntheticTOGObjects`). This module is the TOG
DataModule's synthetic source made of them:

- :class:`SyntheticTOGGenerator`: the instances plus the tasks of each (every task its class
  affords, and ``n_incompatible_tasks`` others as all-negative samples) and the index of samples,
  one per (instance, view, task); :class:`SyntheticTOGDataset`: their raw records (see
  :mod:`datamodules.tog`). Views: ``views="complete"`` gives the whole sampled surface, partial
  views those rendered from cameras on a hemisphere around the object; grasps are always those
  of the complete object, in the same object-centred frame.
- Semantic graph (:func:`synthetic_graph`): the benchmark's own generative structure as a
  :class:`~datamodules.tog.graph.SemanticGraph`. A task is defined by the part kinds it needs (the
  parts :data:`TASK_PARTS` names for it, over every class: ``task --needs--> part``), a class by the
  parts it is built of (``class --has_part--> part``) and its super-class (:data:`SUPERCLASSES`,
  ``class --is_a--> superclass``), so a held-out task shares part-kind nodes with the seen ones. The
  graph holds every task and class whatever the split: only grasp labels are withheld, as in
  TaskGrasp's protocol.
- Splits (:func:`tog_split`) follow TaskGrasp's protocols: held-out instances, tasks or classes,
  k-fold, deterministic per seed.

The vocabulary (``CLASSES``, ``TASKS``, ``PARTS``, ``TASK_PARTS``) is re-exported here; the
geometry that moved (``CLASS_SPECS``, ``Primitive``, ``class_parts``, ``sample_surface``,
``grasp_regions``, ``held_parts``, ``antipodal_grasps``, ``task_labels``, ``PartialView``,
``render_partial``, ``hemisphere_cameras``, ``TOGInstance``) is still importable from here, with a
``DeprecationWarning`` naming its new module.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from datamodules.geometry import parts as _parts
from datamodules.geometry.parts import CLASSES, PARTS, TASK_PARTS, TASKS
from datamodules.geometry.tog_objects import SyntheticTOGObjects
from datamodules.splits import _natural_key, make_split
from datamodules.tog.graph import SemanticGraph
from zoo.errors import ConfigError
from zoo.moved import moved

__all__ = [
    "CLASSES",
    "TASKS",
    "PARTS",
    "TASK_PARTS",
    "SUPERCLASSES",
    "synthetic_graph",
    "SyntheticTOGGenerator",
    "SyntheticTOGDataset",
    "tog_split",
]

#: names that moved to the geometry package -> their module (imported from here with a DeprecationWarning)
MOVED: dict[str, str] = {
    **dict.fromkeys(("CLASS_SPECS", "Primitive", "class_parts", "sample_surface", "task_labels"),
                    "datamodules.geometry.parts"),
    **dict.fromkeys(("grasp_regions", "held_parts", "antipodal_grasps"), "datamodules.geometry.antipodal"),
    **dict.fromkeys(("PartialView", "render_partial", "hemisphere_cameras"), "datamodules.geometry.views"),
    "TOGInstance": "datamodules.geometry.tog_objects",
}


def __getattr__(name: str):
    return moved(__name__, MOVED, name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(MOVED))


#: class -> super-class: the synthetic graph's ``is_a`` nodes (what kind of object it is, not how it is grasped)
SUPERCLASSES: dict[str, str] = {"mug": "container", "cup": "container", "bottle": "container",
                                "watering_can": "container", "pan": "cookware", "knife": "utensil",
                                "spatula": "utensil", "brush": "tool", "hammer": "tool"}

def synthetic_graph(classes: Sequence[str] | None = None) -> SemanticGraph:
    """The benchmark's semantic graph (see the module): every task of :data:`TASKS`, the classes
    (all of :data:`CLASSES` by default), the part kinds and super-classes; edges ``needs`` (task ->
    part, from :data:`TASK_PARTS` over those classes), ``has_part`` (class -> part) and ``is_a``
    (class -> super-class). No edge joins a task to a class directly: which classes afford a task is
    what the grasp labels say."""
    classes = list(CLASSES if classes is None else classes)
    rows = [("task", t, "needs", "part", TASK_PARTS[c][t]) for t in TASKS for c in classes if t in TASK_PARTS[c]]
    rows += [("class", c, "has_part", "part", p) for c in classes for p in _parts.class_parts(c)]
    rows += [("class", c, "is_a", "superclass", SUPERCLASSES[c]) for c in classes]
    g = SemanticGraph.from_triples(rows)
    # tasks no chosen class affords still are nodes (with no edge)
    missing = [t for t in TASKS if g.index("task", t) < 0]
    return SemanticGraph(missing + g.nodes, ["task"] * len(missing) + g.kinds, g.edges + len(missing), g.edge_types)


# -- the DataModule's source -----------------------------------------------------------------------
class SyntheticTOGGenerator(SyntheticTOGObjects):
    """The synthetic source: the instances of :class:`~datamodules.geometry.tog_objects.SyntheticTOGObjects`
    (``instance(cls, k)``, a pure function of ``(seed, cls, k)``), the tasks of each and the index of samples.

    Args: those of :class:`~datamodules.geometry.tog_objects.SyntheticTOGObjects` (seed,
    n_instances_per_class, classes, n_points, grasps_per_instance, n_views, render, cameras,
    grasping), and ``n_incompatible_tasks``: incompatible tasks added per instance as all-negative
    samples (1; TaskGrasp too annotates tasks an object does not afford).
    """

    def __init__(self, seed: int = 0, n_instances_per_class: int = 8, classes: Sequence[str] | None = None,
                 n_points: int = 2048, grasps_per_instance: int = 32, n_views: int = 2, n_incompatible_tasks: int = 1,
                 render: dict | None = None, cameras: dict | None = None, grasping: dict | None = None):
        super().__init__(seed=seed, n_instances_per_class=n_instances_per_class, classes=classes, n_points=n_points,
                         grasps_per_instance=grasps_per_instance, n_views=n_views, render=render, cameras=cameras,
                         grasping=grasping)
        if not 0 <= int(n_incompatible_tasks) <= len(TASKS):
            raise ConfigError("data.n_incompatible_tasks", f"must be in [0, {len(TASKS)}], got {n_incompatible_tasks}")
        self.n_incompatible_tasks = int(n_incompatible_tasks)

    def tasks_of(self, cls: str, k: int) -> list[str]:
        """Tasks sampled for instance ``k``: every compatible task, plus ``n_incompatible_tasks`` others."""
        compatible = [t for t in TASKS if t in TASK_PARTS[cls]]
        others = [t for t in TASKS if t not in TASK_PARTS[cls]]
        rng = self._rng(cls, k, 3)
        extra = list(rng.choice(others, size=min(self.n_incompatible_tasks, len(others)), replace=False)) if others else []
        return [t for t in TASKS if t in compatible or t in extra]

    def samples(self, views: str = "complete") -> list[dict]:
        """Index of samples: one per (instance, view, task); ``view = -1`` for the complete cloud."""
        if views not in ("complete", "partial"):
            raise ConfigError("data.views", f"must be complete or partial, got {views!r}")
        if views == "partial" and self.n_views < 1:
            raise ConfigError("data.n_views", "views=partial needs n_views >= 1")
        out = []
        view_ids = [-1] if views == "complete" else list(range(self.n_views))
        for cls in self.classes:
            for k in range(self.n_instances_per_class):
                for v in view_ids:
                    for task in self.tasks_of(cls, k):
                        out.append({"class_name": cls, "k": k, "instance_id": f"{k}_{cls}", "view": v, "task": task})
        return out


class SyntheticTOGDataset:
    """Raw TOG records of a :class:`SyntheticTOGGenerator` (see :mod:`datamodules.tog` for the record keys)."""

    tasks = TASKS
    classes = CLASSES

    def __init__(self, generator: SyntheticTOGGenerator, views: str = "complete"):
        self.generator = generator
        self.views = views
        self.items = generator.samples(views)

    def __len__(self) -> int:
        return len(self.items)

    def record(self, i: int) -> dict:
        it = self.items[i]
        inst = self.generator.instance(it["class_name"], it["k"])
        if it["view"] < 0:
            pts, parts, cam = inst.points, inst.part_labels, None
        else:
            cam, idx, pts = inst.views[it["view"]]
            parts = inst.part_labels[idx]
        part = TASK_PARTS[it["class_name"]].get(it["task"])
        return {"points": pts, "part_labels": parts, "grasps": inst.grasps, "labels": inst.labels(it["task"]),
                "task": it["task"], "class_name": it["class_name"], "instance_id": it["instance_id"],
                "view": int(it["view"]), "camera_pose": cam, "task_part": -1 if part is None else PARTS.index(part)}


# -- splits -----------------------------------------------------------------------------------------
def tog_split(keys: Sequence[str], folds: int = 4, fold: int = 0, val_fraction: float = 0.1, seed: int = 0,
              what: str = "instance", val_seed: int | None = None) -> dict[str, list[int]]:
    """Indices of ``train``/``val``/``test`` for samples grouped by ``keys`` (instance id, task or class).

    The groups are cut into ``folds`` folds after a seeded shuffle; fold ``fold`` is the test
    part and ``val_fraction`` of the other groups the validation part, so no group is in two
    parts and the test parts of all folds cover every group once (TaskGrasp's held-out
    instance / task / class cross-validation). ``folds = 1`` holds out 10 % for test.

    ``val_seed`` (``None``: ``seed``) redraws which of the non-test groups are validation ones,
    leaving the test part, a function of ``seed`` alone, as it is; ``val_seed == seed`` gives
    exactly the split of ``val_seed=None``.
    """
    keys = [str(k) for k in keys]
    try:
        parts = make_split(keys, objects=keys, mode="object", folds=int(folds), fold=int(fold),
                           val_fraction=val_fraction, test_fraction=0.1, seed=int(seed))
    except ConfigError as exc:
        msg = str(exc).split(": ", 1)[-1].replace("objects", f"{what} groups").replace("split=object", f"split={what}")
        raise ConfigError(exc.key, msg) from None
    if val_seed is None or int(val_seed) == int(seed):
        return parts
    # the same number of validation groups as the split above, drawn from the non-test groups by val_seed
    rest = sorted({keys[i] for i in parts["train"] + parts["val"]}, key=_natural_key)
    n_val = len({keys[i] for i in parts["val"]})
    order = np.random.default_rng([int(val_seed), int(fold)]).permutation(len(rest))
    val = {rest[k] for k in order[:n_val]}
    train_val = sorted(parts["train"] + parts["val"])
    return {"train": [i for i in train_val if keys[i] not in val], "val": [i for i in train_val if keys[i] in val],
            "test": parts["test"]}
