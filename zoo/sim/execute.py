"""From a depth image to a lifted (or dropped) object: conversions, one grasp, the protocol.

Conversions (pure, no PyBullet) for the top-down :class:`~zoo.sim.world.SimCamera`:

- :func:`pixel_to_world`: pixel ``(u, v)`` with z-depth ``Z`` -> camera ``X = (u - cx) Z / fx``,
  ``Y = (v - cy) Z / fy`` -> world ``(x0 + X, y0 - Y, z_cam - Z)``;
- :func:`world_to_pixel`: its inverse;
- :func:`rect_to_grasp_pose`: a rectangle ``(cx, cy, angle, width, jaw)`` -> :class:`GraspPose`.
  The grasp depth is the median valid depth in a window around the centre
  (:func:`zoo.planar.decode.grasps_to_metric`, as GG-CNN's robot code reads it), the width in
  pixels becomes metres at that depth (``w Z / f`` along the axis), and the image angle, counter-
  clockwise on screen with y down, is the world yaw about +z unchanged (the image y axis is world
  -y, which turns clockwise-on-screen-with-y-down into counter-clockwise-from-above). The
  fingertips go ``grasp_depth`` below the surface seen at the centre, but no lower than
  ``table_clearance`` above the table.

Execution (:func:`execute_grasp`): place the open gripper ``approach_height`` above the grasp,
descend along the camera axis, close until contact force or full closure, lift by
``lift_height``, hold for ``hold_time``; success if the object's lowest point is then at least
``success_height`` above the table.

With ``views=ortho`` (:func:`zoo.sim.ortho.ortho_planner`) the grasps come from :mod:`zoo.ortho.grasps` on the
most informative orthographic view of the object's visible points and are executed as 6-DoF
grasps along their own approach.

Protocol (:func:`run_protocol`, behind ``zoo simulate`` and :func:`zoo.sim.metric.simulated_success`):
each object alone; for pose trial ``t = 0 .. attempts-1`` the object is dropped at a pose drawn
from ``(seed, object name, t)`` (yaw uniform, centre within ``pose_jitter`` of the camera axis),
the camera image is rendered and the model's ranked grasps predicted; grasp rank ``r = 0 ..
grasps_per_object-1`` is executed on that pose from a fresh reset (the scene is rebuilt and
settled again; the settled pose is checked against the rendered one). With ``stop_on_success``
(default, "up to N tries") a rank is not tried again once it succeeded. A pose on which the model
returns fewer than ``r + 1`` grasps counts a failed attempt of reason ``no_grasp``. Grasp success
= successful attempts / attempts; object success = objects lifted at least once / objects.
"""
from __future__ import annotations

import math
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from zoo.errors import ConfigError
from zoo.sim.gripper import Gripper, GripperParams
from zoo.sim.world import PhysicsParams, World, resolve_object

__all__ = [
    "GraspPose",
    "SimParams",
    "pixel_to_world",
    "world_to_pixel",
    "rect_to_grasp_pose",
    "grasp_pose_to_rect",
    "object_pose_for",
    "top_down_planner",
    "execute_grasp",
    "run_protocol",
    "markdown_table",
    "category_table",
    "object_category",
]


# --------------------------------------------------------------------------------------------
# conversions (pure)
# --------------------------------------------------------------------------------------------
def pixel_to_world(u, v, z, camera) -> np.ndarray:
    """Pixels ``(u, v)`` (x = column, y = row) at z-depth ``z`` (metres) -> world points ``(..., 3)``."""
    u, v, z = (np.asarray(a, np.float64) for a in (u, v, z))
    X = (u - camera.cx) * z / camera.fx
    Y = (v - camera.cy) * z / camera.fy
    return np.stack(np.broadcast_arrays(camera.x + X, camera.y - Y, camera.z - z), -1)


def world_to_pixel(points, camera) -> np.ndarray:
    """World points ``(..., 3)`` -> ``(..., 3)`` rows ``(u, v, z)``: pixel coordinates and z-depth."""
    pts = np.asarray(points, np.float64)
    z = camera.z - pts[..., 2]
    u = camera.fx * (pts[..., 0] - camera.x) / z + camera.cx
    v = camera.fy * (camera.y - pts[..., 1]) / z + camera.cy
    return np.stack([u, v, z], -1)


