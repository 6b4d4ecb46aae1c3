"""Occluded table-top scenes for view planning: a synthetic TOG object among box occluders.

One scene = one object instance of :class:`datamodules.geometry.tog_objects.SyntheticTOGObjects`
(part-labelled points, antipodal grasps with their held parts), one task the class affords,
a random heading, box occluders and an initial camera. Everything is a pure function of
``(seed, class, instance, task)``.

* **Frame.** The object's frame of the TOG contract (centroid of the complete object at the
  origin, ``+z`` up), turned about ``+z`` by a random yaw (points, normals and grasps
  together). The floor is the object's lowest point; boxes stand on it.
* **Initial camera.** On the upper hemisphere around the origin at ``camera_distance``, a
  random azimuth and an elevation in ``camera_elevation_deg``, looking at the origin.
* **Blocking occluder** (with probability ``hide_prob``): a box standing on the line of sight
  from the initial camera to the centroid of the task's part, placed where that line leaves the
  object's horizontal footprint (clear of the object by ``clearance``), facing the camera, as wide as the part seen from the camera (plus a margin) and
  tall enough to cover the line of sight there plus ``cover_margin`` — the task part is then
  hidden from the first view while other parts (lower or to the side) usually stay visible.
* **Distractors**: ``n_distractors`` further boxes at random azimuths around the object.
* **Segmentation is given** (as in GCNGrasp-VP's setting): the scene cloud is
  ``object points`` followed by ``occluder points``; a view (:meth:`OccludedScene.view`) renders
  the union with :func:`~datamodules.geometry.views.render_partial` (so occluders hide the object
  and the object hides occluders) and splits the visible indices back into the two sets.

Scene families (``family``; ``all`` = every family, each scene key then names its family). In
``default`` a box hides the task part and the uncertainty baseline's most-unobserved region is
where the task part hides, so the two planners are expected to agree; the other families separate
"where most is unobserved" from "where the task part is":

* ``grazing``: no box on the task part. The initial camera is the one of ``ring`` azimuths (at a
  drawn elevation) from which the task part is still seen (at least ``grazing_min_visibility`` of
  its points) but at the most grazing incidence (the largest mean angle between the seen task
  points' normals and their direction to the camera); a large *decoy* box (``decoy_width``, its
  top ``decoy_margin`` above the object) stands on the line of sight to the rest of the object and
  hides it, so a large task-irrelevant region is unobserved. The decoy is narrowed and moved aside
  until no camera ray to a task point passes through it.
* ``two_regions``: the camera looks across the object (its azimuth 45-75° from the direction of
  the task part, so the two regions lie side by side in the image), a blocking box hides the task part as in ``default``, and a wider
  and taller decoy (its top above the blocking box's) hides the rest of the object (or, where the task part is the whole object,
  empty space beside it): two occluded regions, of which only the smaller holds the task part
  (no camera ray to a task point passes through the decoy).
* ``self_occlusion``: no box near the line of sight; the initial camera is the one of ``ring``
  azimuths that sees least of the task part, so the object's own body hides it (distractors stand
  on the far half, behind the object, as in ``grazing`` and ``two_regions``: no box but the
  family's own hides anything).

Splits (``split``): ``eval`` scenes use instances ``first_instance ...``, ``tune`` scenes (for
choosing planner parameters) instances ``tune_first_instance ...``; the two ranges may not overlap,
so nothing chosen on tuning scenes is measured on them.

Occluder surfaces are sampled area-weighted at ``occluder_density`` points per m² (the
renderer's splatting closes the gaps: at 0.5 m one 128-pixel image pixel is about 3 mm).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from datamodules.geometry.antipodal import grasp_regions
from datamodules.geometry.parts import PARTS, TASK_PARTS, TASKS
from datamodules.geometry.tog_objects import SyntheticTOGObjects
from datamodules.geometry.views import render_partial
from zoo.errors import ConfigError
from zoo.geometry.poses import look_at, rotation_z

__all__ = ["SCENE_DEFAULTS", "FAMILIES", "SPLITS", "OccludedScene", "SceneView", "SceneGenerator", "box_surface",
           "grasp_collides", "segments_through_box", "incidence_deg"]

#: scene families (see the module docstring); ``family: all`` draws every one of them
FAMILIES = ("default", "grazing", "two_regions", "self_occlusion")
#: scene splits: ``eval`` (measured) and ``tune`` (planner parameters are chosen there)
SPLITS = ("eval", "tune")

#: defaults of :class:`SceneGenerator` (``configs/plan.yaml``'s ``scenes`` block)
SCENE_DEFAULTS: dict[str, Any] = {
    "seed": 0, "classes": None, "tasks": None, "instances": 2, "first_instance": 100, "hide_prob": 0.8,
    "n_distractors": 2, "camera_distance": 0.55, "camera_elevation_deg": (25.0, 45.0), "clearance": 0.02,
    "cover_margin": (0.01, 0.03), "box_width": (0.04, 0.16), "box_depth": (0.03, 0.06), "distractor_height": (0.06, 0.16),
    "occluder_density": 25000.0, "n_points": 2048, "grasps_per_instance": 32, "render": None,
    "family": "default", "split": "eval", "tune_first_instance": 200, "pairs": None, "ring": 24,
    "grazing_min_visibility": 0.05, "decoy_width": (0.16, 0.22), "decoy_margin": (0.03, 0.06),
}


def box_surface(centre, size, yaw: float, density: float, rng: np.random.Generator) -> np.ndarray:
    """Area-weighted surface points ``(K, 3)`` of a box (``size`` = extents along its own x, y, z),
    turned by ``yaw`` about ``+z`` and centred at ``centre``; ``K = ceil(area * density)``."""
    sx, sy, sz = (float(s) for s in size)
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    n = max(6, int(math.ceil(areas.sum() * density)))
    face = rng.choice(6, size=n, p=areas / areas.sum())
    p = (rng.random((n, 3)) - 0.5) * np.array([sx, sy, sz])
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p[np.arange(n), axis] = sign * np.array([sx, sy, sz])[axis] / 2
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return p @ rot.T + np.asarray(centre, np.float64)


def grasp_collides(grasps: np.ndarray, widths: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(G,)`` bool: whether any of ``points`` lies in a grasp's palm or finger boxes (the
    generator's own collision rule, :func:`~datamodules.geometry.antipodal.grasp_regions`)."""
    if len(points) == 0 or len(grasps) == 0:
        return np.zeros(len(grasps), bool)
    reg = grasp_regions(np.asarray(points, np.float32), np.asarray(grasps, np.float64), np.asarray(widths, np.float64))
    return (reg["palm"] | reg["fingers"]).any(1)


