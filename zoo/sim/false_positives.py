"""False positives of the rectangle metric: top-1 grasps it counts as right that fail when executed.

Li et al. (Gaussian-guided GCNN) argue that the rectangle metric (IoU > 0.25 and angle within
30 degrees of some labelled rectangle) accepts grasps that would fail on a robot. This module
measures it on GraspZoo's synthetic shapes, whose ground truth is analytic: for each of ``scenes``
single-object scenes (``synthetic/SHAPE/INDEX`` meshes of :func:`zoo.sim.world.synthetic_pieces`,
dropped at the pose of :func:`zoo.sim.execute.object_pose_for`), the model's top-1 grasp on the
simulated depth camera is judged three ways:

1. **rectangle metric** - :func:`zoo.geometry.iou.rect_match` (the training metric) against the
   object's ground-truth rectangles at its settled pose, projected into the camera image
   (:func:`ground_truth_rects`): the shape's local grasps (:meth:`_Shape.grasps` of
   :mod:`datamodules.planar.shapes`, positions drawn from the object's own stream) made into
   rectangles and kept by the training generator's rules
   (:meth:`datamodules.planar.synthetic.SyntheticPlanarGenerator.object_grasps`: opening =
   thickness + 2 ``margin_px``, centre on the object, fingers on the table or well below the
   grasped surface). The generator draws an object at the scale of its top (``s = f / (z_cam -
   z_top)``) about the projection of its local origin at that height, which is exact for the
   pinhole camera on the plane of the top; ``margin_px`` and the other pixel sizes are the
   training data's (``generator`` = its keyword arguments) at the camera's pixels.
2. **simulation** - the grasp executed top-down exactly as ``zoo simulate`` executes rank 1
   (:func:`zoo.sim.execute.top_down_planner`, :func:`zoo.sim.execute.run_trial` on the settled scene);
   success = the object is lifted.
3. **geometry** (:func:`geometric_check`) - the rectangle in the object's frame (its centre
   back-projected at the object's top, its opening in metres at that scale, clipped to the
   gripper): it passes when the centre lies on the object's footprint (``shape.render``), both
   fingers land on the table or on the object well below the surface at the centre (below half
   its height, the generator's rule), and the closing line crosses a graspable part of the
   shape: some grasp of the shape's own ground-truth family (its :meth:`grasps` rule with every
   position, a dense family: :class:`_DenseDraws`) has its closing direction within
   ``angle_tol`` of the grasp's, its centre between the fingers and within ``offset`` x its
   thickness of the closing line, and the part the fingers close on (the run of the object
   higher than half the centre's height between them) is no longer than that grasp's part
   crossed at that angle (``t / cos(dangle)``) - the fingers close across that part, not across
   more of the object.

Scenes whose object did not come to rest upright (tilt above ``max_tilt``: it toppled, so its
footprint is not the shape's) are recorded but left out of the counts. The false-positive rates
are ``rect_correct_sim_fail / rect_correct`` and ``rect_correct_geo_fail / rect_correct``.

Entry points: :func:`rectangle_false_positives` (one model), :func:`false_positives_table`
(several checkpoints, one CSV row each, e.g. one per study row and seed) and
``zoo simulate mode=false_positives ckpt=PATH`` (or ``ckpt=[P1,P2,...]``).
"""
from __future__ import annotations

import csv
import math
import tempfile
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from datamodules.geometry.planar_scenes import SyntheticPlanarGenerator
from datamodules.geometry.shapes import EXTRA_SHAPES, SHAPES
from zoo.errors import ConfigError
from zoo.geometry.iou import rect_iou
from zoo.geometry.rectangles import angle_difference, wrap_angle
from zoo.sim.execute import (TRIAL_PATHS, SimParams, object_pose_for, pixel_to_world, rect_to_grasp_pose, run_trial,
                             top_down_planner, world_to_pixel)
from zoo.sim.gripper import GripperParams
from zoo.sim.world import PhysicsParams, World, resolve_object, synthetic_shape

