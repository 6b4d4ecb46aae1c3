"""Reader of the TaskGrasp dataset (Murali et al. 2020, "Same Object, Different Grasps").

On-disk layout (as released)::

    ROOT/scans/<obj>/fused_pc_clean.npy           (N, 6) float: xyz (metres) + rgb
    ROOT/scans/<obj>/grasps/<id>/grasp.npy        (4, 4) grasp pose in the cloud's frame
    ROOT/task1_results.txt                        lines  <obj>-<task>-<label>   (Stage 1: object-task pairs)
    ROOT/task2_results.txt                        lines  <obj>-<grasp id>-<task>:<label>
    ROOT/splits_final/<i|o|t>/<fold>/{train,val,test}_split.txt
    ROOT/knowledge_graph/*.tsv | *.txt            (optional) the semantic graph, plain-text edge lists

``<obj>`` is ``<number>_<class>`` (``124_paint_roller`` -> class ``paint_roller``: the part after
the first underscore). Labels: ``1`` True, ``0`` Weak True, ``-1`` Weak False, ``-2`` False; only
``1`` is positive (as in the release's own loader), every other label is a negative.

Split files. Each line of a ``*_split.txt`` is one annotation in the same
``<obj>-<grasp id>-<task>:<label>`` form as ``task2_results.txt`` (the release writes its split
files that way; they also hold the stage-1 negatives ``<obj>-<id>-<task>:-1`` of object-task
pairs rejected before grasp annotation, which are not in ``task2_results.txt``). The reader keys
on the whole line: the (object, grasp id, task) triple *and* the label are taken from the split
file's line as given; ``task2_results.txt`` is read when no split is asked for (``split=None``).
The split folders are ``i`` = held-out instances, ``o`` = held-out object classes, ``t`` =
held-out tasks.

Stage 1 and Stage 2. TaskGrasp was annotated in two stages: Stage 1 judged object-task pairs
(``task1_results.txt``, one ``<obj>-<task>-<label>`` line per pair, ``<label>`` one of ``True``,
``Weak True``, ``Weak False``, ``False``: the release's own README and its ``get_ot_pairs_taskgrasp``,
which splits each line on ``-``), Stage 2 annotated grasps of the pairs judged ``True`` or ``Weak
True``. TaskGrasp's evaluation reports its headline instance / class / task mAP over those
Stage-2 pairs only, and an "unfiltered" variant over every annotated grasp (the split files also
hold stage-1 negatives of rejected pairs). :func:`read_task1_results` reads the file and every
item carries ``stage2`` (True / False; None when the file was not read), which the TOG models use
to log both (``*_map_stage2`` and ``*_map_all``). A pair absent from ``task1_results.txt`` is not a
Stage-2 pair (as in the release's ``APMetrics``, which keeps only the listed True / Weak True pairs).

Frames. Clouds are centred (the mean of the finite points moved to the origin) and the grasps
moved with them. TaskGrasp grasps use the release's gripper frame — approach ``+x``, closing
``+y``, fingers from ``x = -0.03`` to ``x = +0.03`` around the origin (its visualisation's control
points) — which :data:`TASKGRASP_TO_GRIPPER` maps to the gripper frame of
:mod:`zoo.geometry.poses` (approach ``+z``, closing ``+x``, the origin ``0.75 depth`` behind the
held point), so models see one convention whatever the source.

Knowledge graph. GCNGrasp's knowledge graph over tasks, object classes and the concepts
relating them is read by :func:`read_taskgrasp_graph` from ``ROOT/knowledge_graph/`` when that
folder holds edge lists. GraspZoo reads only plain text, in a format of its own documented here
(the exact file format of the release's graph files is not assumed, and nothing is unpickled: a
binary or pickled file there is left unread): every ``*.tsv`` / ``*.txt`` file, in name order, one
edge a line ``<head>\t<relation>\t<tail>``, nodes ``<kind>:<name>`` or bare names (a task or class
of the vocabulary, else a ``concept``; :func:`~datamodules.tog.graph.read_edge_list`). A graph
exported from the release's files to that format is read as is. Without such files the models get
no graph (one warning).

Bad input is never dropped in silence: a malformed line is a :class:`~zoo.errors.DataError`
naming ``file:line`` (an object name that is not one folder name under ``ROOT/scans``, e.g.
holding ``../``, included); a cloud or grasp file that is not a numeric ``.npy`` array (an
``.npz`` archive, strings) is a :class:`~zoo.errors.DataError` naming it; a missing cloud or grasp
file, non-finite grasps, non-rigid grasps (rotation not orthonormal with determinant +1, or last
row not ``0 0 0 1``, within :data:`RIGID_ATOL`), NaN cloud rows and duplicate lines are skipped
and counted in ``dataset.skipped`` (``"<path>: <what>" -> count``, the count being the annotation
lines left out because of that file — or, for ``non-finite points``, the cloud rows dropped) with
one warning.
"""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from datamodules.tog.graph import EDGE_LIST_SUFFIXES, SemanticGraph, read_edge_list
from zoo.errors import ConfigError, DataError
from zoo.geometry.poses import GRASP_DEPTH_RATIO, GRIPPER_DEPTH

