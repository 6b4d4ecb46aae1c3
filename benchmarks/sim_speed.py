"""Simulated grasp attempts per minute on CPU (zoo.sim), with and without a network in the loop.

Two measurements on the same objects and seed:

- ``oracle``: the protocol with a geometric test double in place of a model (centroid + narrow
  side of the object's pixels), so the figure is the simulator alone: reset, load, settle,
  render, approach, close, lift, hold;
- ``model``: a trained planar checkpoint in the loop (``--ckpt``, the demo GG-CNN by default if
  it exists), adding its ``predict_grasps`` per pose (3 ranked grasps per pose; poses where it
  finds fewer are not executed and not counted as executed attempts).

Every rank is executed on every pose (``stop_on_success=False``), so the work is fixed.

Writes ``benchmarks/out/sim_speed.json``. Usage::

    python benchmarks/sim_speed.py [--attempts 3] [--ckpt checkpoints/demo/checkpoints/last.ckpt] [--threads 1]
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

OBJECTS = ["cube", "jenga", "mug", "duck", "synthetic/box/0", "synthetic/stick/0"]


def oracle(camera):
    def predict(depth, rgb):
        ys, xs = np.nonzero((depth > 0) & (depth < camera.z - 0.005))
        if len(xs) < 10:
            return np.zeros((0, 6))
        evals, evecs = np.linalg.eigh(np.cov(np.stack([xs, ys])))
        minor = evecs[:, 0]
        angle = (math.atan2(-minor[1], minor[0]) + math.pi / 2) % math.pi - math.pi / 2
        return np.array([[xs.mean(), ys.mean(), angle, 4 * math.sqrt(evals[0]) + 14, 20.0, 1.0]])

    return predict


def measure(predict, camera, attempts: int, grasps: int) -> dict:
    from zoo.sim.execute import SimParams, run_protocol

    t0 = time.perf_counter()  # every rank on every pose (no stop on success): a fixed amount of work
    res = run_protocol(predict, OBJECTS, camera, attempts=attempts, grasps_per_object=grasps, seed=0,
                       params=SimParams(stop_on_success=False))
    wall = time.perf_counter() - t0
    executed = sum(1 for r in res["attempts"] if "steps" in r)
    steps = sum(r.get("steps", 0) for r in res["attempts"])
    return {"objects": len(OBJECTS), "attempts": res["overall"]["attempts"], "executed_attempts": executed,
            "seconds": round(wall, 3), "attempts_per_minute": round(60 * executed / wall, 1),
            "seconds_per_attempt": round(wall / max(executed, 1), 3), "physics_steps_per_attempt": round(steps / max(executed, 1)),
            "grasp_success": res["overall"]["grasp_success"], "object_success": res["overall"]["object_success"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--attempts", type=int, default=3)
    ap.add_argument("--ckpt", default=str(ROOT / "checkpoints" / "demo" / "checkpoints" / "last.ckpt"))
    ap.add_argument("--threads", type=int, default=1, help="torch threads for the model")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "sim_speed.json"))
    args = ap.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from zoo.sim.metric import default_camera

    cam = default_camera()
    report = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
              "torch_threads": args.threads, "camera": cam.to_dict(), "objects_list": OBJECTS,
              "oracle": measure(oracle(cam), cam, args.attempts, 1)}
    if Path(args.ckpt).is_file():
        import zoo

        model = zoo.load(args.ckpt)
        report["model"] = {"ckpt": args.ckpt, **measure(lambda d, rgb: model.predict_grasps(d, n=3), cam, args.attempts, 3)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
