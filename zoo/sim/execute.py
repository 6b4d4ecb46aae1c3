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
grasps_per_object-1`` is executed on that pose from the settled scene (:func:`run_trial`: restored
with PyBullet's ``restoreState``, or with ``trial_path="rebuild"`` rebuilt and settled again; the
pose before the grasp is checked against the rendered one, ``replay_error``). With ``stop_on_success``
(off by default) a rank is not tried again once it succeeded. A pose on which the model
returns fewer than ``r + 1`` grasps counts a failed attempt of reason ``no_grasp``.

The metrics (:func:`run_protocol`'s ``overall``), over ``poses = objects x attempts``:

- **top-1 success** (the headline, as GG-CNN and GR-ConvNet report it): poses whose best-ranked
  grasp, executed once, lifted the object / poses. Undefined (``None``) with ``stop_on_success``,
  which skips rank 1 on later poses;
- **no grasp**: poses on which the model offered no grasp at all (nothing above its threshold) /
  poses, reported on its own: such a pose fails top-1 and is counted here, so the top-1 success of
  the poses with a grasp is ``top1_successes / (poses - no_grasp_poses)``;
- **objects lifted within N tries** (the thesis's object success, N = ``attempts x
  grasps_per_object``): objects lifted at least once / objects;
- **total success** (the thesis's): successful tries / tries, a missing rank counting a failed try.
"""
from __future__ import annotations

import math
import tempfile
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from zoo.errors import ConfigError
from zoo.sim.gripper import Gripper, GripperParams
from zoo.sim.world import PhysicsParams, World, resolve_object
from zoo.viz import draw_grasps

__all__ = [
    "GraspPose",
    "SimParams",
    "pixel_to_world",
    "world_to_pixel",
    "rect_to_grasp_pose",
    "rects_to_grasp_poses",
    "grasp_pose_to_rect",
    "object_pose_for",
    "top_down_planner",
    "execute_grasp",
    "shake",
    "free_distance",
    "run_trial",
    "TRIAL_PATHS",
    "run_protocol",
    "markdown_table",
    "category_table",
    "summary_line",
    "REPORTS",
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
    r = np.asarray(rect, np.float64).reshape(-1)
    return rects_to_grasp_poses(r[None], depth, camera, grasp_depth, table_clearance, max_opening, window)[0]


def rects_to_grasp_poses(rects, depth: np.ndarray, camera, grasp_depth: float = 0.025, table_clearance: float = 0.004,
                         max_opening: float = math.inf, window: int = 5) -> list[GraspPose | None]:
    """:func:`rect_to_grasp_pose` of each row of ``rects`` ``(k, 5+)``, reading ``depth`` once."""
    from zoo.planar.decode import grasps_to_metric  # local: light entry point (import zoo.sim loads no Lightning)

    rows = np.asarray(rects, np.float64)
    rows = rows.reshape(-1, rows.shape[-1] if rows.size else 5)
    out: list[GraspPose | None] = []
    for r, metric in zip(rows, grasps_to_metric(rows, depth, camera.fx, camera.fy, camera.cx, camera.cy, window=window)):
        if not np.isfinite(metric[:6]).all():
            out.append(None)
            continue
        X, Y, Z, angle, width_m, jaw_m = metric[:6]
        surface_z = camera.z - Z
        tip_z = max(surface_z - grasp_depth, table_clearance)
        centre = (camera.x + X, camera.y - Y, tip_z)
        quality = float(r[5]) if r.size > 5 else float("nan")
        out.append(GraspPose(position=tuple(float(c) for c in centre), yaw=float(angle),
                             opening=float(min(width_m, max_opening)), width=float(width_m), jaw=float(jaw_m),
                             surface_z=float(surface_z), quality=quality, rect=tuple(float(x) for x in r[:6]),
                             clipped=bool(width_m > max_opening)))
    return out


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
TRIAL_PATHS = ("restore", "rebuild")  # run_trial: the settled scene restored, or rebuilt and settled again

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
    0.001). ``stop_on_success`` (false): a grasp rank is not tried again after a success (then the
    top-1 success per pose is undefined).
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
    stop_on_success: bool = False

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


def execute_grasp(world, pose: GraspPose, gripper_params, params: SimParams, early_exit: bool = False,
                  after_lift: Callable | None = None, gripper: Gripper | None = None) -> dict:
    """Run one grasp on the object in ``world`` (already placed and settled); returns the outcome.

    ``{"success", "reason", "object_bottom", "close": {...}, "descent_error", "steps"}``; reasons:
    ``lifted``, ``missed`` (closing met nothing), ``dropped`` (touched or squeezed, not held) and
    ``blocked`` (the fingers stopped more than 1 cm above the grasp depth, e.g. on the object).

    ``after_lift(world, gripper, top) -> steps`` (e.g. :func:`shake`) runs after the lift and the
    hold when the object is then at least ``success_height`` up (``top`` the lifted TCP position),
    before the final check of the object's height; an object it loses is reason ``shaken_off``.

    With ``early_exit`` the steps that decide nothing are skipped (:class:`_Watch`): the hover at
    the pre-grasp pose; the free flight of the descent once the gripper moves steadily, up to
    ``clearance`` from the object's and the table's bounding boxes or, measured by distances, ``gap``
    from the object; the dwell of a gripper held still where it presses; the free closing of the
    fingers, and the rest of a close whose free fingers can only run to shut; the lift's start while
    the gripper is held still where it pressed; the steady carrying of a held object clear of the
    table; and the rest of the lift and hold once the outcome is decided (the object below
    ``success_height``, out of the gripper's reach and unable to rise to it; or, without
    ``after_lift``, carried: off the table, in both fingers and riding with the gripper once the
    lift's speed-up is over, which then counts as lifted; or held still in the stopped gripper, well
    above ``success_height``). ``steps`` counts the steps simulated; ``decided`` says which verdict
    ended the lift early (``"carried"``, ``"held"``, ``"lost"``; ``None``: every step ran), and
    ``object_bottom`` is then the object's height at that moment. ``gripper``: a loaded
    :class:`~zoo.sim.gripper.Gripper` to place (:meth:`~zoo.sim.gripper.Gripper.place`) and park
    afterwards instead of loading one and removing it.
    """
    body = world.object_id
    goal = np.array(pose.position)
    rot = pose.matrix()
    back = rot[:, 2]  # away from the object, against the approach
    orientation = pose.yaw if pose.rotation is None else _quaternion(rot)
    start = goal + back * params.approach_height
    if gripper is not None:  # a loaded gripper (parked in the restored scene) put at the pre-grasp pose
        g = gripper.place(gripper_params, start, orientation, pose.opening)
    else:
        g = Gripper(world, gripper_params, start, orientation, pose.opening)
    watch = _Watch(world, g, body, params, carry=after_lift is None, back=back) if early_exit else None
    steps = 0 if watch is not None and watch.object_at_rest() else g.move_to(start, gripper_params.approach_speed)
    steps += g.move_to(goal, gripper_params.approach_speed, monitor=watch.descent if watch else None)
    descent_error = float(np.dot(g.tcp() - goal, back))
    if watch is not None:
        watch.limit_steps = int(params.close_time / world.physics.time_step)
    close = g.close(body, params.close_time, monitor=watch.closing if watch else None)
    steps += close["steps"] - close["leapt"]
    touched = max(close["forces"]) > 0 or g.touches(body)
    hold = int(round(params.hold_time / world.physics.time_step))
    lift_goal = goal + [0.0, 0.0, params.lift_height]
    if watch is not None:
        watch.reset()
        steps += g.move_to(lift_goal, gripper_params.lift_speed, monitor=watch.lift, carry=(body,))
        for _ in range(0 if watch.decided else hold):
            world.step(1)
            steps += 1
            if watch.hold() == "stop":
                break
    else:
        steps += g.move_to(lift_goal, gripper_params.lift_speed)
        world.step(hold)
        steps += hold
    bottom = world.object_bottom()
    carried = watch is not None and watch.carried  # decided held on the way up (no after_lift)
    held = carried or bottom >= params.success_height
    if after_lift is not None and held:
        steps += int(after_lift(world, g, lift_goal))
        bottom = world.object_bottom()
    success = carried or bottom >= params.success_height
    if success:
        reason = "lifted"
    elif held:
        reason = "shaken_off"
    elif descent_error > 0.01:
        reason = "blocked"
    elif touched or close["reason"] == "contact":
        reason = "dropped"
    else:
        reason = "missed"
    if gripper is not None:
        g.park()
    else:
        g.remove()
    return {"success": bool(success), "reason": reason, "object_bottom": bottom, "descent_error": descent_error,
            "close": {"reason": close["reason"], "opening": close["opening"], "forces": list(close["forces"])},
            "steps": steps, "decided": watch.verdict if watch is not None else None}


def shake(distance: float, cycles: int = 1, speed: float = 0.5, rest_time: float = 0.25) -> Callable:
    """An ``after_lift`` of :func:`execute_grasp`: the lifted gripper moves ``distance`` metres to +x,
    -x and back, then to +y, -y and back, ``cycles`` times at ``speed`` m/s, then stays still for
    ``rest_time`` seconds; returns the steps simulated."""

    def after_lift(world, gripper, top) -> int:
        top = np.asarray(top, np.float64)
        steps = 0
        for _ in range(int(cycles)):
            for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
                for sign in (1.0, -1.0):
                    steps += gripper.move_to(top + sign * float(distance) * np.array(axis), speed, dwell_steps=0)
                steps += gripper.move_to(top, speed, dwell_steps=0)
        rest = int(round(float(rest_time) / world.physics.time_step))
        world.step(rest)
        return steps + rest

    return after_lift


def free_distance(lo, hi, direction, obstacles) -> float:
    """How far the box ``[lo, hi]`` can move along the unit ``direction`` before it overlaps one of
    the boxes ``obstacles`` (``(lo, hi)`` pairs; infinite bounds allowed); ``inf`` if never."""
    lo, hi, u = (np.asarray(a, np.float64) for a in (lo, hi, direction))
    first = math.inf
    for olo, ohi in obstacles:
        olo, ohi = np.asarray(olo, np.float64), np.asarray(ohi, np.float64)
        enter, leave = 0.0, math.inf
        for i in range(3):
            if u[i] == 0.0:
                if not (lo[i] < ohi[i] and hi[i] > olo[i]):
                    enter, leave = math.inf, -math.inf
                    break
                continue
            a, b = (olo[i] - hi[i]) / u[i], (ohi[i] - lo[i]) / u[i]
            enter, leave = max(enter, min(a, b)), min(leave, max(a, b))
        if enter < leave:
            first = min(first, enter)
    return first


class _Watch:
    """The checks behind ``execute_grasp(early_exit=True)``, after every ``every``-th physics step
    (each check costs a few PyBullet queries).

    Hover and descent are skipped only while the object lies at rest (:meth:`object_at_rest`; an
    object still rocking after the settle moves on while the gripper hovers). Descent: after
    ``run_in`` steps of the line the gripper and its target leap along the line, velocities and
    lag kept, to where the gripper's bounding box comes within ``clearance`` of the object's or the
    table's (an analytic bound from the boxes, :func:`free_distance`), or further where
    ``getClosestPoints`` distances allow (:meth:`_advance`: conservative advancement, keeping ``gap``
    from the object, never past the table's bound); the dwell at the goal ends once the gripper rests
    more than ``press_lead`` above its target (held up by what it presses) with the object at rest.

    Close (:meth:`closing`): with the object and the gripper's base slow (``slow_speed``,
    ``slow_spin``), fingers closing freely at the drive's speed slide on to ``gap`` from the object;
    when every closing finger has a free way to shut and the others rest pressing, the close ends
    as the full close would (``stalled`` or ``closed``) with the free fingers put at their stop.

    Lift: while the gripper and the object are slow and the target lies more than ``press_lead``
    below the gripper (it stopped above its goal, pressing), the target moves on to ``press_lead``
    below it at once (the press is at full force either way). Without ``after_lift``, the lift stops,
    carried, once the object's bottom is ``lifted_off`` above the table, the gripper rises at
    ``cruise`` of the lift speed or more (the speed-up, the largest load on the grasp, is over) and
    both fingers press the object, which rises with the gripper within ``slip_speed``, for
    ``patience`` checks: in every trial of ``benchmarks/sim_trials.py`` (seeds 0 and 1) run with
    every step, an object so carried was still held at the end. Otherwise it leaps once over the
    carrying of a held object (both fingers on it, its bounding box more than ``clearance`` above
    the table, moving with the gripper within ``held_speed`` / ``held_spin``, for ``patience``
    checks), velocities kept, keeping the last ``tail`` steps of the line. Lift and hold stop,
    failed, once the object's bottom is below ``success_height``, nothing of the gripper lies
    within ``reach`` of it and its upward speed cannot carry it to ``success_height``; the hold
    stops, lifted, once the stopped gripper is nearly still (below ``stop_speed``, ``still_spin``)
    with both fingers on the object, the object moving with it and its bottom more than ``margin``
    above ``success_height``, for ``patience`` checks.
    """

    stop_speed, rest_speed, still_spin, patience, every = 1e-2, 1e-3, 1e-2, 2, 2
    held_speed, held_spin = 5e-3, 5e-2
    clearance, reach, tail, margin, run_in = 0.01, 0.003, 4, 0.02, 24
    cruise, slip_speed, press_lead, lifted_off = 0.9, 0.05, 0.01, 0.005
    slow_speed, slow_spin = 5e-3, 5e-2
    probe, probes, gap, close_run_in, close_every, close_floor, tail_room = 0.1, 8, 0.003, 3, 4, 0.006, 120

    def __init__(self, world, gripper, body: int, params: SimParams, carry: bool = True, back=None):
        self.world, self.p, self.g, self.body, self.params = world, world.p, gripper, body, params
        self.pb, self.client = world.pb, world.client
        self.dt = world.physics.time_step
        self.gravity = world.physics.gravity
        self.carry = bool(carry)
        self.back = np.array([0.0, 0.0, 1.0]) if back is None else np.asarray(back, np.float64)  # against the approach
        self.carried, self.verdict = False, None
        self.reset()

    def reset(self) -> None:
        self.count, self.calls, self.leapt, self.decided, self.last = 0, 0, False, False, None
        self.carry_count, self.pressed_leapt, self._press_leap = 0, False, 0

    def _due(self) -> bool:
        self.calls += 1
        return self.calls % self.every == 0

    def _streak(self, ok: bool) -> bool:
        self.count = self.count + 1 if ok else 0
        return self.count >= self.patience

    def descent(self, k: int, n: int):
        if k >= n:  # the dwell at the goal: over once the gripper is held still where it presses
            return "stop" if self._held_up() else None
        if k == self.run_in - 1:
            self.last = self.g.target.copy()  # for the length of a step of the line
        if k != self.run_in or k >= n or self.last is None or not self.object_at_rest():
            return None
        p, gb, c = self.p, self.g.body, self.clearance
        step = float(np.linalg.norm(self.g.target - self.last))
        if step <= 0.0:
            return None
        boxes = [p.getAABB(gb, link) for link in (-1, *self.g.fingers)]
        lo, hi = np.min([b[0] for b in boxes], 0), np.max([b[1] for b in boxes], 0)
        olo, ohi = (np.asarray(v) for v in p.getAABB(self.body))
        table = ((-math.inf, -math.inf, -math.inf), (math.inf, math.inf, c))
        u = (self.g.target - self.last) / step
        free = free_distance(lo, hi, u, [(olo - c, ohi + c), table])
        leap = int(free / step) - 1 if math.isfinite(free) else n
        room = free_distance(lo, hi, u, [table])  # the table alone bounds every leap
        cap = min(n - k - 1, int(room / step) - 1 if math.isfinite(room) else n)
        return max(leap, self._advance(u, step, cap)) if leap < cap else leap

    def _advance(self, u, step: float, cap: int) -> int:
        """Line steps (at most ``cap``) the gripper can move along ``u`` keeping ``clearance`` from the
        object, by conservative advancement: nothing of the gripper lies nearer the object than the
        distance ``getClosestPoints`` measures, so a move shorter than that distance less ``clearance``
        touches nothing; the gripper is moved so far, measured again, up to ``probes`` times, and put back."""
        p, gb = self.p, self.g.body
        pos0, orn = p.getBasePositionAndOrientation(gb)
        lin, ang = p.getBaseVelocity(gb)
        total = 0
        for _ in range(self.probes):
            pts = p.getClosestPoints(gb, self.body, self.probe)
            d = min((c[8] for c in pts), default=self.probe)
            m = min(int((d - self.gap) / step), cap - total)
            if m < 1:
                break
            total += m
            if total >= cap:
                break
            p.resetBasePositionAndOrientation(gb, (np.asarray(pos0) + u * (step * total)).tolist(), orn)
        if total:
            p.resetBasePositionAndOrientation(gb, pos0, orn)
            p.resetBaseVelocity(gb, lin, ang)
        return total

    def closing(self, steps: int):
        """The close's leaps, checked every ``close_every`` steps from ``close_run_in`` while the object and
        the gripper's base are at rest and each finger either closes at the drive's speed or rests.

        A closing finger whose whole way to shut is free (no point of the object within its joint value
        plus ``gap``, nor of the table) runs there; when every closing finger's way is free and a
        resting finger presses the object or the table, the close is decided: ``"stalled"`` (or
        ``"closed"`` when the resting fingers leave the opening shut), as the full close would end
        once the free fingers reach their stop. Otherwise the closing fingers slide on by as many
        steps as keep each ``gap`` from the object and its joint value above ``close_floor`` (where
        the drive still runs at full speed).
        """
        if steps < self.close_run_in or (steps - self.close_run_in) % self.close_every:
            return None
        pb, client, g = self.pb, self.client, self.g
        if not (self._slow(self.body) and self._slow(g.body)):
            return None
        speed, step = g.params.finger_speed, g.params.finger_speed * self.dt
        states = pb.getJointStates(g.body, g.fingers, physicsClientId=client)
        moving, resting = [], []
        for j, (q, v) in zip(g.fingers, (st[:2] for st in states)):
            if abs(v + speed) <= 1e-3 * speed:
                moving.append((j, q, v))
            elif abs(v) <= self.slow_speed:
                resting.append((j, q))
            else:
                return None  # speeding up or slowing down
        if not moving:
            return None
        left = self.limit_steps - steps
        free, leaps = True, []
        for j, q, v in moving:
            room, shut = self._finger_room(j, q, v)
            low = pb.getAABB(g.body, j, physicsClientId=client)[0][2]  # the table: its top at z = 0
            drop = q * abs(self._closing_axis_z())
            free = free and shut and low - drop > self.gap and q / step + self.tail_room < left
            leaps.append(min(int(room / step), int((q - self.close_floor) / step)))
        if free and resting:
            presses = {c[3] for c in pb.getContactPoints(bodyA=g.body, physicsClientId=client) if c[9] > 0}
            if all(j in presses for j, _ in resting):
                return "closed" if sum(q for _, q in resting) <= 1e-3 else "stalled"
        return max(0, min(leaps))

    def _finger_room(self, j: int, q: float, v: float) -> tuple[float, bool]:
        """``(room, shut)``: how far finger ``j`` (joint value ``q``, speed ``v``) closes before coming
        within ``gap`` of the object, and whether that is all the way to shut; by conservative advancement
        along its joint (the finger is moved there to measure, ``probes`` times at most, and put back)."""
        pb, client, gb = self.pb, self.client, self.g.body
        room, shut = 0.0, False
        for _ in range(self.probes):
            pts = pb.getClosestPoints(gb, self.body, self.probe, linkIndexA=j, physicsClientId=client)
            free = min((c[8] for c in pts), default=self.probe) - self.gap
            if free <= 0.0:
                break
            room += free
            if room >= q:
                room, shut = q, True
                break
            pb.resetJointState(gb, j, q - room, targetVelocity=v, physicsClientId=client)
        if room > 0.0:
            pb.resetJointState(gb, j, q, targetVelocity=v, physicsClientId=client)
        return room, shut

    def _slow(self, body: int) -> bool:
        lin, ang = self.pb.getBaseVelocity(body, physicsClientId=self.client)
        return max(map(abs, lin)) < self.slow_speed and max(map(abs, ang)) < self.slow_spin

    def _closing_axis_z(self) -> float:
        """The world z component of the gripper's closing axis (its local x): 0 for a top-down grasp."""
        orn = self.pb.getBasePositionAndOrientation(self.g.body, physicsClientId=self.client)[1]
        return self.pb.getMatrixFromQuaternion(orn)[6]

    def object_at_rest(self) -> bool:
        """The object lies still (below ``rest_speed`` / ``still_spin``): steps skipped while the gripper
        is away from it change nothing of it."""
        lin, ang = self.pb.getBaseVelocity(self.body, physicsClientId=self.client)
        return max(map(abs, lin)) < self.rest_speed and max(map(abs, ang)) < self.still_spin

    def _contacts(self) -> tuple[float, float, bool]:
        """``(left, right, near)``: each finger's summed normal force on the object (as
        :meth:`Gripper.finger_forces`) and whether a contact point of the gripper lies within ``reach``."""
        left = right = 0.0
        near = False
        for c in self.pb.getContactPoints(bodyA=self.g.body, bodyB=self.body, physicsClientId=self.client):
            if c[3] == 0:
                left += c[9]
            elif c[3] == 1:
                right += c[9]
            near = near or c[8] <= self.reach
        return left, right, near

    def _lost(self, lin, bottom, near: bool) -> bool:
        """Failed for good: below success_height, out of reach, not rising fast enough to get there."""
        h = self.params.success_height
        rise = max(float(lin[2]), 0.0) ** 2 / (2 * self.gravity)
        return (bottom + rise < h and not near
                and not self.pb.getClosestPoints(self.g.body, self.body, self.reach, physicsClientId=self.client))

    def _held(self, lin, ang, glin, forces) -> bool:
        fl, fr = forces
        return (fl > 0 and fr > 0 and max(abs(a - b) for a, b in zip(lin, glin)) < self.held_speed
                and max(map(abs, ang)) < self.held_spin)

    def _held_up(self) -> bool:
        """The gripper rests more than ``press_lead`` above its target (it presses on something with
        all its force) and the object rests too: further steps change nothing."""
        g = self.g
        tcp = self.pb.getBasePositionAndOrientation(g.body, physicsClientId=self.client)[0]
        return (float(np.dot(np.asarray(tcp) - g.target, self.back)) > self.press_lead
                and self._slow(g.body) and self._slow(self.body))

    def _pressing(self, k: int, n: int) -> bool:
        """The lift starts below a gripper held still where it pressed (it stopped above its goal): while
        the gripper and the object rest and the target lies more than ``press_lead`` below the gripper,
        the gripper presses with all its force wherever the target is, so the target moves on to
        ``press_lead`` below it in one go (``_press_leap`` line steps, once)."""
        pb, client, g = self.pb, self.client, self.g
        if not (self._slow(self.body) and self._slow(g.body)):
            return False
        tcp = pb.getBasePositionAndOrientation(g.body, physicsClientId=client)[0]
        lead = tcp[2] - g.target[2]  # the lift runs along +z
        step = self.g.params.lift_speed * self.dt
        m = int((lead - self.press_lead) / step)
        if m < 1:
            return False
        self._press_leap, self.pressed_leapt = m, True
        return True

    def _rests(self, body: int) -> bool:
        lin, ang = self.pb.getBaseVelocity(body, physicsClientId=self.client)
        return max(map(abs, lin)) < self.rest_speed and max(map(abs, ang)) < self.still_spin

    def _carrying(self, lin, glin, forces) -> bool:
        """The lift's speed-up is over (the gripper rises at ``cruise`` of ``lift_speed`` or more), both
        fingers press the object and it rises with the gripper (within ``slip_speed``)."""
        fl, fr = forces
        return (glin[2] >= self.cruise * self.g.params.lift_speed and fl > 0 and fr > 0
                and max(abs(a - b) for a, b in zip(lin, glin)) < self.slip_speed)

    def lift(self, k: int, n: int):
        if not self._due():
            return None
        pb, client = self.pb, self.client
        lin, ang = pb.getBaseVelocity(self.body, physicsClientId=client)
        bottom = float(pb.getAABB(self.body, physicsClientId=client)[0][2])
        fl, fr, near = self._contacts()
        if self._lost(lin, bottom, near):
            self.decided, self.verdict = True, "lost"
            return "stop"
        glin, gang = pb.getBaseVelocity(self.g.body, physicsClientId=client)
        if self.carry and k < n and bottom >= self.lifted_off:
            self.carry_count = self.carry_count + 1 if self._carrying(lin, glin, (fl, fr)) else 0
            if self.carry_count >= self.patience:
                self.decided, self.carried, self.verdict = True, True, "carried"
                return "stop"
        if k < n and not self.pressed_leapt and self._pressing(k, n):
            return ("target", self._press_leap)
        if k >= n:  # the target has stopped: the dwell, then the hold
            still = (max(map(abs, glin)) < self.stop_speed and max(map(abs, gang)) < self.still_spin
                     and bottom > self.params.success_height + self.margin and self._held(lin, ang, glin, (fl, fr)))
            if self._streak(still):
                self.decided, self.verdict = True, "held"
                return "stop"
            return None
        if self.leapt or k >= n - self.tail - 1:
            return None
        if self._streak(bottom > self.clearance and self._held(lin, ang, glin, (fl, fr))):
            self.count, self.leapt = 0, True
            return n - k - self.tail
        return None

    def hold(self):
        return self.lift(1, 1)


def run_trial(world, snapshot, pose: GraspPose, gripper_params, params: SimParams, trial_path: str = "restore",
              after_lift: Callable | None = None) -> dict:
    """One grasp attempt on the settled scene of ``snapshot`` (:meth:`zoo.sim.world.World.drop`):
    :func:`execute_grasp`'s outcome plus ``replay_error``, the largest difference between the object's
    pose before the grasp and its settled pose.

    ``trial_path="restore"`` brings the settled scene back (:meth:`~zoo.sim.world.World.restore`) with
    one gripper kept parked in it (:meth:`~zoo.sim.world.World.kept`: loaded on the first attempt of a
    pose, placed and parked again on each) and executes with ``early_exit``; ``"rebuild"`` (the original path) rebuilds the scene and settles it
    again, then executes every step (the rebuilt scene replaces the snapshot's: it cannot be restored
    after a rebuild, while further rebuild trials of it can run). ``after_lift``: see :func:`execute_grasp`.
    """
    gripper = None
    if trial_path == "restore":
        world.restore(snapshot)
        gripper = world.kept(lambda: Gripper(world, gripper_params, Gripper.PARK, 0.0, 0.0))
    elif trial_path == "rebuild":
        world.reset()
        world.place_and_settle(snapshot.spec, snapshot.x, snapshot.y, snapshot.yaw, snapshot.drop_orientation,
                               snapshot.clearance, snapshot.max_settle_steps)
    else:
        raise ConfigError("trial_path", f"must be one of {', '.join(TRIAL_PATHS)}, got {trial_path!r}")
    pos, orn = world.object_pose()
    out = execute_grasp(world, pose, gripper_params, params, early_exit=trial_path == "restore", after_lift=after_lift,
                        gripper=gripper)
    out["replay_error"] = float(max(np.abs(pos - np.asarray(snapshot.position)).max(),
                                    np.abs(orn - np.asarray(snapshot.orientation)).max()))
    return out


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
    poses: int = 0
    top1_successes: int = 0
    top1_tried: int = 0
    no_grasp_poses: int = 0

    def summary(self, tries: int) -> dict:
        """The per-object metrics (module docstring); ``tries`` = attempts x grasps_per_object."""
        top1 = self.top1_successes / self.poses if self.poses and self.top1_tried == self.poses else None
        return {"poses": self.poses, "top1_successes": self.top1_successes, "top1_success": top1,
                "no_grasp_poses": self.no_grasp_poses, "no_grasp_rate": self.no_grasp_poses / self.poses if self.poses else 0.0,
                "tries": tries, "lifted_within_tries": self.successes > 0,
                "attempts": self.attempts, "successes": self.successes,
                "total_success": self.successes / self.attempts if self.attempts else 0.0,
                "grasp_success": self.successes / self.attempts if self.attempts else 0.0,
                "grasped": self.successes > 0, "reasons": dict(sorted(self.reasons.items()))}


def run_protocol(predict: Callable[[np.ndarray, np.ndarray], np.ndarray] | None, objects: Sequence[str], camera,
                 attempts: int = 3, grasps_per_object: int = 3, seed: int = 0, params: SimParams | None = None,
                 gripper_params=None, physics=None, images_dir: Path | None = None, progress: bool = False,
                 cache_dir: Path | None = None, planner: Callable | None = None, trial_path: str = "restore",
                 on_object: Callable[[dict], None] | None = None) -> dict:
    """Run the simulated grasping protocol (module docstring) and return a JSON-ready result dict.

    ``predict(depth, rgb) -> (k, 6)`` ranked rectangles (e.g. a planar model's
    ``predict_grasps``), executed top-down (:func:`top_down_planner`); or ``planner(depth, rgb)
    -> (image, rows, poses)`` for other ways to plan (:func:`zoo.sim.ortho.ortho_planner`). Objects are resolved first (a missing URDF fails before any
    simulation). Keys: ``overall`` (the metrics of the module docstring: ``poses``, ``top1_successes``,
    ``top1_success`` (the headline), ``no_grasp_poses``, ``no_grasp_rate``, ``top1_success_with_grasp``,
    ``tries_per_object``, ``objects``, ``objects_grasped`` / ``object_success`` (lifted within
    ``tries_per_object`` tries), ``attempts`` (tries), ``successes``, ``total_success`` (= ``grasp_success``, the
    older name), ``executed_attempts`` / ``executed_success`` (leaving out tries with no grasp to execute),
    ``reasons``), ``per_object`` (name -> the same per object), ``per_rank`` (rank -> attempts/successes/rate), ``attempts`` (one record per
    executed attempt), ``per_category`` (:func:`object_category` -> objects, objects grasped, object
    success, attempts, successes, grasp success), ``seconds``. ``trial_path`` (:func:`run_trial`):
    ``restore`` (the settled scene restored before each grasp) or ``rebuild`` (rebuilt and settled again).
    ``on_object(record)`` is called as each object finishes, with ``{"object", **its per_object
    metrics, "attempts_records": its tries}`` (``zoo simulate`` appends it to ``sim_objects.jsonl``, so an
    interrupted run keeps the finished objects).
    """
    params = (params or SimParams()).validate()
    gripper_params = (gripper_params or GripperParams()).validate()
    if int(attempts) < 1:
        raise ConfigError("attempts", f"must be >= 1, got {attempts}")
    if int(grasps_per_object) < 1:
        raise ConfigError("grasps_per_object", f"must be >= 1, got {grasps_per_object}")
    if not objects:
        raise ConfigError("objects", "needs at least one object")
    if trial_path not in TRIAL_PATHS:
        raise ConfigError("trial_path", f"must be one of {', '.join(TRIAL_PATHS)}, got {trial_path!r}")
    attempts, G = int(attempts), int(grasps_per_object)
    if planner is None:
        if predict is None:
            raise ValueError("run_protocol needs predict or planner")
        planner = top_down_planner(predict, camera, params, gripper_params.max_opening)
    cache = Path(cache_dir) if cache_dir is not None else Path(tempfile.mkdtemp(prefix="graspzoo-sim-"))
    specs = [resolve_object(name, cache) for name in objects]
    if images_dir is not None:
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
            first_record = len(records)
            done = np.zeros(G, bool)
            for t in range(attempts):
                x, y, yaw = object_pose_for(seed, spec.name, t, params.pose_jitter)
                snap = world.drop(spec, x, y, yaw)  # settled once per pose, rendered once
                depth, rgb = world.render()
                if params.depth_noise > 0:
                    rng = np.random.default_rng([int(seed), zlib.crc32(spec.name.encode()), t, 1])
                    depth = np.where(depth > 0, depth + rng.normal(0, params.depth_noise, depth.shape), 0).astype(np.float32)
                image, rows, poses = planner(depth, rgb)
                rows, poses = rows[:G], list(poses)[:G]
                tally.poses += 1
                tally.no_grasp_poses += int(len(poses) == 0)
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
                            out = run_trial(world, snap, pose, gripper_params, params, trial_path)
                            rec.update(out, grasp=pose.to_dict())
                    records.append(rec)
                    tally.attempts += 1
                    tally.successes += int(rec["success"])
                    tally.reasons[rec["reason"]] = tally.reasons.get(rec["reason"], 0) + 1
                    rank_att[r] += 1
                    rank_succ[r] += int(rec["success"])
                    done[r] |= rec["success"]
                    if r == 0:
                        tally.top1_tried += 1
                        tally.top1_successes += int(rec["success"])
                if bar is not None:
                    bar.advance(task)
            if on_object is not None:
                on_object({"object": spec.name, **tally.summary(attempts * G), "attempts_records": records[first_record:]})
    finally:
        world.close()
        if bar is not None:
            bar.stop()

    per_object = {name: t.summary(attempts * G) for name, t in tallies.items()}
    n_att = sum(t.attempts for t in tallies.values())
    n_succ = sum(t.successes for t in tallies.values())
    reasons: dict = {}
    for t in tallies.values():
        for k, v in t.reasons.items():
            reasons[k] = reasons.get(k, 0) + v
    grasped = sum(o["grasped"] for o in per_object.values())
    executed = sum(1 for r in records if "steps" in r)
    poses = sum(t.poses for t in tallies.values())
    top1 = sum(t.top1_successes for t in tallies.values())
    no_grasp = sum(t.no_grasp_poses for t in tallies.values())
    measured = all(t.top1_tried == t.poses for t in tallies.values())
    overall = {"poses": poses, "top1_successes": top1, "top1_success": top1 / poses if poses and measured else None,
               "no_grasp_poses": no_grasp, "no_grasp_rate": no_grasp / poses if poses else 0.0,
               "top1_success_with_grasp": top1 / (poses - no_grasp) if poses > no_grasp and measured else None,
               "tries_per_object": attempts * G,
               "attempts": n_att, "successes": n_succ, "total_success": n_succ / n_att if n_att else 0.0,
               "grasp_success": n_succ / n_att if n_att else 0.0,
               "executed_attempts": executed, "executed_success": n_succ / executed if executed else 0.0,
               "objects": len(per_object), "objects_grasped": grasped,
               "object_success": grasped / len(per_object) if per_object else 0.0,
               "reasons": dict(sorted(reasons.items()))}
    per_category: dict = {}
    for name, o in per_object.items():
        c = per_category.setdefault(object_category(name), {"objects": 0, "objects_grasped": 0, "attempts": 0, "successes": 0,
                                                            "poses": 0, "top1_successes": 0})
        c["objects"] += 1
        c["poses"] += o["poses"]
        c["top1_successes"] += o["top1_successes"]
        c["objects_grasped"] += int(o["grasped"])
        c["attempts"] += o["attempts"]
        c["successes"] += o["successes"]
    for c in per_category.values():
        c["object_success"] = c["objects_grasped"] / c["objects"]
        c["grasp_success"] = c["total_success"] = c["successes"] / c["attempts"] if c["attempts"] else 0.0
        c["top1_success"] = c["top1_successes"] / c["poses"] if c["poses"] and measured else None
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


REPORTS = ("top1", "thesis")  # markdown_table / category_table / summary_line: which metrics lead


def _rate(k, n, value=None) -> str:
    """``k/n = p%`` (``value`` the rate; ``-`` where it is undefined)."""
    if value is None and n:
        value = k / n
    return f"{k}/{n} = {value:.1%}" if n and value is not None else "-"


def _top1(o: dict) -> str:
    return _rate(o["top1_successes"], o["poses"], o["top1_success"]) if o["top1_success"] is not None else \
        "- (stop_on_success)"


def _check_report(report: str) -> None:
    if report not in REPORTS:
        raise ConfigError("report", f"must be one of {', '.join(REPORTS)}, got {report!r}")


def category_table(result: dict, report: str = "top1") -> str:
    """Per category of a :func:`run_protocol` result, in Markdown: ``report="top1"`` top-1 success per pose
    first, then the objects lifted within N tries and total success; ``"thesis"`` the thesis's object success
    and total success only."""
    _check_report(report)
    n = result["overall"]["tries_per_object"]
    if report == "thesis":
        lines = ["| category | objects grasped | object success | grasps | successes | total success |",
                 "|---|---:|---:|---:|---:|---:|"]
    else:
        lines = [f"| category | top-1 success | objects lifted within {n} tries | total success |", "|---|---:|---:|---:|"]
    rows = list(result["per_category"].items()) + [("**all**", result["overall"])]
    for name, c in rows:
        bold = (lambda x: f"**{x}**") if name == "**all**" else (lambda x: x)
        if report == "thesis":
            obj, total = f"{c['object_success']:.1%}", f"{c['total_success']:.1%}"
            lines.append(f"| {name} | {c['objects_grasped']}/{c['objects']} | {bold(obj)} | {c['attempts']} | "
                         f"{c['successes']} | {bold(total)} |")
        else:
            top1 = _rate(c["top1_successes"], c["poses"], c["top1_success"])
            lines.append(f"| {name} | {bold(top1)} | {_rate(c['objects_grasped'], c['objects'])} | "
                         f"{_rate(c['successes'], c['attempts'])} |")
    return "\n".join(lines) + "\n"


def markdown_table(result: dict, report: str = "top1") -> str:
    """The per-object and overall table of a :func:`run_protocol` result, in Markdown.

    ``report="top1"``: top-1 success per pose, the poses with no grasp, lifted within N tries, the tries and
    their failures; ``"thesis"``: the thesis's grasps, total success and object success (lifted at least once)."""
    _check_report(report)
    ov = result["overall"]
    n = ov["tries_per_object"]
    if report == "thesis":
        lines = ["| object | grasps | successes | total success | grasped | failures |", "|---|---:|---:|---:|:---:|---|"]
    else:
        lines = [f"| object | poses | top-1 success | no grasp | lifted within {n} tries | tries | successes | failures |",
                 "|---|---:|---:|---:|:---:|---:|---:|---|"]
    for name, o in list(result["per_object"].items()) + [("**all**", ov)]:
        total = name == "**all**"
        fails = ", ".join(f"{k} {v}" for k, v in o["reasons"].items() if k != "lifted") or "-"
        if report == "thesis":
            grasped = f"**{ov['objects_grasped']}/{ov['objects']} = {ov['object_success']:.1%}**" if total else \
                ("yes" if o["grasped"] else "no")
            rate = f"**{o['total_success']:.1%}**" if total else f"{o['total_success']:.1%}"
            lines.append(f"| {name} | {o['attempts']} | {o['successes']} | {rate} | {grasped} | {fails} |")
        else:
            top1 = f"**{_top1(o)}**" if total else _top1(o)
            lifted = _rate(ov["objects_grasped"], ov["objects"]) if total else ("yes" if o["grasped"] else "no")
            lines.append(f"| {name} | {o['poses']} | {top1} | {o['no_grasp_poses']} | {lifted} | {o['attempts']} | "
                         f"{o['successes']} | {fails} |")
    return "\n".join(lines) + "\n"


def summary_line(result: dict, report: str = "top1") -> str:
    """One line of the headline metrics (``report`` as :func:`markdown_table`)."""
    _check_report(report)
    ov = result["overall"]
    n = ov["tries_per_object"]
    top1 = (f"top-1 success {_top1(ov)} of the poses (the best-ranked grasp executed once per pose; "
            f"{_rate(ov['top1_successes'], ov['poses'] - ov['no_grasp_poses'], ov['top1_success_with_grasp'])} "
            f"of the poses with a grasp)")
    no_grasp = f"no grasp above the threshold on {_rate(ov['no_grasp_poses'], ov['poses'])} poses"
    lifted = f"objects lifted within {n} tries {_rate(ov['objects_grasped'], ov['objects'])}"
    total = (f"total success {_rate(ov['successes'], ov['attempts'])} of the tries "
             f"({_rate(ov['successes'], ov['executed_attempts'])} of those executed)")
    parts = [top1, no_grasp, lifted, total] if report == "top1" else \
        [f"object success (lifted within {n} tries) {_rate(ov['objects_grasped'], ov['objects'])}", total, no_grasp, top1]
    return "; ".join(parts)
