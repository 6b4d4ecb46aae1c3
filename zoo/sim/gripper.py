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
    gripper frame (z away from the object).
    """

    def __init__(self, world, params: GripperParams, position, orientation, opening: float):
        p = world.p
        self.world, self.p, self.params = world, p, params
        orientation = np.asarray(orientation, np.float64).reshape(-1)
        self.orn = (p.getQuaternionFromEuler([0.0, 0.0, float(orientation[0])]) if orientation.size == 1
                    else tuple(float(q) for q in orientation))
        self.target = np.asarray(position, np.float64).copy()
        self.body = p.loadURDF(str(GRIPPER_URDF), self.target.tolist(), self.orn)
        self.fingers = (0, 1)
        half = float(np.clip(opening, 0.0, params.max_opening)) / 2
        for j in self.fingers:
            p.changeDynamics(self.body, j, jointLowerLimit=0.0, jointUpperLimit=params.max_opening / 2,
                             lateralFriction=params.friction)
            p.resetJointState(self.body, j, half)
        self._drive(half)
        self.cid = p.createConstraint(self.body, -1, -1, -1, world.pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                      self.target.tolist(), childFrameOrientation=self.orn)
        p.changeConstraint(self.cid, self.target.tolist(), jointChildFrameOrientation=self.orn, maxForce=params.move_force)

    def _drive(self, half: float) -> None:
        for j in self.fingers:
            self.p.setJointMotorControl2(self.body, j, self.world.pb.POSITION_CONTROL, targetPosition=half,
                                         force=self.params.finger_force, maxVelocity=self.params.finger_speed)

    # -- state --------------------------------------------------------------------------------
    def opening(self) -> float:
        return float(sum(self.p.getJointState(self.body, j)[0] for j in self.fingers))

    def tcp(self) -> np.ndarray:
        return np.array(self.p.getBasePositionAndOrientation(self.body)[0])

    def finger_forces(self, body: int) -> tuple[float, float]:
        """Summed normal contact force between each finger and ``body`` (newtons)."""
        out = []
        for j in self.fingers:
            pts = self.p.getContactPoints(bodyA=self.body, bodyB=body, linkIndexA=j)
            out.append(float(sum(c[9] for c in pts)))
        return out[0], out[1]

    def touches(self, body: int) -> bool:
        return len(self.p.getContactPoints(bodyA=self.body, bodyB=body)) > 0

    # -- motion -------------------------------------------------------------------------------
    def move_to(self, position, speed: float, dwell_steps: int = 12, monitor=None, carry: tuple = ()) -> int:
        """Step the constraint target along a straight line to ``position`` at ``speed``, then
        ``dwell_steps`` more steps; returns the steps simulated.

        ``monitor(k, n)`` (optional) is called after every step (``k`` = steps of the line done out
        of ``n``; ``k = n`` during the dwell) and answers ``None`` (go on), ``"stop"`` (end the move
        now: its outcome is decided) or a number of line steps to leap over: the gripper and the
        bodies in ``carry`` are translated by that part of the line in one go, velocities and
        contacts kept (:meth:`shift`), where the motion is a steady translation with nothing near.
        """
        goal = np.asarray(position, np.float64)
        dt = self.world.physics.time_step
        n = max(1, int(np.ceil(np.linalg.norm(goal - self.target) / (speed * dt))))
        start = self.target
        k, steps = 0, 0
        while k < n:
            k += 1
            self.target = start + (goal - start) * (k / n)
            self.p.changeConstraint(self.cid, self.target.tolist(), jointChildFrameOrientation=self.orn,
                                    maxForce=self.params.move_force)
            self.p.stepSimulation()
            steps += 1
            act = monitor(k, n) if monitor is not None else None
            if act == "stop":
                return steps
            if act:
                leap = min(int(act), n - k - 1)
                if leap > 0:
                    self.shift((goal - start) * (leap / n), carry)
                    k += leap
        for _ in range(int(dwell_steps)):
            self.p.stepSimulation()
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

    def close(self, body: int, max_time: float = 1.0) -> dict:
        """Drive the fingers closed until each presses ``body`` with ``contact_force`` or they are shut.

        Returns ``{"reason": "contact" | "closed" | "stalled" | "timeout", "steps", "opening",
        "forces"}``; the motors keep squeezing afterwards (position target closed, force-limited).
        """
        self._drive(0.0)
        dt = self.world.physics.time_step
        steps, last, still = 0, self.opening(), 0
        reason = "timeout"
        for steps in range(1, int(max_time / dt) + 1):
            self.p.stepSimulation()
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
        return {"reason": reason, "steps": steps, "opening": self.opening(), "forces": self.finger_forces(body)}

    def remove(self) -> None:
        self.p.removeConstraint(self.cid)
        self.p.removeBody(self.body)
