"""Simulated grasp trials: the rebuild path against the restore path on the same fixed trials.

Each trial is an (object, pose, grasp): objects from ``pybullet_data/random_urdfs`` and the
simulator's own (aliases, ``synthetic/...``, ``restaurant/...``), each dropped at ``--poses`` seeded
poses (:func:`zoo.sim.execute.object_pose_for`), and on each pose ``--grasps`` top-down grasps: the
analytic candidate across the narrow side of the object's pixels through their centroid (as
``benchmarks/sim_speed.py``'s oracle), then seeded perturbations of it (centre up to 2 cm off, yaw up
to 60 degrees off, opening 0.8-1.3x), so that both successes and failures occur.

Both paths run every trial (:func:`zoo.sim.execute.run_trial`):

- ``rebuild`` (today's path): per pose reset, load, settle and render; per grasp reset, load and
  settle again, then every step of the execution;
- ``restore`` (what ``zoo simulate``, the false-positive mode and the kuka_diverse labeller run): per
  pose :meth:`zoo.sim.world.World.drop` (settle once, ``saveState``) and render; per grasp
  ``restoreState`` (one gripper kept parked in the saved scene) and the execution with ``early_exit``.

The noise floor: a third run of every trial, the rebuild path with the object placed ``--nudge``
(1e-5 m) off along x, compared with the rebuild path; trials whose outcome flips under so small a
change are chaotic (e.g. a finger landing on the object), and the restore path cannot be expected
to agree on them more often than the rebuild path agrees with itself. Its time is not counted.

The two paths alternate pose by pose, which one goes first alternating too, so the load of a
shared machine falls on both alike. Times are the process's CPU time (``time.process_time``: one
core), which gives attempts per core-minute; wall time is recorded beside it. An outcome agrees
when both paths say success, or both say failure; disagreements are listed with both records.
The grasps of a pose are planned once, on the rebuild path's image (both paths render it; the
settled scenes are the same).

Writes ``benchmarks/out/sim_trials.json``. Usage::

    OMP_NUM_THREADS=1 python benchmarks/sim_trials.py [--objects 25] [--poses 2] [--grasps 10] [--seed 0] [--nudge 1e-5]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OWN = ["cube", "mug", "duck", "jenga", "lego", "synthetic/box/0", "synthetic/stick/0", "synthetic/cylinder/0",
       "synthetic/l_shape/0", "synthetic/t_shape/0", "restaurant/mug/0", "restaurant/bottle/0"]


def object_names(n: int) -> list[str]:
    """``n`` objects: the simulator's own (:data:`OWN`) first, then ``random_urdfs/000``, ``001``, ..."""
    own = OWN[: min(len(OWN), (n + 1) // 2)]
    return own + [f"random_urdfs/{k:03d}" for k in range(n - len(own))]


def candidates(depth, camera, params, max_opening, rng, count: int):
    """The analytic candidate of the object's pixels and ``count - 1`` seeded perturbations (GraspPoses)."""
    from zoo.sim.execute import rect_to_grasp_pose

    ys, xs = np.nonzero((depth > 0) & (depth < camera.z - 0.005))
    if len(xs) < 10:
        return []
    evals, evecs = np.linalg.eigh(np.cov(np.stack([xs, ys])))
    minor = evecs[:, 0]
    angle = (math.atan2(-minor[1], minor[0]) + math.pi / 2) % math.pi - math.pi / 2
    base = np.array([xs.mean(), ys.mean(), angle, 4 * math.sqrt(evals[0]) + 14, 20.0, 1.0])
    px_per_m = camera.fx / camera.z
    rows = [base]
    for _ in range(count - 1):
        r = base.copy()
        r[:2] += rng.uniform(-0.02, 0.02, 2) * px_per_m
        r[2] += rng.uniform(-math.pi / 3, math.pi / 3)
        r[3] *= rng.uniform(0.8, 1.3)
        rows.append(r)
    poses = [rect_to_grasp_pose(r, depth, camera, params.grasp_depth, params.table_clearance, max_opening,
                                params.depth_window) for r in rows]
    return [p for p in poses if p is not None]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=25)
    ap.add_argument("--poses", type=int, default=2)
    ap.add_argument("--grasps", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nudge", type=float, default=1e-5, help="object offset (m) of the noise-floor rebuild; 0: skip it")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "sim_trials.json"))
    args = ap.parse_args()

    from zoo.sim.execute import SimParams, object_pose_for, run_trial
    from zoo.sim.gripper import GripperParams
    from zoo.sim.metric import default_camera
    from zoo.sim.world import SceneSnapshot, World, resolve_object

    camera, params, grip = default_camera(), SimParams(), GripperParams()
    cache = Path(tempfile.mkdtemp(prefix="graspzoo-bench-"))
    names = object_names(args.objects)
    specs = [resolve_object(n, cache) for n in names]
    world = World(camera)
    cpu = {"rebuild": 0.0, "restore": 0.0}
    wall = {"rebuild": 0.0, "restore": 0.0}
    steps = {"rebuild": 0, "restore": 0}
    trials, unit = [], 0
    load0 = os.getloadavg()
    try:
        for spec in specs:
            for t in range(args.poses):
                x, y, yaw = object_pose_for(args.seed, spec.name, t, params.pose_jitter)
                rng = np.random.default_rng([args.seed, unit])
                order = ("rebuild", "restore") if unit % 2 == 0 else ("restore", "rebuild")
                grasps, outs = None, {}
                for path in order:
                    c0, w0 = time.process_time(), time.perf_counter()
                    if path == "rebuild":   # today's path: reset, load, settle, render; per grasp all again
                        world.reset()
                        world.add_object(spec, x, y, yaw)
                        world.settle()
                        pos, orn = world.p.getBasePositionAndOrientation(world.object_id)
                        snap = SceneSnapshot(spec, x, y, yaw, -1, world.object_id, tuple(pos), tuple(orn))
                    else:
                        snap = world.drop(spec, x, y, yaw)
                    depth, _ = world.render()
                    if grasps is None:
                        c1 = time.process_time()
                        grasps = candidates(depth, camera, params, grip.max_opening, rng, args.grasps)
                        c0 += time.process_time() - c1   # planning is not a trial path's work
                    outs[path] = [run_trial(world, snap, g, grip, params, path) for g in grasps]
                    cpu[path] += time.process_time() - c0
                    wall[path] += time.perf_counter() - w0
                    steps[path] += sum(o["steps"] for o in outs[path])
                if args.nudge > 0:  # the noise floor (not timed): the rebuild path, the object a hair off
                    world.reset()
                    world.add_object(spec, x + args.nudge, y, yaw)
                    world.settle()
                    pos, orn = world.p.getBasePositionAndOrientation(world.object_id)
                    snap = SceneSnapshot(spec, x + args.nudge, y, yaw, -1, world.object_id, tuple(pos), tuple(orn))
                    outs["nudged"] = [run_trial(world, snap, g, grip, params, "rebuild") for g in grasps]
                for k, g in enumerate(grasps):
                    a, b = outs["rebuild"][k], outs["restore"][k]
                    tr = {"object": spec.name, "pose": t, "grasp": k, "rebuild": a, "restore": b,
                          "agree": a["success"] == b["success"]}
                    if "nudged" in outs:
                        tr["nudged"] = outs["nudged"][k]
                        tr["nudged_agree"] = a["success"] == outs["nudged"][k]["success"]
                    trials.append(tr)
                unit += 1
                print(f"[sim_trials] {spec.name} pose {t}: {len(grasps)} grasps, cpu rebuild {cpu['rebuild']:.1f} s, "
                      f"restore {cpu['restore']:.1f} s", flush=True)
    finally:
        world.close()

    n = len(trials)
    agree = sum(tr["agree"] for tr in trials)
    nudged = [tr for tr in trials if "nudged" in tr]
    noise_agree = sum(tr["nudged_agree"] for tr in nudged)

    def brief(o):
        return {"success": o["success"], "reason": o["reason"], "object_bottom": round(o["object_bottom"], 4),
                "descent_error": round(o["descent_error"], 4), "close": o["close"]["reason"], "steps": o["steps"]}

    paths = {p: {"attempts": n, "cpu_s": round(cpu[p], 2), "wall_s": round(wall[p], 2),
                 "attempts_per_core_minute": round(60 * n / cpu[p], 1) if cpu[p] else None,
                 "physics_steps_per_attempt": round(steps[p] / max(n, 1)),
                 "successes": sum(tr[p]["success"] for tr in trials)} for p in ("rebuild", "restore")}
    report = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
              "cpus": os.cpu_count(), "load_average_start": [round(v, 2) for v in load0],
              "load_average_end": [round(v, 2) for v in os.getloadavg()],
              "objects": len(names), "poses_per_object": args.poses, "grasps_per_pose": args.grasps, "seed": args.seed,
              "trials": n, "paths": paths,
              "speedup_per_core_minute": round(cpu["rebuild"] / cpu["restore"], 2) if cpu["restore"] else None,
              "outcomes_agree": agree, "agreement": round(agree / n, 4) if n else None,
              "noise_floor": {"nudge_m": args.nudge, "trials": len(nudged), "outcomes_agree": noise_agree,
                              "agreement": round(noise_agree / len(nudged), 4) if nudged else None,
                              "flipped": [f"{tr['object']} pose {tr['pose']} grasp {tr['grasp']}"
                                          for tr in nudged if not tr["nudged_agree"]]},
              "disagreements": [{"object": tr["object"], "pose": tr["pose"], "grasp": tr["grasp"],
                                 **{f"rebuild.{k}": v for k, v in brief(tr["rebuild"]).items()},
                                 **{f"restore.{k}": v for k, v in brief(tr["restore"]).items()},
                                 **({f"nudged.{k}": v for k, v in brief(tr["nudged"]).items()} if "nudged" in tr else {}),
                                 "chaotic": (not tr["nudged_agree"]) if "nudged" in tr else None}
                                for tr in trials if not tr["agree"]],
              "objects_list": names}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({k: v for k, v in report.items() if k not in ("objects_list",)}, indent=2))


if __name__ == "__main__":
    main()
