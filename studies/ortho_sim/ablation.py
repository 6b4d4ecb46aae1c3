"""Why ``zoo simulate views=ortho`` scored 0%: the thesis preset with each fix of zoo.sim.ortho added in turn.

    python studies/ortho_sim/ablation.py CKPT [--out studies/ortho_sim/ablation.csv]

Variants (cumulative), all on the objects, poses and grasps of ``preset=thesis``:

- ``before``: the pipeline as it was: the view fills the 300 x 300 image (L / 300 per pixel),
  seen from the GOOD frame's +w side, background at the cloud's far side, views ranked with 300
  bins (GOOD's spatial-variance order), fingertips only kept above the table;
- ``+facing``: the viewer on the camera's side of the view plane;
- ``+camera_pixel``: the view at the camera's pixel size at the table;
- ``+table``: the background is the table;
- ``+order_bins``: views ranked with GOOD's 15 bins (and the reference order);
- ``+clearance``: the whole gripper lifted clear of the table (= zoo.sim.ortho.ortho_planner).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

VARIANTS = ["before", "+facing", "+camera_pixel", "+table", "+order_bins", "+clearance"]


def planner_for(variant: str, model, camera, params, max_opening: float, n: int):
    from zoo.ortho.grasps import predict_view_grasps
    from zoo.sim.execute import GraspPose
    from zoo.sim.ortho import TABLE, camera_points, gripper_pose, view_pixel

    level = VARIANTS.index(variant)
    eye = np.array([camera.x, camera.y, camera.z])

    def old_pose(g, r):
        rot = g.pose[:3, :3] @ np.diag([1.0, -1.0, -1.0])
        if rot[2, 2] < 0.0:
            return "from_below"
        tip = g.pose[:3, 3] + g.pose[:3, 2] * params.grasp_depth
        tip[2] = max(tip[2], params.table_clearance)
        return GraspPose(position=tuple(float(c) for c in tip), yaw=float(math.atan2(rot[1, 0], rot[0, 0])),
                         opening=float(min(g.width, max_opening)), width=float(g.width), jaw=float(g.jaw),
                         surface_z=float(g.pose[2, 3]), quality=float(g.quality), rect=tuple(float(x) for x in r),
                         clipped=bool(g.width > max_opening), rotation=tuple(float(x) for x in rot.ravel()))

    def plan(depth, rgb):
        pts = camera_points(depth, camera)
        if len(pts) < 10:
            return depth, np.zeros((0, 6)), []
        out = predict_view_grasps(model, pts, n=n, bins=300,
                                  toward=eye - pts.mean(0) if level >= 1 else None,
                                  pixel=view_pixel(camera) if level >= 2 else None,
                                  support=TABLE if level >= 3 else None,
                                  order_bins=15 if level >= 4 else None,
                                  order="reference" if level >= 4 else "spatial")
        rows = np.asarray(out["rects"], np.float64).reshape(-1, 6)
        poses = [gripper_pose(g, params, max_opening, r) if level >= 5 else old_pose(g, r)
                 for r, g in zip(rows, out["grasps"])]
        return out["depth"], rows, poses

    return plan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("ckpt")
    ap.add_argument("--out", default=str(ROOT / "studies" / "ortho_sim" / "ablation.csv"))
    args = ap.parse_args(argv)
    from omegaconf import OmegaConf

    from zoo.sim.cli import camera_from_config, load_planar_model
    from zoo.sim.execute import SimParams, run_protocol

    preset = OmegaConf.load(ROOT / "configs" / "preset" / "thesis.yaml")
    cfg = OmegaConf.load(ROOT / "configs" / "simulate.yaml")
    model = load_planar_model(args.ckpt)
    camera, _ = camera_from_config(cfg.camera, Path(args.ckpt))
    params = SimParams(stop_on_success=False)
    rows = []
    for variant in VARIANTS:
        res = run_protocol(None, list(preset.objects), camera, attempts=int(preset.attempts), grasps_per_object=1,
                           seed=0, params=params, planner=planner_for(variant, model, camera, params, 0.12, 1))
        ov = res["overall"]
        rows.append({"variant": variant, "objects_grasped": ov["objects_grasped"], "objects": ov["objects"],
                     "object_success": round(ov["object_success"], 4), "successes": ov["successes"],
                     "grasps": ov["attempts"], "total_success": round(ov["grasp_success"], 4),
                     "reasons": " ".join(f"{k}={v}" for k, v in ov["reasons"].items())})
        print(rows[-1], flush=True)
    with open(args.out, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