@dataclass(frozen=True)
class GraspPose:
    """A top-down grasp in the world: ``position`` is the TCP (fingertips' lower edge, centred),
    ``yaw`` the closing axis about +z, ``opening`` the finger gap executed (the requested
    ``width`` clipped to the gripper), ``surface_z`` the height seen at the grasp centre."""

    position: tuple[float, float, float]
    yaw: float
    opening: float
    width: float
    jaw: float
    surface_z: float
    quality: float
    rect: tuple[float, ...]
    clipped: bool
    rotation: tuple[float, ...] | None = None  # 3x3 row-major gripper frame (z away from the object); None: Rz(yaw)
    view_normal: tuple[float, ...] | None = None  # views=ortho: the view plane's normal, towards the viewer (world)

    def matrix(self) -> np.ndarray:
        """The gripper frame's rotation (columns: closing axis x, jaw axis y, z away from the object)."""
        if self.rotation is not None:
            return np.asarray(self.rotation, np.float64).reshape(3, 3)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


def rect_to_grasp_pose(rect, depth: np.ndarray, camera, grasp_depth: float = 0.025, table_clearance: float = 0.004,
                       max_opening: float = math.inf, window: int = 5) -> GraspPose | None:
    """Rectangle ``(cx, cy, angle, width, jaw[, quality])`` in pixels + z-depth image -> :class:`GraspPose`.

    ``None`` when the window around the centre holds no valid depth. See the module docstring
    for the conventions; ``grasp_depth`` (2.5 cm: about half the object heights of the training
    shapes, below the 6 cm fingers) and ``table_clearance`` (4 mm) place the fingertips.
    """
    from zoo.planar.decode import grasps_to_metric

    r = np.asarray(rect, np.float64).reshape(-1)
    metric = grasps_to_metric(r[None], depth, camera.fx, camera.fy, camera.cx, camera.cy, window=window)[0]
    if not np.isfinite(metric[:6]).all():
        return None
    X, Y, Z, angle, width_m, jaw_m = metric[:6]
    surface_z = camera.z - Z
    tip_z = max(surface_z - grasp_depth, table_clearance)
    centre = (camera.x + X, camera.y - Y, tip_z)
    yaw = float(angle)
    quality = float(r[5]) if r.size > 5 else float("nan")
    return GraspPose(position=tuple(float(c) for c in centre), yaw=yaw, opening=float(min(width_m, max_opening)),
                     width=float(width_m), jaw=float(jaw_m), surface_z=float(surface_z), quality=quality,
                     rect=tuple(float(x) for x in r[:6]), clipped=bool(width_m > max_opening))


def grasp_pose_to_rect(centre_xyz, yaw: float, width: float, camera, jaw: float = 0.02) -> np.ndarray:
    """A world grasp (centre on the surface, yaw, opening in metres) -> the rectangle ``(5,)`` a model would draw."""
    u, v, z = world_to_pixel(np.asarray(centre_xyz, np.float64), camera)
    ang = (float(yaw) + math.pi / 2) % math.pi - math.pi / 2
    ca, sa = math.cos(ang), math.sin(ang)
    w_px = width / z / math.hypot(ca / camera.fx, sa / camera.fy)
    j_px = jaw / z / math.hypot(sa / camera.fx, ca / camera.fy)
    return np.array([u, v, ang, w_px, j_px])


# --------------------------------------------------------------------------------------------
# one grasp
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SimParams:
    """Execution and protocol settings (defaults in brackets, and why).

    ``grasp_depth`` (0.025 m) / ``table_clearance`` (0.004 m): see :func:`rect_to_grasp_pose`.
    ``approach_height`` (0.12 m): pre-grasp height above the grasp, clear of every object.
    ``lift_height`` (0.2 m) and ``hold_time`` (0.5 s), then ``success_height`` (0.08 m): the
    object's lowest point must be that high (a dropped or dragged object lies on the table).
    ``close_time`` (1 s): longest closing. ``depth_window`` (5 px): median window of the grasp
    depth. ``pose_jitter`` (0.05 m): objects land within this of the camera axis.
    ``depth_noise`` (0 m): Gaussian noise added to the rendered depth (the synthetic data use
    0.001). ``stop_on_success`` (true): a grasp rank is not tried again after a success.
    """

    grasp_depth: float = 0.025
    table_clearance: float = 0.004
    approach_height: float = 0.12
    lift_height: float = 0.2
    hold_time: float = 0.5
    success_height: float = 0.08
    close_time: float = 1.0
    depth_window: int = 5
    pose_jitter: float = 0.05
    depth_noise: float = 0.0
    stop_on_success: bool = True

    def validate(self, prefix: str = "execution") -> "SimParams":
        for key in ("grasp_depth", "table_clearance", "pose_jitter", "depth_noise"):
            if getattr(self, key) < 0:
                raise ConfigError(f"{prefix}.{key}", f"must be >= 0, got {getattr(self, key)}")
        for key in ("approach_height", "lift_height", "hold_time", "success_height", "close_time"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"{prefix}.{key}", f"must be > 0, got {getattr(self, key)}")
        if self.success_height >= self.lift_height:
            raise ConfigError(f"{prefix}.success_height", f"must be below lift_height ({self.lift_height}), got {self.success_height}")
        if int(self.depth_window) < 1:
            raise ConfigError(f"{prefix}.depth_window", f"must be >= 1 pixel, got {self.depth_window}")
        return self