__all__ = ["LABELS", "SPLIT_DIRS", "TASKGRASP_TO_GRIPPER", "parse_annotation", "object_class", "TaskGraspDataset",
           "taskgrasp_vocab", "read_taskgrasp_graph", "TASK1_LABELS", "STAGE2_LABELS", "STAGE2_MODES", "read_task1_results", "stage2_pairs"]

#: TaskGrasp label -> meaning; only 1 counts as positive
LABELS = {1: "True", 0: "Weak True", -1: "Weak False", -2: "False"}
SPLIT_DIRS = {"instance": "i", "class": "o", "task": "t", "i": "i", "o": "o", "t": "t"}
PARTS = ("train", "val", "test")

#: pose of the GraspZoo gripper frame in the TaskGrasp gripper frame: ``T_zoo = T_taskgrasp @ this``
TASKGRASP_TO_GRIPPER = np.array([[0.0, 0.0, 1.0, -GRASP_DEPTH_RATIO * GRIPPER_DEPTH],
                                 [1.0, 0.0, 0.0, 0.0],
                                 [0.0, 1.0, 0.0, 0.0],
                                 [0.0, 0.0, 0.0, 1.0]])

_LINE = re.compile(r"^(?P<obj>[^-\s:]+)-(?P<gid>\d+)-(?P<task>[^-\s:]+):(?P<label>-?\d+)$")

#: Stage-1 labels of ``task1_results.txt``; the pairs of the first two went on to Stage 2
TASK1_LABELS = ("True", "Weak True", "Weak False", "False")
STAGE2_LABELS = ("True", "Weak True")
#: ``stage2``: ``auto`` reads ROOT/task1_results.txt when present (a warning when not: only the
#: unfiltered mAPs are then logged), ``required`` fails without it, ``off`` never reads it
STAGE2_MODES = ("auto", "required", "off")
_TASK1_LINE = re.compile(r"^(?P<obj>[^-\s:]+)-(?P<task>[^-\s:]+)-(?P<label>True|Weak True|Weak False|False)$")


