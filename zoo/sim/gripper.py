"""GraspZoo's two-finger parallel-jaw gripper in PyBullet (``assets/parallel_gripper.urdf``).

The model: a palm and two fingers on prismatic joints along the grasp axis (local x), each
finger's joint value being the distance of its inner face from the centre, so the opening is
the sum of the two. The base frame is the tool centre point (TCP) at the fingertips' lower edge;
local z points up, away from the object, so a top-down grasp at yaw ``psi`` is the orientation
``Rz(psi)``.

Fingers are driven by position control towards closed with a force limit (``finger_force`` per
finger; the squeeze on a held object), each finger on its own joint, so an object off the
centre is pushed until both fingers touch it, as a parallel gripper centres its grasp.

The base is moved by a fixed constraint to the world whose target pose is stepped along a
straight line at a set speed (``p.changeConstraint``). This was chosen over resetting the base
pose each step: a teleported base gives contacts no time to resolve and flings held objects,
while the constraint keeps the gripper a dynamic body whose contacts with the object and the
table are solved by the physics engine, and its force limit (``move_force``) bounds what the
gripper can push. The only reset is the initial placement at the pre-grasp pose, free of
contact, before the first step, and the leaps of :meth:`Gripper.move_to` over the steady parts of
a move (a translation of everything that moves, velocities kept), which a caller asks for.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from zoo.errors import ConfigError

__all__ = ["GRIPPER_URDF", "URDF_MAX_OPENING", "GripperParams", "Gripper", "gripper_boxes", "lowest_point"]

GRIPPER_URDF = Path(__file__).resolve().parent / "assets" / "parallel_gripper.urdf"
URDF_MAX_OPENING = 0.16  # twice the finger joints' upper limit in the URDF
FINGER_LENGTH = 0.06  # fingertip to palm, metres (the URDF's finger boxes)
FINGER_SIZE = (0.012, 0.025, FINGER_LENGTH)  # the URDF's finger collision boxes (x thickness, y, z)
PALM_SIZE = (0.20, 0.03, 0.02)               # the URDF's palm collision box
PALM_Z = 0.07                                # its centre above the TCP


def gripper_boxes(opening: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(centre, size)`` of the collision boxes in the gripper frame at ``opening`` (the URDF's)."""
    half = float(opening) / 2
    t = FINGER_SIZE[0]
    fingers = [(np.array([s * (half + t / 2), 0.0, FINGER_LENGTH / 2]), np.array(FINGER_SIZE)) for s in (-1.0, 1.0)]
    return fingers + [(np.array([0.0, 0.0, PALM_Z]), np.array(PALM_SIZE))]


def lowest_point(rotation, opening: float) -> float:
    """World z of the gripper's lowest point relative to its TCP, for the 3x3 ``rotation``
    (columns: the gripper's x, y, z in the world) with the fingers at ``opening``."""
    rot = np.asarray(rotation, np.float64).reshape(3, 3)
    corners = np.array([[a, b, c] for a in (-0.5, 0.5) for b in (-0.5, 0.5) for c in (-0.5, 0.5)])
    low = np.inf
    for centre, size in gripper_boxes(opening):
        z = ((centre + corners * size) @ rot.T)[:, 2]
        low = min(low, float(z.min()))
    return low