def execute_grasp(world, pose: GraspPose, gripper_params, params: SimParams) -> dict:
    """Run one grasp on the object in ``world`` (already placed and settled); returns the outcome.

    ``{"success", "reason", "object_bottom", "close": {...}, "descent_error", "steps"}``; reasons:
    ``lifted``, ``missed`` (closing met nothing), ``dropped`` (touched or squeezed, not held) and
    ``blocked`` (the fingers stopped more than 1 cm above the grasp depth, e.g. on the object).
    """
    body = world.object_id
    goal = np.array(pose.position)
    rot = pose.matrix()
    back = rot[:, 2]  # away from the object, against the approach
    orientation = pose.yaw if pose.rotation is None else _quaternion(rot)
    start = goal + back * params.approach_height
    g = Gripper(world, gripper_params, start, orientation, pose.opening)
    steps = g.move_to(start, gripper_params.approach_speed)
    steps += g.move_to(goal, gripper_params.approach_speed)
    descent_error = float(np.dot(g.tcp() - goal, back))
    close = g.close(body, params.close_time)
    steps += close["steps"]
    touched = max(close["forces"]) > 0 or g.touches(body)
    steps += g.move_to(goal + [0.0, 0.0, params.lift_height], gripper_params.lift_speed)
    hold = int(round(params.hold_time / world.physics.time_step))
    world.step(hold)
    steps += hold
    bottom = world.object_bottom()
    success = bottom >= params.success_height
    if success:
        reason = "lifted"
    elif descent_error > 0.01:
        reason = "blocked"
    elif touched or close["reason"] == "contact":
        reason = "dropped"
    else:
        reason = "missed"
    g.remove()
    return {"success": bool(success), "reason": reason, "object_bottom": bottom, "descent_error": descent_error,
            "close": {"reason": close["reason"], "opening": close["opening"], "forces": list(close["forces"])},
            "steps": steps}


def _quaternion(rot: np.ndarray) -> tuple[float, float, float, float]:
    """3x3 rotation -> ``(x, y, z, w)`` quaternion (PyBullet's order)."""
    from scipy.spatial.transform import Rotation

    return tuple(float(q) for q in Rotation.from_matrix(rot).as_quat())


# --------------------------------------------------------------------------------------------
# planners: camera image -> ranked grasps
# --------------------------------------------------------------------------------------------
def top_down_planner(predict: Callable, camera, params: SimParams, max_opening: float) -> Callable:
    """``plan(depth, rgb) -> (image, rows, poses)``: ``predict``'s rectangles on the camera image,
    each turned into a top-down :class:`GraspPose` (``None`` where the centre has no depth)."""

    def plan(depth, rgb):
        rows = np.asarray(predict(depth, rgb), np.float64)
        rows = rows.reshape(-1, rows.shape[-1] if rows.size else 6)
        poses = [rect_to_grasp_pose(r, depth, camera, params.grasp_depth, params.table_clearance, max_opening,
                                    params.depth_window) for r in rows]
        return depth, rows, poses

    return plan


# --------------------------------------------------------------------------------------------
# the protocol
# --------------------------------------------------------------------------------------------
def object_pose_for(seed: int, name: str, trial: int, jitter: float) -> tuple[float, float, float]:
    """Seeded ``(x, y, yaw)`` of pose trial ``trial`` of object ``name`` (independent of the object list)."""
    rng = np.random.default_rng([int(seed), zlib.crc32(str(name).encode()), int(trial)])
    x, y = rng.uniform(-jitter, jitter, 2) if jitter > 0 else (0.0, 0.0)
    return float(x), float(y), float(rng.uniform(-math.pi, math.pi))


@dataclass
class _ObjectTally:
    attempts: int = 0
    successes: int = 0
    reasons: dict = field(default_factory=dict)


