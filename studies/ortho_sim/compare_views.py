"""Training views (``data=synthetic_ortho``) beside the views ``zoo simulate views=ortho`` shows the model.

    python studies/ortho_sim/compare_views.py [--out studies/ortho_sim/views.png]

Top row: OrthoViewGenerator scenes as ``experiment=ortho_demo`` renders them (192-px camera, 2.34 mm
per pixel, seed 0) with their labelled rectangles; bottom row: restaurant objects of
``preset=thesis`` (first pose) rendered in PyBullet by the camera matched to that training camera,
then turned into the view by ``zoo.sim.ortho``'s steps 1-3. Prints, per image, the depth range
(metres; nearest surface at 0.5 m), the pixel size, the labels' widths and the kind of view, and the share
of quality-target pixels (``GGCNN.encode_targets``) in the training crops of ``data=synthetic_planar``
(the demo), ``data=synthetic_ortho`` at 192 px and ``experiment=ortho_demo`` (96-px crops).
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

OBJECTS = ["restaurant/bottle/0", "restaurant/mug/0", "restaurant/knife/0", "restaurant/bowl/0",
           "restaurant/teapot/0", "restaurant/spoon/0"]


def positive_share(overrides: list[str], n: int = 32) -> float:
    from zoo.runs import compose, instantiate

    cfg, _ = compose("fit", overrides + ["data.n_train=32", "data.n_val=4", "data.n_test=4"])
    dm = instantiate(cfg.data, "data")
    dm.setup("fit")
    model = instantiate(cfg.model, "model")
    import torch

    from datamodules.planar.base import collate_planar

    batch = collate_planar([dm.datasets["train"][i] for i in range(n)])
    q = model.encode_targets(batch["grasps"], tuple(batch["image"].shape[-2:]))["quality"]
    return float((q > 0).float().mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "studies" / "ortho_sim" / "views.png"))
    args = ap.parse_args(argv)
    import cv2

    from zoo.ortho.grasps import view_depth_image
    from zoo.ortho.training_views import OrthoViewGenerator
    from zoo.sim.execute import SimParams, object_pose_for
    from zoo.sim.ortho import TABLE, ORDER_BINS, camera_points, view_pixel
    from zoo.sim.world import SimCamera, World, resolve_object
    from zoo.viz import draw_grasps

    gen = OrthoViewGenerator(size=(192, 192), seed=0)
    top, bottom = [], []
    for i in range(len(OBJECTS)):
        s = gen.sample(i)
        d = s["depth"]
        print(f"train {i} {s['shapes'][0]:12s} depth {d.min():.3f}..{d.max():.3f} m, "
              f"{s['view']['pixel'] * 1000:.2f} mm/px, {len(s['grasps'])} labels, "
              f"widths {np.round(s['grasps'][:, 3], 1).tolist()[:4]} px")
        top.append(draw_grasps(d, s["grasps"][:6]))
    cam = SimCamera.from_fov((300, 300), 0.65, 300 * 0.65 / (192 * 0.65 / 0.45))   # f = 277.3 px, as simulate matches it
    eye = np.array([cam.x, cam.y, cam.z])
    with World(cam) as world:
        for name in OBJECTS:
            x, y, yaw = object_pose_for(0, name, 0, SimParams().pose_jitter)
            world.reset()
            world.add_object(resolve_object(name, Path(tempfile.mkdtemp())), x, y, yaw)
            world.settle()
            depth, _ = world.render()
            pts = camera_points(depth, cam)
            view, info = view_depth_image(pts, bins=300, pixel=view_pixel(cam), toward=eye - pts.mean(0), support=TABLE,
                                          order_bins=ORDER_BINS)
            w = info["R"][info["plane"][2]]
            kind = "top" if abs(w[2]) > 0.8 else "side"
            print(f"sim   {name:20s} depth {view.min():.3f}..{view.max():.3f} m, "
                  f"{info['pixel'] * 1000:.2f} mm/px, {kind} view (|w.z| = {abs(w[2]):.2f})")
            bottom.append(cv2.resize(draw_grasps(view, np.zeros((0, 5))), (192, 192), interpolation=cv2.INTER_AREA))
    print("(sim views are 300 px, shown at 192 px: 1 px here = 3.65 mm)")
    cv2.imwrite(args.out, np.concatenate([np.concatenate(top, 1), np.concatenate(bottom, 1)], 0))
    for label, ov in (("data=synthetic_planar (demo, 192 px)", ["experiment=demo"]),
                      ("data=synthetic_ortho, 192 px", ["experiment=demo", "data=synthetic_ortho"]),
                      ("experiment=ortho_demo, 96-px crops", ["experiment=ortho_demo"])):
        print(f"quality-target share, {label}: {positive_share(ov):.4f}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