def read_task1_results(path) -> dict[tuple[str, str], str]:
    """``task1_results.txt`` -> ``{(object, task): label}``, label one of :data:`TASK1_LABELS`.

    Lines are ``<object>-<task>-<label>`` (blank lines and ``#`` comments skipped). A missing file,
    a malformed line, an object name that is not ``<number>_<class>`` or a pair given two labels is
    a one-line :class:`DataError` naming ``file:line``.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: Stage-1 file task1_results.txt not found (needed for the Stage-2 filtered mAPs; "
                        "data.stage2=off computes only the unfiltered ones)")
    out: dict[tuple[str, str], str] = {}
    where_of: dict[tuple[str, str], int] = {}
    for n, line in _read_lines(path):
        m = _TASK1_LINE.match(line.strip())
        if m is None:
            raise DataError(f"{path}:{n}: expected '<object>-<task>-<label>' with label one of "
                            f"{', '.join(TASK1_LABELS)}, got {line.strip()!r}")
        _check_object(m["obj"], f"{path}:{n}")
        key = (m["obj"], m["task"])
        if key in out and out[key] != m["label"]:
            raise DataError(f"{path}:{n}: {key[0]}-{key[1]} labelled {m['label']!r} here and {out[key]!r} on line {where_of[key]}")
        out[key], where_of[key] = m["label"], n
    return out


def stage2_pairs(path) -> set[tuple[str, str]]:
    """The ``(object, task)`` pairs of ``task1_results.txt`` judged True or Weak True (TaskGrasp's Stage 2)."""
    return {k for k, v in read_task1_results(path).items() if v in STAGE2_LABELS}


def object_class(obj: str) -> str:
    """``124_paint_roller`` -> ``paint_roller`` (the part after the first underscore)."""
    head, sep, tail = obj.partition("_")
    if not sep or not tail:
        raise ValueError(f"object name {obj!r} is not <number>_<class>")
    return tail


def _check_object(obj: str, where: str) -> None:
    """DataError naming ``where`` unless ``obj`` is ``<number>_<class>`` and one folder name (no path
    separator, not ``.`` / ``..``: the name is a folder of ``ROOT/scans``, nothing outside it is read)."""
    if "/" in obj or "\\" in obj or obj in (".", "..") or "\0" in obj:
        raise DataError(f"{where}: object name {obj!r} is not a folder name under data.root/scans "
                        "(it holds a path separator or is '.' / '..')")
    try:
        object_class(obj)
    except ValueError as exc:
        raise DataError(f"{where}: {exc}") from None


#: tolerance of the rigidity check of a grasp pose (``R^T R = I``, ``det R = +1``, last row ``0 0 0 1``)
RIGID_ATOL = 1e-3


def _load_array(path: Path, what: str) -> np.ndarray:
    """The real-valued array of a ``.npy`` file; a one-line DataError naming ``path`` otherwise."""
    try:
        a = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DataError(f"{path}: unreadable {what} ({exc})") from None
    if isinstance(a, np.lib.npyio.NpzFile):
        names = ", ".join(a.files) or "none"
        a.close()
        raise DataError(f"{path}: an .npz archive (arrays {names}), not the .npy array of a {what}")
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "iuf":
        raise DataError(f"{path}: expected a numeric {what} array, got dtype {getattr(a, 'dtype', type(a).__name__)}")
    return a


def _is_rigid(g: np.ndarray) -> bool:
    """Whether a 4x4 matrix is a rigid pose: orthonormal rotation of determinant +1, last row 0 0 0 1."""
    r = g[:3, :3]
    return bool(np.allclose(r.T @ r, np.eye(3), atol=RIGID_ATOL) and abs(np.linalg.det(r) - 1.0) <= RIGID_ATOL
                and np.allclose(g[3], [0.0, 0.0, 0.0, 1.0], atol=RIGID_ATOL))


def parse_annotation(line: str, where: str = "") -> tuple[str, int, str, int]:
    """``'<obj>-<id>-<task>:<label>'`` -> ``(obj, grasp id, task, label)``; DataError naming ``where`` otherwise."""
    m = _LINE.match(line.strip())
    if m is None:
        raise DataError(f"{where}: expected '<object>-<grasp id>-<task>:<label>', got {line.strip()!r}")
    label = int(m["label"])
    if label not in LABELS:
        raise DataError(f"{where}: label must be one of {sorted(LABELS)} (True, Weak True, Weak False, False), "
                        f"got {label} in {line.strip()!r}")
    _check_object(m["obj"], where)
    return m["obj"], int(m["gid"]), m["task"], label


def _annotation_file(root: Path, split: str | None, fold: int, part: str | None) -> Path:
    if split is None:
        return root / "task2_results.txt"
    if split not in SPLIT_DIRS:
        raise ConfigError("data.split", f"must be one of instance, task, class (or i, t, o), got {split!r}")
    folder = root / "splits_final" / SPLIT_DIRS[split] / str(int(fold))
    if not folder.is_dir():
        have = sorted(p.name for p in (root / "splits_final" / SPLIT_DIRS[split]).glob("*") if p.is_dir())
        raise ConfigError("data.fold", f"no split folder {folder} (folds found: {have or 'none'})")
    if part not in PARTS:
        raise ConfigError("data.part", f"must be one of {list(PARTS)}, got {part!r}")
    return folder / f"{part}_split.txt"


def _read_lines(path: Path) -> list[tuple[int, str]]:
    if not path.is_file():
        raise DataError(f"{path}: annotation file not found")
    return [(n, ln) for n, ln in enumerate(path.read_text().splitlines(), 1) if ln.strip() and not ln.lstrip().startswith("#")]


def taskgrasp_vocab(root, split: str | None = None, fold: int = 0) -> tuple[list[str], list[str]]:
    """Sorted task and class names of every annotation of ``split``/``fold`` (all three parts) and ``task2_results.txt``.

    The vocabulary is the same for the train, val and test parts, so held-out tasks or classes
    still have ids.
    """
    root = Path(root)
    files = [root / "task2_results.txt"] if (root / "task2_results.txt").is_file() else []
    if split is not None:
        files += [_annotation_file(root, split, fold, p) for p in PARTS]
    tasks, classes = set(), set()
    for f in files:
        for n, ln in _read_lines(f):
            obj, _, task, _ = parse_annotation(ln, f"{f}:{n}")
            tasks.add(task)
            classes.add(object_class(obj))
    return sorted(tasks), sorted(classes)


def read_taskgrasp_graph(root, tasks=(), classes=()) -> SemanticGraph | None:
    """The semantic graph of ``ROOT/knowledge_graph/`` (see the module), or None with one warning
    when the folder is absent or holds no edge list. A malformed line is a one-line DataError
    naming ``file:line``; a tab-separated file with no edge at all is a DataError naming it."""
    folder = Path(root) / "knowledge_graph"
    files = sorted(p for p in folder.glob("*") if p.is_file() and p.suffix.lower() in EDGE_LIST_SUFFIXES) \
        if folder.is_dir() else []
    if not files:
        other = sorted(p.name for p in folder.glob("*")) if folder.is_dir() else []
        unread = f" (files there, not read: {', '.join(other[:5])}{' ...' if len(other) > 5 else ''})" if other else ""
        warnings.warn(f"TaskGrasp: no semantic graph: {folder} holds no '<head>\\t<relation>\\t<tail>' edge list "
                      f"(*.tsv / *.txt){unread}; the models' graph convolution gets no edges, so held-out tasks and "
                      "classes have nothing linking them to the seen ones", stacklevel=2)
        return None
    graph = read_edge_list(files, tasks, classes)
    if not len(graph.edges):
        raise DataError(f"{files[0]}: knowledge-graph edge list(s) with no edge")
    return graph


class TaskGraspDataset:
    """TaskGrasp annotations of one split part, grouped into samples.

    One sample is one (object, task) pair with up to ``grasps_per_sample`` of its annotated
    grasps (pairs with more grasps become several samples of consecutive grasp ids, so no
    annotation is dropped). ``record(i)`` gives the raw TOG record of :mod:`datamodules.tog`
    (``part_labels`` all -1: TaskGrasp has no part labels); ``items[i]`` the index entry
    (``instance_id``, ``class_name``, ``task``, ``grasp_ids``, ``raw_labels``).

    Args:
        root: the TaskGrasp folder.
        split: ``instance`` / ``task`` / ``class`` (or ``i`` / ``t`` / ``o``); None reads all of
            ``task2_results.txt``.
        fold: the ``splits_final/<mode>/<fold>`` folder; part: ``train`` / ``val`` / ``test``.
        grasps_per_sample: grasps per sample (32).
        max_cloud_points: clouds are subsampled (seeded) to at most this many points on load
            (16384: far above the 1024 drawn per sample, and 191 objects stay under 40 MB).
        seed: seeds that subsampling.
        stage2: ``auto`` (read ``ROOT/task1_results.txt`` when it exists, else warn), ``required``
            (a :class:`DataError` when it is missing) or ``off``: every item then has ``stage2``
            True / False (its pair judged True or Weak True in Stage 1 or not), or None when the
            file was not read (``self.stage2_pairs`` is then None too).
    """

    def __init__(self, root, split: str | None = None, fold: int = 0, part: str | None = "train",
                 grasps_per_sample: int = 32, max_cloud_points: int = 16384, seed: int = 0, stage2: str = "auto"):
        self.root = Path(root)
        if not self.root.is_dir():
            raise ConfigError("data.root", f"not a directory: {root}")
        if stage2 not in STAGE2_MODES:
            raise ConfigError("data.stage2", f"must be one of {', '.join(STAGE2_MODES)}, got {stage2!r}")
        task1 = self.root / "task1_results.txt"
        self.stage2_pairs: set[tuple[str, str]] | None = None
        if stage2 == "required" or (stage2 == "auto" and task1.is_file()):
            self.stage2_pairs = stage2_pairs(task1)
        elif stage2 == "auto":
            warnings.warn(f"TaskGraspDataset: no {task1}; the Stage-2 filtered mAPs (*_map_stage2) are skipped and only "
                          "the unfiltered ones over every annotated grasp are computed", stacklevel=2)
        self.split, self.fold, self.part = split, int(fold), part
        self.grasps_per_sample = int(grasps_per_sample)
        self.max_cloud_points = int(max_cloud_points)
        self.seed = int(seed)
        self.skipped: dict[str, int] = {}
        self.file = _annotation_file(self.root, split, fold, part)
        self.clouds: dict[str, np.ndarray] = {}
        self.grasps: dict[tuple[str, int], np.ndarray] = {}
        self.items: list[dict] = []
        self._scan()

    def _skip(self, key: str, n: int = 1) -> None:
        self.skipped[key] = self.skipped.get(key, 0) + n

    def _load_cloud(self, obj: str) -> np.ndarray | None:
        path = self.root / "scans" / obj / "fused_pc_clean.npy"
        if not path.is_file():
            return None
        pc = _load_array(path, "point cloud")
        if pc.ndim != 2 or pc.shape[1] < 3:
            raise DataError(f"{path}: expected an (N, 6) xyz+rgb array, got shape {pc.shape}")
        xyz = np.asarray(pc[:, :3], np.float64)
        finite = np.isfinite(xyz).all(1)
        if not finite.any():
            raise DataError(f"{path}: no finite point (all {len(xyz)} rows have NaN/inf coordinates)")
        if not finite.all():
            self._skip(f"{path}: non-finite points", int((~finite).sum()))
        xyz = xyz[finite]
        centre = xyz.mean(0)
        xyz = xyz - centre
        if len(xyz) > self.max_cloud_points:
            rng = np.random.default_rng([self.seed, sum(obj.encode())])
            xyz = xyz[np.sort(rng.choice(len(xyz), self.max_cloud_points, replace=False))]
        self._centres[obj] = centre
        return xyz.astype(np.float32)

    def _load_grasp(self, obj: str, gid: int) -> np.ndarray | None:
        path = self.root / "scans" / obj / "grasps" / str(gid) / "grasp.npy"
        if not path.is_file():
            self._skip(f"{path}: missing grasp file")
            return None
        g = np.asarray(_load_array(path, "grasp pose"), np.float64)
        if g.shape != (4, 4):
            raise DataError(f"{path}: expected a 4x4 pose, got shape {g.shape}")
        if not np.isfinite(g).all():
            self._skip(f"{path}: non-finite grasp")
            return None
        if not _is_rigid(g):
            self._skip(f"{path}: non-rigid grasp")
            return None
        g = g.copy()
        g[:3, 3] -= self._centres[obj]
        return g @ TASKGRASP_TO_GRIPPER

    def _scan(self) -> None:
        self._centres: dict[str, np.ndarray] = {}
        seen: dict[tuple[str, int, str], tuple[int, int]] = {}
        pairs: dict[tuple[str, str], list[tuple[int, int]]] = {}
        missing_cloud: set[str] = set()
        for n, line in _read_lines(self.file):
            where = f"{self.file}:{n}"
            obj, gid, task, label = parse_annotation(line, where)
            key = (obj, gid, task)
            if key in seen:
                if seen[key][0] != label:
                    raise DataError(f"{where}: {obj}-{gid}-{task} labelled {label} here and {seen[key][0]} on line "
                                    f"{seen[key][1]}")
                self._skip(f"{self.file}: duplicate lines")
                continue
            seen[key] = (label, n)
            if obj in missing_cloud:
                self._skip(f"{self.root / 'scans' / obj / 'fused_pc_clean.npy'}: missing point cloud")
                continue
            if obj not in self.clouds:
                pc = self._load_cloud(obj)
                if pc is None:
                    missing_cloud.add(obj)
                    self._skip(f"{self.root / 'scans' / obj / 'fused_pc_clean.npy'}: missing point cloud")
                    continue
                self.clouds[obj] = pc
            if (obj, gid) not in self.grasps:
                g = self._load_grasp(obj, gid)
                if g is None:
                    continue
                self.grasps[(obj, gid)] = g
            pairs.setdefault((obj, task), []).append((gid, label))
        for (obj, task) in sorted(pairs):
            annotated = sorted(pairs[(obj, task)])
            for start in range(0, len(annotated), self.grasps_per_sample):
                chunk = annotated[start:start + self.grasps_per_sample]
                self.items.append({"instance_id": obj, "class_name": object_class(obj), "task": task,
                                   "grasp_ids": [g for g, _ in chunk], "raw_labels": [lb for _, lb in chunk],
                                   "stage2": None if self.stage2_pairs is None else (obj, task) in self.stage2_pairs})
        if self.skipped:
            listed = ", ".join(f"{k} ({v})" for k, v in sorted(self.skipped.items())[:5])
            more = f" and {len(self.skipped) - 5} more" if len(self.skipped) > 5 else ""
            warnings.warn(f"TaskGraspDataset({self.file}): skipped {listed}{more} (see dataset.skipped)", stacklevel=3)

    def __len__(self) -> int:
        return len(self.items)

    @property
    def tasks(self) -> list[str]:
        return sorted({it["task"] for it in self.items})

    @property
    def classes(self) -> list[str]:
        return sorted({it["class_name"] for it in self.items})

    def record(self, i: int) -> dict:
        it = self.items[i]
        obj = it["instance_id"]
        pts = self.clouds[obj]
        return {"points": pts, "part_labels": np.full(len(pts), -1, np.int64),
                "grasps": np.stack([self.grasps[(obj, g)] for g in it["grasp_ids"]]).astype(np.float32),
                "labels": (np.asarray(it["raw_labels"]) == 1).astype(np.float32),
                "task": it["task"], "class_name": it["class_name"], "instance_id": obj, "view": -1, "camera_pose": None,
                "stage2": it["stage2"]}

    def __getitem__(self, i: int) -> dict:
        return self.record(i)