def run_protocol(predict: Callable[[np.ndarray, np.ndarray], np.ndarray] | None, objects: Sequence[str], camera,
                 attempts: int = 3, grasps_per_object: int = 3, seed: int = 0, params: SimParams | None = None,
                 gripper_params=None, physics=None, images_dir: Path | None = None, progress: bool = False,
                 cache_dir: Path | None = None, planner: Callable | None = None) -> dict:
    """Run the simulated grasping protocol (module docstring) and return a JSON-ready result dict.

    ``predict(depth, rgb) -> (k, 6)`` ranked rectangles (e.g. a planar model's
    ``predict_grasps``), executed top-down (:func:`top_down_planner`); or ``planner(depth, rgb)
    -> (image, rows, poses)`` for other ways to plan (:func:`zoo.sim.ortho.ortho_planner`). Objects are resolved first (a missing URDF fails before any
    simulation). Keys: ``overall`` (``attempts``, ``successes``, ``grasp_success``,
    ``executed_attempts`` / ``executed_success`` (leaving out attempts with no grasp to execute), ``objects``,
    ``objects_grasped``, ``object_success``, ``reasons``), ``per_object`` (name -> the same
    per object), ``per_rank`` (rank -> attempts/successes/rate), ``attempts`` (one record per
    executed attempt), ``per_category`` (:func:`object_category` -> objects, objects grasped, object
    success, attempts, successes, grasp success), ``seconds``.
    """
    import tempfile

    params = (params or SimParams()).validate()
    gripper_params = (gripper_params or GripperParams()).validate()
    if int(attempts) < 1:
        raise ConfigError("attempts", f"must be >= 1, got {attempts}")
    if int(grasps_per_object) < 1:
        raise ConfigError("grasps_per_object", f"must be >= 1, got {grasps_per_object}")
    if not objects:
        raise ConfigError("objects", "needs at least one object")
    attempts, G = int(attempts), int(grasps_per_object)
    if planner is None:
        if predict is None:
            raise ValueError("run_protocol needs predict or planner")
        planner = top_down_planner(predict, camera, params, gripper_params.max_opening)
    cache = Path(cache_dir) if cache_dir is not None else Path(tempfile.mkdtemp(prefix="graspzoo-sim-"))
    specs = [resolve_object(name, cache) for name in objects]
    if images_dir is not None:
        import cv2

        from zoo.viz import draw_grasps

        images_dir = Path(images_dir)
        images_dir.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    records, tallies = [], {}
    rank_att, rank_succ = np.zeros(G, int), np.zeros(G, int)
    world = World(camera, physics or PhysicsParams())
    bar = None
    if progress:
        from rich.progress import Progress

        bar = Progress(transient=True)
        bar.start()
        task = bar.add_task("simulating grasps", total=len(specs) * attempts)
    try:
        for spec in specs:
            tally = tallies.setdefault(spec.name, _ObjectTally())
            done = np.zeros(G, bool)
            for t in range(attempts):
                x, y, yaw = object_pose_for(seed, spec.name, t, params.pose_jitter)
                world.reset()
                world.add_object(spec, x, y, yaw)
                world.settle()
                rendered_pos, rendered_orn = world.object_pose()
                depth, rgb = world.render()
                if params.depth_noise > 0:
                    rng = np.random.default_rng([int(seed), zlib.crc32(spec.name.encode()), t, 1])
                    depth = np.where(depth > 0, depth + rng.normal(0, params.depth_noise, depth.shape), 0).astype(np.float32)
                image, rows, poses = planner(depth, rgb)
                rows, poses = rows[:G], list(poses)[:G]
                if images_dir is not None:
                    safe = spec.name.replace("/", "_").replace(".urdf", "")
                    cv2.imwrite(str(images_dir / f"{safe}_t{t}.png"), draw_grasps(image, rows))
                for r in range(G):
                    if params.stop_on_success and done[r]:
                        continue
                    rec = {"object": spec.name, "trial": t, "rank": r, "object_pose": [x, y, yaw]}
                    if r >= len(poses):
                        rec.update(success=False, reason="no_grasp")
                    else:
                        pose = poses[r]
                        if isinstance(pose, str):  # the planner's reason for not executing it
                            rec.update(success=False, reason=pose, rect=rows[r].tolist())
                        elif pose is None:
                            rec.update(success=False, reason="no_depth", rect=rows[r].tolist())
                        else:
                            world.reset()  # every attempt from a fresh reset
                            world.add_object(spec, x, y, yaw)
                            world.settle()
                            pos, orn = world.object_pose()
                            out = execute_grasp(world, pose, gripper_params, params)
                            rec.update(out, grasp=pose.to_dict(),
                                       replay_error=float(max(np.abs(pos - rendered_pos).max(), np.abs(orn - rendered_orn).max())))
                    records.append(rec)
                    tally.attempts += 1
                    tally.successes += int(rec["success"])
                    tally.reasons[rec["reason"]] = tally.reasons.get(rec["reason"], 0) + 1
                    rank_att[r] += 1
                    rank_succ[r] += int(rec["success"])
                    done[r] |= rec["success"]
                if bar is not None:
                    bar.advance(task)
    finally:
        world.close()
        if bar is not None:
            bar.stop()

    per_object = {name: {"attempts": t.attempts, "successes": t.successes,
                         "grasp_success": t.successes / t.attempts if t.attempts else 0.0,
                         "grasped": t.successes > 0, "reasons": dict(sorted(t.reasons.items()))}
                  for name, t in tallies.items()}
    n_att = sum(t.attempts for t in tallies.values())
    n_succ = sum(t.successes for t in tallies.values())
    reasons: dict = {}
    for t in tallies.values():
        for k, v in t.reasons.items():
            reasons[k] = reasons.get(k, 0) + v
    grasped = sum(o["grasped"] for o in per_object.values())
    executed = sum(1 for r in records if "steps" in r)
    overall = {"attempts": n_att, "successes": n_succ, "grasp_success": n_succ / n_att if n_att else 0.0,
               "executed_attempts": executed, "executed_success": n_succ / executed if executed else 0.0,
               "objects": len(per_object), "objects_grasped": grasped,
               "object_success": grasped / len(per_object) if per_object else 0.0,
               "reasons": dict(sorted(reasons.items()))}
    per_category: dict = {}
    for name, o in per_object.items():
        c = per_category.setdefault(object_category(name), {"objects": 0, "objects_grasped": 0, "attempts": 0, "successes": 0})
        c["objects"] += 1
        c["objects_grasped"] += int(o["grasped"])
        c["attempts"] += o["attempts"]
        c["successes"] += o["successes"]
    for c in per_category.values():
        c["object_success"] = c["objects_grasped"] / c["objects"]
        c["grasp_success"] = c["successes"] / c["attempts"] if c["attempts"] else 0.0
    per_rank = {str(r + 1): {"attempts": int(rank_att[r]), "successes": int(rank_succ[r]),
                             "grasp_success": float(rank_succ[r] / rank_att[r]) if rank_att[r] else 0.0} for r in range(G)}
    return {"overall": overall, "per_object": per_object, "per_category": per_category, "per_rank": per_rank,
            "attempts": records,
            "protocol": {"attempts": attempts, "grasps_per_object": G, "seed": int(seed),
                         "execution": asdict(params), "gripper": asdict(gripper_params), "camera": camera.to_dict()},
            "seconds": time.perf_counter() - t0}


