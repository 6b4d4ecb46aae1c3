"""Writers of small datasets in the on-disk layouts of Jacquard and TaskGrasp, for the tests and benchmarks.

The readers (:mod:`datamodules.planar.jacquard`, :mod:`datamodules.tog.taskgrasp`) are checked
against copies written here from the synthetic generators. Importable as ``fixtures`` from the tests
(``tests/`` is on ``sys.path`` under pytest) and from ``benchmarks/`` once ``tests/`` is on the path.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from datamodules.planar.jacquard import write_jacquard_grasps
from datamodules.tog.synthetic import SyntheticTOGGenerator, tog_split
from datamodules.tog.taskgrasp import TASKGRASP_TO_GRIPPER, object_class, parse_annotation
from zoo.geometry.poses import invert_pose

__all__ = ["write_jacquard_sample", "write_taskgrasp_fixture"]


def write_jacquard_sample(root, object_id: str, index: int, depth: np.ndarray, rgb: np.ndarray,
                          grasps: np.ndarray, mask: np.ndarray | None = None) -> str:
    """Write one image in Jacquard's layout under ``root/<object_id>/``; returns its id ``<index>_<object_id>``.

    ``depth`` (H, W) float32 metres, ``rgb`` (H, W, 3) uint8, ``grasps`` (G, 5) GraspZoo rows in
    the image's pixels; ``mask`` (H, W) bool/uint8 (default: pixels nearer than the median depth).
    The stereo depth file is a copy of the perfect one.
    """
    folder = Path(root) / str(object_id)
    folder.mkdir(parents=True, exist_ok=True)
    sid = f"{int(index)}_{object_id}"
    depth = np.asarray(depth, np.float32)
    if mask is None:
        mask = depth < np.median(depth[depth > 0]) - 1e-3
    for name, img in ((f"{sid}_perfect_depth.tiff", depth), (f"{sid}_stereo_depth.tiff", depth),
                      (f"{sid}_RGB.png", np.ascontiguousarray(np.asarray(rgb, np.uint8)[..., ::-1])),
                      (f"{sid}_mask.png", (np.asarray(mask) > 0).astype(np.uint8) * 255)):
        if not cv2.imwrite(str(folder / name), img):
            raise OSError(f"could not write {folder / name}")
    write_jacquard_grasps(folder / f"{sid}_grasps.txt", grasps)
    return sid


def write_taskgrasp_fixture(root, classes: Sequence[str] = ("mug", "knife", "spatula", "bottle"), per_class: int = 2,
                            grasps_per_object: int = 8, n_points: int = 512, folds: int = 2, seed: int = 0,
                            offset=(0.3, -0.2, 0.7), weak_fraction: float = 0.3, task1: bool = False) -> dict:
    """Write a small dataset in the TaskGrasp layout under ``root`` (objects from the synthetic generator).

    Objects are synthetic instances (``<k>_<class>``), their clouds shifted by ``offset`` (so a
    reader must centre them) with an rgb column block; grasps are stored in the TaskGrasp gripper
    frame (the inverse of :data:`TASKGRASP_TO_GRIPPER`) and shifted with the cloud. Annotations:
    for every object and every task in its task list, one line per grasp; positives are ``1``,
    negatives ``-2`` or (a ``weak_fraction`` of them) ``-1`` / ``0`` (weak labels, which the reader
    must treat as negatives). Split files for ``i``, ``o`` and ``t`` with ``folds`` folds are
    written with :func:`~datamodules.tog.synthetic.tog_split`, each line an annotation line.

    With ``task1`` a Stage-1 file ``task1_results.txt`` is written too (``<obj>-<task>-<label>``):
    each annotated object-task pair labelled ``True``, ``Weak True``, ``False`` or ``Weak False`` in
    turn, as TaskGrasp's release writes it.

    Returns a summary: ``objects`` (id -> class), ``lines`` (all annotation lines),
    ``grasps`` ((obj, id) -> pose in the GraspZoo frame, centred), ``centres``.
    """
    root = Path(root)
    rng = np.random.default_rng(seed)
    gen = SyntheticTOGGenerator(seed=seed, n_instances_per_class=per_class, classes=list(classes), n_points=n_points,
                                grasps_per_instance=grasps_per_object, n_views=0)
    inv = invert_pose(TASKGRASP_TO_GRIPPER)
    lines: list[str] = []
    objects, grasps, centres = {}, {}, {}
    for cls in classes:
        for k in range(per_class):
            inst = gen.instance(cls, k)
            obj = inst.instance_id
            objects[obj] = cls
            scan = root / "scans" / obj
            scan.mkdir(parents=True, exist_ok=True)
            shift = np.asarray(offset, np.float64) + rng.normal(0, 0.01, 3)
            rgb = rng.integers(0, 256, (len(inst.points), 3)).astype(np.float64)
            np.save(scan / "fused_pc_clean.npy", np.concatenate([inst.points + shift, rgb], 1))
            centres[obj] = np.asarray(inst.points, np.float64).mean(0) + shift
            for gid, pose in enumerate(inst.grasps.astype(np.float64)):
                stored = pose @ inv
                stored[:3, 3] += shift
                (scan / "grasps" / str(gid)).mkdir(parents=True, exist_ok=True)
                np.save(scan / "grasps" / str(gid) / "grasp.npy", stored)
                g = pose.copy()
                g[:3, 3] += shift - centres[obj]
                grasps[(obj, gid)] = g
            for task in gen.tasks_of(cls, k):
                for gid, y in enumerate(inst.labels(task)):
                    if y == 1:
                        label = 1
                    else:
                        label = int(rng.choice([-1, 0])) if rng.random() < weak_fraction else -2
                    lines.append(f"{obj}-{gid}-{task}:{label}")
    root.mkdir(parents=True, exist_ok=True)
    (root / "task2_results.txt").write_text("\n".join(lines) + "\n")
    parsed = [parse_annotation(ln) for ln in lines]
    if task1:
        pairs = sorted({(p[0], p[2]) for p in parsed})
        stage1 = ("True", "Weak True", "False", "Weak False")
        (root / "task1_results.txt").write_text("".join(f"{o}-{t}-{stage1[i % 4]}\n" for i, (o, t) in enumerate(pairs)))
    keys = {"i": [p[0] for p in parsed], "o": [object_class(p[0]) for p in parsed], "t": [p[2] for p in parsed]}
    for mode, key in keys.items():
        for f in range(folds):
            parts = tog_split(key, folds=folds, fold=f, val_fraction=0.2, seed=seed)
            folder = root / "splits_final" / mode / str(f)
            folder.mkdir(parents=True, exist_ok=True)
            for part, idx in parts.items():
                (folder / f"{part}_split.txt").write_text("".join(lines[i] + "\n" for i in idx))
    return {"objects": objects, "lines": lines, "grasps": grasps, "centres": centres}


def write_tiny_tog_checkpoint(path, num_points: int = 512, seed: int = 0) -> Path:
    """An untrained TOG-v2 checkpoint (tasks pour / handover, class mug) that ``zoo tog predict`` loads."""
    import lightning as L
    import torch

    from zoo.tog.v2 import TOGv2

    torch.manual_seed(seed)
    model = TOGv2(num_points=num_points)
    torch.save({"state_dict": model.state_dict(), "hyper_parameters": dict(model.hparams), "zoo_model": "tog_v2",
                "pytorch-lightning_version": L.__version__,
                "tog_vocab": {"tasks": ["pour", "handover"], "classes": ["mug"], "num_points": num_points}}, path)
    return Path(path)


def write_taskgrasp_graph(root, rows: Sequence[tuple[str, str, str]], name: str = "graph.tsv") -> Path:
    """Write ``ROOT/knowledge_graph/<name>``: one ``<head>\\t<relation>\\t<tail>`` line per row (the plain-text
    edge-list format :func:`datamodules.tog.taskgrasp.read_taskgrasp_graph` reads), after a comment line."""
    folder = Path(root) / "knowledge_graph"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text("# head\trelation\ttail\n" + "".join(f"{h}\t{r}\t{t}\n" for h, r, t in rows))
    return path
