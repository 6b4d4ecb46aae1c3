"""Do the stored kuka_diverse labels hold when executed again from their record?

    OMP_NUM_THREADS=1 python benchmarks/kuka_reexecute.py [--labels datasets/kuka_diverse/labels] [--n 200] [--seed 0]

Draws ``--n`` stored positives and ``--n`` stored negatives at random (seeded) from the labels files
and executes each again the way a user who has only the record would: the object placed at its
recorded settled pose (1 mm above the table) and settled again in a fresh world, the scene rendered
from the record, the stored rectangle turned into a grasp with the same gripper, trial and shake as
the labelling (:mod:`zoo.sim.labelling`). Prints and returns the share of positives lifted again and
of negatives lifted now. A measurement, not an assertion: the issue's bar is >= 95% and <= 10%.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from zoo.sim.execute import run_trial  # noqa: E402
from zoo.sim.labelling import label_poses, read_labels, render_pose, trial_settings  # noqa: E402
from zoo.sim.world import PhysicsParams, World, resolve_object  # noqa: E402


def draw(records: list[dict], key: str, n: int, rng) -> list[tuple[int, int]]:
    """``n`` (record index, row) pairs drawn without replacement from the stored ``key`` rectangles."""
    pool = [(i, j) for i, r in enumerate(records) for j in range(len(r[key]))]
    if not pool:
        return []
    pick = rng.choice(len(pool), size=min(n, len(pool)), replace=False)
    return [pool[k] for k in sorted(pick)]


def reexecute(records: list[dict], params, picks: dict[str, list[tuple[int, int]]]) -> dict:
    camera = params.camera()
    physics, render = World(camera, PhysicsParams()), World(camera, PhysicsParams())
    sim, gripper, after_lift = trial_settings(params)
    by_scene: dict[int, list[tuple[str, int]]] = {}
    for key, rows in picks.items():
        for i, j in rows:
            by_scene.setdefault(i, []).append((key, j))
    out = {key: {"lifted": 0, "executed": 0, "reasons": {}} for key in picks}
    try:
        for i, items in sorted(by_scene.items()):
            r = records[i]
            spec = resolve_object(r["object"])
            depth, _, _ = render_pose(render, spec, r["position"], r["orientation"])
            snap = physics.drop(spec, r["position"][0], r["position"][1], orientation=r["orientation"], clearance=0.001,
                                max_settle_steps=int(round(params.settle_time / physics.physics.time_step)))
            poses = label_poses([r[key][j] for key, j in items], depth, camera, sim, gripper)
            for (key, _), pose in zip(items, poses):
                res = out[key]
                res["executed"] += 1
                if pose is None:
                    res["reasons"]["no_pose"] = res["reasons"].get("no_pose", 0) + 1
                    continue
                trial = run_trial(physics, snap, pose, gripper, sim, after_lift=after_lift)
                res["lifted"] += int(trial["success"])
                res["reasons"][trial["reason"]] = res["reasons"].get(trial["reason"], 0) + 1
    finally:
        physics.close()
        render.close()
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--labels", default=str(ROOT / "datasets" / "kuka_diverse" / "labels"),
                    help="a labels .npz or a folder of them")
    ap.add_argument("--n", type=int, default=200, help="positives and negatives each")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    path = Path(args.labels)
    files = sorted(path.glob("*.npz")) if path.is_dir() else [path]
    if not files:
        raise SystemExit(f"kuka_reexecute: no labels file (*.npz) in {path}")
    records, params = [], None
    for f in files:
        p, recs = read_labels(f)
        params = params or p
        records += recs
    rng = np.random.default_rng(args.seed)
    picks = {"positives": draw(records, "positives", args.n, rng), "negatives": draw(records, "negatives", args.n, rng)}
    t0 = time.process_time()
    out = reexecute(records, params, picks)
    for key, res in out.items():
        share = res["lifted"] / res["executed"] if res["executed"] else float("nan")
        res["share_lifted"] = share
        print(f"{key}: {res['lifted']}/{res['executed']} lifted again = {share:.1%} "
              f"({', '.join(f'{k} {v}' for k, v in sorted(res['reasons'].items()))})")
    print(f"{len(records)} scenes in {', '.join(f.name for f in files)}; {time.process_time() - t0:.0f} s of CPU")
    print(json.dumps({k: {"lifted": v["lifted"], "executed": v["executed"]} for k, v in out.items()}))
    return out


if __name__ == "__main__":
    main()
