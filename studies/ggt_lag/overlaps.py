"""Fraction of graspable pixels (GG-CNN band, 96-px validation scenes) covered by two or more
rectangles, and by rectangles at least 30 degrees apart.

Usage: python studies/ggt_lag/overlaps.py"""
import math, torch
from datamodules.planar import PlanarGraspDataModule
from zoo.planar.targets import pixel_grid, rect_local_coords
from zoo.geometry.rectangles import angle_difference
dm = PlanarGraspDataModule(image_size=96, n_train=8, n_val=100, n_test=8, batch_size=100, num_workers=0, seed=0); dm.setup("fit")
g = next(iter(dm.val_dataloader()))["grasps"]
valid = torch.isfinite(g).all(-1); safe = torch.where(valid[..., None], g, torch.zeros_like(g))
u, v = rect_local_coords(safe, pixel_grid(96, 96))
inside = (u.abs() <= safe[..., 3:4] / 6) & (v.abs() <= safe[..., 4:5] / 2) & valid[..., None]   # (B, G, P)
band = inside.any(1)
a = safe[..., 2]
da = angle_difference(a[:, :, None], a[:, None, :]) >= math.radians(30)             # (B, G, G)
conflict = torch.einsum("bgp,bgh,bhp->bp", inside.float(), da.float(), inside.float()) > 0
print("band px", int(band.sum()), "covered by >=2 rects", float((inside.sum(1) >= 2)[band].float().mean()),
      "by rects >=30deg apart", float(conflict[band].float().mean()))
