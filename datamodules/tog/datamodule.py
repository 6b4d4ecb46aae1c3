"""The task-oriented grasping (TOG) DataModule: raw records -> contract samples -> batches.

The record and batch contracts are documented in :mod:`datamodules.tog`.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import Dataset

from datamodules.loaders import SplitLoaders, sample_rng_seed
from datamodules.tog.graph import SemanticGraph
from datamodules.tog.synthetic import CLASSES, TASKS, SyntheticTOGDataset, SyntheticTOGGenerator, synthetic_graph, tog_split
from datamodules.tog.taskgrasp import STAGE2_MODES, TaskGraspDataset, read_taskgrasp_graph, taskgrasp_vocab
from zoo.errors import ConfigError, check
from zoo.geometry.poses import GRIPPER_DEPTH, GRIPPER_WIDTH, control_points, rotation_z

__all__ = ["AUGMENT_DEFAULTS", "SOURCES", "SPLITS", "VIEWS", "GRAPHS", "TOGSamples", "collate_tog", "TOGDataModule"]

SOURCES = ("synthetic", "taskgrasp")
SPLITS = ("instance", "task", "class")
VIEWS = ("complete", "partial")
#: data.graph: the source's semantic graph, the control with its edges redrawn at random, or none
GRAPHS = ("data", "shuffled", "none")
#: train-only augmentation: uniform rotation about +z within +-rotate_z degrees (points and grasps
#: together: the up axis is meaningful, the heading is not) and Gaussian point jitter (metres,
#: clipped at jitter_clip), as the PointNet++ family augments object clouds
AUGMENT_DEFAULTS: dict[str, float] = {"rotate_z": 180.0, "jitter": 0.002, "jitter_clip": 0.005}


class TOGSamples(Dataset):
    """Contract samples of records ``indices`` of a raw source.

    Evaluation samples (``train=False``) are a pure function of ``(seed, index)``; training
    samples draw their point subset and augmentation from the epoch seed that the training
    loader's :class:`~datamodules.loaders.SeededSampler` passes with each index (drawn from the
    main process's torch RNG), so they differ between epochs, repeat per seed, and do not depend on
    the number of DataLoader workers.
    """

    def __init__(self, source, indices, tasks: list[str], classes: list[str], num_points: int = 1024,
                 grasps_per_sample: int = 32, train: bool = False, augment: dict | None = None, seed: int = 0,
                 width: float = GRIPPER_WIDTH, depth: float = GRIPPER_DEPTH):
        self.source = source
        self.indices = list(indices)
        self.tasks, self.classes = list(tasks), list(classes)
        self.num_points, self.grasps_per_sample = int(num_points), int(grasps_per_sample)
        self.train = bool(train)
        self.augment = {**AUGMENT_DEFAULTS, **(augment or {})}
        self.seed = int(seed)
        self.width, self.depth = float(width), float(depth)

    def __len__(self) -> int:
        return len(self.indices)

    def item(self, i: int) -> dict:
        return self.source.items[self.indices[i]]

    def __getitem__(self, key) -> dict:
        # ``key``: an index, or ``(index, epoch_seed)`` from the training loader's SeededSampler
        i, aug_seed = sample_rng_seed(key)
        index = self.indices[i]
        rec = self.source.record(index)
        if self.train:
            rng = np.random.default_rng(aug_seed)
        else:
            rng = np.random.default_rng([self.seed, index])
        pts = np.asarray(rec["points"], np.float32)
        parts = np.asarray(rec["part_labels"], np.int64)
        n = len(pts)
        if n == 0:
            raise ValueError(f"sample {rec['instance_id']} view {rec['view']}: empty cloud")
        pick = rng.choice(n, size=self.num_points, replace=n < self.num_points)
        pts, parts = pts[pick], parts[pick]
        g = np.asarray(rec["grasps"], np.float64).reshape(-1, 4, 4)[: self.grasps_per_sample]
        lab = np.asarray(rec["labels"], np.float32).reshape(-1)[: self.grasps_per_sample]
        grasps = np.tile(np.eye(4), (self.grasps_per_sample, 1, 1))
        labels = np.full(self.grasps_per_sample, -1.0, np.float32)
        grasps[: len(g)], labels[: len(lab)] = g, lab
        if self.train:
            a = self.augment
            if a["rotate_z"]:
                rz = rotation_z(math.radians(float(rng.uniform(-a["rotate_z"], a["rotate_z"]))))
                pts = pts @ rz[:3, :3].T.astype(np.float32)
                grasps[: len(g)] = rz @ grasps[: len(g)]
            if a["jitter"]:
                noise = np.clip(rng.normal(0.0, a["jitter"], pts.shape), -a["jitter_clip"], a["jitter_clip"])
                pts = pts + noise.astype(np.float32)
        cam = rec.get("camera_pose")
        meta = {"instance_id": str(rec["instance_id"]), "class_name": rec["class_name"], "task_name": rec["task"],
                "view": int(rec["view"]), "camera_pose": None if cam is None else np.asarray(cam, float).tolist()}
        if rec.get("stage2") is not None:        # TaskGrasp with its Stage-1 file: the pair's Stage-2 flag
            meta["stage2"] = bool(rec["stage2"])
        grasps_t = torch.from_numpy(grasps.astype(np.float32))
        # per point: 1 on the part the task's grasps must hold, 0 elsewhere (all 0 for an incompatible
        # pair); -1 everywhere when the source does not know parts (TaskGrasp)
        tp = rec.get("task_part")
        task_part = np.full(len(parts), -1, np.int8) if tp is None else (parts == int(tp)).astype(np.int8)
        return {
            "points": torch.from_numpy(np.ascontiguousarray(pts, np.float32)),
            "part_labels": torch.from_numpy(parts),
            "task_part": torch.from_numpy(task_part),
            "task": torch.tensor(self.tasks.index(rec["task"]), dtype=torch.int64),
            "object_class": torch.tensor(self.classes.index(rec["class_name"]), dtype=torch.int64),
            "grasps": grasps_t,
            "control_points": control_points(grasps_t, self.width, self.depth),
            "labels": torch.from_numpy(labels),
            "meta": meta,
        }


def collate_tog(items: list[dict]) -> dict:
    """Stack TOG samples into the contract's batch (``meta`` stays a list of dicts)."""
    out: dict[str, Any] = {k: torch.stack([it[k] for it in items]) for k in
                           ("points", "part_labels", "task_part", "task", "object_class", "grasps", "control_points", "labels")
                           if all(k in it for it in items)}
    out["meta"] = [it["meta"] for it in items]
    return out