__all__ = [
    "ObjectPose",
    "object_pose",
    "ground_truth_rects",
    "local_grasp",
    "dense_grasps",
    "geometric_check",
    "score_grasp",
    "scene_names",
    "rectangle_false_positives",
    "false_positives_table",
    "summary_markdown",
    "SUMMARY_COLUMNS",
]

ORACLE = "oracle"


# --------------------------------------------------------------------------------------------
# poses and projected ground truth (pure)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObjectPose:
    """A settled object's local frame in the world: origin ``(x, y, z)``, ``yaw`` of its u axis about
    +z (counter-clockwise from above) and ``tilt`` (radians between its up axis and the world's)."""

    x: float
    y: float
    z: float
    yaw: float
    tilt: float = 0.0


def object_pose(position, orientation) -> ObjectPose:
    """PyBullet base position + ``(x, y, z, w)`` quaternion -> :class:`ObjectPose`."""
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(np.asarray(orientation, np.float64)).as_matrix()
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    tilt = math.acos(float(np.clip(rot[2, 2], -1.0, 1.0)))
    x, y, z = (float(c) for c in position)
    return ObjectPose(x, y, z, yaw, tilt)


def _top_projection(shape, pose: ObjectPose, camera) -> tuple[float, float, float]:
    """``(u, v, s)``: the pixel of the object's local origin lifted to its top, and pixels per metre there."""
    if not math.isclose(camera.fx, camera.fy, rel_tol=1e-9):
        raise ValueError(f"the synthetic ground truth needs square pixels (fx == fy), got fx={camera.fx}, fy={camera.fy}")
    top = pose.z + float(shape.top)
    if not top < camera.z:
        raise ValueError(f"the object's top ({top:.3f} m) is not below the camera ({camera.z} m)")
    u, v, depth = world_to_pixel([pose.x, pose.y, top], camera)
    return float(u), float(v), float(camera.fx / depth)


def ground_truth_rects(shape, rng: np.random.Generator, pose: ObjectPose, camera, generator) -> dict:
    """The ground-truth rectangles of ``shape`` at ``pose`` in ``camera``'s image (module docstring).

    ``generator`` is a :class:`~datamodules.planar.synthetic.SyntheticPlanarGenerator` of the
    camera's image size carrying the training data's pixel rules; ``rng`` draws the grasp
    positions. Returns ``{"rects": (G, 5), "mask", "height", "centre": (u, v), "scale": s}``.
    """
    u, v, s = _top_projection(shape, pose, camera)
    rects, mask, height = generator.object_grasps(shape, u, v, pose.yaw, s, rng)
    return {"rects": np.asarray(rects, np.float64), "mask": mask, "height": height, "centre": (u, v), "scale": s}


def local_grasp(rect, shape, pose: ObjectPose, camera, max_opening: float = math.inf) -> tuple[float, float, float, float]:
    """A rectangle ``(cx, cy, angle, width, ...)`` in pixels -> ``(u, v, alpha, opening)`` in the
    object's local frame: the centre back-projected at the object's top, the closing direction
    relative to its u axis, the opening in metres at that scale clipped to ``max_opening``."""
    r = np.asarray(rect, np.float64).reshape(-1)
    _, _, s = _top_projection(shape, pose, camera)
    depth = camera.z - (pose.z + float(shape.top))
    x, y, _ = pixel_to_world(r[0], r[1], depth, camera)
    dx, dy = float(x) - pose.x, float(y) - pose.y
    c, sn = math.cos(pose.yaw), math.sin(pose.yaw)
    return (dx * c + dy * sn, -dx * sn + dy * c, float(wrap_angle(r[2] - pose.yaw)), min(float(r[3]) / s, float(max_opening)))


