"""Affordance-VP planning time against the number of candidate views.

    .venv/bin/python benchmarks/viewplan_speed.py [--candidates 100,1000,10000] [--repeats 5] [--obstacles 1500]

On a real occluded scene (zoo/tog/scenes.py: a synthetic mug behind boxes, the initial view,
the oracle affordance field on the seen object points, the seen occluder points as obstacles)
:meth:`AffordanceVP.plan` is timed end to end (upsampling/threshold, DBSCAN, the cap, the
vectorised three-term loss over every candidate, the argmin and the camera poses), and the
loss pass (:meth:`AffordanceVP.losses`) alone, for each candidate count. A synthetic obstacle
count (``--obstacles``, uniform points in a box beside the object) can replace the scene's to
show the cost's growth in candidates x obstacle points. Times are the minimum (``*_ms``, the
figure least disturbed by other load on a shared machine), the median over ``--repeats``
runs after one warm-up, and the minimum process CPU time (``*_cpu_ms``: what the planner itself
used, all threads together, whatever else the machine runs). Writes ``benchmarks/out/viewplan_speed.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from zoo.tog.plan_pipeline import oracle_affordance  # noqa: E402
from zoo.tog.scenes import SceneGenerator  # noqa: E402
from zoo.tog.viewplan import AffordanceVP  # noqa: E402


def timed(fn, repeats: int) -> tuple[float, float, float]:
    """(min wall ms, median wall ms, min process-CPU ms) over ``repeats`` runs after a warm-up."""
    fn()
    runs, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        runs.append(1000 * (time.perf_counter() - t0))
        cpu.append(1000 * (time.process_time() - c0))
    return min(runs), statistics.median(runs), min(cpu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", default="100,1000,10000")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--obstacles", type=int, default=0, help="synthetic obstacle points instead of the scene's (0 = the scene's)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "viewplan_speed.json"))
    args = ap.parse_args(argv)
    counts = [int(c) for c in args.candidates.split(",")]
    scene = SceneGenerator(classes=["mug"], instances=1, tasks=["pour"]).scene("mug", 100, "pour")
    view = scene.view(scene.initial_camera, np.random.default_rng(0))
    pts = view.object_points
    aff = oracle_affordance(pts, scene.object_points[scene.task_mask], 0.03)
    obstacles = view.occluder_points
    if args.obstacles:
        rng = np.random.default_rng(0)
        obstacles = rng.uniform([0.08, -0.08, -0.05], [0.12, 0.08, 0.1], (args.obstacles, 3))
    rows = []
    warnings.simplefilter("ignore", RuntimeWarning)
    for n in counts:
        vp = AffordanceVP(n_candidates=n)
        _, det = vp.plan(pts, aff, obstacles=obstacles)
        eyes = det["positions"]
        plan_min, plan_med, plan_cpu = timed(lambda: vp.plan(pts, aff, obstacles=obstacles), args.repeats)
        loss_min, loss_med, loss_cpu = timed(lambda: vp.losses(eyes, det["target"], det["centroid"], obstacles), args.repeats)
        rows.append({"candidates": n, "obstacle_points": int(len(obstacles)), "object_points": int(len(pts)),
                     "plan_ms": plan_min, "plan_ms_median": plan_med, "plan_cpu_ms": plan_cpu, "losses_ms": loss_min,
                     "losses_ms_median": loss_med, "losses_cpu_ms": loss_cpu,
                     "losses_us_per_candidate": 1000 * loss_min / n})
        print(f"{n:>6} candidates x {len(obstacles)} obstacle points: plan {plan_min:8.2f} ms (median {plan_med:.2f}), "
              f"loss pass {loss_min:8.2f} ms ({1000 * loss_min / n:.2f} us/candidate); CPU time plan {plan_cpu:.2f} ms")
    out = {"benchmark": "viewplan_speed", "rows": rows, "repeats": args.repeats,
           "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                       "load_average": os.getloadavg()},
           "note": "CPU, numpy; minimum over repeats (medians alongside); the machine is shared, see load_average"}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