class TOGDataModule(SplitLoaders, L.LightningDataModule):
    """Task-oriented grasping data: synthetic part-labelled objects or a TaskGrasp copy.

    Args:
        source: ``synthetic`` (:mod:`datamodules.tog.synthetic`) or ``taskgrasp``
            (:mod:`datamodules.tog.taskgrasp`, needs ``root``).
        root: the TaskGrasp folder (``scans/``, ``task2_results.txt``, ``splits_final/``).
        split: held-out ``instance``, ``task`` or ``class`` (TaskGrasp's i / t / o protocols).
        fold, folds: cross-validation fold tested on, of ``folds`` (4, as TaskGrasp). For
            TaskGrasp the folds are the release's ``splits_final/<i|t|o>/<fold>/`` folders.
        views: ``complete`` clouds or ``partial`` rendered views (synthetic only; TaskGrasp's
            fused clouds are complete).
        num_points: points per sample (1024); grasps_per_sample: ``G`` (32).
        batch_size, num_workers (0: generation runs once in the main process and is cached),
        seed: seeds the generator, the synthetic split and evaluation-sample resampling.
        test_seed: seed of the benchmark a study tests on (``null``: ``seed``). Set, it seeds the
            synthetic generator (the objects, their grasps and views), the group order that makes
            the test fold and the test samples' point draws, so that trials of every ``seed`` are
            tested on the same samples; ``seed`` still draws which of the other groups validate,
            the validation samples' point draws and, through the training loader, the training
            order and augmentation (and the network's initialisation). ``test_seed == seed`` is
            exactly ``test_seed=null``. For TaskGrasp (whose folds are fixed files) it seeds the
            test part's grasp and point subsampling.
        n_instances_per_class: synthetic instances per class (8: an epoch of a few hundred
            samples, sized for a small PointNet++ on a CPU).
        n_views: partial views per synthetic instance (2); n_surface_points: points of a complete
            synthetic cloud (2048); n_incompatible_tasks: all-negative tasks per instance (1).
        val_fraction: share of the non-test groups used for validation (synthetic; 0.1).
        augment: ``rotate_z`` (degrees, uniform +-), ``jitter`` / ``jitter_clip`` (metres);
            training samples only.
        generator: further keyword arguments of
            :class:`~datamodules.tog.synthetic.SyntheticTOGGenerator` (``render``, ``cameras``,
            ``grasping``, ``classes``).
        max_cloud_points: TaskGrasp clouds are subsampled to this many points on load (16384).
        stage2: TaskGrasp's Stage-1 file ``task1_results.txt`` for the Stage-2 filtered mAPs
            (:class:`~datamodules.tog.taskgrasp.TaskGraspDataset`): ``auto`` (read when present),
            ``required`` or ``off``; read for the val and test parts (training uses every annotation).
        graph: the semantic graph the models' graph convolution runs over (``self.graph``, a
            :class:`~datamodules.tog.graph.SemanticGraph`, or None): ``data`` (default: the
            source's own, :func:`~datamodules.tog.synthetic.synthetic_graph` or TaskGrasp's
            ``knowledge_graph`` folder, :func:`~datamodules.tog.taskgrasp.read_taskgrasp_graph`),
            ``shuffled`` (the control: the same nodes and number of edges per relation, the edges
            redrawn at random by :meth:`~datamodules.tog.graph.SemanticGraph.shuffled`) or ``none``.
            Every task and class of the vocabulary keeps its edges whatever the split: a held-out
            task's grasp labels are withheld, not its place in the graph (TaskGrasp's protocol).
        graph_seed: seed of the shuffled control (``null``: ``seed``, so seeds of a study average
            over shuffles).
    """

    collate = staticmethod(collate_tog)

    def __init__(self, source: str = "synthetic", root: str | None = None, split: str = "instance", fold: int = 0,
                 folds: int = 4, views: str = "complete", num_points: int = 1024, grasps_per_sample: int = 32,
                 batch_size: int = 8, num_workers: int = 0, seed: int = 0, n_instances_per_class: int = 8,
                 n_views: int = 2, n_surface_points: int = 2048, n_incompatible_tasks: int = 1,
                 val_fraction: float = 0.1, augment: dict | None = None, generator: dict | None = None,
                 max_cloud_points: int = 16384, pin_memory: bool = False, stage2: str = "auto",
                 test_seed: int | None = None, graph: str = "data", graph_seed: int | None = None):
        super().__init__()
        check(source in SOURCES, "data.source", f"unknown source {source!r}; expected one of: {', '.join(SOURCES)}")
        check(split in SPLITS, "data.split", f"must be one of {list(SPLITS)}, got {split!r}")
        check(views in VIEWS, "data.views", f"must be one of {list(VIEWS)}, got {views!r}")
        check(int(folds) >= 1, "data.folds", f"must be >= 1, got {folds}")
        check(0 <= int(fold) < int(folds), "data.fold", f"must be in [0, folds={folds}), got {fold}")
        check(int(num_points) >= 1, "data.num_points", f"must be >= 1, got {num_points}")
        check(int(grasps_per_sample) >= 1, "data.grasps_per_sample", f"must be >= 1, got {grasps_per_sample}")
        check(int(batch_size) >= 1, "data.batch_size", f"must be >= 1, got {batch_size}")
        check(int(num_workers) >= 0, "data.num_workers", f"must be >= 0, got {num_workers}")
        check(0 < float(val_fraction) < 1, "data.val_fraction", f"must be in (0, 1), got {val_fraction}")
        aug = {**AUGMENT_DEFAULTS, **(augment or {})}
        unknown = set(aug) - set(AUGMENT_DEFAULTS)
        check(not unknown, "data.augment", f"unknown keys {sorted(unknown)}; expected {sorted(AUGMENT_DEFAULTS)}")
        for k, v in aug.items():
            check(float(v) >= 0, f"data.augment.{k}", f"must be >= 0, got {v}")
        check(stage2 in STAGE2_MODES, "data.stage2", f"must be one of {', '.join(STAGE2_MODES)}, got {stage2!r}")
        check(graph in GRAPHS, "data.graph", f"must be one of {', '.join(GRAPHS)}, got {graph!r}")
        check(graph_seed is None or (isinstance(graph_seed, (int, np.integer)) and not isinstance(graph_seed, bool)),
              "data.graph_seed", f"must be an integer or null, got {graph_seed!r}")
        check(test_seed is None or (isinstance(test_seed, (int, np.integer)) and not isinstance(test_seed, bool)),
              "data.test_seed", f"must be an integer or null, got {test_seed!r}")
        if source == "taskgrasp":
            check(root is not None and str(root) != "", "data.root",
                  "is required for source=taskgrasp: the TaskGrasp folder (data.root=/path)")
            check(Path(root).is_dir(), "data.root", f"not a directory: {root}")
            check(views == "complete", "data.views", "TaskGrasp gives fused complete clouds: use views=complete")
        self.source, self.root, self.split = source, root, split
        self.fold, self.folds, self.views = int(fold), int(folds), views
        self.num_points, self.grasps_per_sample = int(num_points), int(grasps_per_sample)
        self.batch_size, self.num_workers, self.seed = int(batch_size), int(num_workers), int(seed)
        self.test_seed = self.seed if test_seed is None else int(test_seed)
        self.n_instances_per_class, self.n_views = int(n_instances_per_class), int(n_views)
        self.n_surface_points, self.n_incompatible_tasks = int(n_surface_points), int(n_incompatible_tasks)
        self.val_fraction = float(val_fraction)
        self.augment = aug
        self.generator_kwargs = dict(generator or {})
        self.max_cloud_points = int(max_cloud_points)
        self.stage2 = stage2
        self.pin_memory = pin_memory
        self.graph_mode = graph
        self.graph_seed = self.seed if graph_seed is None else int(graph_seed)
        self.graph: SemanticGraph | None = None
        self.tasks: list[str] = []
        self.classes: list[str] = []
        self.datasets: dict[str, TOGSamples] = {}
        self.skipped: dict[str, int] = {}

    # -- sources ------------------------------------------------------------------------------------
    def _synthetic(self) -> dict[str, tuple[Any, list[int]]]:
        kwargs = {"n_instances_per_class": self.n_instances_per_class, "n_points": self.n_surface_points,
                  "grasps_per_instance": self.grasps_per_sample,
                  "n_views": self.n_views if self.views == "partial" else 0,   # complete clouds need no rendering
                  "n_incompatible_tasks": self.n_incompatible_tasks, **self.generator_kwargs, "seed": self.test_seed}
        try:
            gen = SyntheticTOGGenerator(**kwargs)
        except TypeError as exc:
            raise ConfigError("data.generator", str(exc)) from None
        raw = SyntheticTOGDataset(gen, self.views)
        for cls in gen.classes:              # generate (and cache) every instance once, in this process
            for k in range(gen.n_instances_per_class):
                gen.instance(cls, k)
        key = {"instance": "instance_id", "task": "task", "class": "class_name"}[self.split]
        parts = tog_split([it[key] for it in raw.items], folds=self.folds, fold=self.fold,
                          val_fraction=self.val_fraction, seed=self.test_seed, what=self.split, val_seed=self.seed)
        self.tasks, self.classes = list(TASKS), list(CLASSES)
        if self.graph_mode != "none":
            self.graph = synthetic_graph(gen.classes)
        return {k: (raw, v) for k, v in parts.items()}

    def _taskgrasp(self) -> dict[str, tuple[Any, list[int]]]:
        out = {}
        for part in ("train", "val", "test"):
            ds = TaskGraspDataset(self.root, split=self.split, fold=self.fold, part=part,
                                  grasps_per_sample=self.grasps_per_sample, max_cloud_points=self.max_cloud_points,
                                  seed=self.test_seed if part == "test" else self.seed,
                                  stage2="off" if part == "train" else self.stage2)
            for k, v in ds.skipped.items():
                self.skipped[k] = self.skipped.get(k, 0) + v
            out[part] = (ds, list(range(len(ds))))
        self.tasks, self.classes = taskgrasp_vocab(self.root, split=self.split, fold=self.fold)
        if self.graph_mode != "none":
            self.graph = read_taskgrasp_graph(self.root, self.tasks, self.classes)
        return out

    def setup(self, stage: str | None = None) -> None:
        if self.datasets:
            return
        parts = self._synthetic() if self.source == "synthetic" else self._taskgrasp()
        if self.graph is not None and self.graph_mode == "shuffled":
            self.graph = self.graph.shuffled(self.graph_seed)
        for k, (raw, idx) in parts.items():
            if not idx:
                raise ConfigError("data.split", f"split={self.split} fold={self.fold}: the {k} part is empty")
            self.datasets[k] = TOGSamples(raw, idx, self.tasks, self.classes, num_points=self.num_points,
                                          grasps_per_sample=self.grasps_per_sample, train=k == "train",
                                          augment=self.augment, seed=self.test_seed if k == "test" else self.seed)

    def summary(self) -> dict[str, dict[str, int]]:
        """Per part: samples, labelled grasps and positives (reads every record once)."""
        self.setup()
        out = {}
        for k, ds in self.datasets.items():
            pos = lab = 0
            for i in ds.indices:
                y = np.asarray(ds.source.record(i)["labels"])[: self.grasps_per_sample]
                pos += int((y == 1).sum())
                lab += int(len(y))
            out[k] = {"samples": len(ds), "grasps": lab, "positives": pos}
        return out