# --------------------------------------------------------------------------------------------
# the geometric check (pure)
# --------------------------------------------------------------------------------------------
class _DenseDraws:
    """A stand-in for ``numpy.random.Generator`` that makes a shape's :meth:`grasps` rule list its
    whole grasp family instead of a random few: every count is ``n`` and every uniform draw is
    the middle of its range (no jitter, evenly spread positions and angles)."""

    def __init__(self, n: int = 129):
        self.n = int(n)

    def integers(self, low, high=None, size=None):
        return self.n if size is None else np.full(size, self.n)

    def uniform(self, low=0.0, high=1.0, size=None):
        mid = (np.asarray(low, np.float64) + np.asarray(high, np.float64)) / 2
        if size is None:
            return float(mid) if mid.ndim == 0 else mid
        return np.broadcast_to(mid, size).copy()


def dense_grasps(shape, half_jaw, n: int = 129) -> np.ndarray:
    """The shape's ground-truth grasp family by its own rule (:class:`_DenseDraws`): ``(K, 4)`` rows
    ``(u, v, alpha, thickness)`` in metres in its local frame; ``half_jaw`` as the generator's."""
    rows = shape.grasps(_DenseDraws(n), half_jaw)
    return np.asarray([g[:4] for g in rows], np.float64).reshape(-1, 4)


def geometric_check(shape, grasp, family: np.ndarray, angle_tol: float = math.radians(30), offset: float = 0.25,
                    step: float = 5e-4, min_offset: float = 1e-3) -> dict:
    """Do the fingers of ``grasp = (u, v, alpha, opening)`` (local frame, metres) close across a
    graspable part of ``shape``? See the module docstring for the rule; ``family`` is
    :func:`dense_grasps`; ``step`` the sampling of the closing line and ``min_offset`` the least
    distance allowed between the line and a family grasp (about half the family's spacing). Returns ``{"pass", "reason", "span", "part"}``: ``reason`` is ``pass``,
    ``off_object`` (the centre misses the footprint), ``finger_on_object`` (a finger lands on the
    object: the opening is narrower than what lies between the fingers), ``no_part`` (no grasp of
    the family is aligned with the closing line and crossed by it) or ``wider_than_part`` (the
    fingers close across more of the object than the aligned part); ``span`` the length of object
    the fingers close on (metres), ``part`` the thickness of the matched family grasp."""
    u0, v0, alpha, opening = (float(g) for g in grasp)
    centre_in, h_centre = shape.render(np.array([u0]), np.array([v0]))
    h_centre = float(np.broadcast_to(h_centre, (1,))[0])
    if not bool(np.asarray(centre_in).reshape(-1)[0]):
        return {"pass": False, "reason": "off_object", "span": 0.0, "part": None}
    half = opening / 2
    n = max(3, int(math.ceil(opening / step)) | 1)
    t = np.linspace(-half, half, n)
    d = np.array([math.cos(alpha), math.sin(alpha)])
    inside, h = shape.render(u0 + t * d[0], v0 + t * d[1])
    high = np.asarray(inside, bool) & (np.broadcast_to(h, t.shape) > 0.5 * h_centre)
    if high[0] or high[-1]:
        return {"pass": False, "reason": "finger_on_object", "span": float(opening), "part": None}
    idx = np.flatnonzero(high)
    span = float(t[idx[-1]] - t[idx[0]]) + step if idx.size else 0.0
    if family.size == 0:
        return {"pass": False, "reason": "no_part", "span": span, "part": None}
    dang = np.asarray(angle_difference(np.full(len(family), alpha), family[:, 2]), np.float64)
    rel = family[:, :2] - [u0, v0]
    along = rel @ d
    across = np.abs(rel @ np.array([-d[1], d[0]]))
    ok = (dang <= angle_tol) & (across <= np.maximum(offset * family[:, 3], min_offset)) & (np.abs(along) <= half)
    if not ok.any():
        return {"pass": False, "reason": "no_part", "span": span, "part": None}
    limit = family[:, 3] / np.cos(np.minimum(dang, math.radians(89.0))) + 2 * step
    fits = ok & (span <= limit)
    k = int(np.flatnonzero(fits)[0]) if fits.any() else int(np.flatnonzero(ok)[np.argmin(family[ok, 3])])
    return {"pass": bool(fits.any()), "reason": "pass" if fits.any() else "wider_than_part", "span": span,
            "part": float(family[k, 3])}