def object_category(name: str) -> str:
    """The category of an object name: the name without a trailing ``/INDEX`` (``restaurant/mug/2`` ->
    ``restaurant/mug``); names without an index are their own category."""
    head, _, tail = str(name).rpartition("/")
    return head if head and tail.isdigit() else str(name)


def category_table(result: dict) -> str:
    """Object success and total (grasp) success per category of a :func:`run_protocol` result, in Markdown."""
    lines = ["| category | objects grasped | object success | grasps | successes | total success |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, c in result["per_category"].items():
        lines.append(f"| {name} | {c['objects_grasped']}/{c['objects']} | {c['object_success']:.1%} | {c['attempts']} | "
                     f"{c['successes']} | {c['grasp_success']:.1%} |")
    ov = result["overall"]
    lines.append(f"| **all** | {ov['objects_grasped']}/{ov['objects']} | **{ov['object_success']:.1%}** | {ov['attempts']} | "
                 f"{ov['successes']} | **{ov['grasp_success']:.1%}** |")
    return "\n".join(lines) + "\n"


def markdown_table(result: dict) -> str:
    """The per-object and overall success table of a :func:`run_protocol` result, in Markdown."""
    lines = ["| object | attempts | successes | grasp success | grasped | failures |",
             "|---|---:|---:|---:|:---:|---|"]
    for name, o in result["per_object"].items():
        fails = ", ".join(f"{k} {v}" for k, v in o["reasons"].items() if k != "lifted") or "-"
        lines.append(f"| {name} | {o['attempts']} | {o['successes']} | {o['grasp_success']:.1%} | "
                     f"{'yes' if o['grasped'] else 'no'} | {fails} |")
    ov = result["overall"]
    fails = ", ".join(f"{k} {v}" for k, v in ov["reasons"].items() if k != "lifted") or "-"
    lines.append(f"| **all** | {ov['attempts']} | {ov['successes']} | **{ov['grasp_success']:.1%}** | "
                 f"**{ov['objects_grasped']}/{ov['objects']} = {ov['object_success']:.1%}** | {fails} |")
    return "\n".join(lines) + "\n"