@dataclass(frozen=True)
class GripperParams:
    """Gripper settings.

    ``max_opening`` (0.12 m): the widest gap between the fingers. The default is between the
    common 85 mm and 140 mm industrial grippers and takes every grasp the synthetic training
    data labels on its boxes, mugs and sticks at the default camera; a rectangle wider than this
    is executed at this opening (and flagged ``clipped``). ``finger_force`` (40 N per finger): the
    motor force limit, enough to hold the heaviest ``pybullet_data`` object (the 1 kg mug) with
    friction 1. ``finger_speed`` (0.15 m/s): closing speed. ``contact_force`` (5 N): the normal
    force on each finger that ends the closing. ``move_force`` (500 N): the base constraint's
    force limit. ``approach_speed`` / ``lift_speed`` (0.25 m/s): base speeds. ``friction`` (1.0):
    the fingers' lateral friction.
    """

    max_opening: float = 0.12
    finger_force: float = 40.0
    finger_speed: float = 0.15
    contact_force: float = 5.0
    move_force: float = 500.0
    approach_speed: float = 0.25
    lift_speed: float = 0.25
    friction: float = 1.0

    def validate(self, prefix: str = "gripper") -> "GripperParams":
        if not 0 < self.max_opening <= URDF_MAX_OPENING:
            raise ConfigError(f"{prefix}.max_opening", f"must be in (0, {URDF_MAX_OPENING}] metres (the URDF's range), got {self.max_opening}")
        for key in ("finger_force", "finger_speed", "contact_force", "move_force", "approach_speed", "lift_speed"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"{prefix}.{key}", f"must be > 0, got {getattr(self, key)}")
        if self.friction < 0:
            raise ConfigError(f"{prefix}.friction", f"must be >= 0, got {self.friction}")
        return self