def score_grasp(rect, gt_rects: np.ndarray, iou: float = 0.25, angle: float = math.radians(30)) -> dict:
    """The rectangle metric of one prediction: ``{"correct", "best_iou", "angle_error"}`` -
    correct as :func:`zoo.geometry.iou.rect_match` (IoU > ``iou`` and angle difference < ``angle``
    with some ground truth), ``best_iou`` the largest IoU among the ground truths within the angle
    (0 if none), ``angle_error`` (degrees) to the ground truth of largest IoU."""
    gts = np.asarray(gt_rects, np.float64).reshape(-1, 5)
    if rect is None or gts.shape[0] == 0:
        return {"correct": False, "best_iou": 0.0, "angle_error": None}
    p = np.asarray(rect, np.float64).reshape(-1)[:5]
    ious = np.atleast_1d(rect_iou(np.tile(p, (len(gts), 1)), gts))
    dang = np.atleast_1d(angle_difference(np.full(len(gts), p[2]), gts[:, 2]))
    within = dang < angle
    hit = within & (ious > iou)
    return {"correct": bool(hit.any()), "best_iou": float(ious[within].max()) if within.any() else 0.0,
            "angle_error": float(math.degrees(dang[int(np.argmax(ious))]))}


# --------------------------------------------------------------------------------------------
# the measurement (PyBullet)
# --------------------------------------------------------------------------------------------
def scene_names(shapes: Sequence[str], scenes: int) -> list[tuple[str, str, int]]:
    """``(name, shape, index)`` of the scenes: shapes in turn, each shape's instances 0, 1, ..."""
    return [(f"synthetic/{shapes[k % len(shapes)]}/{k // len(shapes)}", shapes[k % len(shapes)], k // len(shapes))
            for k in range(int(scenes))]


def _predictor(model) -> Callable:
    if isinstance(model, str):
        if model != ORACLE:
            raise ConfigError("model", f"the only model given by name is {ORACLE!r}, got {model!r}")
        return None
    if callable(getattr(model, "predict_grasps", None)):
        mode = getattr(getattr(model, "hparams", None), "input_mode", "depth")

        def predict(depth, rgb):
            return model.predict_grasps(depth if mode != "rgb" else None, rgb=rgb if mode != "depth" else None, n=1)

        return predict
    if callable(model):
        return model
    raise TypeError(f"model must be a planar model (predict_grasps), a callable predict(depth, rgb) or {ORACLE!r}, got {type(model).__name__}")


def _rate(num: int, den: int):
    return num / den if den else None


def rectangle_false_positives(model, shapes: Sequence[str] | None = None, scenes: int = 30, seed: int = 0,
                              camera=None, generator: dict | None = None, iou: float = 0.25,
                              angle: float = math.radians(30), angle_tol: float | None = None, offset: float = 0.25,
                              max_tilt: float = math.radians(10), params=None, gripper_params=None, physics=None,
                              cache_dir: Path | None = None, progress: bool = False, trial_path: str = "restore") -> dict:
    """Measure the rectangle metric's false positives of ``model`` on ``scenes`` synthetic scenes.

    Args:
        model: a planar zoo model (its top-1 ``predict_grasps``), a callable ``predict(depth, rgb)
            -> (k, 6)`` ranked rows, or ``"oracle"``: the ground-truth rectangle nearest the
            object's centre (how often the labels themselves fail in simulation).
        shapes: shape families (default :data:`datamodules.planar.shapes.SHAPES`), in turn.
        scenes: number of single-object scenes (:func:`scene_names`).
        seed: the pose seed (:func:`zoo.sim.execute.object_pose_for`, trial 0).
        camera: a :class:`~zoo.sim.world.SimCamera` (:func:`zoo.sim.metric.default_camera` if None).
        generator: keyword arguments of the training data's generator; its ``margin_px``,
            ``jaw_ratio``, ``jaw_range_px`` and ``max_opening_px`` make the ground truth (pixels of
            the camera, which matches the training camera's pixels per metre), the rest is ignored.
        iou, angle: the rectangle metric's thresholds (radians).
        angle_tol, offset: the geometric check's (``angle_tol`` defaults to ``angle``).
        max_tilt: scenes whose object settled tilted by more are left out of the counts.
        params, gripper_params, physics, trial_path: as :func:`zoo.sim.execute.run_protocol`.

    Returns:
        ``{"summary": {...}, "scenes": [one row per scene], "protocol": {...}, "seconds"}``;
        ``summary`` holds the counts and rates of :data:`SUMMARY_COLUMNS`.
    """
    from zoo.sim.metric import default_camera  # local: light entry point (zoo.sim.metric brings Lightning)

    shapes = (shapes,) if isinstance(shapes, str) else (tuple(shapes) if shapes is not None else SHAPES)
    if not shapes:
        raise ConfigError("false_positives.shapes", f"needs a list of shape names, got {shapes!r}")
    for name in shapes:
        if name not in SHAPES + EXTRA_SHAPES:
            raise ConfigError("false_positives.shapes", f"unknown shape {name!r}; known: {', '.join(SHAPES + EXTRA_SHAPES)}")
    if int(scenes) < 1:
        raise ConfigError("false_positives.scenes", f"must be >= 1, got {scenes}")
    if trial_path not in TRIAL_PATHS:
        raise ConfigError("trial_path", f"must be one of {', '.join(TRIAL_PATHS)}, got {trial_path!r}")
    params = (params or SimParams()).validate()
    gripper_params = (gripper_params or GripperParams()).validate()
    camera = camera or default_camera()
    angle_tol = angle if angle_tol is None else angle_tol
    gen_kwargs = {k: v for k, v in dict(generator or {}).items()
                  if k in ("margin_px", "jaw_ratio", "jaw_range_px", "max_opening_px")}
    try:
        gen = SyntheticPlanarGenerator(size=(camera.height, camera.width), **gen_kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError("false_positives.generator", str(exc)) from None
    predict = _predictor(model)
    planner = top_down_planner(predict, camera, params, gripper_params.max_opening) if predict is not None else None
    cache = Path(cache_dir) if cache_dir is not None else Path(tempfile.mkdtemp(prefix="graspzoo-sim-"))
    plan = scene_names(shapes, scenes)
    specs = [resolve_object(name, cache) for name, _, _ in plan]

    t0 = time.perf_counter()
    rows = []
    world = World(camera, physics or PhysicsParams())
    bar = None
    if progress:
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("false positives", total=len(plan))
    try:
        for (name, shape_name, index), spec in zip(plan, specs):
            x, y, yaw = object_pose_for(seed, name, 0, params.pose_jitter)
            snap = world.drop(spec, x, y, yaw)
            pose = object_pose(snap.position, snap.orientation)
            depth, rgb = world.render()
            if params.depth_noise > 0:
                rng = np.random.default_rng([int(seed), zlib.crc32(name.encode()), 0, 1])
                depth = np.where(depth > 0, depth + rng.normal(0, params.depth_noise, depth.shape), 0).astype(np.float32)
            shape, stream = synthetic_shape(shape_name, index)
            gt = ground_truth_rects(shape, stream, pose, camera, gen)
            row = {"scene": len(rows), "object": name, "shape": shape_name, "index": index,
                   "pose": [pose.x, pose.y, pose.yaw], "tilt_deg": math.degrees(pose.tilt),
                   "upright": bool(pose.tilt <= max_tilt), "gt_rects": int(len(gt["rects"]))}
            if predict is None:
                if len(gt["rects"]):
                    k = int(np.argmin(np.hypot(gt["rects"][:, 0] - gt["centre"][0], gt["rects"][:, 1] - gt["centre"][1])))
                    found = np.concatenate([gt["rects"][k], [1.0]])[None]
                else:
                    found = np.zeros((0, 6))
                grasp_poses = [rect_to_grasp_pose(r, depth, camera, params.grasp_depth, params.table_clearance,
                                                  gripper_params.max_opening, params.depth_window) for r in found]
            else:
                _, found, grasp_poses = planner(depth, rgb)
            rect = np.asarray(found[0], np.float64) if len(found) else None
            row["rect"] = rect.tolist() if rect is not None else None
            metric = score_grasp(rect, gt["rects"], iou, angle)
            row.update(rect_correct=metric["correct"], best_iou=metric["best_iou"], angle_error=metric["angle_error"])
            if rect is None:
                row.update(geometric=False, geometric_reason="no_grasp", span=None, part=None)
            else:
                g = local_grasp(rect, shape, pose, camera, gripper_params.max_opening)
                family = dense_grasps(shape, gen.half_jaw(gt["scale"]))
                geo = geometric_check(shape, g, family, angle_tol, offset)
                row.update(geometric=geo["pass"], geometric_reason=geo["reason"], span=geo["span"], part=geo["part"])
            grasp_pose = grasp_poses[0] if len(grasp_poses) else None
            if rect is None:
                row.update(sim_success=False, sim_reason="no_grasp")
            elif grasp_pose is None or isinstance(grasp_pose, str):
                row.update(sim_success=False, sim_reason=grasp_pose or "no_depth")
            else:
                out = run_trial(world, snap, grasp_pose, gripper_params, params, trial_path)  # as zoo simulate does
                row.update(sim_success=out["success"], sim_reason=out["reason"], replay_error=out["replay_error"])
            rows.append(row)
            if bar is not None:
                bar.advance(task)
    finally:
        world.close()
        if bar is not None:
            bar.stop()
    return {"summary": summarise(rows), "scenes": rows,
            "protocol": {"scenes": int(scenes), "shapes": list(shapes), "seed": int(seed), "iou": float(iou),
                         "angle_deg": math.degrees(angle), "geometric_angle_deg": math.degrees(angle_tol),
                         "offset": float(offset), "max_tilt_deg": math.degrees(max_tilt),
                         "generator": {k: getattr(gen, k) for k in ("margin_px", "jaw_ratio", "jaw_range_px", "max_opening_px")},
                         "execution": asdict(params), "gripper": asdict(gripper_params), "camera": camera.to_dict(),
                         "model": ORACLE if predict is None else getattr(model, "zoo_name", type(model).__name__)},
            "seconds": time.perf_counter() - t0}


SUMMARY_COLUMNS = ("scenes", "evaluated", "not_upright", "rect_correct", "rect_accuracy", "sim_success", "sim_rate",
                   "geometric_pass", "geometric_rate", "rect_correct_sim_fail", "fp_sim_rate", "rect_correct_geo_fail",
                   "fp_geo_rate", "rect_wrong_sim_success", "geo_pass_sim_fail", "geo_sim_agreement")


def summarise(rows: Iterable[dict]) -> dict:
    """Counts and rates over the upright scenes of :func:`rectangle_false_positives` rows."""
    rows = list(rows)
    ev = [r for r in rows if r["upright"]]
    rc = [r for r in ev if r["rect_correct"]]
    n_sim = sum(r["sim_success"] for r in ev)
    n_geo = sum(r["geometric"] for r in ev)
    fp_sim = sum(not r["sim_success"] for r in rc)
    fp_geo = sum(not r["geometric"] for r in rc)
    agree = sum(bool(r["sim_success"]) == bool(r["geometric"]) for r in ev)
    reasons: dict = {}
    for r in rc:
        if not r["sim_success"]:
            reasons[r["sim_reason"]] = reasons.get(r["sim_reason"], 0) + 1
    geo_reasons: dict = {}
    for r in rc:
        if not r["geometric"]:
            geo_reasons[r["geometric_reason"]] = geo_reasons.get(r["geometric_reason"], 0) + 1
    return {"scenes": len(rows), "evaluated": len(ev), "not_upright": len(rows) - len(ev),
            "rect_correct": len(rc), "rect_accuracy": _rate(len(rc), len(ev)),
            "sim_success": int(n_sim), "sim_rate": _rate(int(n_sim), len(ev)),
            "geometric_pass": int(n_geo), "geometric_rate": _rate(int(n_geo), len(ev)),
            "rect_correct_sim_fail": int(fp_sim), "fp_sim_rate": _rate(int(fp_sim), len(rc)),
            "rect_correct_geo_fail": int(fp_geo), "fp_geo_rate": _rate(int(fp_geo), len(rc)),
            "rect_wrong_sim_success": int(sum(r["sim_success"] for r in ev if not r["rect_correct"])),
            "geo_pass_sim_fail": int(sum(r["geometric"] and not r["sim_success"] for r in ev)),
            "geo_sim_agreement": _rate(int(agree), len(ev)),
            "fp_sim_reasons": dict(sorted(reasons.items())), "fp_geo_reasons": dict(sorted(geo_reasons.items()))}


def _fmt(value) -> str:
    if value is None:
        return "-"
    return f"{value:.1%}" if isinstance(value, float) else str(value)


def summary_markdown(results: Sequence[tuple[str, dict]]) -> str:
    """One Markdown row per ``(label, summary)``: rectangle accuracy, simulated success, geometric
    pass rate and the two false-positive rates, each with its counts."""
    lines = ["| run | scenes | rectangle accuracy | simulated success | geometric pass | "
             "FP (sim fails) | FP (geometry fails) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for label, s in results:
        ev, rc = s["evaluated"], s["rect_correct"]
        lines.append(f"| {label} | {ev} | {rc}/{ev} = {_fmt(s['rect_accuracy'])} | {s['sim_success']}/{ev} = {_fmt(s['sim_rate'])} | "
                     f"{s['geometric_pass']}/{ev} = {_fmt(s['geometric_rate'])} | "
                     f"{s['rect_correct_sim_fail']}/{rc} = {_fmt(s['fp_sim_rate'])} | "
                     f"{s['rect_correct_geo_fail']}/{rc} = {_fmt(s['fp_geo_rate'])} |")
    return "\n".join(lines) + "\n"


def false_positives_table(runs: Iterable[dict], path: Path | None = None, **kwargs) -> list[dict]:
    """:func:`rectangle_false_positives` for several runs (e.g. one checkpoint per study row and
    seed), one CSV row each.

    Each run is a dict with ``label``, and ``model`` (or ``load``: a function returning it, so
    that one model at a time is in memory), optional ``camera`` and ``generator`` (as
    :func:`rectangle_false_positives`) and any extra keys (``ckpt``, ``row``, ``seed``, ...)
    copied into the row before the :data:`SUMMARY_COLUMNS` (a ``note`` after them). ``kwargs`` go to every measurement.
    Writes ``path`` (CSV) when given; returns the rows, each with its full ``result`` as well.
    """
    out = []
    for run in runs:
        run = dict(run)
        model = run.pop("model") if "model" in run else run.pop("load")()
        camera, generator = run.pop("camera", None), run.pop("generator", None)
        res = rectangle_false_positives(model, camera=camera, generator=generator, **kwargs)
        note = run.pop("note", None)
        out.append({**run, "model": res["protocol"]["model"], **{k: res["summary"][k] for k in SUMMARY_COLUMNS},
                    **({"note": note} if note is not None else {}), "result": res})
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        keys = list(dict.fromkeys(k for row in out for k in row if k != "result")) or ["model", *SUMMARY_COLUMNS]
        with open(path, "w", newline="") as f:
            wr = csv.DictWriter(f, keys, extrasaction="ignore")
            wr.writeheader()
            for row in out:
                wr.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in keys})
    return out