def segments_through_box(eye, targets: np.ndarray, box: dict, stop: float = 1e-3) -> np.ndarray:
    """``(T,)`` bool: whether the segment from ``eye`` to each of ``targets (T, 3)`` passes through
    ``box`` (``centre``, ``size``, ``yaw`` as in :attr:`OccludedScene.boxes`) before reaching
    its target (the last ``stop`` metres left out). Slab test in the box's frame."""
    c, s_ = math.cos(box["yaw"]), math.sin(box["yaw"])
    rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    half = np.asarray(box["size"], np.float64) / 2
    o = (np.asarray(eye, np.float64) - np.asarray(box["centre"], np.float64)) @ rot
    t = (np.asarray(targets, np.float64).reshape(-1, 3) - np.asarray(box["centre"], np.float64)) @ rot
    d = t - o
    length = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (-half - o) / d
        b = (half - o) / d
    lo = np.where(np.abs(d) < 1e-12, np.where(np.abs(o) <= half, -np.inf, np.inf), np.minimum(a, b))
    hi = np.where(np.abs(d) < 1e-12, np.where(np.abs(o) <= half, np.inf, -np.inf), np.maximum(a, b))
    enter, leave = lo.max(1), hi.min(1)
    end = 1.0 - stop / np.maximum(length, 1e-12)
    return (enter <= leave) & (leave >= 0.0) & (enter <= end)


