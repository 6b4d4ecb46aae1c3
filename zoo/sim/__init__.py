"""Simulated grasp execution in PyBullet: does the object come up?

The rectangle metric counts a predicted rectangle as right when it overlaps a labelled one; a
grasp that passes it can still fail on a robot (too shallow, off the centre of mass, fingers
landing on the object). This package executes a planar model's grasps on objects in a physics
simulator and measures how often the object is lifted:

- :mod:`zoo.sim.world` - the scene (table, top-down depth camera, objects from ``pybullet_data``
  and from GraspZoo's synthetic shape families exported as meshes), camera maths without PyBullet;
- :mod:`zoo.sim.gripper` - the two-finger parallel-jaw gripper (``assets/parallel_gripper.urdf``);
- :mod:`zoo.sim.execute` - rectangle -> 3D grasp conversions (pure), one grasp execution and the
  ``zoo simulate`` protocol;
- :mod:`zoo.sim.metric` - :func:`simulated_success` and a Lightning callback for studies;
- :mod:`zoo.sim.false_positives` - the rectangle metric's false positives: top-1 grasps on the
  synthetic shapes judged by the metric (projected analytic ground truth), by execution and by a
  geometric check against the shape (``zoo simulate mode=false_positives``);
- :mod:`zoo.sim.labelling` - the ``kuka_diverse`` dataset: Jacquard's layout, grasps labelled by
  execution (``zoo data make kuka_diverse``);
- the verb ``zoo simulate ckpt=PATH ...`` is :mod:`zoo.cli.simulate`.

PyBullet is an optional extra (``pip install -e ".[sim]"``): it is imported only when a world is
built, so ``import zoo.sim`` and the pure conversions work without it.
"""
from __future__ import annotations

from zoo.sim.execute import (
    GraspPose,
    SimParams,
    pixel_to_world,
    rect_to_grasp_pose,
    world_to_pixel,
)
from zoo.sim.world import SimCamera, linearise_depth, require_pybullet

__all__ = [
    "GraspPose",
    "SimCamera",
    "SimParams",
    "linearise_depth",
    "pixel_to_world",
    "rect_to_grasp_pose",
    "world_to_pixel",
    "simulated_success",
    "require_pybullet",
]


def simulated_success(*args, **kwargs):
    """See :func:`zoo.sim.metric.simulated_success` (imported on first use)."""
    from zoo.sim.metric import simulated_success as impl  # local: light entry point (import zoo.sim loads no Lightning)

    return impl(*args, **kwargs)