class Gripper:
    """The gripper in a :class:`~zoo.sim.world.World`, placed at ``position`` (TCP) with ``opening``.

    ``orientation`` is a yaw about +z (a top-down grasp) or an ``(x, y, z, w)`` quaternion of the
    gripper frame (z away from the object). :meth:`place` puts a loaded gripper at a new pre-grasp
    pose as a freshly loaded one would be (at rest, fingers at ``opening``, driven there), so one
    gripper serves many attempts (:meth:`zoo.sim.world.World.kept`); :meth:`park` moves it out of the scene.
    """

    PARK = (0.0, 0.0, -50.0)  # below the table's collision box (z in [-10, 0]): touches nothing, seen by no camera

    def __init__(self, world, params: GripperParams, position, orientation, opening: float):
        p = world.p
        self.world, self.p, self.params = world, p, params
        self._pb, self._client = world.pb, world.client
        self.orn = self._orientation(orientation)
        self.target = np.asarray(position, np.float64).copy()
        self.body = p.loadURDF(str(GRIPPER_URDF), self.target.tolist(), self.orn)
        self.fingers = (0, 1)
        self._limits(params)
        half = float(np.clip(opening, 0.0, params.max_opening)) / 2
        for j in self.fingers:
            p.resetJointState(self.body, j, half)
        self._drive(half)
        self.cid = p.createConstraint(self.body, -1, -1, -1, world.pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                      self.target.tolist(), childFrameOrientation=self.orn)
        p.changeConstraint(self.cid, self.target.tolist(), jointChildFrameOrientation=self.orn, maxForce=params.move_force)

    def _orientation(self, orientation) -> tuple:
        orientation = np.asarray(orientation, np.float64).reshape(-1)
        return (self.p.getQuaternionFromEuler([0.0, 0.0, float(orientation[0])]) if orientation.size == 1
                else tuple(float(q) for q in orientation))

    def _limits(self, params: GripperParams) -> None:
        for j in self.fingers:
            self.p.changeDynamics(self.body, j, jointLowerLimit=0.0, jointUpperLimit=params.max_opening / 2,
                                  lateralFriction=params.friction)

    def place(self, params: GripperParams, position, orientation, opening: float) -> "Gripper":
        """Put this (loaded) gripper at ``position`` / ``orientation``, at rest, fingers at ``opening``
        and driven there, its constraint holding it there: the state :meth:`__init__` leaves."""
        p = self.p
        self.params = params
        self.orn = self._orientation(orientation)
        self.target = np.asarray(position, np.float64).copy()
        p.resetBasePositionAndOrientation(self.body, self.target.tolist(), self.orn)
        p.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self._limits(params)
        half = float(np.clip(opening, 0.0, params.max_opening)) / 2
        for j in self.fingers:
            p.resetJointState(self.body, j, half)
        self._drive(half)
        p.changeConstraint(self.cid, self.target.tolist(), jointChildFrameOrientation=self.orn, maxForce=params.move_force)
        return self

    def park(self) -> None:
        """Move the gripper out of the scene (:data:`PARK`), at rest, its constraint holding it there."""
        p = self.p
        self.target = np.array(self.PARK, np.float64)
        p.resetBasePositionAndOrientation(self.body, list(self.PARK), self.orn)
        p.resetBaseVelocity(self.body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        p.changeConstraint(self.cid, list(self.PARK), jointChildFrameOrientation=self.orn, maxForce=self.params.move_force)

    def _drive(self, half: float) -> None:
        for j in self.fingers:
            self.p.setJointMotorControl2(self.body, j, self.world.pb.POSITION_CONTROL, targetPosition=half,
                                         force=self.params.finger_force, maxVelocity=self.params.finger_speed)

    # -- state --------------------------------------------------------------------------------
    def opening(self) -> float:
        a, b = self._pb.getJointStates(self.body, self.fingers, physicsClientId=self._client)
        return float(a[0] + b[0])

    def tcp(self) -> np.ndarray:
        return np.array(self._pb.getBasePositionAndOrientation(self.body, physicsClientId=self._client)[0])

    def finger_forces(self, body: int) -> tuple[float, float]:
        """Summed normal contact force between each finger and ``body`` (newtons)."""
        left = right = 0.0
        for c in self._pb.getContactPoints(bodyA=self.body, bodyB=body, physicsClientId=self._client):
            if c[3] == 0:
                left += c[9]
            elif c[3] == 1:
                right += c[9]
        return float(left), float(right)

    def touches(self, body: int) -> bool:
        return len(self._pb.getContactPoints(bodyA=self.body, bodyB=body, physicsClientId=self._client)) > 0

    # -- motion -------------------------------------------------------------------------------
    def move_to(self, position, speed: float, dwell_steps: int = 12, monitor=None, carry: tuple = ()) -> int:
        """Step the constraint target along a straight line to ``position`` at ``speed``, then
        ``dwell_steps`` more steps; returns the steps simulated.

        ``monitor(k, n)`` (optional) is called after every step (``k`` = steps of the line done out
        of ``n``; ``k = n`` during the dwell) and answers ``None`` (go on), ``"stop"`` (end the move
        now: its outcome is decided) or a number of line steps to leap over: the gripper and the
        bodies in ``carry`` are translated by that part of the line in one go, velocities and
        contacts kept (:meth:`shift`), where the motion is a steady translation with nothing near;
        or ``("target", m)``: the target alone moves ``m`` line steps on, the bodies staying where
        they are (where the gripper is held still by what it presses, whatever the target does).
        """
        goal = np.asarray(position, np.float64)
        dt = self.world.physics.time_step
        n = max(1, int(np.ceil(np.linalg.norm(goal - self.target) / (speed * dt))))
        start = self.target
        pb, client, force = self._pb, self._client, self.params.move_force
        (sx, sy, sz), (dx, dy, dz) = start.tolist(), (goal - start).tolist()
        k, steps = 0, 0
        while k < n:
            k += 1
            f = k / n
            target = [sx + dx * f, sy + dy * f, sz + dz * f]  # start + (goal - start) * (k / n), per coordinate
            self.target = np.array(target)
            pb.changeConstraint(self.cid, target, jointChildFrameOrientation=self.orn, maxForce=force,
                                physicsClientId=client)
            pb.stepSimulation(physicsClientId=client)
            steps += 1
            act = monitor(k, n) if monitor is not None else None
            if act == "stop":
                return steps
            if isinstance(act, tuple) and act[0] == "target":  # the target alone moves on, the bodies stay
                k += max(0, min(int(act[1]), n - k - 1))
            elif act:
                leap = min(int(act), n - k - 1)
                if leap > 0:
                    self.shift((goal - start) * (leap / n), carry)
                    k += leap
        for _ in range(int(dwell_steps)):
            pb.stepSimulation(physicsClientId=client)
            steps += 1
            if monitor is not None and monitor(n, n) == "stop":
                break
        return steps

    def shift(self, delta, carry: tuple = ()) -> None:
        """Translate the gripper (base, and its constraint target) and the bodies in ``carry`` by
        ``delta``, keeping their orientations, velocities and joint states."""
        delta = np.asarray(delta, np.float64)
        for body in (self.body, *carry):
            pos, orn = self.p.getBasePositionAndOrientation(body)
            lin, ang = self.p.getBaseVelocity(body)
            self.p.resetBasePositionAndOrientation(body, (np.asarray(pos) + delta).tolist(), orn)
            self.p.resetBaseVelocity(body, lin, ang)
        self.target = self.target + delta

    def close(self, body: int, max_time: float = 1.0, monitor=None) -> dict:
        """Drive the fingers closed until each presses ``body`` with ``contact_force`` or they are shut.

        Returns ``{"reason": "contact" | "closed" | "stalled" | "timeout", "steps", "opening",
        "forces", "leapt"}`` (``steps`` of closing time, ``leapt`` of them leapt over); the motors keep squeezing afterwards (position target closed, force-limited).
        ``monitor(steps)`` (optional) is called after every step that ends nothing and answers ``None``,
        a number of steps to leap over (the closing fingers slide on along their joints as that many
        steps of their present speed would take them, :meth:`slide`, where they close freely with nothing
        near), or ``"stalled"`` / ``"closed"``: the close is decided, the closing fingers having a free
        path to shut and the rest at rest; they are put there (:meth:`shut_free`) and the close ends so.
        """
        self._drive(0.0)
        dt = self.world.physics.time_step
        steps, last, still, leapt = 0, self.opening(), 0, 0
        reason = "timeout"
        pb, client = self._pb, self._client
        limit = int(max_time / dt)
        while steps < limit:
            steps += 1
            pb.stepSimulation(physicsClientId=client)
            fl, fr = self.finger_forces(body)
            op = self.opening()
            if fl >= self.params.contact_force and fr >= self.params.contact_force:
                reason = "contact"
                break
            if op <= 1e-3:
                reason = "closed"
                break
            still = still + 1 if abs(op - last) < 1e-5 else 0
            last = op
            if still >= 24:
                reason = "stalled"
                break
            act = monitor(steps) if monitor is not None else None
            if act in ("stalled", "closed"):  # decided: the free fingers run on to shut, nothing in their way
                self.shut_free()
                reason = act
                break
            leap = min(int(act or 0), limit - steps)
            if leap > 0:
                self.slide(leap * dt)
                steps += leap
                leapt += leap
                last = self.opening()
        return {"reason": reason, "steps": steps, "opening": self.opening(), "forces": self.finger_forces(body),
                "leapt": leapt}

    def _closing(self, v: float) -> bool:
        return abs(v) > 0.5 * self.params.finger_speed  # at the drive's speed, not resting on something

    def slide(self, seconds: float) -> None:
        """Move each closing finger (faster than half the drive's speed) along its joint by its speed times
        ``seconds``, keeping the speed; the other fingers stay where they are."""
        for j in self.fingers:
            q, v = self._pb.getJointState(self.body, j, physicsClientId=self._client)[:2]
            if self._closing(v):
                self._pb.resetJointState(self.body, j, q + v * seconds, targetVelocity=v, physicsClientId=self._client)

    def shut_free(self) -> None:
        """Put each closing finger (as :meth:`slide`) where its drive ends, shut (joint value 0) and at
        rest; the other fingers stay where they are."""
        for j in self.fingers:
            v = self._pb.getJointState(self.body, j, physicsClientId=self._client)[1]
            if self._closing(v):
                self._pb.resetJointState(self.body, j, 0.0, targetVelocity=0.0, physicsClientId=self._client)

    def remove(self) -> None:
        self.p.removeConstraint(self.cid)
        self.p.removeBody(self.body)