def incidence_deg(points: np.ndarray, normals: np.ndarray, eye) -> np.ndarray:
    """``(N,)`` angle (degrees) between each point's normal and its direction to ``eye``: 0 = seen
    face-on, 90 = grazing."""
    v = np.asarray(eye, np.float64) - np.asarray(points, np.float64)
    v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    n = np.asarray(normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.degrees(np.arccos(np.clip((v * n).sum(1), -1.0, 1.0)))


class SceneView(NamedTuple):
    """A rendered scene view: visible object indices (into the object's points) and their noisy
    points, visible occluder indices (into the occluders' points) and points, the depth image and
    the camera pose."""

    object_index: np.ndarray
    object_points: np.ndarray
    occluder_index: np.ndarray
    occluder_points: np.ndarray
    depth: np.ndarray
    camera: np.ndarray


@dataclass
class OccludedScene:
    """One object among occluders (see the module docstring); every array in the scene frame."""

    scene_id: str
    class_name: str
    task: str
    instance_id: str
    object_points: np.ndarray      # (N, 3)
    part_labels: np.ndarray        # (N,) ids into PARTS
    occluder_points: np.ndarray    # (M, 3)
    occluder_ids: np.ndarray       # (M,) which box (0 = the blocking one when `blocking`)
    boxes: list                    # [{"centre", "size", "yaw", "role"}]
    grasps: np.ndarray             # (G, 4, 4)
    widths: np.ndarray             # (G,)
    contacts: np.ndarray           # (G, 2) indices into object_points
    held: np.ndarray               # (G,) part ids
    labels: np.ndarray             # (G,) task labels in {0, 1}
    initial_camera: np.ndarray     # (4, 4)
    blocking: bool
    render: dict = field(default_factory=dict)
    family: str = "default"
    normals: np.ndarray | None = None   # (N, 3) outward normals of object_points
    info: dict = field(default_factory=dict)   # how the family's initial view was chosen (visibility, incidence)

    @property
    def task_part(self) -> str:
        return TASK_PARTS[self.class_name][self.task]

    @property
    def task_mask(self) -> np.ndarray:
        """``(N,)`` bool: the object's points on the task's part."""
        return self.part_labels == PARTS.index(self.task_part)

    @property
    def points(self) -> np.ndarray:
        """The scene cloud: object points, then occluder points."""
        return np.concatenate([self.object_points, self.occluder_points])

    def reachable(self) -> np.ndarray:
        """``(G,)`` bool: grasps whose palm and fingers are clear of every occluder point."""
        return ~grasp_collides(self.grasps, self.widths, self.occluder_points)

    def view(self, camera_pose: np.ndarray, rng: np.random.Generator | None = None) -> SceneView:
        """Render the scene from ``camera_pose`` (camera-to-scene, OpenCV axes)."""
        pv = render_partial(self.points, camera_pose, rng=rng, **self.render)
        n = len(self.object_points)
        obj = pv.index < n
        return SceneView(pv.index[obj], pv.points[obj], pv.index[~obj] - n, pv.points[~obj], pv.depth,
                         np.asarray(camera_pose, np.float64))

    def part_visibility(self, object_index: np.ndarray) -> float:
        """Share of the task part's points among ``object_index`` (seen points)."""
        mask = self.task_mask
        return float(mask[np.asarray(object_index, np.int64)].sum() / max(int(mask.sum()), 1))


class SceneGenerator:
    """Seeded occluded scenes; ``scene(cls, k, task, family)`` is a pure function of ``(seed, cls, k, task, family)``.

    Args (defaults in :data:`SCENE_DEFAULTS`; errors name ``scenes.<key>``):
        seed: base seed (0).
        classes, tasks: classes and tasks to draw (all; a (class, task) pair enters only when
            the class affords the task and the instance has a positive grasp for it).
        pairs: ``["class-task", ...]`` instead of ``classes`` x ``tasks`` (e.g. GCNGrasp-VP's four
            pairs ``pan-pour``, ``watering_can-dispense``, ``brush-brush``, ``cup-drink``).
        instances: instances per class (2); instance ids start at ``first_instance`` (100: beyond
            the 8 per class of the default training DataModule, so scenes hold unseen instances).
        split: ``eval`` (instances from ``first_instance``) or ``tune`` (from ``tune_first_instance``,
            200): planner parameters are chosen on ``tune`` scenes, results reported on ``eval``.
        family: ``default``, ``grazing``, ``two_regions``, ``self_occlusion`` or ``all`` (module docstring).
        hide_prob: probability of a blocking occluder (0.8; ``default`` family only: ``two_regions``
            always has one, ``grazing`` and ``self_occlusion`` never).
        n_distractors: further boxes (2).
        camera_distance, camera_elevation_deg: initial camera (0.55 m; 25-45°, a robot's head camera).
        clearance: gap between the object's footprint and a box (0.02 m).
        cover_margin: how far (metres) the blocking box rises above the line of sight to the part's centroid (0.01-0.03).
        box_width, box_depth: box extents across and along the line of sight (metres); the
            blocking box is as wide as the task part seen from the camera plus 2-4 cm, clipped
            to ``box_width`` (0.04-0.16), so the rest of the object often stays in view.
        distractor_height: distractor box heights (metres); their widths/depths use the ranges above.
        occluder_density: occluder surface points per m² (25,000).
        n_points, grasps_per_instance: object cloud size and grasps (the DataModule's 2048 and 32).
        render: keyword arguments of :func:`~datamodules.geometry.views.render_partial`.
        ring: azimuths searched for the ``grazing`` and ``self_occlusion`` initial cameras (24).
        grazing_min_visibility: share of the task part a ``grazing`` camera must still see (0.05).
        decoy_width, decoy_margin: the decoy box's width (0.16-0.22 m) and how far its top rises
            above the object's top (0.03-0.06 m).
    """

    def __init__(self, **kwargs: Any):
        unknown = sorted(set(kwargs) - set(SCENE_DEFAULTS))
        if unknown:
            raise ConfigError(f"scenes.{unknown[0]}", f"unknown option; expected one of {', '.join(SCENE_DEFAULTS)}")
        cfg = {**SCENE_DEFAULTS, **kwargs}
        self.seed = int(cfg["seed"])
        self.classes = list(cfg["classes"]) if cfg["classes"] else list(TASK_PARTS)
        bad = [c for c in self.classes if c not in TASK_PARTS]
        if bad:
            raise ConfigError("scenes.classes", f"unknown classes {bad}; expected some of {list(TASK_PARTS)}")
        self.tasks = list(cfg["tasks"]) if cfg["tasks"] else list(TASKS)
        bad = [t for t in self.tasks if t not in TASKS]
        if bad:
            raise ConfigError("scenes.tasks", f"unknown tasks {bad}; expected some of {TASKS}")
        self.pairs: list[tuple[str, str]] | None = None
        if cfg["pairs"]:
            self.pairs = []
            for item in cfg["pairs"]:
                cls, sep, task = str(item).rpartition("-")
                if not sep or task not in TASK_PARTS.get(cls, {}):
                    raise ConfigError("scenes.pairs", f"{item!r} is not an afforded 'class-task' pair (e.g. pan-pour, "
                                                      "watering_can-dispense, brush-brush, cup-drink)")
                self.pairs.append((cls, task))
            self.classes = sorted({c for c, _ in self.pairs}, key=list(TASK_PARTS).index)
        for key in ("instances", "n_points", "grasps_per_instance", "ring"):
            if int(cfg[key]) < 1:
                raise ConfigError(f"scenes.{key}", f"must be >= 1, got {cfg[key]}")
        if int(cfg["first_instance"]) < 0 or int(cfg["n_distractors"]) < 0:
            raise ConfigError("scenes.first_instance" if int(cfg["first_instance"]) < 0 else "scenes.n_distractors", "must be >= 0")
        if not 0.0 <= float(cfg["hide_prob"]) <= 1.0:
            raise ConfigError("scenes.hide_prob", f"must be in [0, 1], got {cfg['hide_prob']}")
        if not float(cfg["camera_distance"]) > 0.2:
            raise ConfigError("scenes.camera_distance", f"must be > 0.2 m (outside the occluders), got {cfg['camera_distance']}")
        if float(cfg["occluder_density"]) <= 0 or float(cfg["clearance"]) < 0:
            raise ConfigError("scenes.occluder_density" if float(cfg["occluder_density"]) <= 0 else "scenes.clearance", "out of range")
        for key in ("camera_elevation_deg", "cover_margin", "box_width", "box_depth", "distractor_height", "decoy_width",
                    "decoy_margin"):
            pair = tuple(float(v) for v in cfg[key])
            if len(pair) != 2 or pair[0] > pair[1] or (key not in ("cover_margin", "decoy_margin") and pair[0] <= 0) \
                    or (key == "camera_elevation_deg" and pair[1] >= 90):
                raise ConfigError(f"scenes.{key}", f"expected [low, high] with 0 < low <= high, got {list(cfg[key])}")
            setattr(self, key, pair)
        if cfg["family"] not in (*FAMILIES, "all"):
            raise ConfigError("scenes.family", f"must be one of {', '.join(FAMILIES)} or all, got {cfg['family']!r}")
        self.families = list(FAMILIES) if cfg["family"] == "all" else [cfg["family"]]
        if cfg["split"] not in SPLITS:
            raise ConfigError("scenes.split", f"must be one of {', '.join(SPLITS)}, got {cfg['split']!r}")
        self.split = cfg["split"]
        if not 0.0 < float(cfg["grazing_min_visibility"]) < 1.0:
            raise ConfigError("scenes.grazing_min_visibility", f"must be in (0, 1), got {cfg['grazing_min_visibility']}")
        self.grazing_min_visibility, self.ring = float(cfg["grazing_min_visibility"]), int(cfg["ring"])
        self.instances, self.eval_first_instance = int(cfg["instances"]), int(cfg["first_instance"])
        self.tune_first_instance = int(cfg["tune_first_instance"])
        lo, hi = sorted([self.eval_first_instance, self.tune_first_instance])
        if hi < lo + self.instances:
            raise ConfigError("scenes.tune_first_instance", f"tuning instances {self.tune_first_instance}.. overlap the evaluation "
                                                            f"instances {self.eval_first_instance}.. ({self.instances} per class): "
                                                            "planner parameters must be chosen on other scenes")
        self.first_instance = self.eval_first_instance if self.split == "eval" else self.tune_first_instance
        self.hide_prob, self.n_distractors = float(cfg["hide_prob"]), int(cfg["n_distractors"])
        self.camera_distance, self.clearance = float(cfg["camera_distance"]), float(cfg["clearance"])
        self.occluder_density = float(cfg["occluder_density"])
        self.render = dict(cfg["render"] or {})
        self.generator = SyntheticTOGObjects(seed=self.seed, n_instances_per_class=1, classes=self.classes,
                                             n_points=int(cfg["n_points"]), grasps_per_instance=int(cfg["grasps_per_instance"]),
                                             n_views=0, render=self.render)

    def keys(self) -> list[tuple[str, int, str, str]]:
        """``(class, instance, task, family)`` of every scene: afforded pairs with a positive grasp, per family."""
        out = []
        for family in self.families:
            for cls in self.classes:
                for k in range(self.first_instance, self.first_instance + self.instances):
                    inst = self.generator.instance(cls, k)
                    tasks = [t for c, t in self.pairs if c == cls] if self.pairs is not None else self.tasks
                    for task in tasks:
                        if task in TASK_PARTS[cls] and inst.labels(task).any():
                            out.append((cls, k, task, family))
        return out

    def scenes(self) -> list[OccludedScene]:
        return [self.scene(*key) for key in self.keys()]

    # -- pieces of a scene ------------------------------------------------------------------------
    def _eye(self, az: float, el: float) -> np.ndarray:
        return self.camera_distance * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    def _box_on_line(self, eye, aim, width: float, depth: float, top: float, floor: float, foot: float) -> dict:
        """A box standing on the line of sight from ``eye`` to ``aim``, where it leaves the object's
        footprint (plus ``clearance``), facing the camera, reaching height ``top``."""
        heading = math.atan2(eye[1] - aim[1], eye[0] - aim[0])
        half_diag = 0.5 * math.hypot(width, depth)
        s = np.linspace(0.0, 1.0, 401)[:, None]
        line = aim + s * (eye - aim)
        ok = np.linalg.norm(line[:, :2], axis=1) >= foot + self.clearance + half_diag
        at = line[int(np.argmax(ok))] if ok.any() else line[-1]
        height = max(top - floor, 0.02)
        return {"centre": [float(at[0]), float(at[1]), floor + height / 2], "size": [depth, width, height], "yaw": heading}

    def _decoy(self, eye, pts, task_mask, floor, rng, min_top: float = -math.inf) -> dict:
        """The large task-irrelevant box: on the line of sight to the non-task points (or beside the
        object when the task part is all of it), standing just clear of the nearest object point (so
        the region it hides is next to the object), narrowed and moved aside until no camera ray to a
        task point passes through it."""
        width = float(rng.uniform(*self.decoy_width))
        depth = float(rng.uniform(*self.box_depth))
        top = max(float(pts[:, 2].max()), min_top) + float(rng.uniform(*self.decoy_margin))
        flat = np.array([eye[0], eye[1], 0.0])
        side = np.cross([0.0, 0.0, 1.0], flat / max(np.linalg.norm(flat), 1e-12))     # image-right, horizontal
        task_pts = pts[task_mask]
        rest = pts[~task_mask]
        if len(rest):
            aim = rest.mean(0)
            away = np.sign(float((aim - task_pts.mean(0)) @ side)) or 1.0
        else:       # the task part is the whole object: hide empty space beside it
            away = 1.0 if rng.random() < 0.5 else -1.0
            aim = np.array([0.0, 0.0, float(pts[:, 2].mean())]) + away * side * (
                float(np.abs(pts[:, :2] @ side[:2]).max()) + self.clearance + width / 2)
        xy = pts[::max(1, len(pts) // 512), :2]
        box = None
        shift = 0.0
        for _ in range(60):
            a = aim + away * shift * side
            heading = math.atan2(eye[1] - a[1], eye[0] - a[0])
            line = a + np.linspace(0.0, 1.0, 401)[:, None] * (eye - a)
            gap = np.sqrt(((line[:, None, :2] - xy[None]) ** 2).sum(-1)).min(1)
            ok = gap >= self.clearance + 0.5 * math.hypot(width, depth)
            at = line[int(np.argmax(ok))] if ok.any() else line[-1]
            height = max(top - floor, 0.02)
            box = {"centre": [float(at[0]), float(at[1]), floor + height / 2], "size": [depth, width, height], "yaw": heading}
            if not segments_through_box(eye, task_pts, box).any():
                break
            if width > 0.6 * self.decoy_width[0]:
                width *= 0.9
            else:
                shift += 0.01
        box["role"] = "decoy"
        return box

    def _ring_search(self, pts, normals, task_mask, el: float, az0: float, grazing: bool) -> tuple[np.ndarray, dict]:
        """The initial camera of ``grazing`` (task part seen, most grazing) or ``self_occlusion``
        (least of the task part seen) among ``ring`` azimuths at elevation ``el`` (object alone)."""
        rows = []
        n_task = max(int(task_mask.sum()), 1)
        for i in range(self.ring):
            az = az0 + 2 * math.pi * i / self.ring
            eye = self._eye(az, el)
            vis = render_partial(pts, look_at(eye, (0.0, 0.0, 0.0)), rng=None, **self.render).index
            seen = vis[task_mask[vis]]
            inc = float(incidence_deg(pts[seen], normals[seen], eye).mean()) if len(seen) else 90.0
            rows.append((az, len(seen) / n_task, inc))
        vis_share = np.array([r[1] for r in rows])
        inc = np.array([r[2] for r in rows])
        if grazing:
            ok = vis_share >= self.grazing_min_visibility
            best = int(np.argmax(np.where(ok, inc, -1.0))) if ok.any() else int(np.argmax(vis_share))
        else:
            best = int(np.argmin(vis_share))
        info = {"ring_visibility": vis_share.round(4).tolist(), "ring_incidence_deg": inc.round(2).tolist(), "chosen": best,
                "visibility": float(vis_share[best]), "incidence_deg": float(inc[best]),
                "face_on_incidence_deg": float(inc[vis_share >= self.grazing_min_visibility].min())
                if (vis_share >= self.grazing_min_visibility).any() else None}
        return self._eye(rows[best][0], el), info

    def scene(self, cls: str, k: int, task: str, family: str | None = None) -> OccludedScene:
        family = family or self.families[0]
        if family not in FAMILIES:
            raise ValueError(f"unknown scene family {family!r}; expected one of {FAMILIES}")
        if task not in TASK_PARTS.get(cls, {}):
            raise ValueError(f"class {cls!r} does not afford task {task!r}")
        inst = self.generator.instance(cls, k)
        fam = [] if family == "default" else [1 + FAMILIES.index(family)]
        rng = np.random.default_rng([self.seed, 7, sorted(TASK_PARTS).index(cls), int(k), TASKS.index(task), *fam])
        yaw = float(rng.uniform(0, 2 * math.pi))
        rz = rotation_z(yaw)
        pts = np.asarray(inst.points, np.float64) @ rz[:3, :3].T
        normals = np.asarray(inst.normals, np.float64) @ rz[:3, :3].T
        grasps = rz @ np.asarray(inst.grasps, np.float64)
        floor = float(pts[:, 2].min())
        foot = float(np.linalg.norm(pts[:, :2], axis=1).max())
        az = float(rng.uniform(0, 2 * math.pi))
        el = math.radians(float(rng.uniform(*self.camera_elevation_deg)))
        labels = np.asarray(inst.part_labels, np.int64)
        task_mask = labels == PARTS.index(TASK_PARTS[cls][task])
        part = pts[task_mask]
        boxes: list[dict] = []
        info: dict[str, Any] = {}
        if family == "default":
            eye = self._eye(az, el)
            blocking = bool(rng.random() < self.hide_prob) and len(part) > 0
        elif family == "two_regions":
            d = part.mean(0)[:2] - pts.mean(0)[:2]
            heading = math.atan2(d[1], d[0]) if np.linalg.norm(d) > 1e-6 else az
            az = heading + (1.0 if rng.random() < 0.5 else -1.0) * math.radians(float(rng.uniform(45.0, 75.0)))
            eye = self._eye(az, el)
            blocking = True
        else:
            eye, info = self._ring_search(pts, normals, task_mask, el, az, grazing=family == "grazing")
            blocking = False
        camera = look_at(eye, (0.0, 0.0, 0.0))
        if blocking:
            p_t = part.mean(0)
            heading = math.atan2(eye[1] - p_t[1], eye[0] - p_t[0])
            across = part[:, :2] @ np.array([-math.sin(heading), math.cos(heading)])
            # as wide as the part seen from the camera (plus a margin), within the configured range
            width = float(np.clip(np.ptp(across) + rng.uniform(0.02, 0.04), *self.box_width))
            depth = rng.uniform(*self.box_depth)
            half_diag = 0.5 * math.hypot(width, depth)
            s = np.linspace(0.0, 1.0, 401)[:, None]
            line = p_t + s * (eye - p_t)
            ok = np.linalg.norm(line[:, :2], axis=1) >= foot + self.clearance + half_diag
            at = line[int(np.argmax(ok))] if ok.any() else line[-1]
            top = float(at[2]) + float(rng.uniform(*self.cover_margin))
            height = max(top - floor, 0.02)
            boxes.append({"centre": [float(at[0]), float(at[1]), floor + height / 2], "size": [depth, width, height],
                          "yaw": heading, "role": "blocking"})
        if family in ("grazing", "two_regions"):
            # in two_regions the decoy rises above the blocking box too: the larger of the two regions
            tops = [b["centre"][2] + b["size"][2] / 2 for b in boxes if b["role"] == "blocking"]
            boxes.append(self._decoy(eye, pts, task_mask, floor, rng, max(tops, default=-math.inf)))
        cam_az = math.atan2(eye[1], eye[0])
        for _ in range(self.n_distractors):
            width, depth = rng.uniform(*self.box_width), rng.uniform(*self.box_depth)
            height = rng.uniform(*self.distractor_height)
            a = float(rng.uniform(0, 2 * math.pi))
            if family != "default":     # on the far half, behind the object: only the family's boxes hide anything
                a = cam_az + math.pi + float(rng.uniform(-math.pi / 3, math.pi / 3))
            r = foot + self.clearance + 0.5 * math.hypot(width, depth) + float(rng.uniform(0.0, 0.08))
            boxes.append({"centre": [r * math.cos(a), r * math.sin(a), floor + height / 2], "size": [depth, width, height],
                          "yaw": a, "role": "distractor"})
        occ, ids = [], []
        for i, b in enumerate(boxes):
            p = box_surface(b["centre"], b["size"], b["yaw"], self.occluder_density, rng)
            occ.append(p)
            ids.append(np.full(len(p), i, np.int64))
        occ_pts = np.concatenate(occ) if occ else np.zeros((0, 3))
        occ_ids = np.concatenate(ids) if ids else np.zeros(0, np.int64)
        sid = f"{cls}-{task}-{k}" if family == "default" else f"{family}-{cls}-{task}-{k}"
        return OccludedScene(sid, cls, task, inst.instance_id, pts, labels, occ_pts, occ_ids, boxes, grasps,
                             np.asarray(inst.widths, np.float64), np.asarray(inst.contacts, np.int64),
                             np.asarray(inst.held, np.int64), inst.labels(task).astype(np.float32), camera, blocking,
                             dict(self.render), family=family, normals=normals, info=info)
